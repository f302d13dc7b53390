"""The signature chain of paper section 5.1: raw ADC samples to a signature s(k).

Steps (paper Fig. 6), all done in one pass in the frequency domain:

1. **Matched filter**: cross-correlation of the capture y with the template
   w, the waveform of one on-axis ray (``physics.transducer.ray_waveform``):
   ``Z(f) = Y(f) conj(W(f))``. A ray arriving at tau gives a correlation peak at
   lag tau (the template starts at the emission), so peak times are arrival
   times and ``c * t`` is the path length.
2. **Envelope demodulation**: keep the positive-frequency band around the
   carrier (the analytic signal), shift it to baseband.
3. **Low-pass and downsampling** by ``decimation`` (5 for the paper's 250 kHz
   -> 50 kHz): the band is weighted by a raised-cosine low-pass that is 1 up to
   ``band_hz / 2`` and 0 from ``band_hz`` on, and the inverse FFT is taken at the
   signature rate directly. The envelope is the magnitude of this complex
   baseband signal.
4. **Attenuation compensation**: multiply by ``r * 10**(alpha r / 20)`` with
   ``r = c t`` (clamped below at ``min_distance_m``), undoing the spreading and
   absorption of section 3.2, so a ray's peak height is its Gamma and beampattern
   product alone.
5. **Normalisation**: ADC counts carry an unknown overall gain, so the
   compensated envelope is divided by its RMS over the signature
   (``Signature.scale`` keeps the factor). Two signatures of the same capture
   geometry then compare equal whatever the gain. The locator re-normalises
   over its own matching window.

Only lags at which the whole template overlaps the capture are kept ("valid"
correlation): signature sample k is at ``t0 + k * decimation / adc_rate_hz``,
for ``k * decimation <= n - len(template)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import fft as sfft

from ..errors import ParameterError
from ..physics.air import absorption_db_per_m, speed_of_sound
from ..physics.transducer import ray_waveform
from ..scene import Scene

__all__ = ["Chain", "Signature", "build_chain", "signature", "baseband", "compensation",
           "lowpass_weights"]


@dataclass(frozen=True)
class Chain:
    """The fixed parameters of the signature chain of one scene.

    template : (L,) float64, the matched filter's template at the ADC rate.
    band_hz : the low-pass edge of step 3, Hz (< signature rate / 2).
    speed_m_s, alpha_db_per_m : used by the compensation of step 4 and to turn
        times into distances.
    """

    adc_rate_hz: int
    decimation: int
    carrier_hz: float
    template: np.ndarray
    band_hz: float
    speed_m_s: float
    alpha_db_per_m: float
    min_distance_m: float = 0.25

    @property
    def signature_rate_hz(self) -> float:
        return self.adc_rate_hz / self.decimation

    def n_signature(self, n_samples: int) -> int:
        """Number of signature samples of a capture of ``n_samples`` ADC samples."""
        valid = n_samples - self.template.size
        return valid // self.decimation + 1 if valid >= 0 else 0

    def fft_size(self, n_samples: int) -> int:
        """FFT length used for a capture: a multiple of the decimation, >= n + L."""
        need = -(-(n_samples + self.template.size) // self.decimation)
        return self.decimation * sfft.next_fast_len(need)


def build_chain(scene: Scene, *, speed_m_s: float | None = None, band_hz: float | None = None,
                min_distance_m: float = 0.25, decimation: int | None = None) -> Chain:
    """The chain of ``scene``: its template, rates, carrier and air.

    speed_m_s overrides the sound speed of the scene's air (the locator
    estimates it); band_hz defaults to 0.4 x the signature rate; decimation
    defaults to the scene's ADC rate / signature rate (the locator's coarse
    stage uses a larger one with a narrower band).
    """
    sig = scene.signal
    air = scene.air
    dec = sig.decimation if decimation is None else int(decimation)
    if dec < 1:
        raise ParameterError(f"decimation must be a positive integer, got {decimation!r}")
    rate = sig.adc_rate_hz / dec
    band = 0.4 * rate if band_hz is None else float(band_hz)
    if not 0 < band < rate / 2:
        raise ParameterError(f"band_hz must be in (0, {rate / 2}), got {band}")
    c = float(speed_of_sound(air.temperature_c)) if speed_m_s is None else float(speed_m_s)
    alpha = float(absorption_db_per_m(sig.carrier_hz, temperature_c=air.temperature_c,
                                      humidity_pct=air.humidity_pct,
                                      pressure_kpa=air.pressure_kpa))
    tpl = ray_waveform(scene)
    tpl.setflags(write=False)
    return Chain(adc_rate_hz=sig.adc_rate_hz, decimation=dec,
                 carrier_hz=sig.carrier_hz, template=tpl, band_hz=band, speed_m_s=c,
                 alpha_db_per_m=alpha, min_distance_m=min_distance_m)


def lowpass_weights(offset_hz: np.ndarray, *, band_hz: float) -> np.ndarray:
    """Raised-cosine low-pass of step 3: 1 for |f| <= band/2, 0 for |f| >= band."""
    a = np.abs(offset_hz) / band_hz
    return np.where(a <= 0.5, 1.0, np.where(a >= 1.0, 0.0, 0.5 + 0.5 * np.cos(2 * np.pi * (a - 0.5))))


def _band(chain: Chain, nfft: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Bin offsets m, their weights, and the carrier bin for an FFT of length nfft."""
    df = chain.adc_rate_hz / nfft
    jc = int(round(chain.carrier_hz / df))
    mb = int(np.floor(chain.band_hz / df))
    m = np.arange(-mb, mb + 1)
    return m, lowpass_weights(m * df, band_hz=chain.band_hz), jc


