"""Pure view-model functions of the viewer: model results in, plain arrays out.

Nothing here knows viser: the viewer assigns what these functions return to its
scene and GUI handles. Shapes and units are in each docstring; positions are in
metres in the room frame (one corner at the origin, z up).
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from ..errors import ParameterError

__all__ = [
    "GREY",
    "room_edges",
    "floor_quad",
    "colormap",
    "order_colors",
    "size_classes",
    "los_sphere",
    "unit_icosphere",
    "paint_sphere",
    "mesh_glb",
    "glb_json",
    "srgb_to_linear",
    "SCALES",
    "scale_values",
    "heatmap_grid",
    "heatmap_image",
    "legend_image",
    "legend_strip",
    "select_arrivals",
    "strongest",
    "path_segments",
    "ray_sphere_hits",
    "pick_on_sphere",
    "nearest_index",
    "quat_rotate",
    "quat_from_vectors",
    "clamp_to_room",
    "arrival_table",
]

#: colour of "no value" (vertices far from every candidate, empty image pixels)
GREY = np.array([150, 150, 150], dtype=np.uint8)

# Viridis at 9 evenly spaced stops (sRGB, 0-255), interpolated linearly.
_VIRIDIS = np.array([
    [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
    [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]], dtype=float)

# One colour per reflection order 0, 1, 2, ...; higher orders reuse the last.
_ORDER_PALETTE = np.array([
    [230, 25, 75], [245, 130, 48], [255, 200, 25], [60, 180, 75], [70, 140, 240],
    [145, 30, 180], [120, 120, 120]], dtype=np.uint8)


def _vec3(name: str, value: ArrayLike) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} must be three finite numbers, got {value!r}")
    return v


# ---------------------------------------------------------------------------
# room


def room_edges(size: ArrayLike) -> np.ndarray:
    """The 12 edges of the box [0, Lx] x [0, Ly] x [0, Lz].

    Returns (12, 2, 3) float: start and end point of each edge, m.
    """
    s = _vec3("size", size)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.sum(corners[a] != corners[b]) == 1]
    return np.stack([corners[[a, b]] for a, b in pairs]) * s


def floor_quad(size: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The floor z = 0 as two triangles: vertices (4, 3) m, faces (2, 3) int, facing up."""
    lx, ly, _ = _vec3("size", size)
    vertices = np.array([[0, 0, 0], [lx, 0, 0], [lx, ly, 0], [0, ly, 0]], dtype=float)
    return vertices, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)


def clamp_to_room(point: ArrayLike, size: ArrayLike, *, margin: float = 0.01) -> np.ndarray:
    """``point`` (3,) moved into the room, ``margin`` metres in from every wall."""
    s = _vec3("size", size)
    return np.clip(_vec3("point", point), margin, s - margin)


# ---------------------------------------------------------------------------
# colours


def colormap(values: ArrayLike, *, vmin: float | None = None,
             vmax: float | None = None) -> np.ndarray:
    """Viridis colours of ``values [shape=(...)]`` scaled to [vmin, vmax].

    vmin, vmax default to the finite minimum and maximum. NaN maps to
    :data:`GREY`. Returns uint8 of shape ``(..., 3)``.
    """
    v = np.asarray(values, dtype=float)
    finite = np.isfinite(v)
    any_finite = bool(finite.any())
    lo = vmin if vmin is not None else (float(np.min(v[finite])) if any_finite else 0.0)
    hi = vmax if vmax is not None else (float(np.max(v[finite])) if any_finite else 1.0)
    span = hi - lo
    t = np.clip((v - lo) / span, 0.0, 1.0) if span > 0 else np.full(v.shape, 0.5)
    t = np.where(finite, t, 0.0) * (len(_VIRIDIS) - 1)
    i = np.minimum(np.floor(t).astype(int), len(_VIRIDIS) - 2)
    f = (t - i)[..., None]
    rgb = _VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f
    out = np.rint(rgb).astype(np.uint8)
    out[~finite] = GREY
    return out


def order_colors(order: ArrayLike) -> np.ndarray:
    """(N, 3) uint8 colour of each reflection order (0 = line of sight)."""
    o = np.asarray(order, dtype=int).reshape(-1)
    return _ORDER_PALETTE[np.clip(o, 0, len(_ORDER_PALETTE) - 1)]


