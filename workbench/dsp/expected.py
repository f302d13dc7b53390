"""Expected signatures: the signature chain applied to the model's rays, without raw samples.

A capture is ``y = g sum_i a_i w(t - tau_i)``, so after the matched filter its
spectrum is ``g |W(f)|^2 sum_i a_i exp(-2 pi j f (tau_i - t0))``. The expected
signature evaluates exactly this on the band the chain keeps and then runs the
same demodulation, low-pass, downsampling, compensation and normalisation as
:func:`workbench.dsp.chain.signature`. The sum over rays is complex, so rays
that overlap within a pulse length interfere with their true phases (near a
ceiling-mounted base station the line of sight, the ceiling and the wall
paths arrive within centimetres of each other).

This is the paper's frequency-domain evaluation (section 5.1, "Fourier
transforms were used ... for increased speed"), exact up to the capture's
edges; ``tests/test_expected.py`` checks it against the chain applied to a
noise-free synthesised capture.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import fft as sfft

from ..physics.rays import RayModel, arrivals
from ..scene import Scene
from .chain import Chain, Signature, _band, finish, signature_time

__all__ = ["expected_baseband", "expected_signature"]


def expected_baseband(
    delays_s: ArrayLike,
    amplitudes: ArrayLike,
    *,
    chain: Chain,
    n_samples: int,
    t0_s: float = 0.0,
) -> np.ndarray:
    """Complex baseband of the matched-filter output that a set of rays produces.

    Parameters
    ----------
    delays_s, amplitudes : np.ndarray [shape=(..., N)]
        Rays (zero amplitude for absent ones); leading axes are batch axes.
    n_samples, t0_s : the capture the signature is to be comparable with.

    Returns
    -------
    z : np.ndarray [shape=(..., K), complex128], as :func:`~workbench.dsp.chain.baseband`.
    """
    tau = np.asarray(delays_s, dtype=float)
    amp = np.asarray(amplitudes, dtype=float)
    fs = chain.adc_rate_hz
    nfft = chain.fft_size(n_samples)
    rel = (tau - t0_s) * fs
    amp = np.where((rel > -chain.template.size) & (rel < n_samples), amp, 0.0)
    m, wts, jc = _band(chain, nfft)
    w = sfft.rfft(chain.template, nfft)[jc + m]
    response = (np.abs(w) ** 2) * wts  # (B,)
    phase = np.exp(-2j * np.pi * rel[..., None, :] * ((jc + m) / nfft)[:, None])  # (..., B, N)
    spec = response * np.einsum("...bn,...n->...b", phase, amp)
    nb = nfft // chain.decimation
    zb = np.zeros(spec.shape[:-1] + (nb,), dtype=complex)
    zb[..., m % nb] = spec
    z = sfft.ifft(zb, axis=-1) * (2.0 / chain.decimation)
    return z[..., : chain.n_signature(n_samples)]


def expected_signature(
    scene: Scene,
    receiver: ArrayLike,
    *,
    chain: Chain,
    n_samples: int,
    t0_s: float = 0.0,
    receiver_axis: ArrayLike | None = None,
    model: RayModel | None = None,
    max_distance: float = 15.0,
) -> Signature:
    """The signature the model expects at one receiver position (paper section 4.2, step 4).

    receiver : (3,) position, m. n_samples, t0_s : length and start of the
    capture it is to be compared with. Returns a :class:`Signature` normalised
    like a measured one.
    """
    arr = arrivals(scene, receiver, receiver_axis=receiver_axis, max_distance=max_distance,
                   model=model)
    z = expected_baseband(arr.delay_s, arr.amplitude, chain=chain, n_samples=n_samples,
                          t0_s=t0_s)
    return finish(np.abs(z), signature_time(n_samples, t0_s=t0_s, chain=chain), chain=chain)
