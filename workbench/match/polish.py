"""Refinement beyond the grid, part 2: the polish and the capture's own model error.

:func:`polish` climbs the ripple a scan landed on (:mod:`workbench.match.refine`)
with a shrinking pattern search over position (radius included) and, with its
prior, the sound speed. :func:`model_error_scales` estimates from a capture's
residuals how much of the stated model uncertainty it needs (stage 3 of the
module docstring of :mod:`workbench.match.locate`).
"""

from __future__ import annotations

import numpy as np

from . import _kernels as K
from .measure import MatchContext
from .refine import ModeFit, Problem
from .score import expected_envelopes, scores

__all__ = ["model_error_scales", "pattern_search", "polish"]

_OFFSETS = np.stack(np.meshgrid(*([np.array([-1.0, 0.0, 1.0])] * 3), indexing="ij"),
                    axis=-1).reshape(-1, 3)
_CENTRE = 13  # the (0, 0, 0) offset


def polish(problem: Problem, ctx: MatchContext, fit: ModeFit, *, step_m: float,
           reach_m: float) -> ModeFit:
    """The coherent model from a scan's point, on the coarse signature.

    A pattern search over position (from ``step_m`` down to ``polish_min_step_m``,
    within ``reach_m``) and, with its prior, the sound speed. The pulse table is
    interpolated; the coarse signature (4x decimated) holds the transducers'
    whole band, and on the development sets the full rate (16x the work) gave
    no better estimates.
    """
    sch = problem.schedule
    x, c, v = pattern_search(problem, ctx, fit.position_m, fit.speed_m_s, h=step_m,
                             h_min=sch.polish_min_step_m,
                             hc=sch.speed_step if problem.estimate_speed else 0.0,
                             reach_m=reach_m)
    return ModeFit(position_m=x, speed_m_s=c, value=v)


def pattern_search(problem: Problem, ctx: MatchContext, x: np.ndarray, c: float, *, h: float,
                   h_min: float, hc: float, reach_m: float) -> tuple[np.ndarray, float, float]:
    """Shrinking 3x3x3 pattern search over position, alternating with a sound-speed step.

    Returns (position, speed, value). The search stays within ``reach_m`` of its
    start (a mode is refined, not replaced by another one: those are the other
    modes' business) and the sound speed within ``speed_bound_sigmas`` standard
    uncertainties of the scene's. With the wls metric the sound speed also
    carries its Gaussian prior (the scene's temperature, +-its uncertainty), in
    the same chi^2 units as the fit (per sample, with the samples' correlation
    length).
    """
    sch = problem.schedule
    metric, u = problem.metric, problem.speed_rel_unc
    table = problem.pulses.coarse_table
    width = problem.pulses.pulse_width
    start = x.copy()
    c_nom = problem.los_model.speed_m_s
    c_lo, c_hi = c_nom * (1 - sch.speed_bound_sigmas * u), c_nom * (1 + sch.speed_bound_sigmas * u)

    def prior(speed: np.ndarray | float) -> np.ndarray | float:
        if metric != K.WLS or u == 0:
            return 0.0 * np.asarray(speed)
        z = (np.asarray(speed) / c_nom - 1.0) / u
        return z * z * width / ctx.s.size

    def score(pts: np.ndarray, speeds: np.ndarray) -> np.ndarray:
        return scores(problem.model, pts, speeds, ctx, table, metric, axis=problem.axis)

    best = float(score(x[None], np.array([c]))[0] - prior(c))
    for _ in range(sch.pattern_iterations):
        # one call: the 27 positions at speed c, and x at the two neighbouring speeds
        pts = np.clip(x + h * _OFFSETS, sch.wall_margin_m, problem.room_m - sch.wall_margin_m)
        cc = np.clip(np.array([c * (1 - hc), c * (1 + hc)]), c_lo, c_hi)
        speeds = np.concatenate([np.full(len(pts), c), cc])
        vals = score(np.concatenate([pts, [x, x]]), speeds) - prior(speeds)
        vals[:len(pts)][np.linalg.norm(pts - start, axis=1) > reach_m] = -np.inf
        vals[_CENTRE] = -np.inf
        if hc == 0:
            vals[len(pts):] = -np.inf
        j = int(np.argmax(vals))
        moved = bool(vals[j] > best)
        if moved:
            best = float(vals[j])
            if j < len(pts):
                x = pts[j]
            else:
                c = float(speeds[j])
        if not moved:
            h *= 0.5
            hc *= 0.5
            if h < h_min:
                break
    return x, c, best


def model_error_scales(problem: Problem, ctx: MatchContext, fit: ModeFit, *,
                       amplitude_uncertainty: float) -> tuple[float, float]:
    """Maximum-likelihood scales (eps^2, lam^2) of the model-error terms at a fit.

    The stated model uncertainties (``amplitude_uncertainty``, and the timing
    term from ``temperature_uncertainty_c`` and ``geometry_uncertainty_m``)
    make the fit robust where the model is wrong; where it is right they hide
    what the data say: 1 cm of path uncertainty makes the carrier phase of
    every ray uncertain, so the fit hardly tells neighbouring ripples of the
    landscape (4.3 mm apart) from each other, and noise picks one. So the two
    scales of var_k = noise_k + eps^2 s_k^2 + lam^2 (delta_k s'_k)^2 are
    estimated from the residuals at the best mode: the Gaussian likelihood
    with a free gain, over a grid of fractions (``model_error_fractions``) of
    the stated eps^2 and of the stated timing term. Every mode's fine scans
    and polish then use those weights. Measured on development sets: clean
    median errors 8.7 -> 5.9 and 6.5 -> 4.0 mm; noise-free, 16 of 16 random
    positions within 5 mm instead of 15. A capture that the model does not
    explain keeps (nearly) the stated weights.
    """
    e = expected_envelopes(problem.model, fit.position_m[None], fit.speed_m_s, axis=problem.axis,
                           t_origin_s=ctx.t_origin_s, table=problem.pulses.coarse_table,
                           comp=ctx.comp)
    e0 = e[0, ctx.lag:ctx.lag + ctx.s.size]
    frac = np.array(problem.schedule.model_error_fractions)
    fa, fl = (g.ravel() for g in np.meshgrid(frac, frac, indexing="ij"))
    eps2 = fa * amplitude_uncertainty ** 2
    var = np.maximum(ctx.var_noise + eps2[:, None] * ctx.var_amp
                     + fl[:, None] * ctx.var_time, 1e-12)
    w = 1.0 / var
    wee = np.sum(w * e0 * e0, axis=1)
    g = np.where(wee > 0, np.sum(w * ctx.s * e0, axis=1) / np.where(wee > 0, wee, 1.0), 0.0)
    r = ctx.s - g[:, None] * e0
    nll = np.sum(r * r * w + np.log(var), axis=1)
    k = int(np.argmin(nll))
    return float(eps2[k]), float(fl[k])
