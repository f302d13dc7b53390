"""Honest uncertainties of a least-squares fit over groups of samples (captures).

A fit's curvature (Gauss-Newton J^T J over the noise model) states how well the
noise alone pins the parameters. It knows nothing of what the model gets wrong:
captures from a world that is not the model (another simulator, a real room)
leave residuals that are correlated within each capture and differ from capture
to capture, and the parameters the fit holds fixed (the humidity, a transducer
pair's split, see :mod:`workbench.study.fitparams`) are only known to a tolerance.
Two terms, both computed from one Jacobian at the solution:

* **Spread over captures** (:func:`jackknife_cov`): the delete-one jackknife over
  the groups (Quenouille, Tukey; Efron and Stein 1981), linearised: leaving out
  group i moves the estimate by one Gauss-Newton step,
  delta_i = -(H - H_i)^-1 (G - g_i), with H = sum_i J_i^T J_i + P the information,
  G = sum_i J_i^T r_i + P theta the gradient, and H_i, g_i group i's shares.
  Cov = (n - 1)/n sum_i (delta_i - mean)(delta_i - mean)^T. For a mean this is
  exactly s^2 / n (the test checks it). It measures how much the captures disagree
  about the parameters, whatever the cause, with each capture's residuals taken
  as one correlated block (no assumption about the correlation within a capture).
  A prior (precision P) is a measurement the jackknife cannot resample: its share
  H^-1 P H^-1 is added.
* **Fixed parameters** (:func:`consider_shifts`): a parameter the fit holds at its
  stated value, moved by its tolerance sigma_phi, moves the estimate by
  -H^-1 J^T J_phi sigma_phi (the "consider covariance" of orbit determination:
  parameters considered, not estimated). Their outer products add.

Per-capture nuisances (position, tilt) are marginalised by projecting each
capture's columns out of its block (:func:`project_out`): the Schur complement
of the joint information, in residual form.

Three more terms (eighth session, docs/calibration.md "Uncertainties that cover"):

* **The carrier's ripple** (:func:`ripple_sd`): overlapping rays add with their
  carrier phases, so the cost over a room size has a local minimum every half
  wavelength (4.3 mm) and a fit can settle one carrier cycle off (held-out survey
  3711: room y 4.8 mm off with +- 0.2 mm; one cycle nearer the truth the cost was
  lower). Every local term above is blind to that. The neighbouring minima's costs,
  as likelihood ratios, make a mixture whose second moment about the fitted value is
  the term. The cost increments are the noise model's; a likelihood whose residuals
  are correlated overstates them by the ratio of the robust (jackknife) to the naive
  variance, so each increment is divided by it (the adjusted likelihood ratio of a
  misspecified model: Rotnitzky and Jewell 1990, Chandler and Bate 2007).
* **A tied pair's split** (in ``calibrate._uncertainty``): a tied transducer pair
  is fitted as one value; each transducer's own value differs from it by half the
  pair's difference, which no recording sees (eq. 3 is symmetric): with each
  transducer N(stated, sigma_prior^2), that is sigma_prior / sqrt(2).
* **Correlated noise** (:func:`correlation_time`): the noise's curvature counts
  ``width`` samples per independent one (the pulse); the residuals' own integrated
  autocorrelation time is longer where the model is wrong (foreign surveys: 17
  samples against the pulse's 8.9). The noise term scaled by the ratio is a floor.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ParameterError

__all__ = ["project_out", "jackknife_cov", "consider_shifts", "ripple_sd", "correlation_time"]


def project_out(nuisance: np.ndarray, *blocks: np.ndarray) -> list[np.ndarray]:
    """Each of ``blocks`` (K, m) or (K,) minus its least-squares fit by the columns of
    ``nuisance`` (K, p): what the nuisances cannot absorb."""
    nuisance = np.asarray(nuisance, dtype=float)
    if nuisance.ndim != 2:
        raise ParameterError(f"nuisance must be (K, p), got shape {nuisance.shape}")
    q, s, _ = np.linalg.svd(nuisance, full_matrices=False)
    q = q[:, s > (s.max(initial=0.0) * 1e-10)]
    return [np.asarray(b, dtype=float) - q @ (q.T @ np.asarray(b, dtype=float)) for b in blocks]


def jackknife_cov(jacobians: Sequence[np.ndarray], residuals: Sequence[np.ndarray], *,
                  prior_precision: np.ndarray | None = None,
                  prior_gradient: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Linearised delete-one jackknife covariance of a least-squares estimate over groups.

    jacobians : per group (K_i, m), d r_i / d theta at the estimate (nuisances
        projected out); residuals : per group (K_i,), so that the objective is
        1/2 sum_i |r_i|^2 + 1/2 theta^T P theta.
    prior_precision : (m,) the diagonal P of a Gaussian prior (0 for none);
        prior_gradient : (m,) its gradient P theta at the estimate.
    Returns (cov (m, m) of the spread plus the prior's share, H (m, m)).
    """
    if len(jacobians) != len(residuals) or len(jacobians) < 2:
        raise ParameterError("a jackknife needs at least two groups, each a Jacobian and residuals")
    m = np.asarray(jacobians[0]).shape[1]
    p = np.zeros(m) if prior_precision is None else np.asarray(prior_precision, dtype=float)
    pg = np.zeros(m) if prior_gradient is None else np.asarray(prior_gradient, dtype=float)
    hs = [np.asarray(j).T @ np.asarray(j) for j in jacobians]
    gs = [np.asarray(j).T @ np.asarray(r) for j, r in zip(jacobians, residuals, strict=True)]
    h = np.sum(hs, axis=0) + np.diag(p)
    g = np.sum(gs, axis=0) + pg
    deltas = np.array([-np.linalg.pinv(h - hi, rcond=1e-12, hermitian=True) @ (g - gi)
                       for hi, gi in zip(hs, gs, strict=True)])
    n = len(deltas)
    dev = deltas - deltas.mean(axis=0)
    cov = (n - 1) / n * dev.T @ dev
    h_inv = np.linalg.pinv(h, rcond=1e-12, hermitian=True)
    return cov + h_inv @ np.diag(p) @ h_inv, h


