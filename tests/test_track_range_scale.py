"""The tracker's online range scale (TrackOptions.range_scale), on foreign captures.

The captures come from :mod:`workbench.testing.foreign` (pyroomacoustics' image
sources), a room that matches the scene except for the sound speed, so the only
room-wide error is the one the range scale is for.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.match import Locator
from workbench.physics.air import speed_of_sound
from workbench.scene import load_scene
from workbench.testing import foreign
from workbench.track import Tracker, TrackOptions
from workbench.track.measure import LocatorMeasurer
from workbench.track.range_scale import RangeScale, RangeScaleOptions


def _radial(ups, path, base):
    """Mean error along the line of sight (m) of the updates' positions."""
    r = path - base
    r = r / np.linalg.norm(r, axis=1, keepdims=True)
    est = np.array([u.position_m for u in ups])
    return float(np.mean(np.sum((est - path) * r, axis=1)))


@pytest.fixture(scope="module")
def walk_0p3():
    """40 captures of a walk in a room whose sound speed is 0.3 % above the scene's."""
    scene = load_scene("dijk2003-office")
    c = float(speed_of_sound(scene.air.temperature_c))
    world = foreign.World.from_scene(scene, sound_speed_m_s=1.003 * c)
    rng = np.random.default_rng(41)
    path = foreign.walk(world, 40, 10.0, 0.8, rng)
    caps = [world.capture(x, snr_db=27.0, seed=rng) for x in path]
    return scene, path, caps


def test_the_range_scale_converges_on_a_walk_with_a_known_sound_speed_error(walk_0p3):
    scene, path, caps = walk_0p3
    base = np.asarray(scene.base_position_m, float)
    plain = Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(rate_hz=10.0))
    scaled = Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(rate_hz=10.0, range_scale=True))
    up_p = [plain.update(c, seq=k) for k, c in enumerate(caps)]
    up_s = [scaled.update(c, seq=k) for k, c in enumerate(caps)]
    rs = scaled.range_scale
    assert rs is not None and rs.n_profiles >= 30
    # the estimate: +0.3 % (the prior, the scene's +-1 C, is 0.17 % wide about 0)
    assert 0.002 < rs.offset < 0.004, rs.history
    assert abs(scaled.measurer.applied_range_scale() - rs.scale) < 2e-4
    # without it the ranges are short by about 0.3 % (1.5-2 cm at 5-7 m); with it the
    # last 20 captures' radial error is at most half of that (a third held on the kernels
    # before BASEBAND_FASTMATH; with them 0.36 of it: 0.80 against 2.22 cm)
    r_plain, r_scaled = _radial(up_p[20:], path[20:], base), _radial(up_s[20:], path[20:], base)
    assert r_plain < -0.01, r_plain
    assert abs(r_scaled) < abs(r_plain) / 2, (r_plain, r_scaled)
    assert all(u.status == "ok" for u in up_s)


def test_the_range_scale_stays_at_one_where_the_scene_is_right():
    scene = load_scene("dijk2003-office")
    world = foreign.World.from_scene(scene)
    rng = np.random.default_rng(42)
    path = foreign.walk(world, 30, 10.0, 0.8, rng)
    tr = Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(rate_hz=10.0, range_scale=True))
    for k, x in enumerate(path):
        tr.update(world.capture(x, snr_db=27.0, seed=rng), seq=k)
    assert tr.range_scale is not None and tr.range_scale.n_profiles >= 20
    assert abs(tr.range_scale.offset) < 0.0006, tr.range_scale.history


def test_a_profile_that_is_not_a_peak_is_skipped_and_a_peak_is_located():
    rs = RangeScale(prior_sd=1e-3, options=RangeScaleOptions(tempering=1.0))
    assert not rs.add(1.0, np.array([1.0, 1.2, 1.0]), k_eff=50.0)  # a trough
    assert not rs.add(1.0, np.array([1.0, np.nan, 1.0]), k_eff=50.0)
    # chi^2 = 0.5 + 1e5 (u - 0.0005)^2 sampled at u = -0.001, 0, 0.001: the peak at +0.05 %
    u = np.array([-0.001, 0.0, 0.001])
    assert rs.add(1.0, 0.5 + 1e5 * (u - 0.0005) ** 2, k_eff=50.0)
    h = 0.5 * 50.0 * 2e5  # the curvature of -(k/2) chi^2
    assert np.isclose(rs.offset, h * 0.0005 / (h + 1e6), rtol=1e-6)


def test_the_range_scale_needs_a_measurer_that_can_profile():
    class NoProfile:
        def base_position(self):
            return np.zeros(3)

    with pytest.raises(ParameterError):
        Tracker(NoProfile(), TrackOptions(range_scale=True))  # type: ignore[arg-type]
    with pytest.raises(ParameterError):
        TrackOptions(range_scale_options=RangeScaleOptions(step=0.0)).validated()
