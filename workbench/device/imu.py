"""An emulated IMU: the orientation a device reports, with noise and a bias.

The paper's third way to know the receiver axis (section 4.4) is an inertial
or gravity sensor in the device. :class:`ImuModel` turns the true receiver
axis of a capture into the :class:`~workbench.capture.ImuOrientation` such a
device would send (``docs/capture-format.md``, version 2):

* a **bias**: a fixed tilt of ``bias_deg`` in one direction, drawn once from
  the seed (a miscalibrated or wrongly mounted sensor);
* **noise**: a fresh tilt per capture whose two tangent components are
  Gaussian with ``noise_deg`` each;
* a stated **accuracy**, ``accuracy_deg``: what the device claims (by default
  the noise's 1-sigma tilt, at least 1 degree). A biased IMU claims the same
  accuracy as a good one; that is the point of the bias option.

Draws come from their own generator (seeded from ``seed``), so switching the
IMU on does not change a capture's noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..capture import ImuOrientation
from ..physics.orientation import quaternion_from_axis, tangent_basis, tilt, unit
from .errors import EmulatorError

__all__ = ["ImuModel"]

_IMU_STREAM = 0x1D0


@dataclass
class ImuModel:
    """Emulated orientation readings; see the module docstring.

    noise_deg : per-capture tilt noise, degrees per tangent component (>= 0).
    bias_deg : fixed tilt of every reading, degrees (0 ... 180).
    accuracy_deg : the accuracy the device states; None: ``max(noise_deg, 1)``.
    seed : seed of the bias direction and the noise (None: fresh entropy).
    """

    noise_deg: float = 1.0
    bias_deg: float = 0.0
    accuracy_deg: float | None = None
    seed: int | None = None
    _rng: np.random.Generator = field(init=False, repr=False)
    _bias_azimuth: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name, lo, hi in (("noise_deg", 0.0, 90.0), ("bias_deg", 0.0, 180.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                raise EmulatorError(f"imu {name} must be a number in [{lo}, {hi}], got {v!r}")
        if self.accuracy_deg is None:
            self.accuracy_deg = max(float(self.noise_deg), 1.0)
        a = self.accuracy_deg
        if isinstance(a, bool) or not isinstance(a, int | float) or not 0.0 <= a <= 180.0:
            raise EmulatorError(f"imu accuracy_deg must be a number in [0, 180], got {a!r}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                                      or self.seed < 0):
            raise EmulatorError(f"imu seed must be a non-negative int or None, got {self.seed!r}")
        self._rng = np.random.default_rng(None if self.seed is None else [self.seed, _IMU_STREAM])
        self._bias_azimuth = float(self._rng.uniform(0.0, 2 * math.pi))

    def reported_axis(self, true_axis: ArrayLike) -> np.ndarray:
        """The axis the IMU reports for ``true_axis`` (bias, then noise; one noise draw)."""
        v = unit(true_axis)
        if self.bias_deg:
            v = tilt(v, self.bias_deg, self._bias_azimuth)
        d = self._rng.normal(scale=math.radians(self.noise_deg), size=2)
        if self.noise_deg:
            e1, e2 = tangent_basis(v)
            v = unit(v + math.tan(float(np.hypot(*d))) * (d[0] * e1 + d[1] * e2)
                     / max(float(np.hypot(*d)), 1e-300))
        return v

    def reading(self, true_axis: ArrayLike) -> ImuOrientation:
        """The :class:`ImuOrientation` the device sends with a capture at ``true_axis``."""
        q32 = np.asarray(quaternion_from_axis(self.reported_axis(true_axis)), dtype=np.float32)
        q = (float(q32[0]), float(q32[1]), float(q32[2]), float(q32[3]))  # as on the wire
        acc = round(float(self.accuracy_deg or 0.0), 2)
        return ImuOrientation(quaternion=q, accuracy_deg=acc)
