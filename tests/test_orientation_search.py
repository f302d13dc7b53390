"""The axis prior and the axis searches of match/orientation.py, on hand-made landscapes.

The landscapes are closed-form functions of the axis (a von Mises-Fisher-like
log-likelihood about a known best axis), so the right answers are known
exactly: the searches must find the best axis, respect the prior, and the
curvature must give back the landscape's own width.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.match.orientation import (
    AxisPrior,
    axis_hypotheses,
    axis_uncertainty,
    best_axis,
    refine_axis,
)
from workbench.physics.orientation import angle_deg, random_axis_in_cone, tilt

CENTRE = np.array([0.0, -1.0, 0.0])


def landscape(best: np.ndarray, width_deg: float, k_eff: float):
    """Per-sample match values whose total chi^2 is (angle to best / width)^2."""

    def score(axes: np.ndarray) -> np.ndarray:
        ang = np.asarray(angle_deg(axes, best))
        return -((ang / width_deg) ** 2) / k_eff

    return score


def test_cone_prior_is_flat_inside_and_walled_outside():
    p = AxisPrior.cone(CENTRE, 30.0)
    inside = tilt(CENTRE, np.array([0.0, 10.0, 29.9]), np.zeros(3))
    assert np.all(p.penalty(inside) == 0.0)
    assert p.penalty(tilt(CENTRE, 34.0, 0.3)) == pytest.approx(4.0, rel=1e-6)  # 2 walls of 2 deg
    assert AxisPrior.cone(CENTRE, 0.0).fixed and not p.fixed


def test_imu_prior_is_gaussian_in_angle():
    p = AxisPrior.imu(CENTRE, 5.0)
    assert p.penalty(tilt(CENTRE, 10.0, 1.0)) == pytest.approx(4.0, rel=1e-6)
    assert p.reach_deg == 15.0 and p.source == "imu"
    assert AxisPrior.imu(CENTRE, 0.0).sigma_deg == 1.0  # never tighter than 1 degree


@pytest.mark.parametrize(("spread", "step"), [(30.0, 6.0), (30.0, 45.0), (180.0, 10.0),
                                              (180.0, 45.0), (90.0, 20.0)])
def test_hypotheses_cover_the_cone(spread, step):
    p = AxisPrior.cone(CENTRE, spread)
    h = axis_hypotheses(p, step)
    assert np.allclose(np.linalg.norm(h, axis=1), 1.0)
    assert np.max(angle_deg(h, CENTRE)) <= spread + 1e-9
    # every axis of the cone is within about a step of a hypothesis
    probe = random_axis_in_cone(CENTRE, spread, np.random.default_rng(0), size=3000)
    nearest = np.degrees(np.arccos(np.clip(probe @ h.T, -1, 1))).min(axis=1)
    assert nearest.max() <= step


@pytest.mark.parametrize("seed", range(4))
def test_cover_then_local_search_finds_the_best_axis(seed):
    rng = np.random.default_rng(seed)
    truth = random_axis_in_cone(CENTRE, 28.0, rng)
    k_eff = 400.0
    score = landscape(truth, 3.0, k_eff)
    prior = AxisPrior.cone(CENTRE, 30.0)
    v, _ = best_axis(score, prior, k_eff, step_deg=6.0)
    assert angle_deg(v, truth) < 6.0
    v, val = refine_axis(score, prior, v, k_eff, h_deg=3.0, h_min_deg=0.05)
    assert angle_deg(v, truth) < 0.2
    assert val == pytest.approx(float(score(v[None])[0]), abs=1e-12)


def test_prior_holds_the_search_to_its_cone():
    """A landscape whose best axis is 60 deg off: the cone's wall stops the search near 30."""
    truth = tilt(CENTRE, 60.0, 0.0)
    k_eff = 400.0
    score = landscape(truth, 20.0, k_eff)
    prior = AxisPrior.cone(CENTRE, 30.0)
    v, _ = best_axis(score, prior, k_eff, step_deg=6.0)
    v, _ = refine_axis(score, prior, v, k_eff)
    assert 30.0 <= angle_deg(v, CENTRE) < 34.0


@pytest.mark.parametrize("width", [1.5, 4.0])
def test_uncertainty_is_the_landscape_width(width):
    """chi^2 = (angle / w)^2: curvature 2 / w^2 along each of two directions, so each
    angle has variance w^2 and the RMS 2-D angle error is w sqrt(2)."""
    truth = tilt(CENTRE, 10.0, 2.0)
    k_eff = 500.0
    err = axis_uncertainty(landscape(truth, width, k_eff), AxisPrior.cone(CENTRE, 30.0), truth,
                           k_eff, h_deg=0.5)
    assert err == pytest.approx(width * math.sqrt(2.0), rel=0.02)
    # a prior that is tighter than the data dominates
    tight = axis_uncertainty(landscape(truth, width, k_eff), AxisPrior.imu(truth, 1.0), truth,
                             k_eff, h_deg=0.5)
    expect = math.sqrt(2.0) / math.sqrt(1 / width**2 + 1.0)
    assert tight == pytest.approx(expect, rel=0.02)
