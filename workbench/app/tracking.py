"""Tracking in the viewer: the tracker's estimate, its trail, accuracy ellipsoid and prediction.

Live and replayed captures go through :class:`workbench.track.Tracker` (the
tracker ``workbench locate --track`` uses) unless the GUI's "track the
receiver" box is unticked. The pure functions turn the tracker's state into
plain arrays (nothing here computes physics):

* :func:`ellipsoid_axes` / :func:`ellipsoid_pose` / :func:`ellipsoid_mesh`: the
  n-sigma ellipsoid ``{x : (x - c)^T P^-1 (x - c) = n^2}`` of a position
  covariance ``P`` (3, 3): its semi-axes are ``n sqrt(lambda_i)`` along the
  eigenvectors of ``P``. The viewer draws it as a unit icosphere whose node is
  rotated by the eigenvectors and scaled per axis (three small assignments a
  capture, no new mesh);
* :class:`Trail` / :func:`trail_segments`: the last N estimates as line
  segments, broken where the track changed (a re-acquisition is not joined to
  the track it replaced), older segments fading;
* :func:`predict_next`: where the motion model puts the receiver at the next
  capture (the constant-velocity transition of :mod:`workbench.track.motion`).

:class:`TrackingLayer` owns the tracker, the viser handles (``h_trail``,
``h_ellipsoid``, ``h_prediction``) and the "Tracking" GUI folder; the viewer
calls :meth:`TrackingLayer.locate` for every capture and
:meth:`TrackingLayer.show` after drawing it.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from ..capture import AnnotationFrame, CaptureFrame
from ..errors import ParameterError
from ..match import LocateResult, Locator
from ..track import Evidence, MotionModel, Tracker, TrackOptions, TrackUpdate
from ..track.measure import LocatorMeasurer
from . import state
from .session import CaptureView, Session, capture_view

if TYPE_CHECKING:
    import viser

__all__ = ["ellipsoid_axes", "ellipsoid_pose", "ellipsoid_mesh", "trail_segments", "Trail",
           "predict_next", "TrackWord", "track_word", "TrackingLayer", "TRAIL_DEFAULT"]

#: estimates in the trail unless the GUI says otherwise
TRAIL_DEFAULT = 50

_TRAIL_RGB = np.array([20, 160, 60], dtype=float)
_TRAIL_FADED = np.array([225, 235, 225], dtype=float)
_ELLIPSOID_RGB = (20, 200, 60)
_PREDICTION_RGB = (250, 200, 0)


# ---------------------------------------------------------------------------
# pure functions


def _cov3(cov: ArrayLike) -> np.ndarray:
    p = np.asarray(cov, dtype=float)
    if p.shape == (6, 6):
        p = p[:3, :3]
    if p.shape != (3, 3) or not np.all(np.isfinite(p)):
        raise ParameterError(f"a position covariance must be finite (3, 3), got shape {p.shape}")
    return 0.5 * (p + p.T)


def ellipsoid_axes(cov: ArrayLike, *, n_sigma: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes and directions of the n-sigma ellipsoid of a position covariance.

    cov : (3, 3) m^2, or a tracker's (6, 6) state covariance (its position block).
    Returns ``(radii (3,) m, rotation (3, 3))``: radii ``n_sigma sqrt(lambda_i)``
    (ascending; a negative eigenvalue from round-off counts as 0), the columns of
    ``rotation`` the unit eigenvectors, a proper rotation (det +1).
    """
    if not (np.isfinite(n_sigma) and n_sigma > 0):
        raise ParameterError(f"n_sigma must be positive, got {n_sigma}")
    lam, vec = np.linalg.eigh(_cov3(cov))
    if np.linalg.det(vec) < 0:
        vec[:, 0] = -vec[:, 0]
    return n_sigma * np.sqrt(np.clip(lam, 0.0, None)), vec


def ellipsoid_pose(cov: ArrayLike, *, n_sigma: float = 1.0, min_radius_m: float = 1e-4
                   ) -> tuple[np.ndarray, np.ndarray]:
    """How to turn a unit sphere into the n-sigma ellipsoid: ``(wxyz (4,), scale (3,))``.

    A node rotated by the quaternion ``wxyz`` and scaled by ``scale`` along its own
    axes maps a unit-sphere point v to ``R diag(scale) v`` (three.js: rotation after
    scale). ``min_radius_m`` keeps a degenerate axis drawable.
    """
    radii, rot = ellipsoid_axes(cov, n_sigma=n_sigma)
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return np.array([w, x, y, z]), np.maximum(radii, min_radius_m)


