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

#: Oversampling factor of the fast synthesiser's template table.
OVERSAMPLE = 64

__all__ = ["OVERSAMPLE", "clean_capture", "fast_clean_capture", "oversampled_template", "synthesise_capture",
           "add_noise_and_quantise"]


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
    # Only bins where the per-ray waveform has energy (the transducers' band):
    # the rest would add less than 1e-9 of the peak and costs two thirds of the work.
    bins = np.flatnonzero(np.abs(spec_w) > 1e-9 * np.abs(spec_w).max())
    acc = np.zeros(bins.size, dtype=complex)
    for start in range(0, rel.size, 64):  # chunks bound the (bins, rays) temporary
        r = rel[start:start + 64]
        acc += np.exp((-2j * np.pi / nfft) * np.outer(bins, r)) @ amp[start:start + 64]
    full = np.zeros(spec_w.size, dtype=complex)
    full[bins] = spec_w[bins] * acc
    y = sfft.irfft(full, nfft)
    return y[:n_samples]


def oversampled_template(template: np.ndarray, *, factor: int = OVERSAMPLE) -> tuple[np.ndarray, int]:
    """The band-limited template on a grid ``factor`` times finer, with zero guards.

    Returns ``(table, pad)``: ``table[(n + pad) * factor]`` is ``template[n]``;
    ``pad`` zero samples guard both ends so the band-limited interpolation's
    small pre- and post-ringing is kept rather than wrapped.
    """
    pad = max(8, template.size // 4)
    padded = np.concatenate([np.zeros(pad), template, np.zeros(pad)])
    n = padded.size
    spec = sfft.rfft(padded)
    table = sfft.irfft(spec, n * factor) * factor
    return table, pad


def fast_clean_capture(
    delays_s: ArrayLike,
    amplitudes: ArrayLike,
    *,
    table: tuple[np.ndarray, int],
    factor: int,
    adc_rate_hz: float,
    n_samples: int,
    t0_s: float = 0.0,
) -> np.ndarray:
    """:func:`clean_capture` in the time domain, for the emulator's pace.

    Each ray is the oversampled template (:func:`oversampled_template`) read
    at its fractional delay by linear interpolation and added into the output;
    O(rays x template) instead of O(rays x bins). The interpolation error is
    below 1e-4 of the peak with ``factor=64`` at 40 kHz / 250 kHz (tested
    against :func:`clean_capture`).
    """
    tab, pad = table
    tau = np.asarray(delays_s, dtype=float).reshape(-1)
    amp = np.asarray(amplitudes, dtype=float).reshape(-1)
    n_tab = tab.size // factor  # padded template length in ADC samples
    rel = (tau - t0_s) * adc_rate_hz
    keep = (rel > -n_tab) & (rel < n_samples) & (amp != 0)
    rel, amp = rel[keep], amp[keep]
    first = np.floor(rel).astype(np.int64) - pad + 1  # first output sample a ray can touch
    n_idx = first[:, None] + np.arange(n_tab)[None, :]  # (rays, n_tab) output samples
    pos = (n_idx - rel[:, None] + pad) * factor  # position in the table
    i0 = np.floor(pos).astype(np.int64)
    frac = pos - i0
    ok = (i0 >= 0) & (i0 + 1 < tab.size) & (n_idx >= 0) & (n_idx < n_samples)
    i0c = np.where(ok, i0, 0)
    val = (tab[i0c] * (1.0 - frac) + tab[i0c + 1] * frac) * amp[:, None]
    return np.bincount(n_idx[ok], weights=val[ok], minlength=n_samples)[:n_samples]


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
    table: tuple[np.ndarray, int] | None = None,
    adc_bits: int = 12,
    headroom: float = 0.7,
    exact: bool = False,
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
    gain : ADC counts per model unit; None puts the clean peak at ``headroom``
        of full scale (0.7 by default).
    rng : numpy Generator or seed for the noise.
    model, template, table : precomputed :class:`RayModel`, per-ray waveform and
        :func:`oversampled_template` of this scene, to skip rebuilding them.
    exact : use the frequency-domain :func:`clean_capture` (about 30x slower)
        instead of the time-domain :func:`fast_clean_capture` (error < 1e-4 of
        the peak, a tenth of one 12-bit step).

    Returns
    -------
    samples : np.ndarray [shape=(n_samples,), int16]
    """
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    arr: Arrivals = arrivals(scene, receiver, receiver_axis=receiver_axis,
                             max_distance=max_distance, model=model)
    fs = scene.signal.adc_rate_hz
    if exact:
        tpl = ray_waveform(scene) if template is None else template
        clean = clean_capture(arr.delay_s, arr.amplitude, template=tpl, adc_rate_hz=fs,
                              n_samples=n_samples, t0_s=t0_s)
    else:
        if table is None:
            table = oversampled_template(ray_waveform(scene) if template is None else template,
                                         factor=OVERSAMPLE)
        clean = fast_clean_capture(arr.delay_s, arr.amplitude, table=table, factor=OVERSAMPLE,
                                   adc_rate_hz=fs, n_samples=n_samples, t0_s=t0_s)
    return add_noise_and_quantise(clean, snr_db=snr_db, rng=rng, gain=gain, adc_bits=adc_bits,
                                  headroom=headroom)
