"""The fast ray kernel against the direct float64 evaluation and a hand-computed ray."""

import math

import numpy as np
import pytest

from workbench.physics.air import absorption_db_per_m, speed_of_sound
from workbench.physics.beampattern import beampattern
from workbench.physics.rays import RayModel, arrivals


def test_line_of_sight_by_hand(office, office_model):
    rx = np.array([2.60, 1.70, 1.27])  # the paper's Fig. 2 position
    arr = arrivals(office, rx, model=office_model)
    tx = np.array(office.base_position_m)
    d = np.linalg.norm(rx - tx)
    assert d == pytest.approx(2.88, abs=0.005)  # "the true distance 2.88 m" (section 5.3)
    assert arr.order[0] == 0 and arr.distance_m[0] == pytest.approx(d)
    u = (rx - tx) / d
    th_t = math.acos(np.dot(office.base_axis, u))
    th_r = math.acos(np.dot(office.receiver_axis, -u))
    ka = 2 * math.pi * 40e3 / float(speed_of_sound(20.0)) * 0.005
    alpha = float(absorption_db_per_m(40e3, temperature_c=20.0, humidity_pct=50.0))
    a = float(beampattern(th_t, ka=ka) * beampattern(th_r, ka=ka)) / d * 10 ** (-alpha * d / 20)
    assert arr.amplitude[0] == pytest.approx(a, rel=1e-9)
    assert arr.delay_s[0] == pytest.approx(d / 343.2, rel=1e-9)


def test_reflection_factor_product_and_mirrored_axis(office):
    scene = office.replace(room=office.room.__class__(
        size_m=office.room.size_m, reflection=(0.9, 0.8, 0.7, 0.6, 0.5, 0.4)))
    rx = np.array([1.9, 3.1, 1.2])
    arr = arrivals(scene, rx)
    base = arrivals(office, rx)
    gam = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    np.testing.assert_allclose(arr.amplitude, base.amplitude * np.prod(gam ** base.wall_counts, axis=1),
                               rtol=1e-12)
    # ceiling image: the transmitter axis is mirrored in z, so cos_T uses (ax, ay, -az)
    i = next(i for i in range(len(base)) if tuple(base.wall_counts[i]) == (0, 0, 0, 0, 0, 1))
    u = (rx - base.image_m[i]) / base.distance_m[i]
    ax = np.array(office.base_axis) * [1, 1, -1]
    assert base.cos_tx[i] == pytest.approx(float(ax @ u))


def test_kernel_matches_direct_evaluation(office, office_model):
    rng = np.random.default_rng(7)
    rx = rng.uniform([0.05, 0.05, 0.05], np.array(office.room.size_m) - 0.05, size=(200, 3))
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    batch = office_model.rays(rx, receiver_axis=axes)
    assert batch.distance.dtype == np.float32 and batch.amplitude.shape == batch.distance.shape
    for p in range(0, 200, 7):
        arr = arrivals(office, rx[p], receiver_axis=axes[p], model=office_model)
        d = batch.distance[p]
        sel = d <= office_model.max_distance
        assert sel.sum() == len(arr)
        order = np.argsort(d[sel], kind="stable")
        np.testing.assert_allclose(d[sel][order], arr.distance_m, rtol=2e-6)
        np.testing.assert_allclose(batch.amplitude[p][sel][order], arr.amplitude,
                                   rtol=2e-4, atol=1e-7 * arr.amplitude.max())
        assert np.all(batch.amplitude[p][~sel] == 0)


def test_fixed_axis_equals_broadcast_axis(office_model):
    rx = np.array([[1.0, 2.0, 1.0], [3.0, 6.0, 0.5]])
    a = office_model.rays(rx)
    b = office_model.rays(rx, receiver_axis=np.tile(office_model.receiver_axis, (2, 1)))
    np.testing.assert_array_equal(a.amplitude, b.amplitude)


def test_max_distance_is_a_path_length_not_an_order(office):
    short = RayModel.build(office, max_distance=5.0)
    arr = arrivals(office, [1.0, 1.0, 1.0], model=short)
    assert arr.distance_m.max() <= 5.0
    long = arrivals(office, [1.0, 1.0, 1.0], max_distance=15.0)
    assert np.sum(long.distance_m <= 5.0) == len(arr)
    assert long.order.max() >= 4  # a 15 m path in this room reaches several reflections
