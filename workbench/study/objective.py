"""The calibration objective: weighted residuals of expected against measured signatures.

For capture i with receiver pose (x_i, v_i) and room-wide parameters theta the
residual over the capture's window is

    r_ik = sqrt(w_ik) (s_ik - g_i e_ik(x_i, v_i; theta))

with s_i the measured signature (paper section 5.1) processed by the *stated*
scene's chain, e_i the noise-free capture the model of theta predicts at that
pose (paper eqs. 1-3, :func:`~workbench.physics.synth.fast_clean_capture`)
through the same chain, g_i the capture's unknown gain (fitted in closed form:
variable projection) and w_ik fixed weights from the measurement alone,

    1 / w_ik = sigma_ik^2 / 2 + (eps s_ik)^2 + (delta_k s'_ik)^2

(the locator's WLS weights, :mod:`workbench.match.locate`: the measured noise
after compensation, a relative amplitude error of the model eps, and a timing
error delta_k = (r_k u_c + u_g) / c of a peak at path length r_k). Processing
every capture with one fixed chain keeps the data fixed while theta changes:
the matched filter is a choice of processing, not a model parameter. The
measured envelope is power-debiased, sqrt(max(s^2 - sigma^2, 0)).

A capture's frame may carry its measured air temperature and humidity: they
override theta's air for that capture.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..dsp.chain import (
    Chain,
    baseband,
    baseband_noise_std,
    build_chain,
    compensation,
    raw_noise_std,
    signature_time,
)
from ..errors import ParameterError
from ..physics.air import speed_of_sound
from ..physics.rays import RayModel, arrivals
from ..physics.synth import OVERSAMPLE, fast_clean_capture, oversampled_template
from ..physics.transducer import ray_waveform
from ..scene import Scene

__all__ = ["CalCapture", "Measured", "measure", "Predictor"]

_QUANTISATION_STD = float(np.sqrt(1.0 / 12.0))


@dataclass(frozen=True)
class CalCapture:
    """One capture for calibration: raw samples, timing, and what its frames say."""

    samples: np.ndarray
    t0_s: float = 0.0
    seq: int = 0
    truth_m: np.ndarray | None = None
    temperature_c: float | None = None
    humidity_pct: float | None = None


@dataclass(frozen=True)
class Measured:
    """A capture's fixed data on its window: s (K,), weights w (K,), sample indices."""

    n_use: int  # raw samples the model must synthesise
    t0_s: float
    k0: int
    k1: int
    s: np.ndarray
    w: np.ndarray
    comp: np.ndarray

    @property
    def size(self) -> int:
        return self.k1 - self.k0


def measure(cap: CalCapture, d_los_m: float, *, chain: Chain, length_m: float = 7.0,
            max_window_m: float = 12.0, amplitude_uncertainty: float = 0.1,
            temperature_uncertainty_c: float = 0.25, geometry_uncertainty_m: float = 0.003
            ) -> Measured:
    """The measured side of capture ``cap``: window from 0.3 m before its LoS, ``length_m`` long.

    The window also ends where the compensated noise exceeds the level of the
    first 3 m of echoes (those samples carry no information).
    """
    y = np.asarray(cap.samples, dtype=float)
    c = chain.speed_m_s
    try:
        sigma_raw = raw_noise_std(y, chain=chain)
    except ParameterError:
        sigma_raw = 0.0
    sigma_raw = max(sigma_raw, _QUANTISATION_STD)
    end_m = min(d_los_m + length_m, max_window_m)
    n_use = min(y.size, int(np.ceil((end_m / c - cap.t0_s) * chain.adc_rate_hz))
                + chain.template.size + 8 * chain.decimation)
    y = y[:n_use]
    t = signature_time(n_use, t0_s=cap.t0_s, chain=chain)
    env = np.abs(baseband(y, chain=chain))
    comp = compensation(t, chain=chain)
    sigma_z = baseband_noise_std(sigma_raw, chain=chain, n_samples=n_use) * comp
    d = t * c
    k0 = int(np.searchsorted(d, max(d_los_m - 0.3, 0.0)))
    k1 = int(np.searchsorted(d, end_m))
    sig = env * comp
    early = (d >= d_los_m) & (d <= d_los_m + 3.0)
    if early.any():
        level = float(np.sqrt(np.mean(sig[early] ** 2)))
        past = np.flatnonzero((d > d_los_m + 2.0) & (sigma_z > level))
        if past.size:
            k1 = min(k1, int(past[0]))
    if k1 - k0 < 16:
        raise ParameterError(f"capture {cap.seq}: its window holds too few samples")
    s = sig[k0:k1]
    rms = float(np.sqrt(np.mean(s**2)))
    if not rms > 0:
        raise ParameterError(f"capture {cap.seq}: the signature is zero over its window")
    s = s / rms
    sg = sigma_z[k0:k1] / rms
    ds = np.gradient(s, chain.decimation / chain.adc_rate_hz)
    s_deb = np.sqrt(np.maximum(s * s - sg * sg, 0.0))
    u_c = temperature_uncertainty_c / (2.0 * (273.15 + 20.0))
    delay = (d[k0:k1] * u_c + geometry_uncertainty_m) / c
    var = 0.5 * sg**2 + (amplitude_uncertainty * s_deb) ** 2 + (delay * ds) ** 2
    return Measured(n_use=n_use, t0_s=cap.t0_s, k0=k0, k1=k1, s=s_deb,
                    w=1.0 / np.maximum(var, 1e-12), comp=comp[k0:k1])


