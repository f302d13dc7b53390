"""The viewer's tracking drawings as plain arrays (workbench.app.tracking), no browser.

The ellipsoid is checked against direct computations that do not use its
eigen-decomposition: every vertex of the n-sigma mesh lies on the quadric
(x - c)^T P^-1 (x - c) = n^2, the mesh's second moment is P (an icosphere's
vertices have the isotropic second moment I/3 by its symmetry), and the extent
of the ellipsoid along any unit direction u is n sqrt(u^T P u) (the support
function of an ellipsoid). The trail is checked on hand-made cases.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from workbench.app import state
from workbench.app.tracking import (
    Trail,
    ellipsoid_axes,
    ellipsoid_mesh,
    ellipsoid_pose,
    predict_next,
    track_word,
    trail_segments,
)
from workbench.errors import ParameterError
from workbench.track import MotionModel, TrackUpdate

UNIT = state.unit_icosphere(2)


def random_cov(a: np.ndarray, scale: float) -> np.ndarray:
    """A symmetric positive definite (3, 3) from any (3, 3) matrix."""
    return scale**2 * (a @ a.T + 1e-3 * np.eye(3))


covs = arrays(np.float64, (3, 3), elements=st.floats(-1.0, 1.0)).map(
    lambda a: random_cov(a, 0.05))


@settings(max_examples=60, deadline=None)
@given(cov=covs, n_sigma=st.sampled_from([1.0, 2.0, 3.0]))
def test_every_vertex_lies_on_the_n_sigma_quadric(cov: np.ndarray, n_sigma: float) -> None:
    c = np.array([1.0, 2.0, 1.2])
    v, _ = ellipsoid_mesh(c, cov, n_sigma=n_sigma, unit=UNIT)
    d = v - c
    m2 = np.einsum("ij,ij->i", d, np.linalg.solve(cov, d.T).T)
    np.testing.assert_allclose(m2, n_sigma**2, rtol=1e-6)


@settings(max_examples=60, deadline=None)
@given(cov=covs)
def test_the_mesh_second_moment_is_the_covariance(cov: np.ndarray) -> None:
    v, _ = ellipsoid_mesh(np.zeros(3), cov, unit=UNIT)
    np.testing.assert_allclose(3.0 * (v.T @ v) / len(v), cov, atol=1e-9 * max(1.0, np.abs(cov).max()))


@settings(max_examples=60, deadline=None)
@given(cov=covs, u=arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)))
def test_the_extent_along_any_direction_is_sqrt_u_p_u(cov: np.ndarray, u: np.ndarray) -> None:
    if np.linalg.norm(u) < 1e-3:
        u = np.array([0.0, 0.0, 1.0])
    u = u / np.linalg.norm(u)
    radii, rot = ellipsoid_axes(cov)
    # the support function of {R diag(r) s : |s| = 1} along u is |diag(r) R^T u|
    np.testing.assert_allclose(np.linalg.norm(radii * (rot.T @ u)), np.sqrt(u @ cov @ u),
                               rtol=1e-9)


def test_the_principal_axes_are_the_square_roots_of_the_eigenvalues() -> None:
    """A covariance built from chosen axes: 1, 2 and 4 cm along a rotated frame."""
    rng = np.random.default_rng(7)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    sig = np.array([0.04, 0.01, 0.02])
    cov = q @ np.diag(sig**2) @ q.T
    radii, rot = ellipsoid_axes(cov)
    np.testing.assert_allclose(radii, np.sort(sig), rtol=1e-9)
    np.testing.assert_allclose(radii, np.sqrt(np.linalg.eigvalsh(cov)), rtol=1e-9)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    for k in range(3):  # each axis is an eigenvector: P r_k = lambda_k r_k
        np.testing.assert_allclose(cov @ rot[:, k], radii[k] ** 2 * rot[:, k], atol=1e-12)
    # the 3-sigma ellipsoid is three times as large
    np.testing.assert_allclose(ellipsoid_axes(cov, n_sigma=3.0)[0], 3 * np.sort(sig))


def test_the_pose_rotates_and_scales_a_unit_sphere_into_the_mesh() -> None:
    """wxyz and scale as the viewer assigns them to its node (rotation after scale) put
    every unit-sphere vertex where ellipsoid_mesh puts it."""
    rng = np.random.default_rng(3)
    cov = random_cov(rng.normal(size=(3, 3)), 0.03)
    wxyz, scale = ellipsoid_pose(cov)
    v, _ = UNIT
    moved = np.stack([state.quat_rotate(wxyz, scale * x) for x in v])
    mesh, _ = ellipsoid_mesh(np.zeros(3), cov, unit=UNIT)
    np.testing.assert_allclose(moved, mesh, atol=1e-12)


def test_the_tracker_six_by_six_covariance_uses_its_position_block() -> None:
    p = np.diag([4e-4, 1e-4, 9e-4, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(ellipsoid_axes(p)[0], [0.01, 0.02, 0.03])


def test_a_degenerate_covariance_stays_drawable() -> None:
    radii, _ = ellipsoid_axes(np.diag([1e-4, 0.0, -1e-18]))
    assert np.all(radii >= 0) and radii.max() == pytest.approx(0.01)
    _, scale = ellipsoid_pose(np.zeros((3, 3)))
    assert np.all(scale > 0)


@pytest.mark.parametrize("bad", [np.eye(2), np.full((3, 3), np.nan), np.zeros(3)])
def test_a_bad_covariance_is_a_parameter_error(bad: np.ndarray) -> None:
    with pytest.raises(ParameterError):
        ellipsoid_axes(bad)
    with pytest.raises(ParameterError):
        ellipsoid_axes(np.eye(3), n_sigma=0.0)


def test_trail_segments_join_consecutive_points_of_one_track() -> None:
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [5, 5, 5], [6, 5, 5]], float)
    seg, col = trail_segments(pts, [1, 1, 1, 2, 2])
    # 0-1, 1-2, then the jump to the new track is not drawn, 3-4
    np.testing.assert_array_equal(seg, [[pts[0], pts[1]], [pts[1], pts[2]], [pts[3], pts[4]]])
    assert col.shape == (3, 2, 3) and col.dtype == np.uint8
    # the newest end is the trail's colour, older ones fade towards white
    assert col[-1, 1].sum() < col[0, 0].sum()
    assert trail_segments(pts[:1])[0].shape == (0, 2, 3)
    assert trail_segments(np.zeros((0, 3)))[0].shape == (0, 2, 3)


def test_the_trail_keeps_the_last_n_and_resizes() -> None:
    t = Trail(3)
    for k in range(5):
        t.add([k, 0, 0], 0)
    pts, ids = t.arrays()
    np.testing.assert_array_equal(pts[:, 0], [2, 3, 4])
    t.resize(10)
    t.add([5, 0, 0], 1)
    assert len(t) == 4 and t.length == 10
    t.resize(2)
    np.testing.assert_array_equal(t.arrays()[0][:, 0], [4, 5])
    np.testing.assert_array_equal(t.arrays()[1], [0, 1])
    t.clear()
    assert len(t) == 0 and t.arrays()[0].shape == (0, 3)


def test_the_prediction_is_the_constant_velocity_step() -> None:
    x = predict_next([1.0, 2.0, 1.2], [0.8, -0.4, 0.0], 0.1, motion=MotionModel())
    np.testing.assert_allclose(x, [1.08, 1.96, 1.2])
    np.testing.assert_allclose(predict_next([1, 1, 1], [0, 0, 0], 5.0), [1, 1, 1])


def test_the_status_words() -> None:
    p = np.ones(3)
    ok = TrackUpdate(seq=1, status="ok", position_m=p)
    assert track_word(ok, had_track=True, new_track=False) == "tracked"
    assert track_word(ok, had_track=False, new_track=True) == "acquired"
    assert track_word(ok, had_track=True, new_track=True) == "re-acquired"
    coast = TrackUpdate(seq=1, status="coasted", position_m=p, coasted=True)
    assert track_word(coast, had_track=True, new_track=False) == "coasted"
    amb = TrackUpdate(seq=1, status="ambiguous", position_m=p)
    assert track_word(amb, had_track=True, new_track=False) == "ambiguous"
    none = TrackUpdate(seq=1, status="no_los")
    assert track_word(none, had_track=True, new_track=False) == "no track"


def test_switching_tracking_from_code_does_not_deadlock_on_the_checkbox_callback() -> None:
    """Regression: set_enabled assigns the checkbox, whose callback (run synchronously by
    viser) calls set_enabled again under the layer's lock."""
    import threading

    from workbench.app.tracking import TrackingLayer
    from workbench.app.viewer import Viewer
    from workbench.scene import load_scene

    v = Viewer(load_scene("dijk2003-office"), port=0)
    with v:
        tr = v.tracking
        assert tr is not None and tr.enabled
        th = threading.Thread(target=tr.set_enabled, args=(False,), daemon=True)
        th.start()
        th.join(10.0)
        assert not th.is_alive(), "set_enabled(False) deadlocked"
        assert not tr.enabled and tr.g_enabled.value is False
        tr.set_enabled(True)
        assert tr.enabled and tr.g_enabled.value is True
        assert isinstance(tr, TrackingLayer)
