"""The receiver axis as a parameter of the fit (paper section 4.4, option 2, with option 3 as a prior).

The paper's locator needs the receiver orientation v_R (section 4.2) and lists
three ways to know it (section 4.4): fixed by design, "estimated from
characteristics of the measured signature", or from inertial sensors. The
receiver's beampattern (eq. 1) weighs every ray of eq. 2 by its angle of
arrival at the receiver, so the axis changes the relative heights of all the
peaks of the signature, and a wrong axis is a wrong model of every one of
them. With ``[receiver] axis_spread_deg > 0`` (or an IMU orientation in the
capture) the locator fits the axis with the position: five parameters (two on
the LoS sphere, its radius, two axis angles) under a prior over the axis.

This module holds what is specific to the axis, independent of the stages
that use it:

* :class:`AxisPrior`: where the axis may be. A *cone* (the scene's spread:
  flat inside, a steep Gaussian wall outside, since "within 30 degrees" says
  nothing more) or a *Gaussian* in angle about an IMU's axis with its stated
  accuracy as the standard deviation. Its penalty is in chi^2 units (-2 log of
  the prior density), like the sound speed's prior.
* :func:`axis_hypotheses`: a cover of the prior's cone by axes a few degrees
  apart (rings about the centre), for the scans.
* :func:`best_axis` and :func:`refine_axis`: the best axis at a fixed position
  over the cover, and a shrinking pattern search in the tangent plane of the
  axis (match values per sample, penalty divided by the effective number of
  independent samples).
* :func:`axis_uncertainty`: the 1-sigma angle error from the curvature of the
  fit along the two axis angles at the estimate.

Values are match values (higher is better; for ``wls`` minus chi^2 per
sample), computed by a ``score`` callable that the locator supplies: it maps
``axes [shape=(A, 3)]`` to ``(A,)`` values at one fixed position and speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from ..physics.orientation import tangent_basis, tilt, unit

__all__ = ["ImuLike", "AxisPrior", "axis_hypotheses", "best_axis", "refine_axis", "axis_uncertainty",
           "AxisScore"]

class ImuLike(Protocol):
    """A device's orientation as the capture layer carries it
    (:class:`~workbench.capture.ImuOrientation`): the rotation from device to
    room coordinates, with the transducer along the device's +z axis."""

    @property
    def quaternion(self) -> tuple[float, float, float, float]: ...

    @property
    def accuracy_deg(self) -> float: ...


#: Maps axes (A, 3) to match values (A,) at one position (higher is better).
AxisScore = Callable[[np.ndarray], np.ndarray]

#: Width of the cone prior's wall, degrees: outside the cone the penalty grows as
#: ((angle - spread) / wall)^2, so the search can lean a little over the edge of a
#: "within 30 degrees" statement but not wander off.
CONE_WALL_DEG = 2.0


@dataclass(frozen=True)
class AxisPrior:
    """Where the receiver axis may point.

    centre : (3,) unit axis (the scene's, or the IMU's).
    spread_deg : half-angle of the cone, degrees (kind ``"cone"``).
    sigma_deg : standard deviation of the angle, degrees (kind ``"gauss"``;
        the IMU's stated accuracy, at least :data:`MIN_SIGMA_DEG`).
    source : ``"scene"`` or ``"imu"``.
    """

    centre: tuple[float, float, float]
    kind: Literal["cone", "gauss"]
    spread_deg: float = 0.0
    sigma_deg: float = 0.0
    source: Literal["scene", "imu"] = "scene"

    @staticmethod
    def cone(centre: ArrayLike, spread_deg: float) -> AxisPrior:
        if not (math.isfinite(spread_deg) and 0.0 <= spread_deg <= 180.0):
            raise ParameterError(f"spread_deg must be in [0, 180], got {spread_deg}")
        c = unit(centre)
        return AxisPrior(centre=(float(c[0]), float(c[1]), float(c[2])), kind="cone",
                         spread_deg=float(spread_deg))

    @staticmethod
    def imu(centre: ArrayLike, accuracy_deg: float) -> AxisPrior:
        if not (math.isfinite(accuracy_deg) and 0.0 <= accuracy_deg <= 180.0):
            raise ParameterError(f"accuracy_deg must be in [0, 180], got {accuracy_deg}")
        c = unit(centre)
        return AxisPrior(centre=(float(c[0]), float(c[1]), float(c[2])), kind="gauss",
                         sigma_deg=max(float(accuracy_deg), MIN_SIGMA_DEG), source="imu")

    @property
    def axis(self) -> np.ndarray:
        return np.asarray(self.centre, dtype=float)

    @property
    def fixed(self) -> bool:
        """True when the axis is known: nothing to fit."""
        return self.kind == "cone" and self.spread_deg == 0.0

    @property
    def reach_deg(self) -> float:
        """How far from the centre the searches look, degrees."""
        if self.kind == "cone":
            return self.spread_deg
        return min(180.0, 3.0 * self.sigma_deg)

    def penalty(self, axes: ArrayLike) -> np.ndarray:
        """-2 log prior density (chi^2 units, 0 at the most likely axes) of ``axes (..., 3)``
        (unit vectors)."""
        # hot path: the searches call this for every step (angle_deg validates, this not)
        c = np.asarray(axes, dtype=float) @ np.asarray(self.centre)
        ang = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
        if self.kind == "cone":
            return (np.maximum(ang - self.spread_deg, 0.0) / CONE_WALL_DEG) ** 2
        return (ang / self.sigma_deg) ** 2


