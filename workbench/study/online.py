"""Online calibration: the room-wide parameters refined from a stream of located captures.

Issue 10, item 2. The live locator (``workbench locate --refine-room``) and the
viewer hand every located capture to an :class:`OnlineCalibrator`
(:meth:`~OnlineCalibrator.add`). It keeps a bounded window of the most recent
captures whose fit was good (status ``ok``, chi^2 per sample below
:attr:`OnlineOptions.max_chi2`): their raw samples, the located position and the
sound speed the locator fitted. Every :attr:`OnlineOptions.every` new captures
(:meth:`~OnlineCalibrator.due`) the caller runs :meth:`~OnlineCalibrator.refit`,
off the capture path if it likes (the object is thread-safe: ``add`` copies
into the window under a lock, ``refit`` works on a snapshot).

A refit is a self-mode calibration (:mod:`workbench.study.calibrate`) of the
window, with its building blocks: the weighted residuals of
:mod:`workbench.study.objective` over the room-wide parameters and every
capture's position and tilt (bundle adjustment, sparse Jacobian), grid scans
of the parameters whose objective ripples (screened by leaving each capture out:
the only one that alone moves the x or y scan's minimum by more than :data:`LOO_STEPS`
of its steps is rejected, :func:`_scan_screened`; on by default), robust weights (a capture whose
chi^2 is more than 3 times the median is down-weighted, beyond 10 times
rejected), and the uncertainty from the curvature at the solution. As self mode, it
puts a Gaussian prior on every stated value but the temperature
(:data:`~workbench.study.fitparams.PRIOR_SIGMA`: the room's sizes to a tape
measure's 1 cm), weighed against the data as ``calibrate`` weighs it, and finds the
temperature by a profile along the sound speed's valley (a higher sound speed is
matched almost exactly by the geometry scaled about the base station:
:func:`~workbench.study.calibrate.along_valley`), every capture's position and tilt
fitted again at each grid temperature (:data:`PROFILE_FIRST`, :data:`PROFILE_NEXT`).
It differs in three ways that make it cheap enough for a stream:

* the captures are not located again: the live locator already did, and the
  positions enter the fit scaled about the base station by the ratio of the
  sound speeds (the fitted one over the one the locator used), as in self mode;
* the first refit scans the full ranges, later ones only a narrow range about
  the last accepted values (the window moves slowly); self mode's alternation of
  locate and fit is the stream itself: the captures after an accepted fit are
  located (or tracked) with it;
* by default only the parameters a walk determines well are fitted
  (:data:`DEFAULT_ONLINE_FIT`: temperature, room size, floor and ceiling
  reflection); ``fit`` takes the names of ``workbench calibrate --fit``.

A refit is *accepted* (a new revision of the scene) when it improves the
window's chi^2 on both the stated scene and the current revision; parameters
whose 1-sigma uncertainty exceeds their resolution
(:data:`~workbench.study.fitparams.FIT_PARAMETERS`) are left as stated, as
``calibrate`` does, and never written (:meth:`~OnlineCalibrator.write`).

Memory: at most ``window`` captures (each its raw samples, ~25 kB for 50 ms at
250 kHz) and the current fit; nothing grows with the length of the stream.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..scene import Scene
from .calibrate import (
    _PROFILE,
    _SCANS,
    CalibrationError,
    _chi2,
    _fit,
    _Problem,
    _profile_temperature,
    _pulse_width,
    _robust,
    _scan,
    _temperature_of,
    _uncertainty,
    _variables,
    capture_speed,
    header_lines,
)
from .fitparams import FIT_PARAMETERS, apply_offsets, expand_fit, scene_is_physical, stated_value
from .objective import CalCapture, Measured, Predictor, measure, stated_chain

__all__ = ["DEFAULT_ONLINE_FIT", "OnlineOptions", "OnlineFit", "OnlineCalibrator", "RefitThread",
           "fit_lines"]

#: What a walk determines well: the air (through the sound speed), the room's size and
#: the two large horizontal surfaces (the floor and ceiling echoes every capture has).
DEFAULT_ONLINE_FIT: tuple[str, ...] = ("temperature_c", "room.size_m", "room.reflection.z0",
                                       "room.reflection.z1")


@dataclass(frozen=True)
class OnlineOptions:
    """How the online calibrator chooses captures and when it refits.

    fit : parameter names or groups as ``workbench calibrate --fit`` takes them.
    every : refit after this many new captures entered the window.
    window : at most this many (the most recent good) captures are kept and fitted.
    min_captures : no refit with fewer captures in the window.
    max_chi2 : a located capture enters only with status ``ok`` and a chi^2 per sample
        (``LocateResult.chi2``) at most this.
    max_nfev : least-squares evaluations per fit (each one predicts every capture).
    leave_one_out : the room-size scan's leave-one-out screen (:func:`_scan_screened`,
        :func:`dragging_capture`): a capture that alone moves the x or y scan's minimum,
        against a window that agrees, is rejected. On by default
        (``--refine-no-leave-one-out`` turns it off).
    """

    fit: tuple[str, ...] = DEFAULT_ONLINE_FIT
    every: int = 10
    window: int = 24
    min_captures: int = 10
    max_chi2: float = 3.0
    max_nfev: int = 8
    #: the room-size scan's leave-one-out screen; on by default since it tells a tie (two
    #: or more captures that each alone move the scan) from a drag (tracked walk 61: its
    #: first version rejected a good capture there, and the room's x moved by 1 cm)
    leave_one_out: bool = True

    def validated(self) -> OnlineOptions:
        for name in ("every", "window", "min_captures", "max_nfev"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ParameterError(f"online calibration: {name} must be a positive integer, "
                                     f"got {v!r}")
        if self.min_captures > self.window:
            raise ParameterError(f"online calibration: min_captures {self.min_captures} exceeds "
                                 f"the window of {self.window}")
        if not (np.isfinite(self.max_chi2) and self.max_chi2 > 0):
            raise ParameterError(f"online calibration: max_chi2 must be positive, got "
                                 f"{self.max_chi2!r}")
        expand_fit(list(self.fit))  # unknown names: ParameterError
        return self


@dataclass(frozen=True)
class _Entry:
    cap: CalCapture
    position_m: np.ndarray  # located
    speed_m_s: float  # the sound speed the locator used for it


@dataclass(frozen=True)
class OnlineFit:
    """One refit of the window.

    values, sigma : fitted value and 1-sigma uncertainty per parameter (natural units;
        an undetermined one has its stated value and its sigma, possibly inf).
    chi2_stated, chi2_previous, chi2_after : weighted chi^2 per sample of the window's
        used captures with the stated scene, the revision in force before, and this fit.
    accepted : whether it became the current revision (``revision`` is then its number).
    """

    revision: int
    accepted: bool
    scene: Scene
    values: dict[str, float]
    sigma: dict[str, float]
    stated_values: dict[str, float]
    undetermined: dict[str, str]
    tied: list[list[str]]
    chi2_stated: float
    chi2_previous: float
    chi2_after: float
    used: list[int]
    rejected: dict[int, str]
    seen: int
    elapsed_s: float
    reason: str = ""
    warnings: list[str] = field(default_factory=list)
    #: the temperature profile along the sound speed's valley: (temperature degC, cost) per
    #: grid point (cost: the data's chi^2 plus the priors, position and tilt refitted)
    profile: list[tuple[float, float]] = field(default_factory=list)
    #: each parameter's uncertainty in parts, as :class:`~workbench.study.calibrate.
    #: CalibrationResult`'s (the header states them)
    sigma_parts: dict[str, dict[str, float]] = field(default_factory=dict)

    def report(self) -> dict[str, Any]:
        """JSON-serialisable (an infinite sigma is null)."""
        def fin(v: float | None) -> float | None:
            return v if v is not None and np.isfinite(v) else None

        return {"revision": self.revision, "accepted": self.accepted, "reason": self.reason,
                "parameters": {n: {"stated": self.stated_values[n], "fitted": self.values[n],
                                   "sigma": fin(self.sigma.get(n)),
                                   "unit": FIT_PARAMETERS[n].unit,
                                   "determined": n not in self.undetermined}
                               for n in self.stated_values},
                "tied": self.tied, "chi2_per_sample_stated": self.chi2_stated,
                "chi2_per_sample_previous": self.chi2_previous,
                "chi2_per_sample_after": self.chi2_after, "captures_used": self.used,
                "captures_rejected": {str(k): v for k, v in self.rejected.items()},
                "captures_seen": self.seen, "elapsed_s": round(self.elapsed_s, 2),
                "warnings": self.warnings,
                "temperature_profile": [[round(t, 3), round(c, 2)] for t, c in self.profile]}

    def header(self, stated_name: str) -> list[str]:
        """Comment lines for the fitted scene file (as ``workbench calibrate`` writes)."""
        lines = [f"Calibrated online (revision {self.revision}) from {len(self.used)} captures "
                 f"of scene {stated_name!r} ({self.seen} captures seen).",
                 f"Fit quality (weighted chi^2 per sample): before {self.chi2_stated:.3f}, "
                 f"after {self.chi2_after:.3f}."]
        return lines + header_lines(self)


def keep_previous(variables: list[list[str]], undetermined: dict[str, str],
                  values: dict[str, float], sigma: dict[str, float],
                  previous: OnlineFit | None) -> dict[str, str]:
    """Keep the previous revision's value of what this window could not determine.

    For every fitted variable (a list of tied names) that is undetermined now but was
    determined by ``previous``, its names move from ``undetermined`` (edited in place)
    to the returned ``{name: why}``, and ``values`` / ``sigma`` (edited in place) take
    the previous revision's. A parameter nobody determined stays undetermined (its
    stated value), so a window that cannot decide never undoes an earlier one.
    """
    kept: dict[str, str] = {}
    if previous is None:
        return kept
    for vs in variables:
        if all(n in undetermined and n in previous.values and n not in previous.undetermined
               for n in vs):
            for n in vs:
                kept[n] = undetermined.pop(n)
                values[n] = previous.values[n]
                sigma[n] = previous.sigma[n]
    return kept


class OnlineCalibrator:
    """A bounded window of good located captures and the room's fit to it (module docstring).

    ``scene`` is the stated scene (what the user gave); :attr:`scene_now` the current
    revision's (the stated one until a refit is accepted).
    """

    def __init__(self, scene: Scene, options: OnlineOptions | None = None) -> None:
        self.stated = scene
        self.options = (options or OnlineOptions()).validated()
        names = expand_fit(list(self.options.fit))
        self.warnings: list[str] = []
        for which in ("transmitter", "receiver"):
            if getattr(scene, which).kind != "resonator":
                dropped = [n for n in names if n.startswith(f"transducers.{which}.")]
                if dropped:
                    names = [n for n in names if n not in dropped]
                    self.warnings.append(f"the {which} is a measured response: its center_hz "
                                         "and q are not fitted")
        if not names:
            raise ParameterError("online calibration: nothing to fit")
        self.names = names
        self._window: deque[_Entry] = deque(maxlen=self.options.window)
        self._lock = threading.Lock()
        self._since = 0  # captures added since the last refit began
        self.seen = 0  #: located captures offered to add()
        self.added = 0  #: captures that entered the window
        self.refits = 0  #: refits run
        self.current: OnlineFit | None = None  #: the accepted fit in force
        self.last: OnlineFit | None = None  #: the last refit, accepted or not
        self._chain = stated_chain(scene)
        self._width = _pulse_width(self._chain)

    # ------------------------------------------------------------------ the stream

    @property
    def revision(self) -> int:
        """0 for the stated scene, then 1, 2, ... per accepted refit."""
        cur = self.current
        return 0 if cur is None else cur.revision

    @property
    def scene_now(self) -> Scene:
        cur = self.current
        return self.stated if cur is None else cur.scene

    def __len__(self) -> int:
        return len(self._window)

    def add(self, capture: CalCapture, result: Any) -> bool:
        """Offer a located capture (``result``: its :class:`~workbench.match.LocateResult`).

        Returns whether it entered the window (status ``ok``, a position, chi^2 at most
        ``max_chi2``). The samples are copied: the caller may reuse its buffers.
        """
        self.seen += 1
        pos = getattr(result, "position_m", None)
        chi2 = getattr(result, "chi2", None)
        if (getattr(result, "status", None) != "ok" or pos is None
                or chi2 is None or not chi2 <= self.options.max_chi2):
            return False
        speed = getattr(result, "speed_m_s", None)
        if speed is None or not np.isfinite(speed) or speed <= 0:
            speed = capture_speed(self.scene_now, capture)
        cap = replace(capture, samples=np.array(capture.samples, copy=True), truth_m=None)
        with self._lock:
            self._window.append(_Entry(cap, np.array(pos, dtype=float), float(speed)))
            self._since += 1
            self.added += 1
        return True

    @property
    def pending(self) -> int:
        """Captures that entered the window since the last refit began."""
        return self._since

    def due(self) -> bool:
        """Whether a refit should run now (``every`` new captures, enough in the window)."""
        with self._lock:
            return (self._since >= self.options.every
                    and len(self._window) >= self.options.min_captures)

    # ------------------------------------------------------------------ the fit

    def refit(self, *, progress: Callable[[], None] | None = None) -> OnlineFit | None:
        """Fit the window now; the fit (accepted or not), or None with too few captures.

        Safe to call from another thread than :meth:`add`'s.
        """
        with self._lock:
            entries = list(self._window)
            self._since = 0
            seen = self.seen
        if len(entries) < self.options.min_captures:
            return None
        t_start = time.perf_counter()
        fit = self._fit(entries, seen, progress)
        fit = replace(fit, elapsed_s=time.perf_counter() - t_start)
        with self._lock:
            self.refits += 1
            if fit.accepted:
                self.current = fit
            self.last = fit
        return fit

    def _fit(self, entries: list[_Entry], seen: int, progress: Callable[[], None] | None
             ) -> OnlineFit:
        stated = self.stated
        caps = [e.cap for e in entries]
        names = list(self.names)
        warnings = list(self.warnings)
        if "temperature_c" in names and all(c.temperature_c is not None for c in caps):
            names.remove("temperature_c")
            warnings.append("temperature_c is not fitted: every frame carries its measured "
                            "temperature")
        stated_values = {n: stated_value(stated, n) for n in names}
        bs = np.asarray(stated.base_position_m, dtype=float)
        chain = self._chain
        c0 = chain.speed_m_s
        # positions as if located at the stated scene's speed (the problem scales them
        # by c(theta) / c(stated) about the base station)
        pos0 = np.array([bs + (e.position_m - bs) * capture_speed(stated, e.cap) / e.speed_m_s
                         for e in entries])
        meas: list[Measured] = []
        keep: list[int] = []
        rejected: dict[int, str] = {}
        for i, (cap, p) in enumerate(zip(caps, pos0, strict=True)):
            d = float(np.linalg.norm(p - bs)) * c0 / capture_speed(stated, cap)
            try:
                meas.append(measure(cap, d, chain=chain))
                keep.append(i)
            except ParameterError as exc:
                rejected[cap.seq] = str(exc)
        caps = [caps[i] for i in keep]
        pos0 = pos0[keep]
        if len(caps) < self.options.min_captures:
            cur = self.current
            return OnlineFit(
                revision=self.revision, accepted=False, scene=self.scene_now,
                values={n: cur.values[n] if cur is not None and n in cur.values else v
                        for n, v in stated_values.items()},
                sigma={n: np.inf for n in names}, stated_values=stated_values,
                undetermined={}, tied=[], chi2_stated=np.inf, chi2_previous=np.inf,
                chi2_after=np.inf, used=[], rejected=rejected, seen=seen, elapsed_s=0.0,
                reason=f"{len(caps)} captures of the window could be measured, a refit needs "
                       f"{self.options.min_captures}", warnings=warnings)
        pulse_m = chain.template.size / chain.adc_rate_hz * c0
        reach = max(float(np.max([(m.k1 + 1) * chain.decimation / chain.adc_rate_hz * c0
                                  + c0 * m.t0_s for m in meas])) + pulse_m, 1.0) if meas else 1.0
        predictor = Predictor(chain, max_distance_m=reach)
        variables, tied = _variables(names, warnings)
        prob = _Problem(stated, caps, meas, pos0, variables, True, predictor,
                        progress if progress is not None else None)
        prob.located_at = stated
        # the stated values as priors (fitparams.PRIOR_SIGMA: the room to a tape measure's
        # 1 cm), weighed against the data as calibrate weighs them
        prob.prior_weight = float(np.sqrt(self._width))
        n_x = prob.n_global + len(caps) * prob.per
        x_stated = np.zeros(n_x)
        chi2_stated_caps = _chi2(prob, x_stated)
        # start: the current revision's values; before any, the located captures' speeds
        prev = self.current
        x = np.zeros(n_x)
        narrow: tuple[str, ...] = ()
        for i, vs in enumerate(variables):
            n = vs[0]
            if prev is not None and n in prev.values and n not in prev.undetermined:
                x[i] = (prev.values[n] - stated_values[n]) / FIT_PARAMETERS[n].scale
                narrow += (n,)
        if prev is None and "temperature_c" in names:
            speeds = [e.speed_m_s for e in entries if e.cap.temperature_c is None]
            if speeds:
                t_start = _temperature_of(float(np.median(speeds)))
                i_t = variables.index(["temperature_c"])
                x[i_t] = (t_start - stated_values["temperature_c"]) / FIT_PARAMETERS[
                    "temperature_c"].scale
        chi2_start = _chi2(prob, x)
        chi2_prev_caps = chi2_start if prev is not None else chi2_stated_caps
        screened = _screen(prob, chi2_start, rejected)

        def robust() -> None:  # calibrate's weights; the screened captures stay out
            _robust(prob, _chi2(prob, x), rejected)
            for i, why in screened.items():
                prob.weights[i] = 0.0
                rejected[prob.caps[i].seq] = why

        # self mode's valley (calibrate.along_valley): the temperature is profiled, each
        # capture's position and tilt fitted again at every grid temperature; the other
        # scanned parameters (room size) are scanned as calibrate does
        profiled = ["temperature_c"] in variables
        skip = ("temperature_c",) if profiled else ()
        if self.options.leave_one_out:
            x = _scan_screened(prob, x, screened, rejected, width=self._width,
                               narrow=prev is not None, narrow_names=narrow, skip=skip)
        else:
            x = _scan(prob, x, narrow=prev is not None, narrow_names=narrow, skip=skip)
        x = _fit(prob, x, max_nfev=self.options.max_nfev)
        edge_t: tuple[float, float, float] | None = None  # (centre, half, step) of the profile
        profile: list[tuple[float, float]] = []
        if profiled:
            i_t = variables.index(["temperature_c"])
            half, step = (PROFILE_NEXT if "temperature_c" in narrow else PROFILE_FIRST)
            centre = stated_values["temperature_c"] + float(x[i_t]) * FIT_PARAMETERS[
                "temperature_c"].scale
            x, grid, costs = _profile_temperature(prob, x, half=half, step=step)
            profile = [(float(t), float(c)) for t, c in zip(grid, costs, strict=True)]
            edge_t = (centre, half, step)
            x = _fit(prob, x, max_nfev=self.options.max_nfev)
        robust()
        if np.any(prob.weights[[i for i in range(len(caps)) if i not in screened]] < 1):
            x = _fit(prob, x, max_nfev=self.options.max_nfev)
            robust()
        # calibrate's honest uncertainty: determined by the noise's curvature, the stated
        # +- the total (the captures' spread, the fixed parameters, the valley's priors)
        unc = _uncertainty(prob, x, self._width)
        sig = unc.noise
        values = prob.values(x[:prob.n_global])
        sigma: dict[str, float] = {}
        parts: dict[str, dict[str, float]] = {}
        undetermined: dict[str, str] = {}
        for i, vs in enumerate(variables):
            for n in vs:
                noise = float(sig[i] * FIT_PARAMETERS[n].scale)
                sigma[n] = float(unc.total[i] * FIT_PARAMETERS[n].scale)
                sc = FIT_PARAMETERS[n].scale
                parts[n] = {"noise": noise, "spread": float(unc.spread[i] * sc),
                            **{f"fixed: {k}": float(abs(d[i]) * sc) for k, d in unc.fixed.items()},
                            **({"valley": float(unc.valley[i] * sc)} if unc.valley is not None
                               else {}),
                            **{k: float(v[i] * sc) for k, v in unc.extra.items() if v[i] > 0}}
                if not noise <= FIT_PARAMETERS[n].resolution:
                    undetermined[n] = (f"not determined by the window: uncertainty "
                                       f"{noise:.3g} {FIT_PARAMETERS[n].unit} > "
                                       f"{FIT_PARAMETERS[n].resolution:g}")
                elif n == "temperature_c" and edge_t is not None:  # the profile's edge
                    c_t, half, step = edge_t
                    if abs(values[n] - c_t) >= half - step / 2:
                        undetermined[n] = (f"not determined by the window: at the edge of "
                                           f"the temperature profile ({c_t:.2f} +- {half:g} "
                                           f"{FIT_PARAMETERS[n].unit})")
                elif n in _SCANS:  # the minimum was not bracketed by the plausible range
                    (half, step), _ = _SCANS[n]
                    if abs(values[n] - stated_values[n]) >= half - step:
                        undetermined[n] = (f"not determined by the window: at the edge of "
                                           f"the range scanned (stated +- {half:g} "
                                           f"{FIT_PARAMETERS[n].unit})")
        # a window that cannot decide a parameter an earlier revision determined keeps
        # that revision's value (and its +-) rather than going back to the stated one
        # (measured: held-out walk 1401's last refit put 21.1 C back to the stated 20 C)
        kept = keep_previous(variables, undetermined, values, sigma, prev)
        for n in kept:  # the kept value's +- and its parts are the earlier revision's
            parts[n] = dict(prev.sigma_parts.get(n, {})) if prev is not None else {}
        for i, vs in enumerate(variables):
            if vs[0] in kept:
                x[i] = (values[vs[0]] - stated_values[vs[0]]) / FIT_PARAMETERS[vs[0]].scale
        chi2_after_caps = _chi2(prob, x)
        w = prob.weights > 0
        sizes = np.array([m.size for m in meas], dtype=float)

        def total(c: np.ndarray) -> float:
            return float(np.sum(c[w] * sizes[w]) / np.sum(sizes[w])) if w.any() else np.inf

        before, previous, after = total(chi2_stated_caps), total(chi2_prev_caps), total(
            chi2_after_caps)
        determined = {n: v for n, v in values.items() if n not in undetermined}
        out_scene = apply_offsets(stated, determined)
        reason = ""
        if not w.any():
            reason = "every capture of the window was rejected"
        elif scene_is_physical(out_scene):
            reason = f"an impossible scene ({scene_is_physical(out_scene)})"
        elif not determined:
            reason = "no parameter determined by the window"
        elif not after < before:
            reason = f"no improvement on the stated scene (chi^2 {before:.3f} -> {after:.3f})"
        elif not after <= previous:
            reason = (f"no improvement on revision {self.revision} (chi^2 {previous:.3f} -> "
                      f"{after:.3f})")
        accepted = not reason
        for n, why in undetermined.items():
            warnings.append(f"{n}: {why}; left as stated")
        for n, why in kept.items():
            warnings.append(f"{n}: {why}; kept at revision {self.revision}'s value")
        warnings += unc.notes
        return OnlineFit(
            revision=self.revision + 1 if accepted else self.revision, accepted=accepted,
            scene=out_scene if accepted else self.scene_now,
            values={n: (values[n] if n not in undetermined else stated_values[n]) for n in names},
            sigma=sigma, stated_values=stated_values, undetermined=undetermined, tied=tied,
            chi2_stated=before, chi2_previous=previous, chi2_after=after,
            used=[c.seq for c, wi in zip(caps, prob.weights, strict=True) if wi > 0],
            rejected=rejected, seen=seen, elapsed_s=0.0, reason=reason, warnings=warnings,
            profile=profile, sigma_parts=parts)

    # ------------------------------------------------------------------ output

    def fitted_scene(self) -> Scene:
        """The current revision's scene; :class:`CalibrationError` before any accepted fit."""
        cur = self.current
        if cur is None:
            raise CalibrationError(self._why_none())
        return cur.scene

    def _why_none(self) -> str:
        if self.last is not None:
            return f"no fit accepted yet (the last refit: {self.last.reason})"
        return (f"no fit yet: {len(self)} good captures in the window of "
                f"{self.options.window}, a refit needs {self.options.min_captures} "
                f"({self.seen} captures seen)")

    def write(self, path: str | Path, *, name: str | None = None) -> Path:
        """Write the current revision's scene (scene_io), with a header of the fitted values.

        Only determined parameters differ from the stated scene. Raises
        :class:`CalibrationError` before any accepted fit and
        :class:`~workbench.errors.ParameterError` when the file cannot be written.
        """
        from ..scene_io import write_scene

        cur = self.current
        if cur is None:
            raise CalibrationError(self._why_none() + "; nothing written")
        scene = cur.scene.replace(name=name or f"{self.stated.name}-calibrated")
        return write_scene(scene, path, header=cur.header(self.stated.name))


