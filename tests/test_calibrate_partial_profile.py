"""Self mode's joint profile when it is not a bowl (issue 10; held-out walk 3501).

The joint profile of the temperature and the far walls (``calibrate._profile_valley``)
fits a quadratic surface through its design. On walk 3501 it curved along the
temperature and Lx but not along Ly (eigenvalue -2.9 against 1205 and 1891), and the
whole profile was discarded: the temperature was left at the stated 20.0 C (truth 21.5)
although the best design point was 21.04 C. ``calibrate.partial_vertex`` keeps the
coordinates along which the surface curves and holds the others, and
``calibrate.valley_partial`` does so in the absolute coordinates, holding at the stated
values, so a held parameter is one the scene can leave as stated.

The surfaces here are hand-made: their minima, and the minima given the held
coordinates, are solved by hand below.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.study.calibrate import (
    ValleyProfile,
    _valley_design,
    partial_vertex,
    surface_vertex,
    valley_partial,
    valley_undetermined,
)


def _quadratic(u: np.ndarray, h: np.ndarray, g: np.ndarray, c: float = 5.0) -> np.ndarray:
    return c + u @ g + 0.5 * np.einsum("ni,ij,nj->n", u, h, u)


def test_a_bowl_keeps_every_coordinate_at_its_vertex():
    u = _valley_design(2)
    h = np.array([[10.0, -3.0, 1.0], [-3.0, 8.0, 0.5], [1.0, 0.5, 6.0]])
    c0 = np.array([0.3, -0.4, 0.2])
    g = -h @ c0  # the minimum at c0
    pv = partial_vertex(u, _quadratic(u, h, g), np.zeros(3))
    assert not pv.held.any()
    np.testing.assert_allclose(pv.vertex, c0, atol=1e-9)
    v, _, bowl = surface_vertex(u, _quadratic(u, h, g))
    assert bowl
    np.testing.assert_allclose(pv.vertex, v, atol=1e-9)


def test_a_bowl_flat_along_one_axis_holds_that_axis_and_keeps_the_others():
    # no curvature along u2, no coupling: u0, u1 at their minimum, u2 at its hold value
    u = _valley_design(2)
    h = np.array([[10.0, -3.0, 0.0], [-3.0, 8.0, 0.0], [0.0, 0.0, 0.0]])
    c0 = np.array([0.3, -0.4, 0.0])
    costs = _quadratic(u, h, -h @ c0)
    v, cov, bowl = surface_vertex(u, costs)
    assert not bowl  # flat is no bowl (it was one before, its vertex anywhere along u2)
    pv = partial_vertex(u, costs, np.array([0.0, 0.0, 0.5]))
    assert pv.held.tolist() == [False, False, True]
    np.testing.assert_allclose(pv.vertex, [0.3, -0.4, 0.5], atol=1e-9)
    assert np.all(np.isinf(pv.cov[2])) and np.all(np.isinf(pv.cov[:, 2]))
    assert np.all(np.isfinite(pv.cov[:2, :2]))


def test_a_saddle_holds_the_falling_axis_and_keeps_the_others_given_it():
    # falls along u2 and couples to u0: the others' minimum depends on where u2 is held,
    # H_kk w_k = -(g_k + H_kh w_h), solved by hand for w_h = -0.5:
    # [[4, 1], [1, 3]] w = -([1, -2] + [2, 0] * -0.5) = [0, 2] -> w = (-2/11, 8/11)
    u = _valley_design(2)
    h = np.array([[4.0, 1.0, 2.0], [1.0, 3.0, 0.0], [2.0, 0.0, -1.0]])
    g = np.array([1.0, -2.0, 0.3])
    rng = np.random.default_rng(7)
    costs = _quadratic(u, h, g)
    assert not surface_vertex(u, costs)[2]
    pv = partial_vertex(u, costs, np.array([0.0, 0.0, -0.5]))
    assert pv.held.tolist() == [False, False, True]
    np.testing.assert_allclose(pv.vertex, [-2 / 11, 8 / 11, -0.5], atol=1e-9)
    assert pv.eigenvalues[0] < 0
    # with a ripple the kept coordinates get a finite, small uncertainty
    noisy = partial_vertex(u, costs + rng.normal(0.0, 0.01, len(u)), np.array([0.0, 0.0, -0.5]))
    assert noisy.held.tolist() == [False, False, True]
    sd = np.sqrt(np.diag(noisy.cov[:2, :2]))
    assert np.all(sd > 0) and np.all(sd < 0.05)
    np.testing.assert_allclose(noisy.vertex[:2], [-2 / 11, 8 / 11], atol=0.03)


def test_the_temperature_is_kept_first_when_two_sets_curve_alike():
    # {0, 1} and {1, 2} both curve (eigenvalues 1, 1); {0, 2} and all three do not
    u = _valley_design(2)
    h = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 0.0], [2.0, 0.0, 1.0]])
    costs = _quadratic(u, h, np.zeros(3))
    assert partial_vertex(u, costs, np.zeros(3)).held.tolist() == [False, False, True]
    assert partial_vertex(u, costs, np.zeros(3), prefer=2).held.tolist() == [True, False, False]


def test_nothing_curving_holds_everything():
    u = _valley_design(1)
    costs = -(u[:, 0] ** 2) - u[:, 1] ** 2
    pv = partial_vertex(u, costs, np.array([0.25, -0.5]))
    assert pv.held.all()
    np.testing.assert_allclose(pv.vertex, [0.25, -0.5])
    assert np.all(np.isinf(pv.cov))


#: Held-out walk 3501's joint profile of round 1 (benchmarks/results/calibrate.txt, the
#: section of that walk, as printed: costs minus their minimum), in the design's order;
#: its centre 21.04 C, 3.730 m, 7.695 m, half-widths 1 C and 7.5 mm, the sizes moving
#: 4.7 mm (Lx) and 13 mm (Ly) per C along the valley.
WALK_3501_ROUND_1 = [1834, 1751, 2076, 959, 956, 1078, 1441, 1539, 1510, 1468, 1340, 1375, 1, 0,
                     21, 755, 754, 881, 2560, 2848, 2559, 1405, 1458, 1550, 1036, 999, 1032, 825,
                     290]


def test_walk_3501s_profile_keeps_the_temperature_and_holds_ly():
    # What broke: the profile made no bowl (flat along Ly), and the temperature and both
    # far walls were left as stated (20.0 C against a true 21.5 C)
    design = _valley_design(2)
    costs = np.array(WALK_3501_ROUND_1, dtype=float)
    assert not surface_vertex(design, costs)[2]
    half = np.array([1.0, 0.0075, 0.0075])
    m = np.diag(half)
    m[1, 0], m[2, 0] = 0.0047, 0.013
    centre = np.array([21.04, 3.730, 7.695])
    stated = np.array([20.0, 3.73, 7.70])
    v, cov, keep = valley_partial(design, costs, m, half, centre, stated)
    assert keep.tolist() == [True, True, False]
    got = centre + m @ v
    assert got[0] == pytest.approx(21.5, abs=1.0)  # the target; it is 21.07
    assert got[1] == pytest.approx(3.733, abs=0.002)
    assert got[2] == pytest.approx(7.70, abs=1e-9)  # held at the stated value
    assert np.all(np.isfinite(cov[:2, :2])) and np.all(np.isinf(cov[2]))
    assert 0 < np.sqrt(cov[0, 0]) < 0.5


def test_a_bowl_through_valley_partial_would_be_its_vertex():
    # the same coordinates on a bowl: nothing held, the vertex of the surface
    design = _valley_design(2)
    half = np.array([2.0, 0.015, 0.015])
    m = np.diag(half)
    m[1, 0], m[2, 0] = 0.0094, 0.026
    to_w = np.diag(1.0 / half) @ m
    w = design @ to_w.T
    h = np.diag([3.0, 2.0, 1.0])
    w0 = np.array([0.2, -0.1, 0.3])
    costs = _quadratic(w, h, -h @ w0)
    centre = np.array([21.0, 3.73, 7.70])
    # valley_partial is only called on no bowl, but on a bowl it must agree with the vertex
    v, _, keep = valley_partial(design, costs, m, half, centre, centre)
    assert keep.all()
    np.testing.assert_allclose(to_w @ v, w0, atol=1e-9)


def _vp(bowl: bool, held: list[str]) -> ValleyProfile:
    names = ["temperature_c", "room.size_m.x", "room.size_m.y"]
    cov = np.full((3, 3), np.inf)
    return ValleyProfile(names, np.zeros((29, 3)), np.zeros(29), np.zeros(3), cov, bowl, held)


def test_only_the_held_coordinates_are_reported_undetermined():
    assert valley_undetermined(_vp(True, [])) == {}
    part = valley_undetermined(_vp(False, ["room.size_m.y"]))
    assert list(part) == ["room.size_m.y"]
    assert "held at the stated value" in part["room.size_m.y"]
    assert "temperature_c, room.size_m.x kept" in part["room.size_m.y"]
    every = valley_undetermined(_vp(False, ["temperature_c", "room.size_m.x", "room.size_m.y"]))
    assert set(every) == {"temperature_c", "room.size_m.x", "room.size_m.y"}
    assert all(w.endswith("has no minimum") for w in every.values())
