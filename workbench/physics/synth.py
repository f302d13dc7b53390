"""Raw-capture synthesiser: the ADC samples a receiver would record (paper eqs. 2-3).

y(n) = clip(round(g * sum_i a_i w(t_n - tau_i) + noise(n))),  t_n = t0 + n / f_adc

with w the per-ray waveform u * h_T * h_R (:func:`~workbench.physics.transducer.ray_waveform`),
a_i and tau_i the rays of :mod:`workbench.physics.rays`, g an arbitrary gain
and white Gaussian noise. Delays are applied exactly, as phase ramps in the
frequency domain (band-limited fractional delay), so rays that arrive within
a pulse length of each other add coherently with their true carrier phases.
This is the device emulator's signal source.

SNR convention: ``snr_db = 20 log10(peak / sigma)``, the peak absolute value
of the noise-free capture over the RMS of the noise, both at the ADC, before
any filtering (the matched filter adds about 15 dB of processing gain on top).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import fft as sfft

from ..errors import ParameterError
from ..scene import Scene
from .rays import Arrivals, RayModel, arrivals
from .transducer import ray_waveform

__all__ = ["clean_capture", "synthesise_capture", "add_noise_and_quantise"]


def clean_capture(
    delays_s: ArrayLike,
    amplitudes: ArrayLike,
    *,
    template: np.ndarray,
    adc_rate_hz: float,
    n_samples: int,
    t0_s: float = 0.0,
) -> np.ndarray:
    """Noise-free, unquantised capture of a set of rays (float64, unit gain).

    delays_s, amplitudes : (N,) arrivals. template : (L,) per-ray waveform at
    the ADC rate. Returns (n_samples,): sample n at t0 + n / adc_rate_hz.
    """
    tau = np.asarray(delays_s, dtype=float).reshape(-1)
    amp = np.asarray(amplitudes, dtype=float).reshape(-1)
    if n_samples <= 0:
        raise ParameterError(f"n_samples must be positive, got {n_samples}")
    n_tpl = template.size
    rel = (tau - t0_s) * adc_rate_hz  # delay in samples from sample 0
    keep = (rel > -n_tpl) & (rel < n_samples) & (amp != 0)
    rel, amp = rel[keep], amp[keep]
    nfft = sfft.next_fast_len(n_samples + 2 * n_tpl)
    spec_w = sfft.rfft(template, nfft)
    bins = np.arange(spec_w.size)
    acc = np.zeros(spec_w.size, dtype=complex)
    for start in range(0, rel.size, 64):  # chunks bound the (bins, rays) temporary
        r = rel[start:start + 64]
        acc += np.exp(-2j * np.pi * np.outer(bins, r) / nfft) @ amp[start:start + 64]
    y = sfft.irfft(spec_w * acc, nfft)
    return y[:n_samples]


def add_noise_and_quantise(
    clean: np.ndarray,
    *,
    snr_db: float | None,
    rng: np.random.Generator,
    gain: float | None = None,
    adc_bits: int = 12,
    headroom: float = 0.7,
) -> np.ndarray:
    """Scale, add noise, round and clip a clean capture to signed ``adc_bits`` integers.

    gain : ADC counts per model unit; by default the clean peak is placed at
        ``headroom`` of full scale. snr_db : peak over noise RMS (see module
        docstring); None for no noise. Returns int16 samples.
    """
    full = 2 ** (adc_bits - 1) - 1
    peak = float(np.max(np.abs(clean))) if clean.size else 0.0
    if gain is None:
        gain = headroom * full / peak if peak > 0 else 1.0
    y = clean * gain
    if snr_db is not None:
        sigma = peak * gain / 10.0 ** (snr_db / 20.0)
        y = y + rng.normal(0.0, sigma, size=y.shape)
    return np.clip(np.rint(y), -full - 1, full).astype(np.int16)


def synthesise_capture(
    scene: Scene,
    receiver: ArrayLike,
    *,
    n_samples: int = 12500,
    t0_s: float = 0.0,
    receiver_axis: ArrayLike | None = None,
    snr_db: float | None = 30.0,
    gain: float | None = None,
    rng: np.random.Generator | int | None = None,
    max_distance: float = 15.0,
    model: RayModel | None = None,
    template: np.ndarray | None = None,
    adc_bits: int = 12,
) -> np.ndarray:
    """The ADC samples a receiver at ``receiver`` would record after one burst.

    Parameters
    ----------
    scene : Scene
    receiver : (3,) position, m.
    n_samples : capture length (12,500 = 50 ms at 250 kHz).
    t0_s : time of sample 0 after emission, s.
    receiver_axis : (3,) pointing direction; the scene's by default.
    snr_db : peak-to-noise-RMS ratio in dB, or None for no noise.
    gain : ADC counts per model unit; None puts the peak at 70 % of full scale.
    rng : numpy Generator or seed for the noise.

    Returns
    -------
    samples : np.ndarray [shape=(n_samples,), int16]
    """
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    arr: Arrivals = arrivals(scene, receiver, receiver_axis=receiver_axis,
                             max_distance=max_distance, model=model)
    tpl = ray_waveform(scene) if template is None else template
    clean = clean_capture(arr.delay_s, arr.amplitude, template=tpl,
                          adc_rate_hz=scene.signal.adc_rate_hz, n_samples=n_samples, t0_s=t0_s)
    return add_noise_and_quantise(clean, snr_db=snr_db, rng=rng, gain=gain, adc_bits=adc_bits)
