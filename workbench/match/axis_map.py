"""The match value over receiver axes at one position: the "match over orientation" map.

The receiver's beampattern (paper eq. 1) weighs every ray of eq. 2 by its
angle of arrival, so at a fixed position the match value (eq. 4, or the WLS
metric) is a function of the receiver axis v_R (section 4.4). This module
evaluates that function on a grid of axes, for a picture of how well a capture
pins the axis down (the viewer's "match over orientation" map) or for a
researcher's own analysis:

* :func:`axis_frame`, :func:`axes_from_angles`, :func:`angles_of_axes`:
  azimuth / elevation of an axis about a centre axis ``c``. The frame is
  ``(c, e_az, e_el)`` with ``e_el`` the room's up (+z) made perpendicular to
  ``c`` (for a vertical ``c``: +y) and ``e_az = e_el x c``; an axis at
  azimuth ``az`` and elevation ``el`` is ``cos(el) (cos(az) c + sin(az) e_az)
  + sin(el) e_el``. For a horizontal ``c`` these are the ordinary azimuth
  (counter-clockwise seen from above, like the match map's theta) and
  elevation, relative to ``c``.
* :func:`match_over_axes`: the match values of one position at many axes, in
  one vectorised call of the locator's scorer (the one :meth:`Locator.score
  <workbench.match.Locator.score>` uses: full rate, the result's window and
  sound speed); equal to calling ``Locator.score`` once per axis.
* :func:`orientation_map`: an :class:`AxisMap`, those values on an
  (elevation, azimuth) grid about the scene's axis at the estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from ..physics.orientation import angle_deg, unit
from .locate import LocateResult, Locator
from .score import METRICS, scores

__all__ = ["AxisMap", "axis_frame", "axes_from_angles", "angles_of_axes", "match_over_axes",
           "orientation_map"]

#: Axes scored per call of the scorer (memory of the rays: about 1 MB per 100 axes).
CHUNK = 2048

#: Largest grid :func:`orientation_map` evaluates (a full-rate score costs ~0.1-1 ms).
MAX_AXES = 20_000


def axis_frame(centre: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame ``(c, e_az, e_el)`` of azimuth and elevation about ``centre`` (3,).

    ``c`` is ``centre`` normalised, ``e_el`` the room's +z made perpendicular
    to it (+y when ``c`` is within 0.1 degrees of vertical) and ``e_az = e_el x
    c``: ``(e_az, e_el, c)`` is a right-handed orthonormal frame.
    """
    c = unit(centre).reshape(3)
    up = np.array([0.0, 0.0, 1.0])
    if abs(float(c @ up)) > math.cos(math.radians(0.1)):
        up = np.array([0.0, 1.0, 0.0])
    e_el = up - (up @ c) * c
    e_el /= np.linalg.norm(e_el)
    e_az = np.cross(e_el, c)
    return c, e_az, e_el


def axes_from_angles(centre: ArrayLike, azimuth_deg: ArrayLike, elevation_deg: ArrayLike
                     ) -> np.ndarray:
    """Unit axes ``(..., 3)`` at azimuth and elevation (degrees, broadcast) about ``centre``."""
    c, e_az, e_el = axis_frame(centre)
    az = np.radians(np.asarray(azimuth_deg, dtype=float))[..., None]
    el = np.radians(np.asarray(elevation_deg, dtype=float))[..., None]
    return np.cos(el) * (np.cos(az) * c + np.sin(az) * e_az) + np.sin(el) * e_el


