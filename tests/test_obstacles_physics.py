"""Obstacles in the ray model: hand-enumerated cases and the slow direct reference.

The reference (tests/obstacle_reference.py) folds every path into its polyline
and tests each segment with plain clipping (boxes) and trimesh's ray queries
(meshes); the model tests one unfolded segment per path in a compiled kernel.
"""

import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from obstacle_reference import reference_rays

from workbench.physics.air import absorption_db_per_m, speed_of_sound
from workbench.physics.beampattern import beampattern
from workbench.physics.rays import RayModel, arrivals
from workbench.scene import box_obstacle, load_scene, mesh_obstacle, person_obstacle


@pytest.fixture(scope="module")
def furnished():
    return load_scene("dijk2003-office-furnished")


@pytest.fixture(scope="module")
def furnished_model(furnished):
    return RayModel.build(furnished)


@pytest.fixture(scope="module")
def rotated_cabinet(tmp_path_factory, office):
    """The office with a cabinet mesh turned by 30 degrees (faces off the axes) and a person."""
    m = trimesh.creation.box(extents=[0.45, 1.2, 1.9])
    m.apply_transform(trimesh.transformations.rotation_matrix(math.radians(30), [0, 0, 1]))
    m.apply_translation([2.6, 5.0, 0.95])
    path = tmp_path_factory.mktemp("mesh") / "cabinet.obj"
    m.export(path)
    return office.with_obstacles(mesh_obstacle("cabinet", path, reflection=0.5),
                                 person_obstacle(1.2, 3.0), box_obstacle(
                                     "table", [1.4, 3.2, 0.72], [2.6, 4.0, 0.76], reflection=0.6))


def test_box_on_the_line_of_sight_blocks_it(office):
    s = np.array(office.base_position_m)
    rx = np.array([2.6, 1.7, 1.27])
    mid = 0.5 * (s + rx)
    scene = office.with_obstacles(box_obstacle("crate", mid - 0.1, mid + 0.1))
    empty, full = arrivals(office, rx), arrivals(scene, rx)
    assert empty.order[0] == 0
    assert 0 not in full.order.tolist()  # the LoS is gone ...
    assert len(full) < len(empty)  # ... with some reflections
    # the fast path agrees: the LoS column is zero
    batch = RayModel.build(scene).rays(rx[None])
    assert batch.amplitude[0, 0] == 0 and RayModel.build(office).rays(rx[None]).amplitude[0, 0] > 0


def test_top_face_reflection_at_the_mirror_point(office):
    """A table top at 0.76 m under the receiver: the reflection off it by hand; the floor echo blocked."""
    table = box_obstacle("table", [0.5, 0.5, 0.72], [1.5, 1.6, 0.76], reflection=0.6)
    scene = office.with_obstacles(table)
    s = np.array(office.base_position_m)
    rx = np.array([0.95, 1.5, 1.2])
    arr = arrivals(scene, rx)
    i = [k for k in range(len(arr)) if arr.obstacle[k] >= 0 and
         arr.obstacle_names[arr.obstacle[k]] == "table"]
    assert len(i) == 1  # only the top face sees both
    i = i[0]
    image = s * [1, 1, -1] + [0, 0, 2 * 0.76]
    d = float(np.linalg.norm(rx - image))
    assert arr.distance_m[i] == pytest.approx(d, rel=1e-12)
    assert d == pytest.approx(math.hypot(1.46, 2.95 - 0.76 + 1.2 - 0.76), rel=1e-12)
    t = (2.95 - 0.76) / (2.95 - 0.76 + 1.2 - 0.76)
    q = s + t * (rx - s) * [1, 1, 0] + [0, 0, 0.76 - s[2]]
    np.testing.assert_allclose(arr.reflection_m[i], q, atol=1e-12)
    ka = 2 * math.pi * 40e3 / float(speed_of_sound(20.0)) * 0.005
    alpha = float(absorption_db_per_m(40e3, temperature_c=20.0, humidity_pct=50.0))
    u1 = (q - s) / np.linalg.norm(q - s)
    u2 = (rx - q) / np.linalg.norm(rx - q)
    amp = (0.6 * beampattern(math.acos(office.base_axis @ u1), ka=ka)
           * beampattern(math.acos(-np.dot(office.receiver_axis, u2)), ka=ka) / d
           * 10 ** (-alpha * d / 20))
    assert arr.amplitude[i] == pytest.approx(float(amp), rel=1e-9)
    # the floor reflection lands under the table: its last leg crosses it
    floor = [k for k in range(len(arr)) if tuple(arr.wall_counts[k]) == (0, 0, 0, 0, 1, 0)]
    assert floor == []
    assert any(tuple(w) == (0, 0, 0, 0, 1, 0) for w in arrivals(office, rx).wall_counts)


