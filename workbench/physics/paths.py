"""Every path at one receiver, clear or blocked, for drawing (issue 13, viewer).

:func:`~workbench.physics.rays.arrivals` lists the clear paths only: a path
that crosses an obstacle has no amplitude, so the synthesiser, ``workbench
rays`` and the locator never see it. A viewer wants to *show* what an obstacle
takes away, so :func:`ray_paths` lists the blocked ones too, with a flag:

- every wall image within ``max_distance`` (the LoS and eq. 2's images), with
  ``blocked`` where its unfolded path crosses an obstacle (the same compiled
  occlusion test the model uses, :func:`~._obstacle_kernels.occlude_images`);
- every obstacle reflection that is *geometrically* a reflection (the receiver
  in front of the face's plane, the reflection point on the face), with
  ``blocked`` where one of its two legs crosses an obstacle. The geometric test
  is :func:`~._obstacle_kernels.validate_reflectors` run against no occluders;
  the blocked ones are those it keeps there and drops against the scene's.

The clear entries are exactly :func:`arrivals`' (same sources, distances and
amplitudes, same order); a blocked entry's amplitude is the one it would have
were the obstacle not there (eqs. 1-3). All of it one receiver, vectorised over
the sources (no Python loop over rays).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..scene import Scene
from .images import reflection_paths
from .rays import RayModel, direct_rays

__all__ = ["RayPaths", "ray_paths", "path_polylines"]


@dataclass(frozen=True)
class RayPaths:
    """The paths at one receiver, sorted by length, with a blocked flag.

    distance_m, amplitude (unblocked, eq. 3), order : (N,). image_m : (N, 3)
    the source (wall image or the base station mirrored in an obstacle face).
    wall_counts : (N, 6). obstacle : (N,) index into ``obstacle_names`` for an
    obstacle reflection, -1 for the LoS and wall images. reflection_m : (N, 3)
    the point on the obstacle face (NaN otherwise). blocked : (N,) bool.
    receiver_m, base_m : (3,). room_m : (3,) the room size.
    """

    distance_m: np.ndarray
    amplitude: np.ndarray
    order: np.ndarray
    image_m: np.ndarray
    wall_counts: np.ndarray
    obstacle: np.ndarray
    reflection_m: np.ndarray
    blocked: np.ndarray
    receiver_m: np.ndarray
    base_m: np.ndarray
    room_m: np.ndarray
    obstacle_names: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.distance_m.shape[0])


def ray_paths(scene: Scene, receiver: ArrayLike, *, receiver_axis: ArrayLike | None = None,
              max_distance: float = 15.0, model: RayModel | None = None) -> RayPaths:
    """Every path at ``receiver [shape=(3,)]``, clear and blocked, sorted by length (float64).

    ``model`` : the scene's :class:`RayModel` (built here if not given; it must
    be the model of ``scene``: its obstacles are the occluders).
    """
    m = model or RayModel.build(scene, max_distance=max_distance)
    x, img, d, _, _, amp = direct_rays(m, receiver, receiver_axis)
    n_img = m.n_images
    n_src = d.size
    listed = d <= m.max_distance
    blocked = np.zeros(n_src, dtype=bool)
    t = m.obstacles
    if t is not None and m.copies is not None:
        from ._obstacle_kernels import occlude_images, validate_reflectors

        src = np.ascontiguousarray(img.T)
        xs = x[None, :]
        clear = np.ones((1, n_src))
        cp = m.copies
        occlude_images(xs, src, cp.ptr, cp.lo, cp.hi, cp.obstacle, cp.sign, cp.offset,
                       t.tri_ptr, t.tri, clear)
        blocked[:n_img] = clear[0, :n_img] == 0
        if t.offset.size:
            base = np.asarray(m.source_base_m, dtype=float)
            geom = np.ones((1, n_src))  # against no occluders: the geometry alone
            validate_reflectors(xs, base, src, n_img, t.normal, t.offset, t.face_ptr,
                                t.face_tri, np.empty((0, 3)), np.empty((0, 3)),
                                np.zeros(1, dtype=np.int64), np.empty((0, 9)), geom)
            validate_reflectors(xs, base, src, n_img, t.normal, t.offset, t.face_ptr,
                                t.face_tri, t.lo, t.hi, t.tri_ptr, t.tri, clear)
            is_face = geom[0, n_img:] != 0
            listed[n_img:] &= is_face
            blocked[n_img:] = is_face & (clear[0, n_img:] == 0)
    idx = np.flatnonzero(listed)
    idx = idx[np.argsort(d[idx], kind="stable")]
    wall = idx < n_img
    counts = np.zeros((idx.size, 6), dtype=m.images.wall_counts.dtype)
    counts[wall] = m.images.wall_counts[idx[wall]]
    order = counts.sum(axis=1)
    obstacle = np.full(idx.size, -1, dtype=np.int64)
    refl = np.full((idx.size, 3), np.nan)
    names: tuple[str, ...] = ()
    if t is not None:
        names = t.names
        r = idx[~wall] - n_img
        obstacle[~wall] = t.obstacle[r]
        order[~wall] = 1
        h_x = t.normal[r] @ x - t.offset[r]
        h_i = t.offset[r] - np.sum(t.normal[r] * t.image[r], axis=1)
        frac = h_i / (h_i + h_x)
        refl[~wall] = t.image[r] + frac[:, None] * (x[None, :] - t.image[r])
    return RayPaths(distance_m=d[idx], amplitude=amp[idx], order=order, image_m=img[idx],
                    wall_counts=counts, obstacle=obstacle, reflection_m=refl,
                    blocked=blocked[idx], receiver_m=x,
                    base_m=np.asarray(scene.base_position_m, dtype=float),
                    room_m=np.asarray(scene.room.size_m, dtype=float), obstacle_names=names)


def path_polylines(paths: RayPaths, index: ArrayLike) -> list[np.ndarray]:
    """The polyline (K, 3) of each path ``paths[index]``: base station, reflection points, receiver.

    A wall image is folded back into the room
    (:func:`~workbench.physics.images.reflection_paths`); an obstacle reflection
    is base station -> point on the face -> receiver.
    """
    idx = np.asarray(index, dtype=np.int64).reshape(-1)
    out: list[np.ndarray] = []
    if idx.size == 0:
        return out
    walls = reflection_paths(paths.base_m, paths.room_m, paths.image_m[idx], paths.receiver_m)
    for k, i in enumerate(idx):
        if paths.obstacle[i] >= 0:
            out.append(np.stack([paths.base_m, paths.reflection_m[i], paths.receiver_m]))
        else:
            out.append(walls[k])
    return out
