"""The transducer beampattern (paper eq. 1) at 0, 30, 60 and 90 degrees."""

import math

import numpy as np
import pytest

from workbench.physics.beampattern import (
    BeamSeries,
    beampattern,
    casing_damping,
    piston_directivity,
)


def j1_series(x: float) -> float:
    """J1 by its power series, independent of scipy."""
    return sum((-1) ** m * (x / 2) ** (2 * m + 1) / (math.factorial(m) * math.factorial(m + 1))
               for m in range(30))


def test_j1_series_against_table():
    # Abramowitz & Stegun table 9.1: J1(1) = 0.4400505857, J1(2) = 0.5767248078
    assert j1_series(1.0) == pytest.approx(0.4400505857, abs=1e-10)
    assert j1_series(2.0) == pytest.approx(0.5767248078, abs=1e-10)


@pytest.mark.parametrize("ka", [2.0, 3.66])
@pytest.mark.parametrize("deg", [0.0, 30.0, 60.0, 90.0])
def test_beampattern_at_angles(ka, deg):
    th = math.radians(deg)
    x = ka * math.sin(th)
    piston = 1.0 if x == 0 else 2 * j1_series(x) / x
    kd = 0.525 + 0.475 * math.cos(th)
    assert float(beampattern(th, ka=ka)) == pytest.approx(piston * kd, rel=1e-9)


def test_beampattern_hand_values_ka2():
    # ka = 2: at 30 deg x = 1, at 90 deg x = 2; tabulated J1 values.
    assert float(beampattern(0.0, ka=2.0)) == pytest.approx(1.0)
    assert float(beampattern(math.radians(30), ka=2.0)) == pytest.approx(
        2 * 0.4400505857 * (0.525 + 0.475 * math.sqrt(3) / 2), rel=1e-8)
    assert float(beampattern(math.radians(90), ka=2.0)) == pytest.approx(
        0.5767248078 * 0.525, rel=1e-8)


def test_casing_damping_endpoints():
    assert float(casing_damping(0.0)) == pytest.approx(1.0)
    assert float(casing_damping(math.pi / 2)) == pytest.approx(0.525)
    assert float(casing_damping(math.pi)) == pytest.approx(0.05)


def test_piston_is_even_and_unit_on_axis():
    th = np.linspace(-1.5, 1.5, 31)
    assert np.allclose(piston_directivity(th, ka=3.0), piston_directivity(-th, ka=3.0))
    assert float(piston_directivity(0.0, ka=3.0)) == 1.0


@pytest.mark.parametrize("ka", [0.5, 2.0, 3.66, 6.0])
def test_series_matches_bessel_over_all_angles(ka):
    th = np.linspace(0, np.pi, 2001)
    series = BeamSeries.build(ka=ka)
    assert np.max(np.abs(series(np.cos(th)) - beampattern(th, ka=ka))) < 1e-6
