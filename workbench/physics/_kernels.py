"""Compiled inner loop of the ray model (numba): one fused pass per (receiver, image).

numpy cannot reach the locator's budget here: the (P, M) ray arrays need about
fifteen elementwise passes, each a few milliseconds at 13,000 x 300. This
kernel does all of it in one pass over memory, in parallel over receivers.
The inner loop is written so that LLVM vectorises it: images as separate
coordinate arrays, no branches, and a beampattern polynomial of fixed length
:data:`N_BEAM` (zero-padded, see :class:`~workbench.physics.beampattern.BeamSeries`).
It mirrors :func:`workbench.physics.rays.arrivals`, the direct float64
evaluation that ``tests/test_rays.py`` compares it with.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._jit import kernel

#: Length of the beampattern polynomials the kernel evaluates (fixed so the loop unrolls).
N_BEAM = 16


@kernel(parallel=True, fastmath=True, error_model="numpy")
def rays_kernel(
    x: np.ndarray,  # (P, 3) float32 receivers
    v: np.ndarray,  # (P, 3) float32 receiver axes
    img: np.ndarray,  # (3, M) float32 image positions, one row per coordinate
    axes: np.ndarray,  # (3, M) float32 mirrored transmitter axes
    gamma: np.ndarray,  # (M,) float32 products of reflection factors
    tx_poly: np.ndarray,  # (N_BEAM,) float32 beampattern coefficients in sin^2 theta
    rx_poly: np.ndarray,  # (N_BEAM,) float32
    beta: np.float32,  # absorption of pressure, nepers per metre
    max_distance: np.float32,
    dist: np.ndarray,  # (P, M) float32 out: path lengths, m
    amp: np.ndarray,  # (P, M) float32 out: amplitudes, 0 past max_distance
) -> None:
    for p in numba.prange(x.shape[0]):
        ray_row(x, v, p, img, axes, gamma, tx_poly, rx_poly, beta, max_distance, dist, amp)


@kernel(fastmath=True, error_model="numpy", inline="always")
def ray_row(x: np.ndarray, v: np.ndarray, p: int, img: np.ndarray, axes: np.ndarray,
            gamma: np.ndarray, tx_poly: np.ndarray, rx_poly: np.ndarray, beta: np.float32,
            max_distance: np.float32, dist: np.ndarray, amp: np.ndarray) -> None:
    """Row p of :func:`rays_kernel`: the rays of one receiver from every source."""
    n_m = img.shape[1]
    one = np.float32(1.0)
    kd0 = np.float32(0.525)
    kd1 = np.float32(0.475)
    tiny = np.float32(1e-9)
    zero = np.float32(0.0)
    ix, iy, iz = img[0], img[1], img[2]
    ax, ay, az = axes[0], axes[1], axes[2]
    x0, x1, x2 = x[p, 0], x[p, 1], x[p, 2]
    v0, v1, v2 = v[p, 0], v[p, 1], v[p, 2]
    drow = dist[p]
    arow = amp[p]
    for m in range(n_m):
        e0 = x0 - ix[m]
        e1 = x1 - iy[m]
        e2 = x2 - iz[m]
        d = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        drow[m] = d
        inv = one / (d if d > tiny else tiny)
        ct = min(max((ax[m] * e0 + ay[m] * e1 + az[m] * e2) * inv, -one), one)
        cr = min(max(-(v0 * e0 + v1 * e1 + v2 * e2) * inv, -one), one)
        ut = one - ct * ct
        ur = one - cr * cr
        bt = tx_poly[N_BEAM - 1]
        br = rx_poly[N_BEAM - 1]
        for j in range(N_BEAM - 2, -1, -1):
            bt = bt * ut + tx_poly[j]
            br = br * ur + rx_poly[j]
        a = gamma[m] * bt * (kd0 + kd1 * ct) * br * (kd0 + kd1 * cr) * math.exp(-beta * d) * inv
        arow[m] = a if d <= max_distance else zero
