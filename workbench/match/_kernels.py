"""Compiled inner loops of the locator (numba): expected envelopes and match values.

For each candidate the expected complex baseband over the matching window is
built ray by ray from the polyphase pulse table (:mod:`workbench.match.pulse`),
turned into a compensated envelope, and compared with the measured signature
by the selected metric, all inside one parallel loop, so no
(candidates x samples) array is ever stored, let alone (candidates x samples x
rays). ``tests/test_match.py`` checks every metric against a slow numpy
reference on the exact (frequency-domain) expected signature.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._jit import kernel

#: Metric ids (see :data:`workbench.match.locate.METRICS`).
WLS, M1, M2, NCC, XSPEC = 0, 1, 2, 3, 4

#: ``fastmath`` of :func:`_baseband`: every flag of ``fastmath=True`` but ``reassoc``. With
#: reassociation allowed, the machine code numba compiles in a process and the code it
#: writes to (and later loads from) its on-disk cache rounded the grid scans' values
#: (``interp=False``) differently, by up to 2e-7 of chi^2 per sample: a process that
#: compiled the kernels (a cold cache, e.g. a test suite in a fresh clone) tracked seed 12's
#: walk to a different end than one that loaded them (issue 12's ridge test). Without it
#: both are bitwise equal (tests/test_jit.py), for about 8 % more CPU in the scans.
BASEBAND_FASTMATH = frozenset({"nnan", "ninf", "nsz", "arcp", "afn", "contract"})


@kernel(fastmath=set(BASEBAND_FASTMATH), error_model="numpy")
def _baseband(dist: np.ndarray, amp: np.ndarray, inv_c: float, t_origin: float, ts: float,
              tab_re: np.ndarray, tab_im: np.ndarray, center: int, phases: int, fc: float,
              cis_re: np.ndarray, cis_im: np.ndarray, zr: np.ndarray, zi: np.ndarray,
              interp: bool) -> None:
    """Add every ray of one candidate into the complex buffer z.

    z = zr + j zi is padded by ``taps`` on both sides: window sample k (at
    t_origin + k ts) is z[k + taps], so every ray writes whole table rows with
    no bounds arithmetic and the tap loop compiles to vector instructions.

    interp=True interpolates the pulse linearly between the two nearest of the
    table's sub-sample phases and takes the carrier phase exp(-2 pi j fc tau)
    from float32 trigonometry (the refinement). interp=False (the grid stage
    and the scans: about half the work) reads the nearest phase row, an error
    of at most half a phase step, and the carrier from the lookup table cis
    (L entries, an error of at most pi / L rad).
    """
    taps = tab_re.shape[1]
    n_buf = zr.shape[0] - 2 * taps
    n_cis = cis_re.shape[0]
    inv_ts = 1.0 / ts
    zr[:] = 0.0
    zi[:] = 0.0
    for m in range(dist.shape[0]):
        a = amp[m]
        if a == 0.0:
            continue
        tau = dist[m] * inv_c
        u = (tau - t_origin) * inv_ts
        if u < -2 * taps or u > n_buf + 2 * taps:
            continue
        k_int = math.floor(u)
        # the ray touches window samples k_int - center .. k_int - center + taps - 1
        if k_int < center - taps + 1 or k_int > n_buf - 1 + center:
            continue
        f = (u - k_int) * phases
        cyc = fc * tau  # carrier cycles, reduced to [0, 1) in float64
        frac = cyc - math.floor(cyc)
        k0 = int(k_int) - center + taps
        if interp:
            r0 = min(int(f), phases - 1)
            fr = np.float32(f - r0)
            ph = np.float32(2.0 * math.pi * frac)
            cr = np.float32(a) * math.cos(ph)
            ci = -np.float32(a) * math.sin(ph)
            z_r = zr[k0:k0 + taps]
            z_i = zi[k0:k0 + taps]
            p0r, p1r = tab_re[r0], tab_re[r0 + 1]
            p0i, p1i = tab_im[r0], tab_im[r0 + 1]
            for j in range(taps):
                pr = p0r[j] + fr * (p1r[j] - p0r[j])
                pi = p0i[j] + fr * (p1i[j] - p0i[j])
                z_r[j] += cr * pr - ci * pi
                z_i[j] += cr * pi + ci * pr
        else:
            r0 = min(int(f + 0.5), phases)
            i = min(int(frac * n_cis), n_cis - 1)
            cr = np.float32(a) * cis_re[i]
            ci = np.float32(a) * cis_im[i]
            z_r = zr[k0:k0 + taps]
            z_i = zi[k0:k0 + taps]
            pr_row = tab_re[r0]
            pi_row = tab_im[r0]
            for j in range(taps):
                pr = pr_row[j]
                pi = pi_row[j]
                z_r[j] += cr * pr - ci * pi
                z_i[j] += cr * pi + ci * pr


@kernel(parallel=True, fastmath=True, error_model="numpy")
def envelopes(dist: np.ndarray, amp: np.ndarray, inv_c: np.ndarray, t_origin: float, ts: float,
              tab_re: np.ndarray, tab_im: np.ndarray, center: int, phases: int, fc: float,
              cis_re: np.ndarray, cis_im: np.ndarray, comp: np.ndarray, out: np.ndarray) -> None:
    """Compensated expected envelopes: out[p, k] = |z_p(t_k)| comp[k].

    dist, amp : (P, M) rays; inv_c : (P,) 1 / sound speed per candidate;
    comp : (K,) compensation gains; out : (P, K).
    """
    n_p = dist.shape[0]
    n_k = out.shape[1]
    taps = tab_re.shape[1]
    for p in numba.prange(n_p):
        zr = np.empty(n_k + 2 * taps, dtype=np.float32)
        zi = np.empty(n_k + 2 * taps, dtype=np.float32)
        _baseband(dist[p], amp[p], inv_c[p], t_origin, ts, tab_re, tab_im, center, phases, fc,
                  cis_re, cis_im, zr, zi, True)
        for k in range(n_k):
            out[p, k] = math.sqrt(zr[k + taps] ** 2 + zi[k + taps] ** 2) * comp[k]


@kernel(fastmath=True, error_model="numpy")
def _score(e: np.ndarray, s: np.ndarray, w: np.ndarray, metric: int, lag: int) -> float:
    """Match value of one expected envelope e (length K + 2 lag) against s (K,)."""
    n_k = s.shape[0]
    if metric == WLS:
        sws = 0.0
        swe = 0.0
        wee = 0.0
        for k in range(n_k):
            ek = e[k + lag]
            sws += w[k] * s[k] * s[k]
            swe += w[k] * s[k] * ek
            wee += w[k] * ek * ek
        chi2 = sws
        if swe > 0.0 and wee > 0.0:
            chi2 = sws - swe * swe / wee
        return -chi2 / n_k
    if metric == M1 or metric == M2:
        ee = 0.0
        for k in range(n_k):
            ee += e[k + lag] * e[k + lag]
        g = 1.0 / math.sqrt(ee / n_k) if ee > 0.0 else 0.0
        acc = 0.0
        for k in range(n_k):
            d = s[k] - g * e[k + lag]
            acc += abs(d) if metric == M1 else d * d
        return -acc / n_k
    # NCC (lag 0) and XSPEC (best over lags -lag..lag)
    ss = 0.0
    for k in range(n_k):
        ss += s[k] * s[k]
    best = -1.0
    lo = 0 if metric == NCC else -lag
    hi = 0 if metric == NCC else lag
    for ell in range(lo, hi + 1):
        se = 0.0
        ee = 0.0
        for k in range(n_k):
            ek = e[k + lag + ell]
            se += s[k] * ek
            ee += ek * ek
        v = se / math.sqrt(ss * ee) if ss > 0.0 and ee > 0.0 else 0.0
        if v > best:
            best = v
    return best


@kernel(parallel=True, fastmath=True, error_model="numpy")
def scores(dist: np.ndarray, amp: np.ndarray, inv_c: np.ndarray, t_origin: float, ts: float,
           tab_re: np.ndarray, tab_im: np.ndarray, center: int, phases: int, fc: float,
           cis_re: np.ndarray, cis_im: np.ndarray,
           comp: np.ndarray, s: np.ndarray, w: np.ndarray, metric: int, lag: int,
           interp: bool, out: np.ndarray) -> None:
    """Match value of every candidate; the expected envelope spans K + 2 lag samples.

    comp : (K + 2 lag,) compensation over the extended window (t_origin is its
    first sample); s, w : (K,) measured signature and weights; out : (P,).
    """
    n_p = dist.shape[0]
    n_buf = comp.shape[0]
    taps = tab_re.shape[1]
    block = 64  # candidates per parallel task: the buffers are allocated once per block
    for b in numba.prange((n_p + block - 1) // block):
        zr = np.empty(n_buf + 2 * taps, dtype=np.float32)
        zi = np.empty(n_buf + 2 * taps, dtype=np.float32)
        e = np.empty(n_buf, dtype=np.float64)
        for p in range(b * block, min(n_p, (b + 1) * block)):
            _baseband(dist[p], amp[p], inv_c[p], t_origin, ts, tab_re, tab_im, center, phases,
                      fc, cis_re, cis_im, zr, zi, interp)
            for k in range(n_buf):
                e[k] = math.sqrt(zr[k + taps] ** 2 + zi[k + taps] ** 2) * comp[k]
            out[p] = _score(e, s, w, metric, lag)
