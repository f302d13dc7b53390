"""A person walking through the world along a path (issue 13 section 4: ``--person-path``).

The person is the shipped mesh (:data:`workbench.scene.PERSON_MESH`, 0.45 x 0.30
x 1.80 m) standing on the floor; where it stands at capture ``seq`` is the
plan path (:func:`~.path.load_path` with ``plan=True``: ``t_s,x,y`` or ``x,y``)
at ``seq / rate_hz`` seconds, as a receiver path is. It is in the world the
captures are synthesised in, never in the locator's scene.

:meth:`PersonWalk.check` validates a walk once, at the boundary, naming the
file and line: the body stays in the room at every waypoint (so along the
whole path: the room is convex), and along every leg the base station and a
fixed receiver stay outside the body's bounding box (the body is moved, not
turned, so the box it sweeps along a leg is exact; the mesh inside it is
smaller, so the check is on the safe side). A path without times puts the
person at one waypoint per capture: only the waypoints are checked. :meth:`PersonWalk.check_captures`
checks given receiver positions capture by capture, against the mesh itself.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..scene import Obstacle, Scene, person_obstacle
from .errors import PathFileError
from .path import AtEnd, ReceiverPath, load_path

__all__ = ["PersonWalk", "CAPTURE_RATE_HZ"]

#: capture rate of ``simulate`` and ``evaluate`` (the device's 10 Hz): capture seq at seq / 10 s
CAPTURE_RATE_HZ = 10.0


def _leg_hits_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(L,) whether the closed 2-D segment a[l] -> b[l] meets the open rectangle (lo, hi)."""
    d = b - a
    t0 = np.zeros(len(a))
    t1 = np.ones(len(a))
    ok = np.ones(len(a), dtype=bool)
    for k in range(2):
        flat = np.abs(d[:, k]) < 1e-15
        ok &= ~flat | ((a[:, k] > lo[k]) & (a[:, k] < hi[k]))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[k] - a[:, k]) / d[:, k]
            tb = (hi[k] - a[:, k]) / d[:, k]
        t_in = np.where(flat, 0.0, np.minimum(ta, tb))
        t_out = np.where(flat, 1.0, np.maximum(ta, tb))
        t0 = np.maximum(t0, t_in)
        t1 = np.minimum(t1, t_out)
    return ok & (t0 < t1)


@dataclass(frozen=True, eq=False)
class PersonWalk:
    """The person mesh walking along ``path`` (plan waypoints, z = 0).

    body : the person standing at (0, 0) (its mesh, loaded once and moved per capture).
    """

    path: ReceiverPath
    body: Obstacle
    @classmethod
    def load(cls, file: str | os.PathLike[str], *, at_end: AtEnd = "loop") -> PersonWalk:
        """Read a plan path file (``t_s,x,y`` or ``x,y``); :class:`PathFileError` if invalid."""
        return cls(path=load_path(file, at_end=at_end, plan=True), body=person_obstacle(0.0, 0.0))

    def position(self, seq: int, rate_hz: float = CAPTURE_RATE_HZ) -> np.ndarray:
        """(2,) where the person stands at capture ``seq``, m."""
        return self.path.position(seq, rate_hz)[:2]

    def obstacle(self, seq: int, rate_hz: float = CAPTURE_RATE_HZ) -> Obstacle:
        """The person at capture ``seq``, as an obstacle of the world."""
        x, y = self.position(seq, rate_hz)
        return self.body.moved((x, y, 0.0))

    def world(self, scene: Scene, seq: int, rate_hz: float = CAPTURE_RATE_HZ) -> Scene:
        """``scene`` with the person where it is at capture ``seq``."""
        return scene.with_obstacles(self.obstacle(seq, rate_hz))

    def check(self, scene: Scene, *, receiver_m: ArrayLike | None = None) -> None:
        """Raise :class:`PathFileError` (file, line) unless the walk fits ``scene`` (see the
        module docstring); ``receiver_m`` : a fixed receiver (3,) to keep out of the body."""
        p = self.path
        if any(o.name == self.body.name for o in scene.obstacles):
            raise PathFileError(p.source, None, f"the scene has an obstacle named "
                                f"{self.body.name!r} already")
        pts = p.points_m[:, :2]
        lo_b, hi_b = np.asarray(self.body.min_m), np.asarray(self.body.max_m)
        size = np.asarray(scene.room.size_m, dtype=float)
        out = np.any((pts + lo_b[:2] < -1e-6) | (pts + hi_b[:2] > size[:2] + 1e-6), axis=1)
        if hi_b[2] > size[2] + 1e-6:
            out[:] = True
        if np.any(out):
            k = int(np.argmax(out))
            raise PathFileError(p.source, p.lines[k],
                                f"the person at {pts[k].tolist()} ({hi_b[0] - lo_b[0]:.2f} x "
                                f"{hi_b[1] - lo_b[1]:.2f} m) does not fit in the room "
                                f"{size.tolist()}")
        # the legs it walks; one waypoint per capture (no times): it stands at each only
        a = pts if len(pts) == 1 or p.times_s is None else pts[:-1]
        b = pts if len(pts) == 1 or p.times_s is None else pts[1:]
        for what, q in (("base station", scene.base_position_m), ("receiver", receiver_m)):
            if q is None:
                continue
            q = np.asarray(q, dtype=float).reshape(3)
            if not lo_b[2] < q[2] < hi_b[2]:
                continue  # above the head
            # the body at offset o holds q's plan point where o lies in (q - hi, q - lo)
            hit = _leg_hits_box(a, b, q[:2] - hi_b[:2], q[:2] - lo_b[:2])
            if np.any(hit):
                k = int(np.argmax(hit))
                raise PathFileError(p.source, p.lines[k],
                                    f"walking from {a[k].tolist()} to {b[k].tolist()} the "
                                    f"person's body (its bounding box) would hold the {what} "
                                    f"{q.round(3).tolist()}")

    def check_captures(self, receivers_m: ArrayLike, rate_hz: float = CAPTURE_RATE_HZ) -> None:
        """Raise :class:`PathFileError` if the person's mesh holds receiver ``receivers_m[seq]``
        ((N, 3)) at capture ``seq`` (exact, capture by capture)."""
        x = np.atleast_2d(np.asarray(receivers_m, dtype=float))
        offs = np.array([self.path.position(seq, rate_hz) for seq in range(len(x))])
        inside = np.asarray(self.body.contains(x - offs))  # the body at the origin, moved back
        if np.any(inside):
            seq = int(np.argmax(inside))
            raise PathFileError(self.path.source, None,
                                f"at capture {seq} (t = {seq / rate_hz:g} s) the person at "
                                f"{offs[seq, :2].round(3).tolist()} holds the receiver "
                                f"{x[seq].round(3).tolist()}")
