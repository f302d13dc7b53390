"""The signature-matching locator (paper section 4.2), made robust and fast.

The driver, :meth:`Locator.locate`, is a list of named stages, each in its own
module with small frozen dataclasses in and out:

1. **Measurement** (section 5.1; :mod:`~workbench.match.measure`): the capture's
   checks, the signature at full and coarse rate, and the capture's noise level
   measured out of band and carried through the chain (:class:`Measurement`);
   per LoS hypothesis the matching window and the WLS weights on it
   (:class:`MatchContext`).
2. **LoS** (step 1; :mod:`~workbench.match.los`): first arrival above a
   false-alarm threshold, possibly two hypotheses; each is searched, the best
   fit wins.
3. **Candidates** (step 2; :mod:`~workbench.match.candidates`): the paper's
   (theta, phi) grid on the sphere of radius d_LoS inside the room.
4. **Grid match** (steps 3-7; :mod:`~workbench.match.grid`): every candidate's
   expected signature, built from its rays and the tabulated baseband pulse
   (:mod:`~workbench.match.pulse`), compared with the measurement in a compiled
   loop (:mod:`~workbench.match.score`), on a coarse signature (4x lower rate,
   narrower low-pass).
5. **Modes** (:mod:`~workbench.match.modes`): the best well-separated
   candidates (and, with the base station on a mirror plane of the room, two
   nearer ones and the mirror images of the estimate; docs/mirror-ambiguity.md).
6. **Refinement** (:func:`refine_modes`): each mode scanned densely (3 mm, then
   1.5 mm) on the sphere whose radius is the LoS distance corrected by the
   detector's modelled bias (:mod:`~workbench.match.refine`), polished by a
   shrinking pattern search over position (radius included) and, with its
   prior, the speed of sound (:mod:`~workbench.match.polish`); how much of the
   stated model uncertainty the capture needs is estimated from its residuals
   at the best mode, and every mode gets its fine scans and polish with those
   weights, so that all are compared on an equal footing at full rate. A
   capture whose best fit is worse than its weights explain (chi^2 > 1 per
   sample) gets a second opinion first: every mode scanned again, wider. The
   constants are named in :class:`~workbench.match.schedule.RefineSchedule`.
   Then the *inner* modes (stage 6d): the grid's best candidates 0.2 m from every
   mode, refined the same way and kept only where one lands away from every mode
   and fits better than the best (a second optimum inside a mode's 0.5 m).
7. **Decision** (:mod:`~workbench.match.decide`): the best refined mode is the
   estimate; another mode whose fit is not clearly worse (likelihood ratio
   below ``ambiguity_evidence``) makes the result ``ambiguous`` and is listed
   as an alternative.
8. **Goodness of fit** (section 4.1; :mod:`~workbench.match.blocked`): a best
   fit far worse than the noise and the stated model errors explain (chi^2
   test, p below ``fit_false_alarm``) means no position on the first arrival's
   sphere explains the capture: status ``los_blocked``, no position.
9. **Off the sphere** (section 4.1; :mod:`~workbench.match.offsphere`): the
   hypothesis that a body near the receiver blocks the LoS, the receiver inside
   the first arrival's sphere, searched and judged against the sphere's fit by
   the same likelihood ratio: ``los_blocked`` with the position found from the
   reflections (or without one), ``ambiguous`` where neither is clearly better;
   then a body *beside* the receiver (the LoS clear, a wall's echoes blocked) at
   the refined modes' mirror images, a rival that makes the answer ``ambiguous``,
   or, with ``OffSphereSchedule.side_moves`` (on by default), where it fits clearly
   better (beyond the number of side hypotheses tried) where the answer fits worse
   than its weights, and passes the goodness-of-fit test at ``false_alarm``, the answer
   itself.
   A cheap screen first (on by default; ``OffSphereSchedule.screen``)
   (:func:`~workbench.match.offsphere.screen`): the stage runs where stage 8
   rejected the fit, the fit is worse than its weights explain (chi^2 > 1), two of
   the answer's paths arrive as one peak, or most of its misfit is measured energy
   its model does not predict. Last (after stage 8b), an ``ok`` answer that cannot
   be trusted (:func:`~workbench.match.offsphere.doubt`: on a room surface, or where
   two of its paths arrive as one peak with a fit rejected at the LoS detector's
   level) becomes ``ambiguous``, its position kept (unknown furniture;
   docs/blocked-los.md).
8b. **An unknown body's shadow** (:mod:`~workbench.match.shadow`), where stage 9
   left stage 8's rejection standing: the LoS clear, a person standing anywhere
   taking some echoes out of the model, searched on the LoS sphere with the body
   fitted; ``ok`` (or ``ambiguous``) where it fits clearly better than the rejected
   answer and passes the goodness-of-fit test at ``false_alarm``.
9c. **An unknown table under the receiver** (:mod:`~workbench.match.furniture`), on an
   ``ok`` answer the screen sent to stage 9 (before the last step above): a plate centred
   under the receiver, its gap fitted, blocking the paths through it and adding its top's
   echo, searched on the LoS sphere; a fit away from the answer that is clearly better
   makes the answer ``ambiguous`` at that fit (unknown furniture; docs/blocked-los.md).

Where later work plugs in: every scoring call takes the ray model and the
receiver axis explicitly (:class:`~workbench.match.refine.Problem`), so a ray
model whose rays depend on obstacles, a receiver axis fitted per capture or
scene parameters shared across captures replace fields of it
(:meth:`Locator.problem`); a prior over the position restricts the candidates
(stage 3) and the modes (stage 5).

Why wrong candidates win, and what the default metric ``"wls"`` does about it.
The paper's M_q (eq. 4) weighs every signature sample alike. After attenuation
compensation the noise of a sample grows with its distance r as
r 10^(alpha r / 20) (x10 at 5 m, x200 at 15 m), so over a long window an
unweighted metric listens mostly to amplified noise; and where the model is
slightly wrong (sound speed, surfaces, transducers) the strong early peaks are
off by a fraction of their height, and late peaks are shifted in time in
proportion to their path length. ``"wls"`` is a weighted least-squares fit
with a free gain: each sample k is weighted by the inverse of its expected
error variance

    var_k = sigma_n,k^2 / 2 + (eps s_k)^2 + (delta_k s'_k)^2

with sigma_n,k the measured noise after compensation, eps the relative
amplitude uncertainty of the model (``amplitude_uncertainty``), and
delta_k = (r_k u_c + u_g) / c the timing uncertainty of a peak at path length
r_k from the sound-speed uncertainty u_c (from ``temperature_uncertainty_c``)
and the geometric uncertainty u_g (``geometry_uncertainty_m``). The value is
-chi^2 / K. The measured s_k is power-debiased, sqrt(max(s_k^2 - sigma_n,k^2, 0)),
since a noisy envelope has E|e + n|^2 = e^2 + sigma^2 and the model predicts e;
and sigma_n is never below the ADC's rounding noise, 1/sqrt(12) counts.

No threshold is fitted to data: the window end follows from the measured
noise (samples where the compensated noise exceeds the early echo level carry
no information), and the ambiguity test is a likelihood ratio. (One choice was
made after seeing development set 1 and is flagged as such: four modes at
least 0.5 m apart, where three at 0.25 m missed the true region of one
capture under model mismatch.)
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..dsp.chain import Signature
from ..errors import ParameterError
from ..physics.orientation import angle_deg, axis_from_quaternion
from ..physics.rays import RayModel
from ..scene import Scene
from . import _kernels as K
from .axis_refine import AxisSchedule, axis_score, grid_with_axes, refine_modes_axis
from .blocked import los_check
from .candidates import SphereGrid, sphere_grid
from .decide import Decision, Status, decide, doubted
from .furniture import TableSchedule, judge_table, table_search
from .grid import grid_match, region_model
from .los import LosHypothesis, detect_los
from .measure import (
    BadCapture,
    CaptureLike,
    MatchContext,
    Measurement,
    Uncertainty,
    check_capture,
    match_context,
    matching_window,
    measure,
)
from .modes import Mirror, mirror_images, mirror_planes, pick_modes
from .offsphere import (
    SIDE_DIRECTIONS,
    OffSphereFit,
    OffSphereSchedule,
    Verdict,
    doubt,
    judge,
    judge_side,
    merged_paths,
    screen,
    side_configurations,
    side_move,
    side_search,
    side_starts,
    unexplained_share,
)
from .offsphere import search as off_sphere_search
from .orientation import AxisPrior, ImuLike, axis_uncertainty
from .polish import model_error_scales, polish
from .pulse import build_pulse_tables
from .refine import ModeFit, Problem, fine_scans, first_scan, with_chi2
from .schedule import RefineSchedule
from .score import METRICS, expected_envelopes, predict, scores
from .shadow import ShadowSchedule, judge_shadow, shadow_search

__all__ = ["METRICS", "LocateOptions", "LocateResult", "MatchContext", "Locator",
           "RefineSchedule", "locate", "refine_modes"]


@dataclass(frozen=True)
class LocateOptions:
    """Options of the locator (all have defaults that need no tuning per capture).

    metric : "wls" (default, weighted least squares, see module docstring),
        "m1" / "m2" (the paper's M_q, eq. 4, on unit-RMS signatures), "ncc"
        (normalised cross-correlation), "xspec" (peak of the cross-correlation,
        i.e. the inverse cross-spectrum, within +-``xspec_lag`` samples).
    grid_step_rad / grid_step_m : candidate spacing; the paper's 0.017 rad.
    window_m : matching window (start, end) in path metres; None: from the LoS
        to where the capture's noise after compensation exceeds its early echo
        level, at most ``max_window_m`` (for m1/m2 None means the paper's 0-10 m).
    min_height_m, max_height_m : explicit exclusions of candidates.
    amplitude_uncertainty, temperature_uncertainty_c, geometry_uncertainty_m :
        the model's stated uncertainties (wls weights, sound-speed prior).
    estimate_model_error : estimate from each capture's residuals how much of
        the stated model uncertainty it needs, and refine the estimate again
        with those weights (:func:`workbench.match.polish.model_error_scales`).
    schedule : the refinement's constants (:class:`RefineSchedule`).
    fit_false_alarm : level of the goodness-of-fit test of the best fit (wls only;
        below it the status is ``los_blocked``, :mod:`~workbench.match.blocked`).
    axis_spread_deg : how far the receiver axis may be from ``receiver_axis``
        (the scene's by default), degrees; None: the scene's
        ``[receiver] axis_spread_deg``. Above 0 the axis is fitted with the
        position (:mod:`workbench.match.axis_refine`).
    axis_schedule : the constants of that fit (:class:`AxisSchedule`).
    """

    metric: str = "wls"
    grid_step_rad: float | None = 0.017
    grid_step_m: float | None = None
    window_m: tuple[float, float] | None = None
    max_window_m: float = 12.0
    min_height_m: float | None = None
    max_height_m: float | None = None
    receiver_axis: tuple[float, float, float] | None = None
    refine: bool = True
    estimate_model_error: bool = True
    estimate_speed: bool = True
    amplitude_uncertainty: float = 0.1
    temperature_uncertainty_c: float = 1.0
    geometry_uncertainty_m: float = 0.01
    false_alarm: float = 1e-3
    fit_false_alarm: float = 1e-6
    ambiguity_evidence: float = 100.0
    separation_m: float = 0.5
    n_modes: int = 4
    n_near_modes: int = 2  # used when the base station is on a mirror plane
    xspec_lag: int = 2
    coarse_factor: int = 4
    max_distance_m: float = 15.0
    schedule: RefineSchedule = RefineSchedule()
    axis_spread_deg: float | None = None
    axis_schedule: AxisSchedule = AxisSchedule()
    off_sphere: bool = True
    off_sphere_schedule: OffSphereSchedule = OffSphereSchedule()
    #: Stage 8b (:mod:`~workbench.match.shadow`): an unknown body's shadow, the LoS clear.
    shadow_schedule: ShadowSchedule = ShadowSchedule()
    #: Stage 9c (:mod:`~workbench.match.furniture`): an unknown table under the receiver.
    table_schedule: TableSchedule = TableSchedule()

    def validated(self) -> LocateOptions:
        """Raise :class:`ParameterError` for options that make no sense."""
        if self.metric not in METRICS:
            raise ParameterError(f"unknown metric {self.metric!r} (choose from {', '.join(METRICS)})")
        if self.grid_step_m is not None and not self.grid_step_m > 0:
            raise ParameterError(f"grid_step_m must be positive, got {self.grid_step_m}")
        if self.grid_step_m is None and not (self.grid_step_rad and self.grid_step_rad > 0):
            raise ParameterError(f"grid_step_rad must be positive, got {self.grid_step_rad}")
        if self.window_m is not None:
            a, b = self.window_m
            if not (np.isfinite(a) and np.isfinite(b) and 0 <= a < b):
                raise ParameterError(f"window_m must be 0 <= start < end, got {self.window_m}")
            if b > self.max_distance_m:
                raise ParameterError(f"window end {b} m is past the model's max distance "
                                     f"{self.max_distance_m} m")
        for name in ("amplitude_uncertainty", "temperature_uncertainty_c",
                     "geometry_uncertainty_m"):
            if getattr(self, name) < 0:
                raise ParameterError(f"{name} must be >= 0")
        if not 0 < self.false_alarm < 1:
            raise ParameterError(f"false_alarm must be in (0, 1), got {self.false_alarm}")
        if not 0 < self.fit_false_alarm < 1:
            raise ParameterError(f"fit_false_alarm must be in (0, 1), got {self.fit_false_alarm}")
        if self.ambiguity_evidence < 1:
            raise ParameterError("ambiguity_evidence must be >= 1")
        if self.n_modes < 1 or self.coarse_factor < 1 or self.xspec_lag < 0:
            raise ParameterError("n_modes and coarse_factor must be >= 1, xspec_lag >= 0")
        if self.axis_spread_deg is not None and not (
                np.isfinite(self.axis_spread_deg) and 0.0 <= self.axis_spread_deg <= 180.0):
            raise ParameterError(f"axis_spread_deg must be in [0, 180], got {self.axis_spread_deg}")
        self.schedule.validated()
        self.shadow_schedule.validated()
        self.table_schedule.validated()
        return self


@dataclass(frozen=True)
class LocateResult:
    """The outcome of locating one capture.

    candidates_m (N, 3), theta, phi, match (N,): the grid stage (match higher
    is better; the heat map). position_m: the refined estimate (None unless
    status is "ok" or "ambiguous"; "los_blocked": no position on the first
    arrival's sphere explains the capture, docs/blocked-los.md). alternatives_m: other modes that fit
    (nearly) as well, alternatives_chi2 their chi2 and
    alternatives_likelihood_ratio their likelihood ratio against the estimate (the
    ambiguity test's, below ``ambiguity_evidence``). chi2: WLS chi^2 of the
    estimate over the window, per sample (with the stated model uncertainties:
    about 1 or less when the model explains the capture). model_error:
    (relative amplitude uncertainty, scale of the timing term) the estimate was
    finally fitted with, as estimated from the capture's residuals (stage 6),
    or the stated ``(amplitude_uncertainty, 1.0)`` where that stage did not
    lower them; None for other metrics. timings_s:
    seconds per stage and "total". axis: the receiver axis (3,) of the estimate:
    the known axis, or the fitted one; axis_error_deg its 1-sigma uncertainty
    (0 for a known axis); axis_prior: "fixed", "scene" (the scene's cone) or
    "imu" (the capture's IMU orientation); imu_disagrees: with an IMU
    orientation, whether the signature contradicts it (the estimate then comes
    from the scene's prior, and the message says so), else None.
    """

    status: Status
    message: str = ""
    position_m: np.ndarray | None = None
    grid_position_m: np.ndarray | None = None
    alternatives_m: list[np.ndarray] = field(default_factory=list)
    alternatives_chi2: list[float] = field(default_factory=list)
    alternatives_likelihood_ratio: list[float] = field(default_factory=list)
    d_los_m: float | None = None
    match_value: float | None = None
    chi2: float | None = None
    model_error: tuple[float, float] | None = None
    speed_m_s: float | None = None
    candidates_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    theta: np.ndarray = field(default_factory=lambda: np.zeros(0))
    phi: np.ndarray = field(default_factory=lambda: np.zeros(0))
    grid_index: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=int))
    grid_shape: tuple[int, int] = (0, 0)
    match: np.ndarray = field(default_factory=lambda: np.zeros(0))
    signature: Signature | None = None
    context: MatchContext | None = None
    los: list[LosHypothesis] = field(default_factory=list)
    noise_std: float | None = None
    metric: str = "wls"
    timings_s: dict[str, float] = field(default_factory=dict)
    axis: np.ndarray | None = None
    axis_error_deg: float | None = None
    axis_prior: str = "fixed"
    imu_disagrees: bool | None = None

    @property
    def n_candidates(self) -> int:
        return int(self.candidates_m.shape[0])


class Locator:
    """Locates captures of one scene; builds its tables once.

    >>> loc = Locator(scene)                       # doctest: +SKIP
    >>> res = loc.locate(samples, t0_s=0.0)         # doctest: +SKIP
    >>> res.status, res.position_m                  # doctest: +SKIP
    """

    def __init__(self, scene: Scene, options: LocateOptions | None = None) -> None:
        self.scene = scene
        self.options = (options or LocateOptions()).validated()
        opt = self.options
        self.pulses = build_pulse_tables(scene, coarse_factor=opt.coarse_factor)
        self.chain, self.coarse = self.pulses.chain, self.pulses.coarse
        self.table, self.table_coarse = self.pulses.table, self.pulses.coarse_table
        self.model = RayModel.build(scene, max_distance=opt.max_distance_m)
        axis = opt.receiver_axis if opt.receiver_axis is not None else scene.receiver_axis
        v = np.asarray(axis, dtype=float)
        if not np.linalg.norm(v) > 0:
            raise ParameterError("receiver_axis must not be the zero vector")
        self.receiver_axis = v / np.linalg.norm(v)
        spread = (scene.receiver_axis_spread_deg if opt.axis_spread_deg is None
                  else opt.axis_spread_deg)
        #: Where the receiver axis may be (:mod:`workbench.match.orientation`).
        self.axis_prior = AxisPrior.cone(self.receiver_axis, spread)
        t = scene.air.temperature_c + 273.15
        self.uncertainty = Uncertainty(  # dc/c = dT / 2T
            amplitude=opt.amplitude_uncertainty,
            speed_rel=opt.temperature_uncertainty_c / (2.0 * t),
            geometry_m=opt.geometry_uncertainty_m)

    def with_options(self, **changes: Any) -> Locator:
        """A new locator for the same scene with some options changed."""
        return Locator(self.scene, dataclasses.replace(self.options, **changes))

    def predict(self, position_m: ArrayLike, *, receiver_axis: ArrayLike | None = None,
                n_samples: int = 12500, t0_s: float = 0.0) -> Signature:
        """Expected signature of one pose, normalised like a measured one (fast path)."""
        axis = self.receiver_axis if receiver_axis is None else np.asarray(receiver_axis, float)
        return predict(self.model, np.asarray(position_m, dtype=float), axis=axis,
                       pulses=self.pulses, n_samples=n_samples, t0_s=t0_s)

    def score(self, result: LocateResult, position_m: ArrayLike, *,
              receiver_axis: ArrayLike | None = None) -> float:
        """Match value of one pose against a located capture (full rate, result's window)."""
        if result.context is None:
            raise ParameterError(f"a result with status {result.status!r} has no match context")
        x = np.asarray(position_m, dtype=float).reshape(1, 3)
        axis = self.receiver_axis if receiver_axis is None else np.asarray(receiver_axis, float)
        speed = result.speed_m_s or self.model.speed_m_s
        return float(scores(self.model, x, np.array([speed]), result.context, self.table,
                            METRICS[result.metric], axis=axis)[0])

    def locate(self, samples: ArrayLike | CaptureLike, *, t0_s: float | None = None,
               sample_rate_hz: float | None = None, adc_bits: int = 12,
               orientation: ImuLike | None = None) -> LocateResult:
        """Locate one raw capture (see the module docstring for the steps).

        samples : the raw ADC samples, or a capture object (anything with
            ``.samples`` and, optionally, ``.sample_rate_hz``, ``.t0_s`` and
            ``.orientation``, such as ``wb.Capture``); explicit ``t0_s`` /
            ``sample_rate_hz`` / ``orientation`` win over the capture's. t0_s :
            time of sample 0 after emission (default 0). orientation : the
            device's IMU orientation (``.quaternion`` (w, x, y, z) and
            ``.accuracy_deg``, e.g. a :class:`~workbench.capture.ImuOrientation`):
            the axis is then fitted under a prior about the IMU's axis with its
            accuracy as the spread, and checked against the scene's prior
            (:meth:`_check_imu`).
        """
        raw: Any = samples
        if hasattr(samples, "samples"):
            cap: Any = samples
            raw = cap.samples
            if t0_s is None:  # wb.Capture: t0_s; a decoded CaptureFrame: t0_ns
                t0_s = getattr(cap, "t0_s", None)
                if t0_s is None and getattr(cap, "t0_ns", None) is not None:
                    t0_s = float(cap.t0_ns) * 1e-9
            if hasattr(cap, "adc_bits") and adc_bits == 12:
                adc_bits = int(cap.adc_bits)
            if sample_rate_hz is None:
                sample_rate_hz = getattr(cap, "sample_rate_hz", None)
            if orientation is None:
                orientation = getattr(cap, "orientation", None)
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        opt = self.options
        try:
            y = check_capture(raw, adc_rate_hz=self.scene.signal.adc_rate_hz,
                              min_samples=self.chain.template.size + 16 * self.chain.decimation,
                              sample_rate_hz=sample_rate_hz, adc_bits=adc_bits)
            meas = measure(y, t0_s=0.0 if t0_s is None else float(t0_s), pulses=self.pulses)
            timings["signature"] = time.perf_counter() - t_start
            hyps = detect_los(meas.sig.envelope, meas.sig.time_s, sigma_z=meas.sigma_z,
                              speed_m_s=self.chain.speed_m_s, false_alarm=opt.false_alarm,
                              pulse_samples=self.table.center, rise_s=self.pulses.rise_s)
            if not hyps:
                return LocateResult(status="no_los", message="no arrival above the noise "
                                    "threshold: no credible line of sight", signature=meas.sig,
                                    noise_std=meas.sigma_raw, metric=opt.metric,
                                    timings_s=_total(timings, t_start))
            if orientation is None:
                best = self._hypotheses(meas, hyps, timings, self.axis_prior)
            else:
                imu = AxisPrior.imu(axis_from_quaternion(orientation.quaternion),
                                    float(orientation.accuracy_deg))
                wide = (self.axis_prior if not self.axis_prior.fixed
                        else AxisPrior.cone(self.receiver_axis, 180.0))
                best = self._check_imu(self._hypotheses(meas, hyps, timings, imu),
                                       self._hypotheses(meas, hyps, timings, wide))
            return dataclasses.replace(best, timings_s=_total(timings, t_start))
        except BadCapture as exc:
            return LocateResult(status="bad_capture", message=str(exc), metric=opt.metric,
                                timings_s=_total(timings, t_start))

    def _hypotheses(self, meas: Measurement, hyps: list[LosHypothesis],
                    timings: dict[str, float], prior: AxisPrior) -> LocateResult:
        """Every LoS hypothesis searched under the axis prior; the best fit wins (no fit:
        last resort)."""
        results = [self._search(meas, hyp, hyps, timings, prior) for hyp in hyps]
        return min(results, key=lambda r: np.inf if r.chi2 is None else r.chi2)

    def _check_imu(self, with_imu: LocateResult, wide: LocateResult) -> LocateResult:
        """The IMU's answer, unless the signature contradicts the IMU.

        ``with_imu`` was fitted under the IMU's prior, ``wide`` under the
        scene's (or, for a scene with a known axis, an unknown axis). If the fit
        with the IMU's axis is worse than the wide one by more than the
        ambiguity test's likelihood ratio (chi^2 of the fits alone, over the
        independent samples, scaled by the dispersion where the model is off),
        the IMU disagrees: the wide answer is returned, flagged and said so,
        rather than a confident position built on a wrong axis.
        """
        if wide.position_m is None or with_imu.context is None or with_imu.chi2 is None:
            return dataclasses.replace(with_imu, imu_disagrees=None)
        # (a fit under the IMU's prior that fails the goodness-of-fit test, los_blocked, has
        # no position but its chi^2: compared with the wide prior's like any other)
        k_eff = with_imu.context.s.size / self.pulses.pulse_width
        chi_i, chi_w = float(with_imu.chi2 or 0.0), float(wide.chi2 or 0.0)
        delta = (chi_i - chi_w) * k_eff / max(1.0, min(chi_i, chi_w))
        if delta <= 2.0 * np.log(self.options.ambiguity_evidence):
            return dataclasses.replace(with_imu, imu_disagrees=False)
        off = (float(angle_deg(wide.axis, with_imu.axis))
               if wide.axis is not None and with_imu.axis is not None else float("nan"))
        note = (f"the IMU orientation disagrees with the signature (the fit with it is worse "
                f"by a likelihood ratio of e^{delta / 2:.0f}; the fitted axis is {off:.0f} deg "
                "from it): located without it")
        msg = f"{note}; {wide.message}" if wide.message else note
        return dataclasses.replace(wide, imu_disagrees=True, message=msg)

    def _search(self, meas: Measurement, hyp: LosHypothesis, hyps: list[LosHypothesis],
                timings: dict[str, float], prior: AxisPrior | None = None) -> LocateResult:
        """One LoS hypothesis: window, candidates, grid match, modes, refinement, decision."""
        prior = self.axis_prior if prior is None else prior
        opt = self.options
        t = time.perf_counter()
        window, ctx_coarse, ctx = self._contexts(meas, hyp.distance_m)
        grid = self._candidates(hyp.distance_m)
        if len(grid) == 0:
            if opt.metric == "wls" and opt.off_sphere:  # stage 9 alone (offsphere.py)
                t = time.perf_counter()
                found = self._off_sphere_only(meas, hyp, window)
                timings["off_sphere"] = timings.get("off_sphere", 0.0) + time.perf_counter() - t
                if found is not None:
                    return dataclasses.replace(found, d_los_m=hyp.distance_m, signature=meas.sig,
                                               los=hyps, metric=opt.metric)
            return LocateResult(status="no_los", message=f"the sphere of radius "
                                f"{hyp.distance_m:.3f} m about the base station has no candidate "
                                "inside the room", d_los_m=hyp.distance_m, signature=meas.sig,
                                los=hyps, metric=opt.metric)
        problem = self.problem(grid, hyp.distance_m, window)
        timings["setup"] = timings.get("setup", 0.0) + time.perf_counter() - t
        if not prior.fixed:  # the axis is fitted too: the same stages, five parameters
            return self._search_axis(meas, hyp, hyps, timings, prior, problem, grid, ctx_coarse,
                                     ctx)
        t = time.perf_counter()
        match = grid_match(problem, ctx_coarse, grid)
        timings["grid"] = timings.get("grid", 0.0) + time.perf_counter() - t
        t = time.perf_counter()
        mirrors = self._mirrors(problem)
        modes = self._modes(grid, match, near_m=problem.near_m, mirrors=mirrors)
        starts = [ModeFit(grid.positions[i], problem.model.speed_m_s, float(match[i]))
                  for i in modes]
        inner = [ModeFit(grid.positions[i], problem.model.speed_m_s, float(match[i]))
                 for i in self._inner_modes(grid, match, modes)]
        fits, model_error = refine_modes(problem, ctx_coarse, ctx, starts, mirrors=mirrors,
                                         options=opt, inner=inner)
        timings["refine"] = timings.get("refine", 0.0) + time.perf_counter() - t
        k_eff = ctx.s.size / self.pulses.pulse_width
        dec = decide(fits, k_eff=k_eff, ambiguity_evidence=opt.ambiguity_evidence,
                     near_m=problem.near_m)
        if problem.metric == K.WLS:  # stage 8: goodness of fit, a blocked LoS (blocked.py)
            dec = los_check(dec, k_eff=k_eff, false_alarm=opt.fit_false_alarm)
        rejected = dec if dec.status == "los_blocked" else None
        located = None
        if problem.metric == K.WLS and opt.off_sphere and self._needs_off_sphere(dec, ctx,
                                                                                  problem.axis):
            # stage 9: off the sphere, and a body beside the receiver (offsphere.py)
            t = time.perf_counter()
            dec, located = self._off_sphere(meas, hyp, window, dec, problem.axis,
                                            np.array([f.position_m for f in fits]))
            timings["off_sphere"] = timings.get("off_sphere", 0.0) + time.perf_counter() - t
            if dec is rejected and opt.shadow_schedule.enabled:
                # stage 8b: stage 9 left stage 8's verdict; the LoS clear, a body's shadow
                t = time.perf_counter()
                dec = self._shadow(dec, grid, ctx_coarse, ctx, problem.axis, k_eff)
                timings["shadow"] = timings.get("shadow", 0.0) + time.perf_counter() - t
            if dec.status == "ok" and opt.table_schedule.enabled:
                # stage 9c: an unknown table under the receiver (furniture.py)
                t = time.perf_counter()
                dec = self._table(dec, grid, ctx_coarse, ctx, problem.axis, k_eff)
                timings["table"] = timings.get("table", 0.0) + time.perf_counter() - t
        if problem.metric == K.WLS and opt.off_sphere and opt.off_sphere_schedule.doubt:
            # stage 9's last step: an ok that cannot be trusted (offsphere.doubt)
            dec = doubted(dec, self._doubt(dec, k_eff))
        return _result(dec, dec.best, grid=grid, first_mode=modes[0], match=match, meas=meas,
                       hyp=hyp, hyps=hyps, ctx=ctx, model_error=model_error, metric=opt.metric,
                       axis=problem.axis, axis_error_deg=0.0, located=located)

    def _shadow(self, dec: Decision, grid: SphereGrid, ctx_coarse: MatchContext,
                ctx: MatchContext, axis: np.ndarray, k_eff: float) -> Decision:
        """Stage 8b (:mod:`~workbench.match.shadow`): the LoS clear and an unknown body's
        shadow, searched on the LoS sphere and judged against the rejected answer."""
        opt = self.options
        fits = shadow_search(self.model, grid.positions, grid.index,
                             base_m=np.asarray(self.scene.base_position_m, dtype=float),
                             room_m=np.asarray(self.scene.room.size_m, dtype=float),
                             speed_m_s=dec.best.speed_m_s, ctx_coarse=ctx_coarse, ctx=ctx,
                             table_coarse=self.table_coarse, table=self.table, axis=axis,
                             sch=opt.shadow_schedule)
        return judge_shadow(dec, fits, k_eff=k_eff, evidence=opt.ambiguity_evidence,
                            false_alarm=opt.false_alarm, separation_m=opt.separation_m)

    def _table(self, dec: Decision, grid: SphereGrid, ctx_coarse: MatchContext,
               ctx: MatchContext, axis: np.ndarray, k_eff: float) -> Decision:
        """Stage 9c (:mod:`~workbench.match.furniture`): an unknown table under the receiver,
        searched on the LoS sphere and judged against the ``ok`` answer."""
        opt = self.options
        fits = table_search(self.model, grid.positions, grid.index,
                            base_m=np.asarray(self.scene.base_position_m, dtype=float),
                            room_m=np.asarray(self.scene.room.size_m, dtype=float),
                            speed_m_s=dec.best.speed_m_s, ctx_coarse=ctx_coarse, ctx=ctx,
                            table_coarse=self.table_coarse, table=self.table, axis=axis,
                            sch=opt.table_schedule, answer_m=dec.best.position_m,
                            far_m=opt.separation_m)
        return judge_table(dec, fits, k_eff=k_eff, evidence=opt.ambiguity_evidence,
                           separation_m=opt.separation_m)

    def _off_sphere_only(self, meas: Measurement, hyp: LosHypothesis,
                         window: tuple[float, float]) -> LocateResult | None:
        """Stage 9 where the LoS sphere holds no candidate: a result located from the
        reflections, ``los_blocked``, or None (:mod:`workbench.match.offsphere`)."""
        found = self._off_sphere_fits(hyp, None, self.receiver_axis, self._common_window(
            meas, window, None, self.receiver_axis))
        if found is None:
            return None
        v, fit, ctx_f = found
        if v.located is None or fit is None:
            return None
        return LocateResult(status="los_blocked", message=v.message,
                            position_m=v.located.position_m.copy(), chi2=fit.chi2,
                            speed_m_s=self.model.speed_m_s, context=ctx_f,
                            noise_std=meas.sigma_raw,
                            axis=np.asarray(self.receiver_axis, dtype=float).copy())

    def _off_sphere(self, meas: Measurement, hyp: LosHypothesis, window: tuple[float, float],
                    dec: Decision, axis: np.ndarray, starts: np.ndarray
                    ) -> tuple[Decision, np.ndarray | None]:
        """Stage 9 (where the screen sends a capture, :meth:`_needs_off_sphere`): the
        blocked-LoS hypothesis searched inside the sphere and judged against the sphere's
        answer, then a body beside the receiver at the refined modes ``starts`` (N, 3) and
        their mirror images (:mod:`workbench.match.offsphere`); the decision, and the
        position located from the reflections (or None)."""
        sch = self.options.off_sphere_schedule
        common = self._common_window(meas, window, dec, axis)
        located = None
        side = None
        found = self._off_sphere_fits(hyp, dec, axis, common)
        if found is not None:
            v1 = found[0]
            if (v1.blocked and found[1] is not None and sch.side and sch.h1_against_side
                    and dec.status in ("ok", "ambiguous")):
                # H1 must beat the LoS clear with a body beside the receiver too, not only
                # the bare sphere: both bodies have their direction fitted (h1_turns_deg)
                side = self._side_verdict(dec, axis, starts, common)
                if side[1] and side[1][0].chi2 < common[3]:
                    v2 = judge(side[1][0].chi2, [found[1]], k_eff=common[2],
                               evidence=self.options.ambiguity_evidence,
                               fit_false_alarm=self.options.false_alarm,
                               near_m=self.options.separation_m,
                               h0_position_m=side[1][0].position_m)
                    v1 = v1 if v2.blocked else v2
            dec, located = self._apply(dec, v1)
        if sch.side and dec.status in ("ok", "ambiguous"):
            v, side_fits = side if side is not None else self._side_verdict(dec, axis, starts,
                                                                              common)
            if v.moved is None:
                dec = self._apply(dec, v)[0]
            else:  # the side fit is the answer (offsphere.side_move)
                dec = self._side_moved(dec, v.moved, v.message, side_fits,
                                       None if found is None else found[1], axis, common)
        return dec, located

    def _side_moved(self, dec: Decision, moved: OffSphereFit, message: str,
                    side_fits: list[OffSphereFit], h1: OffSphereFit | None, axis: np.ndarray,
                    common: tuple[MatchContext, MatchContext, float, float]) -> Decision:
        """The side test's win as the decision (:func:`~workbench.match.offsphere.side_move`),
        against the best off-sphere fit ``h1``, the decision's alternatives (rescored on the
        common window) and the other side fits."""
        _, ctx_f, k_eff, _ = common
        # H1's fit first: a rival stage 9 listed is its position (scored here without a body)
        others: list[tuple[np.ndarray, float]] = [] if h1 is None else [(h1.position_m, h1.chi2)]
        if dec.alternatives:
            x = np.array([a.position_m for a in dec.alternatives])
            chi = -scores(self.model, x, np.array([a.speed_m_s for a in dec.alternatives]),
                          ctx_f, self.table, K.WLS, axis=axis)
            others += [(x[i], float(chi[i])) for i in range(len(x))]
        others += [(f.position_m, f.chi2) for f in side_fits if f is not moved]
        return side_move(dec, moved, others, message=message, k_eff=k_eff,
                         evidence=self.options.ambiguity_evidence,
                         near_m=self.options.separation_m)

    def _needs_off_sphere(self, dec: Decision, ctx: MatchContext, axis: np.ndarray) -> bool:
        """Whether stage 9 searches this capture: the cheap screen
        (:func:`~workbench.match.offsphere.screen`, with the answer's unexplained share on
        the window ``ctx``), or without it ``trigger_chi2``."""
        sch = self.options.off_sphere_schedule
        if not sch.screen:
            return dec.status == "los_blocked" or dec.best.chi2 > sch.trigger_chi2
        e = expected_envelopes(self.model, dec.best.position_m[None], dec.best.speed_m_s,
                               axis=axis, t_origin_s=ctx.t_origin_s, table=self.table,
                               comp=ctx.comp)[0]
        return screen(dec.status, dec.best.chi2, dec.best.position_m,
                      base_m=np.asarray(self.scene.base_position_m, dtype=float),
                      room_m=np.asarray(self.scene.room.size_m, dtype=float),
                      resolution_m=self._resolution_m(),
                      sch=sch, unexplained=unexplained_share(ctx.s, ctx.w, e[:ctx.s.size])
                      ) is not None

    def _doubt(self, dec: Decision, k_eff: float) -> str | None:
        """Why the answer ``dec`` cannot be trusted, or None
        (:func:`~workbench.match.offsphere.doubt`; docs/blocked-los.md "Unknown furniture")."""
        return doubt(dec.status, dec.best.chi2, dec.best.position_m, k_eff=k_eff,
                     base_m=np.asarray(self.scene.base_position_m, dtype=float),
                     room_m=np.asarray(self.scene.room.size_m, dtype=float),
                     resolution_m=self._resolution_m(),
                     sch=self.options.off_sphere_schedule, false_alarm=self.options.false_alarm)

    def _resolution_m(self) -> float:
        """The pulse's correlation length in metres (its width in samples at the signature
        rate times the sound speed): the screen's and the doubt step's resolution."""
        p = self.pulses
        return p.pulse_width * p.table.sample_period_s * p.chain.speed_m_s

    def _apply(self, dec: Decision, v: Verdict) -> tuple[Decision, np.ndarray | None]:
        """A verdict of stage 9 applied to the decision: a rival makes it ``ambiguous``, a
        win ``los_blocked``; with the located position (or None)."""
        if v.rival is not None and dec.status in ("ok", "ambiguous"):
            alt = ModeFit(v.rival.position_m.copy(), self.model.speed_m_s, -v.rival.chi2,
                          chi2=v.rival.chi2)
            msg = f"{dec.message}; {v.message}" if dec.message else v.message
            alts, ratios = list(dec.alternatives), list(dec.likelihood_ratios)
            # a rival at an alternative already listed is that alternative (measured:
            # golden cases listed one position twice, 0-2 mm apart): no duplicate
            near = [i for i, a in enumerate(alts) if np.linalg.norm(
                np.asarray(a.position_m) - alt.position_m) < self.options.separation_m]
            if near:
                ratios[near[0]] = min(ratios[near[0]], v.rival_ratio)  # L_best / L_alt
            else:
                alts.append(alt)
                ratios.append(v.rival_ratio)
            return (dataclasses.replace(dec, status="ambiguous", message=msg,
                                        alternatives=alts, likelihood_ratios=ratios), None)
        if not v.blocked:
            return dec, None
        return (dataclasses.replace(dec, status="los_blocked", alternatives=[],
                                    likelihood_ratios=[], message=v.message),
                None if v.located is None else v.located.position_m.copy())

    def _common_window(self, meas: Measurement, window: tuple[float, float],
                       dec: Decision | None, axis: np.ndarray
                       ) -> tuple[MatchContext, MatchContext, float, float]:
        """Stage 9's common window (``early_m`` before the LoS window): its coarse and
        full-rate contexts, k_eff, and the sphere answer's chi^2 on it (inf: no answer)."""
        sch = self.options.off_sphere_schedule
        ext = (max(0.1, window[0] - sch.early_m), window[1])
        ctx_c = match_context(meas.sig_coarse, meas.sigma_z_coarse, chain=self.coarse,
                              window=ext, lag=0, uncertainty=self.uncertainty)
        ctx_f = match_context(meas.sig, meas.sigma_z, chain=self.chain, window=ext, lag=0,
                              uncertainty=self.uncertainty)
        k_eff = ctx_f.s.size / self.pulses.pulse_width
        h0 = np.inf if dec is None else -float(scores(
            self.model, dec.best.position_m[None], np.array([dec.best.speed_m_s]), ctx_f,
            self.table, K.WLS, axis=axis)[0])
        return ctx_c, ctx_f, k_eff, h0

    def _side_verdict(self, dec: Decision, axis: np.ndarray, starts: np.ndarray,
                      common: tuple[MatchContext, MatchContext, float, float]
                      ) -> tuple[Verdict, list[OffSphereFit]]:
        """A body beside the receiver, LoS clear (:func:`~workbench.match.offsphere.side_search`)
        at the refined modes ``starts``, their mirrors and a grid on the LoS sphere, judged
        against the sphere's answer; with the side fits."""
        opt, sch = self.options, self.options.off_sphere_schedule
        ctx_c, ctx_f, k_eff, h0 = common
        base = np.asarray(self.scene.base_position_m, dtype=float)
        room = np.asarray(self.scene.room.size_m, dtype=float)
        near = opt.separation_m  # a side fit near the answer cannot be its rival
        x = side_starts(starts, base, room)
        if sch.side_grid:  # the LoS sphere, candidates within the first lattice's reach
            r = float(np.linalg.norm(dec.best.position_m - base))
            x = np.vstack([x, sphere_grid(base, r, room, step_rad=min(
                2.0 * sch.step_rad, 2.0 * sch.side_lattices[0][0] / r),
                min_height_m=opt.min_height_m, max_height_m=opt.max_height_m).positions])
        x = x[np.linalg.norm(x - dec.best.position_m, axis=1) > near]
        fits = side_search(self.model, x, base_m=base,
                           room_m=room, speed_m_s=self.model.speed_m_s, ctx_coarse=ctx_c,
                           ctx=ctx_f, table_coarse=self.table_coarse, table=self.table,
                           axis=axis, sch=sch)
        # the side fit's own freedom counts against it as a rival, except where a missing
        # wall echo costs the answer nothing (its echo arrives with its LoS: merged_paths)
        free = sch.side_rival_freedom and merged_paths(
            dec.best.position_m, base, room, within_m=self._resolution_m(),
            min_image_sep_m=sch.min_image_sep_m) is None
        return judge_side(h0, dec.best.position_m, fits, k_eff=k_eff,
                          evidence=opt.ambiguity_evidence, near_m=sch.side_near_m,
                          fit_false_alarm=opt.false_alarm if sch.side_moves else None,
                          move_chi2=sch.side_move_chi2, move_evidence=opt.ambiguity_evidence * (
                              len(x) * len(SIDE_DIRECTIONS) * len(sch.side_coarse_gaps_m)
                              if sch.side_move_trials else 1),
                          freedom=float(side_configurations(sch)) if free else 1.0), fits

    def _off_sphere_fits(self, hyp: LosHypothesis, dec: Decision | None, axis: np.ndarray,
                         common: tuple[MatchContext, MatchContext, float, float]
                         ) -> tuple[Verdict, OffSphereFit | None, MatchContext] | None:
        """The off-sphere search on the common window and its verdict against ``dec``'s
        best fit (None: the sphere holds no candidate), with the best H1 fit and the window."""
        opt, sch = self.options, self.options.off_sphere_schedule
        ctx_c, ctx_f, k_eff, h0 = common
        fits = off_sphere_search(
            self.model, base_m=np.asarray(self.scene.base_position_m, dtype=float),
            room_m=np.asarray(self.scene.room.size_m, dtype=float), d_first=hyp.distance_m,
            speed_m_s=self.model.speed_m_s, ctx_coarse=ctx_c, ctx=ctx_f,
            table_coarse=self.table_coarse, table=self.table, axis=axis, sch=sch,
            min_height_m=opt.min_height_m, max_height_m=opt.max_height_m)
        v = judge(h0, fits, k_eff=k_eff, evidence=opt.ambiguity_evidence,
                  fit_false_alarm=opt.false_alarm, near_m=opt.separation_m,
                  h0_position_m=None if dec is None else dec.best.position_m)
        return v, (fits[0] if fits else None), ctx_f

    def _search_axis(self, meas: Measurement, hyp: LosHypothesis, hyps: list[LosHypothesis],
                     timings: dict[str, float], prior: AxisPrior, problem: Problem,
                     grid: SphereGrid, ctx_c: MatchContext, ctx: MatchContext) -> LocateResult:
        """Stages 4-7 with the receiver axis fitted (:mod:`workbench.match.axis_refine`)."""
        opt, asch = self.options, self.options.axis_schedule
        k_eff = ctx.s.size / self.pulses.pulse_width
        t = time.perf_counter()
        match, grid_axes = grid_with_axes(problem, ctx_c, grid, prior, k_eff, asch)
        timings["grid"] = timings.get("grid", 0.0) + time.perf_counter() - t
        t = time.perf_counter()
        mirrors = self._mirrors(problem)
        modes = self._modes(grid, match, near_m=problem.near_m, mirrors=mirrors)
        if asch.extra_modes:
            modes = pick_modes(grid, match, n=asch.extra_modes, separation_m=opt.separation_m,
                               picked=modes, pool=opt.schedule.mode_pool)
        starts = [(grid.positions[i], grid_axes[i]) for i in modes]
        afits, model_error = refine_modes_axis(
            problem, ctx_c, ctx, starts, mirrors=mirrors, prior=prior, k_eff=k_eff,
            schedule=asch, refine=opt.refine, estimate_model_error=opt.estimate_model_error,
            amplitude_uncertainty=opt.amplitude_uncertainty, wls=problem.metric == K.WLS)
        # every mode is judged by its fit and its axis's prior: a posterior
        judged = [dataclasses.replace(a.fit, chi2=a.posterior) for a in afits]
        dec = decide(judged, k_eff=k_eff, ambiguity_evidence=opt.ambiguity_evidence,
                     near_m=problem.near_m)
        b = next(i for i, f in enumerate(judged) if f is dec.best)
        best = afits[b]
        weights = ctx_c if model_error is None else ctx_c.reweighted(
            model_error[0] ** 2, model_error[1] ** 2)
        score = axis_score(problem, weights, best.fit.position_m, best.fit.speed_m_s,
                           interp=True)
        axis_err = axis_uncertainty(score, prior, best.axis, k_eff,
                                    dispersion=max(1.0, best.fit.chi2))
        timings["refine"] = timings.get("refine", 0.0) + time.perf_counter() - t
        if problem.metric == K.WLS:  # stage 8 on the fit itself (not the prior): blocked.py
            checked = los_check(dataclasses.replace(dec, best=best.fit), k_eff=k_eff,
                                false_alarm=opt.fit_false_alarm)
            if checked.status == "los_blocked":
                dec = dataclasses.replace(dec, status="los_blocked", message=checked.message,
                                          alternatives=[], likelihood_ratios=[])
        return _result(dec, best.fit, grid=grid, first_mode=modes[0], match=match, meas=meas,
                       hyp=hyp, hyps=hyps, ctx=ctx, model_error=model_error, metric=opt.metric,
                       axis=best.axis, axis_error_deg=axis_err, axis_prior=prior.source)

    def _contexts(self, meas: Measurement, d_los: float
                  ) -> tuple[tuple[float, float], MatchContext, MatchContext]:
        """Stage 1b: the matching window, and the coarse and full-rate contexts on it."""
        opt = self.options
        window = matching_window(meas.sig, meas.sigma_z, d_los, pulse_m=self.pulses.pulse_m,
                                 chain=self.chain, window_m=opt.window_m,
                                 paper_window=opt.metric in ("m1", "m2"),
                                 max_window_m=opt.max_window_m, max_distance_m=opt.max_distance_m)
        lag = opt.xspec_lag if opt.metric == "xspec" else 0
        ctx_coarse = match_context(meas.sig_coarse, meas.sigma_z_coarse, chain=self.coarse,
                                   window=window, lag=lag, uncertainty=self.uncertainty)
        ctx = match_context(meas.sig, meas.sigma_z, chain=self.chain, window=window,
                            lag=lag * opt.coarse_factor, uncertainty=self.uncertainty)
        return window, ctx_coarse, ctx

    def _candidates(self, d_los: float) -> SphereGrid:
        """Stage 3: the grid on the LoS sphere (a prior over the position restricts it here)."""
        opt, scene = self.options, self.scene
        return sphere_grid(scene.base_position_m, d_los, scene.room.size_m,
                           step_rad=opt.grid_step_rad, step_m=opt.grid_step_m,
                           min_height_m=opt.min_height_m, max_height_m=opt.max_height_m)

    def _mirrors(self, problem: Problem) -> list[Mirror]:
        """Stage 5a: the scene's mirror planes (docs/mirror-ambiguity.md)."""
        sch = self.options.schedule
        return mirror_planes(problem.base_m, problem.room_m, near_m=problem.near_m,
                             base_axis=np.asarray(self.scene.base_axis, dtype=float),
                             max_axis_deg=sch.mirror_axis_deg, diagonals=sch.mirror_diagonals)

    def _modes(self, grid: SphereGrid, match: np.ndarray, *, near_m: float,
               mirrors: list[Mirror]) -> list[int]:
        """Stage 5b: the best well-separated candidates, and two near ones with a mirror."""
        opt = self.options
        modes = pick_modes(grid, match, n=opt.n_modes, separation_m=opt.separation_m,
                           pool=opt.schedule.mode_pool)
        if mirrors:
            modes = pick_modes(grid, match, n=opt.n_near_modes, separation_m=near_m,
                               picked=modes, pool=opt.schedule.mode_pool)
        return modes

    def _inner_modes(self, grid: SphereGrid, match: np.ndarray, modes: list[int]) -> list[int]:
        """Stage 6d's starts: the grid's best candidates at least ``inner_separation_m`` from every
        mode and each other (``RefineSchedule.inner_modes`` of them): inside a mode's 0.5 m,
        where a second optimum is never refined otherwise (:func:`refine_modes`)."""
        sch = self.options.schedule
        if sch.inner_modes == 0:
            return []
        return pick_modes(grid, match, n=sch.inner_modes, separation_m=sch.inner_separation_m,
                          picked=modes, pool=sch.mode_pool)[len(modes):]

    def problem(self, grid: SphereGrid, r_los: float, window: tuple[float, float]) -> Problem:
        """The refinement problem of one LoS hypothesis: the ray model of the region of
        its candidates ``grid`` and of the window's path lengths, with everything
        else the stages need from this locator (:class:`~workbench.match.refine.Problem`)."""
        opt = self.options
        model = region_model(self.scene, grid, window_m=window, pulse_m=self.pulses.pulse_m,
                             margin_m=opt.schedule.region_margin_m,
                             max_distance_m=opt.max_distance_m)
        return Problem(model=model, los_model=self.model, axis=self.receiver_axis,
                       pulses=self.pulses, metric=METRICS[opt.metric],
                       base_m=np.asarray(self.scene.base_position_m),
                       room_m=np.asarray(self.scene.room.size_m), r_los=r_los,
                       step_rad=grid.step_rad, speed_rel_unc=self.uncertainty.speed_rel,
                       estimate_speed=opt.estimate_speed, false_alarm=opt.false_alarm,
                       schedule=opt.schedule)


def refine_modes(problem: Problem, ctx_coarse: MatchContext, ctx: MatchContext,
                 starts: list[ModeFit], *, mirrors: list[Mirror], options: LocateOptions,
                 inner: list[ModeFit] | None = None
                 ) -> tuple[list[ModeFit], tuple[float, float] | None]:
    """Stages 5-6 of the module docstring: every mode refined and fitted; the model error.

    Returns the refined modes with their full-rate chi^2 (stated weights) and the
    model error (eps, timing scale) they were finally fitted with (None unless wls).
    ``inner``: starts inside the modes' separation (:meth:`Locator._inner_modes`), refined
    last with the same scans and weights; one is kept only where it lands farther than
    ``near_m`` from every refined mode and fits better than the best of them (stage 6d:
    the modes, the model error and every other answer stay as they were).
    """
    sch, opt = problem.schedule, options
    c0 = problem.model.speed_m_s
    wls = problem.metric == K.WLS
    model_error = (opt.amplitude_uncertainty, 1.0) if wls else None
    if not opt.refine:
        return with_chi2(problem, ctx, starts), model_error

    def finish(fit: ModeFit, weights: MatchContext, h: float, reach: float) -> ModeFit:
        scanned = fine_scans(problem, weights, fit.position_m, c0)
        return with_chi2(problem, ctx, [polish(problem, weights, scanned, step_m=h,
                                               reach_m=reach)])[0]

    # Stage 1, every mode: the scan about its grid point and its fit.
    fits = with_chi2(problem, ctx, [first_scan(problem, ctx_coarse, s.position_m, c0,
                                               start="narrow") for s in starts])
    wide = min(f.chi2 for f in fits) > sch.second_opinion_chi2
    if wide:
        # Even the best fit is worse than the noise and the stated model errors
        # explain: the model is off, its landscape is shifted, and a mode's true
        # optimum may lie outside the scans about its grid point. Second opinion:
        # every mode again with the wide scans; per mode the better fit is kept.
        wider = with_chi2(problem, ctx, [first_scan(problem, ctx_coarse, s.position_m, c0,
                                                    start="wide") for s in starts])
        fits = [w if w.chi2 < f.chi2 else f for f, w in zip(fits, wider, strict=True)]
    # Stage 2 for the best mode with the stated weights: fine scans, polish; there
    # the capture's own model error is estimated.
    b = _best(fits)
    done = {b: finish(fits[b], ctx_coarse, sch.polish_step_m, sch.polish_reach_m)}
    weights, h, reach = ctx_coarse, sch.polish_step_m, sch.polish_reach_m
    if wls and opt.estimate_model_error:
        eps2, lam2 = model_error_scales(problem, ctx_coarse, done[b],
                                        amplitude_uncertainty=opt.amplitude_uncertainty)
        # skipped when the capture needs nearly all of the stated uncertainty anyway
        if eps2 < sch.model_error_keep * opt.amplitude_uncertainty**2 or lam2 < sch.model_error_keep:
            model_error = (float(np.sqrt(eps2)), float(np.sqrt(lam2)))
            weights = ctx_coarse.reweighted(eps2, lam2)
            h, reach = sch.polish_step_fitted_m, sch.polish_reach_fitted_m
            done = {}
    # Stage 2 for every mode on an equal footing: fine scans and polish with those
    # weights. (Refining only the best, or skipping modes that looked clearly worse,
    # missed the mirror of a symmetric room: caught on a ripple 1-3 cm from its
    # optimum, it looked worse than it is.)
    fits = [done[j] if j in done else finish(f, weights, h, reach) for j, f in enumerate(fits)]
    # Mirror images of the estimate are refined and judged like modes: the grid and
    # the scans find them only by luck of the ripples; nothing is assumed about
    # their fit. A mode already there keeps the better of the two fits.
    b = _best(fits)
    for xm in mirror_images(fits[b].position_m, mirrors, room_m=problem.room_m,
                            near_m=problem.near_m):
        rm = finish(ModeFit(xm, c0, -np.inf), weights, h, reach)
        near = [j for j, f in enumerate(fits)
                if np.linalg.norm(f.position_m - xm) <= problem.near_m]
        if not near:
            fits.append(rm)
            continue
        j = min(near, key=lambda j: fits[j].chi2)
        if rm.chi2 < fits[j].chi2:
            fits[j] = rm
    # Stage 6d: inner starts, kept only where they find a better optimum of their own;
    # one whose first scan is clearly worse than the best fit (the ambiguity test's
    # likelihood ratio) is not refined further (a saving: the fine scans and polish gain
    # far less than that).
    k_eff = ctx.s.size / problem.pulses.pulse_width
    for s in inner or []:
        f = with_chi2(problem, ctx, [first_scan(problem, ctx_coarse, s.position_m, c0,
                                                start="wide" if wide else "narrow")])[0]
        top = min(g.chi2 for g in fits)
        if (f.chi2 - top) * k_eff / max(1.0, top) >= 2.0 * np.log(opt.ambiguity_evidence):
            continue
        f = finish(f, weights, h, reach)
        if (f.chi2 < min(g.chi2 for g in fits)
                and all(np.linalg.norm(f.position_m - g.position_m) > problem.near_m
                        for g in fits)):
            fits.append(f)
    return fits, model_error


def _result(dec: Decision, best: ModeFit, *, grid: SphereGrid, first_mode: int,
            match: np.ndarray, meas: Measurement, hyp: LosHypothesis,
            hyps: list[LosHypothesis], ctx: MatchContext,
            model_error: tuple[float, float] | None, metric: str, axis: np.ndarray,
            axis_error_deg: float, axis_prior: str = "fixed",
            located: np.ndarray | None = None) -> LocateResult:
    """The result of one LoS hypothesis' search: the decision, its best fit (``best``, the
    fit itself where the decision judged a posterior), the grid and the measurement."""
    return LocateResult(
        status=dec.status, message=dec.message,
        position_m=located if dec.status == "los_blocked" else best.position_m,
        grid_position_m=grid.positions[first_mode],
        alternatives_m=[a.position_m for a in dec.alternatives],
        alternatives_chi2=[a.chi2 for a in dec.alternatives],
        alternatives_likelihood_ratio=list(dec.likelihood_ratios), d_los_m=hyp.distance_m,
        match_value=best.value, chi2=best.chi2, model_error=model_error,
        speed_m_s=best.speed_m_s, candidates_m=grid.positions, theta=grid.theta,
        phi=grid.phi, grid_index=grid.index, grid_shape=grid.shape, match=match,
        signature=meas.sig, context=ctx, los=hyps, noise_std=meas.sigma_raw,
        metric=metric, axis=np.asarray(axis, dtype=float).copy(), axis_error_deg=axis_error_deg,
        axis_prior=axis_prior)


def _best(fits: list[ModeFit]) -> int:
    return int(np.argmin([f.chi2 for f in fits]))


def _total(timings: dict[str, float], t_start: float) -> dict[str, float]:
    out = dict(timings)
    out["total"] = time.perf_counter() - t_start
    return out


def locate(scene: Scene, samples: ArrayLike | CaptureLike, *, t0_s: float | None = None,
           options: LocateOptions | None = None, **kwargs: Any) -> LocateResult:
    """One-shot convenience: ``Locator(scene, options).locate(samples, t0_s=t0_s)``."""
    return Locator(scene, options).locate(samples, t0_s=t0_s, **kwargs)