def angles_of_axes(centre: ArrayLike, axes: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth, elevation) in degrees of ``axes (..., 3)`` about ``centre``; the inverse of
    :func:`axes_from_angles` (azimuth in (-180, 180], elevation in [-90, 90])."""
    c, e_az, e_el = axis_frame(centre)
    v = unit(axes)
    az = np.degrees(np.arctan2(v @ e_az, v @ c))
    el = np.degrees(np.arcsin(np.clip(v @ e_el, -1.0, 1.0)))
    return az, el


def match_over_axes(locator: Locator, result: LocateResult, position_m: ArrayLike,
                    axes: ArrayLike) -> np.ndarray:
    """Match values ``(A,)`` of the pose (``position_m``, each of ``axes (A, 3)``).

    The same values as ``locator.score(result, position_m, receiver_axis=v)``
    for each axis v (full rate, the result's window, metric and sound speed),
    in vectorised calls. ``result`` must have a match context (a status with a
    signature window: ``ok``, ``ambiguous``, ``los_blocked``); ParameterError
    otherwise.
    """
    if result.context is None:
        raise ParameterError(f"a result with status {result.status!r} has no match context")
    v = unit(np.asarray(axes, dtype=float).reshape(-1, 3))
    x = np.asarray(position_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(x)):
        raise ParameterError(f"position_m must be finite, got {x.tolist()}")
    speed = float(result.speed_m_s or locator.model.speed_m_s)
    metric = METRICS[result.metric]
    out = np.empty(len(v))
    for i in range(0, len(v), CHUNK):
        a = np.ascontiguousarray(v[i:i + CHUNK])
        n = len(a)
        # one chunk per call: the axes (n, 3) go with the positions (n, 3)
        out[i:i + n] = scores(locator.model, np.repeat(x[None, :], n, axis=0),
                              np.full(n, speed), result.context, locator.table, metric,
                              axis=a, chunk=n)
    return out


@dataclass(frozen=True)
class AxisMap:
    """Match values over receiver axes at one position.

    centre : (3,) the axis the angles are measured about (the scene's).
    azimuth_deg : (W,) and elevation_deg : (H,), the grid's angles, ascending.
    values : (H, W) match values (higher is better) of the axis at
        (elevation_deg[i], azimuth_deg[j]).
    position_m : (3,) where.
    step_deg : the azimuth's spacing (the elevation's is the same up to a
        half-width of 90 degrees).
    """

    centre: np.ndarray
    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    values: np.ndarray
    position_m: np.ndarray
    step_deg: float

    def axes(self) -> np.ndarray:
        """(H, W, 3) the grid's axes."""
        az, el = np.meshgrid(self.azimuth_deg, self.elevation_deg)
        return axes_from_angles(self.centre, az, el)

    def best_axis(self) -> np.ndarray:
        """(3,) the grid's axis with the highest value."""
        i, j = np.unravel_index(int(np.nanargmax(self.values)), self.values.shape)
        return axes_from_angles(self.centre, self.azimuth_deg[j], self.elevation_deg[i])


def default_half_width_deg(locator: Locator, result: LocateResult,
                           centre: np.ndarray) -> float:
    """Half-width of :func:`orientation_map`'s grid, degrees: the prior's cone, and the
    estimate's axis with three times its uncertainty, at least 10 degrees."""
    hw = max(10.0, float(locator.axis_prior.reach_deg))
    if result.axis is not None:
        off = float(angle_deg(centre, result.axis))
        hw = max(hw, off + 3.0 * float(result.axis_error_deg or 0.0) + 2.0)
    return min(hw, 180.0)


def orientation_map(locator: Locator, result: LocateResult, *,
                    position_m: ArrayLike | None = None, centre: ArrayLike | None = None,
                    half_width_deg: float | None = None, n: int = 41) -> AxisMap:
    """The match value over axis directions at one position, on an azimuth/elevation grid.

    position_m : where (default: the result's estimate). centre : the axis
    the angles are measured about (default: the locator's receiver axis, the
    scene's). half_width_deg : the grid spans azimuth and elevation
    +-``half_width_deg`` about ``centre`` (elevation at most +-90, azimuth
    at most +-180; default :func:`default_half_width_deg`). n : grid points
    along each angle (odd, so that the centre is on the grid; the azimuth gets
    twice as many for a half-width above 90 degrees). Raises ParameterError
    without a position or a match context, or for a bad size.
    """
    if position_m is None:
        if result.position_m is None:
            raise ParameterError(f"a result with status {result.status!r} has no position")
        position_m = result.position_m
    c = unit(locator.receiver_axis if centre is None else centre).reshape(3)
    hw = default_half_width_deg(locator, result, c) if half_width_deg is None else half_width_deg
    if not (math.isfinite(hw) and 0.0 < hw <= 180.0):
        raise ParameterError(f"half_width_deg must be in (0, 180], got {hw}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 3:
        raise ParameterError(f"n must be an int >= 3, got {n!r}")
    n += 1 - n % 2
    el_hw = min(hw, 90.0)
    n_az = 2 * n - 1 if hw > 90.0 else n
    if n * n_az > MAX_AXES:
        raise ParameterError(f"a grid of {n} x {n_az} axes is more than {MAX_AXES}")
    el = np.linspace(-el_hw, el_hw, n)
    az = np.linspace(-hw, hw, n_az)
    grid_az, grid_el = np.meshgrid(az, el)
    axes = axes_from_angles(c, grid_az, grid_el).reshape(-1, 3)
    values = match_over_axes(locator, result, position_m, axes).reshape(n, n_az)
    return AxisMap(centre=c, azimuth_deg=az, elevation_deg=el, values=values,
                   position_m=np.asarray(position_m, dtype=float).reshape(3),
                   step_deg=float(az[1] - az[0]))