#: The temperature profile of a refit (half-width, step; degC) along the sound speed's
#: valley (:func:`workbench.study.calibrate._profile_temperature`): the first refit
#: (and any before the temperature was determined) about the located captures' median
#: sound speed, as self mode's first round (+-3 C in 0.5 C); later ones about the revision
#: in force, as self mode's second round (+-1 C in 0.25 C). A value within half a step of
#: the profile's edge is not bracketed: not determined.
PROFILE_FIRST: tuple[float, float] = (_PROFILE["half"], _PROFILE["step"])
PROFILE_NEXT: tuple[float, float] = (2 * _PROFILE["step"], _PROFILE["step"] / 2)


#: At the fit's start (the revision in force), a capture whose chi^2 per sample exceeds
#: this many times the window's median is rejected before the fit: it does not fit the
#: room the others agree on (a capture from elsewhere that the locator took for a good
#: one; after the fit its position and tilt would have absorbed part of it).
SCREEN_RATIO = 3.0


def _screen(prob: _Problem, chi2: np.ndarray, rejected: dict[int, str]) -> dict[int, str]:
    """Reject (weight 0) the captures beyond :data:`SCREEN_RATIO`; their reasons by index."""
    med = float(np.median(chi2))
    out: dict[int, str] = {}
    for i, q in enumerate(chi2):
        if med > 0 and q > SCREEN_RATIO * med:
            prob.weights[i] = 0.0
            out[i] = rejected[prob.caps[i].seq] = (
                f"chi2 {q / med:.1f} x the median at the start: does not fit the room the "
                "others agree on")
    return out


