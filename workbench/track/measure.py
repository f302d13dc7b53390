"""The tracker's measurements, made with the locator's stages (:mod:`workbench.match`).

:class:`LocatorMeasurer` answers the tracker's three questions about a capture:

* :meth:`~LocatorMeasurer.prepare`: the locator's measurement stage once per
  capture: the checks, the signatures at both rates and the noise
  (:func:`~workbench.match.measure.measure`), the LoS
  (:func:`~workbench.match.los.detect_los`), the matching window and the WLS
  contexts (:func:`~workbench.match.measure.match_context`).
* :meth:`~LocatorMeasurer.local`: a search about a prediction, over only the
  region it allows: a scan of the LoS sphere within ``radius_m`` of the
  prediction every 6 mm (``disc_spacing_m``), its best point by the posterior
  (the fit and the prediction's density together) refined like a mode: the
  refinement's fine scans with the LoS-bias correction (+-9 mm every 1.5 mm, one
  fixed-point round) and its polish (:func:`~workbench.match.refine.fine_scans`,
  :func:`~workbench.match.polish.polish`), and the fit's chi^2 at full rate
  (:func:`~workbench.match.refine.with_chi2`). The fix's covariance across the
  line of sight comes from the scan's landscape (:meth:`LocatorMeasurer._fix_cov`).
  About 1,000-3,000 poses instead of the grid's 13,000 and the refinement of
  six modes: 15 ms of CPU against the full search's 80 (measured with cProfile,
  NUMBA_NUM_THREADS=1).
* :meth:`~LocatorMeasurer.full`: the locator itself, whose estimate and
  alternatives become fixes.

The ray model of a local search covers a box about the prediction
(``region_half_m``) and is kept while later predictions stay inside it, so a
walking receiver rebuilds it about once a second.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..match import Locator
from ..match.blocked import fit_p_value
from ..match.los import LosHypothesis, detect_los
from ..match.measure import (
    BadCapture,
    MatchContext,
    Measurement,
    check_capture,
    match_context,
    matching_window,
    measure,
)
from ..match.polish import polish
from ..match.refine import ModeFit, Problem, fine_scans, los_bias, with_chi2
from ..match.score import METRICS, scores
from ..physics.rays import RayModel
from .tracker import Evidence, Fix

__all__ = ["LocatorMeasurer", "Prepared"]


@dataclass(frozen=True)
class Prepared:
    """One capture, measured once: what every local search of it shares."""

    meas: Measurement
    hyp: LosHypothesis
    window: tuple[float, float]
    ctx_coarse: MatchContext
    ctx: MatchContext
    samples: np.ndarray
    t0_s: float
    sample_rate_hz: float | None
    adc_bits: int
    locator: Locator  # the scene's, or one with the capture's measured air


def _capture_fields(capture: Any) -> tuple[np.ndarray, float, float | None, int]:
    """(samples, t0_s, sample_rate_hz, adc_bits) of a CaptureFrame, a wb.Capture or samples."""
    if hasattr(capture, "t0_ns"):  # a decoded frame
        return (np.asarray(capture.samples), capture.t0_ns * 1e-9,
                float(capture.sample_rate_hz), int(getattr(capture, "adc_bits", 12)))
    if hasattr(capture, "samples"):
        return (np.asarray(capture.samples), float(getattr(capture, "t0_s", 0.0) or 0.0),
                getattr(capture, "sample_rate_hz", None), int(getattr(capture, "adc_bits", 12)))
    return np.asarray(capture), 0.0, None, 12


class LocatorMeasurer:
    """Measures captures for a :class:`~workbench.track.Tracker` with a locator's stages.

    locator : the :class:`~workbench.match.Locator` of the scene (its options:
        metric, uncertainties, schedule).
    region_half_m : half-size of the box the local searches' ray model covers.
    n_refined : the best this many points of the region's scan (a narrow scan's
        span apart) are refined like modes; the best posterior is the fix. One,
        with the 6 mm scan below (against two and 3 mm: seed 1203's walk 3.28
        against 3.33 cm median, p90 5.9 against 6.2 cm, in about a third of the
        time; one development walk, so "no worse", not "better").
    disc_spacing_m : the region scan's spacing (None: the refinement's 3 mm). 6 mm:
        a quarter of the poses; the fine scans (+- ``fine_span_spacings`` scan
        spacings, 9 mm) cover the cell of the best point.
    fit_cov : the fix carries its covariance from the region's landscape
        (False: the tracker's stated accuracy).
    radial_std_m, min_tangential_std_m : that covariance's standard deviation
        along the line of sight, and its least one across it.
    fine_span_spacings, fixed_point_rounds, polish_min_step_m : the local
        refinement's schedule (:class:`~workbench.match.RefineSchedule`).
    full_off_sphere : run the locator's search off the LoS sphere (stage 9,
        ``LocateOptions.off_sphere``) in the full searches too. Off by default: the
        tracker coasts over a ``los_blocked`` capture whether or not it carries a
        position, stage 9 costs about 5 times a whole locate, and the tracking
        benchmark (``benchmarks/results/track.txt``) was measured without it. A far-off
        ``ok`` of a blocked capture is a birth that pays the birth penalty, not a jump.
    """

    def __init__(self, locator: Locator, *, region_half_m: float = 0.4,
                 n_refined: int = 1, disc_spacing_m: float | None = 0.006,
                 fit_cov: bool = True, radial_std_m: float = 0.004,
                 min_tangential_std_m: float = 0.01, fine_span_spacings: float = 3.0,
                 fixed_point_rounds: int = 1, polish_min_step_m: float = 5e-4,
                 full_off_sphere: bool = False) -> None:
        self.locator = locator
        self.full_off_sphere = full_off_sphere
        self._full_locators: dict[int, tuple[Locator, Locator]] = {}
        self.region_half_m = region_half_m
        self.n_refined = n_refined
        self.disc_spacing_m = disc_spacing_m
        self.fit_cov = fit_cov
        sch = locator.options.schedule
        #: The local searches' refinement: the locator's, with the fine scans sized for
        #: the region scan's spacing (+- 1.5 of its spacings, where the locator's cover
        #: +- 5 of its 3 mm first-scan spacing) and one fixed-point round (the
        #: prediction already puts the fix near the LoS bias' fixed point), and a polish
        #: that stops at 0.5 mm (the fixes' errors are centimetres).
        self._schedule = dataclasses.replace(
            sch, fine_span_spacings=fine_span_spacings, fixed_point_rounds=fixed_point_rounds,
            polish_min_step_m=polish_min_step_m).validated()
        self.radial_std_m = radial_std_m
        self.min_tangential_std_m = min_tangential_std_m
        self._region: tuple[np.ndarray, np.ndarray, float, RayModel, int] | None = None
        self._by_air: dict[tuple[float, float], Locator] = {}
        self._base = np.asarray(locator.scene.base_position_m, dtype=float)
        self._room = np.asarray(locator.scene.room.size_m, dtype=float)
        self._scale_dt_c = 0.0  # the range scale's temperature offset (set_range_scale)

    def base_position(self) -> np.ndarray:
        return self._base

    def plausible(self, ev: Evidence, chi2: float) -> bool:
        """The locator's goodness-of-fit test (:func:`~workbench.match.blocked.fit_p_value`):
        False where even the best fit is far worse than the capture's error budget."""
        opt = self.locator.options
        if opt.metric != "wls":
            return True
        return fit_p_value(chi2, ev.k_eff) >= opt.fit_false_alarm

    # -- the three questions ------------------------------------------------------------

    def air_locator(self, capture: Any) -> Locator:
        """The locator for one capture: a frame's measured temperature and humidity, when
        it has them (``temperature_c``, ``humidity_pct``; None: not measured), override
        the scene's, rounded to 0.1 C and 1 %RH, one locator kept per air state (as
        ``workbench locate`` does untracked). The sound speed then follows the air
        the device measured instead of the scene's stated temperature."""
        t_c = getattr(capture, "temperature_c", None)
        h_pct = getattr(capture, "humidity_pct", None)
        if t_c is None and h_pct is None and self._scale_dt_c == 0.0:
            return self.locator
        air = self.locator.scene.air
        t = air.temperature_c if t_c is None else float(t_c)
        t = min(max(round(t + self._scale_dt_c, 1), -50.0), 60.0)
        h = air.humidity_pct if h_pct is None else min(max(float(round(float(h_pct))), 0.0), 100.0)
        if (t, h) == (air.temperature_c, air.humidity_pct):
            return self.locator
        if (t, h) not in self._by_air:
            self._by_air[(t, h)] = Locator(
                self.locator.scene.with_air(temperature_c=t, humidity_pct=h),
                self.locator.options)
        return self._by_air[(t, h)]

    def prepare(self, capture: Any) -> Evidence:
        loc = self.air_locator(capture)
        opt = loc.options
        y, t0, fs, bits = _capture_fields(capture)
        try:
            y = check_capture(y, adc_rate_hz=loc.scene.signal.adc_rate_hz,
                              min_samples=loc.chain.template.size + 16 * loc.chain.decimation,
                              sample_rate_hz=fs, adc_bits=bits)
            meas = measure(y, t0_s=t0, pulses=loc.pulses)
            hyps = detect_los(meas.sig.envelope, meas.sig.time_s, sigma_z=meas.sigma_z,
                              speed_m_s=loc.chain.speed_m_s, false_alarm=opt.false_alarm,
                              pulse_samples=loc.table.center, rise_s=loc.pulses.rise_s)
            if not hyps:
                return Evidence(status="no_los", message="no credible line of sight")
            hyp = hyps[0]
            window = matching_window(meas.sig, meas.sigma_z, hyp.distance_m,
                                     pulse_m=loc.pulses.pulse_m, chain=loc.chain,
                                     window_m=opt.window_m, paper_window=opt.metric in ("m1", "m2"),
                                     max_window_m=opt.max_window_m,
                                     max_distance_m=opt.max_distance_m)
            lag = opt.xspec_lag if opt.metric == "xspec" else 0
            ctx_c = match_context(meas.sig_coarse, meas.sigma_z_coarse, chain=loc.coarse,
                                  window=window, lag=lag, uncertainty=loc.uncertainty)
            ctx = match_context(meas.sig, meas.sigma_z, chain=loc.chain, window=window,
                                lag=lag * opt.coarse_factor, uncertainty=loc.uncertainty)
        except BadCapture as exc:
            return Evidence(status="bad_capture", message=str(exc))
        prep = Prepared(meas=meas, hyp=hyp, window=window, ctx_coarse=ctx_c, ctx=ctx, samples=y,
                        t0_s=t0, sample_rate_hz=fs, adc_bits=bits, locator=loc)
        return Evidence(status="ok", k_eff=ctx.s.size / loc.pulses.pulse_width,
                        d_los_m=hyp.distance_m, handle=prep)

    def local(self, ev: Evidence, centre_m: np.ndarray, radius_m: float, *,
              prior_cov: np.ndarray | None = None) -> Fix:
        """The best position within radius_m of centre_m on the capture's LoS sphere.

        With ``prior_cov`` (3, 3: the prediction's covariance, measurement noise
        included) "best" is the posterior mode: the fit's log likelihood,
        -(k_eff / 2) chi^2, plus the prediction's log density, -m^2 / 2 (m the
        Mahalanobis distance from ``centre_m``). Under model mismatch the
        landscape has ridges whose fit equals the truth's to a few hundredths of
        chi^2 per sample (seed 12, captures 119-125: a ridge 15-40 cm off); the
        plain best fit in the region picks one by noise, and the track then walks
        along it. The prediction decides between near-equal fits; a clearly
        better fit still wins.
        """
        prep: Prepared = ev.handle
        centre = np.asarray(centre_m, float)
        problem = self._problem(prep, centre, radius_m)
        sch = problem.schedule
        c0 = problem.model.speed_m_s
        x0 = self._on_sphere(problem, centre)
        # The whole region at the refinement's scan spacing (3 mm, below the ripple
        # period: coarser scans alias the ripples and rank the wrong places first).
        pts = self._disc(x0, radius_m, self.disc_spacing_m or sch.scan_spacing_m)
        if len(pts) == 0:
            return Fix(x0, float("inf"), edge=True)
        vals = self._values(problem, prep.ctx_coarse, pts, c0)
        prior_w = None if prior_cov is None else np.linalg.inv(np.asarray(prior_cov, float))

        def log_prior(x: np.ndarray) -> np.ndarray:
            if prior_w is None:
                return np.zeros(len(x))
            d = x - centre
            return -0.5 * np.einsum("ij,jk,ik->i", d, prior_w, d)

        post = 0.5 * ev.k_eff * vals + log_prior(pts)  # wls: vals = -chi^2 per sample
        # the best few, a narrow scan's span apart, each refined like a mode: fine
        # scans with the LoS-bias correction, the polish, the full-rate fit
        span = sch.narrow_span_steps * problem.step_rad * problem.r_los
        tops: list[int] = []
        for j in np.argsort(-post):
            if all(np.linalg.norm(pts[j] - pts[t]) > span for t in tops):
                tops.append(int(j))
            if len(tops) >= self.n_refined:
                break
        fits = []
        for t in tops:
            scanned = fine_scans(problem, prep.ctx_coarse, pts[t], c0)
            fits.append(polish(problem, prep.ctx_coarse, scanned, step_m=sch.polish_step_m,
                               reach_m=sch.polish_reach_m))
        fits = with_chi2(problem, prep.ctx, fits)
        xs = np.array([f.position_m for f in fits])
        k = int(np.argmax(-0.5 * ev.k_eff * np.array([f.chi2 for f in fits]) + log_prior(xs)))
        fit = fits[k]
        edge = float(np.linalg.norm(fit.position_m - x0)) > radius_m - 2 * sch.scan_spacing_m
        x = np.asarray(fit.position_m, float)
        cov = self._fix_cov(x, pts, vals, ev.k_eff) if self.fit_cov else None
        return Fix(x, float(fit.chi2), edge=edge, cov=cov)

    def _fix_cov(self, x: np.ndarray, pts: np.ndarray, vals: np.ndarray, k_eff: float
                 ) -> np.ndarray:
        """(3, 3) covariance of a local fix from the region's landscape.

        Across the line of sight: the spread about the fix of the scanned points,
        each weighed by its likelihood exp((k_eff / 2) value / dispersion) (value:
        -chi^2 per sample on the coarse signature). A fix on a ridge of near-equal
        fits (the azimuth about the base station, set only by the side walls'
        reflections, is such a ridge) is uncertain along it, and the filter then
        leans on the motion model there; a sharp optimum is followed. Along the
        line of sight: ``radial_std_m`` (the LoS edge fixes the radius). The
        tangential standard deviations are at least ``min_tangential_std_m``.
        """
        disp = max(1.0, -float(vals.max()))
        w = np.exp(0.5 * k_eff * (vals - vals.max()) / disp)
        d = pts - x
        c = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(axis=0) / w.sum()
        u = x - self._base
        u = u / max(float(np.linalg.norm(u)), 1e-9)
        proj = np.eye(3) - np.outer(u, u)
        c = proj @ c @ proj + self.min_tangential_std_m**2 * proj
        return c + self.radial_std_m**2 * np.outer(u, u)

    def full(self, ev: Evidence) -> tuple[Evidence, list[Fix]]:
        prep: Prepared = ev.handle
        res = self._full_locator(prep.locator).locate(
            prep.samples, t0_s=prep.t0_s, sample_rate_hz=prep.sample_rate_hz,
            adc_bits=prep.adc_bits)
        ev = dataclasses.replace(ev, result=res)
        if res.position_m is None or res.chi2 is None:
            return ev, []
        fixes = [Fix(np.asarray(res.position_m, float), float(res.chi2))]
        alt_chi2 = list(getattr(res, "alternatives_chi2", []) or [])
        for k, a in enumerate(res.alternatives_m):
            c = alt_chi2[k] if k < len(alt_chi2) else float(res.chi2)
            fixes.append(Fix(np.asarray(a, float), float(c)))
        # the chi^2 of the full search is over its own window: put the fixes on the
        # prepared capture's window, so that they compare with the local fixes
        if res.d_los_m is not None and abs(res.d_los_m - prep.hyp.distance_m) > 1e-9:
            fixes = [dataclasses.replace(f, chi2=self._chi2_at(prep, f.position_m)) for f in fixes]
        return ev, fixes

    # -- the range scale (TrackOptions.range_scale; workbench.track.range_scale) ----------

    def set_range_scale(self, scale: float) -> float:
        """Scale every sound speed (and so every range) of the next captures by ``scale``.

        Applied as an offset of the air temperature (c = 343.2 sqrt(T / 293.15):
        T_K -> T_K scale^2), rounded like a frame's measured air to 0.1 C (0.017 % of
        the speed, 1.2 mm at 7 m) so that a locator is kept per applied value; added to
        the frame's measured temperature where the frame has one. Returns the scale
        applied (the rounding's).
        """
        t_k = self.locator.scene.air.temperature_c + 273.15
        self._scale_dt_c = round(t_k * (float(scale) ** 2 - 1.0), 1)
        return self.applied_range_scale()

    def range_scale_prior_sd(self) -> float:
        """The range scale's prior standard deviation: the locator's temperature
        uncertainty as a relative sound speed, u_T / (2 T)."""
        opt = self.locator.options
        return float(opt.temperature_uncertainty_c / (2.0 * (self.locator.scene.air.temperature_c
                                                             + 273.15)))

    def applied_range_scale(self) -> float:
        """The sound-speed scale the measurements use now (1: the scene's air)."""
        t_k = self.locator.scene.air.temperature_c + 273.15
        return float(np.sqrt((t_k + self._scale_dt_c) / t_k))

    def scale_profile(self, ev: Evidence, x: np.ndarray, rel_scales: np.ndarray) -> np.ndarray:
        """chi^2 per sample of the capture at x with every range scaled by each of
        ``rel_scales`` (relative to the scale applied now), shape (k,).

        For each scale s the position x is moved along its line of sight to
        base + s (x - base) and the sound speed is s c (the line of sight's delay kept),
        then polished over position at that fixed speed (the tangential position
        re-fitted: the landscape's ripples, the carrier phase of the rays, make the
        profile at a fixed tangential position a spike at the scale the fix was
        polished at), and the fit's chi^2 computed at full rate, as a local fix's.
        """
        prep: Prepared = ev.handle
        x = np.asarray(x, float)
        problem = dataclasses.replace(self._problem(prep, x, 0.05), estimate_speed=False)
        sch = problem.schedule
        c0 = problem.model.speed_m_s
        fits = [polish(problem, prep.ctx_coarse,
                       ModeFit(self._base + s * (x - self._base), s * c0, 0.0),
                       step_m=sch.polish_step_m, reach_m=sch.polish_reach_m)
                for s in np.asarray(rel_scales, float)]
        return np.array([f.chi2 for f in with_chi2(problem, prep.ctx, fits)])

    # -- helpers --------------------------------------------------------------------------

    def _full_locator(self, loc: Locator) -> Locator:
        """The full search's locator: ``loc``, without stage 9 unless ``full_off_sphere``."""
        if self.full_off_sphere or not loc.options.off_sphere:
            return loc
        kept = self._full_locators.get(id(loc))
        if kept is None or kept[0] is not loc:
            kept = (loc, loc.with_options(off_sphere=False))
            self._full_locators[id(loc)] = kept
        return kept[1]

    def _chi2_at(self, prep: Prepared, x: np.ndarray) -> float:
        problem = self._problem(prep, x, 0.05)
        fit = ModeFit(np.asarray(x, float), problem.model.speed_m_s, 0.0)
        return float(with_chi2(problem, prep.ctx, [fit])[0].chi2)

    def _problem(self, prep: Prepared, centre: np.ndarray, radius: float) -> Problem:
        loc = prep.locator
        opt = loc.options
        reach = radius + opt.schedule.polish_reach_m + 0.05
        win_end = prep.window[1]
        r = self._region
        if r is None or np.any(centre - reach < r[0]) or np.any(centre + reach > r[1]) \
                or win_end > r[2] or r[4] != id(loc):
            half = max(self.region_half_m, reach + 0.1)
            lo = np.maximum(centre - half, 0.0)
            hi = np.minimum(centre + half, self._room)
            max_d = min(max(win_end, 8.0) + loc.pulses.pulse_m + opt.schedule.region_margin_m,
                        opt.max_distance_m)
            model = RayModel.build(loc.scene, max_distance=max_d, region=(lo, hi))
            self._region = r = (lo, hi, max_d - loc.pulses.pulse_m - opt.schedule.region_margin_m,
                                model, id(loc))
        step = opt.grid_step_rad if opt.grid_step_rad else 0.017
        return Problem(model=r[3], los_model=loc.model, axis=loc.receiver_axis, pulses=loc.pulses,
                       metric=METRICS[opt.metric], base_m=self._base, room_m=self._room,
                       r_los=prep.hyp.distance_m, step_rad=float(step),
                       speed_rel_unc=loc.uncertainty.speed_rel, estimate_speed=opt.estimate_speed,
                       false_alarm=opt.false_alarm, schedule=self._schedule)

    def _on_sphere(self, problem: Problem, x: np.ndarray) -> np.ndarray:
        """x moved radially onto the LoS sphere (its radius corrected for the LoS bias there)."""
        u = x - self._base
        u = u / max(float(np.linalg.norm(u)), 1e-9)
        y = self._base + problem.r_los * u
        y = np.clip(y, 1e-3, self._room - 1e-3)
        r = problem.r_los - los_bias(problem, y)
        return np.clip(self._base + r * u, 1e-3, self._room - 1e-3)

    def _disc(self, x: np.ndarray, radius: float, step: float) -> np.ndarray:
        """Points of the sphere through x (about the base) within radius of x, every step.

        The grid is laid in the tangent plane at x and projected onto the sphere, so its
        spacing is the same in every direction, also where the sphere's azimuth lines
        converge (under the base station, where most receivers are): a (theta, phi)
        grid there covers a fraction cos(phi) of the span across.
        """
        u = x - self._base
        r0 = float(np.linalg.norm(u))
        u = u / r0
        e1 = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        a = np.arange(-radius, radius + 1e-12, step)
        ga, gb = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
        d = u + (ga[:, None] * e1 + gb[:, None] * e2) / r0
        pts = self._base + r0 * d / np.linalg.norm(d, axis=1, keepdims=True)
        keep = (np.linalg.norm(pts - x, axis=1) <= radius + 1e-9) \
            & np.all((pts > 0) & (pts < self._room), axis=1)
        return pts[keep]

    def _values(self, problem: Problem, ctx: MatchContext, pts: np.ndarray, c0: float
                ) -> np.ndarray:
        return scores(problem.model, pts, np.full(len(pts), c0), ctx, problem.pulses.coarse_table,
                      problem.metric, axis=problem.axis, interp=False)
