"""Image sources of a box room (Allen & Berkley 1979), pruned by path length.

Along one axis of a room [0, L] a source at s has the 1-D images

    x = 2 l L + s   (p = 0, an even number of reflections: |l| on each wall)
    x = 2 l L - s   (p = 1, odd: |l - 1| on the wall at 0, |l| on the wall at L)

for every integer l; the 3-D images are all combinations over the three axes
(the paper's section 3.3 defers to [12] for these details). Instead of a fixed
reflection order, every image is kept whose distance to some point of a given
region (by default the room itself) is at most ``max_distance``: those are the
images that can reach a receiver in that region over a path of at most that
length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError

__all__ = ["ImageSources", "image_sources_for_box", "reflection_paths"]


@dataclass(frozen=True)
class ImageSources:
    """Image sources of one transmitter in a box.

    positions : (M, 3) image positions, metres; row 0 is the source itself.
    wall_counts : (M, 6) reflections on x0, x1, y0, y1, z0, z1.
    mirror : (M, 3) +1 / -1: the sign of each axis component of the mirrored
        transmitter axis (-1 where the image has an odd number of reflections
        on that axis).
    """

    positions: np.ndarray
    wall_counts: np.ndarray
    mirror: np.ndarray

    @property
    def order(self) -> np.ndarray:
        """(M,) total number of reflections."""
        return self.wall_counts.sum(axis=1)

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def _axis_images(s: float, length: float, lo: float, hi: float) -> tuple[np.ndarray, ...]:
    """1-D images of s in [0, length] with coordinate in [lo, hi]: coord, count0, count1, sign."""
    l_min = int(np.floor((lo - length) / (2 * length))) - 1
    l_max = int(np.ceil((hi + length) / (2 * length))) + 1
    ls = np.arange(l_min, l_max + 1)
    coord = np.concatenate([2 * ls * length + s, 2 * ls * length - s])
    c0 = np.concatenate([np.abs(ls), np.abs(ls - 1)])
    c1 = np.concatenate([np.abs(ls), np.abs(ls)])
    sign = np.concatenate([np.ones_like(ls), -np.ones_like(ls)])
    keep = (coord >= lo) & (coord <= hi)
    return coord[keep], c0[keep], c1[keep], sign[keep]


def image_sources_for_box(
    source: ArrayLike,
    size: ArrayLike,
    *,
    max_distance: float = 15.0,
    region: tuple[ArrayLike, ArrayLike] | None = None,
) -> ImageSources:
    """All image sources within ``max_distance`` of a box-shaped region.

    Parameters
    ----------
    source : np.ndarray [shape=(3,)]
        Transmitter position inside the room, metres.
    size : np.ndarray [shape=(3,)]
        Room size (Lx, Ly, Lz); the room is [0, Lx] x [0, Ly] x [0, Lz].
    max_distance : float
        Longest path length of interest, metres.
    region : (lo, hi) of shape (3,) each, optional
        Axis-aligned box that holds every receiver of interest; defaults to the
        room. A small region (the candidates of one capture) gives fewer images.

    Returns
    -------
    ImageSources
        Sorted by distance to the region's centre, the direct source first.
    """
    s = np.asarray(source, dtype=float).reshape(3)
    size_ = np.asarray(size, dtype=float).reshape(3)
    if not max_distance > 0:
        raise ParameterError(f"max_distance must be positive, got {max_distance!r}")
    if np.any(size_ <= 0):
        raise ParameterError(f"room size must be positive, got {size_.tolist()}")
    lo, hi = (np.zeros(3), size_) if region is None else (
        np.asarray(region[0], dtype=float).reshape(3), np.asarray(region[1], dtype=float).reshape(3))

    axes = [_axis_images(s[k], size_[k], lo[k] - max_distance, hi[k] + max_distance)
            for k in range(3)]
    # Cartesian product over the three axes.
    ix, iy, iz = np.meshgrid(*(np.arange(a[0].size) for a in axes), indexing="ij")
    ix, iy, iz = ix.ravel(), iy.ravel(), iz.ravel()
    pos = np.stack([axes[0][0][ix], axes[1][0][iy], axes[2][0][iz]], axis=1)
    counts = np.stack([axes[0][1][ix], axes[0][2][ix], axes[1][1][iy], axes[1][2][iy],
                       axes[2][1][iz], axes[2][2][iz]], axis=1)
    mirror = np.stack([axes[0][3][ix], axes[1][3][iy], axes[2][3][iz]], axis=1)

    # Distance from each image to the nearest point of the region.
    gap = np.maximum(np.maximum(lo - pos, pos - hi), 0.0)
    keep = np.einsum("ij,ij->i", gap, gap) <= max_distance**2
    centre = 0.5 * (lo + hi)
    d_c = np.einsum("ij,ij->i", pos[keep] - centre, pos[keep] - centre)
    order = np.lexsort((d_c, counts[keep].sum(axis=1) > 0))
    return ImageSources(positions=pos[keep][order], wall_counts=counts[keep][order].astype(np.int16),
                        mirror=mirror[keep][order].astype(np.int8))


def reflection_paths(
    source: ArrayLike, size: ArrayLike, image: ArrayLike, receiver: ArrayLike
) -> list[np.ndarray]:
    """The polyline of each ray from the source through its reflection points to the receiver.

    Unfolding: the straight segment from the image to the receiver crosses the
    planes x = m Lx (likewise y, z) once per reflection; folding each crossing
    point back into the room gives the reflection point on the wall.

    Parameters
    ----------
    source, receiver : (3,) positions in the room. size : (3,) room size.
    image : (M, 3) image positions.

    Returns
    -------
    list of M arrays of shape (order + 2, 3): source, reflection points in
    the order the sound meets them, receiver.
    """
    s = np.asarray(source, dtype=float)
    r = np.asarray(receiver, dtype=float)
    size_ = np.asarray(size, dtype=float)
    imgs = np.atleast_2d(np.asarray(image, dtype=float))
    out: list[np.ndarray] = []
    for img in imgs:  # drawing a handful of rays; not a hot path
        ts: list[float] = []
        for k in range(3):
            a, b = img[k] / size_[k], r[k] / size_[k]
            if a == b:
                continue
            lo, hi = sorted((a, b))
            m = np.arange(np.floor(lo) + 1, np.ceil(hi))
            m = m[(m > lo) & (m < hi)]
            ts.extend(((m - a) / (b - a)).tolist())
        ts.sort()
        pts = img[None, :] + np.asarray(ts)[:, None] * (r - img)[None, :]
        u = np.mod(pts, 2 * size_)
        folded = np.where(u <= size_, u, 2 * size_ - u)
        out.append(np.vstack([s, folded, r]))
    return out