def fit_lines(fit: OnlineFit | None) -> list[str]:
    """One line per parameter: stated, fitted +- sigma (or 'not determined'), for displays."""
    if fit is None:
        return []
    out = []
    for n in fit.stated_values:
        unit = FIT_PARAMETERS[n].unit
        v0 = fit.stated_values[n]
        if n in fit.undetermined:
            out.append(f"{n}: stated {v0:g} {unit}, not determined (left as stated)")
        else:
            out.append(f"{n}: stated {v0:g}, fitted {fit.values[n]:.6g} +- "
                       f"{fit.sigma[n]:.2g} {unit}")
    return out


class RefitThread:
    """Runs :meth:`OnlineCalibrator.refit` on a thread of its own, off the capture path.

    :meth:`poke` after each :meth:`~OnlineCalibrator.add`: it starts a refit when one is
    due and none is running (at most one at a time; nothing queues up: a refit that
    became due meanwhile runs when the running one ends). ``on_fit`` is
    called on that thread with each fit; an exception of a refit goes to ``on_error``
    (or is kept in :attr:`error`) and does not stop later ones.
    """

    def __init__(self, calibrator: OnlineCalibrator, *,
                 on_fit: Callable[[OnlineFit], None] | None = None,
                 on_error: Callable[[BaseException], None] | None = None) -> None:
        self.calibrator = calibrator
        self.on_fit = on_fit
        self.on_error = on_error
        self.error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def busy(self) -> bool:
        t = self._thread
        return t is not None and t.is_alive()

    def poke(self, *, force: bool = False) -> bool:
        """Start a refit if one is due (or ``force``: whenever the window is big enough)
        and none is running; whether one was started."""
        with self._lock:
            if self.busy:
                return False
            cal = self.calibrator
            if not (cal.due() or (force and len(cal) >= cal.options.min_captures)):
                return False
            self._thread = threading.Thread(target=self._run, name="workbench-refit",
                                            daemon=True)
            self._thread.start()
            return True

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the running refit; False if it is still running after ``timeout``."""
        t = self._thread
        if t is not None:
            t.join(timeout)
        return not self.busy

    def _run(self) -> None:
        first = True
        while first or self.calibrator.due():  # what came while it fitted: again
            first = False
            try:
                fit = self.calibrator.refit()
                if fit is not None and self.on_fit is not None:
                    self.on_fit(fit)
            except Exception as exc:  # reported, never kills the stream
                self.error = exc
                if self.on_error is not None:
                    self.on_error(exc)
                return


def _scan_costs(prob: _Problem, x: np.ndarray, i: int, cand: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Each capture's unweighted cost (sum of squared residuals) and the priors' cost at
    every grid value ``cand`` of variable ``i``: shapes (grid, captures) and (grid,)."""
    x = x.copy()
    data, prior = [], []
    for v in cand:
        x[i] = v
        data.append([float(r @ r) for r in prob.per_capture(x)])
        p = prob.prior(x)
        prior.append(float(p @ p))
    return np.array(data), np.array(prior)


