"""Forward-backward (Rauch-Tung-Striebel) smoothing of a finished track.

For a recording, every capture's estimate can use the captures after it too.
The tracker's forward pass keeps, per hypothesis, the filtered states and the
transitions between them; each hypothesis' history is smoothed with filterpy's
RTS smoother, and every capture gets the smoothed state of the hypothesis that
was the tracker's best at that capture. (Where the best hypothesis changed, at
a re-acquisition or when the data decided an ambiguity, the pieces are smoothed
separately: one trajectory is not smoothed into another.)
"""

from __future__ import annotations

import dataclasses

import numpy as np
from filterpy.kalman import KalmanFilter

from .hypotheses import Hypothesis
from .tracker import Tracker, TrackUpdate

__all__ = ["smooth", "smooth_history"]


def smooth_history(h: Hypothesis) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Smoothed (state (6,), covariance (6, 6)) of every step of one hypothesis, by seq."""
    steps = h.history
    xs = np.array([s.x for s in steps])
    ps = np.array([s.p for s in steps])
    fs = np.array([s.f for s in steps])
    qs = np.array([s.q for s in steps])
    pt = np.array([s.p if s.p_true is None else s.p_true for s in steps])
    if len(steps) < 2:
        return {s.seq: (s.x, pt[k]) for k, s in enumerate(steps)}
    kf = KalmanFilter(dim_x=6, dim_z=3)
    xs_s, _, gains, _ = kf.rts_smoother(xs, ps, Fs=fs, Qs=qs)
    # the reported covariances (Hypothesis.p_true: the fixes' scaled R) through the same
    # recursion with the smoother's own gains (filterpy's RTS: identical where p_true = p)
    pts = pt.copy()
    for k in range(len(steps) - 2, -1, -1):
        pred = fs[k + 1] @ pt[k] @ fs[k + 1].T + qs[k + 1]
        pts[k] = pt[k] + gains[k] @ (pts[k + 1] - pred) @ gains[k].T
    return {s.seq: (xs_s[k], pts[k]) for k, s in enumerate(steps)}


def smooth(tracker: Tracker) -> list[TrackUpdate]:
    """The tracker's updates so far, with positions, velocities and covariances smoothed."""
    best = dict(tracker.best_history)
    cache: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
    out: list[TrackUpdate] = []
    for u in tracker.updates:
        h = best.get(u.seq)
        if h is None or u.position_m is None:
            out.append(u)
            continue
        if id(h) not in cache:
            cache[id(h)] = smooth_history(h)
        got = cache[id(h)].get(u.seq)
        if got is None:
            out.append(u)
            continue
        x, p = got
        p = np.asarray(p, dtype=float).copy()
        p[:3, :3] += tracker.consider_cov(x[:3], u.range_sd)  # the report's consider term
        out.append(dataclasses.replace(u, position_m=np.asarray(x[:3]).copy(),
                                       velocity_mps=np.asarray(x[3:]).copy(),
                                       covariance=np.asarray(p).copy(),
                                       accuracy_m=float(np.sqrt(np.trace(p[:3, :3])))))
    return out