def test_reflection_only_where_the_point_is_on_the_face(office):
    table = box_obstacle("table", [0.5, 0.5, 0.72], [1.5, 1.6, 0.76], reflection=0.6)
    scene = office.with_obstacles(table)
    arr = arrivals(scene, [3.5, 7.0, 1.2])  # far away: the mirror point misses the top
    assert not np.any(arr.obstacle >= 0)


def _compare(scene, model, rx):
    ref = reference_rays(scene, rx)
    arr = arrivals(scene, rx, model=model)
    assert len(arr) == len(ref), (rx, len(arr), len(ref))
    np.testing.assert_allclose(arr.distance_m, [r[0] for r in ref], rtol=1e-12)
    np.testing.assert_allclose(arr.amplitude, [r[1] for r in ref], rtol=1e-9)
    labels = [arr.obstacle_names[o] if o >= 0 else "walls" for o in arr.obstacle]
    # equal distances may swap places; compare as multisets per distance
    assert sorted(zip(np.round(arr.distance_m, 9), labels, strict=True)) == \
        sorted(zip(np.round([r[0] for r in ref], 9), [r[2] for r in ref], strict=True))
    return arr


def _random_receiver(scene, rng):
    size = np.asarray(scene.room.size_m)
    while True:
        x = rng.uniform(0.05, size - 0.05)
        if scene.obstacle_at(x) is None:
            return x


def test_furnished_office_against_the_slow_reference(furnished, furnished_model):
    rng = np.random.default_rng(1301)
    n_obstacle_refl = 0
    for _ in range(12):
        x = _random_receiver(furnished, rng)
        arr = _compare(furnished, furnished_model, x)
        n_obstacle_refl += int(np.sum(arr.obstacle >= 0))
    assert n_obstacle_refl > 0  # the sample exercised obstacle reflections


def test_meshes_off_the_axes_against_the_slow_reference(rotated_cabinet):
    model = RayModel.build(rotated_cabinet)
    assert model.obstacles is not None and len(model.obstacles.offset) > 6
    rng = np.random.default_rng(1302)
    names = set()
    placed = [np.array([1.2, 2.2, 1.1]), np.array([2.0, 4.2, 1.3])]  # before the person, the cabinet
    for x in placed + [_random_receiver(rotated_cabinet, rng) for _ in range(8)]:
        arr = _compare(rotated_cabinet, model, x)
        names |= {arr.obstacle_names[o] for o in arr.obstacle if o >= 0}
    assert {"cabinet", "person"} <= names


@settings(max_examples=15, deadline=None)
@given(st.floats(0.05, 3.68), st.floats(0.05, 7.65), st.floats(0.05, 2.0))
def test_property_random_receivers_match_the_reference(rotated_cabinet, x, y, z):
    rx = np.array([x, y, z])
    if rotated_cabinet.obstacle_at(rx) is not None:
        return
    _compare(rotated_cabinet, RayModel.build(rotated_cabinet), rx)


@pytest.mark.parametrize("which", ["furnished", "rotated_cabinet"])
def test_fast_kernel_matches_direct_evaluation(which, request):
    """RayModel.rays (float32, a region-culled copy list) against arrivals (float64)."""
    scene = request.getfixturevalue(which)
    rng = np.random.default_rng(1303)
    rx = np.array([_random_receiver(scene, rng) for _ in range(300)])
    rx[:, 2] = np.clip(rx[:, 2], 0.3, 2.0)
    rx = np.array([p for p in rx if scene.obstacle_at(p) is None])
    lo, hi = rx.min(axis=0), rx.max(axis=0)
    fast = RayModel.build(scene, region=(lo, hi))
    full = RayModel.build(scene)
    batch = fast.rays(rx)
    assert batch.amplitude.shape[1] == fast.n_sources > fast.n_images
    mismatch = 0
    for p in range(len(rx)):
        arr = arrivals(scene, rx[p], model=full)
        a = batch.amplitude[p]
        sel = a != 0
        mismatch += abs(int(sel.sum()) - len(arr))
        if sel.sum() != len(arr):
            continue
        order = np.argsort(batch.distance[p][sel], kind="stable")
        np.testing.assert_allclose(batch.distance[p][sel][order], arr.distance_m, rtol=2e-6)
        np.testing.assert_allclose(a[sel][order], arr.amplitude, rtol=2e-4,
                                   atol=1e-7 * arr.amplitude.max())
    # float32 may flip a path that grazes an edge within a few micrometres
    assert mismatch <= 2


def test_empty_room_model_is_unchanged(office, office_model):
    assert office_model.obstacles is None and office_model.n_sources == office_model.n_images
    arr = arrivals(office, [1.0, 2.0, 1.0], model=office_model)
    assert np.all(arr.obstacle == -1) and np.all(np.isnan(arr.reflection_m))
