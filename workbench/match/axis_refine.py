"""Stages 4-6 of the locator with the receiver axis fitted: the 5-D search.

With an axis prior that is not a fixed axis (:class:`~.orientation.AxisPrior`:
the scene's ``axis_spread_deg``, or an IMU orientation), every pose has two
more parameters, the axis angles. They go into the search where they change
the answer:

* **Grid** (:func:`grid_with_axes`): for a cone wider than
  :data:`AxisSchedule.grid_step_deg`, the candidates are matched at the cone's
  axes that far apart (22 for the whole sphere), each value less the prior's
  penalty; for a narrower cone, at its centre, and the best of them again on
  a ring of axes inside the cone. A candidate keeps its best axis; the grid
  only ranks, and the modes are then refined with their own axes.
* **First scans** (:func:`first_stage`): at each mode, the scan on the LoS
  sphere with the mode's axis, then the best axis at the scan's point over a
  cover of the cone a few degrees apart (:func:`~.orientation.best_axis`) and
  a local search in its tangent plane (:func:`~.orientation.refine_axis`),
  then the scan again with that axis; the position and the axis are
  alternated ``rounds`` times (the position's landscape moves with the axis).
* **Fine scans and polish** (:func:`finish`): with the mode's axis, then the
  axis's local search at the polished point, and the polish again where the
  axis moved.
* **Decision**: every mode is judged by its fit plus its axis's prior penalty
  (a posterior, in the units of the ambiguity test); the axis's uncertainty
  comes from the curvature of that posterior along the two axis angles
  (:func:`~.orientation.axis_uncertainty`).

The stages themselves (:mod:`.refine`, :mod:`.polish`) are the known-axis
ones, called with the mode's axis in their :class:`~.refine.Problem`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..physics.orientation import angle_deg, tilt
from .candidates import SphereGrid
from .grid import grid_match
from .measure import MatchContext
from .modes import Mirror
from .orientation import AxisPrior, AxisScore, axis_hypotheses, best_axis, refine_axis
from .polish import model_error_scales, polish
from .pulse import PulseTable
from .refine import ModeFit, Problem, fine_scans, first_scan, with_chi2
from .score import scores

__all__ = ["AxisSchedule", "AxisFit", "grid_with_axes", "first_stage", "finish",
           "refine_modes_axis", "axis_score"]


@dataclass(frozen=True)
class AxisSchedule:
    """Named constants of the axis search."""

    #: Spacing of the grid's axis hypotheses, degrees: a cone narrower than this
    #: is matched at its centre only (the grid ranks, the refinement fits).
    grid_step_deg: float = 45.0
    #: A cone narrower than ``grid_step_deg``: its grid's best candidates at the
    #: centre (this fraction of them, at least ``rescore_min``) are matched again
    #: at ``ring_axes`` axes tilted by ``ring_fraction`` of the spread, and keep
    #: their best value. (With the centre only, the true region of a receiver
    #: tilted 27 degrees was not among the modes.)
    rescore_fraction: float = 0.12
    #: ... at least this many candidates ...
    rescore_min: int = 300
    #: ... at this many axes of a ring ...
    ring_axes: int = 6
    #: ... tilted by this fraction of the cone's half-angle.
    ring_fraction: float = 0.67
    #: Modes refined beyond those of a known axis (the grid ranks less well with
    #: a wrong axis).
    extra_modes: int = 0
    #: Spacing of the cover searched at each mode's first-scan point, degrees.
    cover_step_deg: float = 6.0
    #: ... for the whole sphere (an unknown axis), degrees.
    cover_step_wide_deg: float = 10.0
    #: The first scan repeated with a mode's new axis covers +- this many grid
    #: steps about the first one's point (the first covers the schedule's
    #: ``narrow_span_steps``, 0.75).
    rescan_span_steps: float = 0.4
    #: Alternations of axis search and first scan per mode (then the axis's local
    #: search once more at the last scan's point).
    rounds: int = 1
    #: The local axis search starts with this step, degrees ...
    local_step_deg: float = 3.0
    #: ... and stops below this one (in the first stage; the final search goes to
    #: an eighth of it).
    local_min_step_deg: float = 1.0
    #: Modes whose first-stage posterior is worse than the best one's by more than
    #: this (chi^2 over the independent samples, scaled by the dispersion) get no
    #: fine scans and polish: a likelihood ratio of e^-100 is not a candidate.
    prune_chi2: float = 200.0
    #: After the polish: the local axis search's first step, degrees.
    final_step_deg: float = 1.0
    #: The polish is repeated where the axis moved more than this, degrees.
    repolish_deg: float = 0.2


@dataclass(frozen=True)
class AxisFit:
    """A mode's fit and its axis: ``chi2`` of ``fit`` is the fit's alone (per
    sample); :attr:`posterior` adds the prior's penalty per independent sample."""

    fit: ModeFit
    axis: np.ndarray
    penalty: float = 0.0  # the prior's chi^2 at the axis (total, not per sample)
    k_eff: float = 1.0

    @property
    def posterior(self) -> float:
        return float(self.fit.chi2 + self.penalty / self.k_eff)


