"""The motion model of a hand-held receiver: constant velocity, white acceleration.

State ``x = (px, py, pz, vx, vy, vz)`` in metres and metres per second. Between
two captures ``dt`` seconds apart the position moves by ``v dt`` and the velocity
takes a random step from a white acceleration of standard deviation
``accel_std_mps2`` per axis (the discrete white-noise acceleration model, as
filterpy's ``Q_discrete_white_noise`` builds it). A walking person turns, starts
and stops with accelerations of about 1-3 m/s^2, and the hand that holds the
device bobs on top of that; 2 m/s^2 is the default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise

from ..errors import ParameterError

__all__ = ["MotionModel", "H"]

#: Measurement matrix: the locator measures the position.
H = np.hstack([np.eye(3), np.zeros((3, 3))])


@dataclass(frozen=True)
class MotionModel:
    """Constant velocity with white acceleration noise.

    accel_std_mps2 : standard deviation of the horizontal acceleration per axis, m/s^2.
    vertical_accel_std_mps2 : the same, vertically. A hand-held device bobs with
        the walker's step (a few centimetres at about 1 Hz: about 1 m/s^2) but does
        not climb or sink at walking speed; None: as horizontally.
    max_speed_mps : speeds above this are implausible for a hand-held device;
        the initial horizontal velocity uncertainty is set from it (one standard
        deviation of half of it).
    max_vertical_speed_mps : the same vertically (None: as horizontally).
    """

    accel_std_mps2: float = 2.0
    max_speed_mps: float = 2.5
    vertical_accel_std_mps2: float | None = None
    max_vertical_speed_mps: float | None = None

    def __post_init__(self) -> None:
        for name in ("accel_std_mps2", "max_speed_mps", "vertical_accel_std_mps2",
                     "max_vertical_speed_mps"):
            v = getattr(self, name)
            if name.startswith(("vertical", "max_vertical")) and v is None:
                continue
            if not (v is not None and np.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be positive, got {v}")

    def _per_axis(self, horizontal: float, vertical: float | None) -> np.ndarray:
        return np.array([horizontal, horizontal, horizontal if vertical is None else vertical])

    def transition(self, dt_s: float) -> np.ndarray:
        """F (6, 6): the state after dt_s seconds of constant velocity."""
        f = np.eye(6)
        f[:3, 3:] = dt_s * np.eye(3)
        return f

    def process_noise(self, dt_s: float) -> np.ndarray:
        """Q (6, 6) of white acceleration over dt_s, ordered (positions, velocities): per
        axis filterpy's ``Q_discrete_white_noise`` (order 2) with that axis' variance."""
        var = self._per_axis(self.accel_std_mps2, self.vertical_accel_std_mps2) ** 2
        q1 = np.asarray(Q_discrete_white_noise(dim=2, dt=dt_s, var=1.0), dtype=float)
        q = np.zeros((6, 6))
        for i in range(3):
            q[i, i], q[i, 3 + i] = var[i] * q1[0, 0], var[i] * q1[0, 1]
            q[3 + i, i], q[3 + i, 3 + i] = var[i] * q1[1, 0], var[i] * q1[1, 1]
        return q

    def initial_covariance(self, position_cov: np.ndarray) -> np.ndarray:
        """P0 (6, 6) of a new track: the measurement's position covariance, and a velocity
        anywhere up to the maximum speeds (one standard deviation of half of them)."""
        p = np.zeros((6, 6))
        p[:3, :3] = position_cov
        sd = 0.5 * self._per_axis(self.max_speed_mps, self.max_vertical_speed_mps)
        p[3:, 3:] = np.diag(sd**2)
        return p
