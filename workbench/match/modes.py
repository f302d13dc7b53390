"""Stage 5 of the locator: the modes of the grid match, and the room's mirror images.

A mode is a candidate that is among the best and far from the better ones
(:func:`pick_modes`). The grid's best candidates crowd around one optimum, so
modes are picked at least ``separation_m`` apart (four modes at 0.5 m: a
choice made after seeing development set 1, where three at 0.25 m missed the
true region of one capture under model mismatch).

A base station on a mirror plane of the room (a vertical mid-plane, or the
45-degree plane of the corner it sits in; :func:`mirror_planes`) makes the
mirror image of the receiver in that plane match (nearly, or exactly when
walls and axes are symmetric) as well as the receiver itself. Two things
follow: the modes get two *near* ones, nearer than the separation but outside
each other's scans (a receiver 5-25 cm from the plane has its mirror 10-50 cm
away, inside one wide mode), and the estimate's mirror images are refined and
judged as modes too (:func:`mirror_images`). Elsewhere there is no mirror to
find, and they would cost time. Which mountings have which mirrors:
``docs/mirror-ambiguity.md``.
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
    """An isometry x -> sign * x[perm] + offset that keeps the base station (nearly) fixed.

    The reflections are in vertical planes through the base station: parallel to a
    wall (``perm`` the identity, one sign -1, ``offset`` twice the base station's
    coordinate) or at 45 degrees to the walls (``perm`` swaps x and y). Compositions
    of two (a half turn or a quarter turn about the vertical through the base
    station) are Mirrors too. ``name`` says which plane(s).
    """

    perm: tuple[int, int, int]
    sign: tuple[float, float, float]
    offset: tuple[float, float, float]
    name: str = ""

    def apply(self, x: np.ndarray) -> np.ndarray:
        """The image of position x (3,)."""
        return np.asarray(self.sign) * np.asarray(x, dtype=float)[list(self.perm)] \
            + np.asarray(self.offset)

    def turn(self, v: np.ndarray) -> np.ndarray:
        """The image of direction v (3,) (the linear part)."""
        return np.asarray(self.sign) * np.asarray(v, dtype=float)[list(self.perm)]

    def then(self, other: Mirror) -> Mirror:
        """``other`` after this one: x -> other.apply(self.apply(x))."""
        p = tuple(self.perm[other.perm[i]] for i in range(3))
        s = tuple(other.sign[i] * self.sign[other.perm[i]] for i in range(3))
        o = tuple(other.sign[i] * self.offset[other.perm[i]] + other.offset[i] for i in range(3))
        return Mirror(p, s, o, f"{self.name} then {other.name}")  # type: ignore[arg-type]

    def same_as(self, other: Mirror, tol: float = 1e-9) -> bool:
        return (self.perm == other.perm and self.sign == other.sign
                and bool(np.allclose(self.offset, other.offset, atol=tol)))


def _wall_mirror(k: int, base_m: np.ndarray) -> Mirror:
    sign = [1.0, 1.0, 1.0]
    off = [0.0, 0.0, 0.0]
    sign[k] = -1.0
    off[k] = 2.0 * float(base_m[k])
    return Mirror((0, 1, 2), tuple(sign), tuple(off), "xy"[k] + " = const")  # type: ignore[arg-type]


def _diagonal_mirror(anti: bool, base_m: np.ndarray) -> Mirror:
    b0, b1 = float(base_m[0]), float(base_m[1])
    if anti:  # the plane x + y = b0 + b1
        return Mirror((1, 0, 2), (-1.0, -1.0, 1.0), (b0 + b1, b0 + b1, 0.0), "x + y = const")
    return Mirror((1, 0, 2), (1.0, 1.0, 1.0), (b0 - b1, b1 - b0, 0.0), "x - y = const")


def mirror_planes(base_m: np.ndarray, room_m: np.ndarray, *, near_m: float,
                  base_axis: np.ndarray | None = None, max_axis_deg: float = 180.0,
                  diagonals: bool = True) -> list[Mirror]:
    """The mirrors of the scene: isometries that map the room and the base station
    (nearly) onto themselves, so that the signatures at a position and at its image
    are alike (module docstring; ``docs/mirror-ambiguity.md``).

    A vertical plane through the base station qualifies when it is within
    ``near_m`` of a vertical plane that maps the room's walls onto each other
    where the sound meets them first, and the base station's axis turns by at
    most ``max_axis_deg`` under it:

    * x = Lx / 2 and y = Ly / 2, the room's mid-planes (every wall maps exactly);
    * the 45-degree planes through a vertical edge of the room (x - y = 0 or
      Lx - Ly, x + y = Lx or Ly): the two walls of that corner, the floor and
      the ceiling map exactly, the two far walls only when Lx = Ly (then these
      are the room's diagonal planes), otherwise they are |Lx - Ly| off. The
      fit judges whether the image's signature is alike after all.

    ``diagonals=False`` leaves the 45-degree planes out. Two qualifying
    reflections also give their composition (and so on, up to
    the eight symmetries of a square).
    """
    lx, ly = float(room_m[0]), float(room_m[1])
    b0, b1 = float(base_m[0]), float(base_m[1])
    out: list[Mirror] = [_wall_mirror(k, base_m) for k in (0, 1)
                         if abs(base_m[k] - room_m[k] / 2) <= near_m]
    r2 = float(np.sqrt(2.0))
    if diagonals and min(abs(b0 - b1), abs(b0 - b1 - (lx - ly))) / r2 <= near_m:
        out.append(_diagonal_mirror(False, base_m))
    if diagonals and min(abs(b0 + b1 - lx), abs(b0 + b1 - ly)) / r2 <= near_m:
        out.append(_diagonal_mirror(True, base_m))
    if base_axis is not None:
        a = np.asarray(base_axis, dtype=float) / np.linalg.norm(base_axis)
        cos_max = np.cos(np.radians(max_axis_deg))
        out = [m for m in out if float(np.dot(m.turn(a), a)) >= cos_max - 1e-12]
    group = list(out)
    i = 0
    while i < len(group):  # the compositions, until closed
        for m in out:
            c = group[i].then(m)
            if not c.same_as(_IDENTITY) and not any(c.same_as(g) for g in group):
                group.append(c)
        i += 1
    return group


_IDENTITY = Mirror((0, 1, 2), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), "identity")


def mirror_images(x: np.ndarray, mirrors: list[Mirror], *, room_m: np.ndarray,
                  near_m: float) -> list[np.ndarray]:
    """The images of x inside the room and more than ``near_m`` from x (an estimate
    (nearly) on a plane is its own image)."""
    out = []
    for m in mirrors:
        xm = m.apply(x)
        if np.all((xm > 0) & (xm < room_m)) and np.linalg.norm(xm - x) > near_m:
            out.append(xm)
    return out