def axis_score(problem: Problem, ctx: MatchContext, x: np.ndarray, c: float, *,
               interp: bool, full_rate: bool = False) -> AxisScore:
    """Match values at the position x and speed c as a function of axes (A, 3).

    ``ctx`` is a coarse context (the scans' and the polish's), or the full-rate
    one with ``full_rate=True``.
    """
    table = problem.pulses.table if full_rate else problem.pulses.coarse_table

    def score(axes: np.ndarray) -> np.ndarray:
        out = np.empty(len(axes))
        for i in range(0, len(axes), 2048):
            a = np.ascontiguousarray(axes[i:i + 2048])
            out[i:i + len(a)] = _scores(problem, np.repeat(x[None, :], len(a), axis=0),
                                        np.full(len(a), c), ctx, table, a, interp)
        return out

    return score


def _scores(problem: Problem, x: np.ndarray, c: np.ndarray, ctx: MatchContext,
            table: PulseTable, axes: np.ndarray, interp: bool) -> np.ndarray:
    # one chunk: the axes (A, 3) go with the positions (A, 3)
    return scores(problem.model, x, c, ctx, table, problem.metric, axis=axes, interp=interp,
                  chunk=max(len(x), 1))


def grid_with_axes(problem: Problem, ctx_coarse: MatchContext, grid: SphereGrid,
                   prior: AxisPrior, k_eff: float, schedule: AxisSchedule
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(N,) grid match values, each the best over the grid's axis hypotheses less the
    prior's penalty, and (N, 3) the axis each candidate took."""
    if prior.reach_deg < schedule.grid_step_deg:
        return _grid_narrow(problem, ctx_coarse, grid, prior, k_eff, schedule)
    axes = axis_hypotheses(prior, schedule.grid_step_deg)
    best = np.full(len(grid), -np.inf)
    which = np.zeros(len(grid), dtype=int)
    for h, v in enumerate(axes):
        m = grid_match(dataclasses.replace(problem, axis=v), ctx_coarse, grid)
        m = m - float(prior.penalty(v)) / k_eff
        better = m > best
        best[better] = m[better]
        which[better] = h
    return best, axes[which]


def _grid_narrow(problem: Problem, ctx_coarse: MatchContext, grid: SphereGrid,
                 prior: AxisPrior, k_eff: float, schedule: AxisSchedule
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A narrow cone's grid: every candidate at the centre, the best again on a ring."""
    centre = prior.axis
    match = grid_match(dataclasses.replace(problem, axis=centre), ctx_coarse, grid)
    axes = np.broadcast_to(centre, (len(grid), 3)).copy()
    n_top = min(len(grid), max(schedule.rescore_min, int(schedule.rescore_fraction * len(grid))))
    if prior.reach_deg <= 0 or schedule.ring_axes < 1 or n_top == 0:
        return match, axes
    top = np.argsort(-match)[:n_top]
    ring = tilt(centre, np.full(schedule.ring_axes, schedule.ring_fraction * prior.reach_deg),
                2 * np.pi * np.arange(schedule.ring_axes) / schedule.ring_axes)
    c0 = problem.model.speed_m_s
    pts = grid.positions[top]
    for v in ring:
        m = scores(problem.model, pts, np.full(len(pts), c0), ctx_coarse,
                   problem.pulses.coarse_table, problem.metric, axis=v, interp=False)
        m = m - float(prior.penalty(v)) / k_eff
        better = m > match[top]
        match[top[better]] = m[better]
        axes[top[better]] = v
    return match, axes


def _cover_step(prior: AxisPrior, schedule: AxisSchedule) -> float:
    return schedule.cover_step_wide_deg if prior.reach_deg > 90.0 else schedule.cover_step_deg


def first_stage(problem: Problem, ctx_coarse: MatchContext, x0: np.ndarray, axis0: np.ndarray,
                prior: AxisPrior, k_eff: float, schedule: AxisSchedule, *,
                start: Literal["narrow", "wide"] = "narrow") -> AxisFit:
    """A mode's first scans, alternating with the best axis at the scan's point."""
    c0 = problem.model.speed_m_s
    v = np.asarray(axis0, dtype=float)
    f = first_scan(dataclasses.replace(problem, axis=v), ctx_coarse, x0, c0, start=start)
    for r in range(schedule.rounds):
        score = axis_score(problem, ctx_coarse, f.position_m, c0, interp=False)
        if r == 0:
            v, _ = best_axis(score, prior, k_eff, step_deg=_cover_step(prior, schedule), start=v)
        v, _ = refine_axis(score, prior, v, k_eff, h_deg=schedule.local_step_deg,
                           h_min_deg=schedule.local_min_step_deg)
        rescan = dataclasses.replace(problem, axis=v, schedule=dataclasses.replace(
            problem.schedule, narrow_span_steps=schedule.rescan_span_steps))
        f = first_scan(rescan, ctx_coarse, f.position_m, c0, start="narrow")
    score = axis_score(problem, ctx_coarse, f.position_m, c0, interp=False)
    v, _ = refine_axis(score, prior, v, k_eff, h_deg=schedule.local_step_deg,
                       h_min_deg=schedule.local_min_step_deg)
    return AxisFit(fit=f, axis=v, penalty=float(prior.penalty(v)), k_eff=k_eff)


def finish(problem: Problem, weights: MatchContext, ctx: MatchContext, af: AxisFit,
           prior: AxisPrior, schedule: AxisSchedule, *, h: float, reach: float) -> AxisFit:
    """Fine scans and polish with the mode's axis; the axis again at the polished point."""
    c0 = problem.model.speed_m_s
    v = af.axis
    p = dataclasses.replace(problem, axis=v)
    scanned = fine_scans(p, weights, af.fit.position_m, c0)
    pol = polish(p, weights, scanned, step_m=h, reach_m=reach)
    score = axis_score(problem, weights, pol.position_m, pol.speed_m_s, interp=True)
    v2, _ = refine_axis(score, prior, v, af.k_eff, h_deg=schedule.final_step_deg,
                        h_min_deg=schedule.local_min_step_deg / 8)
    if float(angle_deg(v2, v)) > schedule.repolish_deg:
        p = dataclasses.replace(problem, axis=v2)
        pol = polish(p, weights, pol, step_m=0.5 * h, reach_m=reach)
    fit = with_chi2(dataclasses.replace(problem, axis=v2), ctx, [pol])[0]
    return AxisFit(fit=fit, axis=v2, penalty=float(prior.penalty(v2)), k_eff=af.k_eff)


def _with_chi2(problem: Problem, ctx: MatchContext, af: AxisFit) -> AxisFit:
    fit = with_chi2(dataclasses.replace(problem, axis=af.axis), ctx, [af.fit])[0]
    return dataclasses.replace(af, fit=fit)


def refine_modes_axis(problem: Problem, ctx_coarse: MatchContext, ctx: MatchContext,
                      starts: list[tuple[np.ndarray, np.ndarray]], *, mirrors: list[Mirror],
                      prior: AxisPrior, k_eff: float, schedule: AxisSchedule,
                      refine: bool, estimate_model_error: bool, amplitude_uncertainty: float,
                      wls: bool) -> tuple[list[AxisFit], tuple[float, float] | None]:
    """:func:`~workbench.match.locate.refine_modes` with each mode's axis fitted.

    starts : (grid position, grid axis) per mode. mirrors : the room's mirrors
    (:func:`~.modes.mirror_planes`); the estimate's images are refined as modes,
    each with the estimate's axis turned by the same mirror.
    """
    sch = problem.schedule
    model_error = (amplitude_uncertainty, 1.0) if wls else None
    c0 = problem.model.speed_m_s
    if not refine:
        fits = [AxisFit(ModeFit(x, c0, -np.inf), a, float(prior.penalty(a)), k_eff)
                for x, a in starts]
        return [_with_chi2(problem, ctx, f) for f in fits], model_error
    fits = [_with_chi2(problem, ctx, first_stage(problem, ctx_coarse, x, a, prior, k_eff,
                                                 schedule)) for x, a in starts]
    if min(f.fit.chi2 for f in fits) > sch.second_opinion_chi2:
        wider = [_with_chi2(problem, ctx, first_stage(problem, ctx_coarse, x, f.axis, prior,
                                                      k_eff, schedule, start="wide"))
                 for (x, _), f in zip(starts, fits, strict=True)]
        fits = [w if w.posterior < f.posterior else f for f, w in zip(fits, wider, strict=True)]
    b = _best(fits)
    dispersion = max(1.0, fits[b].posterior)
    fits = [f for f in fits
            if (f.posterior - fits[b].posterior) * k_eff / dispersion <= schedule.prune_chi2]
    b = _best(fits)
    done = {b: finish(problem, ctx_coarse, ctx, fits[b], prior, schedule,
                      h=sch.polish_step_m, reach=sch.polish_reach_m)}
    weights, h, reach = ctx_coarse, sch.polish_step_m, sch.polish_reach_m
    if wls and estimate_model_error:
        eps2, lam2 = model_error_scales(dataclasses.replace(problem, axis=done[b].axis),
                                        ctx_coarse, done[b].fit,
                                        amplitude_uncertainty=amplitude_uncertainty)
        if eps2 < sch.model_error_keep * amplitude_uncertainty**2 or lam2 < sch.model_error_keep:
            model_error = (float(np.sqrt(eps2)), float(np.sqrt(lam2)))
            weights = ctx_coarse.reweighted(eps2, lam2)
            h, reach = sch.polish_step_fitted_m, sch.polish_reach_fitted_m
            done = {}
    fits = [done[j] if j in done else finish(problem, weights, ctx, f, prior, schedule, h=h,
                                             reach=reach) for j, f in enumerate(fits)]
    b = _best(fits)
    x_best = fits[b].fit.position_m
    for mirror in mirrors:
        xm = mirror.apply(x_best)
        if not np.all((xm > 0) & (xm < problem.room_m)) or (
                np.linalg.norm(xm - x_best) <= problem.near_m):
            continue
        vm = mirror.turn(fits[b].axis)  # the axis mirrored with the position
        start = AxisFit(ModeFit(xm, c0, -np.inf), vm, float(prior.penalty(vm)), k_eff)
        rm = finish(problem, weights, ctx, start, prior, schedule, h=h, reach=reach)
        near = [j for j, f in enumerate(fits)
                if np.linalg.norm(f.fit.position_m - xm) <= problem.near_m]
        if not near:
            fits.append(rm)
            continue
        j = min(near, key=lambda j: fits[j].posterior)
        if rm.posterior < fits[j].posterior:
            fits[j] = rm
    return fits, model_error


def _best(fits: list[AxisFit]) -> int:
    return int(np.argmin([f.posterior for f in fits]))
