"""Stage 8b of the locator: the LoS clear, an unknown body's shadow (H2) (issue 13).

Stage 8's reference is the scene's model. A person the scene does not know of, standing
anywhere in the room, takes paths out of it: every path whose unfolded segment crosses
the body. Measured (bench_obstacles_foreign.py, person set 2161, LoS clear, the body
2.7-3.2 m from the receiver between it and the base station): the body blocks the
floor echo and other low paths, 8-24 of them within the window in groups of four (the
base station's near-copies), and adds no echo of its own in those three captures. The
truth then fits the empty model with chi^2 3.8-7.8 per sample, a wrong point of the
sphere (1.9-2.3 m off) with 4.3-4.9, and the truth *with the true body* with 0.44-1.57.
So stage 8's rejection is right about the model and wrong about the cause. H2 is that
cause fitted: the receiver on the LoS sphere (the first arrival is the LoS), a body of
the issue's person shape standing anywhere at least ``gaps_m[0]`` from it, its shadow
removed from the model (offsphere.py's mask, ``h1_scores``, the body placed by its
direction and distance from the receiver). It is judged against the sphere's answer H0
the way stage 9 judges H1: clearly better (the ambiguity test's likelihood ratio) and a
fit that passes the goodness-of-fit test at the LoS detector's level (1e-3, as H1's).

Why a blocked LoS does not pass for H2: a body can only take predicted energy out of the
model. The sphere's answer to a blocked capture is a mimic whose misfit is mostly
*measured* energy it does not predict (the truth's later echoes; offsphere.py's
unexplained share, 0.77-0.98 for the far-off answers of the development sets), which no
shadow explains. Stage 8b runs only where stage 9 left stage 8's verdict standing (H1,
the body between the receiver and the base station, did not fit better), so it never
competes with a located blocked LoS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..physics.rays import RayModel
from .blocked import fit_p_value
from .decide import Decision
from .measure import MatchContext
from .offsphere import _lattice, h1_scores, quasi_delta, rivals
from .pulse import PulseTable
from .refine import ModeFit

__all__ = ["ShadowFit", "ShadowSchedule", "body_offsets", "judge_shadow", "shadow_search"]


@dataclass(frozen=True)
class ShadowSchedule:
    """The constants of stage 8b (one line each)."""

    #: Run stage 8b where stage 8 rejected the fit and stage 9 left that verdict.
    enabled: bool = True
    #: Distances (plan, body centre to receiver) of the coarse grid, m: from just clear of
    #: the holder's own reach to across a room.
    coarse_gaps_m: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
    #: Spacing of the coarse body positions along each circle, m: the body's width (a body
    #: moved by its width shadows other paths).
    coarse_spacing_m: float = 0.45
    #: Every other grid candidate in theta and phi (the first lattice reaches between).
    coarse_stride: int = 2
    #: Distances and spacing of the body fitted about each mode, m.
    gaps_m: tuple[float, ...] = tuple(float(g) for g in np.round(np.arange(0.5, 4.51, 0.1), 2))
    spacing_m: float = 0.2
    #: Modes refined, and their separation, m.
    n_modes: int = 3
    separation_m: float = 0.5
    #: Local lattices about each mode: (half-width m, step m, full rate?) in turn (the first
    #: reaches half-way between coarse candidates 2 x 0.017 rad apart at 8 m).
    lattices: tuple[tuple[float, float, bool], ...] = ((0.16, 0.04, False),
                                                       (0.04, 0.01, False),
                                                       (0.01, 0.005, True),
                                                       (0.0025, 0.00125, True))
    #: The body's size (across, along, height), m: the issue's person.
    body_size_m: tuple[float, float, float] = (0.45, 0.30, 1.80)
    #: The body's mirror copies tested (as stage 9's).
    copy_order: int = 2

    def validated(self) -> ShadowSchedule:
        """Raise :class:`ParameterError` for constants that make no sense."""
        for name in ("coarse_gaps_m", "gaps_m"):
            g = np.asarray(getattr(self, name), dtype=float)
            if g.size == 0 or not np.all(np.isfinite(g) & (g > 0)):
                raise ParameterError(f"shadow {name} must be positive distances, got {g.tolist()}")
        if not (self.coarse_spacing_m > 0 and self.spacing_m > 0):
            raise ParameterError("shadow spacings must be positive")
        if self.coarse_stride < 1 or self.n_modes < 1 or self.copy_order < 0:
            raise ParameterError("shadow coarse_stride and n_modes must be >= 1, copy_order >= 0")
        if not all(h > 0 and st > 0 for h, st, _ in self.lattices):
            raise ParameterError("shadow lattices need positive half-widths and steps")
        return self


@dataclass(frozen=True)
class ShadowFit:
    """One H2 mode: the receiver (3,), its body's plan direction (2,) and distance, and
    chi^2 per sample at full rate (stated weights) with the body's shadow removed."""

    position_m: np.ndarray
    direction: np.ndarray
    gap_m: float
    chi2: float


