"""Generate the obstacle meshes shipped in ``assets/`` (run once; the STL files are committed).

    python scripts/make_obstacle_meshes.py

- ``person.stl``: a standing person, 0.45 m wide (x), 0.30 m deep (y), 1.80 m tall,
  feet at z = 0, centred on x = y = 0: stacked octagonal prisms (legs, torso,
  neck, head) joined by flat steps, so its faces merge into a few dozen planes.
- ``office-cabinet.stl``: the furnished office's cabinet, 0.45 x 1.2 x 1.9 m, in
  room coordinates (against the x = 3.73 m wall).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

ASSETS = Path(__file__).resolve().parents[1] / "assets"

#: (z_bottom, z_top, half-width x, half-depth y) of each body segment, metres.
BODY = ((0.00, 0.85, 0.17, 0.11),   # legs
        (0.85, 1.45, 0.225, 0.15),  # torso and shoulders
        (1.45, 1.55, 0.07, 0.07),   # neck
        (1.55, 1.80, 0.10, 0.12))   # head


def stepped_prism(segments: tuple[tuple[float, float, float, float], ...], n: int = 8
                  ) -> trimesh.Trimesh:
    """A watertight stack of n-gonal prisms circumscribing elliptic cross-sections."""
    ang = (np.arange(n) + 0.5) * 2 * np.pi / n
    verts: list[np.ndarray] = []
    faces: list[tuple[int, int, int]] = []
    rings: list[tuple[int, int]] = []  # (bottom ring start, top ring start)
    for z0, z1, a, b in segments:
        ring = np.stack([a * np.cos(ang), b * np.sin(ang)], axis=1) / np.cos(np.pi / n)
        start = sum(len(v) for v in verts)
        verts.append(np.column_stack([ring, np.full(n, z0)]))
        verts.append(np.column_stack([ring, np.full(n, z1)]))
        rings.append((start, start + n))

    def band(r0: int, r1: int) -> None:
        for k in range(n):
            k1 = (k + 1) % n
            faces.append((r0 + k, r0 + k1, r1 + k1))
            faces.append((r0 + k, r1 + k1, r1 + k))

    for bot, top in rings:
        band(bot, top)  # the prism's sides
    for (_, top), (bot, _) in zip(rings[:-1], rings[1:], strict=True):
        band(top, bot)  # the flat step between two segments
    v = np.vstack(verts)
    centre_lo = len(v)
    centre_hi = len(v) + 1
    v = np.vstack([v, [[0.0, 0.0, segments[0][0]], [0.0, 0.0, segments[-1][1]]]])
    b0, t1 = rings[0][0], rings[-1][1]
    for k in range(n):
        k1 = (k + 1) % n
        faces.append((centre_lo, b0 + k1, b0 + k))
        faces.append((centre_hi, t1 + k, t1 + k1))
    mesh = trimesh.Trimesh(vertices=v, faces=np.asarray(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


def main() -> None:
    person = stepped_prism(BODY)
    person.export(ASSETS / "person.stl")
    cabinet = trimesh.creation.box(bounds=[[3.28, 5.0, 0.0], [3.73, 6.2, 1.9]])
    cabinet.export(ASSETS / "office-cabinet.stl")
    for name, m in (("person", person), ("cabinet", cabinet)):
        print(f"{name}: {len(m.faces)} triangles, {len(m.facets)} facets, "
              f"extent {np.round(m.extents, 3).tolist()}, watertight {m.is_watertight}")


if __name__ == "__main__":
    main()
