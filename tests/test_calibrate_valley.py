"""Self mode's joint profile of the temperature and the far walls (issue 10, round 5).

A higher sound speed is matched almost exactly by the geometry scaled about the base
station (``calibrate.along_valley``). Profiled one at a time - the temperature with the
walls held, then each wall with the temperature held - the profiles are a coordinate
descent in a narrow tilted valley and stop where the other left them (held-out walk
3201: the temperature 1.3 C low and Lx 10.9 mm short). ``calibrate._profile_valley``
profiles them together and takes the minimum of a quadratic surface through its design
(``calibrate.surface_vertex``).
"""

from __future__ import annotations

import numpy as np
import pytest
from calibration_walk import walk_captures

from workbench.study.calibrate import _valley_design, surface_vertex


def test_surface_vertex_finds_the_minimum_of_a_tilted_bowl():
    # a narrow valley tilted 45 degrees in (u0, u1), plus a third axis, with its minimum
    # off the centre; a small ripple on top (hand-built: the vertex is known)
    rng = np.random.default_rng(3)
    u = _valley_design(2)
    c0 = np.array([0.3, -0.4, 0.2])
    h = np.array([[10.0, -9.0, 0.0], [-9.0, 10.0, 0.0], [0.0, 0.0, 4.0]])
    d = u - c0
    costs = 0.5 * np.einsum("ni,ij,nj->n", d, h, d) + 7.0 + rng.normal(0, 0.01, len(u))
    v, cov, bowl = surface_vertex(u, costs)
    assert bowl
    np.testing.assert_allclose(v, c0, atol=0.02)
    sd = np.sqrt(np.diag(cov))
    assert np.all(sd > 0) and np.all(sd < 0.05)
    # exact without the ripple
    exact, _, _ = surface_vertex(u, 0.5 * np.einsum("ni,ij,nj->n", d, h, d))
    np.testing.assert_allclose(exact, c0, atol=1e-9)


def test_surface_vertex_says_when_the_costs_make_no_bowl():
    # a saddle (the valley's floor falls along one direction): no minimum to report
    u = _valley_design(1)
    costs = u[:, 1] ** 2 - u[:, 0] ** 2
    v, cov, bowl = surface_vertex(u, costs)
    assert not bowl
    assert np.all(np.isinf(cov))
    assert v.tolist() in u.tolist()  # the best design point


def test_valley_design_is_a_factorial_with_the_temperatures_half_steps():
    u = _valley_design(2)
    assert u.shape == (27 + 2, 3)
    assert {tuple(r) for r in u[-2:]} == {(-0.5, 0.0, 0.0), (0.5, 0.0, 0.0)}
    assert pytest.approx(u.mean(axis=0).tolist()) == [0.0, 0.0, 0.0]


#: Positions over the room at hand height (those of test_calibrate_size_profile.py).
POSITIONS = np.array([[2.6, 1.7, 1.27], [1.0, 3.0, 1.1], [3.0, 5.5, 1.5], [0.6, 6.8, 1.3],
                      [2.2, 4.2, 1.0], [1.6, 2.2, 1.45], [3.2, 3.6, 1.2], [1.2, 5.0, 1.35],
                      [2.9, 2.6, 1.3], [0.8, 4.4, 1.2]])


def _true_office(office):
    """Issue 10's mismatched office in this project's terms (the foreign world's truth)."""
    import dataclasses

    from workbench.scene import Room

    gam = list(office.room.reflection)
    gam[4] = 0.7
    w = office.with_air(temperature_c=21.5, humidity_pct=35.0)
    w = w.replace(room=Room(size_m=(3.74, 7.69, 2.975), reflection=tuple(gam)))
    return w.replace(transmitter=dataclasses.replace(office.transmitter, center_hz=40400.0),
                     receiver=dataclasses.replace(office.receiver, q=10.0))


