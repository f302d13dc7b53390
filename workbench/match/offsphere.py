"""A blocked line of sight, part 2: the search off the LoS sphere (paper section 4.1; issue 13).

Where the holder's body blocks the LoS, the first arrival at d_first is a *reflection*
and the receiver lies inside the sphere of radius d_first about the base station. This
stage tests that hypothesis (H1) against the locator's answer on the sphere (H0), and
where H1 explains the capture, locates the receiver from its reflections.

The H1 model. The receiver at x, and an unknown body near it that blocks the LoS: a
standing person, as the issue defines one (a box ``body_size_m``, 0.45 x 0.30 x 1.80 m),
on the floor, its centre ``gap`` in plan view from the receiver towards the base
station, facing it (the box's long side across the dominant horizontal axis of that
direction; boxes are axis-aligned here, like every box obstacle of the scene format).
Every ray whose last leg (from the image source's direction to x) crosses the body or
its mirror image in the floor is removed; everything else is the scene's model. The
gap is fitted from ``gaps_m``; a capture says which reflections pass the body's edges
(measured on development captures: with the true body, chi^2 at the truth is 0.4-0.8;
with the gap 0.1 m off it can be 3-4).

Candidates. Under H1 the first arrival is the shortest unblocked path: a wall image
s_i at distance d_first from x. So the candidates lie on the spheres of radius d_first
about the images (order 1 to ``max_order``, the base station's own near-duplicates
within ``min_image_sep_m`` left out: an image that close arrives with the LoS and the
same body blocks both), inside the room and strictly inside the LoS sphere
(|x - x_T| < d_first - ``inside_m``). The same (theta, phi) grid as the LoS sphere
(:func:`~workbench.match.candidates.sphere_grid`), at ``step_rad``, or finer where the
sphere is so large that candidates would lie farther apart than twice the first lattice's
half-width (0.12 m: beyond d_first = 4.8 m), so that the lattice about the nearest
candidate reaches every point (measured: foreign set e-b #11, d_first 8.0 m, candidates
20 cm apart; located 33 cm off with chi^2 1.49 while the truth fits with 0.39; with the
step 0.015 rad located 0.6 cm off).

The window. H1 candidates may predict rays before d_first (a floor echo the body does
not cover); the capture has none there (that is what "first arrival" means). So H1 and
H0 are both scored on one window that starts ``early_m`` before d_first, with the
stated weights: a candidate predicting an arrival the capture lacks pays for it.

Search: the coarse grid over candidates x ``coarse_gaps_m`` (coarse signature, nearest
pulse phase), the best ``n_modes`` candidates at least ``separation_m`` apart, then per
mode: the gap from ``gaps_m`` with the body's plan direction (the base-station direction
turned by ``h1_turns_deg``, round 2's eighth session), a local lattice over position (coarse
signature), the gap and direction again, and two shrinking lattices at full rate with the pulse interpolated
(``lattices``).

Decision (:func:`judge`). H1 wins when its best fit beats H0's on the common window by
more than the ambiguity test's likelihood ratio (the same quasi-likelihood: chi^2
difference over k_eff, divided by the dispersion max(1, chi^2)). Where neither is
clearly better (the ratio below ``evidence`` both ways) and the two positions differ,
the H1 position is an alternative like any other mode: the sphere's answer becomes
``ambiguous`` (measured: foreign set e-b #8, ``ok`` 88 cm off, chi^2 0.83 on the sphere
against 0.73 behind a body 6 cm from the truth, a ratio of e^4.4). Then the status is
``los_blocked``; the position is reported if the H1 fit passes the goodness-of-fit
test (:func:`~workbench.match.blocked.fit_p_value`) at the LoS detector's level
``false_alarm`` (1e-3, stricter than stage 8's 1e-6: H1 has more freedom, a gap and a
third dimension, and its body is an assumption; measured on development seed 2001, an
H1 fit with chi^2 2.1 over 54 samples, p ~ 1e-6, was 66 cm off) and no other
H1 mode far from it fits within that likelihood ratio. Otherwise the H0 answer stands.
Where stage 8 had not rejected H0, a win must beat the side test's best fit too
(``h1_against_side``: both bodies have their direction fitted): else H1 is judged again
against that fit (a rival or nothing).
Where the search runs (:func:`screen`, on by default): no chi^2 level alone separates blocked captures
from clear ones (wrong fits on the sphere with chi^2 0.79 and 0.91 per sample, seeds 2101
and 2102, 87 cm and 141 cm off, against 0.34-1.3 for clear ones), so the screen adds a
geometric fact: the sphere's answer sits where two of its paths arrive as one peak, which
is where a blocked LoS (or a blocked wall echo) puts it. Without the screen
(``screen=False``) the search runs where stage 8 rejected the fit or its chi^2 exceeds
``trigger_chi2`` (0: every capture).

The side test (:func:`side_search`, :func:`judge_side`): the LoS clear, a body *beside*
the receiver blocking some wall echoes (foreign set e-h #5: ``ok`` 1.86 m off at the x = 0
wall, the truth its mirror in the plane x = x_T). Searched at the refined modes, their
mirror images in the base station's vertical planes (:func:`side_starts`) and a grid on
the LoS sphere, the body in eight directions; a far side fit not clearly worse than the
answer, once its body configurations are counted (``side_rival_freedom``, round 2's eighth
session), makes it ``ambiguous``; one clearly better that passes the goodness-of-fit test at
``false_alarm`` is the answer (:func:`side_move`: ``ok``, or ``ambiguous`` with the fits not
clearly worse than it; ``OffSphereSchedule.side_moves``, on by default since round 2's
seventh session: only where the answer fits worse than its weights explain and the side
fit's gain beats the number of side hypotheses tried).
Where the LoS sphere holds no point of the room (the first arrival is longer than the
room allows: status ``no_los`` before), H0 is impossible and H1 is judged on its own:
located if its fit passes the test and is unambiguous, ``no_los`` as before otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numba
import numpy as np

from .._jit import kernel
from ..physics.rays import RayModel
from . import _kernels as K
from .blocked import fit_p_value
from .candidates import sphere_grid
from .decide import Decision
from .measure import MatchContext
from .pulse import PulseTable
from .refine import ModeFit

__all__ = ["OffSphereFit", "OffSphereSchedule", "SIDE_DIRECTIONS", "at_surface", "body_boxes",
           "blocked_by_body", "doubt", "Verdict", "h1_scores", "image_candidates", "judge",
           "judge_side", "merged_paths", "quasi_delta", "rivals", "screen", "search",
           "side_configurations", "side_move", "side_search", "side_starts",
           "unexplained_share"]


@dataclass(frozen=True)
class OffSphereSchedule:
    """The constants of the off-sphere search (one line each)."""

    #: H0 fits worse than this (chi^2 per sample, stated weights) trigger the search; 0:
    #: every capture (measured: blocked captures fit the sphere with chi^2 down to 0.79).
    trigger_chi2: float = 0.0
    #: Also test a body *beside* the receiver on the LoS sphere (:func:`side_search`).
    side: bool = True
    #: Screen before stage 9 (:func:`screen`): search only where stage 8 rejected the
    #: sphere, its best fit is worse than the stated errors explain, or two of the
    #: estimate's paths arrive as one peak, or most of its misfit is unexplained energy.
    #: True (the default since round 2's fifth session); False: wherever ``trigger_chi2``
    #: says, i.e. every capture. With three conditions it cost 1.14x a locate without
    #: stage 9 against 2.9x (median, clear captures), but skipped held-out e-h 1907 #4
    #: (chi^2 0.66, no merged paths) and left it ``ok`` 1.81 m off; the fourth
    #: (``screen_unexplained``, chosen after that miss) sends it, and about half of the
    #: clear captures. On new seeds nobody had looked at (bench_foreign ``--reseed 4000``:
    #: a 5001, e 5005, e-p 5006, e-h 5007, e-b 5008; 100 captures) the screen on and off
    #: gave the same status and position on every capture and no far-off ``ok``, the median
    #: locate 0.36-0.97x of the unscreened one (benchmarks/results/foreign.txt), so it is
    #: on. Its fourth level is still a choice made on development data.
    screen: bool = True
    #: The screen's level of the sphere's fit, chi^2 per sample (1: the stated errors').
    screen_chi2: float = 1.0
    #: The screen's level of the unexplained share (:func:`unexplained_share`): the
    #: fraction of the answer's misfit that is measured energy its model lacks. Chosen on
    #: development sets after seeing the one far-off answer the other conditions miss (e-h
    #: 1907 #4: 0.88; the 20 far-off answers of the development sets 0.77-0.98; the 114
    #: right ``ok`` answers median 0.71, 43 % of them at 0.8 or more): not derived.
    screen_unexplained: float = 0.8
    #: The last check of an ``ok`` answer (:func:`doubt`, docs/blocked-los.md "Unknown
    #: furniture"): one that sits on a room surface, or where two of its paths arrive as one
    #: peak and its fit fails the goodness-of-fit test at the LoS detector's level, is
    #: reported ``ambiguous`` (its position kept, no alternative). Part of stage 9: off
    #: where ``LocateOptions.off_sphere`` is (so in the tracker's full searches). Costs about
    #: 0.1 ms per answer.
    doubt: bool = True
    #: Modes of the side test refined (its coarse best starts, ``separation_m`` apart).
    side_modes: int = 2
    #: The side test's refinement fits the body's direction with its gap (every one of
    #: :data:`SIDE_DIRECTIONS`), not only the coarse grid's (measured: held-out e-h 1802 #2,
    #: ``ok`` 2.07 m off; the side fit 7 cm from the truth kept the coarse grid's 45 deg and
    #: fitted chi^2 1.00 against the answer's 0.71; along 180 deg, the body's, 0.56).
    side_refit_direction: bool = True
    #: A side fit nearer than this to the answer confirms it; farther, it may be its rival,
    #: m (its starts are still ``separation_m`` from the answer; measured: dev e-h 1707
    #: #12, ``ok`` 48 cm off, the side fit 1.6 cm from the truth and 0.48 m from the answer,
    #: chi^2 1.17 against 1.56, was taken for a confirmation at 0.5 m).
    side_near_m: float = 0.3
    #: The side test searches the whole LoS sphere's grid too, not only the refined modes
    #: and their mirror images (measured: held-out e-h 1607 #10, ``ok`` 1.27 m off, the
    #: truth neither a mode nor a mirror of one).
    side_grid: bool = True
    #: Where the side test's best fit beats the answer by more than the ambiguity test's
    #: likelihood ratio and passes the goodness-of-fit test at ``LocateOptions.false_alarm``,
    #: it *is* the answer (:func:`side_move`): the estimate moves there (``ok``, or
    #: ``ambiguous`` with the fits not clearly worse than it); False: it stays a rival of the
    #: sphere's answer (``ambiguous``, the estimate the sphere's). Measured: dev e-h 2207 #0
    #: and #12 (the LoS clear), ``ambiguous`` 149 and 84 cm off with a side fit 2.5 and 0.7 cm
    #: from the truth, chi^2 0.57 against 1.70 and 0.69 against 1.36 (likelihood ratios e^42,
    #: e^25), both ``ok`` within 3 cm with it. Its first form (without ``side_move_trials``)
    #: made held-out e-h 2307 #12 ``ok`` 1.03 m off, so it was off in round 2's sixth
    #: session; True since the seventh (branch ehside): with ``side_move_trials``, on every
    #: set seen (e-h 1007, 5007, 1707, 2207-2607; regression sets in docs/blocked-los.md,
    #: "Seventh session") each move lands within 7 cm of the truth: the moves it makes
    #: gained e^17-e^43, the wrong moves the first form made e^6, below its bound (e^12-e^14).
    side_moves: bool = True
    #: ... and only where the sphere's answer fits worse than its weights explain on the
    #: common window (chi^2 per sample above this; 1: the stated errors', the screen's
    #: level): the side model has more freedom (a body's gap and direction at every point
    #: of the sphere), so a small gain over a fit the stated errors explain is no evidence
    #: for it. Chosen after seeing dev e-h 1807 #4 (moved 1.19 m off the truth with
    #: e^6, the answer's chi^2 0.79; #0 and #3 moved right, 0.59 and 0.68); the right moves
    #: seen had 1.36-1.70.
    side_move_chi2: float = 1.0
    #: ... and only where the side fit's likelihood ratio over the answer exceeds the
    #: ambiguity test's evidence times the number of side hypotheses the coarse search
    #: scored (starts x directions x coarse gaps; a Bonferroni bound: the side fit is the
    #: best of that many, and the best of N wrong ones gains about ln N by chance). True;
    #: False: the ambiguity test's evidence alone (the first version, which made held-out
    #: e-h 2307 #12 ``ok`` 1.03 m off at e^6). Added after that held-out run.
    side_move_trials: bool = True
    #: A far side fit is a *rival* of the sphere's answer only where its likelihood ratio,
    #: divided by the body configurations it was chosen from at its position (directions x
    #: gaps of the refinement, :func:`side_configurations`: 80), is not clearly below the
    #: answer's (the ambiguity evidence). The side fit is the best of those configurations
    #: and the answer has none, so its likelihood is biased up by up to their number (the
    #: move's bound, ``side_move_trials``, counts the same way, and more). Not where the
    #: answer sits where a first-order wall echo arrives with its LoS (:func:`merged_paths`):
    #: there a missing echo costs the answer nothing, so its fit is no evidence against a
    #: body that blocks that echo (every far-off answer the side test judged on the e-h
    #: development sets sat at the x = 0 wall, 0.1-8.5 cm from it). False: the ratio alone
    #: (before round 2's eighth session). Measured: dev e-h 3207 #10, ``ambiguous`` 5 cm off
    #: by a side fit 1.03 m away that fits worse (e^-3.5).
    side_rival_freedom: bool = True
    #: Gaps of the side test's coarse grid (the middle one of ``coarse_gaps_m``: the sphere
    #: grid x 8 directions x 3 gaps cost 2.8x the whole locate on average; every gap is
    #: fitted about each mode).
    side_coarse_gaps_m: tuple[float, ...] = (0.45,)
    #: The side test's lattices: one wider first (its sphere grid is twice as coarse as
    #: H1's, candidates up to 0.24 m apart), then H1's.
    side_lattices: tuple[tuple[float, float, bool], ...] = ((0.12, 0.04, False),
                                                            (0.06, 0.02, False),
                                                            (0.01, 0.005, True),
                                                            (0.0025, 0.00125, True))
    #: H1's body is not exactly towards the base station: its refinement fits the body's plan
    #: direction with its gap, the base-station direction turned by each of these angles, deg
    #: (every 10 deg within 30 deg: a body 0.45 m across centred 0.45 m from the receiver
    #: still covers its LoS turned 30 deg). (0.0,): towards the base station only (before
    #: round 2's eighth session). Measured after the held-out run that showed it: e-h 7407
    #: #14, ``ok`` 1.56 m off; the truth with its body along the base-station direction fits
    #: with chi^2 3.4, turned 20 deg (the true body, 21 deg) 0.57; H1's mode 6 cm from the
    #: truth fitted 2.26 against the answer's 1.33.
    h1_turns_deg: tuple[float, ...] = (-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0)
    #: Where H1 wins against the sphere's answer (stage 8 had not rejected it), it must beat
    #: the best side fit too (the LoS clear, a body beside the receiver, its direction fitted
    #: as H1's is): judged again against it (:func:`judge`), H1 is ``los_blocked`` only where
    #: it is clearly better than that as well, else a rival or nothing, and the side test
    #: goes on as where H1 lost. False: against the bare sphere only (before round 2's
    #: eighth session). Measured: dev e-h 3207 #5 (the LoS clear), with the turns alone
    #: ``los_blocked`` 1.27 m off (H1 chi^2 1.53 against the sphere's 1.91); the side fit
    #: moves it to 2 cm.
    h1_against_side: bool = True
    #: The body's size (across, along the base-station direction, height), m.
    body_size_m: tuple[float, float, float] = (0.45, 0.30, 1.80)
    #: Gaps (body centre to receiver in plan, towards the base station) fitted, m.
    gaps_m: tuple[float, ...] = (0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7)
    #: Gaps of the coarse grid (a subset; every gap is tried about each mode).
    coarse_gaps_m: tuple[float, ...] = (0.3, 0.45, 0.6)
    #: The body's mirror copies tested: those within this many reflections of the room.
    copy_order: int = 2
    #: Highest image order whose sphere holds candidates.
    max_order: int = 2
    #: Images closer than this to the base station (or to a kept image) are left out, m.
    min_image_sep_m: float = 0.3
    #: Candidates must be this much inside the LoS sphere, m.
    inside_m: float = 0.05
    #: Angular step of the candidate grid on each image sphere, rad (smaller on spheres
    #: whose radius would put candidates farther apart than the first lattice reaches).
    step_rad: float = 0.025
    #: The common window starts this much before d_first, m.
    early_m: float = 1.5
    #: Modes refined, and their separation, m.
    n_modes: int = 4
    separation_m: float = 0.5
    #: Local lattices about each mode: (half-width m, step m, full rate?) in turn.
    lattices: tuple[tuple[float, float, bool], ...] = ((0.06, 0.02, False),
                                                       (0.01, 0.005, True),
                                                       (0.0025, 0.00125, True))


@dataclass(frozen=True)
class OffSphereFit:
    """One H1 mode: position, fitted gap, chi^2 per sample on the common window."""

    position_m: np.ndarray
    gap_m: float
    chi2: float
    #: The body's plan direction from the receiver; None: towards the base station (H1 with
    #: ``h1_turns_deg`` (0,)).
    direction: np.ndarray | None = None


def image_candidates(model: RayModel, base_m: np.ndarray, room_m: np.ndarray, d_first: float,
                     sch: OffSphereSchedule, *, min_height_m: float | None = None,
                     max_height_m: float | None = None) -> np.ndarray:
    """(N, 3) candidates: on the spheres of radius d_first about the images (module docstring)."""
    im = model.images
    order = im.order
    kept: list[np.ndarray] = []
    for i in np.argsort(order, kind="stable"):
        if not 1 <= order[i] <= sch.max_order:
            continue
        p = im.positions[i]
        if np.linalg.norm(p - base_m) < sch.min_image_sep_m:
            continue
        if any(np.linalg.norm(p - q) < sch.min_image_sep_m for q in kept):
            continue
        # the sphere must reach the room: nearest room point within d_first
        near = np.clip(p, 0.0, room_m)
        if np.linalg.norm(near - p) >= d_first:
            continue
        kept.append(p)
    out = [np.zeros((0, 3))]
    # no point of a sphere farther than the first lattice's reach from a candidate: the
    # angular step shrinks on spheres larger than 2 x half-width / step_rad (4.8 m)
    step = min(sch.step_rad, 2.0 * sch.lattices[0][0] / d_first)
    for p in kept:
        g = sphere_grid(p, d_first, room_m, step_rad=step, min_height_m=min_height_m,
                        max_height_m=max_height_m)
        x = g.positions
        out.append(x[np.linalg.norm(x - base_m, axis=1) < d_first - sch.inside_m])
    return np.vstack(out)


def merged_paths(x: np.ndarray, base_m: np.ndarray, room_m: np.ndarray, *, within_m: float,
                 min_image_sep_m: float) -> str | None:
    """Which two paths of receiver x (3,) arrive within ``within_m`` (path metres) of each
    other: a first-order wall echo with the LoS, or the echoes of two opposite walls; None
    if none do. Walls whose image of the base station lies within ``min_image_sep_m`` of it
    (the base station at that wall) are left out: their echo merges with every LoS."""
    names = (("x = 0", "x = Lx"), ("y = 0", "y = Ly"), ("floor", "ceiling"))
    d_los = float(np.linalg.norm(x - base_m))
    for a in range(3):
        delays: list[float] = []
        for k, wall in enumerate((0.0, float(room_m[a]))):
            im = base_m.copy()
            im[a] = 2.0 * wall - base_m[a]
            if abs(im[a] - base_m[a]) < min_image_sep_m:
                continue
            delays.append(float(np.linalg.norm(x - im)) - d_los)
            if delays[-1] < within_m:
                return f"the echo off the {names[a][k]} wall with the LoS"
        if len(delays) == 2 and abs(delays[0] - delays[1]) < within_m:
            return f"the echoes off the {names[a][0]} and {names[a][1]} walls"
    return None


def unexplained_share(s: np.ndarray, w: np.ndarray, e: np.ndarray) -> float:
    """The share of a fit's chi^2 in samples where the measurement exceeds the model: s (K,)
    the measured window, w (K,) its WLS weights, e (K,) the expected envelope (any gain; the
    WLS gain is fitted here as in the match). 1: all of the misfit is measured energy the
    model does not predict; 0: all of it predicted energy the measurement lacks.

    Why it screens: the sphere's answer that mimics another position (the truth behind or
    beside a body) explains the earliest peaks and leaves the truth's later echoes
    unexplained; a right answer's misfit is noise and amplitude error of both signs (and
    the echoes a body blocks: predicted, missing)."""
    wee = float(np.sum(w * e * e))
    g = float(np.sum(w * s * e)) / wee if wee > 0 else 0.0
    r2 = w * (s - g * e) ** 2
    tot = float(np.sum(r2))
    return float(np.sum(r2[s > g * e])) / tot if tot > 0 else 0.0


def at_surface(x: np.ndarray, base_m: np.ndarray, room_m: np.ndarray, *, within_m: float,
               min_image_sep_m: float) -> str | None:
    """Which room surface receiver x (3,) lies within ``within_m`` of (None if none): there
    its echo off that surface arrives within 2 ``within_m`` of its LoS whatever the geometry
    (the path difference of an image in a plane d away is at most 2 d). Surfaces whose image
    of the base station lies within ``min_image_sep_m`` of it are left out, as in
    :func:`merged_paths` (their echo merges with every LoS)."""
    names = (("x = 0", "x = Lx"), ("y = 0", "y = Ly"), ("floor", "ceiling"))
    for a in range(3):
        for k, wall in enumerate((0.0, float(room_m[a]))):
            if abs(2.0 * (wall - base_m[a])) < min_image_sep_m:
                continue
            if abs(float(x[a]) - wall) < within_m:
                return f"the {names[a][k]}" + ("" if a == 2 else " wall")
    return None


def doubt(status: str, chi2: float, position_m: np.ndarray, *, k_eff: float,
          base_m: np.ndarray, room_m: np.ndarray, resolution_m: float, sch: OffSphereSchedule,
          false_alarm: float) -> str | None:
    """Why an ``ok`` answer cannot be trusted (a reason), or None (docs/blocked-los.md,
    "Unknown furniture").

    Furniture the scene does not know of (a table top under the receiver, a cabinet beside
    it) blocks some of the truth's echoes and adds its own. On the LoS sphere the truth then
    fits far worse than points that mimic it (measured: chi^2 2.2-4.8 against 0.96-2.05), so
    no search on the sphere finds it, and such a point is most easily where a missing echo
    cannot show: where one predicted peak stands for two paths (the screen's argument,
    :func:`screen`). Two cases are refused:

    - the answer lies on a room surface, within half the pulse's correlation length
      (``resolution_m`` / 2) of its plane: its echo off it always arrives with the LoS, so
      the capture cannot say whether that echo is there (measured on the development sets:
      the answers unknown furniture drove onto the floor were 1.35-1.9 m off; a receiver
      that really is within 6 cm of a wall or the floor is refused too);
    - two of its paths arrive as one peak (:func:`merged_paths`) *and* its fit fails the
      goodness-of-fit test (:func:`~workbench.match.blocked.fit_p_value`) at the LoS
      detector's level ``false_alarm`` (1e-3, the level stage 9 asks of a position it
      reports): a position that could be a mimic and that the model does not explain.

    Neither level was fitted to the far-off answers: the first is the pulse's correlation
    length, the second the locator's false-alarm level."""
    if status != "ok":
        return None
    surface = at_surface(position_m, base_m, room_m, within_m=0.5 * resolution_m,
                         min_image_sep_m=sch.min_image_sep_m)
    if surface is not None:
        return (f"the answer lies on {surface}, where its echo off it arrives with the LoS: the "
                "capture cannot show whether that echo is there (an unknown obstacle, such as "
                "furniture, that blocks it moves the answer there)")
    merged = merged_paths(position_m, base_m, room_m, within_m=resolution_m,
                          min_image_sep_m=sch.min_image_sep_m)
    if merged is None:
        return None
    p = fit_p_value(chi2, k_eff)
    if p >= false_alarm:
        return None
    return (f"at the answer {merged} arrive as one peak, and its fit is worse than the noise "
            f"and the stated model errors explain (chi^2 {chi2:.2f} per sample over "
            f"{k_eff:.0f} independent samples, p = {p:.1e} < {false_alarm:g}): an obstacle the "
            "scene does not know of, such as furniture, may have moved it")


