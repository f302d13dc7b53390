"""Obstacles in the ray model: occlusion of every path and first-order face reflections.

The paper's model (section 3.3) is an empty box; a furnished room adds two
things (issue 13), both inside :class:`~workbench.physics.rays.RayModel` so
every consumer (synthesis, ``workbench rays``, the locator's expected
signatures) sees them:

- **Occlusion.** Every path of the image-source model (eq. 2: the LoS and each
  image, unfolded through its wall reflection points) that crosses an obstacle
  is removed. See :mod:`workbench.physics._obstacle_kernels` for the unfolded
  test.
- **Obstacle reflections.** Every planar face of an obstacle (a box's six
  faces; a mesh's faces merged into planes with trimesh's ``facets``) that faces
  the base station adds one specular, first-order reflection of the direct
  sound: the base station mirrored in the face's plane is one more image
  source, with the same amplitude model as a wall (eq. 3 with Gamma the
  obstacle's reflection factor: Gamma D_T D_R / d 10^(-alpha d / 20), the
  transmitter axis mirrored in the plane). It is valid only where the receiver
  is in front of the plane, the reflection point lies on the face, and neither
  leg (base station -> point -> receiver) crosses an obstacle.

Not modelled: wall-obstacle combinations (a wall reflection of an obstacle
reflection and vice versa), diffraction round edges, transmission through
obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene import Obstacle, Scene

__all__ = ["ObstacleTables", "ImageCopies", "obstacle_tables", "image_copies"]


@dataclass(frozen=True)
class ObstacleTables:
    """The receiver-independent arrays of a scene's obstacles (room coordinates, float64).

    names : obstacle names. lo, hi : (O, 3) bounds. tri_ptr : (O + 1,) the
    triangles ``tri[tri_ptr[o]:tri_ptr[o + 1]]`` ((T, 9): three corners) of
    mesh obstacle o (none for a box: its bounds are exact).

    Reflectors (faces whose plane has the base station in front), R of them:
    obstacle : (R,) index into names. normal : (R, 3) outward unit normal.
    offset : (R,) ``normal . q`` on the plane. face_ptr, face_tri : the face's
    triangles. image : (R, 3) the base station mirrored in the plane. axis :
    (R, 3) the mirrored transmitter axis. gamma : (R,) reflection factor.
    """

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    tri_ptr: np.ndarray
    tri: np.ndarray
    obstacle: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    face_ptr: np.ndarray
    face_tri: np.ndarray
    image: np.ndarray
    axis: np.ndarray
    gamma: np.ndarray

    def __len__(self) -> int:
        return len(self.names)


@dataclass(frozen=True)
class ImageCopies:
    """Per wall image, the mirrored obstacle boxes its unfolded rays can cross (see the kernel)."""

    ptr: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    obstacle: np.ndarray
    sign: np.ndarray
    offset: np.ndarray
    lo32: np.ndarray  # float32 copies of lo, hi for the batch kernel
    hi32: np.ndarray
    is_mesh: np.ndarray  # (C,) bool

    def __len__(self) -> int:
        return int(self.obstacle.size)


def _planes(ob: Obstacle) -> list[tuple[np.ndarray, np.ndarray]]:
    """(normal (3,), triangles (k, 3, 3)) of each planar face of an obstacle."""
    tri = ob.triangles()
    if ob.kind == "box":
        normals = np.repeat(np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1],
                                      [0, 0, 1]], dtype=float), 2, axis=0)
        return [(normals[2 * f], tri[2 * f:2 * f + 2]) for f in range(6)]
    if ob.planes is None:
        raise ValueError(f"mesh obstacle {ob.name!r} has no planes (make it with mesh_obstacle)")
    return [(n, tri[idx]) for n, idx in ob.planes]


def obstacle_tables(scene: Scene) -> ObstacleTables:
    """Occluders and reflectors of the scene's obstacles."""
    obs = scene.obstacles
    s = np.asarray(scene.base_position_m, dtype=float)
    a = np.asarray(scene.base_axis, dtype=float)
    lo = np.array([o.min_m for o in obs], dtype=float).reshape(-1, 3)
    hi = np.array([o.max_m for o in obs], dtype=float).reshape(-1, 3)
    tris = [o.triangles().reshape(-1, 9) if o.kind == "mesh" else np.empty((0, 9)) for o in obs]
    tri_ptr = np.concatenate([[0], np.cumsum([t.shape[0] for t in tris])]).astype(np.int64)
    r_obs, r_n, r_off, r_tri = [], [], [], []
    for i, o in enumerate(obs):
        for n, ft in _planes(o):
            n = n / np.linalg.norm(n)
            off = float(np.mean(ft.reshape(-1, 3) @ n))
            if float(s @ n) - off <= 1e-9:
                continue  # the base station is behind (or in) this plane: no reflection
            r_obs.append(i)
            r_n.append(n)
            r_off.append(off)
            r_tri.append(ft.reshape(-1, 9))
    normal = np.array(r_n, dtype=float).reshape(-1, 3)
    offset = np.array(r_off, dtype=float)
    h = normal @ s - offset
    image = s[None, :] - 2.0 * h[:, None] * normal
    axis = a[None, :] - 2.0 * (normal @ a)[:, None] * normal
    gamma = np.array([obs[i].reflection for i in r_obs], dtype=float)
    face_ptr = np.concatenate([[0], np.cumsum([t.shape[0] for t in r_tri])]).astype(np.int64)
    return ObstacleTables(
        names=tuple(o.name for o in obs), lo=lo, hi=hi, tri_ptr=tri_ptr,
        tri=np.ascontiguousarray(np.vstack(tris) if tris else np.empty((0, 9))),
        obstacle=np.array(r_obs, dtype=np.int64), normal=normal, offset=offset,
        face_ptr=face_ptr,
        face_tri=np.ascontiguousarray(np.vstack(r_tri) if r_tri else np.empty((0, 9))),
        image=image, axis=axis, gamma=gamma)


def image_copies(images_m: np.ndarray, size_m: np.ndarray, tables: ObstacleTables,
                 region: tuple[np.ndarray, np.ndarray]) -> ImageCopies:
    """The obstacle copies each wall image's rays into ``region`` can cross."""
    from ._obstacle_kernels import image_copies as kernel

    ptr, lo, hi, ob, sign, off = kernel(
        np.ascontiguousarray(images_m, dtype=float), np.asarray(size_m, dtype=float),
        tables.lo, tables.hi, np.asarray(region[0], dtype=float),
        np.asarray(region[1], dtype=float), 1e-7)
    is_mesh = tables.tri_ptr[ob + 1] > tables.tri_ptr[ob]
    return ImageCopies(ptr=ptr, lo=lo, hi=hi, obstacle=ob, sign=sign, offset=off,
                       lo32=np.ascontiguousarray(lo, dtype=np.float32),
                       hi32=np.ascontiguousarray(hi, dtype=np.float32), is_mesh=is_mesh)
