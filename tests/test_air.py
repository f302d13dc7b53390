"""ISO 9613-1 absorption and the speed of sound against published reference values."""

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.physics.air import absorption_db_per_m, speed_of_sound

# (frequency Hz, temperature C, humidity %, alpha dB/m) from an independent
# implementation of ISO 9613-1; the last is the standard's own table (4.66 dB/km).
# The references are rounded to their last digit: agree within half a unit of it.
REFERENCE = [
    (40e3, 20.0, 50.0, 1.318, 0.0005),
    (40e3, 20.0, 40.0, 1.245, 0.0005),
    (40e3, 25.0, 50.0, 1.392, 0.0005),
    (40e3, 10.0, 70.0, 1.037, 0.0005),
    (1e3, 20.0, 50.0, 0.00466, 0.000005),
]


@pytest.mark.parametrize(("f", "t", "rh", "alpha", "half_unit"), REFERENCE)
def test_absorption_matches_reference(f, t, rh, alpha, half_unit):
    got = float(absorption_db_per_m(f, temperature_c=t, humidity_pct=rh))
    assert abs(got - alpha) <= half_unit


def test_absorption_broadcasts():
    f = np.array([[1e3], [40e3]])
    got = absorption_db_per_m(f, temperature_c=np.array([10.0, 20.0]), humidity_pct=50.0)
    assert got.shape == (2, 2)
    assert got[1, 1] == pytest.approx(1.318, rel=1e-3)


def test_absorption_rejects_bad_parameters():
    with pytest.raises(ParameterError, match="humidity"):
        absorption_db_per_m(40e3, humidity_pct=120.0)
    with pytest.raises(ParameterError, match="frequency"):
        absorption_db_per_m(0.0)


def test_speed_of_sound_iso_form():
    assert float(speed_of_sound(20.0)) == pytest.approx(343.2)
    # c grows as sqrt(T): 0 C -> 343.2 * sqrt(273.15 / 293.15)
    assert float(speed_of_sound(0.0)) == pytest.approx(331.29, abs=0.01)
    with pytest.raises(ParameterError):
        speed_of_sound(-300.0)
