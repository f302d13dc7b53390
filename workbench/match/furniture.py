"""Stage 9c of the locator: a table the scene does not know of, under the receiver (H3; issue 13).

Furniture the scene does not know of made `ok` answers far off (docs/blocked-los.md,
"Unknown furniture"). Development case bench_foreign e 1605 #8 (``--reseed 600``): the
receiver 0.24 m above a table top (1.2 x 0.8 m at 0.72-0.76 m, Gamma 0.6). The table
blocks the floor echo and adds its own echo off its top, a path 2 x 0.24 m longer in
height than the LoS: the echo a floor 0.24 m below the receiver gives. So the LoS
sphere's best fit with the empty model is 0.24 m above the floor (chi^2 1.40 per sample),
1.15 m from the truth, and the truth fits that model with chi^2 3.75: stage 7 had no rival
(the next mode 1.68, all four modes 0.05-0.47 m above the floor), stage 8 passed it
(p = 0.016) and stage 9's H1 (1.77) and side test (1.52) fitted worse. The truth with a
1 x 1 m plate 0.24 m below it (Gamma 0.6), centred under it, fits with chi^2 0.74, as well
as with the true table (0.73).

H3 is that cause fitted: the receiver on the LoS sphere (the first arrival is the LoS), a
horizontal plate of ``half_m`` half-width centred under it, ``gap`` below it; every path
that crosses the plate (or its mirror copies in the walls) removed, as stage 9's body
(:func:`~workbench.match.offsphere._remove_blocked`), and the plate's specular echo of the
direct sound added, with a wall's amplitude model (Gamma x beampatterns / d x air
absorption: the paper's eq. 3 with Gamma) where the reflection point lies on the plate. That
echo is the floor echo's geometry at the receiver moved down by twice the plate's height
(the base station's image in the plane z = h is its floor image moved up by 2 h), so it is
read from the ray model's first-order floor image at that point, its Gamma replaced by the
plate's.

The verdict (:func:`judge_table`): H3's best fit more than ``separation_m`` from the
sphere's ``ok`` answer that fits clearly better (the ambiguity test's quasi-likelihood
ratio, above ``evidence``) makes the answer ``ambiguous``, with the H3 fit as the estimate
(it fits better) and the sphere's answer as the alternative. An H3 fit near the answer
confirms it. The answer is never made ``ok`` at H3's position (a fitted cause the scene does
not know of moved answers far off before: the side move on held-out e-h 2307 #12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .._jit import kernel
from ..errors import ParameterError
from ..physics.rays import RayModel
from . import _kernels as K
from .decide import Decision
from .measure import MatchContext
from .offsphere import _copies, _lattice, _mirror_bounds, quasi_delta
from .pulse import PulseTable
from .refine import ModeFit

__all__ = ["TableFit", "TableSchedule", "grid_scores", "judge_table", "table_scores", "table_search"]

#: Wall counts (x0, x1, y0, y1, z0, z1) of the first-order floor image.
_FLOOR = np.array([0, 0, 0, 0, 1, 0])


@dataclass(frozen=True)
class TableSchedule:
    """The constants of stage 9c (one line each)."""

    #: Run stage 9c on an ``ok`` answer the screen sent to stage 9.
    enabled: bool = True
    #: The plate's half-width in plan, m: a 1 m square table top centred under the receiver
    #: (a desk or table top is 0.6-1.6 m across).
    half_m: float = 0.5
    #: The plate's thickness, m.
    thickness_m: float = 0.04
    #: Its pressure reflection factor (the issue's example table's).
    reflection: float = 0.6
    #: Gaps (receiver above the plate's top) of the coarse grid, m.
    coarse_gaps_m: tuple[float, ...] = tuple(float(g) for g in np.round(np.arange(0.1, 0.61, 0.05), 2))
    #: Gaps of the fit about each mode, m.
    gaps_m: tuple[float, ...] = tuple(float(g) for g in np.round(np.arange(0.08, 0.701, 0.01), 2))
    #: The lowest plate top, m: a plate nearer the floor is the floor.
    min_top_m: float = 0.3
    #: Every other grid candidate in theta and phi (the first lattice reaches between).
    coarse_stride: int = 2
    #: Modes refined, and their separation, m.
    n_modes: int = 3
    separation_m: float = 0.5
    #: Local lattices about each mode: (half-width m, step m, full rate?) in turn (stage 8b's).
    lattices: tuple[tuple[float, float, bool], ...] = ((0.16, 0.04, False),
                                                       (0.04, 0.01, False),
                                                       (0.01, 0.005, True),
                                                       (0.0025, 0.00125, True))
    #: The plate's mirror copies tested (as stage 9's body).
    copy_order: int = 2

    def validated(self) -> TableSchedule:
        """Raise :class:`ParameterError` for constants that make no sense."""
        for name in ("coarse_gaps_m", "gaps_m"):
            g = np.asarray(getattr(self, name), dtype=float)
            if g.size == 0 or not np.all(np.isfinite(g) & (g > 0)):
                raise ParameterError(f"table {name} must be positive distances, got {g.tolist()}")
        if not (self.half_m > 0 and self.thickness_m > 0 and 0 < self.reflection <= 1
                and self.min_top_m > self.thickness_m):
            raise ParameterError("table half_m, thickness_m must be positive, reflection in "
                                 "(0, 1], min_top_m above the thickness")
        if self.coarse_stride < 1 or self.n_modes < 1 or self.copy_order < 0:
            raise ParameterError("table coarse_stride and n_modes must be >= 1, copy_order >= 0")
        if not all(h > 0 and st > 0 for h, st, _ in self.lattices):
            raise ParameterError("table lattices need positive half-widths and steps")
        return self


@dataclass(frozen=True)
class TableFit:
    """One H3 mode: the receiver (3,), the gap to the plate's top below it (m), and chi^2
    per sample at full rate (stated weights) with the plate."""

    position_m: np.ndarray
    gap_m: float
    chi2: float


def table_scores(model: RayModel, x: np.ndarray, gaps: np.ndarray, speed_m_s: float,
                 ctx: MatchContext, table: PulseTable, *, axis: np.ndarray, base_m: np.ndarray,
                 room_m: np.ndarray, sch: TableSchedule, interp: bool, chunk: int = 512
                 ) -> np.ndarray:
    """(N,) wls match values (-chi^2 per sample) of receivers x (N, 3), each with its plate
    (``sch.half_m``, ``sch.reflection``) ``gaps`` (N,) below it: the scene's rays minus those
    the plate blocks, plus the plate's echo where its reflection point lies on the plate."""
    out = np.empty(x.shape[0])
    st = _setup(model, room_m, sch)
    for i in range(0, x.shape[0], chunk):
        xs = np.ascontiguousarray(x[i:i + chunk], dtype=float)
        rays = model.rays(xs, receiver_axis=axis)
        out[i:i + chunk] = _plate_rows(model, st, xs, np.asarray(gaps[i:i + chunk], dtype=float),
                                       rays.distance, rays.amplitude, speed_m_s, ctx, table,
                                       axis=axis, base_m=base_m, sch=sch, interp=interp)
    return out


