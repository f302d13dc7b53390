"""A slow, direct reference for obstacles in the ray model (not a test module).

Written independently of workbench.physics.obstacles: every path is folded into
its polyline (workbench.physics.images.reflection_paths), each segment is tested
against each box with a plain clipping loop and against each mesh with trimesh's
own ray queries; obstacle reflections are enumerated per box face (from the
bounds) and per mesh *triangle* (no facet grouping; coplanar triangles give one
image, deduplicated), with amplitudes from the unmirrored geometry: the angle
at the transmitter between its axis and the direction to the reflection point.
"""

from __future__ import annotations

import numpy as np
import trimesh

from workbench.physics.air import absorption_db_per_m, speed_of_sound
from workbench.physics.beampattern import beampattern, ka_of
from workbench.physics.images import image_sources_for_box, reflection_paths
from workbench.scene import Scene

TOL = 1e-7  # metres: a touch at a segment's end is not a crossing


def segment_hits_box(a, b, lo, hi) -> bool:
    """Liang-Barsky clipping of a -> b against the open box, ends excluded."""
    t0, t1 = 0.0, 1.0
    length = float(np.linalg.norm(b - a))
    eps = TOL / max(length, 1e-12)
    for k in range(3):
        d = b[k] - a[k]
        for p, q in ((-d, a[k] - lo[k]), (d, hi[k] - a[k])):
            if p == 0:
                if q <= 0:
                    return False
                continue
            r = q / p
            if p < 0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
    return t0 + eps < t1 - eps and t1 > eps and t0 < 1 - eps


def segments_hit_mesh(mesh: trimesh.Trimesh, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(S,) whether each segment a[i] -> b[i] crosses the mesh surface (trimesh ray queries)."""
    if len(a) == 0:
        return np.zeros(0, dtype=bool)
    d = b - a
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    inter = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    loc, ray, _ = inter.intersects_location(a, u, multiple_hits=True)
    hit = np.zeros(len(a), dtype=bool)
    if len(ray):
        t = np.einsum("ij,ij->i", loc - a[ray], u[ray])
        ok = (t > TOL) & (t < length[ray] - TOL)
        hit[ray[ok]] = True
    return hit


def blocked(scene: Scene, meshes, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(len(a), dtype=bool)
    for ob, mesh in zip(scene.obstacles, meshes, strict=True):
        if ob.kind == "box":
            lo, hi = np.array(ob.min_m), np.array(ob.max_m)
            out |= np.array([segment_hits_box(p, q, lo, hi) for p, q in zip(a, b, strict=True)],
                            dtype=bool)
        else:
            out |= segments_hit_mesh(mesh, a, b)
    return out


def reference_rays(scene: Scene, x, *, max_distance: float = 15.0):
    """(distance, amplitude, label) of every unblocked path at x, sorted by distance.

    label: "walls" for the LoS and wall images, else the obstacle's name.
    """
    x = np.asarray(x, dtype=float)
    s = np.asarray(scene.base_position_m, dtype=float)
    size = np.asarray(scene.room.size_m, dtype=float)
    c = float(speed_of_sound(scene.air.temperature_c))
    fc = scene.signal.carrier_hz
    alpha = float(absorption_db_per_m(fc, temperature_c=scene.air.temperature_c,
                                      humidity_pct=scene.air.humidity_pct,
                                      pressure_kpa=scene.air.pressure_kpa))
    ka_t = ka_of(radius_m=scene.transmitter.piston_radius_m, frequency_hz=fc, speed_m_s=c)
    ka_r = ka_of(radius_m=scene.receiver.piston_radius_m, frequency_hz=fc, speed_m_s=c)
    a_tx = np.asarray(scene.base_axis)
    v_rx = np.asarray(scene.receiver_axis)
    meshes = [trimesh.Trimesh(o.vertices, o.faces, process=False) if o.kind == "mesh" else None
              for o in scene.obstacles]

    def amplitude(gamma, first_dir, last_dir, d):
        th_t = np.arccos(np.clip(a_tx @ first_dir, -1, 1))
        th_r = np.arccos(np.clip(-(v_rx @ last_dir), -1, 1))
        return (gamma * beampattern(th_t, ka=ka_t) * beampattern(th_r, ka=ka_r) / d
                * 10 ** (-alpha * d / 20))

    out = []
    imgs = image_sources_for_box(s, size, max_distance=max_distance)
    gam = np.asarray(scene.room.reflection)
    seg_a, seg_b, owner = [], [], []
    paths = reflection_paths(s, size, imgs.positions, x)
    for m, poly in enumerate(paths):
        d = float(np.linalg.norm(x - imgs.positions[m]))
        if d > max_distance:
            continue
        for k in range(len(poly) - 1):
            seg_a.append(poly[k])
            seg_b.append(poly[k + 1])
            owner.append(m)
    hit = blocked(scene, meshes, np.array(seg_a), np.array(seg_b))
    bad = set(np.array(owner)[hit].tolist())
    for m, poly in enumerate(paths):
        d = float(np.linalg.norm(x - imgs.positions[m]))
        if d > max_distance or m in bad:
            continue
        g = float(np.prod(gam ** imgs.wall_counts[m]))
        first = (poly[1] - poly[0]) / np.linalg.norm(poly[1] - poly[0])
        last = (poly[-1] - poly[-2]) / np.linalg.norm(poly[-1] - poly[-2])
        out.append((d, float(amplitude(g, first, last, d)), "walls"))

    # obstacle reflections: one candidate per planar piece
    for ob, mesh in zip(scene.obstacles, meshes, strict=True):
        pieces = []  # (normal, point on plane, contains(q))
        if ob.kind == "box":
            lo, hi = np.array(ob.min_m), np.array(ob.max_m)
            for k in range(3):
                for side, val in ((-1.0, lo[k]), (1.0, hi[k])):
                    n = np.zeros(3)
                    n[k] = side
                    others = [j for j in range(3) if j != k]

                    def on_face(q, others=others, lo=lo, hi=hi):
                        return all(lo[j] - 1e-9 <= q[j] <= hi[j] + 1e-9 for j in others)
                    p0 = np.zeros(3)
                    p0[k] = val
                    pieces.append((n, p0, on_face))
        else:
            for f, tri in enumerate(mesh.triangles):
                n = mesh.face_normals[f]

                def on_tri(q, tri=tri):
                    bary = trimesh.triangles.points_to_barycentric(tri[None], q[None])[0]
                    return bool(np.all(bary >= -1e-9))
                pieces.append((n, tri[0], on_tri))
        seen = []
        for n, p0, inside in pieces:
            hs = float((s - p0) @ n)
            hx = float((x - p0) @ n)
            if hs <= 1e-9 or hx <= 1e-9:
                continue
            image = s - 2 * hs * n
            t = hs / (hs + hx)
            q = image + t * (x - image)
            if not inside(q):
                continue
            if any(np.linalg.norm(image - im) < 1e-9 for im in seen):
                continue  # a coplanar neighbour already gave this reflection
            if blocked(scene, meshes, np.array([s, q]), np.array([q, x])).any():
                continue
            seen.append(image)
            d = float(np.linalg.norm(x - image))
            if d > max_distance:
                continue
            first = (q - s) / np.linalg.norm(q - s)
            last = (x - q) / np.linalg.norm(x - q)
            out.append((d, float(amplitude(ob.reflection, first, last, d)), ob.name))
    out.sort(key=lambda r: r[0])
    return out