def baseband(samples: ArrayLike, *, chain: Chain) -> np.ndarray:
    """Steps 1-3: matched filter, demodulation, low-pass and downsampling.

    Parameters
    ----------
    samples : np.ndarray [shape=(..., n)]
        Raw ADC samples (any real dtype); leading axes are batch axes.

    Returns
    -------
    z : np.ndarray [shape=(..., K), complex128]
        Complex baseband of the matched-filter output at the signature rate;
        ``abs(z)`` is the envelope. K = ``chain.n_signature(n)``.
    """
    y = np.asarray(samples, dtype=float)
    n = y.shape[-1]
    k_out = chain.n_signature(n)
    if k_out <= 0:
        raise ParameterError(f"a capture of {n} samples is shorter than the template "
                             f"({chain.template.size} samples)")
    nfft = chain.fft_size(n)
    spec = sfft.rfft(y, nfft, axis=-1) * np.conj(sfft.rfft(chain.template, nfft))
    m, wts, jc = _band(chain, nfft)
    nb = nfft // chain.decimation
    zb = np.zeros(y.shape[:-1] + (nb,), dtype=complex)
    zb[..., m % nb] = spec[..., jc + m] * wts
    z = sfft.ifft(zb, axis=-1) * (2.0 / chain.decimation)
    return z[..., :k_out]


def compensation(time_s: ArrayLike, *, chain: Chain) -> np.ndarray:
    """Step 4: the gain r 10^(alpha r / 20), r = max(c t, min_distance_m)."""
    r = np.maximum(chain.speed_m_s * np.asarray(time_s, dtype=float), chain.min_distance_m)
    return r * 10.0 ** (chain.alpha_db_per_m * r / 20.0)


@dataclass(frozen=True)
class Signature:
    """A signature s(k) with its time axis.

    time_s : (K,) time after emission of each sample, s.
    values : (..., K) compensated envelope divided by ``scale`` (unit RMS).
    envelope : (..., K) the uncompensated envelope |z| (ADC-count units).
    scale : (...,) the RMS the compensated envelope was divided by.
    """

    time_s: np.ndarray
    values: np.ndarray
    envelope: np.ndarray
    scale: np.ndarray
    speed_m_s: float

    @property
    def distance_m(self) -> np.ndarray:
        """(K,) path length of each sample, c t."""
        return self.time_s * self.speed_m_s


