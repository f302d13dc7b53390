"""The signature-matching locator (paper section 4.2), made robust and fast.

Algorithm for one capture:

1. **Signature and noise** (section 5.1): the chain's signature, and the
   capture's noise level measured out of band and carried through the chain.
2. **LoS** (step 1): first arrival above a false-alarm threshold
   (:mod:`workbench.match.los`), possibly two hypotheses.
3. **Candidates** (step 2): the paper's (theta, phi) grid on the sphere of
   radius d_LoS inside the room (:mod:`workbench.match.candidates`).
4. **Match** (steps 3-7): every candidate's expected signature, built from its
   rays and the tabulated baseband pulse (:mod:`workbench.match.pulse`), is
   compared with the measurement in a compiled loop (:mod:`._kernels`). This
   grid stage runs on a coarse signature (4x lower rate, narrower low-pass).
5. **Refinement** beyond the grid: each of the best well-separated modes (and,
   with the base station on a vertical mid-plane, two nearer ones) is scanned
   densely (3 mm, then 1.5 mm) on the sphere whose radius is the LoS distance
   corrected by the detector's modelled bias
   (:meth:`Locator._refine_scan`) and polished by a shrinking pattern search
   over position (radius included) and, with its prior, the speed of sound;
   the modes are compared at full rate.
6. **Model error** (wls): how much of the stated model uncertainty the
   capture needs is estimated from its residuals at the best mode
   (:meth:`Locator._error_scales`), and every mode gets its fine scans and
   polish with those weights, so that all are compared on an equal footing.
   A capture whose best fit is worse than its weights explain (chi^2 > 1 per
   sample) gets a second opinion first: every mode scanned again, wider. With
   the base station on a vertical mid-plane of the room, the mirror images of
   the estimate are refined and judged as modes too.
7. **Decision**: the best refined mode is the estimate; another mode whose
   fit is not clearly worse (likelihood ratio below ``ambiguity_evidence``)
   makes the result ``ambiguous`` and is listed as an alternative.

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
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from ..dsp.chain import (
    Chain,
    Signature,
    baseband_noise_std,
    build_chain,
    compensation,
    finish,
    raw_noise_std,
    signature,
    signature_time,
)
from ..errors import ParameterError
from ..physics.rays import RayModel
from ..scene import Scene
from . import _kernels as K
from .candidates import SphereGrid, sphere_grid, to_angles
from .los import LosHypothesis, detect_los
from .pulse import PulseTable, build_pulse_table

__all__ = ["METRICS", "LocateOptions", "LocateResult", "MatchContext", "Locator", "locate"]

#: Metric names and their kernel ids.
METRICS: dict[str, int] = {"wls": K.WLS, "m1": K.M1, "m2": K.M2, "ncc": K.NCC, "xspec": K.XSPEC}

Status = Literal["ok", "no_los", "ambiguous", "bad_capture"]

#: Standard deviation of rounding to whole ADC counts, counts.
_QUANTISATION_STD = float(np.sqrt(1.0 / 12.0))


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
        with those weights (``Locator._error_scales``).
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
    ambiguity_evidence: float = 100.0
    separation_m: float = 0.5
    n_modes: int = 4
    n_near_modes: int = 2  # used when the base station is on a vertical mid-plane
    xspec_lag: int = 2
    coarse_factor: int = 4
    max_distance_m: float = 15.0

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
        if self.ambiguity_evidence < 1:
            raise ParameterError("ambiguity_evidence must be >= 1")
        if self.n_modes < 1 or self.coarse_factor < 1 or self.xspec_lag < 0:
            raise ParameterError("n_modes and coarse_factor must be >= 1, xspec_lag >= 0")
        return self


@dataclass(frozen=True)
class MatchContext:
    """What a match value is computed against: the measured window and its weights."""

    t_origin_s: float  # time of the first sample of the extended window
    sample_period_s: float
    comp: np.ndarray  # (K + 2 lag,) compensation over the extended window
    s: np.ndarray  # (K,) measured signature on the window, unit RMS
    w: np.ndarray  # (K,) WLS weights
    lag: int
    window_m: tuple[float, float]
    # The terms of each sample's error variance (module docstring): noise, amplitude
    # per unit eps^2, and timing; w = 1 / (noise + eps^2 amp + lam^2 timing).
    var_noise: np.ndarray = field(default_factory=lambda: np.zeros(0))
    var_amp: np.ndarray = field(default_factory=lambda: np.zeros(0))
    var_time: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def reweighted(self, eps2: float, lam2: float) -> MatchContext:
        """The same window, weights with the amplitude term eps^2 and the timing term x lam^2."""
        var = np.maximum(self.var_noise + eps2 * self.var_amp + lam2 * self.var_time, 1e-12)
        return dataclasses.replace(self, w=np.ascontiguousarray(1.0 / var))


@dataclass(frozen=True)
class LocateResult:
    """The outcome of locating one capture.

    candidates_m (N, 3), theta, phi, match (N,): the grid stage (match higher
    is better; the heat map). position_m: the refined estimate (None unless
    status is "ok" or "ambiguous"). alternatives_m: other modes that fit
    (nearly) as well. chi2: WLS chi^2 of the estimate over the window, per
    sample (with the stated model uncertainties: about 1 or less when the model
    explains the capture). model_error: (relative amplitude uncertainty, scale of
    the timing term) the estimate was finally fitted with, as estimated from the
    capture's residuals (stage 3), or the stated ``(amplitude_uncertainty, 1.0)``
    where that stage did not lower them; None for other metrics. timings_s:
    seconds per stage and "total".
    """

    status: Status
    message: str = ""
    position_m: np.ndarray | None = None
    grid_position_m: np.ndarray | None = None
    alternatives_m: list[np.ndarray] = field(default_factory=list)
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
        self.chain = build_chain(scene)
        coarse_dec = scene.signal.decimation * opt.coarse_factor
        self.coarse = build_chain(scene, decimation=coarse_dec,
                                  band_hz=0.4 * scene.signal.adc_rate_hz / coarse_dec)
        self.table = build_pulse_table(self.chain)
        # The grid stage only ranks candidates: its pulse is cut at 1e-3 of its peak
        # (27 taps instead of 49) and read at the nearest of 64 sub-sample phases;
        # the refinement uses the full, interpolated one.
        self.table_coarse = build_pulse_table(self.coarse, tolerance=1e-3, phases=64)
        # Correlation length of the signature's noise in samples: the matched filter's
        # output noise has the pulse's autocorrelation rho, and a sum of K squared
        # correlated residuals carries about K / sum_k rho_k^2 degrees of freedom
        # (Bartlett).
        p2 = self.table.re[0].astype(float) ** 2 + self.table.im[0].astype(float) ** 2
        self._pulse_width = float(np.sum(p2) / np.max(p2))
        self._rise_s = _half_rise(self.table)
        self.model = RayModel.build(scene, max_distance=opt.max_distance_m)
        axis = opt.receiver_axis if opt.receiver_axis is not None else scene.receiver_axis
        v = np.asarray(axis, dtype=float)
        if not np.linalg.norm(v) > 0:
            raise ParameterError("receiver_axis must not be the zero vector")
        self.receiver_axis = v / np.linalg.norm(v)
        t = scene.air.temperature_c + 273.15
        self._u_speed = opt.temperature_uncertainty_c / (2.0 * t)  # dc/c = dT / 2T

    def with_options(self, **changes: Any) -> Locator:
        """A new locator for the same scene with some options changed."""
        return Locator(self.scene, dataclasses.replace(self.options, **changes))

    # -- prediction -----------------------------------------------------------------

    def predict(self, position_m: ArrayLike, *, receiver_axis: ArrayLike | None = None,
                n_samples: int = 12500, t0_s: float = 0.0) -> Signature:
        """Expected signature of one pose, normalised like a measured one (fast path)."""
        x = np.asarray(position_m, dtype=float).reshape(1, 3)
        axis = self.receiver_axis if receiver_axis is None else np.asarray(receiver_axis, float)
        rays = self.model.rays(x, receiver_axis=axis)
        t = signature_time(n_samples, t0_s=t0_s, chain=self.chain)
        # the kernel's compensation is switched off (ones): finish() applies it
        env = np.empty((1, t.size))
        tab = self.table
        K.envelopes(rays.distance, rays.amplitude, np.array([1.0 / self.model.speed_m_s]),
                    float(t[0]), float(tab.sample_period_s), tab.re, tab.im, tab.center,
                    tab.phases, tab.carrier_hz, tab.cis_re, tab.cis_im, np.ones(t.size), env)
        return finish(env[0], t, chain=self.chain)

    def score(self, result: LocateResult, position_m: ArrayLike, *,
              receiver_axis: ArrayLike | None = None) -> float:
        """Match value of one pose against a located capture (full rate, result's window)."""
        if result.context is None:
            raise ParameterError(f"a result with status {result.status!r} has no match context")
        x = np.asarray(position_m, dtype=float).reshape(1, 3)
        axis = self.receiver_axis if receiver_axis is None else np.asarray(receiver_axis, float)
        speed = result.speed_m_s or self.model.speed_m_s
        return float(self._scores(self.model, x, np.array([speed]), result.context, self.table,
                                  METRICS[result.metric], axis)[0])

    def _scores(self, model: RayModel, x: np.ndarray, speeds: np.ndarray, ctx: MatchContext,
                table: PulseTable, metric: int, axis: np.ndarray | None = None,
                chunk: int = 4096, interp: bool = True) -> np.ndarray:
        out = np.empty(x.shape[0])
        ax = self.receiver_axis if axis is None else axis
        for i in range(0, x.shape[0], chunk):
            rays = model.rays(x[i:i + chunk], receiver_axis=ax)
            K.scores(rays.distance, rays.amplitude, 1.0 / speeds[i:i + chunk], ctx.t_origin_s,
                     ctx.sample_period_s, table.re, table.im, table.center, table.phases,
                     table.carrier_hz, table.cis_re, table.cis_im, ctx.comp, ctx.s, ctx.w,
                     metric, ctx.lag, interp, out[i:i + chunk])
        return out

    # -- measurement side -------------------------------------------------------------

    def _context(self, sig: Signature, sigma_z: float, chain: Chain, window: tuple[float, float],
                 lag: int) -> MatchContext:
        """Window, unit-RMS measured samples and WLS weights (module docstring)."""
        opt = self.options
        c = chain.speed_m_s
        d = sig.distance_m
        ka = int(np.searchsorted(d, window[0]))
        kb = int(np.searchsorted(d, window[1]))
        ka = max(ka, lag)
        kb = min(kb, d.size - lag)
        if kb - ka < 8:
            raise _BadCapture(f"the window {window[0]:.2f}-{window[1]:.2f} m holds no samples of "
                              "this capture")
        s = sig.values[ka:kb]
        rms = float(np.sqrt(np.mean(s**2)))
        if not rms > 0:
            raise _BadCapture("the signature is zero over the matching window")
        s = s / rms
        comp = compensation(sig.time_s[ka - lag:kb + lag], chain=chain)
        sigma_k = sigma_z * comp[lag:lag + s.size] / (float(sig.scale) * rms)
        ds = np.gradient(s, chain.decimation / chain.adc_rate_hz)
        # The measured envelope |e + n| is biased up where the echo e is not well above
        # the noise: E|e + n|^2 = e^2 + sigma^2 (Rician). The model predicts e, so the
        # measurement is compared in its power-debiased form sqrt(max(s^2 - sigma^2, 0)).
        s = np.sqrt(np.maximum(s * s - sigma_k * sigma_k, 0.0))
        delay_unc = (d[ka:kb] * self._u_speed + opt.geometry_uncertainty_m) / c
        ctx = MatchContext(t_origin_s=float(sig.time_s[ka - lag]),
                           sample_period_s=chain.decimation / chain.adc_rate_hz,
                           comp=np.ascontiguousarray(comp), s=np.ascontiguousarray(s),
                           w=np.zeros(0), lag=lag, window_m=(float(d[ka]), float(d[kb - 1])),
                           var_noise=0.5 * sigma_k**2, var_amp=s * s,
                           var_time=(delay_unc * ds) ** 2)
        return ctx.reweighted(opt.amplitude_uncertainty**2, 1.0)

    def _window(self, sig: Signature, sigma_z: float, d_los: float, chain: Chain
                ) -> tuple[float, float]:
        """Matching window: the option, the paper's 0-10 m for m1/m2, or from the SNR."""
        opt = self.options
        pulse_m = self.table.center * self.table.sample_period_s * chain.speed_m_s
        start = max(0.0, d_los - pulse_m)
        if opt.window_m is not None:
            return opt.window_m
        if opt.metric in ("m1", "m2"):
            return (0.0, min(10.0, opt.max_window_m))
        # Noise after compensation, in the measured signature's units, against the
        # level of the echoes in the first 3 m after the LoS.
        d = sig.distance_m
        early = (d >= d_los) & (d <= d_los + 3.0)
        level = float(np.sqrt(np.mean(sig.values[early] ** 2))) if early.any() else 1.0
        noise = sigma_z * compensation(sig.time_s, chain=chain) / float(sig.scale)
        past = np.flatnonzero((d > d_los + 2.0) & (noise > level))
        end = float(d[past[0]]) if past.size else float(d[-1])
        end = min(end, opt.max_window_m, opt.max_distance_m - pulse_m)
        return (start, max(end, min(d_los + 2.0, opt.max_distance_m - pulse_m)))

    # -- the algorithm ----------------------------------------------------------------

    def locate(self, samples: ArrayLike, *, t0_s: float = 0.0, sample_rate_hz: float | None = None,
               adc_bits: int = 12) -> LocateResult:
        """Locate one raw capture (see the module docstring for the steps)."""
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        try:
            y = self._check_capture(samples, sample_rate_hz=sample_rate_hz, adc_bits=adc_bits)
            sig = signature(y, t0_s=t0_s, chain=self.chain)
            sig_c = signature(y, t0_s=t0_s, chain=self.coarse)
            try:
                sigma_raw = raw_noise_std(y, chain=self.chain)
            except ParameterError:
                sigma_raw = 0.0
            # Rounding to whole ADC counts adds an error of variance 1/12 count^2 that
            # the out-of-band estimate misses where the signal is below one count
            # (runs of exact zeros): it is the noise floor of any capture.
            sigma_raw = max(sigma_raw, _QUANTISATION_STD)
            sigma_z = baseband_noise_std(sigma_raw, chain=self.chain, n_samples=y.size)
            sigma_zc = baseband_noise_std(sigma_raw, chain=self.coarse, n_samples=y.size)
            timings["signature"] = time.perf_counter() - t_start
            hyps = detect_los(sig.envelope, sig.time_s, sigma_z=sigma_z,
                              speed_m_s=self.chain.speed_m_s,
                              false_alarm=self.options.false_alarm,
                              pulse_samples=self.table.center, rise_s=self._rise_s)
            if not hyps:
                return LocateResult(status="no_los", message="no arrival above the noise "
                                    "threshold: no credible line of sight", signature=sig,
                                    noise_std=sigma_raw, metric=self.options.metric,
                                    timings_s=_total(timings, t_start))
            # every LoS hypothesis is searched; the best fit wins (no fit: last resort)
            results = [self._search(sig, sig_c, sigma_z, sigma_zc, hyp, hyps, sigma_raw, timings)
                       for hyp in hyps]
            best = min(results, key=lambda r: np.inf if r.chi2 is None else r.chi2)
            return dataclasses.replace(best, timings_s=_total(timings, t_start))
        except _BadCapture as exc:
            return LocateResult(status="bad_capture", message=str(exc), metric=self.options.metric,
                                timings_s=_total(timings, t_start))

    def _check_capture(self, samples: ArrayLike, *, sample_rate_hz: float | None,
                       adc_bits: int) -> np.ndarray:
        y = np.asarray(samples)
        fs = self.scene.signal.adc_rate_hz
        if sample_rate_hz is not None and int(round(sample_rate_hz)) != fs:
            raise _BadCapture(f"sample rate {sample_rate_hz:g} Hz differs from the scene's {fs} Hz")
        if y.ndim != 1 or y.size == 0:
            raise _BadCapture("empty capture")
        if not np.issubdtype(y.dtype, np.number) or not np.all(np.isfinite(y)):
            raise _BadCapture("capture holds non-numeric or non-finite samples")
        if np.all(y == y.flat[0]):
            raise _BadCapture("capture is constant (no signal, no noise)")
        if y.size < self.chain.template.size + 16 * self.chain.decimation:
            raise _BadCapture(f"capture of {y.size} samples is too short for the matched filter")
        rail = 2 ** (adc_bits - 1) - 1
        at_rail = np.abs(y.astype(np.int64)) >= rail
        if np.any(at_rail[:-2] & at_rail[1:-1] & at_rail[2:]):
            raise _BadCapture(f"capture is clipped (3+ consecutive samples at +-{rail})")
        return y

    def _search(self, sig: Signature, sig_c: Signature, sigma_z: float, sigma_zc: float,
                hyp: LosHypothesis, hyps: list[LosHypothesis], sigma_raw: float,
                timings: dict[str, float]) -> LocateResult:
        opt = self.options
        scene = self.scene
        metric = METRICS[opt.metric]
        t = time.perf_counter()
        window = self._window(sig, sigma_z, hyp.distance_m, self.chain)
        lag = opt.xspec_lag if opt.metric == "xspec" else 0
        ctx_c = self._context(sig_c, sigma_zc, self.coarse, window, lag)
        ctx = self._context(sig, sigma_z, self.chain, window, lag * opt.coarse_factor)
        grid = sphere_grid(scene.base_position_m, hyp.distance_m, scene.room.size_m,
                           step_rad=opt.grid_step_rad, step_m=opt.grid_step_m,
                           min_height_m=opt.min_height_m, max_height_m=opt.max_height_m)
        if len(grid) == 0:
            return LocateResult(status="no_los", message=f"the sphere of radius "
                                f"{hyp.distance_m:.3f} m about the base station has no candidate "
                                "inside the room", d_los_m=hyp.distance_m, signature=sig,
                                los=hyps, metric=opt.metric)
        pulse_m = self.table.center * self.table.sample_period_s * self.chain.speed_m_s
        lo = np.maximum(grid.positions.min(axis=0) - 0.3, 0.0)
        hi = np.minimum(grid.positions.max(axis=0) + 0.3, scene.room.size_m)
        model = RayModel.build(scene, max_distance=min(window[1] + pulse_m + 0.3,
                                                       opt.max_distance_m), region=(lo, hi))
        timings["setup"] = timings.get("setup", 0.0) + time.perf_counter() - t
        t = time.perf_counter()
        c0 = model.speed_m_s
        match = self._scores(model, grid.positions, np.full(len(grid), c0), ctx_c,
                             self.table_coarse, metric, interp=False)
        timings["grid"] = timings.get("grid", 0.0) + time.perf_counter() - t
        t = time.perf_counter()
        modes = _modes(grid, match, n=opt.n_modes, separation_m=opt.separation_m)
        # With the base station on a vertical mid-plane of the room, also the best ones
        # nearer than that but outside each other's scans (two grid steps): a receiver
        # 5-25 cm from the symmetry plane has its mirror image 10-50 cm away, inside
        # one wide mode. (Elsewhere there is no mirror to find, and they cost time.)
        near_m = 2.0 * grid.step_rad * hyp.distance_m
        size = np.asarray(scene.room.size_m)
        centre = np.asarray(scene.base_position_m)
        planes = [k for k in (0, 1) if abs(centre[k] - size[k] / 2) <= near_m]
        if planes:
            modes = _modes(grid, match, n=opt.n_near_modes, separation_m=near_m, picked=modes)

        def first_scans(wide: bool) -> list[tuple[np.ndarray, float, float]]:
            if not opt.refine:
                return [(grid.positions[i], c0, float(match[i])) for i in modes]
            return [self._refine_scan(model, grid.positions[i], c0, ctx_c, metric, grid=grid,
                                      r_los=hyp.distance_m, start="wide" if wide else "narrow",
                                      fine=False) for i in modes]

        def fit(pts: list[tuple[np.ndarray, float, float]]) -> np.ndarray:
            """WLS chi^2 per sample over the full-rate window (stated uncertainties)."""
            xs_ = np.array([r[0] for r in pts])
            cs_ = np.array([r[1] for r in pts])
            return -self._scores(model, xs_, cs_, ctx, self.table, K.WLS)

        def finish_mode(x0: np.ndarray, weights: MatchContext, h: float, reach: float
                        ) -> tuple[np.ndarray, float, float]:
            x1, c1, _ = self._refine_scan(model, x0, c0, weights, metric, grid=grid,
                                          r_los=hyp.distance_m, start="fine")
            return self._polish(model, x1, c1, weights, metric, h=h, reach_m=reach)

        # Stage 1, every mode: the scan about its grid point and its fit.
        refined = first_scans(wide=False)
        chi = fit(refined)
        if opt.refine and float(np.min(chi)) > 1.0:
            # Even the best fit is worse than the noise and the stated model errors
            # explain: the model is off, its landscape is shifted, and a mode's true
            # optimum may lie outside the scans about its grid point. Second opinion:
            # every mode again with the wide scans; per mode the better fit is kept.
            wider = first_scans(wide=True)
            chi_w = fit(wider)
            for j in range(len(modes)):
                if chi_w[j] < chi[j]:
                    refined[j], chi[j] = wider[j], chi_w[j]
        # Likelihood ratio between modes. chi is chi^2 per sample; neighbouring samples
        # are correlated over the pulse's width, so K samples carry about K / width
        # independent ones; and where even the best fit is worse than the noise and
        # the stated model uncertainty explain (chi > 1), the model is misspecified
        # and chi^2 differences are scaled down by that dispersion (quasi-likelihood).
        k_eff = ctx.s.size / self._pulse_width
        evidence = 2.0 * np.log(opt.ambiguity_evidence)
        model_error = (opt.amplitude_uncertainty, 1.0) if metric == K.WLS else None
        if opt.refine:
            # Stage 2 for the best mode with the stated weights: fine scans, polish;
            # there the capture's own model error is estimated (``_error_scales``).
            b = int(np.argmin(chi))
            done = {b: finish_mode(refined[b][0], ctx_c, 1.5e-3, 0.01)}
            weights, h, reach = ctx_c, 1.5e-3, 0.01
            if metric == K.WLS and opt.estimate_model_error:
                eps2, lam2 = self._error_scales(model, done[b][0], done[b][1], ctx_c,
                                                self.table_coarse)
                # skipped when the capture needs nearly all of the stated uncertainty
                # anyway (both scales above 0.8: little would change)
                if eps2 < 0.8 * opt.amplitude_uncertainty**2 or lam2 < 0.8:
                    model_error = (float(np.sqrt(eps2)), float(np.sqrt(lam2)))
                    weights, h, reach = ctx_c.reweighted(eps2, lam2), 0.75e-3, 3e-3
                    done = {}
            # Stage 2 for every mode on an equal footing: fine scans and polish with
            # those weights. (Refining only the best, or skipping modes that looked
            # clearly worse, missed the mirror of a symmetric room: caught on a ripple
            # 1-3 cm from its optimum, it looked worse than it is.)
            for j in range(len(refined)):
                rj = done[j] if j in done else finish_mode(refined[j][0], weights, h, reach)
                chi_j = float(fit([rj])[0])
                refined[j], chi[j] = rj, chi_j
            # Mirror images. A base station on a vertical mid-plane of the room makes
            # the image of the estimate in that plane match (nearly, or exactly when
            # walls and axes are symmetric) as well as the estimate; the grid and the
            # scans find it only by luck of the ripples. So it is refined and judged
            # like a mode: nothing is assumed about its fit.
            b = int(np.argmin(chi))
            flips = [[k] for k in planes] + ([planes] if len(planes) == 2 else [])
            for axes in flips:
                xm = np.array(refined[b][0], dtype=float)
                xm[axes] = 2.0 * centre[axes] - xm[axes]
                if not np.all((xm > 0) & (xm < size)):
                    continue
                if np.linalg.norm(xm - refined[b][0]) <= near_m:
                    continue  # the estimate is (nearly) on the plane: its own image
                rm = finish_mode(xm, weights, h, reach)
                chi_m = float(fit([rm])[0])
                near = [j for j, r in enumerate(refined) if np.linalg.norm(r[0] - xm) <= near_m]
                if near:  # a mode is there already: it keeps the better of the two fits
                    j = min(near, key=lambda j: chi[j])
                    if chi_m < chi[j]:
                        refined[j], chi[j] = rm, chi_m
                else:
                    refined.append(rm)
                    chi = np.append(chi, chi_m)
        timings["refine"] = timings.get("refine", 0.0) + time.perf_counter() - t
        order = np.argsort(chi)
        b = int(order[0])
        xs = np.array([r[0] for r in refined])
        cs = np.array([r[1] for r in refined])
        dispersion = max(1.0, float(chi[b]))
        alternatives: list[np.ndarray] = []
        for j in order[1:]:
            # a different position: away from the estimate and from the alternatives
            # already listed (two modes can converge on one optimum)
            far = all(np.linalg.norm(xs[j] - q) > near_m for q in [xs[b], *alternatives])
            delta = (chi[j] - chi[b]) * k_eff / dispersion
            if far and delta < evidence:
                alternatives.append(xs[j])
        status: Status = "ambiguous" if alternatives else "ok"
        msg = (f"{len(alternatives)} other position(s) fit as well (likelihood ratio < "
               f"{opt.ambiguity_evidence:g})" if alternatives else "")
        return LocateResult(
            status=status, message=msg, position_m=xs[b], grid_position_m=grid.positions[modes[0]],
            alternatives_m=alternatives, d_los_m=hyp.distance_m, match_value=refined[b][2],
            chi2=float(chi[b]), model_error=model_error,
            speed_m_s=float(cs[b]), candidates_m=grid.positions,
            theta=grid.theta, phi=grid.phi, grid_index=grid.index, grid_shape=grid.shape,
            match=match, signature=sig, context=ctx, los=hyps, noise_std=sigma_raw,
            metric=opt.metric)

    def _error_scales(self, model: RayModel, x: np.ndarray, c: float, ctx: MatchContext,
                      table: PulseTable) -> tuple[float, float]:
        """Stage 3: maximum-likelihood scales (eps^2, lam^2) of the model-error terms at (x, c).

        The stated model uncertainties (``amplitude_uncertainty``, and the timing
        term from ``temperature_uncertainty_c`` and ``geometry_uncertainty_m``)
        make the fit robust where the model is wrong; where it is right they hide
        what the data say: 1 cm of path uncertainty makes the carrier phase of
        every ray uncertain, so the fit hardly tells neighbouring ripples of the
        landscape (4.3 mm apart) from each other, and noise picks one. So the two
        scales of var_k = noise_k + eps^2 s_k^2 + lam^2 (delta_k s'_k)^2 are
        estimated from the residuals at the best mode: the Gaussian likelihood
        with a free gain, over a grid of fractions (0 to 1, eight values each) of
        the stated eps^2 and of the stated timing term. Every mode's fine scans
        and polish then use those weights (``_search``). Measured on development
        sets: clean median errors 8.7 -> 5.9 and 6.5 -> 4.0 mm; noise-free, 16 of
        16 random positions within 5 mm instead of 15. A capture that the model
        does not explain keeps (nearly) the stated weights.
        """
        rays = model.rays(x[None], receiver_axis=self.receiver_axis)
        e = np.empty((1, ctx.comp.size))
        K.envelopes(rays.distance, rays.amplitude, np.array([1.0 / c]), ctx.t_origin_s,
                    ctx.sample_period_s, table.re, table.im, table.center, table.phases,
                    table.carrier_hz, table.cis_re, table.cis_im, ctx.comp, e)
        e0 = e[0, ctx.lag:ctx.lag + ctx.s.size]
        frac = np.array([0.0, 0.02, 0.05, 0.1, 0.2, 0.35, 0.6, 1.0])
        fa, fl = (g.ravel() for g in np.meshgrid(frac, frac, indexing="ij"))
        eps2 = fa * self.options.amplitude_uncertainty ** 2
        var = np.maximum(ctx.var_noise + eps2[:, None] * ctx.var_amp
                         + fl[:, None] * ctx.var_time, 1e-12)
        w = 1.0 / var
        wee = np.sum(w * e0 * e0, axis=1)
        g = np.where(wee > 0, np.sum(w * ctx.s * e0, axis=1) / np.where(wee > 0, wee, 1.0), 0.0)
        r = ctx.s - g[:, None] * e0
        nll = np.sum(r * r * w + np.log(var), axis=1)
        k = int(np.argmin(nll))
        return float(eps2[k]), float(fl[k])

    def _refine_scan(self, model: RayModel, x0: np.ndarray, c0: float, ctx_coarse: MatchContext,
                     metric: int, *, grid: SphereGrid, r_los: float, spacing_m: float = 3e-3,
                     start: Literal["narrow", "wide", "fine"] = "narrow", fine: bool = True
                     ) -> tuple[np.ndarray, float, float]:
        """Stage 1 of the refinement beyond the grid: dense scans around one mode.

        The coherent match landscape ripples at the millimetre scale: rays that
        overlap in time turn their relative carrier phase over every half
        wavelength (4.3 mm) of receiver movement, so a local search from a grid
        point stalls in the first ripple, and the phase-robust (incoherent)
        envelope is smooth but biased by centimetres (measured: its optimum
        6-11 cm from the truth where the coherent one is at the truth). So the
        refinement scans, every ``spacing_m`` (below the ripple period), on the
        coarse signature with the coherent model, and the polish climbs the
        ripple it lands on.

        The scan runs on the sphere of the LoS radius, so the radius must be
        right to a millimetre or two: a radius 4 mm long moves the best point of
        the sphere by 1-2 cm. The leading-edge radius is biased where other rays
        overlap the LoS (a base station 2 cm under the ceiling makes the LoS and
        its ceiling image a pair a few millimetres to centimetres apart, always).
        That bias is known from the model: the detector is run on the expected
        signature at the mode, and its excess over the mode's true distance is
        subtracted from the measured radius (:meth:`_los_bias`). Then a scan over
        +-3/4 grid step on the corrected sphere (the truth is within half a step
        of its nearest grid point, and the scan's edge allows for the mode being
        a neighbour of that point), and, since the bias depends on where on the
        sphere one is, a second correction at the scan's optimum and a scan of
        +-5 spacings at half the spacing about it. That is repeated about each
        new optimum (at most twice more) while the optimum moves and the fit
        improves by more than 2 in chi^2 (a likelihood ratio of e, counting
        independent samples as the ambiguity test does): noise alone seldom
        gains that much, so it does not walk the estimate from ripple to ripple,
        while a scan that started on a wrong radius does move on.
        """
        centre = np.asarray(self.scene.base_position_m)
        size = np.asarray(self.scene.room.size_m)
        r_meas = float(r_los)

        def scan(x: np.ndarray, span_m: float, step_m: float, bias_at: np.ndarray,
                 top: int = 1) -> list[tuple[np.ndarray, float]]:
            th0, ph0, r0 = to_angles(centre, x)
            r = r_meas - self._los_bias(bias_at)
            a = np.arange(-span_m, span_m + 1e-12, step_m) / float(r0)
            th_g, ph_g = np.meshgrid(float(th0) + a, float(ph0) + a, indexing="ij")
            th, ph = th_g.ravel(), ph_g.ravel()
            pts = centre + r * np.stack([np.cos(ph) * np.cos(th), np.cos(ph) * np.sin(th),
                                         np.sin(ph)], axis=1)
            pts = pts[np.all((pts > 0) & (pts < size), axis=1)]
            if len(pts) == 0:
                return [(x, -np.inf)]
            vals = self._scores(model, pts, np.full(len(pts), c0), ctx_coarse, self.table_coarse,
                                metric, interp=False)
            out: list[tuple[np.ndarray, float]] = []
            for j in np.argsort(-vals):  # the best `top`, at least 1.5 steps apart
                if all(np.linalg.norm(pts[j] - q) > 1.5 * step_m for q, _ in out):
                    out.append((pts[j], float(vals[j])))
                    if len(out) >= top:
                        break
            return out

        if start == "fine":  # x0 is an estimate already: the fine scans only
            x1, v1 = x0, -np.inf
        elif start == "narrow":
            x1, v1 = scan(x0, 0.75 * grid.step_rad * r_meas, spacing_m, bias_at=x0)[0]
        else:  # +-2.5 grid steps every 2 spacings; the best 4 again every spacing
            starts = scan(x0, 2.5 * grid.step_rad * r_meas, 2.0 * spacing_m, bias_at=x0, top=4)
            local = [scan(p, 3.0 * spacing_m, spacing_m, bias_at=p)[0] for p, _ in starts]
            x1, v1 = max(local, key=lambda t: t[1])
        if not fine:  # the first stage only
            return x1, float(c0), float(v1)
        x, val = scan(x1, 5.0 * spacing_m, 0.5 * spacing_m, bias_at=x1)[0]
        k_eff = ctx_coarse.s.size * self.coarse.decimation / (self._pulse_width
                                                              * self.chain.decimation)
        for _ in range(2):  # the bias and the scan's optimum to a common fixed point
            x_new, v_new = scan(x, 5.0 * spacing_m, 0.5 * spacing_m, bias_at=x)[0]
            gain = (v_new - val) * k_eff  # chi^2 units, per independent sample
            moved = float(np.linalg.norm(x_new - x))
            if moved < 0.5 * spacing_m or gain < 2.0:
                break
            x, val = x_new, v_new
        return x, float(c0), val

    def _los_bias(self, x: np.ndarray) -> float:
        """Excess of the detected LoS distance over the true one at x, per the model, m."""
        d = float(np.linalg.norm(x - np.asarray(self.scene.base_position_m)))
        # the first peak is all the detector reads: predict up to 1 m past the LoS
        fs = self.scene.signal.adc_rate_hz
        p = self.predict(x, n_samples=int((d + 1.0) / self.chain.speed_m_s * fs)
                         + self.chain.template.size)
        peak = float(np.max(p.envelope))
        hyps = detect_los(p.envelope, p.time_s, sigma_z=1e-3 * peak,
                          speed_m_s=self.chain.speed_m_s, false_alarm=self.options.false_alarm,
                          pulse_samples=self.table.center, rise_s=self._rise_s)
        if not hyps:
            return 0.0
        return hyps[0].distance_m - d

    def _polish(self, model: RayModel, x: np.ndarray, c: float, ctx: MatchContext, metric: int,
                *, h: float = 1.5e-3, reach_m: float = 0.01) -> tuple[np.ndarray, float, float]:
        """Stage 2: the coherent model from the stage-1 point, on the coarse signature.

        A pattern search over position (from ``h`` down to 0.2 mm, within
        ``reach_m``) and, with its prior, the sound speed. The pulse table is
        interpolated; the coarse signature (4x decimated) holds the transducers'
        whole band, and on the development sets the full rate (16x the work)
        gave no better estimates.
        """
        c_step = 0.0005 if self.options.estimate_speed else 0.0
        return self._pattern(model, x, c, ctx, metric, h=h, h_min=2e-4, hc=c_step,
                             table=self.table_coarse, reach_m=reach_m)

    def _pattern(self, model: RayModel, x: np.ndarray, c: float, ctx: MatchContext, metric: int,
                 *, h: float, h_min: float, hc: float, table: PulseTable,
                 reach_m: float | None = None) -> tuple[np.ndarray, float, float]:
        """Shrinking 3x3x3 pattern search over position, alternating with a sound-speed step.

        The search stays within ``reach_m`` of its start (a mode is refined, not
        replaced by another one: those are the other modes' business) and the
        sound speed within three standard uncertainties of the scene's. With the
        wls metric the sound speed also carries its Gaussian prior (the scene's
        temperature, +-``temperature_uncertainty_c``), in the same chi^2 units
        as the fit (per sample, with the samples' correlation length).
        """
        size = np.asarray(self.scene.room.size_m)
        offs = np.stack(np.meshgrid(*([np.array([-1.0, 0.0, 1.0])] * 3), indexing="ij"),
                        axis=-1).reshape(-1, 3)
        centre_idx = 13  # the (0, 0, 0) offset
        start = x.copy()
        reach = 4 * h if reach_m is None else reach_m
        c_nom = self.model.speed_m_s
        c_lo, c_hi = c_nom * (1 - 3 * self._u_speed), c_nom * (1 + 3 * self._u_speed)
        def prior(speed: np.ndarray | float) -> np.ndarray | float:
            if metric != K.WLS or self._u_speed == 0:
                return 0.0 * np.asarray(speed)
            z = (np.asarray(speed) / c_nom - 1.0) / self._u_speed
            return z * z * self._pulse_width / ctx.s.size

        best = float(self._scores(model, x[None], np.array([c]), ctx, table, metric)[0]
                     - prior(c))
        for _ in range(60):
            # one call: the 27 positions at speed c, and x at the two neighbouring speeds
            pts = np.clip(x + h * offs, 1e-3, size - 1e-3)
            cc = np.clip(np.array([c * (1 - hc), c * (1 + hc)]), c_lo, c_hi)
            speeds = np.concatenate([np.full(len(pts), c), cc])
            vals = self._scores(model, np.concatenate([pts, [x, x]]), speeds, ctx, table,
                                metric) - prior(speeds)
            vals[:len(pts)][np.linalg.norm(pts - start, axis=1) > reach] = -np.inf
            vals[centre_idx] = -np.inf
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


class _BadCapture(Exception):
    """Internal: the capture cannot be located; becomes status "bad_capture"."""


def _total(timings: dict[str, float], t_start: float) -> dict[str, float]:
    out = dict(timings)
    out["total"] = time.perf_counter() - t_start
    return out


def _half_rise(table: PulseTable) -> float:
    """Time from half maximum to maximum on the leading side of one ray's envelope, s."""
    # rows r = phases-1 .. 0, interleaved per tap, make one grid of step ts / phases
    step = table.sample_period_s / table.phases
    fine = np.abs((table.re[:-1][::-1] + 1j * table.im[:-1][::-1]).T.reshape(-1))
    k = int(np.argmax(fine))
    half = 0.5 * fine[k]
    j = k
    while j > 0 and fine[j - 1] > half:
        j -= 1
    frac = (half - fine[j - 1]) / (fine[j] - fine[j - 1]) if j > 0 else 0.0
    return float((k - (j - 1 + frac)) * step)


def _modes(grid: SphereGrid, match: np.ndarray, *, n: int, separation_m: float,
           picked: list[int] | None = None) -> list[int]:
    """Indices of up to n more of the best candidates, each at least separation_m from
    the others picked (``picked``: already chosen, kept first)."""
    order = np.argsort(-match)
    picked = list(picked or [])
    n_total = len(picked) + n
    for i in order[: max(2000, n_total)]:
        p = grid.positions[i]
        if all(np.linalg.norm(p - grid.positions[j]) >= separation_m for j in picked):
            picked.append(int(i))
            if len(picked) >= n_total:
                break
    return picked


def locate(scene: Scene, samples: ArrayLike, *, t0_s: float = 0.0,
           options: LocateOptions | None = None, **kwargs: Any) -> LocateResult:
    """One-shot convenience: ``Locator(scene, options).locate(samples, t0_s=t0_s)``."""
    return Locator(scene, options).locate(samples, t0_s=t0_s, **kwargs)

