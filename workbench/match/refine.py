"""Refinement beyond the grid, part 1: dense scans on the LoS sphere, corrected for the LoS bias.

The coherent match landscape ripples at the millimetre scale: rays that
overlap in time turn their relative carrier phase over every half wavelength
(4.3 mm) of receiver movement, so a local search from a grid point stalls in
the first ripple, and the phase-robust (incoherent) envelope is smooth but
biased by centimetres (measured: its optimum 6-11 cm from the truth where the
coherent one is at the truth). So the refinement scans, every
``scan_spacing_m`` (below the ripple period), on the coarse signature with the
coherent model (:func:`first_scan`, :func:`fine_scans`), and the polish
(:mod:`workbench.match.polish`) climbs the ripple it lands on.

The scans run on the sphere of the LoS radius, so the radius must be right to
a millimetre or two: a radius 4 mm long moves the best point of the sphere by
1-2 cm. The leading-edge radius is biased where other rays overlap the LoS (a
base station 2 cm under the ceiling makes the LoS and its ceiling image a pair
a few millimetres to centimetres apart, always). That bias is known from the
model: the detector is run on the expected signature at the mode, and its
excess over the mode's true distance is subtracted from the measured radius
(:func:`los_bias`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..physics.rays import RayModel
from . import _kernels as K
from .candidates import to_angles
from .los import detect_los
from .measure import MatchContext
from .pulse import PulseTables
from .schedule import RefineSchedule
from .score import predict, scores

__all__ = ["ModeFit", "Problem", "first_scan", "fine_scans", "los_bias", "with_chi2"]


@dataclass(frozen=True)
class Problem:
    """What the refinement of one LoS hypothesis works with (passed to every step).

    model : ray model of the poses scored (the scene's, restricted to the
        region of the candidates); ``model.rays`` is the only source of rays.
    los_model : ray model of the LoS-bias prediction (the scene's whole model).
    axis : receiver axis (3,), unit.
    pulses : the locator's chains and pulse tables.
    metric : kernel id of the metric (:data:`workbench.match.score.METRICS`).
    base_m, room_m : base-station position and room size (3,), m.
    r_los : measured LoS distance, m. step_rad : the grid's angular step.
    speed_rel_unc : relative sound-speed uncertainty (the speed's prior).
    estimate_speed : whether the polish fits the sound speed.
    false_alarm : the LoS detector's false-alarm probability.
    schedule : the refinement's constants.
    """

    model: RayModel
    los_model: RayModel
    axis: np.ndarray
    pulses: PulseTables
    metric: int
    base_m: np.ndarray
    room_m: np.ndarray
    r_los: float
    step_rad: float
    speed_rel_unc: float
    estimate_speed: bool
    false_alarm: float
    schedule: RefineSchedule

    @property
    def scan_step_rad(self) -> float:
        """The grid step the scans are sized by: the grid's, at most ``scan_grid_step_rad``."""
        return min(self.step_rad, self.schedule.scan_grid_step_rad)

    @property
    def near_m(self) -> float:
        """Distance below which two fits are one mode (``near_steps`` scan grid steps), m."""
        return self.schedule.near_steps * self.scan_step_rad * self.r_los


@dataclass(frozen=True)
class ModeFit:
    """One mode's fit: position (3,), sound speed, match value on the coarse signature
    (higher is better), and chi^2 per sample at full rate (nan until :func:`with_chi2`)."""

    position_m: np.ndarray
    speed_m_s: float
    value: float
    chi2: float = float("nan")


def with_chi2(problem: Problem, ctx: MatchContext, fits: list[ModeFit]) -> list[ModeFit]:
    """The fits with their WLS chi^2 per sample over the full-rate window (stated weights)."""
    if not fits:
        return []
    xs = np.array([f.position_m for f in fits])
    cs = np.array([f.speed_m_s for f in fits])
    chi = -scores(problem.model, xs, cs, ctx, problem.pulses.table, K.WLS, axis=problem.axis)
    return [dataclasses.replace(f, chi2=float(c)) for f, c in zip(fits, chi, strict=True)]


def los_bias(problem: Problem, x: np.ndarray) -> float:
    """Excess of the detected LoS distance over the true one at x, per the model, m."""
    pulses = problem.pulses
    chain = pulses.chain
    d = float(np.linalg.norm(x - problem.base_m))
    # the first peak is all the detector reads: predict up to bias_reach_m past the LoS
    fs = chain.adc_rate_hz
    p = predict(problem.los_model, x, axis=problem.axis, pulses=pulses,
                n_samples=int((d + problem.schedule.bias_reach_m) / chain.speed_m_s * fs)
                + chain.template.size)
    peak = float(np.max(p.envelope))
    hyps = detect_los(p.envelope, p.time_s, sigma_z=1e-3 * peak, speed_m_s=chain.speed_m_s,
                      false_alarm=problem.false_alarm, pulse_samples=pulses.table.center,
                      rise_s=pulses.rise_s)
    if not hyps:
        return 0.0
    return hyps[0].distance_m - d


def _scan(problem: Problem, ctx: MatchContext, x: np.ndarray, c0: float, span_m: float,
          step_m: float, *, bias_at: np.ndarray, top: int = 1) -> list[tuple[np.ndarray, float]]:
    """The best ``top`` points (position, value) of a (theta, phi) scan of +-span_m every
    step_m about x on the LoS sphere, its radius corrected by the bias at ``bias_at``."""
    th0, ph0, r0 = to_angles(problem.base_m, x)
    r = float(problem.r_los) - los_bias(problem, bias_at)
    a = np.arange(-span_m, span_m + 1e-12, step_m) / float(r0)
    th_g, ph_g = np.meshgrid(float(th0) + a, float(ph0) + a, indexing="ij")
    th, ph = th_g.ravel(), ph_g.ravel()
    pts = problem.base_m + r * np.stack([np.cos(ph) * np.cos(th), np.cos(ph) * np.sin(th),
                                         np.sin(ph)], axis=1)
    pts = pts[np.all((pts > 0) & (pts < problem.room_m), axis=1)]
    if len(pts) == 0:
        return [(x, -np.inf)]
    vals = scores(problem.model, pts, np.full(len(pts), c0), ctx, problem.pulses.coarse_table,
                  problem.metric, axis=problem.axis, interp=False)
    sep = problem.schedule.top_separation_steps * step_m
    out: list[tuple[np.ndarray, float]] = []
    for j in np.argsort(-vals):  # the best `top`, at least `sep` apart
        if all(np.linalg.norm(pts[j] - q) > sep for q, _ in out):
            out.append((pts[j], float(vals[j])))
            if len(out) >= top:
                break
    return out


def first_scan(problem: Problem, ctx: MatchContext, x0: np.ndarray, c0: float, *,
               start: Literal["narrow", "wide"]) -> ModeFit:
    """The first scan about a mode's grid point x0 on the coarse signature.

    narrow: +-``narrow_span_steps`` grid steps every spacing (the truth is within
    half a step of its nearest grid point, and the edge allows for the mode being
    a neighbour of that point). wide (the second opinion, for a capture the model
    does not explain): +-``wide_span_steps`` every ``wide_spacing`` spacings, the
    best ``wide_top`` scanned again every spacing. A grid coarser than
    ``scan_grid_step_rad`` is re-gridded at that step first (issue 14, item 13).
    """
    sch = problem.schedule
    spacing, r_meas = sch.scan_spacing_m, float(problem.r_los)
    if problem.step_rad > problem.scan_step_rad:
        # A grid coarser than the scans are sized for: a scan of +-0.75 of its steps
        # every 3 mm would score (0.5 step d_LoS / 1.5 mm)^2 points (63,000 per mode
        # for a 0.5 m grid). So the mode's cell (or the wide scan's area) is first
        # re-gridded at the scans' grid step, and the usual first scan runs about
        # its best points as if they were grid points of that finer grid.
        fine = dataclasses.replace(problem, step_rad=problem.scan_step_rad)
        steps = sch.narrow_span_steps if start == "narrow" else sch.wide_span_steps
        tops = _scan(problem, ctx, x0, c0, steps * problem.step_rad * r_meas,
                     fine.step_rad * r_meas, bias_at=x0,
                     top=1 if start == "narrow" else sch.wide_top)
        fits = [first_scan(fine, ctx, p, c0, start=start) for p, _ in tops]
        return max(fits, key=lambda f: f.value)
    if start == "narrow":
        x1, v1 = _scan(problem, ctx, x0, c0, sch.narrow_span_steps * problem.step_rad * r_meas,
                       spacing, bias_at=x0)[0]
    else:
        starts = _scan(problem, ctx, x0, c0, sch.wide_span_steps * problem.step_rad * r_meas,
                       sch.wide_spacing * spacing, bias_at=x0, top=sch.wide_top)
        local = [_scan(problem, ctx, p, c0, sch.wide_local_spacings * spacing, spacing,
                       bias_at=p)[0] for p, _ in starts]
        x1, v1 = max(local, key=lambda t: t[1])
    return ModeFit(position_m=x1, speed_m_s=float(c0), value=float(v1))


def fine_scans(problem: Problem, ctx: MatchContext, x1: np.ndarray, c0: float) -> ModeFit:
    """Fine scans about an estimate x1: +-``fine_span_spacings`` at ``fine_step`` spacings.

    Since the bias depends on where on the sphere one is, the bias is corrected
    at x1, and then again about each new optimum (at most ``fixed_point_rounds``
    times) while the optimum moves and the fit improves by more than
    ``fixed_point_gain_chi2`` (counting independent samples as the ambiguity
    test does): noise alone seldom gains that much, so it does not walk the
    estimate from ripple to ripple, while a scan that started on a wrong radius
    does move on.
    """
    sch = problem.schedule
    pulses = problem.pulses
    spacing = sch.scan_spacing_m
    span, step = sch.fine_span_spacings * spacing, sch.fine_step * spacing
    x, val = _scan(problem, ctx, x1, c0, span, step, bias_at=x1)[0]
    k_eff = ctx.s.size * pulses.coarse.decimation / (pulses.pulse_width
                                                     * pulses.chain.decimation)
    for _ in range(sch.fixed_point_rounds):  # the bias and the optimum to a common fixed point
        x_new, v_new = _scan(problem, ctx, x, c0, span, step, bias_at=x)[0]
        gain = (v_new - val) * k_eff  # chi^2 units, per independent sample
        moved = float(np.linalg.norm(x_new - x))
        if moved < sch.fine_step * spacing or gain < sch.fixed_point_gain_chi2:
            break
        x, val = x_new, v_new
    return ModeFit(position_m=x, speed_m_s=float(c0), value=val)