def signature_time(n_samples: int, *, t0_s: float, chain: Chain) -> np.ndarray:
    """(K,) times of the signature samples of a capture starting at t0_s."""
    k = np.arange(chain.n_signature(n_samples))
    return t0_s + k * (chain.decimation / chain.adc_rate_hz)


def finish(envelope: np.ndarray, time_s: np.ndarray, *, chain: Chain) -> Signature:
    """Steps 4-5 on an envelope: compensation and unit-RMS normalisation."""
    comp = envelope * compensation(time_s, chain=chain)
    scale = np.sqrt(np.mean(comp**2, axis=-1))
    safe = np.where(scale > 0, scale, 1.0)
    return Signature(time_s=time_s, values=comp / safe[..., None], envelope=envelope,
                     scale=scale, speed_m_s=chain.speed_m_s)


def signature(samples: ArrayLike, *, t0_s: float, chain: Chain) -> Signature:
    """The signature of a raw capture (paper section 5.1, Fig. 6).

    Parameters
    ----------
    samples : np.ndarray [shape=(..., n)]
        Raw ADC samples; sample 0 is ``t0_s`` seconds after emission.
    t0_s : float
        Time of sample 0 after emission, s.
    chain : Chain
        From :func:`build_chain`.
    """
    y = np.asarray(samples)
    env = np.abs(baseband(y, chain=chain))
    return finish(env, signature_time(y.shape[-1], t0_s=t0_s, chain=chain), chain=chain)


def raw_noise_std(samples: ArrayLike, *, chain: Chain, floor_db: float = -60.0) -> float:
    """Standard deviation of the white noise in a capture, from its out-of-band spectrum.

    The signal lives in the transducers' band; the bins where the per-ray
    waveform's power is ``floor_db`` below its peak (and above 5 % of the
    Nyquist rate, below 95 %) hold noise alone. The median of their power is
    robust to a few narrow-band interferers: for white noise |Y|^2 is
    exponential with mean n sigma^2 and median ln 2 times that.

    Returns 0 for a capture without noise.
    """
    y = np.asarray(samples, dtype=float)
    n = y.size
    spec = sfft.rfft(y)
    ref = np.abs(sfft.rfft(chain.template, n)) ** 2
    f = sfft.rfftfreq(n, 1.0 / chain.adc_rate_hz)
    nyq = chain.adc_rate_hz / 2
    quiet = (ref < ref.max() * 10 ** (floor_db / 10)) & (f > 0.05 * nyq) & (f < 0.95 * nyq)
    if quiet.sum() < 16:
        raise ParameterError("no out-of-band spectrum to estimate the noise from")
    power = np.median(np.abs(spec[quiet]) ** 2) / np.log(2.0)
    return float(np.sqrt(power / n))


def baseband_noise_std(sigma_raw: float, *, chain: Chain, n_samples: int) -> float:
    """RMS |z| of the complex baseband that white noise of std ``sigma_raw`` gives.

    E|z_k|^2 = (2 / D)^2 n_fft sigma^2 sum_m |W|^2 H^2 / n_b^2 for the chain of
    :func:`baseband` (D the decimation, n_b = n_fft / D).
    """
    nfft = chain.fft_size(n_samples)
    m, wts, jc = _band(chain, nfft)
    w = sfft.rfft(chain.template, nfft)[jc + m]
    nb = nfft // chain.decimation
    power = (2.0 / chain.decimation) ** 2 * nfft * sigma_raw**2 * np.sum(np.abs(w) ** 2 * wts**2)
    return float(np.sqrt(power) / nb)
