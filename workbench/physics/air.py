"""Sound in air: speed of sound and ISO 9613-1 atmospheric absorption.

The paper (section 3.2) models the drop of pressure with distance r as spherical
spreading ``1/r`` times absorption ``10**(-alpha*r/20)`` with alpha in dB/m from
ISO 9613-1 [11], and the time of flight with a temperature-dependent speed of
sound.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError

__all__ = ["speed_of_sound", "absorption_db_per_m", "T0_K", "P_REF_KPA"]

#: Reference temperature of ISO 9613-1, 20 deg C in kelvin.
T0_K = 293.15
#: Triple-point isotherm temperature used for the saturation vapour pressure.
T01_K = 273.16
#: Reference ambient pressure, kPa.
P_REF_KPA = 101.325


def _kelvin(temperature_c: ArrayLike) -> np.ndarray:
    t = np.asarray(temperature_c, dtype=float) + 273.15
    if np.any(t <= 0) or not np.all(np.isfinite(t)):
        raise ParameterError(f"temperature_c must be above absolute zero, got {temperature_c!r}")
    return t


def speed_of_sound(temperature_c: ArrayLike) -> np.ndarray:
    """Speed of sound in dry air, m/s.

    ``c = 343.2 * sqrt(T / 293.15)`` with T in kelvin, the form used by
    ISO 9613-1. No humidity correction is applied: at 20 deg C, 50 % RH the
    water vapour raises c by about 0.2 % (about 6 mm over 3 m); the locator
    estimates the effective sound speed from the capture rather than trusting
    the scene's humidity.

    Parameters
    ----------
    temperature_c : float or np.ndarray
        Air temperature in degrees Celsius.

    Returns
    -------
    c : np.ndarray [shape=temperature_c.shape]
        m/s.
    """
    return 343.2 * np.sqrt(_kelvin(temperature_c) / T0_K)


def absorption_db_per_m(
    frequency_hz: ArrayLike,
    *,
    temperature_c: ArrayLike = 20.0,
    humidity_pct: ArrayLike = 50.0,
    pressure_kpa: ArrayLike = P_REF_KPA,
) -> np.ndarray:
    """Pure-tone atmospheric absorption coefficient of ISO 9613-1:1993, dB/m.

    Implements equations (3) to (5) of the standard and its annex B for the
    molar concentration of water vapour::

        psat/pr = 10**(-6.8346 * (T01/T)**1.261 + 4.6151)
        h   = hr * (psat/pr) / (pa/pr)
        frO = pa/pr * (24 + 4.04e4 * h * (0.02 + h) / (0.391 + h))
        frN = pa/pr * (T/T0)**-0.5 * (9 + 280 * h * exp(-4.170 * ((T/T0)**(-1/3) - 1)))
        alpha = 8.686 * f**2 * (1.84e-11 * (pa/pr)**-1 * (T/T0)**0.5
                + (T/T0)**-2.5 * (0.01275 * exp(-2239.1/T) / (frO + f**2/frO)
                                  + 0.1068 * exp(-3352.0/T) / (frN + f**2/frN)))

    All arguments broadcast against each other.

    Parameters
    ----------
    frequency_hz : float or np.ndarray
        Frequency, Hz (> 0).
    temperature_c, humidity_pct, pressure_kpa : float or np.ndarray
        Air temperature (deg C), relative humidity (%, 0..100), ambient
        pressure (kPa).

    Returns
    -------
    alpha : np.ndarray
        Absorption in dB per metre (e.g. 1.32 dB/m at 40 kHz, 20 deg C, 50 %).
    """
    f = np.asarray(frequency_hz, dtype=float)
    if np.any(f <= 0):
        raise ParameterError(f"frequency_hz must be positive, got {frequency_hz!r}")
    t = _kelvin(temperature_c)
    hr = np.asarray(humidity_pct, dtype=float)
    if np.any((hr < 0) | (hr > 100)):
        raise ParameterError(f"humidity_pct must be in [0, 100], got {humidity_pct!r}")
    pa = np.asarray(pressure_kpa, dtype=float) / P_REF_KPA
    if np.any(pa <= 0):
        raise ParameterError(f"pressure_kpa must be positive, got {pressure_kpa!r}")

    psat = 10.0 ** (-6.8346 * (T01_K / t) ** 1.261 + 4.6151)
    h = hr * psat / pa
    fr_o = pa * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h))
    fr_n = pa * (t / T0_K) ** -0.5 * (
        9.0 + 280.0 * h * np.exp(-4.170 * ((t / T0_K) ** (-1.0 / 3.0) - 1.0))
    )
    f2 = f * f
    return 8.686 * f2 * (
        1.84e-11 / pa * (t / T0_K) ** 0.5
        + (t / T0_K) ** -2.5
        * (
            0.01275 * np.exp(-2239.1 / t) / (fr_o + f2 / fr_o)
            + 0.1068 * np.exp(-3352.0 / t) / (fr_n + f2 / fr_n)
        )
    )
