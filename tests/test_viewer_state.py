"""The viewer's pure view-model functions (workbench.app.state), against hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.app import state
from workbench.errors import ParameterError
from workbench.physics.images import reflection_paths

SIZE = np.array([3.73, 7.70, 2.97])
BASE = np.array([0.95, 0.04, 2.95])


def test_room_edges_are_the_twelve_box_edges() -> None:
    e = state.room_edges([1.0, 2.0, 3.0])
    assert e.shape == (12, 2, 3)
    lengths = np.sort(np.linalg.norm(e[:, 1] - e[:, 0], axis=1))
    np.testing.assert_allclose(lengths, [1.0] * 4 + [2.0] * 4 + [3.0] * 4)
    # every corner of the box is the end of exactly three edges
    ends = {tuple(p) for p in e.reshape(-1, 3)}
    assert ends == {(x, y, z) for x in (0.0, 1.0) for y in (0.0, 2.0) for z in (0.0, 3.0)}
    counts = [np.sum(np.all(e.reshape(-1, 3) == c, axis=1)) for c in ends]
    assert counts == [3] * 8


def test_floor_quad_covers_the_floor_facing_up() -> None:
    v, f = state.floor_quad(SIZE)
    assert np.all(v[:, 2] == 0)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(n[:, 2] > 0)
    np.testing.assert_allclose(0.5 * n[:, 2].sum(), SIZE[0] * SIZE[1])


def test_colormap_ends_and_nan() -> None:
    c = state.colormap([0.0, 1.0, np.nan, 0.5])
    np.testing.assert_array_equal(c[0], [68, 1, 84])
    np.testing.assert_array_equal(c[1], [253, 231, 37])
    np.testing.assert_array_equal(c[2], state.GREY)
    np.testing.assert_array_equal(c[3], [33, 144, 141])
    assert state.colormap(np.ones(3)).shape == (3, 3)  # constant input: no division by zero
    np.testing.assert_array_equal(state.colormap([5.0], vmin=0.0, vmax=1.0)[0], [253, 231, 37])


def test_order_colors_and_size_classes() -> None:
    c = state.order_colors([0, 1, 1, 40])
    assert c.shape == (4, 3) and c.dtype == np.uint8
    assert np.array_equal(c[1], c[2]) and not np.array_equal(c[0], c[1])
    cls = state.size_classes([1.0, 0.5, 0.01, 1e-6, 0.0], n_classes=4, span_db=40.0)
    # 0 dB -> top class; -6 dB -> 3; -40 dB and below -> 0
    assert cls.tolist() == [3, 3, 0, 0, 0]
    assert state.size_classes([]).size == 0
    with pytest.raises(ParameterError):
        state.size_classes([1.0], n_classes=0)


@pytest.mark.parametrize("radius", [0.5, 2.0, 3.0, 6.0])
def test_los_sphere_lies_on_the_sphere_inside_the_room(radius: float) -> None:
    v, f = state.los_sphere(BASE, radius, SIZE, subdivisions=4)
    assert f.shape[1] == 3 and f.size > 0
    used = v[np.unique(f)]
    assert np.all(used >= -1e-9) and np.all(used <= SIZE + 1e-9)
    # icosphere vertices are on the sphere; cut vertices are on chords, just inside it
    r = np.linalg.norm(used - BASE, axis=1)
    assert np.all(r <= radius + 1e-9) and np.all(r >= radius * 0.99)


def test_los_sphere_outside_the_room_is_empty() -> None:
    v, f = state.los_sphere(BASE, 20.0, SIZE, subdivisions=2)
    assert v.shape == (0, 3) and f.shape == (0, 3)
    with pytest.raises(ParameterError):
        state.los_sphere(BASE, -1.0, SIZE)


def test_paint_sphere_takes_the_nearest_candidate_by_direction() -> None:
    c = np.zeros(3)
    cand = np.array([[1.0, 0, 0], [0, 2.0, 0]])  # distance from c does not matter
    verts = np.array([[5.0, 0.1, 0], [0.1, 1.0, 0], [0, 0, 1.0]])
    vals = state.paint_sphere(verts, c, cand, [10.0, 20.0], max_angle_rad=0.2)
    assert vals[0] == 10.0 and vals[1] == 20.0 and np.isnan(vals[2])
    with pytest.raises(ParameterError):
        state.paint_sphere(verts, c, cand, [1.0], max_angle_rad=0.2)


def test_mesh_glb_is_binary_gltf_with_colours() -> None:
    import trimesh

    v, f = state.los_sphere(BASE, 2.0, SIZE, subdivisions=2)
    data = state.mesh_glb(v, f, state.colormap(v[:, 2]))
    assert data[:4] == b"glTF"
    loaded = trimesh.load(trimesh.util.wrap_as_stream(data), file_type="glb", force="mesh")
    assert len(loaded.faces) == len(f)


def test_los_sphere_glb_has_no_reversed_duplicate_faces_and_an_unlit_matte_material() -> None:
    """Regression (issue 14 item 5): every triangle was written twice with reversed
    winding (the copies z-fight) and the GLB had no material (glTF's default is fully
    metallic: black without an environment map)."""
    import trimesh

    v, f = state.los_sphere(BASE, 2.0, SIZE, subdivisions=3)
    data = state.mesh_glb(v, f, state.colormap(v[:, 2]))
    loaded = trimesh.load(trimesh.util.wrap_as_stream(data), file_type="glb", force="mesh",
                          process=False)
    faces = np.asarray(loaded.faces)
    canon = {tuple(sorted(t)) for t in faces.tolist()}
    assert len(canon) == len(faces)  # no triangle twice, in either winding
    doc = state.glb_json(data)
    (mat,) = doc["materials"]
    assert mat["doubleSided"] is True
    assert mat["pbrMetallicRoughness"]["metallicFactor"] == 0.0
    assert mat["pbrMetallicRoughness"]["roughnessFactor"] == 1.0
    assert "KHR_materials_unlit" in mat["extensions"]
    assert "KHR_materials_unlit" in doc["extensionsUsed"]
    assert all(p["material"] == 0 for m in doc["meshes"] for p in m["primitives"])
    one = state.mesh_glb(v, f, state.colormap(v[:, 2]), double_sided=False)
    assert state.glb_json(one)["materials"][0]["doubleSided"] is False


def test_srgb_to_linear_matches_the_standard() -> None:
    lin = state.srgb_to_linear(np.array([[0, 10, 255], [128, 188, 255]], np.uint8))
    # IEC 61966-2-1 values: 10/255 is on the linear segment, 128 -> 0.2158, 188 -> 0.5029
    np.testing.assert_allclose(lin, [[0.0, 10 / 255 / 12.92, 1.0], [0.21586, 0.50289, 1.0]],
                               atol=1e-4)


def test_scale_values_rank_and_relative() -> None:
    m = np.array([-5.0, -1.0, np.nan, -3.0, -0.5])
    r, lo, hi, text = state.scale_values(m, "rank")
    np.testing.assert_allclose(r[[0, 3, 1, 4]], [0.0, 1 / 3, 2 / 3, 1.0])
    assert np.isnan(r[2]) and (lo, hi) == (0.0, 1.0) and "rank" in text
    rel, lo, hi, text = state.scale_values(m, "relative")
    np.testing.assert_allclose(rel[[0, 1, 3, 4]], [-4.5, -0.5, -2.5, 0.0])
    assert hi == 0.0 and lo == pytest.approx(np.percentile([-4.5, -0.5, -2.5, 0.0], 5))
    with pytest.raises(ParameterError):
        state.scale_values(m, "bogus")


def test_heatmap_grid_places_candidates_by_angle() -> None:
    step = 0.1
    theta = np.array([0.0, 0.0, 0.1, 0.2, 0.2])
    phi = np.array([1.0, 1.1, 1.0, 1.2, 1.2])
    match = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    grid, extent = state.heatmap_grid(theta, phi, match, step_rad=step)
    assert grid.shape == (3, 3)
    assert grid[0, 0] == 1.0 and grid[0, 1] == 2.0 and grid[1, 0] == 3.0
    assert grid[2, 2] == 5.0  # the maximum of the two in one cell
    assert np.isnan(grid[1, 1])
    assert extent == (1.0, 1.2, 0.0, 0.2)
    img = state.heatmap_image(grid, width=30, marks=[(0, 0, (255, 0, 0))])
    assert img.shape == (30, 30, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img[0, 0], [255, 0, 0])
    np.testing.assert_array_equal(img[15, 15], state.GREY)


def test_legend_runs_from_low_to_high() -> None:
    leg = state.legend_image(width=64, height=4)
    assert leg.shape == (4, 64, 3)
    np.testing.assert_array_equal(leg[0, 0], state.colormap([0.0], vmin=0, vmax=1)[0])
    np.testing.assert_array_equal(leg[0, -1], state.colormap([1.0], vmin=0, vmax=1)[0])


def test_select_and_strongest() -> None:
    d = np.array([1.0, 2.0, 3.0, 9.0])
    o = np.array([0, 1, 3, 1])
    m = state.select_arrivals(d, o, max_distance_m=5.0, max_order=2)
    assert m.tolist() == [True, True, False, False]
    idx = state.strongest([0.1, -0.5, 0.9, 0.3], [True, True, False, True], 2)
    assert idx.tolist() == [1, 3]


def test_path_segments_follow_the_reflection_paths() -> None:
    rx = np.array([2.6, 1.7, 1.27])
    images = np.array([BASE, [BASE[0], BASE[1], -BASE[2]], [-BASE[0], BASE[1], -BASE[2]]])
    lines = reflection_paths(BASE, SIZE, images, rx)
    pts, cols = state.path_segments(lines, state.order_colors([0, 1, 2]))
    assert pts.shape == (1 + 2 + 3, 2, 3) and cols.shape == pts.shape
    # consecutive segments of a path join up; the first starts at the base station
    np.testing.assert_allclose(pts[1, 0], BASE)
    np.testing.assert_allclose(pts[1, 1], pts[2, 0])
    np.testing.assert_allclose(pts[2, 1], rx)
    # the floor reflection point is on the floor
    assert abs(pts[1, 1, 2]) < 1e-9
    empty_pts, _ = state.path_segments([])
    assert empty_pts.shape == (1, 2, 3)


def test_pick_on_sphere_returns_the_first_hit_inside_the_room() -> None:
    c = np.array([1.0, 1.0, 1.0])
    p = state.pick_on_sphere([1.0, 1.0, 10.0], [0, 0, -1.0], c, 0.5, [2.0, 2.0, 2.0])
    np.testing.assert_allclose(p, [1.0, 1.0, 1.5])
    # the near hit is above the ceiling (z = 3 > 2): the far one is taken
    p = state.pick_on_sphere([1.0, 1.0, 10.0], [0, 0, -1.0], c, 2.0, [2.0, 2.0, 2.0])
    assert p is None
    p = state.pick_on_sphere([1.0, 1.0, 10.0], [0, 0, -1.0], [1.0, 1.0, 1.9], 1.5,
                             [2.0, 2.0, 2.0])
    np.testing.assert_allclose(p, [1.0, 1.0, 0.4])
    assert state.pick_on_sphere([5.0, 5.0, 5.0], [1.0, 0, 0], c, 0.5, [2, 2, 2]) is None


def test_nearest_index() -> None:
    assert state.nearest_index([1, 1, 1], [[0, 0, 0], [1, 1, 0.9], [5, 5, 5]]) == 1
    with pytest.raises(ParameterError):
        state.nearest_index([0, 0, 0], np.zeros((0, 3)))


unit = st.lists(st.floats(-1, 1, allow_nan=False), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=60, deadline=None)
@given(unit, unit)
def test_quat_from_vectors_rotates_a_onto_b(a: list[float], b: list[float]) -> None:
    q = state.quat_from_vectors(a, b)
    np.testing.assert_allclose(np.linalg.norm(q), 1.0)
    got = state.quat_rotate(q, np.asarray(a) / np.linalg.norm(a))
    np.testing.assert_allclose(got, np.asarray(b) / np.linalg.norm(b), atol=2e-6)


def test_quat_from_opposite_vectors() -> None:
    q = state.quat_from_vectors([1, 0, 0], [-1, 0, 0])
    np.testing.assert_allclose(state.quat_rotate(q, [1, 0, 0]), [-1, 0, 0], atol=1e-12)


def test_clamp_and_arrival_table() -> None:
    np.testing.assert_allclose(state.clamp_to_room([-1, 5, 9], SIZE, margin=0.1),
                               [0.1, 5, SIZE[2] - 0.1])
    md = state.arrival_table([1.0, 2.0], [0.5, 0.1], [0, 2],
                             [[0] * 6, [0, 0, 0, 0, 2, 0]], limit=1)
    assert "direct" in md and "1 more" in md
    assert "z0x2" in state.arrival_table([2.0], [0.1], [2], [[0, 0, 0, 0, 2, 0]])


def test_arrival_table_names_the_amplitude_unit() -> None:
    """Issue 14 item 10: the amplitude column had no unit."""
    assert "amplitude (re 1 m on axis)" in state.arrival_table([1.0], [0.5], [0], [[0] * 6])
