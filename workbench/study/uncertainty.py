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
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ParameterError

__all__ = ["project_out", "jackknife_cov", "consider_shifts"]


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
