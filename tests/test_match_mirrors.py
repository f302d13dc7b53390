"""Issue 14, item 17: mirror ambiguity beyond the vertical mid-planes."""

import numpy as np
import pytest

from workbench.match import LocateOptions, Locator
from workbench.match.evaluate import make_set
from workbench.match.modes import Mirror, mirror_images, mirror_planes
from workbench.match.schedule import RefineSchedule
from workbench.scene import Room


def _names(mirrors):
    return [m.name for m in mirrors]


def test_a_corner_base_station_has_the_corners_diagonal_plane():
    room = np.array([6.0, 5.0, 3.0])
    base = np.array([0.1, 0.1, 2.95])
    down_in = np.array([0.6, 0.6, -0.5])
    assert _names(mirror_planes(base, room, near_m=0.1, base_axis=down_in,
                                max_axis_deg=10.0)) == ["x - y = const"]
    # an axis the plane turns by 69 degrees rules it out; so does leaving diagonals out
    assert mirror_planes(base, room, near_m=0.1, base_axis=np.array([0.0, 0.8, -0.6]),
                         max_axis_deg=10.0) == []
    assert mirror_planes(base, room, near_m=0.1, diagonals=False) == []
    # the far corner (6, 5) lies on x - y = 1; the corners (6, 0) and (0, 5) on x + y = 6, 5
    assert _names(mirror_planes(np.array([5.9, 4.9, 2.9]), room, near_m=0.1)) == ["x - y = const"]
    assert _names(mirror_planes(np.array([5.9, 0.1, 2.9]), room, near_m=0.1)) == ["x + y = const"]
    assert _names(mirror_planes(np.array([0.1, 4.9, 2.9]), room, near_m=0.1)) == ["x + y = const"]
    assert mirror_planes(np.array([0.3, 1.0, 2.9]), room, near_m=0.1) == []


def test_mirror_images_keep_the_distance_to_the_base_station():
    """Every image is on the receiver's LoS sphere: the refinement's scans stay on it."""
    base = np.array([0.1, 0.13, 2.95])
    room = np.array([5.0, 5.0, 3.0])
    mirrors = mirror_planes(base, room, near_m=0.1)
    assert _names(mirrors) == ["x - y = const"]
    x = np.array([2.2, 1.3, 1.25])
    (img,) = mirror_images(x, mirrors, room_m=room, near_m=0.1)
    np.testing.assert_allclose(img, [1.3 + 0.1 - 0.13, 2.2 - 0.1 + 0.13, 1.25])
    assert np.linalg.norm(img - base) == pytest.approx(np.linalg.norm(x - base), abs=1e-12)


def test_square_room_centre_has_the_eight_symmetries_of_the_square():
    """Base station at the ceiling centre of a square room: the two mid-planes, the two
    diagonals, and their compositions (quarter and half turns): 7 besides the identity."""
    room = np.array([4.0, 4.0, 3.0])
    base = np.array([2.0, 2.0, 2.95])
    mirrors = mirror_planes(base, room, near_m=0.1, base_axis=np.array([0.0, 0.0, -1.0]),
                            max_axis_deg=10.0)
    assert len(mirrors) == 7
    x = np.array([2.9, 2.4, 1.2])
    imgs = mirror_images(x, mirrors, room_m=room, near_m=0.1)
    expected = {(4 - 2.9, 2.4), (2.9, 4 - 2.4), (2.4, 2.9), (4 - 2.4, 4 - 2.9),
                (4 - 2.9, 4 - 2.4), (4 - 2.4, 2.9), (2.4, 4 - 2.9)}
    assert {(round(a, 9), round(b, 9)) for a, b, _ in imgs} == \
        {(round(a, 9), round(b, 9)) for a, b in expected}


def test_mirror_composition():
    base = np.array([2.0, 3.0, 2.9])
    sx = Mirror((0, 1, 2), (-1.0, 1.0, 1.0), (4.0, 0.0, 0.0), "x")
    sd = Mirror((1, 0, 2), (1.0, 1.0, 1.0), (-1.0, 1.0, 0.0), "d")
    x = np.array([0.7, 1.9, 1.1])
    np.testing.assert_allclose(sx.then(sd).apply(x), sd.apply(sx.apply(x)))
    np.testing.assert_allclose(sd.apply(base), base)


def test_corner_base_station_truth_among_the_alternatives(office):
    """Regression (issue 14, item 17): base station at (0.1, 0.1, 2.95) in a 6 x 5 x 3 m
    room, pointing into it, receiver facing up. Capture 9 of make_set seed 77 was
    reported ``ambiguous`` 1.28 m off, at the image of the truth in the corner's
    diagonal plane x = y, and the truth was not among the alternatives (the nearest
    was 28 cm from it): the mirror search knew only vertical mid-planes."""
    scene = office.replace(room=Room(size_m=(6.0, 5.0, 3.0), reflection=office.room.reflection),
                           base_position_m=(0.1, 0.1, 2.95), base_axis=(0.6, 0.6, -0.5),
                           receiver_axis=(0.0, 0.0, 1.0))
    cap = make_set(scene, 10, seed=77)[9]
    res = Locator(scene).locate(cap)
    assert res.status == "ambiguous"
    cands = [res.position_m, *res.alternatives_m]
    image = cap.truth_m[[1, 0, 2]]
    assert min(np.linalg.norm(c - cap.truth_m) for c in cands) < 0.05
    assert min(np.linalg.norm(c - image) for c in cands) < 0.05
    # the mirror search of vertical mid-planes only (as before) misses it: the test
    # proves something (stage 9 off: its side test, on every capture by default, starts
    # from mirror images too and would find it by another road)
    old = LocateOptions(schedule=RefineSchedule(mirror_diagonals=False, mirror_axis_deg=180.0),
                        off_sphere=False)
    res_old = Locator(scene, old).locate(cap)
    assert min(np.linalg.norm(c - cap.truth_m)
               for c in [res_old.position_m, *res_old.alternatives_m]) > 0.1