def test_foreign_captures_hold_the_sound_speed_at_the_truth_along_the_valley(office):
    # The premise of the joint profile, on captures nobody here simulated: with the walls
    # on the valley through the truth and every capture's pose refitted, the data's chi^2
    # along the valley has its minimum at the true temperature (dev walks 2101 and 3201,
    # 24 captures each: 21.45-21.50 C, curvature 34-49 per C^2 in independent samples;
    # benchmarks/bench_calibrate_valley.py). The poses are first fitted 1.2 C away, so a
    # minimum at the truth is not where they were anchored.
    from workbench.study.calibrate import _fit_nuisances, _measured, _Problem, along_valley
    from workbench.study.objective import CalCapture
    from workbench.testing import mismatched_office
    from workbench.testing import tilted as f_tilted

    truth = _true_office(office)
    fw, rng = mismatched_office(), np.random.default_rng(11)
    caps = []
    for i, x in enumerate(POSITIONS):
        c = fw.capture(x, axis=f_tilted(office.receiver_axis, 6.0, rng), snr_db=24.0, seed=rng,
                       t0_s=(0.0, 200e-6))
        caps.append(CalCapture(samples=c.samples, t0_s=c.t0_s, seq=i))
    meas, predictor = _measured(truth, caps, POSITIONS)
    variables = [["temperature_c"], ["room.size_m.x"], ["room.size_m.y"], ["room.size_m.z"]]
    prob = _Problem(truth, caps, meas, POSITIONS, variables, True, predictor, None)
    prob.prior_weight = 0.0  # the data alone
    x = np.zeros(4 + 5 * len(caps))
    x[:4] = along_valley(prob, x[:4], 20.3)
    x = _fit_nuisances(prob, x, max_nfev=20)
    grid = np.arange(20.0, 23.01, 0.5)
    costs = []
    for t in grid:
        y = x.copy()
        y[:4] = along_valley(prob, x[:4], float(t))
        f = prob.data(_fit_nuisances(prob, y, max_nfev=10))
        costs.append(float(f @ f))
    a, b, _ = np.polyfit(grid, costs, 2)
    assert a > 0
    assert -b / (2 * a) == pytest.approx(21.5, abs=0.4)
    assert grid[int(np.argmin(costs))] == pytest.approx(21.5, abs=0.5)


def test_the_joint_profile_finds_the_temperature_in_the_valley(office):
    # What broke (held-out walk 3201): the temperature and the walls profiled one at a
    # time stopped on the valley's line 1.3 C low. From poses fitted with the stated room
    # (20 C, 3.73 x 7.70 m) in a world at 21.5 C, 3.74 x 7.69 m (this project's
    # simulator, 10 captures, dev seed 5): one joint profile (calibrate's round 0) puts
    # the temperature within 0.3 C (measured 21.58 C; one at a time gave 21.24 C).
    from workbench.scene import Room
    from workbench.study.calibrate import (
        _fit_nuisances,
        _measured,
        _Problem,
        _profile_valley,
        _pulse_width,
    )
    from workbench.study.objective import stated_chain

    world = office.with_air(temperature_c=21.5).replace(
        room=Room(size_m=(3.74, 7.69, 2.97), reflection=office.room.reflection))
    caps = walk_captures(world, POSITIONS, 5)
    meas, predictor = _measured(office, caps, POSITIONS)
    variables = [["temperature_c"], ["room.size_m.x"], ["room.size_m.y"]]
    prob = _Problem(office, caps, meas, POSITIONS, variables, True, predictor, None)
    prob.prior_weight = float(np.sqrt(_pulse_width(stated_chain(office))))
    x = _fit_nuisances(prob, np.zeros(3 + 5 * len(caps)), max_nfev=15)
    xj, vp = _profile_valley(prob, x, half_t=2.0, half_s=0.015)
    assert vp.bowl and vp.names == ["temperature_c", "room.size_m.x", "room.size_m.y"]
    got = prob.values(xj[:3])
    assert got["temperature_c"] == pytest.approx(21.5, abs=0.3)
    assert got["room.size_m.x"] == pytest.approx(3.74, abs=0.006)
    assert np.all(np.isfinite(vp.cov)) and vp.cov[0, 0] > 0
