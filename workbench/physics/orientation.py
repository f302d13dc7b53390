"""Receiver orientation: unit axes, cones of axes and IMU quaternions.

The receiver's pointing direction v_R (paper section 4.2, and 4.4: "the mobile
device orientation v_R has to be known") is a unit vector in room
coordinates. A hand-held device's axis lies somewhere in a *cone* about a
nominal axis (the scene's ``[receiver] axis`` and ``axis_spread_deg``); a
device with an IMU reports a quaternion, the rotation from its own coordinates
into the room's, with the transducer along its +z axis
(``docs/capture-format.md``, version 2).

Conventions: quaternions are ``(w, x, y, z)``; angles in degrees at the
interfaces. Functions take and return plain arrays; ``axes`` arguments may be
``(3,)`` or ``(..., 3)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError

__all__ = [
    "DEVICE_AXIS",
    "unit",
    "angle_deg",
    "axis_from_quaternion",
    "quaternion_from_axis",
    "tangent_basis",
    "tilt",
    "random_axis_in_cone",
]

#: The transducer's axis in the device's own coordinates.
DEVICE_AXIS = (0.0, 0.0, 1.0)


def unit(v: ArrayLike) -> np.ndarray:
    """``v [shape=(..., 3)]`` scaled to unit length; ParameterError for a zero vector."""
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] != (3,) or not np.all(np.isfinite(a)):
        raise ParameterError(f"expected finite 3-vectors, got {a.tolist()}")
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ParameterError("an axis must not be the zero vector")
    return a / n


def angle_deg(a: ArrayLike, b: ArrayLike) -> np.ndarray | float:
    """Angle between axes ``a`` and ``b`` in degrees (broadcast over ``...``).

    Computed as atan2(|a x b|, a . b), accurate for small angles too.
    """
    ua, ub = unit(a), unit(b)
    cr = np.linalg.norm(np.cross(ua, ub), axis=-1)
    dot = np.sum(ua * ub, axis=-1)
    out = np.degrees(np.arctan2(cr, dot))
    return float(out) if np.ndim(out) == 0 else out


def axis_from_quaternion(q: ArrayLike) -> np.ndarray:
    """The receiver axis of a device whose orientation is ``q = (w, x, y, z)``.

    The rotation of :data:`DEVICE_AXIS` (+z): ``(2(xz + wy), 2(yz - wx),
    1 - 2(x^2 + y^2))`` for a unit quaternion; ``q`` is normalised first.
    """
    qa = np.asarray(q, dtype=float)
    if qa.shape != (4,) or not np.all(np.isfinite(qa)) or np.linalg.norm(qa) < 1e-12:
        raise ParameterError(f"a quaternion is 4 finite numbers, not all zero; got {qa.tolist()}")
    w, x, y, z = qa / np.linalg.norm(qa)
    return unit(np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)]))


def quaternion_from_axis(v: ArrayLike) -> tuple[float, float, float, float]:
    """The shortest rotation taking :data:`DEVICE_AXIS` to the axis ``v``, as (w, x, y, z).

    For ``v = -z`` (no unique shortest rotation) the half turn about x.
    """
    u = unit(v)
    z = np.array(DEVICE_AXIS)
    c = float(np.dot(z, u))
    if c < -1.0 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    axis = np.cross(z, u)
    w = math.sqrt((1.0 + c) / 2.0)
    s = axis / (2.0 * w)
    return (w, float(s[0]), float(s[1]), float(s[2]))


def tangent_basis(axis: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(e1, e2)`` that complete ``axis [shape=(3,)]`` to a right-handed basis."""
    a = np.asarray(axis, dtype=float)
    a = a / math.sqrt(float(a @ a))
    # e1 = a x helper, normalised, written out (a hot path of the axis searches)
    if abs(a[0]) < 0.9:  # helper (1, 0, 0)
        e1 = np.array([0.0, a[2], -a[1]])
    else:  # helper (0, 1, 0)
        e1 = np.array([-a[2], 0.0, a[0]])
    e1 /= math.sqrt(float(e1 @ e1))
    e2 = np.cross(a, e1)
    return e1, e2


def tilt(axis: ArrayLike, tilt_deg: ArrayLike, azimuth_rad: ArrayLike) -> np.ndarray:
    """``axis [shape=(3,)]`` tilted by ``tilt_deg`` towards azimuth ``azimuth_rad``.

    The azimuth is measured in the plane of :func:`tangent_basis` from ``e1``
    towards ``e2``. Broadcasts over the angles: returns ``(..., 3)``.
    """
    a = unit(axis)
    e1, e2 = tangent_basis(a)
    t = np.radians(np.asarray(tilt_deg, dtype=float))[..., None]
    p = np.asarray(azimuth_rad, dtype=float)[..., None]
    return np.cos(t) * a + np.sin(t) * (np.cos(p) * e1 + np.sin(p) * e2)


def random_axis_in_cone(axis: ArrayLike, spread_deg: float, rng: np.random.Generator,
                        size: int | None = None) -> np.ndarray:
    """Axes drawn uniformly over the spherical cap within ``spread_deg`` of ``axis``.

    Uniform in solid angle: cos(tilt) uniform in [cos(spread), 1] and the
    azimuth uniform in [0, 2 pi). ``spread_deg`` in [0, 180] (180: the whole
    sphere). Returns ``(3,)`` (``size=None``) or ``(size, 3)``. Two draws
    from ``rng`` per axis, also for a spread of 0.
    """
    if not (isinstance(spread_deg, int | float) and math.isfinite(spread_deg)
            and 0.0 <= spread_deg <= 180.0):
        raise ParameterError(f"spread_deg must be in [0, 180], got {spread_deg!r}")
    n = 1 if size is None else size
    u = rng.uniform(size=(n, 2))
    cos_max = math.cos(math.radians(spread_deg))
    cos_t = 1.0 - u[:, 0] * (1.0 - cos_max)
    t_deg = np.degrees(np.arccos(np.clip(cos_t, -1.0, 1.0)))
    out = tilt(axis, t_deg, 2 * np.pi * u[:, 1])
    return out[0] if size is None else out