def ellipsoid_mesh(center_m: ArrayLike, cov: ArrayLike, *, n_sigma: float = 1.0,
                   unit: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The n-sigma ellipsoid as a triangle mesh: vertices (V, 3) m and faces (F, 3) int.

    ``unit``: a unit sphere mesh (default :func:`state.unit_icosphere` (2)); each
    vertex v goes to ``center + R diag(radii) v`` (:func:`ellipsoid_axes`).
    """
    c = np.asarray(center_m, dtype=float).reshape(3)
    v, f = unit if unit is not None else state.unit_icosphere(2)
    radii, rot = ellipsoid_axes(cov, n_sigma=n_sigma)
    return c + (np.asarray(v, float) * radii) @ rot.T, np.asarray(f)


def trail_segments(points_m: ArrayLike, track_ids: ArrayLike | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (M, 2, 3) joining consecutive trail points, and their colours.

    points_m : (N, 3) estimates, oldest first. track_ids : (N,) the track each point
    belongs to; no segment joins points of two tracks. Colours (M, 2, 3) uint8 fade
    from the trail's colour (newest) towards white (oldest), per vertex.
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    n = len(p)
    if n < 2:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3), np.uint8)
    ids = np.zeros(n, int) if track_ids is None else np.asarray(track_ids).reshape(n)
    keep = ids[1:] == ids[:-1]
    seg = np.stack([p[:-1], p[1:]], axis=1)[keep]
    age = np.linspace(1.0, 0.0, n)  # 1 the oldest, 0 the newest
    a = np.stack([age[:-1], age[1:]], axis=1)[keep][..., None]
    col = _TRAIL_RGB + (_TRAIL_FADED - _TRAIL_RGB) * (0.6 * a)
    return seg, np.rint(col).astype(np.uint8)


class Trail:
    """The last ``length`` estimates (position, track id), oldest first."""

    def __init__(self, length: int = TRAIL_DEFAULT) -> None:
        self._items: deque[tuple[np.ndarray, int]] = deque(maxlen=max(1, int(length)))

    def __len__(self) -> int:
        return len(self._items)

    @property
    def length(self) -> int:
        return int(self._items.maxlen or 1)

    def resize(self, length: int) -> None:
        self._items = deque(self._items, maxlen=max(1, int(length)))

    def add(self, position_m: ArrayLike, track_id: int) -> None:
        self._items.append((np.asarray(position_m, float).reshape(3).copy(), int(track_id)))

    def clear(self) -> None:
        self._items.clear()

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(points (N, 3), track ids (N,))."""
        if not self._items:
            return np.zeros((0, 3)), np.zeros(0, int)
        return (np.stack([p for p, _ in self._items]),
                np.array([t for _, t in self._items], int))


def predict_next(position_m: ArrayLike, velocity_mps: ArrayLike, dt_s: float, *,
                 motion: MotionModel | None = None) -> np.ndarray:
    """The position (3,) the constant-velocity model expects ``dt_s`` later."""
    m = motion or MotionModel()
    x = np.concatenate([np.asarray(position_m, float).reshape(3),
                        np.asarray(velocity_mps, float).reshape(3)])
    return np.asarray((m.transition(float(dt_s)) @ x)[:3], dtype=float)


TrackWord = str  # "tracked", "acquired", "re-acquired", "coasted", "ambiguous", "no track"


def track_word(upd: TrackUpdate, *, had_track: bool, new_track: bool) -> TrackWord:
    """What the status line says of a tracked capture.

    ``coasted`` (predicted over, not measured), ``no track``, ``acquired`` (the
    first track, or one after the last was lost), ``re-acquired`` (another track
    took over from the one before: a jump, or a decided ambiguity), ``ambiguous``,
    else ``tracked``.
    """
    if upd.position_m is None:
        return "no track"
    if upd.coasted:
        return "coasted"
    if new_track:
        return "re-acquired" if had_track else "acquired"
    return "ambiguous" if upd.status == "ambiguous" else "tracked"


# ---------------------------------------------------------------------------
# the viewer's layer


def viewer_track_options(rate_hz: float, range_scale: bool = True) -> TrackOptions:
    """The viewer's tracker options: ``locate --track``'s defaults (the range scale on
    unless switched off)."""
    return TrackOptions(rate_hz=float(rate_hz), range_scale=bool(range_scale))


class _KeepingMeasurer(LocatorMeasurer):
    """The locator's measurer, keeping the last prepared capture (its signature and
    matching context are what the viewer's plot and match value need)."""

    last: Evidence | None = None

    def prepare(self, capture: Any) -> Evidence:
        ev = super().prepare(capture)
        self.last = ev
        return ev


@dataclass
class TrackStats:
    """Counters of the layer (tests and benchmarks)."""

    tracked: int = 0  # captures through the tracker
    untracked: int = 0  # captures located one by one (tracking off)
    words: dict[str, int] = dataclasses.field(default_factory=dict)
    resets: int = 0


class TrackingLayer:
    """The tracker of a viewer, its 3D handles and its GUI folder.

    ``locate(frame, annotation)`` (the viewer's slow runner) tracks the capture when
    tracking is on, else locates it alone (:meth:`Session.locate`); ``show()``
    draws the trail, the accuracy ellipsoid and the prediction of the last tracked
    capture. The GUI's checkbox switches tracking; switching it on starts a new
    track. ``rate_hz``: captures per second (the time between sequence numbers).
    """

    def __init__(self, server: viser.ViserServer, session: Session, *, enabled: bool = True,
                 rate_hz: float = 10.0, trail_length: int = TRAIL_DEFAULT,
                 device: Callable[[np.ndarray], None] | None = None,
                 range_scale: bool = True) -> None:
        self.server = server
        self.session = session
        self.rate_hz = float(rate_hz)
        #: the tracker estimates the range scale (``TrackOptions.range_scale``; on by default
        #: as in ``locate --track``; it stops when a refined scene revision is followed)
        self.range_scale = bool(range_scale)
        self.enabled = bool(enabled)
        self.trail = Trail(trail_length)
        self.stats = TrackStats()
        self.last_update: TrackUpdate | None = None
        self.last_word: TrackWord = ""
        self.prediction_m: np.ndarray | None = None
        self.n_sigma = 1.0
        self._device = device  # called with the truth of each capture (the walking device)
        self._lock = threading.RLock()  # set_enabled re-enters through the checkbox callback
        self._tracker: Tracker | None = None
        self._locator: Locator | None = None
        self._measurer: _KeepingMeasurer | None = None
        self._best: Any = None  # the best hypothesis of the last capture
        self._kept_model: tuple[Any, Any] | None = None  # a refined revision's room and air
        self._track_id = 0
        self._build_scene()
        self._build_gui()

    # ------------------------------------------------------------------ building

    def _build_scene(self) -> None:
        sc = self.server.scene
        v, f = state.unit_icosphere(2)
        self.h_trail = sc.add_line_segments("/track/trail", np.zeros((1, 2, 3)), _TRAIL_RGB,
                                            thickness=0.012, visible=False)
        self.h_ellipsoid = sc.add_mesh_simple("/track/ellipsoid", v, f, color=_ELLIPSOID_RGB,
                                              opacity=0.35, side="double", cast_shadow=False,
                                              receive_shadow=False, visible=False)
        self.h_prediction = sc.add_icosphere("/track/prediction", radius=0.025,
                                             color=_PREDICTION_RGB, cast_shadow=False,
                                             receive_shadow=False, visible=False)
        self.h_prediction_line = sc.add_line_segments(
            "/track/prediction/line", np.zeros((1, 2, 3)), _PREDICTION_RGB, thickness=0.006,
            visible=False)

    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Tracking"):
            self.g_enabled = gui.add_checkbox(
                "track the receiver", self.enabled,
                hint="on: the estimate is the tracker's (a motion model over the captures, "
                     "as `locate --track`); off: each capture is located alone")
            self.g_trail = gui.add_slider("trail (captures)", min=2, max=500, step=1,
                                          initial_value=self.trail.length)
            self.g_sigma = gui.add_slider("ellipsoid (sigma)", min=1.0, max=10.0, step=1.0,
                                          initial_value=self.n_sigma)
            self.g_status = gui.add_markdown("tracking: waiting for a capture" if self.enabled
                                             else "tracking: off")
        self.g_enabled.on_update(lambda _e: self.set_enabled(bool(self.g_enabled.value)))
        self.g_trail.on_update(lambda _e: self.set_trail_length(int(self.g_trail.value)))
        self.g_sigma.on_update(lambda _e: self._set_sigma(float(self.g_sigma.value)))

    # ------------------------------------------------------------------ controls

    def set_enabled(self, on: bool) -> None:
        """Switch tracking; on again starts a new track (the old one is forgotten)."""
        with self._lock:
            self.enabled = bool(on)
            self._tracker = None
            self._best = None
            self.trail.clear()
            self.last_update = None
            self.prediction_m = None
            self.stats.resets += 1
            if self.g_enabled.value != self.enabled:
                self.g_enabled.value = self.enabled  # type: ignore[misc]
            self._hide()
            self.g_status.content = ("tracking: on, waiting for the next capture" if on
                                     else "tracking: off (each capture is located alone)")

    def set_trail_length(self, n: int) -> None:
        with self._lock:
            self.trail.resize(n)
        self.show()

    def _set_sigma(self, n: float) -> None:
        self.n_sigma = max(1.0, float(n))
        self.show()

    # ------------------------------------------------------------------ per capture

    def _ensure_tracker(self) -> Tracker:
        loc = self.session.locator
        if self._locator is not loc and self._follow_model(loc):  # a refined revision
            return cast(Tracker, self._tracker)
        if self._tracker is None or self._locator is not loc:  # new model: a new tracker
            self._measurer = _KeepingMeasurer(loc)
            self._tracker = Tracker(self._measurer, viewer_track_options(self.rate_hz,
                                                                         self.range_scale))
            self._locator = loc
            self._best = None
        return self._tracker

    def keep_track(self) -> None:
        """The model changed but the room did not move (a refined scene revision,
        :mod:`.calibration`): the tracker keeps its hypotheses and measures the next
        captures with the session's new locator (not a new track, as other model changes)."""
        with self._lock:
            self._kept_model = (self.session.scene.room, self.session.scene.air)
            self._ensure_tracker()

    def _follow_model(self, loc: Locator) -> bool:
        """Whether ``loc`` is the refined revision :meth:`keep_track` was told of (the
        viewer's Model panel rebuilds the model again as its fields take the fitted
        values): if so the tracker measures with it and keeps its track."""
        if self._tracker is None or self._kept_model != (loc.scene.room, loc.scene.air):
            return False
        self._measurer = _KeepingMeasurer(loc)
        self._tracker.measurer = self._measurer
        # the refit set the temperature itself: the range scale stops (the CLI does not run
        # it with --refine-room either), else its estimate would be applied on top of the
        # refit's air and its hypotheses rescaled for a change the new measurer never made
        self._tracker.range_scale = None
        self._locator = loc
        return True

    def locate(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> CaptureView:
        """The capture's view: tracked (tracking on) or located alone."""
        if not self.enabled:
            self.stats.untracked += 1
            cv = self.session.locate(frame, annotation)
            self._follow_device(cv)
            return cv
        with self._lock:
            t = time.perf_counter()
            tracker = self._ensure_tracker()
            upd = tracker.update(frame, seq=frame.seq)
            _forget_history(tracker)
            best = tracker.best  # the reported hypothesis: an unconfirmed jump may be likelier
            new_track = best is not None and best is not self._best
            word = track_word(upd, had_track=self._best is not None, new_track=new_track)
            if new_track:
                self._track_id += 1
            self._best = best
            self.last_update, self.last_word = upd, word
            self.stats.tracked += 1
            self.stats.words[word] = self.stats.words.get(word, 0) + 1
            if upd.position_m is not None:
                self.trail.add(upd.position_m, self._track_id)
                v = upd.velocity_mps if upd.velocity_mps is not None else np.zeros(3)
                self.prediction_m = predict_next(upd.position_m, v, 1.0 / self.rate_hz,
                                                 motion=tracker.options.motion)
            else:
                self.prediction_m = None
            measurer = self._measurer
            assert measurer is not None
            res = _tracked_result(upd, word, measurer.last, self.session.options.metric)
            self.session.remember(frame, annotation, res)
            cv = capture_view(frame, annotation, res, self.session.locator,
                               time.perf_counter() - t)
        self._follow_device(cv)
        return cv

    def _follow_device(self, cv: CaptureView) -> None:
        if self._device is not None and cv.truth_m is not None:
            self._device(np.asarray(cv.truth_m, float))

    def show(self) -> None:
        """Draw the last tracked capture's trail, ellipsoid and prediction (or hide them)."""
        with self._lock:
            upd = self.last_update
            if not self.enabled or upd is None:
                self._hide()
                return
            pts, ids = self.trail.arrays()
            seg, col = trail_segments(pts, ids)
            with self.server.atomic():
                if len(seg):
                    self.h_trail.points = seg.astype(np.float32)
                    self.h_trail.colors = col
                    self.h_trail.visible = True
                else:
                    self.h_trail.visible = False
                if upd.position_m is not None and upd.covariance is not None:
                    wxyz, scale = ellipsoid_pose(upd.covariance, n_sigma=self.n_sigma)
                    self.h_ellipsoid.position = tuple(upd.position_m)
                    self.h_ellipsoid.wxyz = tuple(wxyz)
                    self.h_ellipsoid.scale = (float(scale[0]), float(scale[1]), float(scale[2]))
                    self.h_ellipsoid.visible = True
                else:
                    self.h_ellipsoid.visible = False
                if self.prediction_m is not None and upd.position_m is not None:
                    self.h_prediction.position = tuple(self.prediction_m)
                    self.h_prediction.visible = True
                    self.h_prediction_line.points = np.stack(
                        [[upd.position_m, self.prediction_m]]).astype(np.float32)
                    self.h_prediction_line.visible = True
                else:
                    self.h_prediction.visible = False
                    self.h_prediction_line.visible = False
                self.g_status.content = status_text(upd, self.last_word, self.n_sigma)

    def _hide(self) -> None:
        for h in (self.h_trail, self.h_ellipsoid, self.h_prediction, self.h_prediction_line):
            h.visible = False


def status_text(upd: TrackUpdate, word: TrackWord, n_sigma: float = 1.0) -> str:
    """The Tracking folder's text of one tracked capture (markdown)."""
    lines = [f"tracking: **{word}** (capture {upd.seq}, {upd.searched} search, "
             f"{upd.n_hypotheses} hypothes{'is' if upd.n_hypotheses == 1 else 'es'}"
             + (f", {upd.gap} missing before it" if upd.gap else "") + ")"]
    if upd.position_m is not None and upd.covariance is not None:
        radii, _ = ellipsoid_axes(upd.covariance)
        v = upd.velocity_mps if upd.velocity_mps is not None else np.zeros(3)
        lines.append(f"1-sigma accuracy {100 * (upd.accuracy_m or 0.0):.1f} cm; ellipsoid "
                     f"semi-axes {', '.join(f'{100 * r:.1f}' for r in radii)} cm"
                     + (f" (drawn at {n_sigma:g} sigma)" if n_sigma != 1 else ""))
        lines.append(f"speed {float(np.linalg.norm(v)):.2f} m/s")
    elif upd.message:
        lines.append(upd.message)
    return "  \n".join(lines)


# ---------------------------------------------------------------------------
# helpers


def _forget_history(tracker: Tracker) -> None:
    """A live viewer keeps no history (smoothing is for recordings): bounded memory."""
    tracker.updates.clear()
    tracker.best_history.clear()
    for h in tracker.hypotheses:
        del h.history[:-2]


def _tracked_result(upd: TrackUpdate, word: TrackWord, ev: Evidence | None,
                    metric: str) -> LocateResult:
    """The LocateResult the viewer shows for a tracked capture: the full search's (when one
    ran) or one built from the capture's measurement, with the tracker's position,
    alternatives and status. The status stays one of the locator's; the message
    starts with the tracking word."""
    status: str
    if upd.coasted or upd.position_m is None:
        if upd.result is not None:
            status = upd.result.status
        elif ev is not None and ev.status != "ok":
            status = ev.status
        else:
            status = "los_blocked"  # measured, but no searched position explains it
        if status in ("ok", "ambiguous"):
            status = "los_blocked"
    else:
        status = "ambiguous" if upd.status == "ambiguous" else "ok"
    acc = "" if upd.accuracy_m is None else f", 1-sigma {100 * upd.accuracy_m:.1f} cm"
    msg = f"{word} ({upd.searched} search{acc})"
    if upd.coasted and upd.message:
        msg += f": {upd.message}"
    ratios = [float(np.exp(-r)) for r in upd.alternatives_log_ratio]
    changes: dict[str, Any] = dict(
        status=cast(Any, status), message=msg, alternatives_m=[a.copy() for a in upd.alternatives_m],
        alternatives_chi2=[], alternatives_likelihood_ratio=ratios,
        position_m=None if upd.position_m is None else upd.position_m.copy())
    if upd.result is not None:
        return dataclasses.replace(upd.result, **changes)
    prep = ev.handle if ev is not None and ev.status == "ok" else None
    return LocateResult(
        d_los_m=upd.d_los_m, chi2=upd.chi2, metric=metric,
        signature=None if prep is None else prep.meas.sig,
        context=None if prep is None else prep.ctx,
        los=[] if prep is None else [prep.hyp],
        noise_std=None if prep is None else prep.meas.sigma_raw, **changes)


