"""Stage 1 of the locator: the measurement (paper section 5.1).

From raw samples to what every later stage compares against: the capture's
checks (:func:`check_capture`), its signature at the full and the coarse rate
and its noise level measured out of band and carried through the chain
(:func:`measure`), the matching window (:func:`matching_window`) and the
measured samples with their WLS weights on it (:func:`match_context`; the
weights are explained in :mod:`workbench.match.locate`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from ..dsp.chain import (
    Chain,
    Signature,
    baseband_noise_std,
    compensation,
    raw_noise_std,
    signature,
)
from ..errors import ParameterError
from .pulse import PulseTables

__all__ = ["BadCapture", "CaptureLike", "MatchContext", "Measurement", "Uncertainty",
           "QUANTISATION_STD", "check_capture", "match_context", "matching_window", "measure"]

#: Standard deviation of rounding to whole ADC counts, counts.
QUANTISATION_STD = float(np.sqrt(1.0 / 12.0))


class BadCapture(Exception):
    """The capture cannot be located; the locator reports status "bad_capture"."""


class CaptureLike(Protocol):
    """Anything with raw samples, their rate and the time of sample 0 (``wb.Capture``)."""

    samples: ArrayLike
    sample_rate_hz: float
    t0_s: float


@dataclass(frozen=True)
class Measurement:
    """One capture's signatures and noise.

    sig, sig_coarse : the signature at the full and the coarse rate.
    sigma_raw : white-noise standard deviation of the raw samples, counts (never
        below the ADC's rounding noise, :data:`QUANTISATION_STD`).
    sigma_z, sigma_z_coarse : that noise after each chain (complex baseband RMS).
    """

    sig: Signature
    sig_coarse: Signature
    sigma_raw: float
    sigma_z: float
    sigma_z_coarse: float


@dataclass(frozen=True)
class Uncertainty:
    """The model's stated uncertainties, as the weights use them.

    amplitude : relative amplitude uncertainty eps.
    speed_rel : relative sound-speed uncertainty u_c / c (dc/c = dT / 2T).
    geometry_m : geometric path uncertainty u_g, m.
    """

    amplitude: float
    speed_rel: float
    geometry_m: float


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


def check_capture(samples: ArrayLike, *, adc_rate_hz: int, min_samples: int,
                  sample_rate_hz: float | None = None, adc_bits: int = 12) -> np.ndarray:
    """The samples as an array, or :class:`BadCapture` saying why they cannot be located."""
    y = np.asarray(samples)
    fs = adc_rate_hz
    if sample_rate_hz is not None and int(round(sample_rate_hz)) != fs:
        raise BadCapture(f"sample rate {sample_rate_hz:g} Hz differs from the scene's {fs} Hz")
    if y.ndim != 1 or y.size == 0:
        raise BadCapture("empty capture")
    if not np.issubdtype(y.dtype, np.number) or not np.all(np.isfinite(y)):
        raise BadCapture("capture holds non-numeric or non-finite samples")
    if np.all(y == y.flat[0]):
        raise BadCapture("capture is constant (no signal, no noise)")
    if y.size < min_samples:
        raise BadCapture(f"capture of {y.size} samples is too short for the matched filter")
    rail = 2 ** (adc_bits - 1) - 1
    at_rail = np.abs(y.astype(np.int64)) >= rail
    if np.any(at_rail[:-2] & at_rail[1:-1] & at_rail[2:]):
        raise BadCapture(f"capture is clipped (3+ consecutive samples at +-{rail})")
    return y


def measure(y: np.ndarray, *, t0_s: float, pulses: PulseTables) -> Measurement:
    """Signatures of a checked capture at both rates, and its noise (section 5.1)."""
    sig = signature(y, t0_s=t0_s, chain=pulses.chain)
    sig_c = signature(y, t0_s=t0_s, chain=pulses.coarse)
    try:
        sigma_raw = raw_noise_std(y, chain=pulses.chain)
    except ParameterError:
        sigma_raw = 0.0
    # Rounding to whole ADC counts adds an error of variance 1/12 count^2 that
    # the out-of-band estimate misses where the signal is below one count
    # (runs of exact zeros): it is the noise floor of any capture.
    sigma_raw = max(sigma_raw, QUANTISATION_STD)
    return Measurement(
        sig=sig, sig_coarse=sig_c, sigma_raw=sigma_raw,
        sigma_z=baseband_noise_std(sigma_raw, chain=pulses.chain, n_samples=y.size),
        sigma_z_coarse=baseband_noise_std(sigma_raw, chain=pulses.coarse, n_samples=y.size))


def matching_window(sig: Signature, sigma_z: float, d_los: float, *, pulse_m: float,
                    chain: Chain, window_m: tuple[float, float] | None, paper_window: bool,
                    max_window_m: float, max_distance_m: float) -> tuple[float, float]:
    """Matching window: ``window_m`` if given, the paper's 0-10 m (``paper_window``,
    for m1/m2), or from the LoS to where the capture's noise after compensation
    exceeds its early echo level."""
    start = max(0.0, d_los - pulse_m)
    if window_m is not None:
        return window_m
    if paper_window:
        return (0.0, min(10.0, max_window_m))
    # Noise after compensation, in the measured signature's units, against the
    # level of the echoes in the first 3 m after the LoS.
    d = sig.distance_m
    early = (d >= d_los) & (d <= d_los + 3.0)
    level = float(np.sqrt(np.mean(sig.values[early] ** 2))) if early.any() else 1.0
    noise = sigma_z * compensation(sig.time_s, chain=chain) / float(sig.scale)
    past = np.flatnonzero((d > d_los + 2.0) & (noise > level))
    end = float(d[past[0]]) if past.size else float(d[-1])
    end = min(end, max_window_m, max_distance_m - pulse_m)
    return (start, max(end, min(d_los + 2.0, max_distance_m - pulse_m)))


def match_context(sig: Signature, sigma_z: float, *, chain: Chain, window: tuple[float, float],
                  lag: int, uncertainty: Uncertainty) -> MatchContext:
    """Window, unit-RMS power-debiased measured samples and WLS weights (stated uncertainties)."""
    c = chain.speed_m_s
    d = sig.distance_m
    ka = int(np.searchsorted(d, window[0]))
    kb = int(np.searchsorted(d, window[1]))
    ka = max(ka, lag)
    kb = min(kb, d.size - lag)
    if kb - ka < 8:
        raise BadCapture(f"the window {window[0]:.2f}-{window[1]:.2f} m holds no samples of "
                         "this capture")
    s = sig.values[ka:kb]
    rms = float(np.sqrt(np.mean(s**2)))
    if not rms > 0:
        raise BadCapture("the signature is zero over the matching window")
    s = s / rms
    comp = compensation(sig.time_s[ka - lag:kb + lag], chain=chain)
    sigma_k = sigma_z * comp[lag:lag + s.size] / (float(sig.scale) * rms)
    ds = np.gradient(s, chain.decimation / chain.adc_rate_hz)
    # The measured envelope |e + n| is biased up where the echo e is not well above
    # the noise: E|e + n|^2 = e^2 + sigma^2 (Rician). The model predicts e, so the
    # measurement is compared in its power-debiased form sqrt(max(s^2 - sigma^2, 0)).
    s = np.sqrt(np.maximum(s * s - sigma_k * sigma_k, 0.0))
    delay_unc = (d[ka:kb] * uncertainty.speed_rel + uncertainty.geometry_m) / c
    ctx = MatchContext(t_origin_s=float(sig.time_s[ka - lag]),
                       sample_period_s=chain.decimation / chain.adc_rate_hz,
                       comp=np.ascontiguousarray(comp), s=np.ascontiguousarray(s),
                       w=np.zeros(0), lag=lag, window_m=(float(d[ka]), float(d[kb - 1])),
                       var_noise=0.5 * sigma_k**2, var_amp=s * s,
                       var_time=(delay_unc * ds) ** 2)
    return ctx.reweighted(uncertainty.amplitude**2, 1.0)
