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

    accel_std_mps2 : standard deviation of the acceleration per axis, m/s^2.
    max_speed_mps : speeds above this are implausible for a hand-held device;
        the initial velocity uncertainty is set from it.
    """

    accel_std_mps2: float = 2.0
    max_speed_mps: float = 2.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.accel_std_mps2) and self.accel_std_mps2 > 0):
            raise ParameterError(f"accel_std_mps2 must be positive, got {self.accel_std_mps2}")
        if not (np.isfinite(self.max_speed_mps) and self.max_speed_mps > 0):
            raise ParameterError(f"max_speed_mps must be positive, got {self.max_speed_mps}")

    def transition(self, dt_s: float) -> np.ndarray:
        """F (6, 6): the state after dt_s seconds of constant velocity."""
        f = np.eye(6)
        f[:3, 3:] = dt_s * np.eye(3)
        return f

    def process_noise(self, dt_s: float) -> np.ndarray:
        """Q (6, 6) of white acceleration over dt_s, ordered (positions, velocities)."""
        q = Q_discrete_white_noise(dim=2, dt=dt_s, var=self.accel_std_mps2**2, block_size=3,
                                   order_by_dim=False)
        return np.asarray(q, dtype=float)

    def initial_covariance(self, position_cov: np.ndarray) -> np.ndarray:
        """P0 (6, 6) of a new track: the measurement's position covariance, and a velocity
        anywhere up to ``max_speed_mps`` (one standard deviation of half of it)."""
        p = np.zeros((6, 6))
        p[:3, :3] = position_cov
        p[3:, 3:] = (0.5 * self.max_speed_mps) ** 2 * np.eye(3)
        return p
