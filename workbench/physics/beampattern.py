"""Transducer beampatterns: an ideal circular piston damped by its casing (paper section 3.1).

The normalised beampattern of the paper is

    D_N(theta) = 2 J1(ka sin theta) / (ka sin theta) * K_d(theta),
    K_d(theta) = 0.525 + 0.475 cos theta                       (eq. 1)

with k = 2 pi f / c the wavenumber at the carrier and a the piston radius.
D_N(0) = 1. The piston term is the baffled-piston far field; behind the
transducer (theta > 90 deg) the paper's casing factor is used as it stands, so
D_N(180 deg) = 0.05: the casing, not a baffle, shields the back. The piston term
keeps its sign (beyond the first null at ka sin theta = 3.83 a side lobe has
inverted phase); for the shipped 5 mm pistons at 40 kHz ka = 3.66 and there is
no null.

For the hot path the pattern is evaluated as its power series in
sin^2 theta (:class:`BeamSeries`): a dozen multiply-adds per ray instead of a
Bessel call, and faster than a table lookup, whose gathers cost more than the
arithmetic (measured: 13.5 ms against 24 ms for 13,000 x 296 rays).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import j1

from ..errors import ParameterError

__all__ = ["piston_directivity", "casing_damping", "beampattern", "BeamSeries", "ka_of"]


def piston_directivity(theta: ArrayLike, *, ka: float) -> np.ndarray:
    """Far-field directivity 2 J1(ka sin theta) / (ka sin theta) of a circular piston.

    theta : angle from the axis, radians (any shape). ka : wavenumber x radius.
    Returns an array of theta's shape, 1 on the axis.
    """
    if not ka > 0:
        raise ParameterError(f"ka must be positive, got {ka!r}")
    x = ka * np.sin(np.asarray(theta, dtype=float))
    small = np.abs(x) < 1e-8
    safe = np.where(small, 1.0, x)
    return np.where(small, 1.0 - x * x / 8.0, 2.0 * j1(safe) / safe)


def casing_damping(theta: ArrayLike) -> np.ndarray:
    """The paper's empirical casing damping K_d = 0.525 + 0.475 cos theta (eq. 1)."""
    return 0.525 + 0.475 * np.cos(np.asarray(theta, dtype=float))


def beampattern(theta: ArrayLike, *, ka: float) -> np.ndarray:
    """Normalised beampattern D_N(theta) = piston x casing (section 3.1, eq. 1)."""
    return piston_directivity(theta, ka=ka) * casing_damping(theta)


def ka_of(*, radius_m: float, frequency_hz: float, speed_m_s: float) -> float:
    """ka for a piston of radius ``radius_m`` at ``frequency_hz`` in air of ``speed_m_s``."""
    return 2.0 * np.pi * frequency_hz / speed_m_s * radius_m


@dataclass(frozen=True)
class BeamSeries:
    """D_N as a polynomial in cos theta, for the hot path.

    2 J1(x) / x = sum_m (-1)^m (x/2)^(2m) / (m! (m+1)!) with x = ka sin theta,
    so the piston term is a polynomial in sin^2 theta = 1 - cos^2 theta and the
    whole pattern is that polynomial times K_d = 0.525 + 0.475 cos theta
    (eq. 1). :meth:`build` keeps terms down to ``tol``; for ka <= 4 that is
    a dozen coefficients, evaluated by Horner's rule in a few fused
    multiply-adds per ray and exact to float32 precision.

    coeffs : (K,) float32, coefficient of sin^(2m) theta, highest order last.
    """

    coeffs: np.ndarray
    ka: float

    @classmethod
    def build(cls, *, ka: float, tol: float = 1e-10, n_terms: int | None = None) -> BeamSeries:
        if not 0 < ka <= 12:
            raise ParameterError(f"ka must be in (0, 12] for the series beampattern, got {ka!r}")
        terms: list[float] = []
        m = 0
        while True:
            c = (-1.0) ** m * (ka / 2.0) ** (2 * m) / (factorial(m) * factorial(m + 1))
            terms.append(c)
            m += 1
            if (n_terms is None and abs(c) < tol and m > 2) or (n_terms is not None
                                                               and m >= n_terms):
                break
        v = np.asarray(terms, dtype=np.float32)
        v.setflags(write=False)
        return cls(coeffs=v, ka=float(ka))

    def padded(self, n: int) -> np.ndarray:
        """The coefficients zero-padded to length ``n`` (the kernel's fixed length)."""
        if self.coeffs.size > n:
            raise ParameterError(f"ka = {self.ka} needs {self.coeffs.size} series terms, "
                                 f"more than the {n} the fast kernel evaluates")
        out = np.zeros(n, dtype=np.float32)
        out[: self.coeffs.size] = self.coeffs
        return out

    def __call__(self, cos_theta: ArrayLike) -> np.ndarray:
        """D_N at the given cosines (any shape), float64."""
        c = np.clip(np.asarray(cos_theta, dtype=float), -1.0, 1.0)
        u = 1.0 - c * c
        acc = np.zeros_like(u)
        for coef in self.coeffs[::-1].astype(float):
            acc = acc * u + coef
        return acc * (0.525 + 0.475 * c)