class Predictor:
    """Expected envelopes of the model of a scene, through a fixed chain; caches per scene.

    ``envelope(scene, position, axis, measured)`` returns the compensated
    noise-free envelope on the capture's window (arbitrary gain).
    """

    def __init__(self, chain: Chain, *, cache: int = 8, max_distance_m: float = 13.0) -> None:
        self.chain = chain
        self.max_distance_m = max_distance_m
        self._models: OrderedDict[tuple[object, ...], RayModel] = OrderedDict()
        self._tables: OrderedDict[tuple[object, ...], tuple[np.ndarray, int]] = OrderedDict()
        self._size = cache

    @staticmethod
    def _get(cache: OrderedDict, key: tuple[object, ...], size: int, make):  # type: ignore[no-untyped-def]
        hit = cache.get(key)
        if hit is not None:
            cache.move_to_end(key)
            return hit
        value = cache[key] = make()
        while len(cache) > size:
            cache.popitem(last=False)
        return value

    def _model(self, scene: Scene) -> tuple[RayModel, tuple[np.ndarray, int]]:
        mkey = (scene.room, scene.air, scene.base_position_m, scene.base_axis,
                scene.transmitter.piston_radius_m, scene.receiver.piston_radius_m)
        model = self._get(self._models, mkey, self._size,
                          lambda: RayModel.build(scene, max_distance=self.max_distance_m))
        tkey = (scene.transmitter, scene.receiver, scene.signal)
        table = self._get(self._tables, tkey, self._size,
                          lambda: oversampled_template(ray_waveform(scene), factor=OVERSAMPLE))
        return model, table

    def envelope(self, scene: Scene, position_m: np.ndarray, axis: np.ndarray, m: Measured
                 ) -> np.ndarray:
        model, table = self._model(scene)
        arr = arrivals(scene, position_m, receiver_axis=axis, model=model)
        clean = fast_clean_capture(arr.delay_s, arr.amplitude, table=table, factor=OVERSAMPLE,
                                   adc_rate_hz=self.chain.adc_rate_hz, n_samples=m.n_use,
                                   t0_s=m.t0_s)
        z = baseband(clean, chain=self.chain)
        return np.abs(z[m.k0:m.k1]) * m.comp


def residual(m: Measured, e: np.ndarray) -> np.ndarray:
    """sqrt(w) (s - g e) with the gain g >= 0 fitted by weighted least squares."""
    den = float(np.sum(m.w * e * e))
    g = max(float(np.sum(m.w * m.s * e)) / den, 0.0) if den > 0 else 0.0
    return np.sqrt(m.w) * (m.s - g * e)


def stated_chain(scene: Scene) -> Chain:
    """The fixed chain every capture is processed with (the stated scene's)."""
    return build_chain(scene)


def speed(temperature_c: float) -> float:
    return float(speed_of_sound(temperature_c))
