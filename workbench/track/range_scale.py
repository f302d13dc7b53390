"""The range scale: a sound-speed factor common to every capture, estimated online.

Every range the locator measures is a time of flight times the scene's sound
speed. Air warmer than the scene states (1.5 C: +0.26 % in speed) makes every
range short by the same fraction (about 1.8 cm at 7 m), and the position fixes
alone cannot see it: a walk scaled about the base station is as smooth a walk.
The captures' signatures can: the delays of the reflections against the line of
sight's depend on the sound speed and on where the receiver is, and the walk
shows them from many places.

:class:`RangeScale` keeps the estimate as a Gaussian over u = scale - 1, its
prior the locator's temperature uncertainty (``LocateOptions.temperature_uncertainty_c``:
1 C is 0.17 %). Each capture the tracker reports ``ok`` adds the profile of its
fit over the scale (:meth:`~workbench.track.measure.LocatorMeasurer.scale_profile`:
chi^2 at the applied scale and at +-``step`` about it, the position re-polished
at each): a parabola whose curvature and peak become that capture's information
and estimate, tempered by ``tempering`` (the captures' profiles ripple with the
carrier phase of the rays, and the fits' errors of neighbouring captures are
correlated: one capture is not 1/k of the evidence of k). Old evidence fades with
``memory_captures`` (the air's temperature drifts). The tracker applies the
estimate to its measurer (:meth:`~workbench.track.measure.LocatorMeasurer.set_range_scale`)
and scales its hypotheses about the base station when the applied value changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = ["RangeScale", "RangeScaleOptions", "range_scale_step"]


@dataclass(frozen=True)
class RangeScaleOptions:
    """How the range scale is estimated (``TrackOptions.range_scale_options``).

    prior_sd : the prior's standard deviation of the scale (relative). None: from the
        locator's temperature uncertainty, u_T / (2 T).
    step : the profile's spacing (relative): chi^2 at the scale and +-step about it.
    tempering : each capture's information is divided by this (the profile's
        curvature is the fit's, k_eff samples of a ripply landscape).
    max_offset : the estimate stays within this of 1 (relative; 0.6 %: +-3.5 C).
    memory_captures : the data's information fades by (1 - 1/memory) per capture.
    every : a profile on every this-many ``ok`` captures (each costs three polishes).
    """

    prior_sd: float | None = None
    step: float = 0.001
    tempering: float = 10.0
    max_offset: float = 0.006
    memory_captures: float = 600.0
    every: int = 1

    def validated(self) -> RangeScaleOptions:
        for name in ("step", "tempering", "max_offset", "memory_captures"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"range scale {name} must be positive, got {v}")
        if self.prior_sd is not None and not (np.isfinite(self.prior_sd) and self.prior_sd > 0):
            raise ParameterError(f"range scale prior_sd must be positive, got {self.prior_sd}")
        if self.every < 1:
            raise ParameterError(f"range scale every must be >= 1, got {self.every}")
        return self


@dataclass
class RangeScale:
    """The estimate of u = scale - 1 (mutable, owned by one tracker)."""

    prior_sd: float
    options: RangeScaleOptions = field(default_factory=RangeScaleOptions)
    info: float = 0.0  # the data's information about u (1 / variance)
    info_mean: float = 0.0  # information times the data's mean of u
    n_profiles: int = 0
    history: list[float] = field(default_factory=list)  # the estimate after each profile

    @property
    def offset(self) -> float:
        """The estimate of u (the prior's mean is 0)."""
        u = self.info_mean / (self.info + self.prior_sd**-2)
        m = self.options.max_offset
        return float(min(max(u, -m), m))

    @property
    def scale(self) -> float:
        return 1.0 + self.offset

    @property
    def sd(self) -> float:
        return float((self.info + self.prior_sd**-2) ** -0.5)

    def rel_scales(self) -> np.ndarray:
        """The relative scales of one capture's profile: 1 - step, 1, 1 + step."""
        s = self.options.step
        return np.array([1.0 - s, 1.0, 1.0 + s])

    def add(self, applied_scale: float, chi2: np.ndarray, k_eff: float) -> bool:
        """One capture's profile: chi^2 per sample at ``applied_scale`` times each of
        :meth:`rel_scales`. A profile that is not a peak (a ripple's flank or trough)
        says nothing here and is skipped; returns whether it was used."""
        o = self.options
        chi2 = np.asarray(chi2, float)
        if chi2.shape != (3,) or not np.all(np.isfinite(chi2)):
            return False
        disp = max(1.0, float(chi2.min()))
        ll = -0.5 * k_eff * chi2 / disp / o.tempering
        h = -(ll[2] - 2.0 * ll[1] + ll[0]) / o.step**2  # the curvature in u, > 0 at a peak
        if h <= 0:
            return False
        g = (ll[2] - ll[0]) / (2.0 * o.step)
        # the capture's peak, within the profile's span (a parabola extrapolates badly)
        peak = (applied_scale - 1.0) + float(np.clip(g / h, -o.step, o.step)) * applied_scale
        fade = 1.0 - 1.0 / o.memory_captures
        self.info = self.info * fade + h
        self.info_mean = self.info_mean * fade + h * peak
        self.n_profiles += 1
        self.history.append(self.offset)
        return True


def range_scale_step(tracker: Any, ev: Any, upd: Any) -> None:
    """After one capture's report: add its profile to ``tracker.range_scale`` (when the
    capture was ``ok`` and the reported hypothesis was measured by it), apply the new
    estimate to the measurer, and scale the hypotheses about the base station by the
    change of the applied scale (their positions were measured with the old one)."""
    rs: RangeScale | None = tracker.range_scale
    leader = tracker.best
    if rs is None or leader is None or ev.status != "ok" or upd.status != "ok" \
            or not leader.confirmed:
        return
    st = leader.history[-1]
    if st.seq != upd.seq or st.z is None:
        return
    tracker._range_ok += 1
    if tracker._range_ok % rs.options.every:
        return
    m = tracker.measurer
    applied = m.applied_range_scale()
    if not rs.add(applied, m.scale_profile(ev, st.z, rs.rel_scales()), ev.k_eff):
        return
    new = m.set_range_scale(rs.scale)
    if new == applied:
        return
    f = new / applied
    b = np.asarray(m.base_position(), float)
    for h in tracker.hypotheses:
        h.kf.x[:3] = b + f * (h.kf.x[:3] - b)
        h.kf.x[3:] = f * h.kf.x[3:]
        h.kf.P = f * f * h.kf.P
        if h.p_true is not None:
            h.p_true = f * f * h.p_true
