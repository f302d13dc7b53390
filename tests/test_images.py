"""Image sources of a box, against hand-enumerated images and a slow recursive mirror."""


import numpy as np
import pytest

from workbench.physics.images import image_sources_for_box, reflection_paths

ROOM = np.array([2.0, 3.0, 4.0])
SRC = np.array([0.5, 1.0, 1.5])


def as_set(pos, counts):
    return {(tuple(np.round(p, 9)), tuple(int(c) for c in k)) for p, k in zip(pos, counts, strict=True)}


def test_first_order_images_hand_enumerated():
    imgs = image_sources_for_box(SRC, ROOM, max_distance=50.0)
    first = imgs.order == 1
    got = as_set(imgs.positions[first], imgs.wall_counts[first])
    expected = {
        ((-0.5, 1.0, 1.5), (1, 0, 0, 0, 0, 0)),  # x = 0 wall
        ((3.5, 1.0, 1.5), (0, 1, 0, 0, 0, 0)),  # x = 2
        ((0.5, -1.0, 1.5), (0, 0, 1, 0, 0, 0)),  # y = 0
        ((0.5, 5.0, 1.5), (0, 0, 0, 1, 0, 0)),  # y = 3
        ((0.5, 1.0, -1.5), (0, 0, 0, 0, 1, 0)),  # floor
        ((0.5, 1.0, 6.5), (0, 0, 0, 0, 0, 1)),  # ceiling
    }
    assert got == expected
    assert tuple(imgs.positions[0]) == tuple(SRC) and imgs.order[0] == 0


def mirror(p, axis, wall):
    q = p.copy()
    q[axis] = 2 * wall - q[axis]
    return q


def slow_images(max_order):
    """Recursive mirroring in the six walls of the room.

    Each sequence of walls is one reflection path; its image is the source
    mirrored in each wall of the sequence in turn. Along one axis the walls a
    path meets must alternate (between two x reflections the ray crosses the
    room in x), which is the only rule.
    """
    found = {(tuple(SRC), (0,) * 6)}
    frontier = [(SRC.copy(), np.zeros(6, int), (-1, -1, -1))]
    for _ in range(max_order):
        nxt = []
        for p, counts, last in frontier:
            for w in range(6):
                axis, side = divmod(w, 2)
                if last[axis] == side:
                    continue
                q = mirror(p, axis, side * ROOM[axis])
                c = counts.copy()
                c[w] += 1
                found.add((tuple(np.round(q, 9)), tuple(int(v) for v in c)))
                nxt.append((q, c, tuple(side if k == axis else last[k] for k in range(3))))
        frontier = nxt
    return found


def test_images_match_recursive_mirroring_up_to_order_3():
    imgs = image_sources_for_box(SRC, ROOM, max_distance=60.0)
    low = imgs.order <= 3
    got = as_set(imgs.positions[low], imgs.wall_counts[low])
    slow = {(tuple(float(v) for v in np.round(p, 9)), c) for p, c in slow_images(3)}
    got = {(tuple(float(v) for v in p), c) for p, c in got}
    assert got == slow
    # images per order n >= 1 in a box: 4n^2 + 2 (6, 18, 38)
    assert len(slow) == 1 + 6 + 18 + 38


def test_order_counts_are_reflections_per_axis_parity():
    imgs = image_sources_for_box(SRC, ROOM, max_distance=30.0)
    odd = (imgs.wall_counts[:, 0::2] + imgs.wall_counts[:, 1::2]) % 2 == 1
    assert np.array_equal(imgs.mirror == -1, odd)


def test_max_distance_prunes_by_distance_to_region():
    imgs = image_sources_for_box(SRC, ROOM, max_distance=5.0)
    lo, hi = np.zeros(3), ROOM
    gap = np.maximum(np.maximum(lo - imgs.positions, imgs.positions - hi), 0)
    assert np.all(np.linalg.norm(gap, axis=1) <= 5.0 + 1e-12)
    # and nothing within reach is missing: compare with a much larger search
    big = image_sources_for_box(SRC, ROOM, max_distance=40.0)
    gap_b = np.maximum(np.maximum(lo - big.positions, big.positions - hi), 0)
    assert (np.linalg.norm(gap_b, axis=1) <= 5.0).sum() == len(imgs)


def test_reflection_paths_touch_walls_and_have_the_image_distance():
    rx = np.array([1.37, 2.21, 0.73])  # generic: no path passes exactly through an edge
    imgs = image_sources_for_box(SRC, ROOM, max_distance=12.0)
    paths = reflection_paths(SRC, ROOM, imgs.positions, rx)
    for img, counts, path in zip(imgs.positions, imgs.wall_counts, paths, strict=True):
        assert path.shape == (counts.sum() + 2, 3)
        assert np.allclose(path[0], SRC) and np.allclose(path[-1], rx)
        length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
        assert length == pytest.approx(np.linalg.norm(rx - img), rel=1e-9)
        inner = path[1:-1]
        on_wall = np.isclose(inner, 0.0, atol=1e-9) | np.isclose(inner, ROOM, atol=1e-9)
        assert np.all(on_wall.any(axis=1))
        # each wall is met as often as the image's count says
        hits = np.zeros(6, int)
        for p in inner:
            for axis in range(3):
                if np.isclose(p[axis], 0.0, atol=1e-9):
                    hits[2 * axis] += 1
                elif np.isclose(p[axis], ROOM[axis], atol=1e-9):
                    hits[2 * axis + 1] += 1
        assert np.array_equal(hits, counts)
