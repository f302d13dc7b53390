"""The viewer's obstacle functions (workbench.app.obstacles), without a browser."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh

from workbench.app.obstacles import (
    blocked_selection,
    clamp_translation,
    dash_segments,
    moved_scene,
    obstacle_mesh,
    translate_obstacle,
)
from workbench.physics.paths import ray_paths
from workbench.physics.rays import arrivals
from workbench.scene import Scene, box_obstacle, load_scene, person_obstacle


@pytest.fixture(scope="module")
def furnished() -> Scene:
    return load_scene("dijk2003-office-furnished")


def test_box_mesh_vertices_are_its_corners() -> None:
    ob = box_obstacle("crate", (0.5, 1.0, 0.0), (0.9, 1.6, 0.45))
    v, f = obstacle_mesh(ob)
    corners = {c for c in itertools.product((0.5, 0.9), (1.0, 1.6), (0.0, 0.45))}
    assert v.shape == (8, 3) and {tuple(p) for p in v.tolist()} == corners
    assert f.shape == (12, 3) and set(f.reshape(-1).tolist()) == set(range(8))
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.volume == pytest.approx(0.4 * 0.6 * 0.45)  # outward
    np.testing.assert_array_equal(v[f], ob.triangles())  # the model's own triangles


def test_a_mesh_obstacle_is_drawn_with_its_own_triangles(furnished: Scene) -> None:
    cab = next(o for o in furnished.obstacles if o.kind == "mesh")
    v, f = obstacle_mesh(cab)
    np.testing.assert_array_equal(v, cab.vertices)
    np.testing.assert_array_equal(f, cab.faces)


def test_a_moved_obstacle_is_the_obstacle_declared_there(furnished: Scene) -> None:
    """The model of the moved scene equals the model of a scene that declares the
    table at the new place (and the moved mesh keeps its planes)."""
    d = np.array([0.3, -0.6, 0.1])
    moved = moved_scene(furnished, "table", d)
    table = furnished.obstacles[0]
    assert furnished.obstacles[0].min_m == (1.4, 3.2, 0.72)  # frozen: the original stays
    assert moved.obstacles[1:] == furnished.obstacles[1:]
    np.testing.assert_allclose(moved.obstacles[0].min_m, np.add(table.min_m, d))
    declared = furnished.replace(obstacles=(
        box_obstacle("table", np.add(table.min_m, d), np.add(table.max_m, d), reflection=0.6),
        *furnished.obstacles[1:]))
    for x in ([2.0, 3.4, 1.2], [2.6, 1.7, 1.27], [1.0, 5.0, 0.5]):
        a, b = arrivals(moved, x), arrivals(declared, x)
        np.testing.assert_allclose(a.distance_m, b.distance_m, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.amplitude, b.amplitude, rtol=1e-12)
    person = person_obstacle(1.0, 2.0)
    p2 = translate_obstacle(person, (0.5, 0.25, 0.0))
    np.testing.assert_allclose(p2.vertices, person.vertices + [0.5, 0.25, 0.0])
    assert p2.planes is person.planes
    assert bool(p2.contains(np.array([1.5, 2.25, 1.0]))) and not bool(p2.contains([1.0, 2.0, 1.0]))
    with pytest.raises(KeyError):
        moved_scene(furnished, "sofa", d)


def test_moving_the_table_changes_its_paths(furnished: Scene) -> None:
    """Over the table the receiver hears its top (reflection point y = 3.52 m); with the
    table moved 1 m towards y = 0 that point is off the top: no top reflection."""
    x = np.array([2.0, 3.9, 1.0])

    def top_reflections(scene: Scene) -> np.ndarray:
        p = ray_paths(scene, x)
        on_top = (p.obstacle == p.obstacle_names.index("table")) & ~p.blocked
        return p.reflection_m[on_top & np.isclose(p.reflection_m[:, 2], 0.76)]

    assert len(top_reflections(furnished)) == 1
    assert len(top_reflections(moved_scene(furnished, "table", (0.0, -1.0, 0.0)))) == 0


def test_clamp_keeps_the_obstacle_in_the_room_and_the_receiver_out() -> None:
    room = np.array([3.73, 7.70, 2.97])
    table = box_obstacle("table", (1.4, 3.2, 0.72), (2.6, 4.0, 0.76))
    np.testing.assert_allclose(clamp_translation(table, (0.1, 0.2, 0.3), room), (0.1, 0.2, 0.3))
    np.testing.assert_allclose(clamp_translation(table, (5.0, -9.0, -1.0), room),
                               (3.73 - 2.6, -3.2, -0.72))
    np.testing.assert_allclose(clamp_translation(table, (0.0, 0.0, 9.0), room),
                               (0.0, 0.0, 2.97 - 0.76))
    rx = np.array([2.0, 3.6, 1.0])  # the top would hold it
    last = np.array([0.0, 0.0, 0.1])
    np.testing.assert_allclose(
        clamp_translation(table, (0.0, 0.0, 0.26), room, keep_out=(rx,), fallback_m=last), last)
    np.testing.assert_allclose(
        clamp_translation(table, (0.0, 0.0, 0.5), room, keep_out=(rx,), fallback_m=last),
        (0.0, 0.0, 0.5))
    base = np.array([0.95, 0.04, 2.95])
    np.testing.assert_allclose(clamp_translation(table, (-0.5, -3.2, 2.2), room,
                                                 keep_out=(base,)), (0.0, 0.0, 0.0))


def test_dashes_lie_on_the_path_and_cover_its_dash_fraction() -> None:
    poly = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 0.0]])
    seg = dash_segments([poly], dash_m=0.08, gap_m=0.06)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    assert np.all(lengths <= 0.08 + 1e-12) and np.all(lengths > 0)
    # every dash on one of the two segments: x = 0..1 on y = 0, or x = 1
    on_first = np.all(np.isclose(seg[:, :, 1], 0.0), axis=1)
    on_second = np.all(np.isclose(seg[:, :, 0], 1.0), axis=1)
    assert np.all(on_first | on_second)
    # 1 m: dashes at 0, 0.14, ..., 0.98 (the last cut at 1.0); 2 m likewise
    want = sum(min(0.08, total - k * 0.14) for total in (1.0, 2.0)
               for k in range(int(np.ceil(total / 0.14))))
    assert lengths.sum() == pytest.approx(want)
    assert dash_segments([]).shape == (1, 2, 3)


def test_blocked_selection_picks_blocked_paths_among_the_strongest(furnished: Scene) -> None:
    x = np.array([0.6, 2.4, 0.6])  # beside the shelf: it blocks strong paths
    p = ray_paths(furnished, x)
    sel = blocked_selection(p, max_distance_m=10.0, max_order=3, n=12)
    keep = np.flatnonzero((p.distance_m <= 10.0) & (p.order <= 3))
    strongest = keep[np.argsort(-np.abs(p.amplitude[keep]), kind="stable")][:12]
    np.testing.assert_array_equal(sel, strongest[p.blocked[strongest]])
    assert sel.size >= 1 and np.all(p.blocked[sel])
    assert blocked_selection(p, max_distance_m=10.0, max_order=3, n=0).size == 0


def test_the_arrival_table_names_an_obstacle_reflection(furnished: Scene) -> None:
    """An obstacle reflection has no wall counts: it was listed as "direct"."""
    from workbench.app.state import arrival_table

    a = arrivals(furnished, [2.0, 3.9, 1.0])
    labels = [a.obstacle_names[o] if o >= 0 else "" for o in a.obstacle]
    table = arrival_table(a.distance_m, a.amplitude, a.order, a.wall_counts, limit=len(a),
                          labels=labels)
    rows = table.splitlines()[2:]
    assert sum(r.endswith("| direct |") for r in rows) == 1  # the LoS only
    assert sum(r.endswith("| table |") for r in rows) == int(np.sum(
        a.obstacle == a.obstacle_names.index("table")))
