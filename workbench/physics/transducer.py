"""Transducer and burst responses: the waveform of one ray (paper sections 3.1 and 3.4).

The system response of eq. 3, h = h_T * h_Rm * h_R, seen through the emitted
burst u, is ``u * h_T * h_R`` delayed and scaled once per ray of the room
(eq. 2). :func:`ray_waveform` returns that per-ray waveform w[n] at the ADC rate
for a unit on-axis ray arriving at t = 0: it is the template of the matched
filter (paper section 5.1) and the pulse the synthesiser places at every ray.

Both transducers are normalised to unit gain at the carrier, so the overall
scale of a capture is carried by the (unknown) gain alone.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import fft as sfft

from ..errors import ParameterError
from ..scene import Scene, Transducer

__all__ = ["frequency_response", "burst_spectrum", "ray_waveform"]


def _resonator(f: np.ndarray, *, center_hz: float, q: float) -> np.ndarray:
    """Second-order band-pass H(jw) = (jw w0/Q) / (w0^2 - w^2 + jw w0/Q), |H(w0)| = 1."""
    w = 2 * np.pi * f
    w0 = 2 * np.pi * center_hz
    num = 1j * w * w0 / q
    return num / (w0 * w0 - w * w + num)


def frequency_response(transducer: Transducer, frequency_hz: ArrayLike, *,
                       carrier_hz: float) -> np.ndarray:
    """Complex frequency response of a transducer, normalised to |H(carrier)| = 1.

    ``kind="resonator"``: the analytic second-order band-pass at
    ``center_hz`` with quality factor ``q``. ``kind="file"``: the discrete-time
    Fourier transform of the measured impulse response at its own sample rate
    (exact for frequencies below its Nyquist rate; zero above it).
    """
    f = np.asarray(frequency_hz, dtype=float)
    if transducer.kind == "resonator":
        h = _resonator(f, center_hz=transducer.center_hz, q=transducer.q)
        ref = _resonator(np.asarray(carrier_hz), center_hz=transducer.center_hz, q=transducer.q)
    else:
        if transducer.response is None or transducer.sample_rate_hz is None:
            raise ParameterError("a 'file' transducer needs response and sample_rate_hz")
        taps = np.asarray(transducer.response, dtype=float)
        rate = float(transducer.sample_rate_hz)
        n = np.arange(taps.size)

        def dtft(freq: np.ndarray) -> np.ndarray:
            out = np.exp(-2j * np.pi * np.multiply.outer(freq, n) / rate) @ taps
            return np.where(np.abs(freq) < rate / 2, out, 0.0)

        h = dtft(f.reshape(-1)).reshape(f.shape)
        ref = dtft(np.asarray([carrier_hz]))[0]
    if abs(ref) < 1e-12:
        raise ParameterError(f"transducer response is zero at the carrier {carrier_hz} Hz")
    return h / abs(ref)


def burst_spectrum(frequency_hz: ArrayLike, *, carrier_hz: float, cycles: int) -> np.ndarray:
    """Fourier transform of u(t) = sin(2 pi fc t) for 0 <= t < cycles / fc (unit amplitude).

    Analytic: U(f) = (E(fc - f) - E(-fc - f)) / 2j with
    E(g) = (exp(2 pi j g T) - 1) / (2 pi j g), E(0) = T.
    """
    f = np.asarray(frequency_hz, dtype=float)
    t_end = cycles / carrier_hz

    def e(g: np.ndarray) -> np.ndarray:
        x = 2j * np.pi * g
        small = np.abs(g) * t_end < 1e-9
        safe = np.where(small, 1.0, x)
        return np.where(small, t_end, (np.exp(safe * t_end) - 1.0) / safe)

    return (e(carrier_hz - f) - e(-carrier_hz - f)) / 2j


def ray_waveform(scene: Scene, *, tolerance: float = 1e-7, max_seconds: float = 0.02
                 ) -> np.ndarray:
    """The waveform of one unit, on-axis ray arriving at t = 0, at the ADC rate.

    w = u * h_T * h_R (eq. 3 without the room), computed in the frequency
    domain on a long grid, then cut where the remaining energy falls below
    ``tolerance`` of the total (the resonators ring on after the burst).

    Returns
    -------
    w : np.ndarray [shape=(L,), float64]
        Samples at t = n / adc_rate_hz, n = 0 .. L-1. Scaled so that its
        matched-filter peak (sum w^2) equals ``adc_rate_hz * E`` with E the
        continuous-time energy; only relative values matter downstream.
    """
    sig = scene.signal
    fs = float(sig.adc_rate_hz)
    n_long = sfft.next_fast_len(int(max_seconds * fs))
    f = sfft.rfftfreq(n_long, 1.0 / fs)
    spec = (burst_spectrum(f, carrier_hz=sig.carrier_hz, cycles=sig.burst_cycles)
            * frequency_response(scene.transmitter, f, carrier_hz=sig.carrier_hz)
            * frequency_response(scene.receiver, f, carrier_hz=sig.carrier_hz))
    # Continuous spectrum -> samples: w[n] = w(n/fs) ~ fs * IDFT(spectrum).
    w = sfft.irfft(spec, n_long) * fs
    energy = np.cumsum(w[::-1] ** 2)[::-1]  # energy from n to the end
    keep = int(np.searchsorted(-energy, -tolerance * energy[0]))
    return np.ascontiguousarray(w[: max(keep, 8)])
