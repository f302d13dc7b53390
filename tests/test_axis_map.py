"""The match value over receiver axes (``workbench.match.axis_map``, issue 11's viewer map).

The capture comes from :mod:`workbench.testing.foreign` (a simulator that is not
ours), the paper's office, SNR 30 dB, the receiver axis tilted by exactly 20
degrees from the scene's in a direction drawn from seed 3111 (not used while
developing the map; the position is fixed by hand, away from the walls).
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.match import LocateResult, Locator
from workbench.match.axis_map import (
    angles_of_axes,
    axes_from_angles,
    axis_frame,
    match_over_axes,
    orientation_map,
)
from workbench.physics.orientation import angle_deg
from workbench.scene import Scene

foreign = pytest.importorskip("workbench.testing.foreign")


@pytest.fixture(scope="module")
def tilted_capture(office: Scene):
    rng = np.random.default_rng(3111)
    world = foreign.World.from_scene(office)
    axis = foreign.tilted(office.receiver_axis, 20.0, rng)
    return world.capture(np.array([2.2, 3.1, 1.3]), axis=axis, snr_db=30.0, seed=7)


@pytest.fixture(scope="module")
def located(office: Scene, tilted_capture) -> tuple[Locator, LocateResult]:
    loc = Locator(office.replace(receiver_axis_spread_deg=30.0))
    res = loc.locate(tilted_capture)
    assert res.status == "ok", res.message
    return loc, res


def test_frame_is_right_handed_and_angles_invert():
    rng = np.random.default_rng(5)
    for centre in ([0.0, -1.0, 0.0], [0.3, 0.2, -0.9], [0.0, 0.0, 1.0], rng.normal(size=3)):
        c, e_az, e_el = axis_frame(centre)
        m = np.stack([e_az, e_el, c])
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.cross(e_az, e_el), c, atol=1e-12)
        az = rng.uniform(-179, 179, 50)
        el = rng.uniform(-89, 89, 50)
        v = axes_from_angles(centre, az, el)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
        az2, el2 = angles_of_axes(centre, v)
        np.testing.assert_allclose(az2, az, atol=1e-9)
        np.testing.assert_allclose(el2, el, atol=1e-9)


def test_horizontal_centre_has_ordinary_azimuth_and_elevation():
    """About (0, -1, 0): +az turns the axis towards +x (counter-clockwise from above, like
    the match map's theta), +el lifts it towards +z."""
    np.testing.assert_allclose(axes_from_angles([0, -1, 0], 90.0, 0.0), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(axes_from_angles([0, -1, 0], 0.0, 90.0), [0, 0, 1], atol=1e-12)
    v = axes_from_angles([0, -1, 0], 30.0, 0.0)
    assert np.degrees(np.arctan2(v[1], v[0])) == pytest.approx(-90.0 + 30.0)


def test_vectorised_values_equal_one_score_call_per_axis(located):
    """match_over_axes against the slow reference: Locator.score, one axis at a time."""
    loc, res = located
    rng = np.random.default_rng(11)
    axes = axes_from_angles(loc.receiver_axis, rng.uniform(-40, 40, 25), rng.uniform(-40, 40, 25))
    fast = match_over_axes(loc, res, res.position_m, axes)
    slow = np.array([loc.score(res, res.position_m, receiver_axis=v) for v in axes])
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-12)
    assert np.ptp(slow) > 0.1  # the axes matter at all


def test_map_grid_values_are_those_of_its_axes(located):
    loc, res = located
    amap = orientation_map(loc, res, half_width_deg=30.0, n=7)
    assert amap.values.shape == (7, 7)
    np.testing.assert_allclose(amap.azimuth_deg, np.linspace(-30, 30, 7))
    axes = amap.axes()
    for i, j in [(0, 0), (3, 3), (6, 2), (1, 5)]:
        want = loc.score(res, res.position_m, receiver_axis=axes[i, j])
        assert amap.values[i, j] == pytest.approx(want, rel=1e-10, abs=1e-12)
    np.testing.assert_allclose(axes[3, 3], loc.receiver_axis, atol=1e-12)  # the centre


def test_map_maximum_is_at_the_true_axis(located, tilted_capture):
    """On the foreign capture tilted 20 degrees: the map's best cell is the true axis
    (within the grid's spacing plus the fit's error), and the scene's axis, 20 degrees
    off, is far worse."""
    loc, res = located
    amap = orientation_map(loc, res)  # default: the prior's cone (30 deg) and more
    assert amap.step_deg <= 2.0
    best = amap.best_axis()
    assert angle_deg(best, tilted_capture.axis) < 3.0, (best, tilted_capture.axis)
    assert angle_deg(best, res.axis) < 2.0
    centre = amap.values[amap.values.shape[0] // 2, amap.values.shape[1] // 2]
    assert np.nanmax(amap.values) - centre > 0.3  # -chi^2/K per sample: worse at the scene axis
    # the truth is inside the map, where the default extent puts it
    az, el = angles_of_axes(amap.centre, tilted_capture.axis)
    assert abs(az) < amap.azimuth_deg[-1] and abs(el) < amap.elevation_deg[-1]


def test_full_sphere_map_doubles_the_azimuth(located):
    loc, res = located
    amap = orientation_map(loc, res, half_width_deg=180.0, n=5)
    assert amap.values.shape == (5, 9)
    assert amap.elevation_deg[0] == -90.0 and amap.azimuth_deg[-1] == 180.0


def test_bad_requests_are_parameter_errors(located):
    loc, res = located
    with pytest.raises(ParameterError, match="half_width_deg"):
        orientation_map(loc, res, half_width_deg=0.0)
    with pytest.raises(ParameterError, match="n must be"):
        orientation_map(loc, res, n=2)
    with pytest.raises(ParameterError, match="no match context"):
        match_over_axes(loc, LocateResult(status="no_los"), [1, 1, 1], [[0, 0, 1]])
    with pytest.raises(ParameterError, match="no position"):
        orientation_map(loc, LocateResult(status="no_los"))
