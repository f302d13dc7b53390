"""Track hypotheses: one Kalman filter each, with its weight and its history.

A hypothesis is a trajectory the receiver may be on. Each capture, every kept
hypothesis is predicted with the motion model, measured by a local search about
its own prediction (:mod:`workbench.track.measure`), and updated; its log weight
gains the capture's evidence for it:

    log w += -(k_eff / 2) (chi2_h - chi2_min) / dispersion - m_h^2 / 2

the first term the likelihood ratio of the capture's signature at the
hypothesis' fix against the capture's best fit (chi^2 per sample over the
matching window, ``k_eff`` independent samples, quasi-likelihood ``dispersion``
as in the locator's ambiguity test), the second the fix's Mahalanobis distance
from the hypothesis' prediction (dimensionless; the Gaussian's log density
would add -log det(2 pi S), which favours a tight hypothesis over a broad one by
a constant of the units, not of the data). A hypothesis that a measured capture
has no fix for pays a miss, ``log birth_evidence``. A new hypothesis (a birth,
from the full search) starts with the penalty ``log birth_evidence``: a single
capture whose best fit lies elsewhere does not overturn a track that explains
the captures before it, but a real jump, whose every later capture fits the new
place far better, takes over within a capture or two.

The filter arithmetic is filterpy's :class:`~filterpy.kalman.KalmanFilter`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from .motion import H, MotionModel

__all__ = ["Step", "Hypothesis"]


@dataclass
class Step:
    """One capture in a hypothesis' history (what RTS smoothing needs)."""

    seq: int
    x: np.ndarray  # (6,) posterior state
    p: np.ndarray  # (6, 6) posterior covariance
    f: np.ndarray  # (6, 6) transition from the previous step
    q: np.ndarray  # (6, 6) process noise of that transition
    coasted: bool
    z: np.ndarray | None = None  # (3,) the fix this step was updated with (None: coasted)
    nu: np.ndarray | None = None  # (3,) its innovation, z - H x_prior
    s0: np.ndarray | None = None  # (3, 3) H P_true_prior H^T (the prediction's part of S)
    r: np.ndarray | None = None  # (3, 3) the stated measurement covariance the update used
    p_true: np.ndarray | None = None  # (6, 6) the reported covariance (Hypothesis.p_true)