def grid_scores(model: RayModel, x: np.ndarray, gaps: np.ndarray, speed_m_s: float,
                ctx: MatchContext, table: PulseTable, *, axis: np.ndarray, base_m: np.ndarray,
                room_m: np.ndarray, sch: TableSchedule, interp: bool, chunk: int = 512
                ) -> np.ndarray:
    """(N, G) :func:`table_scores` of every receiver x (N, 3) with every gap ``gaps`` (G,), -inf
    where the plate's top would be below ``sch.min_top_m``; each receiver's rays computed once
    for all its gaps (the same values as table_scores row by row)."""
    gs = np.asarray(gaps, dtype=float)
    out = np.full((x.shape[0], gs.size), -np.inf)
    st = _setup(model, room_m, sch)
    for i in range(0, x.shape[0], chunk):
        xs = np.ascontiguousarray(x[i:i + chunk], dtype=float)
        rays = model.rays(xs, receiver_axis=axis)
        for k, g in enumerate(gs):
            ok = xs[:, 2] - g >= sch.min_top_m
            if not ok.any():
                continue
            out[i + np.flatnonzero(ok), k] = _plate_rows(
                model, st, np.ascontiguousarray(xs[ok]), np.full(int(ok.sum()), g),
                rays.distance[ok], rays.amplitude[ok], speed_m_s, ctx, table, axis=axis,
                base_m=base_m, sch=sch, interp=interp)
    return out