#: Smallest standard deviation an IMU prior is given, degrees: the fit is not
#: asked to follow an axis more closely than the model's own accuracy warrants.
MIN_SIGMA_DEG = 1.0


def axis_hypotheses(prior: AxisPrior, step_deg: float) -> np.ndarray:
    """Axes covering the prior's reach: the centre and rings ``step_deg`` apart.

    Each ring at tilt t holds ceil(2 pi sin t / step) axes, so neighbours are
    about ``step_deg`` apart everywhere. Returns ``(A, 3)``; ``(1, 3)`` for a
    fixed axis. The last ring lies on the reach.
    """
    if not step_deg > 0:
        raise ParameterError(f"step_deg must be positive, got {step_deg}")
    reach = prior.reach_deg
    out = [prior.axis[None, :]]
    if reach <= 0:
        return out[0]
    n_rings = max(1, int(math.ceil(reach / step_deg)))
    for t in np.linspace(reach / n_rings, reach, n_rings):
        if t >= 180.0 - 1e-9:
            out.append(-prior.axis[None, :])
            continue
        k = max(3, int(math.ceil(2 * math.pi * math.sin(math.radians(t)) / math.radians(step_deg))))
        phase = 0.5 * (len(out) % 2) * 2 * math.pi / k  # stagger neighbouring rings
        out.append(tilt(prior.axis, np.full(k, t), phase + 2 * math.pi * np.arange(k) / k))
    return np.concatenate(out, axis=0)


def best_axis(score: AxisScore, prior: AxisPrior, k_eff: float, *, step_deg: float,
              start: ArrayLike | None = None) -> tuple[np.ndarray, float]:
    """The best axis of the cover at one position: ``(axis, value - penalty / k_eff)``.

    ``start`` (an axis) is evaluated too, so the answer is never worse than it.
    """
    axes = axis_hypotheses(prior, step_deg)
    if start is not None:
        axes = np.concatenate([axes, unit(start)[None, :]], axis=0)
    vals = score(axes) - prior.penalty(axes) / k_eff
    j = int(np.argmax(vals))
    return axes[j], float(vals[j])


def refine_axis(score: AxisScore, prior: AxisPrior, axis: ArrayLike, k_eff: float, *,
                h_deg: float = 4.0, h_min_deg: float = 0.25, max_iter: int = 40
                ) -> tuple[np.ndarray, float]:
    """Pattern search of the axis in its tangent plane: 8 neighbours, halving steps.

    Returns ``(axis, value - penalty / k_eff)`` at the best axis found.
    """
    v = unit(axis)
    best = float(score(v[None, :])[0] - prior.penalty(v) / k_eff)
    h = h_deg
    ang = 2 * np.pi * np.arange(8) / 8
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (8, 2) in the tangent plane
    for _ in range(max_iter):
        e1, e2 = tangent_basis(v)
        t = math.radians(h)
        cand = math.cos(t) * v + math.sin(t) * (dirs[:, :1] * e1 + dirs[:, 1:] * e2)
        vals = score(cand) - prior.penalty(cand) / k_eff
        j = int(np.argmax(vals))
        if vals[j] > best:
            v, best = cand[j], float(vals[j])
        else:
            h *= 0.5
            if h < h_min_deg:
                break
    return v, best


def axis_uncertainty(score: AxisScore, prior: AxisPrior, axis: ArrayLike, k_eff: float, *,
                     dispersion: float = 1.0, h_deg: float = 2.0) -> float:
    """1-sigma angle error of the axis, degrees, from the fit's curvature at ``axis``.

    Along each of two orthogonal tilts, the chi^2 of the fit (value times
    ``k_eff`` independent samples, divided by ``dispersion`` where the model is
    off, as in the ambiguity test) plus the prior's penalty is a parabola whose
    curvature C gives the variance 2 / C of that angle; the error is the root
    of the sum of the two variances (the RMS of a 2-D angle error). The
    position is held at the estimate, so this is the conditional uncertainty
    (the position's coupling with the axis makes the marginal one larger). A
    direction along which the fit is flat is limited by the prior's reach.
    """
    v = unit(axis)
    e1, e2 = tangent_basis(v)
    h = math.radians(h_deg)
    pts = [v]
    for e in (e1, e2):
        pts += [unit(v + math.tan(h) * e), unit(v - math.tan(h) * e)]
    axes = np.array(pts)
    chi2 = -score(axes) * k_eff / max(dispersion, 1.0) + prior.penalty(axes)
    var = 0.0
    cap = math.radians(max(prior.reach_deg, 1.0)) ** 2
    for i in (1, 3):
        c = (chi2[i] + chi2[i + 1] - 2.0 * chi2[0]) / (h * h)
        var += min(2.0 / c, cap) if c > 0 else cap
    return float(math.degrees(math.sqrt(var)))