@dataclass
class Hypothesis:
    """A trajectory: a Kalman filter, a log weight, and its history (mutable, owned)."""

    kf: KalmanFilter
    log_w: float
    born_seq: int
    history: list[Step] = field(default_factory=list)
    coasted_run: int = 0  # captures in a row without a measurement
    chi2_recent: list[float] = field(default_factory=list)
    #: False for a birth whose place the reported track could not have reached (a jump);
    #: it is reported only once its fixes fitted best ``wins`` captures in a row
    #: (:class:`~workbench.track.TrackOptions`, ``confirm_captures``).
    confirmed: bool = True
    wins: int = 0
    #: hypotheses split from one track at one capture (:meth:`branch`) share this id: a
    #: sibling whose fit is within the landscape's misfit of the reported track's makes the
    #: report ``ambiguous`` (``TrackOptions.split_m``)
    split_id: int | None = None
    split_seq: int = -1  # the capture of the family's latest split
    #: the squared Mahalanobis distance of the latest fix from the prediction (inf: none)
    last_m2: float = float("inf")
    #: (6, 6) the error covariance of this filter's estimate where its fixes' covariance is
    #: the scaled R (the filter's own gains, Joseph form): what the report says. It equals
    #: ``kf.P`` while every scale is 1. None: ``kf.P``.
    p_true: np.ndarray | None = None

    @classmethod
    def born(cls, position_m: np.ndarray, position_cov: np.ndarray, *, motion: MotionModel,
             seq: int, log_w: float) -> Hypothesis:
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.x = np.concatenate([np.asarray(position_m, float), np.zeros(3)])
        kf.P = motion.initial_covariance(position_cov)
        kf.H = H.copy()
        h = cls(kf=kf, log_w=log_w, born_seq=seq, p_true=kf.P.copy())
        h.history.append(Step(seq, kf.x.copy(), kf.P.copy(), np.eye(6), np.zeros((6, 6)), False,
                              p_true=kf.P.copy()))
        return h

    def branch(self, split_id: int, seq: int) -> Hypothesis:
        """A copy of this hypothesis (its filter, weight and history), both marked as
        siblings of one split."""
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.x, kf.P, kf.H = self.kf.x.copy(), self.kf.P.copy(), H.copy()
        h = Hypothesis(kf=kf, log_w=self.log_w, born_seq=self.born_seq, history=list(self.history),
                       coasted_run=self.coasted_run, chi2_recent=list(self.chi2_recent),
                       confirmed=self.confirmed, wins=self.wins, split_id=split_id,
                       split_seq=seq, p_true=None if self.p_true is None else self.p_true.copy())
        h._pending = getattr(self, "_pending", (np.eye(6), np.zeros((6, 6))))
        self.split_id, self.split_seq = split_id, seq
        return h

    @property
    def position_m(self) -> np.ndarray:
        return np.asarray(self.kf.x[:3], dtype=float)

    @property
    def velocity_mps(self) -> np.ndarray:
        return np.asarray(self.kf.x[3:], dtype=float)

    @property
    def position_cov(self) -> np.ndarray:
        return np.asarray(self.kf.P[:3, :3], dtype=float)

    def predict(self, dt_s: float, motion: MotionModel) -> None:
        f = motion.transition(dt_s)
        q = motion.process_noise(dt_s)
        self.kf.predict(F=f, Q=q)
        if self.p_true is not None:
            self.p_true = f @ self.p_true @ f.T + q
        self._pending = (f, q)

    def innovation(self, z: np.ndarray, r: np.ndarray) -> tuple[float, float]:
        """(Mahalanobis^2, log N(z; Hx, S)) of a fix against the prediction."""
        s = H @ self.kf.P @ H.T + r
        v = np.asarray(z, float) - H @ self.kf.x
        m2 = float(v @ np.linalg.solve(s, v))
        _, logdet = np.linalg.slogdet(2.0 * np.pi * s)
        return m2, -0.5 * (m2 + logdet)

    @property
    def covariance(self) -> np.ndarray:
        """(6, 6) the covariance the tracker reports: ``p_true`` (else ``kf.P``)."""
        return np.asarray(self.kf.P if self.p_true is None else self.p_true, dtype=float)

    def update(self, z: np.ndarray, r: np.ndarray, seq: int,
               r_true: np.ndarray | None = None) -> None:
        """Kalman update with the fix z of stated covariance r; ``r_true`` (default r): the
        covariance the fix's error has (the scaled R), which only ``p_true`` carries."""
        z = np.asarray(z, float)
        nu = z - H @ self.kf.x
        p_prior = self.covariance
        s0 = H @ p_prior @ H.T
        self.kf.update(z, R=r)
        if self.p_true is not None:
            a = np.eye(6) - self.kf.K @ H
            rt = np.asarray(r if r_true is None else r_true, float)
            self.p_true = a @ p_prior @ a.T + self.kf.K @ rt @ self.kf.K.T
        self._record(seq, coasted=False)
        st = self.history[-1]
        st.z, st.nu, st.s0, st.r = z.copy(), nu, s0, np.asarray(r, float).copy()
        self.coasted_run = 0

    def coast(self, seq: int) -> None:
        self._record(seq, coasted=True)
        self.coasted_run += 1

    def _record(self, seq: int, *, coasted: bool) -> None:
        f, q = getattr(self, "_pending", (np.eye(6), np.zeros((6, 6))))
        self.history.append(Step(seq, self.kf.x.copy(), self.kf.P.copy(), f, q, coasted,
                                 p_true=None if self.p_true is None else self.p_true.copy()))
        self._pending = (np.eye(6), np.zeros((6, 6)))