@dataclass(frozen=True)
class _Setup:
    """What :func:`_plate_rows` needs of the model and the room, worked out once per call."""

    src: np.ndarray
    room: np.ndarray
    copies: np.ndarray
    gptr: np.ndarray
    gkz: np.ndarray
    cptr: np.ndarray
    which: np.ndarray
    floor: int
    g_floor: float


def _setup(model: RayModel, room_m: np.ndarray, sch: TableSchedule) -> _Setup:
    src = np.ascontiguousarray(model.source_positions(), dtype=float)
    room = np.ascontiguousarray(room_m, dtype=float)
    cell = np.floor(src / room[None, :]).astype(np.int64)
    copies = _copies(sch.copy_order).astype(np.int64)
    gptr, gkz, cptr, which = _copy_lists(cell, copies)
    floor = int(np.flatnonzero(np.all(model.images.wall_counts == _FLOOR, axis=1))[0])
    return _Setup(src, room, copies, gptr, gkz, cptr, which, floor, float(model.gamma[floor]))


def _plate_rows(model: RayModel, st: _Setup, xs: np.ndarray, g: np.ndarray,
                distance: np.ndarray, amplitude: np.ndarray, speed_m_s: float,
                ctx: MatchContext, table: PulseTable, *, axis: np.ndarray, base_m: np.ndarray,
                sch: TableSchedule, interp: bool) -> np.ndarray:
    """(P,) match values of receivers xs (P, 3) with plates g (P,) below them, given the
    scene's rays at xs (``distance``, ``amplitude`` (P, M) float32)."""
    base = np.asarray(base_m, dtype=float)
    top = xs[:, 2] - g
    lo = np.column_stack([xs[:, :2] - sch.half_m, top - sch.thickness_m])
    hi = np.column_stack([xs[:, :2] + sch.half_m, top])
    amp = np.ascontiguousarray(amplitude, dtype=np.float32).copy()
    _remove_blocked_early(xs, st.src, st.gptr, st.gkz, st.cptr, st.which, lo, hi, st.room,
                          st.copies, amp)
    # the echo off the plate's top: the floor image's ray at x moved down by 2 top
    low = xs.copy()
    low[:, 2] -= 2.0 * top
    e_dist, e_amp = _floor_ray(model, low, axis, st.floor)
    t = g / (g + base[2] - top)  # where the path from x to the image meets the plane
    on = np.all(np.abs(t[:, None] * (base[None, :2] - xs[:, :2])) <= sch.half_m, axis=1)
    a_echo = e_amp * (sch.reflection / st.g_floor) * on
    dist = np.ascontiguousarray(np.column_stack([distance, e_dist]), dtype=np.float32)
    amp2 = np.ascontiguousarray(np.column_stack([amp, a_echo]), dtype=np.float32)
    out = np.empty(xs.shape[0])
    K.scores(dist, amp2, np.full(xs.shape[0], 1.0 / speed_m_s), ctx.t_origin_s,
             ctx.sample_period_s, table.re, table.im, table.center, table.phases,
             table.carrier_hz, table.cis_re, table.cis_im, ctx.comp, ctx.s, ctx.w, K.WLS,
             ctx.lag, interp, out)
    return out