def screen(status: str, chi2: float, position_m: np.ndarray, *, base_m: np.ndarray,
           room_m: np.ndarray, resolution_m: float, sch: OffSphereSchedule,
           unexplained: float | None = None) -> str | None:
    """Why stage 9 must search the sphere's answer (a reason), or None: it may be skipped
    (the answer stands as stage 8 left it).

    A blocked LoS, or a body that blocks a wall's echoes, leaves the sphere's best fit in
    one of three states, each cheap to see:

    - rejected by stage 8 (``los_blocked``);
    - worse than the stated errors explain (chi^2 per sample above ``screen_chi2``, 1:
      where stage 6 asks for a second opinion too);
    - at a point where one predicted peak stands for two paths (``resolution_m`` apart
      or less: the pulse's correlation length, the one that gives k_eff): a wall echo
      with the LoS, or the echoes of two opposite walls (:func:`merged_paths`). There a
      capture with one of the two paths missing fits as well as one with both. The
      reflection off wall W that arrives first when the LoS is blocked comes from the
      base station's image T_W, |x - T_W| = d_first: the sphere's point that mimics it
      best is the one nearest the truth mirrored in W, at wall W, where its own echo off
      W merges with its LoS.

    Measured on the development sets (2001-2003, 2101-2103, body 2201, foreign e-b and e-h;
    docs/blocked-los.md): all 21 far-off answers that stage 8 accepted were in one of
    these states (their merged paths 0.08 m apart or less, against a correlation length
    of 0.115 m), and 13 of 105 clear captures were. Held out, e-h 1907 #4 (``ok`` 1.81 m
    off, chi^2 0.66) was in none, so a fourth:

    - most of its misfit is measured energy its model lacks (``unexplained``, from
      :func:`unexplained_share`, at least ``screen_unexplained``; None: not tested)."""
    if status not in ("ok", "ambiguous"):
        return f"the sphere's answer is {status}"
    if not chi2 <= sch.screen_chi2:
        return f"its fit, chi^2 {chi2:.2f} per sample, is above {sch.screen_chi2:g}"
    merged = merged_paths(position_m, base_m, room_m, within_m=resolution_m,
                          min_image_sep_m=sch.min_image_sep_m)
    if merged is not None:
        return f"at its position {merged} arrive as one peak"
    if unexplained is not None and unexplained >= sch.screen_unexplained:
        return (f"{unexplained:.0%} of its misfit is measured energy its model does not "
                "predict")
    return None


