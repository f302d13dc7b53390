"""Candidate positions on the line-of-sight sphere (paper section 4.2, step 2).

Spherical coordinates about the transmitter x_T: azimuth theta in [-pi, pi)
from the +x axis in the horizontal plane, elevation phi in [-pi/2, pi/2] from
that plane,

    x = x_T + r (cos phi cos theta, cos phi sin theta, sin phi).

The paper's grid is uniform in theta and phi with spacing 0.017 rad (its
example: d_LoS = 2.89 m, "N_p = 11067 candidate positions ... within the
room"; this grid gives 13,066 for the same sphere: the paper does not say how
it bounded the angles). A spacing in metres is turned into the angular step
that gives that arc length on the sphere. Only positions strictly inside the
room are kept; further exclusions (a height band) are explicit options.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError

__all__ = ["SphereGrid", "sphere_grid", "to_angles"]


@dataclass(frozen=True)
class SphereGrid:
    """Candidates: positions (N, 3), their angles (N,), and the grid shape.

    ``index`` (N, 2) gives each candidate's (i_theta, i_phi) in the full
    ``shape`` grid, for neighbour look-ups and the (theta, phi) image.
    """

    positions: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    index: np.ndarray
    shape: tuple[int, int]
    step_rad: float
    radius_m: float

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def sphere_grid(
    center: ArrayLike,
    radius_m: float,
    room_size: ArrayLike,
    *,
    step_rad: float | None = 0.017,
    step_m: float | None = None,
    min_height_m: float | None = None,
    max_height_m: float | None = None,
) -> SphereGrid:
    """All grid points of the sphere of ``radius_m`` about ``center`` inside the room."""
    if not radius_m > 0:
        raise ParameterError(f"radius_m must be positive, got {radius_m!r}")
    if step_m is not None:
        if not step_m > 0:
            raise ParameterError(f"step_m must be positive, got {step_m!r}")
        step = float(step_m) / float(radius_m)
    elif step_rad is not None and step_rad > 0:
        step = float(step_rad)
    else:
        raise ParameterError(f"the grid step must be positive, got {step_rad!r}")
    step = min(step, 0.5)
    c = np.asarray(center, dtype=float)
    size = np.asarray(room_size, dtype=float)
    theta = -np.pi + step * np.arange(int(np.ceil(2 * np.pi / step)))
    phi = -np.pi / 2 + step * np.arange(int(np.floor(np.pi / step)) + 1)
    # trigonometry on the axes only, then (theta, phi) outer products
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    x = c[0] + radius_m * np.outer(ct, cp)
    y = c[1] + radius_m * np.outer(st, cp)
    z = np.broadcast_to(c[2] + radius_m * sp, x.shape)
    keep = (x > 0) & (x < size[0]) & (y > 0) & (y < size[1]) & (z > 0) & (z < size[2])
    if min_height_m is not None:
        keep &= z >= min_height_m
    if max_height_m is not None:
        keep &= z <= max_height_m
    it, ip = np.nonzero(keep)  # row-major: theta-major order, as before
    pos = np.stack([x[it, ip], y[it, ip], z[it, ip]], axis=1)
    return SphereGrid(positions=pos, theta=theta[it], phi=phi[ip],
                      index=np.stack([it, ip], axis=1), shape=(theta.size, phi.size),
                      step_rad=step, radius_m=float(radius_m))


def to_angles(center: ArrayLike, points: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta, phi, r) of points (..., 3) about center, as in the module docstring."""
    v = np.asarray(points, dtype=float) - np.asarray(center, dtype=float)
    r = np.sqrt(np.sum(v**2, axis=-1))
    theta = np.arctan2(v[..., 1], v[..., 0])
    phi = np.arcsin(np.clip(v[..., 2] / np.where(r > 0, r, 1.0), -1.0, 1.0))
    return theta, phi, r