def leave_one_out_shifts(costs: np.ndarray, prior: np.ndarray, weights: np.ndarray,
                         grid: np.ndarray) -> tuple[int, np.ndarray]:
    """The scan's best grid index and, per capture, how far its best grid value moves
    when that capture alone is left out (``grid``'s units; 0 for a weight-0 capture).

    ``costs`` (grid, captures) and ``prior`` (grid,) as :func:`_scan_costs` returns; the
    scan's cost is ``costs @ weights + prior``. Exact, not linearised: the scan's own
    grid with one column less, at no further prediction.
    """
    total = costs @ weights + prior
    best = int(np.argmin(total))
    without = total[:, None] - costs * weights[None, :]  # (grid, captures)
    moved = np.abs(grid[np.argmin(without, axis=0)] - grid[best])
    return best, np.where(weights > 0, moved, 0.0)


def rest_disagreement(costs: np.ndarray, prior: np.ndarray, weights: np.ndarray, k: int,
                      per_independent: float) -> float:
    """How much the rest of the window (capture ``k`` left out) dislikes the scan's best
    value: their cost there less their own minimum, over ``per_independent`` (the cost
    of one independent sample's chi^2 of 1). 0 when they would choose the same value."""
    total = costs @ weights + prior
    rest = total - costs[:, k] * weights[k]
    return float(rest[int(np.argmin(total))] - np.min(rest)) / per_independent


