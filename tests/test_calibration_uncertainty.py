"""Calibration's stated uncertainties: the jackknife and consider terms against closed forms and
brute-force refits, and a fit whose error the stated +- covers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.scene import Room
from workbench.study.calibrate import calibrate
from workbench.study.uncertainty import consider_shifts, jackknife_cov, project_out


def test_jackknife_of_a_mean_is_its_standard_error():
    # the delete-one jackknife of a mean is exactly s / sqrt(n) (closed form)
    x = np.random.default_rng(1).normal(3.0, 2.0, 25)
    est = x.mean()
    cov, h = jackknife_cov([np.ones((1, 1))] * x.size, [np.array([est - v]) for v in x])
    assert np.sqrt(cov[0, 0]) == pytest.approx(x.std(ddof=1) / np.sqrt(x.size), rel=1e-12)
    assert h[0, 0] == x.size


def _linear(seed, groups=12, k=6, m=3):
    rng = np.random.default_rng(seed)
    a = [rng.normal(size=(k, m)) for _ in range(groups)]
    y = [ai @ np.array([1.0, -2.0, 0.5]) + rng.normal(0, 1 + g % 3, k) for g, ai in enumerate(a)]
    p = np.array([0.0, 4.0, 0.25])  # prior precision about 0 on two of the three
    return a, y, p


def _solve(a, y, p, skip=None):
    rows = [ai for g, ai in enumerate(a) if g != skip] + [np.diag(np.sqrt(p))]
    rhs = [yi for g, yi in enumerate(y) if g != skip] + [np.zeros(3)]
    return np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]


@pytest.mark.parametrize("seed", [2, 3])
def test_linearised_jackknife_equals_delete_one_refits_for_linear_least_squares(seed):
    # slow direct reference: refit without each group; for a linear model one Gauss-Newton
    # step is exact, so the two agree to rounding; plus the prior's share H^-1 P H^-1
    a, y, p = _linear(seed)
    est = _solve(a, y, p)
    cov, h = jackknife_cov(a, [ai @ est - yi for ai, yi in zip(a, y, strict=True)],
                           prior_precision=p, prior_gradient=p * est)
    refits = np.array([_solve(a, y, p, skip=g) for g in range(len(a))])
    n = len(a)
    dev = refits - refits.mean(axis=0)
    h_inv = np.linalg.inv(h)
    np.testing.assert_allclose(cov, (n - 1) / n * dev.T @ dev + h_inv @ np.diag(p) @ h_inv,
                               rtol=1e-9, atol=1e-14)


def test_consider_shift_equals_a_refit_with_the_fixed_parameter_moved():
    a, y, p = _linear(4)
    c = [np.random.default_rng(5 + g).normal(size=6) for g in range(len(a))]  # d r / d phi
    est = _solve(a, y, p)
    _, h = jackknife_cov(a, [ai @ est - yi for ai, yi in zip(a, y, strict=True)],
                         prior_precision=p, prior_gradient=p * est)
    moved = _solve(a, [yi - ci for yi, ci in zip(y, c, strict=True)], p)  # r = A t - y + c
    np.testing.assert_allclose(consider_shifts(h, a, c), moved - est, rtol=1e-9, atol=1e-12)


def test_projecting_out_nuisances_is_the_schur_complement():
    # the globals' block of the joint inverse information = inverse of the projected one
    rng = np.random.default_rng(6)
    jg, jn = rng.normal(size=(30, 3)), rng.normal(size=(30, 4))
    joint = np.linalg.inv(np.hstack([jg, jn]).T @ np.hstack([jg, jn]))[:3, :3]
    (pg,) = project_out(jn, jg)
    np.testing.assert_allclose(np.linalg.inv(pg.T @ pg), joint, rtol=1e-9)


def test_stated_uncertainty_covers_an_error_from_a_parameter_held_fixed(office):
    # Regression (round 2): the stated +- were the noise's curvature alone, 6.6-44 times
    # smaller than the errors of self mode on foreign walks (benchmarks/results/
    # calibrate.txt). Here the cause is known: the receiver's Q is 10, the scene says 12,
    # and the fit holds it fixed; the timing the fit sees shifts and the temperature
    # with it. The stated +- must cover that error (|z| <= 3), and say where it comes
    # from; the noise alone does not.
    from test_calibrate import _captures

    world = office.with_air(temperature_c=21.5).replace(
        room=Room(size_m=(3.73, 7.69, 2.97), reflection=office.room.reflection),
        receiver=dataclasses.replace(office.receiver, q=10.0))
    res = calibrate(office, _captures(world, 3), mode="survey",
                    fit=["temperature_c", "room.size_m", "room.reflection.z0"])
    err = res.values["temperature_c"] - 21.5
    parts = res.sigma_parts["temperature_c"]
    assert abs(err) > 3 * parts["noise"], (err, parts)  # what broke: z beyond 3 on the noise
    assert abs(err) <= 3 * res.sigma["temperature_c"] < 3.0, (err, res.sigma)
    assert parts["fixed: transducers.receiver.q"] > parts["noise"]
    assert res.sigma["temperature_c"] >= parts["noise"]


def test_along_the_valley_only_the_priors_hold_the_temperature(office):
    # Self mode's stated +- lets only the priors hold the sound speed's valley (the data
    # hold it through second-order effects that a foreign world biases). Closed form:
    # with the data pinning every other direction, the rooms' 1 cm priors give
    # sigma_T = 1 cm / sqrt(sum_a (d(L_a - b_a)/dT)^2), about 0.72 C in the office
    # (docs/calibration.md: 4.7 and 13.0 mm per C for x and y).
    from workbench.study.calibrate import _Problem, along_valley, valley_free_cov
    from workbench.study.objective import speed

    variables = [["temperature_c"], ["room.size_m.x"], ["room.size_m.y"], ["room.size_m.z"]]
    prob = _Problem(office, [], [], np.zeros((0, 3)), variables, True, None, None)  # type: ignore[arg-type]
    v = along_valley(prob, np.zeros(4), office.air.temperature_c + 1.0)
    a = np.random.default_rng(7).normal(size=(40, 4)) * 1e3  # data: strong in every direction
    prior = np.array([0.0, 1.0, 1.0, 1.0])  # (1 cm / scale 1 cm)^-2; none on the temperature
    cov = valley_free_cov(a.T @ a, prior, v)
    ratio = speed(office.air.temperature_c + 1.0) / speed(office.air.temperature_c) - 1.0
    dl = (np.asarray(office.room.size_m) - np.asarray(office.base_position_m)) * ratio
    assert np.sqrt(cov[0, 0]) == pytest.approx(0.01 / np.sqrt(np.sum(dl**2)), rel=1e-3)
    assert np.sqrt(cov[0, 0]) == pytest.approx(0.72, abs=0.02)
    assert np.sqrt(np.linalg.inv(a.T @ a)[0, 0]) < 1e-3  # what the data alone would claim
