"""Geometry of the foreign simulator: pyroomacoustics' image sources, unfolded paths, obstacles.

Image source positions, reflection orders and the per-surface reflection bookkeeping
(the product of the surfaces' pressure reflection factors, pra's ``damping``) come
from pyroomacoustics' shoebox image source model. Each path is then unfolded here
through its reflection points (the straight segment from the image to the receiver
crosses one lattice plane per reflection; folding the crossing back into the room
gives the point on the wall), so that obstacles can block any of its segments.

Obstacles are tested directly and slowly: segment against axis-aligned box (slab
test) and segment against every triangle of a mesh (Moller-Trumbore; trimesh's own
ray queries need rtree or embree, which are not dependencies here). Obstacle faces add first-order specular
reflections of the direct sound (box faces; mesh faces merged into planes through
trimesh's facets), each with its own occlusion test and a check that the reflection
point lies on the face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = ["BoxObstacle", "MeshObstacle", "Obstacle", "ImageSet", "pra_images", "unfold",
           "segments_blocked", "obstacle_reflections", "PRA_WALLS"]

#: pyroomacoustics' names of the shoebox walls in the order of workbench.scene.SURFACES.
PRA_WALLS = ("west", "east", "south", "north", "floor", "ceiling")

_EPS = 1e-7


def _need_pra() -> Any:
    try:
        import pyroomacoustics as pra
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the foreign simulator needs pyroomacoustics: "
                          "pip install 'workbench[test]'") from exc
    return pra


@dataclass(frozen=True)
class BoxObstacle:
    """An axis-aligned box obstacle: corners min_m < max_m, pressure reflection factor of its faces."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    reflection: float = 0.5
    name: str = "box"

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.min_m, float), np.asarray(self.max_m, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
            raise ParameterError(f"box {self.name!r}: need min_m < max_m, got {self.min_m}, {self.max_m}")
        if not 0.0 <= self.reflection <= 1.0:
            raise ParameterError(f"box {self.name!r}: reflection must be in [0, 1], got {self.reflection}")

    def contains(self, p: np.ndarray) -> bool:
        return bool(np.all(np.asarray(p) > self.min_m) and np.all(np.asarray(p) < self.max_m))

    def planes(self) -> list[tuple[np.ndarray, np.ndarray, Any]]:
        """The six faces as (point, outward normal, on-face test)."""
        lo, hi = np.asarray(self.min_m, float), np.asarray(self.max_m, float)
        out = []
        for k in range(3):
            others = [j for j in range(3) if j != k]
            for sign, val in ((-1.0, lo[k]), (1.0, hi[k])):
                n = np.zeros(3)
                n[k] = sign
                p0 = lo.copy()
                p0[k] = val

                def on_face(p: np.ndarray, others: list[int] = others) -> np.ndarray:
                    p = np.atleast_2d(p)
                    return np.all((p[:, others] >= lo[others] - 1e-9)
                                  & (p[:, others] <= hi[others] + 1e-9), axis=1)

                out.append((p0, n, on_face))
        return out


@dataclass(frozen=True, eq=False)
class MeshObstacle:
    """A closed triangle mesh obstacle (``trimesh.Trimesh``) with one reflection factor."""

    mesh: Any
    reflection: float = 0.5
    name: str = "mesh"

    def __post_init__(self) -> None:
        if not hasattr(self.mesh, "faces") or len(self.mesh.faces) == 0:
            raise ParameterError(f"mesh {self.name!r}: expected a non-empty trimesh.Trimesh")
        if not 0.0 <= self.reflection <= 1.0:
            raise ParameterError(f"mesh {self.name!r}: reflection must be in [0, 1], got {self.reflection}")

    def contains(self, p: np.ndarray) -> bool:
        return mesh_contains(np.asarray(self.mesh.triangles, float), np.asarray(p, float).reshape(3))

    def planes(self) -> list[tuple[np.ndarray, np.ndarray, Any]]:
        """Coplanar faces merged (trimesh facets) plus the remaining single faces."""
        import trimesh

        m = self.mesh
        groups = [np.asarray(f) for f in m.facets]
        used = np.zeros(len(m.faces), bool)
        for g in groups:
            used[g] = True
        groups += [np.array([i]) for i in np.flatnonzero(~used)]
        out = []
        for g in groups:
            tri = m.triangles[g]
            n = m.face_normals[g[0]]

            def on_face(p: np.ndarray, tri: np.ndarray = tri) -> np.ndarray:
                p = np.atleast_2d(p)
                inside = np.zeros(p.shape[0], bool)
                for t in tri:
                    bary = trimesh.triangles.points_to_barycentric(
                        np.repeat(t[None], p.shape[0], axis=0), p)
                    inside |= np.all(bary >= -1e-9, axis=1)
                return inside

            out.append((tri[0, 0].copy(), np.asarray(n, float), on_face))
        return out


Obstacle = BoxObstacle | MeshObstacle


@dataclass(frozen=True)
class ImageSet:
    """Image sources of the transmitter from pyroomacoustics, pruned to the room's reach.

    positions : (M, 3) float64 (pra's, refined from its float32 by its orders_xyz). orders_xyz : (M, 3) signed
    image index per axis (pra's convention: cell index of the image). order : (M,).
    gamma : (M,) product of the pressure reflection factors along the path (pra's damping).
    max_order : the max_order pra was run with.
    """

    positions: np.ndarray
    orders_xyz: np.ndarray
    order: np.ndarray
    gamma: np.ndarray
    max_order: int
    pra_version: str = field(default="")


def _box_distance(points: np.ndarray, size: np.ndarray) -> np.ndarray:
    gap = np.maximum(np.maximum(-points, points - size), 0.0)
    return np.sqrt(np.sum(gap * gap, axis=1))


def pra_images(size_m: np.ndarray, reflection: np.ndarray, source_m: np.ndarray, *,
               max_distance: float) -> ImageSet:
    """Every image of ``source_m`` that can reach some point of the room over <= max_distance.

    pyroomacoustics enumerates images up to a reflection order; the order is raised
    until no image of the highest order is within ``max_distance`` of the room, so the
    set is complete for that path length.
    """
    pra = _need_pra()
    size = np.asarray(size_m, float)
    refl = np.asarray(reflection, float)
    max_order = int(sum(np.floor(max_distance / size)) + 3)
    while True:
        # pra takes energy absorption: a pressure reflection factor Gamma is 1 - Gamma^2.
        materials = {w: pra.Material(energy_absorption=float(1.0 - g * g))
                     for w, g in zip(PRA_WALLS, refl, strict=True)}
        room = pra.ShoeBox(size.tolist(), fs=16000, materials=materials, max_order=max_order,
                           ray_tracing=False, air_absorption=False)
        room.add_source(np.asarray(source_m, float).tolist())
        room.add_microphone((size / 2).tolist())
        room.image_source_model()
        src = room.sources[0]
        pos = np.asarray(src.images, dtype=float).T
        orders = np.asarray(src.orders, dtype=int)
        reach = _box_distance(pos, size) <= max_distance
        if not np.any(reach & (orders >= max_order)):
            break
        max_order += 2
    # pra computes in float32 (about 1 um at 15 m). Re-derive the same images in float64 from
    # pra's per-axis cell index n: coordinate n L + s for even n, (n + 1) L - s for odd n.
    n_xyz = np.asarray(src.orders_xyz, dtype=int).T
    s = np.asarray(source_m, float)
    exact = np.where(n_xyz % 2 == 0, n_xyz * size + s, (n_xyz + 1) * size - s)
    if np.max(np.abs(exact - pos)) > 1e-4:
        raise RuntimeError("pyroomacoustics' image positions do not follow its orders_xyz "
                           f"(off by {np.max(np.abs(exact - pos)):.3g} m): an unknown pra version?")
    pos = exact
    damping = np.asarray(src.damping, dtype=float)
    gamma = damping[0] if damping.ndim == 2 else damping
    return ImageSet(positions=np.ascontiguousarray(pos[reach]),
                    orders_xyz=n_xyz[reach],
                    order=orders[reach], gamma=np.asarray(gamma, float)[reach], max_order=max_order,
                    pra_version=str(getattr(pra, "__version__", "")))


def unfold(image: np.ndarray, receiver: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reflection points of the path from one image to the receiver.

    Returns ``(points, walls)``: (K, 3) reflection points in the order the sound
    meets them (from the source), and (K,) surface index (SURFACES order: 0 x0,
    1 x1, 2 y0, 3 y1, 4 z0, 5 z1). K is the image's reflection order.
    """
    d = receiver - image
    ts: list[float] = []
    ws: list[int] = []
    for k in range(3):
        a, b = image[k] / size[k], receiver[k] / size[k]
        lo, hi = min(a, b), max(a, b)
        j = np.arange(np.floor(lo) + 1, np.ceil(hi))
        j = j[(j > lo + 1e-12) & (j < hi - 1e-12)]
        if d[k] == 0 or j.size == 0:
            continue
        ts.extend(((j * size[k] - image[k]) / d[k]).tolist())
        ws.extend((2 * k + (np.mod(j, 2) == 1)).astype(int).tolist())
    if not ts:
        return np.zeros((0, 3)), np.zeros(0, dtype=int)
    order = np.argsort(ts)
    t = np.asarray(ts)[order]
    pts = image[None, :] + t[:, None] * d[None, :]
    u = np.mod(pts, 2 * size)
    folded = np.where(u <= size, u, 2 * size - u)
    walls = np.asarray(ws)[order]
    # snap the reflecting coordinate exactly onto its wall
    for i, w in enumerate(walls):
        folded[i, w // 2] = 0.0 if w % 2 == 0 else size[w // 2]
    return folded, walls


def _segments_vs_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(S,) True where the open segment a->b passes through the interior of the box (slab test)."""
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo[None, :] - a) / d
        t2 = (hi[None, :] - a) / d
    tmin = np.where(d == 0, -np.inf, np.minimum(t1, t2))
    tmax = np.where(d == 0, np.inf, np.maximum(t1, t2))
    inside_par = np.where(d == 0, (a > lo) & (a < hi), True)  # parallel: must be strictly inside the slab
    t_in = np.maximum(tmin.max(axis=1), 0.0)
    t_out = np.minimum(tmax.min(axis=1), 1.0)
    return np.all(inside_par, axis=1) & (t_out - t_in > 1e-9)


def _segments_vs_triangles(a: np.ndarray, b: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(S,) True where the segment a->b crosses one of the triangles (Moller-Trumbore, direct).

    tri : (T, 3, 3). Work is (S x T), in chunks of segments; hits within 1e-9 of a
    segment's ends do not count.
    """
    out = np.zeros(a.shape[0], bool)
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    step = max(1, 200_000 // max(len(tri), 1))
    for i in range(0, a.shape[0], step):
        o = a[i:i + step, None, :]
        d = (b[i:i + step] - a[i:i + step])[:, None, :]
        p = np.cross(d, e2[None])
        det = np.einsum("stk,tk->st", p, e1)
        ok = np.abs(det) > 1e-15
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        sv = o - v0[None]
        u = np.einsum("stk,stk->st", sv, p) * inv
        q = np.cross(sv, e1[None])
        v = np.einsum("stk,stk->st", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("tk,stk->st", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9) & (t < 1 - 1e-9)
        out[i:i + step] = hit.any(axis=1)
    return out


def mesh_contains(tri: np.ndarray, p: np.ndarray) -> bool:
    """Whether ``p`` is inside a closed mesh: parity of crossings along a ray to far away."""
    far = p + 1e3 * np.array([0.5773, 0.5779, 0.5768])
    o, d = p[None, :], (far - p)[None, :]
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pv = np.cross(d, e2)
    det = np.einsum("tk,tk->t", pv, e1)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    sv = o - v0
    u = np.einsum("tk,tk->t", sv, pv) * inv
    q = np.cross(sv, e1)
    v = (q @ d[0]) * inv
    t = np.einsum("tk,tk->t", e2, q) * inv
    n = int(np.sum(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < 1)))
    return n % 2 == 1


def segments_blocked(a: np.ndarray, b: np.ndarray, obstacles: tuple[Obstacle, ...]) -> np.ndarray:
    """(S,) True where segment a[i] -> b[i] crosses any obstacle (ends shrunk by 1e-7 m)."""
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    blocked = np.zeros(a.shape[0], bool)
    if not obstacles or a.shape[0] == 0:
        return blocked
    d = b - a
    length = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.divide(d, length, out=np.zeros_like(d), where=length > 0)
    a2, b2 = a + _EPS * u, b - _EPS * u
    for ob in obstacles:
        if isinstance(ob, BoxObstacle):
            blocked |= _segments_vs_box(a2, b2, np.asarray(ob.min_m, float), np.asarray(ob.max_m, float))
        else:
            blocked |= _segments_vs_triangles(a2, b2, np.asarray(ob.mesh.triangles, float))
    return blocked


@dataclass(frozen=True)
class ObstacleRay:
    """A first-order specular reflection off an obstacle face."""

    point: np.ndarray  # (3,) reflection point
    length_m: float
    reflection: float
    name: str


def obstacle_reflections(source: np.ndarray, receiver: np.ndarray,
                         obstacles: tuple[Obstacle, ...]) -> list[ObstacleRay]:
    """First-order reflections of the direct sound off every obstacle face that are valid and clear."""
    out: list[ObstacleRay] = []
    for ob in obstacles:
        for p0, n, on_face in ob.planes():
            ds, dr = float(np.dot(source - p0, n)), float(np.dot(receiver - p0, n))
            if ds <= 1e-9 or dr <= 1e-9:  # both must be in front of the face
                continue
            mirror = source - 2 * ds * n
            t = ds / (ds + dr)  # where mirror->receiver crosses the plane
            p = mirror + t * (receiver - mirror)
            if not on_face(p)[0]:
                continue
            blocked = segments_blocked(np.array([source, p]), np.array([p, receiver]), obstacles)
            if blocked.any():
                continue
            out.append(ObstacleRay(point=p, length_m=float(np.linalg.norm(receiver - mirror)),
                                   reflection=float(ob.reflection), name=ob.name))
    return out
