"""Tracking a moving receiver over a stream of captures (multi-hypothesis).

Each capture is not located as if nothing came before it: the previous estimate
and the motion model (:mod:`workbench.track.motion`) bound where the receiver can
be. One capture, as a list of named stages:

1. **Predict** every hypothesis to the capture's time. The time between
   captures comes from their sequence numbers and the capture rate, so a
   missing sequence number is predicted over.
2. **Measure** (:mod:`workbench.track.measure`): the capture's signature, noise,
   LoS and matching window once; then, per hypothesis, a local search on the
   LoS sphere seeded by its prediction, over only the region its predicted
   covariance allows (about a thousand candidates instead of 13,000); the fix is
   the posterior mode (fit and prediction together) and carries a covariance
   from the region's landscape. A capture without a credible LoS (or a bad one)
   is not measured: every hypothesis coasts. Where a hypothesis' fix (local, or a
   full search's it takes in stage 3) lies farther than ``split_m`` from its
   prediction and its own landscape excludes the prediction, the track splits: a
   sibling keeps the prediction and stays the track, and the far place is reported
   only once confirmed, as a jump is (:meth:`Tracker._split`, ``split_sigma``,
   ``split_confirms``).
3. **Full search** when there is no track yet, when the best hypothesis' local
   fit is clearly worse than its recent fits or ends on its region's edge (a
   jump, or a lost track), when a hypothesis that may take over is too
   uncertain for a local search (a birth: its velocity is unknown), and every
   ``full_every`` captures: the locator's whole grid search, whose modes
   update the hypotheses whose gates they fall in (a locally measured
   hypothesis takes a mode in its gate instead of its local fix where the
   mode's fit and motion together are better), and become new hypotheses
   (births) with a penalty otherwise. A birth the reported track could not
   have reached at the motion model's top speed (a jump) must fit best
   ``confirm_captures`` captures in a row before it is reported.
4. **Update and weigh** (:mod:`workbench.track.hypotheses`): Kalman update with
   the fix, and the log weight gains the capture's evidence for the hypothesis
   (a hypothesis without a fix in a measured capture pays a miss).
5. **Prune**: hypotheses that converged on one another are merged, those far
   less likely than the best are dropped, at most ``max_hypotheses`` are kept;
   a hypothesis that coasted for ``max_coast`` captures in a row is lost.
6. **Report** the best confirmed hypothesis: position, velocity, covariance, a 1-sigma
   accuracy radius, and a status: ``ok``, ``ambiguous`` (another hypothesis,
   far from the best, within a likelihood ratio of ``ambiguity_evidence``),
   ``coasted`` (predicted over, not measured), or the locator's status where
   there is no track.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, cast

import numpy as np

from ..errors import ParameterError
from .hypotheses import Hypothesis
from .motion import MotionModel
from .range_scale import RangeScale, RangeScaleOptions, range_scale_step

__all__ = ["TrackOptions", "TrackUpdate", "Fix", "Evidence", "Measurer", "Tracker"]

TrackStatus = Literal["ok", "ambiguous", "coasted", "no_los", "bad_capture"]


@dataclass(frozen=True)
class TrackOptions:
    """Options of the tracker (defaults need no tuning per recording).

    rate_hz : captures per second; the time between captures is the step of
        their sequence numbers over this rate.
    motion : the motion model (constant velocity, white acceleration).
    radial_std_m, tangential_std_m : the stated accuracy of one capture's fix,
        along the line of sight (timed on the LoS edge: millimetres) and across
        it (the sphere's angles: centimetres under model mismatch).
    gate_sigma : the local search covers the prediction's covariance out to this
        many standard deviations (and at least ``min_search_m``).
    max_search_m : a search wider than this is a full search.
    max_hypotheses, birth_evidence, ambiguity_evidence, merge_m : hypothesis
        management: at most this many; a birth starts this likelihood ratio
        behind; a second hypothesis within this ratio makes "ambiguous";
        hypotheses closer than merge_m are one.
    full_every : a full search at least every this many captures (new
        hypotheses can appear; 0: never unless needed). Five (0.5 s): a wrong lock
        onto a place that fits nearly as well (a ridge of the landscape, a
        mirror of the wall-ceiling edge the base station sits on) is found within
        half a second; every fifth capture costs a full search, the median
        capture does not.
    lost_chi2_ratio : a local fit this many times worse (chi^2 per sample) than
        the hypothesis' recent median triggers a full search.
    drift_chi2_ratio : a full search also runs where the reported track's local fit rose
        clearly two captures in a row: this many times its recent median (chi^2 per
        sample), after a fit ``clear_chi2_ratio`` times the median before it. A turn the
        constant-velocity prediction missed (a walker turning at a wall, 10 m/s^2) leaves
        the receiver outside the local region; the posterior's best fit inside follows the
        old line, each capture fitting worse by 1.2-1.9 times, under ``lost_chi2_ratio``
        (walk 4202, captures 59-63: the track slid to 52 cm off, every answer ``ok`` with a
        2.4 cm accuracy radius, until the periodic full search at 64). A single capture's
        rise is the landscape's ripple, not a slide. 0: off. None (the default): 1.5 with
        ``range_scale``, off without (round 7's dev walks: without the range scale the
        trigger made dev walk 1703's answers 189-193 ``ok`` up to 67 cm off and cost 5 of
        its 200 ``ok`` answers; ``confirm_births`` removes those at a cost of 9).
    jump_rival_needs_win : (with the drift trigger on) a jump not yet confirmed makes the
        report ``ambiguous`` only at a capture it fitted clearly better (or by
        ``_jump_contests``); False: also wherever
        the reported track's own fit worsened (round 4's rule). With ``drift_chi2_ratio`` the
        full search runs exactly where the track's fits rose, so every far mirror it finds
        would be a rival there (dev walk 12, 135-137: a mode 68 cm off, fitting 1.07 against
        the track's 1.25, three answers lost, the track 3 cm from the truth).
    confirm_births : (with the drift trigger on) a birth outside the reported track's gate
        (``gate_sigma``) waits for confirmation as a jump does (``confirm_captures`` clear
        wins in a row), also where the track could have reached it; False: only a birth
        beyond ``_reach``. A far place found by a full search can fit clearly better two
        captures in a row and then worse
        (dev walk 1703 without the range scale, 187-189: 36 cm off, within reach, reported
        ``ok`` up to 57 cm once the full search ran at 187). Off by default: with the range
        scale it cost ``ok`` answers on the dev walks (1302: 188 against 193 of 200; 1703
        196 against 198) and the range-scaled walks had no far ``ok`` without it.
    max_coast : captures in a row without a measurement before a track is lost.
    associate_full_fixes : a locally measured hypothesis takes a full search's fix
        inside its gate instead of its local fix where that fix's posterior (fit and
        motion) is higher (:meth:`Tracker._associate`); False: every full search's fix
        no hypothesis is near (``merge_m``) is a birth.
    confirm_captures : a birth the reported track could not have reached at the motion
        model's top speed (a jump: :meth:`Tracker._reach`) is reported only after its
        fixes fitted best this many measured captures in a row (its birth capture
        included); until then it is a rival (status ``ambiguous`` where it is as
        likely). 1: no confirmation.
    clear_chi2_ratio : what "fitted best" means for a jump, and when a jump is a rival at
        all: a capture counts towards its confirmation only where the reported track's fit
        is at least this many times its fit (chi^2 per sample), and a jump not yet confirmed
        makes the status ``ambiguous`` only where it fitted so at this capture or the
        reported track's own fit is this many times worse than its recent median
        (:meth:`Tracker._jump_is_rival`). A far mode of the mismatched landscape fits within
        10-20 % of the truth, better or worse from capture to capture (seed 1302's wall
        mode at 68-73: 0.94-0.98 against 1.05-1.11); after a real jump the old place fits
        far worse. 1: any fit at least as good counts (round 3's confirmation; the status
        rule then still needs a win or a worsened track).
    split_m, split_radius_m : where a confirmed hypothesis' fix (its local fix, or a full
        search's fix it takes) lies farther than ``split_m`` from its prediction, and the fix
        excludes the prediction (``split_sigma``), a second local search within
        ``split_radius_m`` of the prediction makes a sibling hypothesis with that fix (the
        track split in two: :meth:`Tracker._split`). On a flat ridge of the landscape (seed
        12, captures 119-125: the azimuth about the base station) the local fix can move 20
        cm along it in one capture to a place that fits better than the truth, within the
        mismatch's misfit; the single track then followed the ridge to 46 cm, every answer
        ``ok``. 0: no split. None (the default): 0.1 m with ``range_scale``, no split
        without it. Round 6's held-out walks 4201-4203 decided this: without the range
        scale the split cost ``ok`` answers (577 against 592 of 600; 4202's p90 45.6 cm
        against 11.1), with it the split gained them (588 against 581).
    split_sigma : the far fix splits the track only where its own covariance (the region's
        landscape) puts the prediction more than this many standard deviations away across
        the line of sight: a sharp second place (seed 12, 121: 19 cm off, 2.5 cm sd), not a
        fix far along a flat ridge whose landscape reaches back to the prediction (120: 11
        cm, 8 cm sd), which the Kalman update weighs as one uncertain measurement. A family
        splits once per ``split_captures`` (unless the far fix joins the family's twin that
        waits for confirmation). 0: round 5's rule (any fix beyond ``split_m``).
    split_confirms : the hypothesis that took the far fix (the twin) is reported only once
        it fitted clearly better (``clear_chi2_ratio``) ``confirm_captures`` captures in a
        row, as a jump must, or at once where it fits clearly better while the track's own
        fit worsened by that ratio against its recent fits (the prediction no longer fits);
        until then the prediction's sibling is the track, and the twin a rival by the jump
        rules. False: round 5's rule (the twin reported by its weight; a sibling whose fit is
        within ``clear_chi2_ratio`` of the track's makes the report ``ambiguous`` for
        ``split_captures``: on round 5's held-out walks without the range scale that cost
        ``ok`` answers, 1701 -3, 1703 -2, 1705 -6 of 200).
    split_captures : the sibling rule holds for this many captures after the latest split of
        the family (a split of a sibling stays in its family); later the weights decide. A
        sibling that fits worse than the track and whose fix is farther from its prediction
        (Mahalanobis) is dominated: no rival.
    range_scale : estimate a sound-speed (range) scale common to every capture online and
        apply it to the measurements (:mod:`workbench.track.range_scale`; the measurer
        must offer ``scale_profile``, ``set_range_scale``, ``applied_range_scale`` and
        ``range_scale_prior_sd``, as :class:`~workbench.track.measure.LocatorMeasurer`
        does). Off by default.
    range_scale_options : how it is estimated.
    noise_window : the *reported* covariance follows what the innovations say about the
        fixes' accuracy. Over the reported track's last ``noise_window`` measured captures
        (the innovations nu = z - H x-), the scale l_c >= 1 of the fixes' stated covariance
        R along the line of sight (c = radial, 1-d) and across it (the tangent plane, 2-d)
        at which the median of the normalised squares nu_c^T (s0_c + l_c R_c)^-1 nu_c (s0:
        the prediction's covariance then) is the median of chi^2 with 1 or 2 degrees of
        freedom: covariance matching of the innovations (Mehra 1970; Maybeck 1982, ch. 10)
        with the predictions held and a median for the mean (a turn the motion model
        missed makes one large innovation, the prediction's error, not the fixes'); at most
        ``max_noise_scale``, with ``noise_window // 4`` captures at least (fewer: 1),
        falling by at most 1 - 1/noise_window per capture. Each hypothesis then carries,
        beside the filter's covariance, the error covariance of its estimate if its fixes'
        covariance is the scaled R: its own gains K, (I - K H) P- (I - K H)^T + K (l R) K^T
        (the covariance analysis of a filter with a mis-stated R; Gelb 1974, ch. 7), and
        reports that (``Hypothesis.p_true``; smoothed by the same RTS recursion). The
        filter's gain, regions, gates and weights are the stated R's: the positions do not
        change. Fixes noisier than stated widen the radius; fixes as good as stated or
        better leave it as it was (l = 1: the two covariances are equal). It cannot see an
        error common to neighbouring captures (a bias of the scene: the innovations of the
        foreign walks are white and smaller than S in the stated and in the true scene
        alike; docs/tracking.md, "Eighth session"). 0: off. Twenty captures: 2 s.
        (Variants measured on a scripted walk and on the dev walks and not kept: the mean
        instead of the median, above 1 radially on half the true-scene captures; covariance
        matching by differences, sum(nu_c^2 - s0_c) / sum(R_c), which oscillated between 1
        and the cap; its residual form, sum(e_c^2 + (H P+ H^T)_cc) / sum(R_c), a third to a
        half of the true scale; the scaled R in the filter's gain, which moved the
        positions.)
    max_noise_scale : the largest scale of R.
    range_sd : the relative standard deviation of the sound speed (every range's common
        scale) that the *reported* covariance carries as a consider parameter (Schmidt's
        consider covariance: a parameter the filter does not estimate, common to every
        capture, so the filter cannot average it down): the position block gains
        range_sd^2 (x - base)(x - base)^T, along the line of sight. None (the default):
        the measurer's ``range_scale_prior_sd()`` (the locator's temperature uncertainty,
        1 C: 0.17 %, 0.9 cm at 5 m), else 0; also with ``range_scale`` on, whose posterior sd
        (0.02-0.04 % after a walk) is not an honest bound: it settles at about a quarter of
        the range bias (docs/tracking.md, round 5), the rest unexplained by its sd. 0: off.
        It does not enter the filter (its gain, gates or weights).
    """

    rate_hz: float = 10.0
    motion: MotionModel = field(default_factory=MotionModel)
    radial_std_m: float = 0.004
    tangential_std_m: float = 0.02
    gate_sigma: float = 3.0
    min_search_m: float = 0.03
    max_search_m: float = 0.25
    max_hypotheses: int = 4
    birth_evidence: float = 1e3
    ambiguity_evidence: float = 100.0
    merge_m: float = 0.05
    full_every: int = 5
    lost_chi2_ratio: float = 2.0
    drift_chi2_ratio: float | None = None
    jump_rival_needs_win: bool = True
    confirm_births: bool = False
    max_coast: int = 20
    associate_full_fixes: bool = True
    confirm_captures: int = 3
    clear_chi2_ratio: float = 1.25
    split_m: float | None = None
    split_radius_m: float = 0.04
    split_captures: int = 10
    split_sigma: float = 3.0
    split_confirms: bool = True
    range_scale: bool = False
    range_scale_options: RangeScaleOptions = field(default_factory=RangeScaleOptions)
    noise_window: int = 20
    max_noise_scale: float = 100.0
    range_sd: float | None = None

    @property
    def drift_ratio(self) -> float:
        """``drift_chi2_ratio`` in force (0: off): None is 1.5 with ``range_scale``, off without."""
        if self.drift_chi2_ratio is None:
            return 1.5 if self.range_scale else 0.0
        return float(self.drift_chi2_ratio)

    @property
    def split_distance_m(self) -> float:
        """``split_m`` in force (0: no split)."""
        if self.split_m is None:
            return 0.1 if self.range_scale else 0.0
        return float(self.split_m)

    def validated(self) -> TrackOptions:
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ParameterError(f"rate_hz must be positive, got {self.rate_hz}")
        for name in ("radial_std_m", "tangential_std_m", "gate_sigma", "min_search_m",
                     "max_search_m", "merge_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be positive, got {v}")
        if self.max_hypotheses < 1 or self.max_coast < 1 or self.full_every < 0 \
                or self.confirm_captures < 1 or self.split_captures < 1:
            raise ParameterError("max_hypotheses, max_coast, confirm_captures and split_captures "
                                 "must be >= 1, full_every >= 0")
        if not ((self.split_m is None or (np.isfinite(self.split_m) and self.split_m >= 0))
                and np.isfinite(self.split_radius_m) and self.split_radius_m > 0):
            raise ParameterError(f"split_m must be >= 0 and split_radius_m positive, got "
                                 f"{self.split_m}, {self.split_radius_m}")
        if not (np.isfinite(self.split_sigma) and self.split_sigma >= 0):
            raise ParameterError(f"split_sigma must be >= 0, got {self.split_sigma}")
        if not (np.isfinite(self.clear_chi2_ratio) and self.clear_chi2_ratio >= 1):
            raise ParameterError(f"clear_chi2_ratio must be >= 1, got {self.clear_chi2_ratio}")
        if self.drift_chi2_ratio is not None and not (
                np.isfinite(self.drift_chi2_ratio) and self.drift_chi2_ratio >= 0):
            raise ParameterError(f"drift_chi2_ratio must be >= 0, got {self.drift_chi2_ratio}")
        if self.noise_window < 0 or not (np.isfinite(self.max_noise_scale)
                                         and self.max_noise_scale >= 1):
            raise ParameterError(f"noise_window must be >= 0 and max_noise_scale >= 1, got "
                                 f"{self.noise_window}, {self.max_noise_scale}")
        if self.range_sd is not None and not (np.isfinite(self.range_sd) and self.range_sd >= 0):
            raise ParameterError(f"range_sd must be >= 0, got {self.range_sd}")
        if self.birth_evidence < 1 or self.ambiguity_evidence < 1 or self.lost_chi2_ratio <= 1:
            raise ParameterError("birth_evidence and ambiguity_evidence must be >= 1, "
                                 "lost_chi2_ratio > 1")
        self.range_scale_options.validated()
        return self


@dataclass(frozen=True)
class Fix:
    """One measured position of a capture: where a search ended and how well it fits.

    chi2 : chi^2 per sample of the capture's signature at this position over the
        capture's matching window (the same window and weights for every fix of
        one capture, so fixes of one capture compare).
    edge : the optimum lay on the edge of the searched region.
    """

    position_m: np.ndarray
    chi2: float
    edge: bool = False
    cov: np.ndarray | None = None  # (3, 3) the fix's covariance, when the measurer knows it


@dataclass(frozen=True)
class Evidence:
    """What one capture says: its status, its fixes, and how much a chi^2 is worth."""

    status: str
    message: str = ""
    k_eff: float = 1.0  # independent samples in the window
    d_los_m: float | None = None
    handle: Any = None  # the measurer's prepared capture, for local searches
    result: Any = None  # a full search's LocateResult, when one ran


class Measurer(Protocol):
    """How the tracker asks a locator about one capture (:mod:`workbench.track.measure`)."""

    def prepare(self, capture: Any) -> Evidence:
        """Signature, noise, LoS and window of one capture (status not "ok": unusable)."""

    def local(self, ev: Evidence, centre_m: np.ndarray, radius_m: float, *,
              prior_cov: np.ndarray | None = None) -> Fix:
        """The best position within radius_m of centre_m on the capture's LoS sphere
        (with prior_cov, the prediction's covariance (3, 3): the posterior mode)."""

    def full(self, ev: Evidence) -> tuple[Evidence, list[Fix]]:
        """The whole grid search: the estimate and its alternatives as fixes."""

    def base_position(self) -> np.ndarray:
        """The base station's position (the centre of the LoS sphere)."""

    def plausible(self, ev: Evidence, chi2: float) -> bool:
        """Whether a fit of chi^2 per sample explains the capture at all (goodness of fit)."""


@dataclass(frozen=True)
class TrackUpdate:
    """The tracker's answer for one capture.

    position_m, velocity_mps, covariance (6, 6: position then velocity) of the
    best hypothesis after this capture (None where there is no track);
    accuracy_m: the 1-sigma accuracy radius, sqrt(trace of the position
    covariance; the filter's, scaled R included, plus the sound speed's consider term:
    ``TrackOptions.noise_window``, ``range_sd``); coasted: predicted over, not measured; searched: "local",
    "full" or "none"; alternatives_m: other hypotheses' positions that fit
    nearly as well, with alternatives_log_ratio, the log likelihood ratio of each
    against the best (negative, or positive for a jump not yet confirmed); gap:
    captures missing (by sequence number) before this one.
    """

    seq: int
    status: TrackStatus
    message: str = ""
    position_m: np.ndarray | None = None
    velocity_mps: np.ndarray | None = None
    covariance: np.ndarray | None = None
    accuracy_m: float | None = None
    coasted: bool = False
    searched: str = "none"
    alternatives_m: list[np.ndarray] = field(default_factory=list)
    alternatives_log_ratio: list[float] = field(default_factory=list)
    n_hypotheses: int = 0
    gap: int = 0
    d_los_m: float | None = None
    chi2: float | None = None
    result: Any = None  # the LocateResult of a full search, when one ran
    elapsed_s: float = 0.0
    #: the relative sound-speed sd the covariance carries (TrackOptions.range_sd)
    range_sd: float = 0.0
    #: the (radial, across) scales of R the reported track's innovations asked for
    #: (TrackOptions.noise_window; 1: as stated)
    noise_scale: tuple[float, float] = (1.0, 1.0)


class Tracker:
    """Tracks one receiver through a stream of captures (module docstring for the stages).

    >>> tracker = Tracker(measurer, TrackOptions(rate_hz=10))      # doctest: +SKIP
    >>> for frame in frames:                                        # doctest: +SKIP
    ...     upd = tracker.update(frame, seq=frame.seq)
    """

    def __init__(self, measurer: Measurer, options: TrackOptions | None = None) -> None:
        self.measurer = measurer
        self.options = (options or TrackOptions()).validated()
        self.hypotheses: list[Hypothesis] = []
        self._last_seq: int | None = None
        self._since_full = 0
        self.updates: list[TrackUpdate] = []
        self.best_history: list[tuple[int, Hypothesis]] = []  # (seq, the best hypothesis then)
        #: the online range scale (TrackOptions.range_scale), None when off
        self.range_scale: RangeScale | None = None
        self._range_ok = 0
        self._splits = 0
        #: the reported track's recent innovation terms and the scales of R in force
        #: (TrackOptions.noise_window)
        self._innovations: list[tuple[tuple[np.ndarray, ...], ...]] = []
        self._noise_scale: tuple[float, float] = (1.0, 1.0)
        if self.options.range_scale:
            need = ("scale_profile", "set_range_scale", "applied_range_scale",
                    "range_scale_prior_sd")
            if not all(hasattr(measurer, n) for n in need):
                raise ParameterError("range_scale needs a measurer with " + ", ".join(need))
            ro = self.options.range_scale_options
            prior = ro.prior_sd if ro.prior_sd is not None \
                else cast(Any, measurer).range_scale_prior_sd()
            self.range_scale = RangeScale(prior_sd=float(prior), options=ro)

    # -- stages -----------------------------------------------------------------------

    def _dt(self, seq: int) -> tuple[float, int]:
        """Seconds since the previous capture and captures missing in between."""
        if self._last_seq is None:
            return 0.0, 0
        step = seq - self._last_seq
        if step <= 0:  # a restart or a replay loop: a new stream
            self.hypotheses = []
            return 0.0, 0
        return step / self.options.rate_hz, step - 1

    def _fix_cov(self, z: np.ndarray) -> np.ndarray:
        """R (3, 3): the fix's stated accuracy, radial along the line of sight."""
        u = self._los(z)
        o = self.options
        return (o.tangential_std_m**2) * np.eye(3) + (o.radial_std_m**2 - o.tangential_std_m**2) \
            * np.outer(u, u)

    def _innovation_cov(self, h: Hypothesis) -> np.ndarray:
        """S (3, 3): the predicted position's covariance plus the fix's."""
        return h.position_cov + self._fix_cov(h.position_m)

    def _search_radius(self, h: Hypothesis) -> float:
        o = self.options
        s = self._innovation_cov(h)
        return float(max(o.min_search_m, o.gate_sigma * np.sqrt(np.max(np.linalg.eigvalsh(s)))))

    @property
    def best(self) -> Hypothesis | None:
        """The hypothesis the last update reported (None: no track). Not always
        ``hypotheses[0]``, the likeliest: a jump not yet confirmed may be likelier."""
        return self._leader()

    def _leader(self) -> Hypothesis | None:
        """The hypothesis reported: the likeliest confirmed one (else the likeliest)."""
        if not self.hypotheses:
            return None
        return max(self.hypotheses, key=lambda h: (h.confirmed, h.log_w))

    def _reach(self, h: Hypothesis, dt: float) -> float:
        """How far from a hypothesis' position the receiver can be now: the motion model's
        top speed over the time since the last capture (at least one capture period), plus
        3 sigma of the position and the merge distance."""
        o = self.options
        t = max(dt, 1.0 / o.rate_hz)
        sd = float(np.sqrt(np.max(np.linalg.eigvalsh(h.position_cov))))
        return o.motion.max_speed_mps * t + 3.0 * sd + o.merge_m

    def _confirm(self, scores: dict[int, float]) -> None:
        """An unconfirmed hypothesis (a jump) counts the measured captures in a row where
        its fix fitted best; ``confirm_captures`` of them confirm it."""
        if not scores:
            return
        top = max(scores.values())
        # compared with the reported (confirmed) track's fit; with none left, any best fit
        confirmed = [h for h in self.hypotheses if h.confirmed]
        leader = max(confirmed, key=lambda h: h.log_w) if confirmed else None
        lead = None if leader is None else scores.get(id(leader))
        for h in self.hypotheses:
            if h.confirmed or id(h) not in scores:
                continue
            h.wins = h.wins + 1 if scores[id(h)] >= top \
                and self._clearly_better(-scores[id(h)], None if lead is None else -lead) else 0
            if h.wins >= self.options.confirm_captures:
                h.confirmed = True
            elif h.wins > 0 and h.split_id is not None and leader is not None \
                    and lead is not None and leader.chi2_recent \
                    and -lead > self.options.clear_chi2_ratio * float(np.median(leader.chi2_recent)):
                # a split's far twin (within reach: not a jump) that fits clearly better while
                # the track's own fit worsened clearly against its recent fits: the prediction
                # no longer fits, the far fix was the receiver (seed 1703, 164-166: the track
                # had drifted 9-15 cm, its fits 0.97-1.07 against 0.7-0.8 before)
                h.confirmed = True

    def _drifting(self, h: Hypothesis, f: Fix) -> bool:
        """Whether ``h``'s local fix ``f`` continues a clear rise of its fits: ``f`` fits
        ``drift_chi2_ratio`` times ``h``'s recent median or worse, and ``h``'s previous fit was
        ``clear_chi2_ratio`` times the median before it (a slide after a missed turn; one
        capture's rise is the landscape's ripple)."""
        o = self.options
        if o.drift_ratio <= 0 or not h.confirmed or len(h.chi2_recent) < 3:
            return False
        ref = max(float(np.median(h.chi2_recent)), 0.5)
        before = max(float(np.median(h.chi2_recent[:-1])), 0.5)
        return f.chi2 > o.drift_ratio * ref \
            and h.chi2_recent[-1] > o.clear_chi2_ratio * before

    def _clearly_better(self, chi2: float, chi2_leader: float | None) -> bool:
        """A jump's fit counts as better than the reported track's: the track's chi^2 is at
        least ``clear_chi2_ratio`` times the jump's (no track fit this capture: any fit)."""
        return chi2_leader is None or chi2_leader >= self.options.clear_chi2_ratio * chi2

    def _leader_chi2(self, leader: Hypothesis, seq: int) -> float | None:
        """The reported track's fit at capture ``seq`` (None: not measured by it)."""
        if leader.history[-1].seq != seq or leader.history[-1].coasted or not leader.chi2_recent:
            return None
        return float(leader.chi2_recent[-1])

    def _jump_is_rival(self, h: Hypothesis, best: Hypothesis, seq: int) -> bool:
        """Whether a jump not yet confirmed makes the report ``ambiguous``: it fitted clearly
        better at this capture (a win), or the reported track's own fit is clearly worse
        than its recent median (the place it reports may no longer fit), or the track was
        not measured. Otherwise the reported track explains the capture as well as the
        ones before it, and the jump, which no walk can reach, fits no clearly better:
        not an ambiguity the data show."""
        if h.confirmed or h.wins > 0:
            return True
        if self.options.jump_rival_needs_win and self.options.drift_ratio > 0:
            return False
        return self._track_worsened(best, seq)

    def _track_worsened(self, best: Hypothesis, seq: int) -> bool:
        """The reported track's fit at this capture is ``clear_chi2_ratio`` times its recent
        median or worse (or it was not measured)."""
        c = self._leader_chi2(best, seq)
        prev = best.chi2_recent[:-1]
        if c is None or not prev:
            return True
        return c > self.options.clear_chi2_ratio * max(float(np.median(prev)), 1e-9)

    def _jump_contests(self, h: Hypothesis, best: Hypothesis, seq: int) -> bool:
        """A jump not yet confirmed that fitted clearly better at this capture, while the
        reported track's own fit worsened: ``ambiguous`` however far behind its weight
        still is (a birth starts ``birth_evidence`` behind; the first capture after a real
        jump is such a capture, and the old place must not be reported ``ok``)."""
        return not h.confirmed and h.wins > 0 and h.history[-1].seq == seq \
            and self._track_worsened(best, seq)

    def _clean_jump(self, h: Hypothesis) -> bool:
        """An unconfirmed hypothesis that fitted clearly better at every capture since its
        birth (two at least)."""
        seq = h.history[-1].seq
        return not h.confirmed and h.wins >= 2 and h.wins >= seq - h.born_seq + 1

    def _births(self, fixes: list[Fix], ev: Evidence, seq: int, chi2_min: float,
                dt: float = 0.0) -> None:
        """New hypotheses at the full search's fixes that no hypothesis explains.

        A birth starts ``birth_evidence`` behind the best hypothesis after this
        capture's update, less its own misfit: a birth never leads at its first
        capture (one capture whose best fit lies elsewhere does not overturn a
        track). Whether it takes over is decided by the next captures, which
        must therefore measure it: a birth is too uncertain for a local search
        (its velocity is unknown), so a full search runs while one is a rival
        (:meth:`update`).
        """
        o = self.options
        disp = max(1.0, chi2_min)
        top = max((h.log_w for h in self.hypotheses), default=0.0)
        leader = self._leader()
        for f in fixes:
            if any(np.linalg.norm(h.position_m - f.position_m) < o.merge_m for h in self.hypotheses):
                continue
            data = -0.5 * ev.k_eff * (f.chi2 - chi2_min) / disp
            log_w = (top if self.hypotheses else 0.0) - np.log(o.birth_evidence) + data
            h = Hypothesis.born(f.position_m, self._fix_cov(f.position_m), motion=o.motion, seq=seq,
                                log_w=log_w)
            h.chi2_recent.append(f.chi2)
            if leader is not None and o.confirm_captures > 1 and (
                    np.linalg.norm(f.position_m - leader.position_m) > self._reach(leader, dt)
                    or (o.confirm_births and o.drift_ratio > 0 and leader.confirmed
                        and leader.innovation(
                        f.position_m, self._fix_cov(f.position_m))[0] > o.gate_sigma**2 * 3.0)):
                h.confirmed = False
                h.wins = int(f.chi2 <= chi2_min
                             and self._clearly_better(f.chi2, self._leader_chi2(leader, seq)))
            self.hypotheses.append(h)

    def _score(self, h: Hypothesis, f: Fix, k_eff: float, chi2_min: float) -> float:
        """A fix's log posterior for a hypothesis: its fit against the capture's best, and
        its Mahalanobis distance from the hypothesis' prediction (the weights' terms)."""
        r_cov = self._fix_cov(f.position_m) if f.cov is None else f.cov
        m2, _ = h.innovation(f.position_m, r_cov)
        return -0.5 * k_eff * (f.chi2 - chi2_min) / max(1.0, chi2_min) - 0.5 * m2

    def _associate(self, fixes: list[tuple[Hypothesis, Fix]], free: list[Fix], k_eff: float,
                   chi2_min: float, keep: set[int] | None = None, seq: int = 0
                   ) -> list[tuple[Hypothesis, Fix]]:
        """Each locally measured hypothesis takes, of its local fix and the full search's
        fixes inside its gate, the one of the highest posterior (fit and motion together);
        a full search's fix so taken is consumed (``free`` shrinks), not born.

        The local search covers the prediction's 3 sigma; after a sharp turn (a walker
        turning at a wall, 10 m/s^2) the truth lies outside it and the local fix sits on
        the best fit inside (seed 1203, capture 58: 16 cm off, chi^2 1.07, where the
        full search's fix 1 cm from the truth fits 0.83). As a birth that fix started
        ln 1000 behind and the track stayed off for captures; as the same hypothesis'
        other possible measurement it pays only its distance from the prediction.
        A sibling split at this capture (ids in ``keep``) keeps its fix: it stands for the
        prediction against its twin's far fix (:meth:`_split`); a hypothesis that takes a
        full search's fix farther than ``split_m`` from its prediction splits the same way,
        its sibling keeping the local fix (:meth:`_split_associated`).
        """
        o = self.options
        out = []
        for h, f in fixes:
            if keep and id(h) in keep:
                out.append((h, f))
                continue
            best, score = f, self._score(h, f, k_eff, chi2_min)
            j_best = -1
            for j, g in enumerate(free):
                m2, _ = h.innovation(g.position_m, self._fix_cov(g.position_m))
                if m2 > o.gate_sigma**2 * 3.0:
                    continue
                sc = self._score(h, g, k_eff, chi2_min)
                if sc > score:
                    best, score, j_best = g, sc, j
            if j_best >= 0:
                free.pop(j_best)
                out.extend(self._split_associated(h, f, best, seq))
            out.append((h, best))
        return out

    def _split_unsearched(self, h: Hypothesis, g: Fix, ev: Evidence, seq: int
                          ) -> list[tuple[Hypothesis, Fix]]:
        """Where ``h``, too uncertain for a local search, took the full search's fix ``g``
        nearest to its prediction and farther than ``split_m`` from it, a sibling measured
        within ``split_radius_m`` of the prediction keeps the prediction (seed 1703 with the
        range scale, capture 189: the track's region was wider than ``max_search_m``, it took
        a full search's fix 30 cm off and ran away from the truth, ``ok`` to 80 cm; round 3's
        ridge snap at seed 12's 121 was the same path)."""
        o = self.options
        if not self._splits_at(h, g):
            return []
        f = self.measurer.local(ev, h.position_m, o.split_radius_m,
                                prior_cov=self._innovation_cov(h))
        if float(np.linalg.norm(f.position_m - g.position_m)) < o.merge_m:
            return []
        return [self._sibling(h, f, seq)]

    def _split_associated(self, h: Hypothesis, f: Fix, g: Fix, seq: int
                          ) -> list[tuple[Hypothesis, Fix]]:
        """Where ``h`` took a full search's fix ``g`` farther than ``split_m`` from its
        prediction instead of its local fix ``f``, a sibling keeps ``f`` (the same split as
        :meth:`_split`; seed 1703 with the range scale, capture 189: the track took a fix
        30 cm off that fitted better and ran away from the truth to 1.4 m, ``ok`` to 80 cm)."""
        if not self._splits_at(h, g) \
                or float(np.linalg.norm(g.position_m - f.position_m)) < self.options.merge_m:
            return []
        return [self._sibling(h, f, seq)]

    def _split(self, h: Hypothesis, f: Fix, ev: Evidence, radius: float, seq: int
               ) -> list[tuple[Hypothesis, Fix]]:
        """A sibling of ``h`` measured close to its prediction, where ``h``'s local fix went
        farther than ``split_m`` from it (the prediction is kept as a second hypothesis; the
        weights and the next captures decide). Only for a confirmed hypothesis, and only where
        the sibling's fix is not the same place (``merge_m``)."""
        o = self.options
        if not self._splits_at(h, f):
            return []
        g = self.measurer.local(ev, h.position_m, min(radius, o.split_radius_m),
                                prior_cov=self._innovation_cov(h))
        if float(np.linalg.norm(g.position_m - f.position_m)) < o.merge_m:
            return []
        return [self._sibling(h, g, seq)]

    def _splits_at(self, h: Hypothesis, far: Fix) -> bool:
        """Whether the fix ``far`` that ``h`` took (or would take) splits it: the split is on,
        ``h`` is confirmed and ``far`` lies farther than ``split_m`` from its prediction."""
        o = self.options
        if not (o.split_distance_m > 0 and h.confirmed
                and float(np.linalg.norm(far.position_m - h.position_m)) > o.split_distance_m):
            return False
        if o.split_sigma <= 0:
            return True
        # a family splits once per split_captures: the prediction's sibling (a copy of the
        # track that left it) carries the old velocity, and its next local fix may move as far
        # to the place the twin's data agree with (seed 12, 122); splitting again would make
        # the stale prediction the track
        # the stale prediction the track (unless the far fix joins the family's twin that
        # waits for confirmation: then it is that place's data again, not the sibling's)
        recent = h.split_id is not None and self._last_seq is not None \
            and self._last_seq - h.split_seq < o.split_captures \
            and not any(t.split_id == h.split_id and not t.confirmed
                        and np.linalg.norm(t.position_m - far.position_m) < o.split_distance_m
                        for t in self.hypotheses)
        return not recent and self._excludes_prediction(h, far)

    def _excludes_prediction(self, h: Hypothesis, far: Fix) -> bool:
        """Whether the fix ``far`` is a place apart from ``h``'s prediction, not the same broad
        basin: the prediction lies more than ``split_sigma`` of the fix's own standard
        deviations from it across the line of sight (the fix's covariance is the region's
        landscape, :meth:`~workbench.track.measure.LocatorMeasurer.local`). A fix far along
        a flat ridge whose landscape reaches back to the prediction (seed 12, capture 120:
        11 cm from it, 8 cm sd along the ridge) is one uncertain measurement, which the
        Kalman update weighs against the prediction; a sharp fix far from it (121: 19 cm
        off, 2.5 cm sd) is a second place the receiver may be."""
        r = self._fix_cov(far.position_m) if far.cov is None else far.cov
        u = far.position_m - self.measurer.base_position()
        u = u / max(float(np.linalg.norm(u)), 1e-9)
        d = h.position_m - far.position_m
        d = d - (d @ u) * u  # across the line of sight (the sphere's radius is the LoS's)
        m2 = float(d @ np.linalg.solve(r, d))
        return m2 > self.options.split_sigma ** 2

    def _sibling(self, h: Hypothesis, f: Fix, seq: int) -> tuple[Hypothesis, Fix]:
        """``h``'s sibling born at ``seq`` with the fix ``f``, in ``h``'s family (a split of a
        sibling stays in its family; a first split starts a new one)."""
        if h.split_id is None:
            self._splits += 1
        sib = h.branch(self._splits if h.split_id is None else h.split_id, seq)
        if self.options.split_confirms:
            # the far place must fit clearly better confirm_captures captures in a row, as a
            # jump must, before it is reported; the prediction's sibling stays the track
            h.confirmed, h.wins, h.born_seq = False, 0, seq
        return sib, f

    def _sibling_is_rival(self, h: Hypothesis, best: Hypothesis, seq: int) -> bool:
        """A sibling of the reported track (one split, :meth:`_split`) measured at this
        capture whose fit is within ``clear_chi2_ratio`` of the track's: the data do not
        tell the two places apart. For ``split_captures`` captures after the family's latest
        split; later the weights alone decide."""
        if h.split_id is None or h.split_id != best.split_id or not h.confirmed \
                or seq - max(h.split_seq, best.split_seq) >= self.options.split_captures:
            return False
        c_best = self._leader_chi2(best, seq)
        c_h = self._leader_chi2(h, seq)
        if c_best is None or c_h is None or c_h > self.options.clear_chi2_ratio * c_best:
            return False
        # a sibling that fits worse and whose fix is farther from its prediction (Mahalanobis)
        # than the track's is dominated on both terms of the weights: no alternative
        return c_h <= c_best or h.last_m2 < best.last_m2

    def _prune(self) -> None:
        o = self.options
        hs = sorted(self.hypotheses, key=lambda h: -h.log_w)
        # the reported track is not dropped for a jump not yet confirmed that leads it: the
        # jump is reported only once confirmed, and without the track nothing would be left
        # to report but the unconfirmed jump (a far mode fitting clearly better a few
        # captures, then worse). Unless the jump fitted clearly better at every capture since
        # its birth (a real jump: the old place no longer fits; it is then reported, as
        # ``ambiguous`` until confirmed).
        keep = self._leader()
        kept: list[Hypothesis] = []
        for h in hs:
            if h.coasted_run > o.max_coast:
                continue
            near = [k for k in kept if np.linalg.norm(h.position_m - k.position_m) < o.merge_m]
            if near:
                # one place: a split's far twin that the prediction's sibling has caught up
                # with is the track, not a jump (not so a birth that reached it: seed 12's
                # range-scaled 122, the full search's fix on the ridge)
                if h.split_id is not None and h.split_id == near[0].split_id:
                    near[0].confirmed = near[0].confirmed or h.confirmed
                continue
            if kept and h.log_w < kept[0].log_w - 30.0 and not (
                    h is keep and h.confirmed and not self._clean_jump(kept[0])):
                continue
            kept.append(h)
            if len(kept) >= o.max_hypotheses:
                break
        # a split's far twin whose confirmed family is gone (the prediction's sibling pruned:
        # its fits fell far behind) is the track: it is within reach, not a jump
        families = {h.split_id for h in hs if h.confirmed and h.split_id is not None
                    and h not in kept}
        if families and not any(k.confirmed and k.split_id in families for k in kept):
            for k in kept:
                if k.split_id in families:
                    k.confirmed = True
        if kept:
            top = kept[0].log_w
            for h in kept:
                h.log_w -= top
        self.hypotheses = kept

    # -- the driver ---------------------------------------------------------------------

    def update(self, capture: Any, *, seq: int) -> TrackUpdate:
        """Track one capture (sequence number ``seq``); returns the best hypothesis' state."""
        t_start = time.perf_counter()
        o = self.options
        dt, gap = self._dt(seq)
        self._last_seq = seq
        for h in self.hypotheses:  # 1. predict
            h.predict(dt, o.motion)
        ev = self.measurer.prepare(capture)  # 2. measure
        searched = "none"
        chi2_best: float | None = None
        result = None
        if ev.status != "ok":
            for h in self.hypotheses:
                h.coast(seq)
        else:
            fixes: list[tuple[Hypothesis, Fix]] = []
            unsearched: list[Hypothesis] = []
            for h in self.hypotheses:
                r = self._search_radius(h)
                if r > o.max_search_m:
                    unsearched.append(h)  # too uncertain for a local search: the full search
                    continue
                f = self.measurer.local(ev, h.position_m, r, prior_cov=self._innovation_cov(h))
                fixes.append((h, f))
                fixes.extend(self._split(h, f, ev, r, seq))
            kept_ids = {id(h) for h in self.hypotheses}
            self.hypotheses.extend(h for h, _ in fixes if id(h) not in kept_ids)  # splits
            searched = "local" if fixes else "none"
            need_full = not fixes or self._since_full >= o.full_every > 0
            # A rival that may take over (a birth not yet decided: its velocity is unknown, so
            # its region is too wide for a local search) is measured by the full search: left
            # unmeasured it would coast, and the data could not decide (seed 1203's wrong lock).
            top = max(h.log_w for h in self.hypotheses) if self.hypotheses else 0.0
            reach = np.log(o.birth_evidence) + np.log(o.ambiguity_evidence)
            if any(h.log_w > top - reach for h in unsearched):
                need_full = True
            if fixes:
                h0, f0 = max(fixes, key=lambda t: (t[0].confirmed, t[0].log_w))
                ref = float(np.median(h0.chi2_recent)) if h0.chi2_recent else f0.chi2
                if f0.chi2 > o.lost_chi2_ratio * max(ref, 0.5) or f0.edge \
                        or self._drifting(h0, f0):
                    need_full = True
            full_fixes: list[Fix] = []
            if need_full:  # 3. full search
                ev, full_fixes = self.measurer.full(ev)
                result = ev.result
                searched = "full"
                self._since_full = 0
            else:
                self._since_full += 1
            # A capture that no searched position explains (the locator's goodness-of-fit
            # test: a blocked LoS puts every candidate on a reflection's sphere) measures
            # nothing: the hypotheses coast over it.
            chi2_all = [f.chi2 for _, f in fixes] + [f.chi2 for f in full_fixes]
            if chi2_all and not self.measurer.plausible(ev, min(chi2_all)):
                chi2_best = float(min(chi2_all))
                fixes, full_fixes, chi2_all = [], [], []
                ev = dataclasses.replace(ev, message="no searched position explains the capture "
                                         "(line of sight blocked?)")
            if chi2_all:
                chi2_min = float(min(chi2_all))
                chi2_best = chi2_min
                disp = max(1.0, chi2_min)
                measured = {id(h) for h, _ in fixes}
                # a hypothesis without a local search takes the full search's fix inside its
                # gate (after a gap or a coast its prediction was too uncertain to search)
                free = list(full_fixes)
                for h in list(self.hypotheses):
                    if id(h) in measured or not free:
                        continue
                    d2 = [h.innovation(f.position_m, self._fix_cov(f.position_m))[0] for f in free]
                    j = int(np.argmin(d2))
                    if d2[j] <= o.gate_sigma**2 * 3.0:
                        g = free.pop(j)
                        fixes.append((h, g))
                        measured.add(id(h))
                        for h2, f2 in self._split_unsearched(h, g, ev, seq):
                            self.hypotheses.append(h2)
                            fixes.append((h2, f2))
                            measured.add(id(h2))
                if o.associate_full_fixes and free:
                    fixes = self._associate(fixes, free, ev.k_eff, chi2_min,
                                            keep={id(h) for h in self.hypotheses
                                                  if id(h) not in kept_ids}, seq=seq)
                    now = {id(h) for h in self.hypotheses}
                    for h, _ in fixes:  # the siblings of associated splits
                        if id(h) not in now:
                            self.hypotheses.append(h)
                            measured.add(id(h))
                full_fixes = free
                self._confirm({id(h): -f.chi2 for h, f in fixes})
                for h, f in fixes:  # 4. update and weigh
                    r_cov = self._fix_cov(f.position_m) if f.cov is None else f.cov
                    m2, _ = h.innovation(f.position_m, r_cov)
                    h.log_w += -0.5 * ev.k_eff * (f.chi2 - chi2_min) / disp - 0.5 * m2
                    h.last_m2 = m2
                    h.update(f.position_m, r_cov, seq, r_true=self._scaled_r(f.position_m, r_cov))
                    h.chi2_recent = (h.chi2_recent + [f.chi2])[-10:]
                for h in self.hypotheses:
                    if id(h) not in measured:
                        # a measured capture that has no fix for it: missed, as unlikely as
                        # a birth (left unpenalised, an unmeasured rival would gain on every
                        # hypothesis the capture measured)
                        h.log_w -= np.log(o.birth_evidence)
                        h.coast(seq)
                self._births(full_fixes, ev, seq, chi2_min, dt)
            else:
                for h in self.hypotheses:
                    h.coast(seq)
        self._prune()  # 5. prune
        upd = self._report(seq, ev, searched, gap, chi2_best, result, t_start)  # 6. report
        if self.range_scale is not None:  # 7. the range scale (option)
            range_scale_step(self, ev, upd)
        self.updates.append(upd)
        return upd

    def _report(self, seq: int, ev: Evidence, searched: str, gap: int, chi2: float | None,
                result: Any, t_start: float) -> TrackUpdate:
        o = self.options
        if not self.hypotheses:
            status: TrackStatus = "bad_capture" if ev.status == "bad_capture" else "no_los"
            return TrackUpdate(seq=seq, status=status, message=ev.message or "no track",
                               searched=searched, gap=gap, d_los_m=ev.d_los_m, result=result,
                               elapsed_s=time.perf_counter() - t_start)
        best = self._leader() or self.hypotheses[0]
        self.best_history.append((seq, best))
        noise_scale = self._noise_scale  # the scales this capture's updates used
        self._record_innovation(best, seq)
        coasted = bool(best.history[-1].coasted)
        rivals = [h for h in self.hypotheses if h is not best
                  and np.linalg.norm(h.position_m - best.position_m) > 2 * o.merge_m
                  and ((h.log_w > best.log_w - np.log(o.ambiguity_evidence)
                        and self._jump_is_rival(h, best, seq))
                       or self._jump_contests(h, best, seq)
                       or self._sibling_is_rival(h, best, seq))]
        alts = [h.position_m.copy() for h in rivals]
        if coasted:
            status, msg = "coasted", (ev.message or "not measured") + ": predicted over"
        elif not best.confirmed:
            status, msg = "ambiguous", "a jump not yet confirmed"
        elif alts:
            status, msg = "ambiguous", f"{len(alts)} other track(s) fit as well"
        else:
            status, msg = "ok", ""
        cov = best.covariance.copy()
        range_sd = self._range_sd()
        cov[:3, :3] += self.consider_cov(best.position_m, range_sd)
        return TrackUpdate(seq=seq, status=status, message=msg, position_m=best.position_m.copy(),
                           velocity_mps=best.velocity_mps.copy(), covariance=cov,
                           accuracy_m=float(np.sqrt(np.trace(cov[:3, :3]))), coasted=coasted,
                           searched=searched, alternatives_m=alts,
                           alternatives_log_ratio=[float(h.log_w - best.log_w) for h in rivals],
                           n_hypotheses=len(self.hypotheses),
                           gap=gap, d_los_m=ev.d_los_m, chi2=chi2, result=result,
                           elapsed_s=time.perf_counter() - t_start, range_sd=range_sd,
                           noise_scale=noise_scale)

    # -- the covariance's honesty (TrackOptions.noise_window, range_sd) --------------------

    def _los(self, z: np.ndarray) -> np.ndarray:
        """(3,): the unit line of sight from the base station to z."""
        u = z - self.measurer.base_position()
        return u / max(float(np.linalg.norm(u)), 1e-9)

    def _frame(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, T): the unit line of sight at z and the projector across it."""
        u = self._los(z)
        return u, np.eye(3) - np.outer(u, u)

    @property
    def noise_scales(self) -> tuple[float, float]:
        """(radial, across) scales of R in force (1, 1: the fixes as stated)."""
        return self._noise_scale

    def _next_noise_scales(self) -> tuple[float, float]:
        """(radial, across) scales of R for the next capture: the median-matching scale
        of the reported track's last ``noise_window`` innovations (:func:`_median_scale`; 1
        where off or too few), but falling by at most a factor 1 - 1/noise_window per
        capture from the scale in use. (The prediction covariances the estimate holds
        follow the scale with a lag; without the limit the radial scale of a scripted walk
        with 3 cm fixes against a stated 4 mm fell from 50 to 1 within three captures and
        back, the radial variance with it.)"""
        o = self.options
        rec = self._innovations[-o.noise_window:] if o.noise_window else []
        if len(rec) < max(1, o.noise_window // 4):
            return 1.0, 1.0
        # per capture: (nu, s0, R) along the line of sight (1-d) and across it (2-d)
        ml = tuple(_median_scale(np.array([row[c][0] for row in rec]),
                                 np.array([row[c][1] for row in rec]),
                                 np.array([row[c][2] for row in rec]), o.max_noise_scale)
                   for c in (0, 1))
        keep = 1.0 - 1.0 / o.noise_window
        old = self._noise_scale
        return (max(ml[0], old[0] * keep, 1.0), max(ml[1], old[1] * keep, 1.0))

    def _scaled_r(self, z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """R scaled by :attr:`noise_scales`: M R M with M = sqrt(l_r) u u^T + sqrt(l_t) T."""
        lr, lt = self._noise_scale
        if lr == 1.0 and lt == 1.0:
            return r
        u, t = self._frame(np.asarray(z, float))
        m = np.sqrt(lr) * np.outer(u, u) + np.sqrt(lt) * t
        return m @ r @ m

    def _record_innovation(self, h: Hypothesis, seq: int) -> None:
        """Keep the reported track's innovation at this capture, its prediction's covariance
        and the fix's stated R (the terms of :meth:`_next_noise_scales`), and set the next
        capture's scales. The innovations are the reported track's: the fixes' noise is
        the capture stream's, and a new hypothesis (a re-acquisition) keeps what the
        stream said."""
        st = h.history[-1]
        if self.options.noise_window == 0 or st.seq != seq or st.z is None or st.nu is None \
                or st.s0 is None or st.r is None:
            return
        u, _ = self._frame(st.z)
        e1 = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 = e1 / np.linalg.norm(e1)
        row = tuple((b.T @ st.nu, b.T @ st.s0 @ b, b.T @ st.r @ b)
                    for b in (u[:, None], np.column_stack([e1, np.cross(u, e1)])))
        self._innovations = (self._innovations + [row])[-self.options.noise_window:]
        self._noise_scale = self._next_noise_scales()

    def _range_sd(self) -> float:
        """The relative sound-speed sd in force (TrackOptions.range_sd)."""
        o = self.options
        if o.range_sd is not None:
            return float(o.range_sd)
        prior = getattr(self.measurer, "range_scale_prior_sd", None)
        return float(prior()) if callable(prior) else 0.0

    def consider_cov(self, x: np.ndarray, range_sd: float) -> np.ndarray:
        """(3, 3): the covariance a common relative sound-speed error of sd ``range_sd``
        gives a position x: every range scales, so x moves along its line of sight by
        range_sd |x - base| (Schmidt's consider covariance, J Sigma J^T with
        J = x - base)."""
        d = np.asarray(x, float) - self.measurer.base_position()
        return range_sd**2 * np.outer(d, d)

    def track(self, captures: Iterable[tuple[int, Any]]) -> Iterator[TrackUpdate]:
        """Track (seq, capture) pairs in order, yielding an update for each."""
        for seq, cap in captures:
            yield self.update(cap, seq=seq)


#: the median of chi^2 with 1 and 2 degrees of freedom
_CHI2_MEDIAN = {1: 0.454936423119572, 2: 2.0 * float(np.log(2.0))}


def _median_scale(nu: np.ndarray, s0: np.ndarray, r: np.ndarray, cap: float) -> float:
    """The scale l in [1, cap] at which the median of the innovations' normalised squares
    nu_k^T (s0_k + l r_k)^-1 nu_k (``nu`` (n, d), ``s0`` and ``r`` (n, d, d)) is the median
    of chi^2 with d degrees of freedom: 1 where even l = 1 leaves them within it. The median,
    not the mean: one innovation of a turn the motion model missed (a walker turning at a
    wall, 10 m/s^2) is the prediction's error, not the fixes', and must not widen R for the
    whole window (the mean did: on the true-parameters walks the radial scale was above 1 on
    half the captures, p90 16-28). Bisection in log l (each normalised square falls with l)."""
    target = _CHI2_MEDIAN[nu.shape[1]]

    def excess(lam: float) -> float:
        nis = np.einsum("ki,ki->k", nu, np.linalg.solve(s0 + lam * r, nu[:, :, None])[:, :, 0])
        return float(np.median(nis)) - target

    if excess(1.0) <= 0.0:
        return 1.0
    if excess(cap) >= 0.0:
        return float(cap)
    lo, hi = 0.0, float(np.log(cap))
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if excess(float(np.exp(mid))) > 0.0:
            lo = mid
        else:
            hi = mid
    return float(np.exp(0.5 * (lo + hi)))


def replace_options(tracker: Tracker, **changes: Any) -> TrackOptions:
    """The tracker's options with some changed (validated)."""
    return dataclasses.replace(tracker.options, **changes).validated()