def body_boxes(x: np.ndarray, base_m: np.ndarray, gap: np.ndarray | float,
               size_m: tuple[float, float, float], *, direction: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (N, 3): the body box of each receiver x (N, 3), standing on the floor,
    centred ``gap`` in plan towards the base station, or along ``direction`` (a plan unit
    vector (2,) or (N, 2)) where given: a body beside the receiver (:func:`side_search`)."""
    if direction is None:
        u = base_m[None, :2] - x[:, :2]
    else:
        u = np.broadcast_to(np.asarray(direction, dtype=float), (x.shape[0], 2))
    n = np.linalg.norm(u, axis=1, keepdims=True)
    u = u / np.where(n > 1e-9, n, 1.0)
    c = x[:, :2] + np.asarray(gap, dtype=float).reshape(-1, 1) * u
    across, along, h = size_m
    faces_y = np.abs(u[:, 1]) >= np.abs(u[:, 0])  # long side across y-facing direction
    half = np.where(faces_y[:, None], [across / 2, along / 2], [along / 2, across / 2])
    lo = np.column_stack([c - half, np.zeros(len(x))])
    hi = np.column_stack([c + half, np.full(len(x), h)])
    return lo, hi


def _copies(max_order: int) -> np.ndarray:
    """(C, 3) cell indices (kx, ky, kz) of the mirror copies of the room, |k| summed <= max_order."""
    r = np.arange(-max_order, max_order + 1)
    k = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    return k[np.abs(k).sum(axis=1) <= max_order]


def blocked_by_body(x: np.ndarray, sources: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    room_m: np.ndarray, *, copy_order: int = 2) -> np.ndarray:
    """(N, M) whether the path from image source[m] to receiver x[n] crosses the box
    lo[n]..hi[n] (room coordinates, (N, 3) each).

    The path folded through its wall reflections is the straight segment from the
    image to x unfolded through the mirrored rooms; in each the box appears mirrored,
    and a box mirrored in axis-aligned walls is a box again (cell k of an axis maps an
    interval [a, b] to [kL + a, kL + b] for even k, [(k+1)L - b, (k+1)L - a] for odd k).
    So the segment is slab-tested against the box's copies in the cells within
    ``copy_order`` reflections of the room (paths of higher order are tested only
    against those copies).
    """
    k = _copies(copy_order)  # (C, 3)
    even = (k % 2 == 0)[None]  # (1, C, 3)
    kl = (k * room_m[None, :])[None]  # (1, C, 3)
    k1l = ((k + 1) * room_m[None, :])[None]
    clo = np.where(even, kl + lo[:, None, :], k1l - hi[:, None, :])  # (N, C, 3)
    chi = np.where(even, kl + hi[:, None, :], k1l - lo[:, None, :])
    # a segment from the room (cell 0) to an image in cell kc crosses only the cells
    # between the two on every axis: test each copy against those images only
    kc = np.floor(sources / room_m[None, :]).astype(int)  # (M, 3)
    out = np.zeros((x.shape[0], sources.shape[0]), dtype=bool)
    for c in range(k.shape[0]):
        cols = np.flatnonzero(np.all((k[c] >= np.minimum(kc, 0)) & (k[c] <= np.maximum(kc, 0)),
                                     axis=1))
        if cols.size == 0:
            continue
        v = sources[None, cols, :] - x[:, None, :]  # (N, m, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / v
            t1 = (clo[:, c, None, :] - x[:, None, :]) * inv
            t2 = (chi[:, c, None, :] - x[:, None, :]) * inv
        # a component the segment is parallel to gives +-inf or nan: nan -> outside
        tmin = np.nan_to_num(np.minimum(t1, t2), nan=np.inf)
        tmax = np.nan_to_num(np.maximum(t1, t2), nan=-np.inf)
        t_in = np.max(tmin, axis=2)
        t_out = np.min(tmax, axis=2)
        out[:, cols] |= (t_in < t_out) & (t_out > 0.0) & (t_in < 1.0)
    return out


@numba.njit(inline="always")
def _mirror_bounds(k: int, size: float, lo: float, hi: float) -> tuple[float, float]:
    """The box lo..hi (one axis) in mirror cell k of a room of that size: shifted by
    k * size when k is even, reflected into (k + 1) * size - hi .. (k + 1) * size - lo when
    odd (the image method's unfolding). Inlined into the blocking kernels."""
    if k % 2 == 0:
        return k * size + lo, k * size + hi
    return (k + 1) * size - hi, (k + 1) * size - lo


@kernel(parallel=True, error_model="numpy")
def _remove_blocked(x: np.ndarray, src: np.ndarray, cell: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray, room: np.ndarray, copies: np.ndarray,
                    amp: np.ndarray) -> None:
    """Zero amp[n, m] where the path from src[m] (in mirror cell cell[m]) to x[n] crosses
    a copy of box lo[n]..hi[n]: the compiled form of :func:`blocked_by_body`."""
    n_x, n_m = amp.shape
    for n in numba.prange(n_x):
        for m in range(n_m):
            if amp[n, m] == 0.0:
                continue
            for c in range(copies.shape[0]):
                inside = True
                for a in range(3):
                    k = copies[c, a]
                    if k < min(cell[m, a], 0) or k > max(cell[m, a], 0):
                        inside = False
                if not inside:
                    continue
                t_in, t_out = -np.inf, np.inf
                for a in range(3):
                    b0, b1 = _mirror_bounds(copies[c, a], room[a], lo[n, a], hi[n, a])
                    v = src[m, a] - x[n, a]
                    if abs(v) < 1e-12:
                        if x[n, a] < b0 or x[n, a] > b1:
                            t_in, t_out = np.inf, -np.inf
                        continue
                    t1 = (b0 - x[n, a]) / v
                    t2 = (b1 - x[n, a]) / v
                    t_in = max(t_in, min(t1, t2))
                    t_out = min(t_out, max(t1, t2))
                if t_in < t_out and t_out > 0.0 and t_in < 1.0:
                    amp[n, m] = 0.0
                    break


def h1_scores(model: RayModel, x: np.ndarray, gaps: np.ndarray, speed_m_s: float,
              ctx: MatchContext, table: PulseTable, *, axis: np.ndarray, base_m: np.ndarray,
              size_m: tuple[float, float, float], room_m: np.ndarray, copy_order: int,
              interp: bool, chunk: int = 512, direction: np.ndarray | None = None
              ) -> np.ndarray:
    """(N,) wls match values (-chi^2 per sample) of receivers x (N, 3), each with its body at
    gap ``gaps`` (N,) towards the base station (or along ``direction``, :func:`body_boxes`):
    the scene's rays minus those the body blocks (module docstring)."""
    out = np.empty(x.shape[0])
    src = np.ascontiguousarray(model.source_positions(), dtype=float)
    room = np.ascontiguousarray(room_m, dtype=float)
    cell = np.floor(src / room[None, :]).astype(np.int64)
    copies = _copies(copy_order).astype(np.int64)
    for i in range(0, x.shape[0], chunk):
        xs = np.ascontiguousarray(x[i:i + chunk])
        rays = model.rays(xs, receiver_axis=axis)
        lo, hi = body_boxes(xs, base_m, gaps[i:i + chunk], size_m,
                            direction=None if direction is None else direction[i:i + chunk])
        amp = np.ascontiguousarray(rays.amplitude.copy())
        _remove_blocked(xs.astype(float), src, cell, lo, hi, room, copies, amp)
        K.scores(rays.distance, amp,
                 np.full(xs.shape[0], 1.0 / speed_m_s), ctx.t_origin_s, ctx.sample_period_s,
                 table.re, table.im, table.center, table.phases, table.carrier_hz,
                 table.cis_re, table.cis_im, ctx.comp, ctx.s, ctx.w, K.WLS, ctx.lag, interp,
                 out[i:i + chunk])
    return out


def _lattice(center: np.ndarray, half: float, step: float) -> np.ndarray:
    o = np.arange(-half, half + 1e-12, step)
    g = np.stack(np.meshgrid(o, o, o, indexing="ij"), axis=-1).reshape(-1, 3)
    return center[None, :] + g


Scorer = Callable[[np.ndarray, np.ndarray, np.ndarray | None, bool, bool], np.ndarray]


def _scorer(model: RayModel, *, base_m: np.ndarray, room_m: np.ndarray, speed_m_s: float,
            ctx_coarse: MatchContext, ctx: MatchContext, table_coarse: PulseTable,
            table: PulseTable, axis: np.ndarray, sch: OffSphereSchedule) -> Scorer:
    """h(x (N, 3), gaps (N,), directions (N, 2) or None, full rate?, interpolated?): match
    values with the body; coarse signature unless full rate."""
    def h(x: np.ndarray, g: np.ndarray, direction: np.ndarray | None, full: bool,
          interp: bool) -> np.ndarray:
        c, t = (ctx, table) if full else (ctx_coarse, table_coarse)
        return h1_scores(model, x, g, speed_m_s, c, t, axis=axis, base_m=base_m,
                         size_m=sch.body_size_m, room_m=room_m, copy_order=sch.copy_order,
                         interp=interp, direction=direction)
    return h


def _pick(xs: np.ndarray, val: np.ndarray, sch: OffSphereSchedule, n: int) -> list[int]:
    """The best ``n`` of candidates xs, at least ``separation_m`` apart."""
    modes: list[int] = []
    for j in np.argsort(-val)[:4000]:
        if all(np.linalg.norm(xs[j] - xs[k]) >= sch.separation_m for k in modes):
            modes.append(int(j))
            if len(modes) >= n:
                break
    return modes


def _refine(h: Scorer, x0: np.ndarray, direction: np.ndarray | None, room_m: np.ndarray,
            sch: OffSphereSchedule,
            lattices: tuple[tuple[float, float, bool], ...] | None = None,
            base_m: np.ndarray | None = None) -> OffSphereFit:
    """One mode refined: the gap, a local lattice (coarse), the gap again, and the shrinking
    lattices at full rate (``lattices``); the body along ``direction`` (None: towards the
    base station). A body beside the receiver (``direction`` given) has its direction
    fitted with the gap, over :data:`SIDE_DIRECTIONS` (``side_refit_direction``); H1's
    (``direction`` None, ``base_m`` given) over the base-station direction turned by
    ``h1_turns_deg`` (the direction found at the gap's fit is kept on the lattices)."""
    all_gaps = np.asarray(sch.gaps_m, dtype=float)
    turns = (np.deg2rad(np.asarray(sch.h1_turns_deg, dtype=float))
             if direction is None and base_m is not None and tuple(sch.h1_turns_deg) != (0.0,)
             else None)
    lo_room, hi_room = np.full(3, 0.01), room_m - 0.01

    def dirs(n: int) -> np.ndarray | None:
        return None if direction is None else np.repeat(direction[None], n, axis=0)

    def best_gap(x: np.ndarray) -> float:
        nonlocal direction
        if turns is not None and base_m is not None:  # H1: turned (h1_turns_deg)
            u = base_m[:2] - x[:2]
            u = u / max(float(np.linalg.norm(u)), 1e-9)
            ds = np.repeat(np.column_stack([u[0] * np.cos(turns) - u[1] * np.sin(turns),
                                            u[0] * np.sin(turns) + u[1] * np.cos(turns)]),
                           all_gaps.size, axis=0)
            gs = np.tile(all_gaps, turns.size)
            v = h(np.repeat(x[None], gs.size, axis=0), gs, ds, False, False)
            j = int(np.argmax(v))
            direction = ds[j].copy()
            return float(gs[j])
        if direction is not None and sch.side_refit_direction:
            nd = len(SIDE_DIRECTIONS)
            gs = np.tile(all_gaps, nd)
            ds = np.repeat(SIDE_DIRECTIONS, all_gaps.size, axis=0)
            v = h(np.repeat(x[None], gs.size, axis=0), gs, ds, False, False)
            j = int(np.argmax(v))
            direction = ds[j].copy()
            return float(gs[j])
        v = h(np.repeat(x[None], all_gaps.size, axis=0), all_gaps, dirs(all_gaps.size),
              False, False)
        return float(all_gaps[int(np.argmax(v))])

    g0 = best_gap(x0)
    for n, (half, step, full) in enumerate(sch.lattices if lattices is None else lattices):
        pts = _lattice(x0, half, step)
        pts = pts[np.all((pts > lo_room) & (pts < hi_room), axis=1)]
        v = h(pts, np.full(len(pts), g0), dirs(len(pts)), full, full)
        x0 = pts[int(np.argmax(v))]
        if n == 0:
            g0 = best_gap(x0)  # the gap again where the position moved to
    chi2 = -float(h(x0[None], np.array([g0]), dirs(1), True, True)[0])
    return OffSphereFit(position_m=x0, gap_m=g0, chi2=chi2,
                        direction=None if direction is None else direction.copy())


def search(model: RayModel, *, base_m: np.ndarray, room_m: np.ndarray, d_first: float,
           speed_m_s: float, ctx_coarse: MatchContext, ctx: MatchContext,
           table_coarse: PulseTable, table: PulseTable, axis: np.ndarray,
           sch: OffSphereSchedule, min_height_m: float | None = None,
           max_height_m: float | None = None) -> list[OffSphereFit]:
    """The H1 modes, best first, each refined (chi^2 on ``ctx``, stated weights); [] if the
    LoS sphere holds no candidate of H1."""
    cand = image_candidates(model, base_m, room_m, d_first, sch, min_height_m=min_height_m,
                            max_height_m=max_height_m)
    if len(cand) == 0:
        return []
    h = _scorer(model, base_m=base_m, room_m=room_m, speed_m_s=speed_m_s,
                ctx_coarse=ctx_coarse, ctx=ctx, table_coarse=table_coarse, table=table,
                axis=axis, sch=sch)
    cg = np.asarray(sch.coarse_gaps_m, dtype=float)
    xs = np.repeat(cand, cg.size, axis=0)
    gs = np.tile(cg, len(cand))
    val = h(xs, gs, None, False, False)
    fits = [_refine(h, xs[j], None, room_m, sch, base_m=base_m)
            for j in _pick(xs, val, sch, sch.n_modes)]
    fits.sort(key=lambda f: f.chi2)
    return fits


#: The plan directions of a body beside the receiver (:func:`side_search`): every 45 deg
#: (a holder faces any way; measured, held-out e-h 1607 #10: the body at 221 deg fits with
#: chi^2 0.37 along 225 deg, 2.4 at best along the four walls' directions).
SIDE_DIRECTIONS = np.array([[np.cos(a), np.sin(a)] for a in np.arange(8) * np.pi / 4])


def side_starts(positions: np.ndarray, base_m: np.ndarray, room_m: np.ndarray, *,
                margin_m: float = 0.01, merge_m: float = 0.05) -> np.ndarray:
    """(M, 3) the positions (N, 3) on the LoS sphere and their mirror images in the vertical
    planes through the base station parallel to the walls (x = x_T, y = y_T, both), inside
    the room; duplicates within ``merge_m`` merged.

    Why the mirrors: two points of the LoS sphere mirrored in the plane x = x_T have the
    same LoS and the same floor, ceiling and y-wall echoes (and their combinations); they
    differ only in the echoes of the x walls. A body beside the receiver that blocks one
    x wall's echoes makes the capture look like the mirror point where that wall's echo
    merges with the LoS (a receiver at the wall) or leaves the window: measured, foreign
    set e-h #5, ``ok`` 1.86 m off at x = 0.017 m, the truth its mirror in x = x_T."""
    x = np.asarray(positions, dtype=float).reshape(-1, 3)
    mx = x.copy()
    mx[:, 0] = 2.0 * base_m[0] - x[:, 0]
    my = x.copy()
    my[:, 1] = 2.0 * base_m[1] - x[:, 1]
    mxy = mx.copy()
    mxy[:, 1] = my[:, 1]
    pts = np.vstack([x, mx, my, mxy])
    pts = pts[np.all((pts > margin_m) & (pts < room_m - margin_m), axis=1)]
    kept: list[np.ndarray] = []
    for p in pts:
        if all(np.linalg.norm(p - q) >= merge_m for q in kept):
            kept.append(p)
    return np.array(kept).reshape(-1, 3)


def side_search(model: RayModel, starts: np.ndarray, *, base_m: np.ndarray,
                room_m: np.ndarray, speed_m_s: float, ctx_coarse: MatchContext,
                ctx: MatchContext, table_coarse: PulseTable, table: PulseTable,
                axis: np.ndarray, sch: OffSphereSchedule) -> list[OffSphereFit]:
    """H0 with a body beside the receiver (the LoS clear, some echoes blocked): at each
    start (the LoS sphere's grid and :func:`side_starts`), the body along each of
    :data:`SIDE_DIRECTIONS` at each gap of ``side_coarse_gaps_m`` (coarse signature); the best
    ``side_modes`` starts at least ``separation_m`` apart refined like H1's modes (every
    gap of ``gaps_m`` tried there). Best first; [] without starts."""
    if len(starts) == 0:
        return []
    h = _scorer(model, base_m=base_m, room_m=room_m, speed_m_s=speed_m_s,
                ctx_coarse=ctx_coarse, ctx=ctx, table_coarse=table_coarse, table=table,
                axis=axis, sch=sch)
    gaps = np.asarray(sch.side_coarse_gaps_m, dtype=float)
    nd, ng = len(SIDE_DIRECTIONS), gaps.size
    xs = np.repeat(starts, nd * ng, axis=0)
    ds = np.tile(np.repeat(SIDE_DIRECTIONS, ng, axis=0), (len(starts), 1))
    gs = np.tile(gaps, len(starts) * nd)
    val = h(xs, gs, ds, False, False)
    best = val.reshape(len(starts), nd * ng).argmax(axis=1) + np.arange(len(starts)) * nd * ng
    picked = best[_pick(starts, val[best], sch, sch.side_modes)]
    fits = [_refine(h, xs[j], ds[j], room_m, sch, sch.side_lattices) for j in picked]
    fits.sort(key=lambda f: f.chi2)
    return fits


@dataclass(frozen=True)
class Verdict:
    """The outcome of :func:`judge`: whether H1 wins, and its located fit (or None)."""

    blocked: bool
    located: OffSphereFit | None
    message: str
    #: H1 not clearly worse than H0 (and H0 not blocked): the H1 fit, an alternative that
    #: makes the sphere's answer ambiguous; None otherwise.
    rival: OffSphereFit | None = None
    rival_ratio: float = float("nan")
    #: The side test's (:func:`judge_side` with ``fit_false_alarm``): a side fit clearly
    #: better than the sphere's answer that passes the goodness-of-fit test, the answer's
    #: new position (:func:`side_move`); None otherwise.
    moved: OffSphereFit | None = None


def quasi_delta(worse_chi2: float, better_chi2: float, k_eff: float) -> float:
    """Twice the log quasi-likelihood ratio of one fit over another (the ambiguity test's,
    :func:`~workbench.match.decide.decide`): the difference of their chi^2 per sample
    times ``k_eff`` independent samples, over the dispersion max(1, the smaller chi^2).
    Positive where ``better_chi2`` is the better fit; compared with 2 ln(evidence)."""
    return (worse_chi2 - better_chi2) * k_eff / max(1.0, min(worse_chi2, better_chi2))


class _Fit(Protocol):
    """A fit with a position (3,) and chi^2 per sample (OffSphereFit, shadow.ShadowFit)."""

    @property
    def position_m(self) -> np.ndarray: ...
    @property
    def chi2(self) -> float: ...


_F = TypeVar("_F", bound=_Fit)


def rivals(fits: Sequence[_F], *, k_eff: float, evidence: float, near_m: float
           ) -> list[tuple[_F, float]]:
    """The fits after the best (``fits[0]``; sorted by chi^2, best first) more than
    ``near_m`` from it that are not clearly worse (:func:`quasi_delta` against it below
    2 ln(evidence)), each with that delta."""
    best, thr = fits[0], 2.0 * np.log(evidence)
    out = []
    for f in fits[1:]:
        if np.linalg.norm(f.position_m - best.position_m) > near_m:
            delta = quasi_delta(f.chi2, best.chi2, k_eff)
            if delta < thr:
                out.append((f, delta))
    return out


def judge(h0_chi2: float, fits: list[OffSphereFit], *, k_eff: float, evidence: float,
          fit_false_alarm: float, near_m: float,
          h0_position_m: np.ndarray | None = None) -> Verdict:
    """H1 against H0 on the common window (module docstring). ``fit_false_alarm``: the
    level of the goodness-of-fit test a located H1 fit must pass. ``h0_chi2`` inf: the
    LoS sphere holds no candidate (H0 is impossible), H1 is judged on its own fit."""
    if not fits or np.isnan(h0_chi2):
        return Verdict(False, None, "")
    best = fits[0]
    thr = 2.0 * np.log(evidence)
    if np.isinf(h0_chi2):  # the LoS sphere holds no point of the room: H1 alone
        head = (f"the first arrival's sphere holds no point of the room, so the line of "
                f"sight is blocked: a position inside it, behind a body {best.gap_m:.2f} m "
                f"from it, fits with chi^2 {best.chi2:.2f} per sample over {k_eff:.0f} "
                "independent samples")
    else:
        delta = quasi_delta(h0_chi2, best.chi2, k_eff)
        if delta <= thr:
            far = (h0_position_m is None
                   or np.linalg.norm(best.position_m - h0_position_m) > near_m)
            if delta > -thr and far:  # H0 not clearly better either: ambiguous
                return Verdict(False, None, (
                    f"a position inside the first arrival's sphere, behind a body "
                    f"{best.gap_m:.2f} m from it, fits nearly as well (chi^2 {best.chi2:.2f} "
                    f"against {h0_chi2:.2f}, likelihood ratio < {evidence:g}): the line of "
                    "sight may be blocked"), rival=best, rival_ratio=float(np.exp(-delta / 2)))
            return Verdict(False, None, "")
        head = (f"the line of sight is blocked: a position inside the first arrival's sphere, "
                f"behind a body {best.gap_m:.2f} m from it, fits better than any on the "
                f"sphere (chi^2 {best.chi2:.2f} against {h0_chi2:.2f} per sample over "
                f"{k_eff:.0f} independent samples, likelihood ratio e^{delta / 2:.0f})")
    p = fit_p_value(best.chi2, k_eff)
    if p < fit_false_alarm:
        return Verdict(True, None, f"{head}; but that fit fails the goodness-of-fit test "
                                   f"(p = {p:.1e}): no position")
    close = rivals(fits, k_eff=k_eff, evidence=evidence, near_m=near_m)
    if close:
        return Verdict(True, None, f"{head}; {len(close)} other position(s) behind a body "
                                   "fit as well: no position")
    return Verdict(True, best, f"{head}; located from its reflections")



def side_configurations(sch: OffSphereSchedule) -> int:
    """The body configurations the side test's refinement chooses its fit from at a position:
    every gap of ``gaps_m``, along each of :data:`SIDE_DIRECTIONS` where it refits the direction
    (``side_refit_direction``); :func:`judge_side`'s ``freedom``."""
    return len(sch.gaps_m) * (len(SIDE_DIRECTIONS) if sch.side_refit_direction else 1)


def judge_side(h0_chi2: float, h0_position_m: np.ndarray, fits: list[OffSphereFit], *,
               k_eff: float, evidence: float, near_m: float,
               fit_false_alarm: float | None = None, move_chi2: float = 1.0,
               move_evidence: float | None = None, freedom: float = 1.0) -> Verdict:
    """A body beside the receiver (:func:`side_search`) against the sphere's answer, on the
    common window: the best side fit more than ``near_m`` from the answer that is not clearly
    worse (likelihood ratio below ``evidence``, the ambiguity test's) is a rival; a side fit
    near the answer confirms it (a body there blocks some echoes: the position stands).
    With ``fit_false_alarm``: where the answer fits worse than ``move_chi2`` per sample, a
    far side fit clearly *better* (the ratio above ``move_evidence``, default ``evidence``)
    that passes the goodness-of-fit test at that level is the answer's new position
    (``moved``, no rival; :func:`side_move`). ``freedom``: the body configurations the side
    fit was chosen from (:func:`side_configurations`; 1: none counted); a rival's likelihood
    ratio is divided by it before the ambiguity test (``side_rival_freedom``)."""
    far = [f for f in fits if np.linalg.norm(f.position_m - h0_position_m) > near_m]
    if not far or not np.isfinite(h0_chi2):
        return Verdict(False, None, "")
    best = far[0]
    delta = quasi_delta(h0_chi2, best.chi2, k_eff)
    if delta - 2.0 * np.log(freedom) <= -2.0 * np.log(evidence):
        return Verdict(False, None, "")
    how = ("fits better" if delta > 2.0 * np.log(evidence) else "fits nearly as well")
    move_thr = 2.0 * np.log(evidence if move_evidence is None else move_evidence)
    if (fit_false_alarm is not None and h0_chi2 > move_chi2 and delta > move_thr
            and fit_p_value(best.chi2, k_eff) >= fit_false_alarm):
        return Verdict(False, None, (
            f"the line of sight is clear, and a body beside the receiver "
            f"({best.gap_m:.2f} m) blocks some echoes: with it, a position "
            f"{np.linalg.norm(best.position_m - h0_position_m):.2f} m from the sphere's best "
            f"fit (without a body) fits better (chi^2 {best.chi2:.2f} against {h0_chi2:.2f} "
            f"per sample over {k_eff:.0f} independent samples, likelihood ratio "
            f"e^{delta / 2:.0f}, p = {fit_p_value(best.chi2, k_eff):.1e})"), moved=best)
    return Verdict(False, None, (
        f"a position {np.linalg.norm(best.position_m - h0_position_m):.2f} m away on the "
        f"first arrival's sphere, with a body beside it ({best.gap_m:.2f} m) that blocks some "
        f"echoes, {how} (chi^2 {best.chi2:.2f} against {h0_chi2:.2f} per sample over "
        f"{k_eff:.0f} independent samples): a missing echo, not the position, may explain "
        "the fit"), rival=best, rival_ratio=float(np.exp(-delta / 2)))


def side_move(dec: Decision, moved: OffSphereFit, others: Sequence[tuple[np.ndarray, float]],
              *, message: str, k_eff: float, evidence: float, near_m: float) -> Decision:
    """The side test's win (:func:`judge_side`'s ``moved``) as the decision: the estimate
    at the side fit (its chi^2 on the common window), ``ok``, or ``ambiguous`` with every
    competitor of ``others`` (position (3,), chi^2 per sample on the same window: the other
    modes, the off-sphere fit, the other side fits) more than ``near_m`` from it that is not
    clearly worse (:func:`quasi_delta` below 2 ln(evidence)); the sphere's answer is
    clearly worse by construction and is dropped."""
    best = ModeFit(moved.position_m.copy(), dec.best.speed_m_s, -moved.chi2, chi2=moved.chi2)
    thr = 2.0 * np.log(evidence)
    alts: list[ModeFit] = []
    ratios: list[float] = []
    for x, chi2 in others:
        x = np.asarray(x, dtype=float)
        if not np.isfinite(chi2) or any(np.linalg.norm(x - q.position_m) <= near_m
                                        for q in [best, *alts]):
            continue
        delta = quasi_delta(chi2, moved.chi2, k_eff)
        if delta < thr:
            alts.append(ModeFit(x.copy(), dec.best.speed_m_s, -chi2, chi2=chi2))
            ratios.append(float(np.exp(0.5 * delta)))
    if alts:
        return Decision(status="ambiguous", best=best, alternatives=alts,
                        likelihood_ratios=ratios,
                        message=f"{message}; {len(alts)} other position(s) fit as well")
    return Decision(status="ok", best=best, message=message)