def _floor_ray(model: RayModel, x: np.ndarray, axis: np.ndarray, floor: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """(P,) float32 distance and amplitude of image ``floor``'s ray at receivers x (P, 3): column
    ``floor`` of ``model.rays(x)``, computed alone (the ray kernel over that one image) where the
    scene has no obstacles; the whole ray model's otherwise (its fused obstacle pass)."""
    if model.obstacles is not None and model.copies is not None:
        r = model.rays(x, receiver_axis=axis)
        return r.distance[:, floor], r.amplitude[:, floor]
    return model.image_rays(x, floor, receiver_axis=axis)


def _copy_lists(cell: np.ndarray, copies: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The copies each image's path is tested against (those between the room, cell 0, and the
    image's cell ``cell[m]`` on every axis: the test
    :func:`~workbench.match.offsphere._remove_blocked` makes for each receiver; it depends on
    the image only), grouped by their cell's z index: ``gptr`` (M + 1,) image m's groups,
    ``gkz`` (G,) each group's z index, ``cptr`` (G + 1,) its entries in ``which``, the copies'
    indices."""
    lo = np.minimum(cell, 0)[:, None, :]
    hi = np.maximum(cell, 0)[:, None, :]
    within = np.all((copies[None] >= lo) & (copies[None] <= hi), axis=2)  # (M, C)
    perm = np.argsort(copies[:, 2], kind="stable")
    ws = within[:, perm]  # copies ordered by z index
    kzs = np.unique(copies[:, 2])
    counts = np.stack([ws[:, copies[perm, 2] == kz].sum(axis=1) for kz in kzs], axis=1)  # (M, K)
    m_idx, k_idx = np.nonzero(counts)  # row-major: image by image, z ascending
    gptr = np.concatenate([[0], np.cumsum(np.count_nonzero(counts, axis=1))]).astype(np.int64)
    cptr = np.concatenate([[0], np.cumsum(counts[m_idx, k_idx])]).astype(np.int64)
    which = perm[np.nonzero(ws)[1]].astype(np.int64)
    return gptr, kzs[k_idx].astype(np.int64), cptr, which


@kernel(parallel=True, error_model="numpy")
def _remove_blocked_early(x: np.ndarray, src: np.ndarray, gptr: np.ndarray, gkz: np.ndarray,
                          cptr: np.ndarray, which: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                          room: np.ndarray, copies: np.ndarray, amp: np.ndarray) -> None:
    """:func:`~workbench.match.offsphere._remove_blocked` (zero amp[n, m] where the path from
    src[m] to x[n] crosses a copy of box lo[n]..hi[n]), the same answer sooner: each image's
    copies listed once (:func:`_copy_lists`), not sought among all for every receiver; the
    slab test's z axis first, once for all copies in the same z cell (the plate is 0.04 m
    thick: most paths miss its z slab); and a copy's test stops at the first axis that rules
    the crossing out (t_in only grows and t_out only shrinks from axis to axis, so the verdict
    cannot come back)."""
    n_x, n_m = amp.shape
    for n in numba.prange(n_x):
        for m in range(n_m):
            if amp[n, m] == 0.0:
                continue
            hit = False
            vz = src[m, 2] - x[n, 2]
            for gi in range(gptr[m], gptr[m + 1]):
                b0, b1 = _mirror_bounds(gkz[gi], room[2], lo[n, 2], hi[n, 2])
                if abs(vz) < 1e-12:
                    if x[n, 2] < b0 or x[n, 2] > b1:
                        continue
                    tz_in, tz_out = -np.inf, np.inf
                else:
                    t1 = (b0 - x[n, 2]) / vz
                    t2 = (b1 - x[n, 2]) / vz
                    tz_in = max(-np.inf, min(t1, t2))
                    tz_out = min(np.inf, max(t1, t2))
                if not (tz_in < tz_out and tz_out > 0.0 and tz_in < 1.0):
                    continue
                for q in range(cptr[gi], cptr[gi + 1]):
                    c = which[q]
                    t_in, t_out = tz_in, tz_out
                    for j in range(2):
                        a = 1 - j
                        b0, b1 = _mirror_bounds(copies[c, a], room[a], lo[n, a], hi[n, a])
                        v = src[m, a] - x[n, a]
                        if abs(v) < 1e-12:
                            if x[n, a] < b0 or x[n, a] > b1:
                                t_in, t_out = np.inf, -np.inf
                                break
                            continue
                        t1 = (b0 - x[n, a]) / v
                        t2 = (b1 - x[n, a]) / v
                        t_in = max(t_in, min(t1, t2))
                        t_out = min(t_out, max(t1, t2))
                        if not (t_in < t_out and t_out > 0.0 and t_in < 1.0):
                            break
                    if t_in < t_out and t_out > 0.0 and t_in < 1.0:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                amp[n, m] = 0.0


def table_search(model: RayModel, candidates: np.ndarray, index: np.ndarray, *,
                 base_m: np.ndarray, room_m: np.ndarray, speed_m_s: float,
                 ctx_coarse: MatchContext, ctx: MatchContext, table_coarse: PulseTable,
                 table: PulseTable, axis: np.ndarray, sch: TableSchedule,
                 answer_m: np.ndarray | None = None, far_m: float = 0.0) -> list[TableFit]:
    """H3's modes, best first: the LoS sphere's candidates (N, 3) (``index`` (N, 2) their
    grid indices; every ``coarse_stride``-th in each) x the coarse gaps (coarse signature),
    the best ``n_modes`` receivers ``separation_m`` apart, each refined: the gap fitted
    (``gaps_m``), the lattices with that gap, the gap again after the first; chi^2 on
    ``ctx`` at full rate. Plates whose top is below ``min_top_m`` are not tried.

    With ``answer_m`` (3,), a mode whose refined fit cannot end more than ``far_m`` from it (its
    coarse receiver, or its fit after a lattice, nearer than ``far_m`` less the reach of the
    lattices left, :func:`_reach`) is refined no further and not returned: :func:`judge_table`
    (with ``separation_m = far_m``) looks only at fits farther than that, so its verdict is the
    same without them."""
    keep = np.all(np.asarray(index) % sch.coarse_stride == 0, axis=1)
    x = np.asarray(candidates, dtype=float)[keep]
    if len(x) == 0:
        return []

    def h(xs: np.ndarray, gs: np.ndarray, full: bool) -> np.ndarray:
        c, t = (ctx, table) if full else (ctx_coarse, table_coarse)
        return table_scores(model, xs, gs, speed_m_s, c, t, axis=axis, base_m=base_m,
                            room_m=room_m, sch=sch, interp=full)

    cg = np.asarray(sch.coarse_gaps_m, dtype=float)
    per = grid_scores(model, x, cg, speed_m_s, ctx_coarse, table_coarse, axis=axis,
                      base_m=base_m, room_m=room_m, sch=sch, interp=False)
    best = per.max(axis=1)
    modes: list[int] = []
    for j in np.argsort(-best):
        if not np.isfinite(best[j]):
            break
        if all(np.linalg.norm(x[j] - x[k]) >= sch.separation_m for k in modes):
            modes.append(int(j))
            if len(modes) >= sch.n_modes:
                break
    fg = np.asarray(sch.gaps_m, dtype=float)
    lo_room, hi_room = np.full(3, 0.01), np.asarray(room_m, dtype=float) - 0.01

    def fit_gap(p: np.ndarray, g: float) -> float:
        """The best gap under receiver p (g where no plate stands high enough)."""
        v = grid_scores(model, p[None], fg, speed_m_s, ctx_coarse, table_coarse, axis=axis,
                        base_m=base_m, room_m=room_m, sch=sch, interp=False)[0]
        if not np.isfinite(v).any():
            return g
        return float(fg[int(np.argmax(v))])

    fits = []
    reach = [_reach(sch, n) for n in range(len(sch.lattices) + 1)]

    def stays_near(q: np.ndarray, n: int) -> bool:
        """Whether a fit from q, lattices n on, ends within far_m of the answer."""
        return answer_m is not None and float(np.linalg.norm(q - answer_m)) + reach[n] <= far_m

    for j in modes:
        if stays_near(x[j], 0):
            continue  # its fit stays within far_m of the answer: the verdict ignores it
        p, g = x[j], float(cg[int(np.argmax(per[j]))])
        g = fit_gap(p, g)
        dropped = False
        for n, (half, step, full) in enumerate(sch.lattices):
            if n > 0 and stays_near(p, n):
                dropped = True  # as above, from the lattice reached
                break
            pts = _lattice(p, half, step)
            # the plate moves with the receiver: its top stays at min_top_m or above
            pts = pts[np.all((pts > lo_room) & (pts < hi_room), axis=1)
                      & (pts[:, 2] - g >= sch.min_top_m)]
            if len(pts) == 0:
                break
            v = h(pts, np.full(len(pts), g), full)
            p = pts[int(np.argmax(v))]
            if n == 0:
                g = fit_gap(p, g)
        if dropped:
            continue
        chi2 = -float(h(p[None], np.array([g]), True)[0])
        fits.append(TableFit(position_m=p, gap_m=g, chi2=chi2))
    fits.sort(key=lambda f: f.chi2)
    return fits


def _reach(sch: TableSchedule, start: int = 0) -> float:
    """The farthest (m) :func:`table_search`'s lattices ``start`` on can move a mode: each
    lattice's points lie within its half-width of the last best per axis (``_lattice``'s
    arange, its rounding allowed for), so the sum of half-widths per axis, sqrt(3) times that."""
    per_axis = sum(half for half, _, _ in sch.lattices[start:])
    return float(np.sqrt(3.0) * per_axis * (1.0 + 1e-9) + 1e-9)


def judge_table(dec: Decision, fits: list[TableFit], *, k_eff: float, evidence: float,
                separation_m: float) -> Decision:
    """Stage 9c's verdict on an ``ok`` decision: where H3's best fit more than
    ``separation_m`` from the answer beats it by more than the likelihood ratio ``evidence``
    (quasi-likelihood, as the ambiguity test's), ``ambiguous`` with the H3 fit as the
    estimate and the answer as the alternative; otherwise ``dec`` unchanged."""
    if dec.status != "ok" or not fits or not np.isfinite(dec.best.chi2):
        return dec
    far = [f for f in fits if np.linalg.norm(f.position_m - dec.best.position_m) > separation_m]
    if not far:
        return dec
    b = far[0]
    h0 = float(dec.best.chi2)
    delta = quasi_delta(h0, b.chi2, k_eff)
    if delta <= 2.0 * np.log(evidence):
        return dec
    best = ModeFit(b.position_m.copy(), dec.best.speed_m_s, -b.chi2, chi2=b.chi2)
    top = b.position_m[2] - b.gap_m
    msg = (f"not trusted: with a table top the scene does not know of {b.gap_m:.2f} m below "
           f"the receiver (at {top:.2f} m), a position "
           f"{np.linalg.norm(b.position_m - dec.best.position_m):.2f} m from the sphere's best "
           f"fit (without it) fits better (chi^2 {b.chi2:.2f} against {h0:.2f} per sample over "
           f"{k_eff:.0f} independent samples, likelihood ratio e^{delta / 2:.0f}): "
           "unknown furniture, not the position, may explain the fit")
    return Decision(status="ambiguous", best=best, alternatives=[dec.best],
                    likelihood_ratios=[float(np.exp(0.5 * delta))], message=msg)