#: The scan's leave-one-out screen (:func:`_scan_screened`): a capture whose absence
#: alone moves a scanned parameter's best grid value by more than this many of its
#: coarse steps (:data:`~workbench.study.calibrate._SCANS`: 3 mm of room size, 0.3 degC)
#: is rejected. That is more than one period of the objective's carrier ripple (2 mm of
#: room size, 0.3 degC at 8 m, :func:`~workbench.study.calibrate._scan`): the capture
#: alone puts the room on another ripple than the rest of the window agrees on.
LOO_STEPS = 3.0

#: ... and only when the rest of the window disagrees: without the capture, the rest's
#: cost at the capture's value exceeds their own best by more than this chi^2 of
#: independent samples (the cost over the pulse's width, :func:`_pulse_width`, in units
#: of the window's chi^2 per sample when that is above 1): 9, three sigma of one
#: parameter. A scan whose total has two near-equal minima a ripple apart flips when
#: almost any capture is left out; that is a tie, not one capture dragging the rest
#: (walk 1003's first window of 10: the ceiling's scan, 6 mm by each of three; this rule
#: alone still rejected one there, hence :data:`LOO_SCREENED`).
LOO_DISAGREE = 9.0

#: The scans the screen judges: the walls the valley moves (x and y). Not the ceiling's
#: (z): the ceiling is 2 cm above the base station, its first echo arrives with the line
#: of sight in every capture, and its scan with the positions held has near-equal minima
#: a ripple apart (measured, walk 1003's first window of 10: each of three good captures
#: left out moved it 6 mm, and the rest's disagreement did not tell that tie from a drag;
#: rejecting one put the ceiling at 2.9681 m against 2.9748 without it, truth 2.975).
LOO_SCREENED: tuple[str, ...] = ("room.size_m.x", "room.size_m.y")