def body_offsets(gaps_m: tuple[float, ...], spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(B, 2) plan directions and (B,) distances of body centres about a receiver: on each
    circle of radius g, ceil(2 pi g / spacing) directions (at least 8)."""
    dirs, gaps = [], []
    for g in gaps_m:
        n = max(8, int(np.ceil(2.0 * np.pi * g / spacing_m)))
        a = np.arange(n) * 2.0 * np.pi / n
        dirs.append(np.column_stack([np.cos(a), np.sin(a)]))
        gaps.append(np.full(n, g))
    return np.vstack(dirs), np.concatenate(gaps)


def shadow_search(model: RayModel, candidates: np.ndarray, index: np.ndarray, *,
                  base_m: np.ndarray, room_m: np.ndarray, speed_m_s: float,
                  ctx_coarse: MatchContext, ctx: MatchContext, table_coarse: PulseTable,
                  table: PulseTable, axis: np.ndarray, sch: ShadowSchedule
                  ) -> list[ShadowFit]:
    """H2's modes, best first: the LoS sphere's candidates (N, 3) (``index`` (N, 2) their
    grid indices; every ``coarse_stride``-th in each) x the coarse body positions (coarse
    signature), the best ``n_modes`` receivers ``separation_m`` apart, each refined: the
    body fitted (``gaps_m`` x ``spacing_m``), the lattices with that body, the body again
    after the first; chi^2 on ``ctx`` at full rate."""
    keep = np.all(np.asarray(index) % sch.coarse_stride == 0, axis=1)
    x = np.asarray(candidates, dtype=float)[keep]
    if len(x) == 0:
        return []

    def h(xs: np.ndarray, gs: np.ndarray, ds: np.ndarray, full: bool) -> np.ndarray:
        c, t = (ctx, table) if full else (ctx_coarse, table_coarse)
        return h1_scores(model, xs, gs, speed_m_s, c, t, axis=axis, base_m=base_m,
                         size_m=sch.body_size_m, room_m=room_m, copy_order=sch.copy_order,
                         interp=full, direction=ds)

    room = np.asarray(room_m, dtype=float)
    body_half = 0.5 * max(sch.body_size_m[0], sch.body_size_m[1])

    def inside(xs: np.ndarray, gs: np.ndarray, ds: np.ndarray) -> np.ndarray:
        """Whether each body stands inside the room (its centre half its width,
        ``body_half``, from the walls): a body beyond a wall shadows other paths than its
        mirror image in it."""
        c = xs[:, :2] + gs[:, None] * ds
        return np.all((c > body_half) & (c < room[None, :2] - body_half), axis=1)

    cd, cg = body_offsets(sch.coarse_gaps_m, sch.coarse_spacing_m)
    nb = cg.size
    xs, gs, ds = np.repeat(x, nb, axis=0), np.tile(cg, len(x)), np.tile(cd, (len(x), 1))
    ok = inside(xs, gs, ds)
    val = np.full(xs.shape[0], -np.inf)
    val[ok] = h(xs[ok], gs[ok], ds[ok], False)
    per = val.reshape(len(x), nb)
    best = per.max(axis=1)
    modes: list[int] = []
    for j in np.argsort(-best):
        if all(np.linalg.norm(x[j] - x[k]) >= sch.separation_m for k in modes):
            modes.append(int(j))
            if len(modes) >= sch.n_modes:
                break
    fd, fg = body_offsets(sch.gaps_m, sch.spacing_m)
    lo_room, hi_room = np.full(3, 0.01), np.asarray(room_m, dtype=float) - 0.01

    def fit_body(p: np.ndarray, d: np.ndarray, g: float) -> tuple[np.ndarray, float]:
        """The best body about receiver p (d, g where none stands inside the room)."""
        ps = np.repeat(p[None], fg.size, axis=0)
        ok = inside(ps, fg, fd)
        if not ok.any():
            return d, g
        v = h(ps[ok], fg[ok], fd[ok], False)
        j = int(np.argmax(v))
        return fd[ok][j].copy(), float(fg[ok][j])

    fits = []
    for j in modes:
        p = x[j]
        if not np.isfinite(best[j]):
            continue
        d, g = cd[int(np.argmax(per[j]))].copy(), float(cg[int(np.argmax(per[j]))])
        d, g = fit_body(p, d, g)
        # the lattice's half-width is not the body's (the loop once rebound the name the
        # body test reads, so later modes' bodies stood up to 0.22 m closer to a wall)
        for n, (lattice_half, step, full) in enumerate(sch.lattices):
            pts = _lattice(p, lattice_half, step)
            pts = pts[np.all((pts > lo_room) & (pts < hi_room), axis=1)]
            # the body moves with the receiver: only points whose moved body stands inside
            # the room (it once went up to 0.16 m per axis towards a wall while the first
            # lattice was scored, and the reported body up to 5.25 cm). p's own body stands
            # inside (the coarse grid's and fit_body's are tested), so p stays a candidate.
            gs, ds = np.full(len(pts), g), np.repeat(d[None], len(pts), axis=0)
            keep = inside(pts, gs, ds)
            pts, gs, ds = pts[keep], gs[keep], ds[keep]
            if len(pts) == 0:
                break
            v = h(pts, gs, ds, full)
            p = pts[int(np.argmax(v))]
            if n == 0:
                d, g = fit_body(p, d, g)
        chi2 = -float(h(p[None], np.array([g]), d[None], True)[0])
        fits.append(ShadowFit(position_m=p, direction=d, gap_m=g, chi2=chi2))
    fits.sort(key=lambda f: f.chi2)
    return fits


def judge_shadow(dec: Decision, fits: list[ShadowFit], *, k_eff: float, evidence: float,
                 false_alarm: float, separation_m: float) -> Decision:
    """Stage 8b's verdict on a decision stage 8 rejected (``los_blocked``): ``ok`` at H2's
    best fit where it beats the sphere's answer by more than the likelihood ratio
    ``evidence`` (quasi-likelihood, as the ambiguity test's), passes the goodness-of-fit
    test at ``false_alarm`` and no other H2 mode ``separation_m`` away fits within that
    ratio (then ``ambiguous`` with it); otherwise ``dec`` unchanged."""
    if not fits or not np.isfinite(dec.best.chi2):
        return dec
    b = fits[0]
    thr = 2.0 * np.log(evidence)
    h0 = float(dec.best.chi2)
    delta = quasi_delta(h0, b.chi2, k_eff)
    p = fit_p_value(b.chi2, k_eff)
    if delta <= thr or p < false_alarm:
        return dec
    best = ModeFit(b.position_m.copy(), dec.best.speed_m_s, -b.chi2, chi2=b.chi2)
    body = b.position_m[:2] + b.gap_m * b.direction
    msg = (f"the line of sight is clear: stage 8 rejected the sphere's fit (chi^2 {h0:.2f}), "
           f"but with an unknown body standing at ({body[0]:.2f}, {body[1]:.2f}) m, "
           f"{b.gap_m:.1f} m from the receiver, shadowing some echoes, a position on the "
           f"sphere fits with chi^2 {b.chi2:.2f} per sample over {k_eff:.0f} independent "
           f"samples (p = {p:.1e}, likelihood ratio e^{delta / 2:.0f})")
    close = rivals(fits, k_eff=k_eff, evidence=evidence, near_m=separation_m)
    if close:
        alts = [ModeFit(f.position_m.copy(), dec.best.speed_m_s, -f.chi2, chi2=f.chi2)
                for f, _ in close]
        return Decision(status="ambiguous", best=best, alternatives=alts,
                        likelihood_ratios=[float(np.exp(0.5 * d)) for _, d in close],
                        message=f"{msg}; {len(close)} other position(s) with a body fit as well")
    return Decision(status="ok", best=best, message=msg)
