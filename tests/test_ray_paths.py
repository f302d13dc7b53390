"""Every path with a blocked flag (workbench.physics.paths.ray_paths), for the viewer.

Checked two ways: the clear entries are exactly the ``rays`` listing
(:func:`workbench.physics.rays.arrivals`), and the blocked flag of every entry
agrees with a slow, direct test (tests/obstacle_reference.py: each path folded
into its polyline, each segment clipped against each box in plain Python and
tested against meshes with trimesh's ray queries). Plus hand-built cases: a
box on the LoS, a box on a leg of the table top's reflection.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from obstacle_reference import blocked as reference_blocked

from workbench.physics.images import reflection_paths
from workbench.physics.paths import path_polylines, ray_paths
from workbench.physics.rays import RayModel, arrivals
from workbench.scene import Scene, box_obstacle, load_scene


@pytest.fixture(scope="module")
def furnished() -> Scene:
    return load_scene("dijk2003-office-furnished")


def receivers(scene: Scene, n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    size = np.asarray(scene.room.size_m)
    out: list[np.ndarray] = []
    while len(out) < n:
        x = rng.uniform([0.1, 0.1, 0.1], size - 0.1)
        if scene.obstacle_at(x) is None:
            out.append(x)
    return out


def reference_flags(scene: Scene, paths) -> np.ndarray:
    """Blocked or not, per listed path, by the slow direct test of its polyline."""
    meshes = [trimesh.Trimesh(o.vertices, o.faces, process=False) if o.kind == "mesh" else None
              for o in scene.obstacles]
    polys = path_polylines(paths, np.arange(len(paths)))
    a = np.concatenate([p[:-1] for p in polys])
    b = np.concatenate([p[1:] for p in polys])
    owner = np.concatenate([np.full(len(p) - 1, i) for i, p in enumerate(polys)])
    hit = reference_blocked(scene, meshes, a, b)
    out = np.zeros(len(paths), dtype=bool)
    out[owner[hit]] = True
    return out


def test_clear_paths_are_the_rays_listing(furnished: Scene) -> None:
    model = RayModel.build(furnished)
    n_blocked = 0
    for x in receivers(furnished, 25, seed=11):
        p = ray_paths(furnished, x, model=model)
        a = arrivals(furnished, x, model=model)
        clear = ~p.blocked
        assert int(clear.sum()) == len(a)
        np.testing.assert_array_equal(p.distance_m[clear], a.distance_m)
        np.testing.assert_array_equal(p.amplitude[clear], a.amplitude)
        np.testing.assert_array_equal(p.image_m[clear], a.image_m)
        np.testing.assert_array_equal(p.order[clear], a.order)
        np.testing.assert_array_equal(p.obstacle[clear], a.obstacle)
        np.testing.assert_array_equal(p.wall_counts[clear], a.wall_counts)
        np.testing.assert_allclose(p.reflection_m[clear], a.reflection_m, equal_nan=True)
        assert np.all(np.diff(p.distance_m) >= 0)
        n_blocked += int(p.blocked.sum())
    assert n_blocked > 100  # the furniture does block paths: the comparison is not empty


@pytest.mark.parametrize("seed", [3, 4])
def test_blocked_flag_agrees_with_a_slow_segment_test(furnished: Scene, seed: int) -> None:
    model = RayModel.build(furnished)
    total = agree = 0
    n_blocked = 0
    for x in receivers(furnished, 12, seed=seed):
        p = ray_paths(furnished, x, model=model)
        ref = reference_flags(furnished, p)
        total += len(p)
        agree += int(np.sum(ref == p.blocked))
        n_blocked += int(ref.sum())
        np.testing.assert_array_equal(p.blocked, ref, err_msg=f"receiver {x.tolist()}")
    assert total == agree and n_blocked > 50


def test_wall_polylines_are_the_folded_image_paths(furnished: Scene) -> None:
    x = np.array([2.6, 1.7, 1.27])
    p = ray_paths(furnished, x)
    walls = np.flatnonzero(p.obstacle < 0)[:20]
    got = path_polylines(p, walls)
    want = reflection_paths(furnished.base_position_m, furnished.room.size_m, p.image_m[walls], x)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def test_a_box_on_the_los_blocks_it(furnished: Scene) -> None:
    x = np.array([2.6, 5.0, 1.2])
    s = np.asarray(furnished.base_position_m)
    mid = 0.5 * (s + x)
    scene = furnished.with_obstacles(box_obstacle("crate", mid - 0.1, mid + 0.1))
    p = ray_paths(scene, x)
    los = np.flatnonzero(p.order == 0)
    assert los.size == 1 and p.blocked[los[0]]
    assert p.distance_m[los[0]] == pytest.approx(float(np.linalg.norm(x - s)))
    assert not np.any(arrivals(scene, x).order == 0)
    assert not ray_paths(furnished, x).blocked[ray_paths(furnished, x).order == 0][0]


def test_a_box_on_a_leg_of_the_table_reflection_blocks_it(furnished: Scene) -> None:
    """The table top's reflection (a hand-computed point) listed clear, then blocked."""
    x = np.array([2.0, 3.9, 1.0])
    s = np.asarray(furnished.base_position_m)
    # the base station mirrored in the top's plane z = 0.76; the point where the
    # segment image -> receiver meets the plane
    image = np.array([s[0], s[1], 2 * 0.76 - s[2]])
    t = (0.76 - image[2]) / (x[2] - image[2])
    q = image + t * (x - image)

    def table_top(p):
        i = np.flatnonzero((p.obstacle == p.obstacle_names.index("table"))
                           & np.isclose(p.reflection_m[:, 2], 0.76))
        assert i.size == 1
        return i[0]

    p = ray_paths(furnished, x)
    k = table_top(p)
    np.testing.assert_allclose(p.reflection_m[k], q, atol=1e-9)
    np.testing.assert_allclose(p.distance_m[k], np.linalg.norm(x - image), atol=1e-9)
    assert not p.blocked[k]
    mid = 0.5 * (q + x)  # on the second leg, clear of the LoS
    scene = furnished.with_obstacles(box_obstacle("box", mid - 0.03, mid + 0.03))
    p2 = ray_paths(scene, x)
    k2 = table_top(p2)
    assert p2.blocked[k2] and p2.distance_m[k2] == pytest.approx(p.distance_m[k])
    assert p2.amplitude[k2] == pytest.approx(p.amplitude[k])  # the amplitude it would have
    assert not p2.blocked[p2.order == 0][0]
    a2 = arrivals(scene, x)
    assert not np.any(np.isclose(a2.distance_m, p.distance_m[k]) & (a2.obstacle >= 0))


def test_an_empty_room_blocks_nothing() -> None:
    scene = load_scene("dijk2003-office")
    x = np.array([2.6, 1.7, 1.27])
    p = ray_paths(scene, x)
    a = arrivals(scene, x)
    assert not p.blocked.any() and len(p) == len(a)
    np.testing.assert_array_equal(p.distance_m, a.distance_m)
