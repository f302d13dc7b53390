"""The baseband pulse of one ray, tabulated for fast expected signatures.

After the signature chain (:mod:`workbench.dsp.chain`) one ray of amplitude a
arriving at tau contributes ``a * exp(-2 pi j fc tau) * p(t - tau)`` to the
complex baseband z(t), with the complex pulse

    p(s) = integral |W(f)|^2 H(f - fc) exp(2 pi j (f - fc) s) df

(W the spectrum of the per-ray waveform, H the chain's low-pass). The expected
signature of a set of rays is then ``|sum_i a_i exp(-2 pi j fc tau_i) p(t_k - tau_i)|``
compensated and normalised: a coherent sum, evaluated only where p is not
negligible (a few dozen signature samples per ray) instead of over the whole
spectrum.

:class:`PulseTable` samples p at the signature rate for ``R`` sub-sample
offsets (a polyphase table), so a ray at a fractional sample position reads a
contiguous row, linearly interpolated between two neighbouring phases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft

from ..dsp.chain import Chain, build_chain, lowpass_weights
from ..scene import Scene

__all__ = ["PulseTable", "PulseTables", "build_pulse_table", "build_pulse_tables", "half_rise"]


@dataclass(frozen=True)
class PulseTable:
    """p(s) at ``s = (j - center - r / phases) * Ts`` for r = 0..phases, j = 0..taps-1.

    re, im : (phases + 1, taps) float32. Ts = 1 / signature rate.
    Values are in the units of :func:`workbench.dsp.chain.baseband`, so a
    prediction from the table equals the chain's output for the same rays.
    """

    re: np.ndarray
    im: np.ndarray
    center: int
    phases: int
    sample_period_s: float
    carrier_hz: float
    #: exp(-2 pi j (i + 1/2) / L), i = 0..L-1: the carrier phase by lookup (float32).
    cis_re: np.ndarray
    cis_im: np.ndarray

    @property
    def taps(self) -> int:
        return int(self.re.shape[1])


def build_pulse_table(chain: Chain, *, phases: int = 32, tolerance: float = 1e-5,
                      cis_size: int = 1 << 14) -> PulseTable:
    """Tabulate the chain's baseband pulse (see module docstring).

    tolerance : the table covers the span where |p| exceeds this fraction of
        its peak.
    cis_size : entries of the carrier-phase lookup table (error <= pi / size rad).
    """
    fs = chain.adc_rate_hz
    dec = chain.decimation
    n_big = dec * 2**14  # fine frequency grid: df = fs / n_big (3 Hz at 250 kHz)
    df = fs / n_big
    spec_w = sfft.rfft(chain.template, n_big)
    jc = chain.carrier_hz / df
    mb = int(np.floor(chain.band_hz / df))
    m = np.arange(-mb, mb + 1)
    j = np.round(jc).astype(int) + m
    f_off = j * df - chain.carrier_hz
    resp = np.abs(spec_w[j]) ** 2 * lowpass_weights(f_off, band_hz=chain.band_hz)
    # p(s) on a grid of ds = Ts / phases by one inverse FFT: N = 1 / (ds df) points.
    n_f = phases * n_big // dec
    grid = np.zeros(n_f, dtype=complex)
    grid[m % n_f] = resp
    # the bins sit at f_off, not at m*df: apply the sub-bin shift as a phase in time
    ds = 1.0 / (n_f * df)
    s = np.arange(n_f) * ds
    s[s > s[-1] / 2] -= n_f * ds  # negative times wrap to the end
    p = sfft.ifft(grid) * n_f * np.exp(2j * np.pi * (j[0] * df - chain.carrier_hz - m[0] * df) * s)
    # Units of chain.baseband: there z = 2 / (D nb) x (a sum over bins of width fs / n),
    # with nb = n / D, i.e. 2 / fs x (the integral); our sum has bins of width df.
    p = p * (2.0 * df / fs)
    mag = np.abs(p)
    keep = mag > tolerance * mag.max()
    t_keep = s[keep]
    ts = dec / fs
    lo = int(np.floor(t_keep.min() / ts)) - 1
    hi = int(np.ceil(t_keep.max() / ts)) + 1
    # extended to a multiple of 4 taps (the extra ones hold the pulse's tail, below
    # the tolerance): whole vector registers in the kernels' tap loops, which
    # measured 14 % faster at 28 taps than at 27
    taps = -(-(hi - lo + 1) // 4) * 4
    center = -lo
    r = np.arange(phases + 1)[:, None]
    jj = np.arange(taps)[None, :]
    s_req = (jj - center - r / phases) * ts  # (phases+1, taps)
    idx = np.rint(s_req / ds).astype(np.int64) % n_f
    vals = p[idx]
    cis = -2.0 * np.pi * (np.arange(cis_size) + 0.5) / cis_size
    return PulseTable(re=np.ascontiguousarray(vals.real, dtype=np.float32),
                      im=np.ascontiguousarray(vals.imag, dtype=np.float32),
                      center=center, phases=phases, sample_period_s=ts,
                      carrier_hz=chain.carrier_hz,
                      cis_re=np.cos(cis).astype(np.float32), cis_im=np.sin(cis).astype(np.float32))


@dataclass(frozen=True)
class PulseTables:
    """The two signature chains of a locator and their pulse tables, built once per scene.

    chain / table : the full-rate chain and its pulse (the fits that compare modes).
    coarse / coarse_table : the coarse chain (``coarse_factor`` x the decimation,
        a narrower low-pass) and its pulse, cut at 1e-3 of its peak (27 taps
        instead of 49) with 64 sub-sample phases: the grid, the scans (nearest
        phase) and the polish (interpolated) run on it.
    pulse_width : the noise's correlation length in full-rate samples,
        sum p^2 / max p^2: a sum of K squared correlated residuals carries about
        K / pulse_width degrees of freedom (Bartlett).
    rise_s : half-rise time of one ray's envelope (:func:`half_rise`), for the
        LoS detector's leading-edge timing.
    """

    chain: Chain
    coarse: Chain
    table: PulseTable
    coarse_table: PulseTable
    pulse_width: float
    rise_s: float

    @property
    def pulse_m(self) -> float:
        """Half the full-rate pulse's length in path metres (its centre tap)."""
        return self.table.center * self.table.sample_period_s * self.chain.speed_m_s


def build_pulse_tables(scene: Scene, *, coarse_factor: int) -> PulseTables:
    """The :class:`PulseTables` of a scene."""
    chain = build_chain(scene)
    coarse_dec = scene.signal.decimation * coarse_factor
    coarse = build_chain(scene, decimation=coarse_dec,
                         band_hz=0.4 * scene.signal.adc_rate_hz / coarse_dec)
    table = build_pulse_table(chain)
    coarse_table = build_pulse_table(coarse, tolerance=1e-3, phases=64)
    p2 = table.re[0].astype(float) ** 2 + table.im[0].astype(float) ** 2
    return PulseTables(chain=chain, coarse=coarse, table=table, coarse_table=coarse_table,
                       pulse_width=float(np.sum(p2) / np.max(p2)), rise_s=half_rise(table))


def half_rise(table: PulseTable) -> float:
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