#: At most this fraction of a window's captures is rejected by the scan's screen: it
#: protects the fit from a minority; a window the majority of which moves is the room.
LOO_MAX_FRACTION = 0.25


def dragging_capture(costs: np.ndarray, prior: np.ndarray, weights: np.ndarray,
                     grid: np.ndarray, *, limit: float, per_independent: float
                     ) -> tuple[int | None, float]:
    """The capture the scan's screen rejects next, and how far its absence moves the best
    value (``grid``'s units); ``(None, 0.0)`` for none. Pure: ``costs`` (grid, captures),
    ``prior`` (grid,) and ``weights`` as :func:`leave_one_out_shifts` takes them.

    A capture drags the scan when three things hold:

    * leaving it out moves the best grid value by more than ``limit``
      (:func:`leave_one_out_shifts`);
    * it is the only capture that does: when two or more captures each alone move it
      that far, the scan's total has near-equal minima that any of several captures'
      carrier ripples tips, a tie, not one capture against a window that agrees
      (measured: tracked walk 61's window of 14, a room exactly as stated at 20 C
      where the air was 21.5 C: the x scan's total had minima at 3.730 and 3.720 m,
      140 apart, and leaving out capture 2, 4 or 6 alone moved it 9-10 mm; the first
      version of this screen rejected capture 2, a good one);
    * the rest clearly disagree with the value it chose (:func:`rest_disagreement` over
      ``per_independent`` above :data:`LOO_DISAGREE`).
    """
    best, moved = leave_one_out_shifts(costs, prior, weights, grid)
    movers = np.flatnonzero(moved > limit + 1e-12)
    if movers.size != 1:
        return None, 0.0
    k = int(movers[0])
    if not rest_disagreement(costs, prior, weights, k, per_independent) > LOO_DISAGREE:
        return None, 0.0
    return k, float(moved[k])


