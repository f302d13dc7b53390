"""Stage 5 of the locator: the modes of the grid match, and the room's mirror images.

A mode is a candidate that is among the best and far from the better ones
(:func:`pick_modes`). The grid's best candidates crowd around one optimum, so
modes are picked at least ``separation_m`` apart (four modes at 0.5 m: a
choice made after seeing development set 1, where three at 0.25 m missed the
true region of one capture under model mismatch).

A base station on a vertical mid-plane of the room makes the mirror image of
the receiver in that plane match (nearly, or exactly when walls and axes are
symmetric) as well as the receiver itself. Two things follow
(:func:`mirror_planes`): the modes get two *near* ones, nearer than the
separation but outside each other's scans (a receiver 5-25 cm from the plane
has its mirror 10-50 cm away, inside one wide mode), and the estimate's mirror
images are refined and judged as modes too (:func:`mirror_images`).
Elsewhere there is no mirror to find, and they would cost time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .candidates import SphereGrid

__all__ = ["Mirror", "mirror_images", "mirror_planes", "pick_modes"]


def pick_modes(grid: SphereGrid, match: np.ndarray, *, n: int, separation_m: float,
               picked: list[int] | None = None, pool: int = 2000) -> list[int]:
    """Indices of up to n more of the best candidates, each at least separation_m from
    the others picked (``picked``: already chosen, kept first), among the best
    ``pool`` (or n) candidates."""
    order = np.argsort(-match)
    picked = list(picked or [])
    n_total = len(picked) + n
    for i in order[: max(pool, n_total)]:
        p = grid.positions[i]
        if all(np.linalg.norm(p - grid.positions[j]) >= separation_m for j in picked):
            picked.append(int(i))
            if len(picked) >= n_total:
                break
    return picked


@dataclass(frozen=True)
class Mirror:
    """The reflection in the vertical planes through the base station normal to ``axes``
    (one plane; or both, x and y: the half turn about the vertical through it)."""

    axes: tuple[int, ...]

    def apply(self, x: np.ndarray, base_m: np.ndarray) -> np.ndarray:
        """The image of position x (3,)."""
        xm = np.array(x, dtype=float)
        ax = list(self.axes)
        xm[ax] = 2.0 * base_m[ax] - xm[ax]
        return xm


def mirror_planes(base_m: np.ndarray, room_m: np.ndarray, *, near_m: float) -> list[Mirror]:
    """The mirrors of a base station within ``near_m`` of a vertical mid-plane of the room
    (none elsewhere; both planes and their composition at the ceiling's centre)."""
    planes = [k for k in (0, 1) if abs(base_m[k] - room_m[k] / 2) <= near_m]
    out = [Mirror((k,)) for k in planes]
    if len(planes) == 2:
        out.append(Mirror(tuple(planes)))
    return out


def mirror_images(x: np.ndarray, mirrors: list[Mirror], *, base_m: np.ndarray,
                  room_m: np.ndarray, near_m: float) -> list[np.ndarray]:
    """The images of x inside the room and more than ``near_m`` from x (an estimate
    (nearly) on a plane is its own image)."""
    out = []
    for m in mirrors:
        xm = m.apply(x, base_m)
        if np.all((xm > 0) & (xm < room_m)) and np.linalg.norm(xm - x) > near_m:
            out.append(xm)
    return out