def consider_shifts(h: np.ndarray, jacobians: Sequence[np.ndarray],
                    columns: Sequence[np.ndarray]) -> np.ndarray:
    """The estimate's shift (m,) when a fixed parameter moves by its tolerance.

    h : (m, m) information of the fit (:func:`jackknife_cov`'s second value);
    jacobians : per group (K_i, m); columns : per group (K_i,), the change of the
    group's residuals when the fixed parameter moves by one sigma (nuisances
    projected out of both).
    """
    b = np.sum([np.asarray(j).T @ np.asarray(c) for j, c in zip(jacobians, columns, strict=True)],
               axis=0)
    return -np.linalg.pinv(h, rcond=1e-12, hermitian=True) @ b


def ripple_sd(offsets: np.ndarray, dchi2: np.ndarray) -> float:
    """The spread about the fitted value of a mixture over local minima.

    offsets : (k,) each other local minimum's distance from the fitted value (any unit);
    dchi2 : (k,) its cost minus the fitted value's, in chi^2 units (negative: lower).
    The fitted value (offset 0, increment 0) and each other minimum get the weight
    exp(-dchi2 / 2); returns sqrt(sum_j w_j d_j^2 / sum_j w_j), the mixture's second
    moment about the fitted value (not about its mean: the error of the value stated).
    """
    d = np.asarray(offsets, dtype=float).ravel()
    c = np.asarray(dchi2, dtype=float).ravel()
    if d.shape != c.shape:
        raise ParameterError(f"offsets and dchi2 must have one shape, got {d.shape} and {c.shape}")
    ok = np.isfinite(d) & np.isfinite(c)
    d, c = np.concatenate([[0.0], d[ok]]), np.concatenate([[0.0], c[ok]])
    w = np.exp(-(c - c.min()) / 2.0)
    return float(np.sqrt(np.sum(w * d**2) / np.sum(w)))


def correlation_time(residuals: Sequence[np.ndarray]) -> float:
    """The median over groups of the residuals' integrated autocorrelation time in samples,
    1 + 2 sum_k rho_k over the lags before the first negative rho (Geyer's initial
    positive sequence, truncated). White noise gives 1; a pulse of width w about w."""
    taus = []
    for r in residuals:
        r = np.asarray(r, dtype=float).ravel()
        if r.size < 4:
            continue
        r = r - r.mean()
        e = float(r @ r)
        if e <= 0:
            continue
        n = r.size
        nfft = 1 << int(np.ceil(np.log2(2 * n)))
        spec = np.fft.rfft(r, nfft)
        ac = np.fft.irfft(spec * np.conj(spec), nfft)[:n] / e
        neg = np.flatnonzero(ac < 0)
        k = int(neg[0]) if neg.size else n
        taus.append(1.0 + 2.0 * float(np.sum(ac[1:k])))
    if not taus:
        raise ParameterError("a correlation time needs residuals of at least 4 samples")
    return float(np.median(taus))