def _scan_screened(prob: _Problem, x: np.ndarray, screened: dict[int, str],
                   rejected: dict[int, str], *, width: float, narrow: bool = False,
                   narrow_names: Sequence[str] = (), skip: Sequence[str] = ()) -> np.ndarray:
    """:func:`~workbench.study.calibrate._scan` with a non-linear leave-one-out screen.

    The same grids, one parameter at a time, each kept at its best value; at every grid
    the captures' costs are kept apart (:func:`_scan_costs`), so the scan without each
    capture costs no further prediction (:func:`leave_one_out_shifts`). While exactly one
    capture alone moves the best value by more than :data:`LOO_STEPS` coarse steps (two or
    more that each do: a tie), against the rest's clear disagreement
    (:data:`LOO_DISAGREE`, :func:`rest_disagreement`), it is rejected
    (:func:`dragging_capture`; weight 0, added to ``screened`` and ``rejected``), at most
    :data:`LOO_MAX_FRACTION` of the window. Why here: a capture from another room,
    located in this one, fits it at a wrong pose about as well as the walk's own captures
    (so no chi^2 screen separates it), but with the positions held its cost over a wall's
    position has its own minimum; the sum follows it, and the joint fit and the
    temperature's profile start from there (measured: docs/calibration.md, "Online: the
    scan's leave-one-out screen").
    """
    x = x.copy()
    cap_n = int(LOO_MAX_FRACTION * len(prob.caps))
    n_samples = float(prob.rows[-1])
    for i, names in enumerate(prob.variables):
        if names[0] not in _SCANS or names[0] in skip:
            continue
        param = FIT_PARAMETERS[names[0]]
        limit = LOO_STEPS * _SCANS[names[0]][0][1]  # natural units
        judged = names[0] in LOO_SCREENED
        lo, hi = prob.bounds()
        grids = _SCANS[names[0]][1:] if narrow or names[0] in narrow_names else _SCANS[names[0]]
        for half, step in grids:
            offsets = np.arange(-half, half + step / 2, step) / param.scale
            cand = np.clip(x[i] + offsets, lo[i] + 1e-9, hi[i] - 1e-9)
            costs, prior = _scan_costs(prob, x, i, cand)
            live = prob.weights > 0
            per_sample = float(np.min(costs[:, live].sum(axis=1))) / max(n_samples, 1.0)
            per_independent = width * max(per_sample, 1.0)
            while judged and len(screened) < cap_n:
                k, moved_k = dragging_capture(costs, prior, prob.weights, cand * param.scale,
                                              limit=limit, per_independent=per_independent)
                if k is None:
                    break
                prob.weights[k] = 0.0
                screened[k] = rejected[prob.caps[k].seq] = (
                    f"leaving it out moves the {names[0]} scan by {moved_k:.4g} "
                    f"{param.unit}: it alone decides where the others do not agree")
            x[i] = cand[int(np.argmin(costs @ prob.weights + prior))]
    return x