def size_classes(amplitude: ArrayLike, *, n_classes: int = 4,
                 span_db: float = 40.0) -> np.ndarray:
    """(N,) class 0 (weakest) .. n_classes - 1 (strongest) of each amplitude.

    Classes split the ``span_db`` decibels below the strongest amplitude evenly;
    anything weaker is class 0. Used to draw image sources in a few point sizes.
    """
    if n_classes < 1:
        raise ParameterError(f"n_classes must be >= 1, got {n_classes}")
    a = np.abs(np.asarray(amplitude, dtype=float).reshape(-1))
    if a.size == 0 or not np.any(a > 0):
        return np.zeros(a.size, dtype=int)
    with np.errstate(divide="ignore"):
        db = 20.0 * np.log10(a / a.max())
    frac = np.clip(1.0 + db / span_db, 0.0, 1.0)
    return np.minimum((frac * n_classes).astype(int), n_classes - 1)


# ---------------------------------------------------------------------------
# the LoS sphere and its heat map


def unit_icosphere(subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and faces (F, 3) of trimesh's icosphere of radius 1."""
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(ico.vertices, dtype=float), np.asarray(ico.faces, dtype=np.int64)


def los_sphere(center: ArrayLike, radius: float, size: ArrayLike, *,
               subdivisions: int = 4, unit: tuple[np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """The part of the sphere |x - center| = radius inside the room, as a triangle mesh.

    An icosphere cut exactly by the six wall planes (trimesh's
    ``slice_faces_plane``, no caps). Returns vertices (V, 3) m and faces (F, 3) int; both empty when
    no part of the sphere is inside the room. ``unit``: a :func:`unit_icosphere`
    computed once by the caller (building it is half the work).
    """
    from trimesh.intersections import slice_faces_plane

    c = _vec3("center", center)
    s = _vec3("size", size)
    if not (np.isfinite(radius) and radius > 0):
        raise ParameterError(f"radius must be positive, got {radius!r}")
    unit_v, faces = unit if unit is not None else unit_icosphere(subdivisions)
    vertices = float(radius) * unit_v + c
    for k in range(3):
        for origin, sign in ((0.0, 1.0), (s[k], -1.0)):
            if len(faces) == 0:
                return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
            normal = np.zeros(3)
            normal[k] = sign
            point = np.zeros(3)
            point[k] = origin
            out = slice_faces_plane(vertices, faces, normal, point)
            vertices, faces = np.asarray(out[0], dtype=float), np.asarray(out[1], dtype=np.int64)
    if len(faces) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return vertices, faces


def _directions(points: np.ndarray, center: np.ndarray) -> np.ndarray:
    d = np.atleast_2d(points) - center
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.where(n > 0, n, 1.0)


def paint_sphere(vertices: ArrayLike, center: ArrayLike, candidates: ArrayLike,
                 match: ArrayLike, *, max_angle_rad: float) -> np.ndarray:
    """The match value of the nearest candidate (by direction from ``center``) per vertex.

    vertices (V, 3), candidates (N, 3) m; match (N,). Vertices whose nearest
    candidate is more than ``max_angle_rad`` away get NaN. Returns (V,).
    """
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    cand = np.asarray(candidates, dtype=float).reshape(-1, 3)
    m = np.asarray(match, dtype=float).reshape(-1)
    if cand.shape[0] != m.shape[0]:
        raise ParameterError(f"{cand.shape[0]} candidates but {m.shape[0]} match values")
    if v.shape[0] == 0 or cand.shape[0] == 0:
        return np.full(v.shape[0], np.nan)
    c = _vec3("center", center)
    chord = 2.0 * np.sin(min(max_angle_rad, np.pi) / 2.0)
    dist, idx = cKDTree(_directions(cand, c)).query(_directions(v, c), k=1)
    return np.where(dist <= chord, m[idx], np.nan)


def mesh_glb(vertices: ArrayLike, faces: ArrayLike, colors: ArrayLike, *,
             double_sided: bool = True) -> bytes:
    """A binary glTF of a mesh with per-vertex colours (V, 3) uint8 sRGB, for a GLB handle.

    Each triangle is written once; ``double_sided`` is the material's flag (seen
    from inside and out) - never a second, reversed copy of every triangle, which
    z-fights with the first. The material is unlit (``KHR_materials_unlit``; for
    viewers without it: not metallic, fully rough), so a vertex shows the colour
    it was given from every angle, whatever the lights. glTF vertex colours are
    linear: the sRGB colours are converted, and the renderer converts back.
    """
    import json
    import struct

    import trimesh

    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    rgb = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    if rgb.shape[0] != v.shape[0]:
        raise ParameterError(f"{v.shape[0]} vertices but {rgb.shape[0]} colours")
    lin = srgb_to_linear(rgb)
    rgba = np.concatenate([np.rint(lin * 255.0).astype(np.uint8),
                           np.full((rgb.shape[0], 1), 255, np.uint8)], axis=1)
    mesh = trimesh.Trimesh(vertices=v, faces=f, vertex_colors=rgba, process=False)
    with io.BytesIO() as buf:
        mesh.export(buf, file_type="glb")
        glb = buf.getvalue()
    # patch the JSON chunk: one unlit, matte material on every primitive
    (n_json,) = struct.unpack_from("<I", glb, 12)
    doc = json.loads(glb[20:20 + n_json])
    doc["materials"] = [{
        "name": "unlit",
        "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                 "metallicFactor": 0.0, "roughnessFactor": 1.0},
        "doubleSided": bool(double_sided),
        "extensions": {"KHR_materials_unlit": {}}}]
    doc["extensionsUsed"] = sorted({*doc.get("extensionsUsed", []), "KHR_materials_unlit"})
    for m in doc.get("meshes", []):
        for prim in m.get("primitives", []):
            prim["material"] = 0
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    rest = glb[20 + n_json:]
    out = (struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + len(rest))
           + struct.pack("<I4s", len(js), b"JSON") + js + rest)
    return out


def glb_json(data: bytes) -> dict:
    """The JSON chunk of a binary glTF (tests and checks)."""
    import json
    import struct

    if data[:4] != b"glTF":
        raise ParameterError("not a binary glTF")
    (n_json,) = struct.unpack_from("<I", data, 12)
    return dict(json.loads(data[20:20 + n_json]))


def srgb_to_linear(rgb: ArrayLike) -> np.ndarray:
    """sRGB colours (..., 3) uint8 as linear values in [0, 1] (the sRGB transfer function)."""
    c = np.asarray(rgb, dtype=float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


#: the colour scales of the match map and the sphere
SCALES = ("rank", "relative")


def scale_values(match: ArrayLike, scale: str) -> tuple[np.ndarray, float, float, str]:
    """Match values (N,) on a colour scale: (values, vmin, vmax, legend text).

    ``"rank"``: each candidate's rank among the finite ones as a fraction,
    0 (worst) to 1 (best): every mode, however far below the peak, gets its own
    colours. ``"relative"``: the match value minus the best one (0 at the
    peak; for the WLS metric -delta(chi^2)/K, a relative log-likelihood per
    sample), from its 5th percentile up, so the peak's neighbourhood is not all
    there is. NaN stays NaN (grey).
    """
    m = np.asarray(match, dtype=float).reshape(-1)
    finite = np.isfinite(m)
    out = np.full(m.shape, np.nan)
    if not finite.any():
        return out, 0.0, 1.0, "no match values"
    if scale == "rank":
        r = np.empty(int(finite.sum()))
        r[np.argsort(m[finite], kind="stable")] = np.arange(r.size)
        out[finite] = r / max(r.size - 1, 1)
        return out, 0.0, 1.0, "colour: rank of the match value, 0 the worst to 1 the best"
    if scale == "relative":
        out[finite] = m[finite] - m[finite].max()
        lo = float(np.percentile(out[finite], 5.0))
        lo = lo if lo < 0 else -1.0
        return (out, lo, 0.0, f"colour: match value minus the best, {lo:.3g} (5th percentile) "
                "to 0 (the best)")
    raise ParameterError(f"unknown colour scale {scale!r} (choose from {', '.join(SCALES)})")


def heatmap_grid(theta: ArrayLike, phi: ArrayLike, match: ArrayLike, *,
                 step_rad: float) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """The candidates' match values as the flat (theta, phi) image of the paper's Fig. 7.

    Each candidate goes to the pixel of size ``step_rad`` that holds its angles
    (the maximum where several share one). Returns the grid (rows = theta
    ascending, columns = phi ascending; NaN where no candidate) and its extent
    (phi_min, phi_max, theta_min, theta_max) in rad.
    """
    th = np.asarray(theta, dtype=float).reshape(-1)
    ph = np.asarray(phi, dtype=float).reshape(-1)
    m = np.asarray(match, dtype=float).reshape(-1)
    if not (th.shape == ph.shape == m.shape):
        raise ParameterError(f"theta, phi and match differ in shape: {th.shape}, {ph.shape}, "
                             f"{m.shape}")
    if not (np.isfinite(step_rad) and step_rad > 0):
        raise ParameterError(f"step_rad must be positive, got {step_rad!r}")
    if th.size == 0:
        return np.full((1, 1), np.nan), (0.0, 0.0, 0.0, 0.0)
    t0, p0 = float(th.min()), float(ph.min())
    row = np.rint((th - t0) / step_rad).astype(int)
    col = np.rint((ph - p0) / step_rad).astype(int)
    grid = np.full((row.max() + 1, col.max() + 1), -np.inf)
    np.maximum.at(grid, (row, col), np.where(np.isfinite(m), m, -np.inf))
    grid[np.isneginf(grid)] = np.nan
    return grid, (p0, float(ph.max()), t0, float(th.max()))


def heatmap_image(grid: ArrayLike, *, width: int = 360,
                  marks: Sequence[tuple[int, int, tuple[int, int, int]]] = ()) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 of a :func:`heatmap_grid`, theta increasing downwards.

    Upscaled by an integer factor (nearest neighbour) to about ``width`` pixels.
    marks : (row, col, rgb) grid cells to outline with a small cross.
    """
    g = np.asarray(grid, dtype=float)
    if g.ndim != 2 or g.size == 0:
        raise ParameterError(f"grid must be a non-empty 2-D array, got shape {g.shape}")
    img = colormap(g)
    for row, col, rgb in marks:
        if 0 <= row < g.shape[0] and 0 <= col < g.shape[1]:
            img[row, max(col - 2, 0): col + 3] = rgb
            img[max(row - 2, 0): row + 3, col] = rgb
    k = max(1, int(width) // g.shape[1])
    return np.repeat(np.repeat(img, k, axis=0), k, axis=1)


def legend_strip(start: ArrayLike, end: ArrayLike, up: ArrayLike, *, n: int = 64
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The colour bar as a mesh: low at ``start``, high at ``end``, ``up`` its height (m).

    Returns vertices (2n, 3), faces (2(n - 1), 3) and vertex colours (2n, 3) uint8, for
    :func:`mesh_glb`: drawn by the same pipeline as the sphere's vertex colours.
    """
    a, b, u = _vec3("start", start), _vec3("end", end), _vec3("up", up)
    t = np.linspace(0.0, 1.0, n)
    line = a + t[:, None] * (b - a)
    v = np.concatenate([line - 0.5 * u, line + 0.5 * u])
    i = np.arange(n - 1)
    f = np.concatenate([np.stack([i, i + 1, i + n], 1), np.stack([i + 1, i + n + 1, i + n], 1)])
    rgb = colormap(np.concatenate([t, t]), vmin=0.0, vmax=1.0)
    return v, f.astype(np.int64), rgb


def legend_image(*, width: int = 256, height: int = 16) -> np.ndarray:
    """The colour bar of :func:`colormap`, low on the left: (height, width, 3) uint8."""
    row = colormap(np.linspace(0.0, 1.0, width), vmin=0.0, vmax=1.0)
    return np.repeat(row[None, :, :], height, axis=0)


# ---------------------------------------------------------------------------
# rays


def select_arrivals(distance_m: ArrayLike, order: ArrayLike, *, max_distance_m: float,
                    max_order: int) -> np.ndarray:
    """(N,) bool: arrivals no longer than ``max_distance_m`` of order <= ``max_order``."""
    d = np.asarray(distance_m, dtype=float)
    o = np.asarray(order, dtype=int)
    return (d <= max_distance_m) & (o <= max_order)


def strongest(amplitude: ArrayLike, mask: ArrayLike, n: int) -> np.ndarray:
    """Indices of the ``n`` largest |amplitude| where ``mask``, strongest first."""
    a = np.abs(np.asarray(amplitude, dtype=float))
    idx = np.flatnonzero(np.asarray(mask, dtype=bool))
    order = idx[np.argsort(-a[idx], kind="stable")]
    return order[: max(int(n), 0)]


def path_segments(polylines: Sequence[np.ndarray],
                  colors: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Polylines (each (K_i, 3)) as line segments: points (S, 2, 3), colours (S, 2, 3) uint8.

    colors : (len(polylines), 3) one colour per polyline (white by default).
    With no polylines a single zero-length segment is returned (viser needs one).
    """
    n = len(polylines)
    rgb = (np.full((n, 3), 255, np.uint8) if colors is None
           else np.asarray(colors, dtype=np.uint8).reshape(n, 3))
    segs = [np.stack([p[:-1], p[1:]], axis=1) for p in polylines if len(p) >= 2]
    cols = [np.broadcast_to(rgb[i], (len(p) - 1, 2, 3)) for i, p in enumerate(polylines)
            if len(p) >= 2]
    if not segs:
        return np.zeros((1, 2, 3)), np.zeros((1, 2, 3), np.uint8)
    return np.concatenate(segs).astype(float), np.concatenate(cols).astype(np.uint8)


# ---------------------------------------------------------------------------
# picking and poses


def ray_sphere_hits(origin: ArrayLike, direction: ArrayLike, center: ArrayLike,
                    radius: float) -> np.ndarray:
    """Ray parameters t >= 0 (ascending) where origin + t * direction meets the sphere."""
    o, c = _vec3("origin", origin), _vec3("center", center)
    d = _vec3("direction", direction)
    n = np.linalg.norm(d)
    if not n > 0:
        raise ParameterError("direction must not be the zero vector")
    d = d / n
    oc = o - c
    b = float(oc @ d)
    disc = b * b - (float(oc @ oc) - radius * radius)
    if disc < 0:
        return np.zeros(0)
    r = np.sqrt(disc)
    t = np.array([-b - r, -b + r]) / n
    return np.unique(t[t >= 0])


def pick_on_sphere(origin: ArrayLike, direction: ArrayLike, center: ArrayLike,
                   radius: float, size: ArrayLike) -> np.ndarray | None:
    """The first point of a click ray on the sphere that lies inside the room, or None."""
    s = _vec3("size", size)
    o, d = _vec3("origin", origin), _vec3("direction", direction)
    for t in ray_sphere_hits(o, d, center, radius):
        p = o + t * d
        if np.all(p >= -1e-6) and np.all(p <= s + 1e-6):
            return p
    return None


def nearest_index(point: ArrayLike, points: ArrayLike) -> int:
    """Index of the row of ``points (N, 3)`` nearest to ``point (3,)``."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if p.shape[0] == 0:
        raise ParameterError("no points to choose from")
    return int(np.argmin(np.sum((p - _vec3("point", point)) ** 2, axis=1)))


def quat_rotate(wxyz: ArrayLike, v: ArrayLike) -> np.ndarray:
    """The vector ``v (3,)`` rotated by the unit quaternion ``wxyz (4,)``."""
    q = np.asarray(wxyz, dtype=float).reshape(4)
    q = q / np.linalg.norm(q)
    w, u = q[0], q[1:]
    x = _vec3("v", v)
    return x + 2.0 * np.cross(u, np.cross(u, x) + w * x)


def quat_from_vectors(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """The shortest-arc unit quaternion (w, x, y, z) that rotates direction a onto b."""
    x = _vec3("a", a)
    y = _vec3("b", b)
    x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
    half = x + y
    n = float(np.linalg.norm(half))
    if n < 1e-6:  # opposite: half a turn about any perpendicular axis
        perp = np.cross(x, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-3:
            perp = np.cross(x, [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return np.array([0.0, *perp])
    h = half / n  # the rotation by twice the angle from x to h
    q = np.array([float(x @ h), *np.cross(x, h)])
    return q / np.linalg.norm(q)


# ---------------------------------------------------------------------------
# text


def arrival_table(distance_m: ArrayLike, amplitude: ArrayLike, order: ArrayLike,
                  wall_counts: ArrayLike, *, limit: int = 10,
                  surfaces: Sequence[str] = ("x0", "x1", "y0", "y1", "z0", "z1"),
                  labels: Sequence[str] | None = None) -> str:
    """A markdown table of the first ``limit`` arrivals (in the order given).

    ``labels``: per arrival, a name for the walls column where not empty (an
    obstacle reflection has no wall counts, and is not the direct path).
    """
    d = np.asarray(distance_m, dtype=float)
    a = np.asarray(amplitude, dtype=float)
    o = np.asarray(order, dtype=int)
    w = np.asarray(wall_counts, dtype=int).reshape(-1, len(surfaces))
    # a_i of the ray model (paper eqs. 1-3): pressure relative to the direct path's at
    # 1 m on both axes
    lines = ["| # | d (m) | amplitude (re 1 m on axis) | order | walls |",
             "|---|---|---|---|---|"]
    for i in range(min(limit, d.size)):
        walls = " ".join(f"{s}x{n}" if n > 1 else s
                         for s, n in zip(surfaces, w[i], strict=True) if n) or "direct"
        if labels is not None and labels[i]:
            walls = labels[i]
        lines.append(f"| {i} | {d[i]:.3f} | {a[i]:.3g} | {o[i]} | {walls} |")
    if d.size > limit:
        lines.append(f"\n{d.size - limit} more")
    return "\n".join(lines)
