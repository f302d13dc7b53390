"""Acoustics of the foreign simulator, written without the project's physics package.

Everything here is derived from the sources directly, not from ``workbench.physics``:

- air: ISO 9613-1:1993, equations (1)-(5) and annex B, and the standard's
  sound speed c = 343.2 sqrt(T / 293.15) m/s;
- beampattern: the paper's eq. 1, a circular piston 2 J1(ka sin th) / (ka sin th)
  times the casing damping K_d = 0.525 + 0.475 cos th, evaluated at every frequency
  of the synthesis (k = 2 pi f / c), not only at the carrier;
- transducers: analog second-order resonators H(s) = (w0/Q) s / (s^2 + (w0/Q) s + w0^2)
  evaluated with :func:`scipy.signal.freqs`;
- burst: a rectangular sine burst sampled at 32 times the ADC rate and transformed
  numerically (a direct DTFT), not the analytic transform.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal as ssig
from scipy.special import j1

from ..errors import ParameterError

__all__ = ["iso9613_alpha_db_per_m", "iso_sound_speed", "piston_casing_pattern",
           "resonator_response", "burst_dtft"]


def iso_sound_speed(temperature_c: float) -> float:
    """Speed of sound in air, m/s: c = 343.2 (T / T0)^0.5, T0 = 293.15 K (ISO 9613-1, 6.2)."""
    t = temperature_c + 273.15
    if not t > 0:
        raise ParameterError(f"temperature_c must be above absolute zero, got {temperature_c!r}")
    return 343.2 * float(np.sqrt(t / 293.15))


def iso9613_alpha_db_per_m(frequency_hz: np.ndarray | float, *, temperature_c: float,
                           humidity_pct: float, pressure_kpa: float) -> np.ndarray:
    """Pure-tone atmospheric absorption, dB/m, ISO 9613-1:1993.

    Annex B: molar concentration of water vapour h = h_r (p_sat / p_r) / (p_a / p_r),
    p_sat / p_r = 10^C, C = -6.8346 (T01 / T)^1.261 + 4.6151, T01 = 273.16 K.
    Eqs. (3), (4): relaxation frequencies of oxygen and nitrogen,
    f_rO = (p_a/p_r) (24 + 4.04e4 h (0.02 + h) / (0.391 + h)),
    f_rN = (p_a/p_r) (T/T0)^-1/2 (9 + 280 h exp{-4.170 [(T/T0)^-1/3 - 1]}).
    Eq. (5): alpha = 8.686 f^2 [1.84e-11 (p_a/p_r)^-1 (T/T0)^1/2 + (T/T0)^-5/2
    (0.01275 e^{-2239.1/T} / (f_rO + f^2/f_rO) + 0.1068 e^{-3352.0/T} / (f_rN + f^2/f_rN))].
    """
    f = np.asarray(frequency_hz, dtype=float)
    big_t = temperature_c + 273.15
    t_rel = big_t / 293.15
    p_rel = pressure_kpa / 101.325
    if not (big_t > 0 and 0 <= humidity_pct <= 100 and p_rel > 0):
        raise ParameterError(f"bad air state T={temperature_c} C, RH={humidity_pct} %, "
                             f"p={pressure_kpa} kPa")
    c_exp = -6.8346 * (273.16 / big_t) ** 1.261 + 4.6151
    h = humidity_pct * 10.0 ** c_exp / p_rel
    fr_o = p_rel * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h))
    fr_n = p_rel / np.sqrt(t_rel) * (9.0 + 280.0 * h * np.exp(-4.170 * (t_rel ** (-1.0 / 3.0) - 1.0)))
    classical = 1.84e-11 / p_rel * np.sqrt(t_rel)
    vib_o = 0.01275 * np.exp(-2239.1 / big_t) / (fr_o + f * f / fr_o)
    vib_n = 0.1068 * np.exp(-3352.0 / big_t) / (fr_n + f * f / fr_n)
    return 8.686 * f * f * (classical + t_rel ** -2.5 * (vib_o + vib_n))


def piston_casing_pattern(cos_theta: ArrayLike, ka: ArrayLike) -> np.ndarray:
    """The paper's eq. 1, D(th) = 2 J1(ka sin th) / (ka sin th) x (0.525 + 0.475 cos th).

    cos_theta and ka broadcast against each other (ka may vary with frequency).
    Behind the transducer the casing factor is used as it stands (D(180 deg) = 0.05).
    """
    c = np.clip(np.asarray(cos_theta, dtype=float), -1.0, 1.0)
    x = np.asarray(ka, dtype=float) * np.sqrt(np.maximum(1.0 - c * c, 0.0))
    tiny = x < 1e-6
    xs = np.where(tiny, 1.0, x)
    piston = np.where(tiny, 1.0, 2.0 * j1(xs) / xs)
    return piston * (0.525 + 0.475 * c)


def resonator_response(frequency_hz: np.ndarray, *, center_hz: float, q: float,
                       carrier_hz: float) -> np.ndarray:
    """Second-order band-pass resonator, normalised to |H| = 1 at the carrier.

    H(s) = (w0/Q) s / (s^2 + (w0/Q) s + w0^2), evaluated on s = j 2 pi f with
    :func:`scipy.signal.freqs`.
    """
    if not (center_hz > 0 and q > 0):
        raise ParameterError(f"resonator needs center_hz > 0 and q > 0, got {center_hz}, {q}")
    w0 = 2 * np.pi * center_hz
    b, a = [w0 / q, 0.0], [1.0, w0 / q, w0 * w0]
    w = 2 * np.pi * np.concatenate([[carrier_hz], np.asarray(frequency_hz, dtype=float).ravel()])
    _, h = ssig.freqs(b, a, worN=w)
    return (h[1:] / abs(h[0])).reshape(np.shape(frequency_hz))


def burst_dtft(nfft: int, *, carrier_hz: float, cycles: int, rate_hz: float,
               oversample: int = 32) -> np.ndarray:
    """Spectrum of the emitted burst sin(2 pi fc t), 0 <= t < cycles / fc, in V s.

    On the DFT grid f_k = k rate_hz / nfft, k = 0 .. nfft // 2. The burst is sampled at
    ``oversample * rate_hz`` and transformed with a zero-padded FFT of ``oversample * nfft``
    points; times the sampling step this approximates the continuous transform (the
    aliasing from the fine rate is below 1e-3 of the in-band level).
    """
    fs = oversample * rate_hz
    t = np.arange(int(np.ceil(cycles / carrier_hz * fs))) / fs
    u = np.where(t < cycles / carrier_hz, np.sin(2 * np.pi * carrier_hz * t), 0.0)
    return np.fft.rfft(u, oversample * nfft)[: nfft // 2 + 1] / fs
