"""Tracking with a self-calibrated scene: a recording's room-wide parameters first, then its track.

Issue 12's tracker, given the scene as stated, keeps the bias of the room-wide errors
(the air's temperature, the room's size, the floor's reflection, the transducers'
resonance): a centimetre or two that no per-capture estimate removes, because a biased
fix fits the stated scene better than the truth does. Self-calibration (issue 10,
:func:`workbench.study.calibrate.calibrate` with ``mode="self"``) fits those
parameters from the captures themselves. :func:`track_calibrated` does the two in
turn, as two named stages:

1. **self-calibrate**: the recording's captures (no annotations needed) fit the scene's
   room-wide parameters (self mode: the captures' positions are fitted too, the
   temperature along the sound speed's valley);
2. **track**: a :class:`~workbench.track.Tracker` over every capture with the fitted
   scene's locator (and, if asked, :func:`~workbench.track.smooth`).

When the recording cannot support a calibration
(:class:`~workbench.study.calibrate.CalibrationError`: too few usable captures, a fit
that does not improve on the stated scene, an impossible scene) the track is made with
the stated scene and the result says why (``CalibratedTrack.error``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..match import LocateOptions, Locator
from ..scene import Scene
from ..study.calibrate import CalibrationError, CalibrationResult, calibrate
from ..study.objective import CalCapture
from .measure import LocatorMeasurer, _capture_fields
from .smooth import smooth as _smooth
from .tracker import Tracker, TrackOptions, TrackUpdate

__all__ = ["CalibratedTrack", "self_calibrate", "track_calibrated"]


@dataclass
class CalibratedTrack:
    """What :func:`track_calibrated` returns.

    updates : one :class:`~workbench.track.TrackUpdate` per capture (smoothed if asked).
    scene : the scene that tracked them (the fitted one, or ``stated`` after a failure).
    stated : the scene as given.
    calibration : the self-calibration's result (None when it failed).
    error : the :class:`CalibrationError` message when it failed, else None.
    """

    updates: list[TrackUpdate]
    scene: Scene
    stated: Scene
    calibration: CalibrationResult | None
    error: str | None = None

    @property
    def revision(self) -> int:
        """The scene revision the rows carry: 1 the self-calibrated scene, 0 the stated one
        (as ``--refine-room`` numbers its revisions)."""
        return 0 if self.calibration is None else 1


def cal_captures(captures: Sequence[Any], seqs: Sequence[int] | None = None) -> list[CalCapture]:
    """The captures (decoded :class:`~workbench.capture.CaptureFrame` objects, synthesised
    captures with ``samples`` and ``t0_s``, or raw sample arrays) as calibration captures,
    with the frames' measured air; sequence numbers from ``seqs``, a frame's own, or the
    index. Truth annotations are not read (self mode ignores them)."""
    out = []
    for c, seq in zip(captures, _seqs(captures, seqs), strict=True):
        y, t0, _, _ = _capture_fields(c)
        out.append(CalCapture(samples=y, t0_s=t0, seq=seq,
                              temperature_c=getattr(c, "temperature_c", None),
                              humidity_pct=getattr(c, "humidity_pct", None)))
    return out


def _seqs(captures: Sequence[Any], seqs: Sequence[int] | None) -> list[int]:
    """The captures' sequence numbers: ``seqs``, else a frame's own, else the index."""
    if seqs is not None:
        return [int(q) for q in seqs]
    return [int(getattr(c, "seq", k)) for k, c in enumerate(captures)]


def self_calibrate(scene: Scene, captures: Sequence[Any], *, seqs: Sequence[int] | None = None,
                   fit: Sequence[str] | None = None, max_captures: int = 80,
                   locate_options: LocateOptions | None = None,
                   progress: Callable[[str, int], None] | None = None
                   ) -> tuple[Scene, CalibrationResult | None, str | None]:
    """Stage 1: self-calibrate ``scene`` from ``captures`` (see :func:`cal_captures`).

    Returns (the scene to track with, the calibration result or None, the error message or
    None): the fitted scene, named ``"<name>-calibrated"``, or ``scene`` itself when the
    calibration raised :class:`CalibrationError`. ``fit``, ``max_captures``, ``progress``
    and ``locate_options`` go to :func:`~workbench.study.calibrate.calibrate`."""
    try:
        res = calibrate(scene, cal_captures(captures, seqs), fit=fit, mode="self",
                        max_captures=max_captures, progress=progress,
                        locate_options=locate_options)
    except CalibrationError as exc:
        return scene, None, str(exc)
    return res.scene.replace(name=f"{scene.name}-calibrated"), res, None


def track_calibrated(scene: Scene, captures: Sequence[Any], *, seqs: Sequence[int] | None = None,
                     options: TrackOptions | None = None,
                     locate_options: LocateOptions | None = None,
                     fit: Sequence[str] | None = None, max_captures: int = 80,
                     smooth: bool = False,
                     progress: Callable[[str, int], None] | None = None) -> CalibratedTrack:
    """Track a recording with its room-wide parameters self-calibrated from it first.

    scene : the scene as stated (the room, the base station, the air as believed).
    captures : the recording's captures in order: decoded frames, synthesised captures
        (``samples``, ``t0_s``) or raw sample arrays; a whole recording (self mode needs at
        least 10 usable captures; the fit takes at most ``max_captures`` of them, spread
        over the recording).
    seqs : their sequence numbers (default: a frame's ``seq``, else the index); the time
        between captures is their step over ``options.rate_hz``.
    options : the tracker's options (default ``TrackOptions()``, 10 Hz).
    locate_options : the locator's options, for the calibration's locating and the track.
    fit : the parameters or groups to fit (``calibrate --fit``'s names; default: air,
        room, transducers).
    smooth : forward-backward (RTS) smoothed updates instead of the filtered ones.
    progress : called with (stage, count) while calibrating (the calibration's stages:
        ``locate``, ``fit``).

    Returns a :class:`CalibratedTrack`. A :class:`CalibrationError` does not propagate:
    the track is made with the stated scene and ``error`` holds the reason.

    Cost: the calibration dominates (on a 200-capture walk, 80 captures fitted, several
    minutes of CPU: docs/track-calibrated.md); the track then costs what ``--track`` does.

    Examples
    --------
    >>> import workbench as wb
    >>> out = wb.track_calibrated(wb.load_scene("dijk2003-office"), frames)  # doctest: +SKIP
    >>> out.revision, out.scene.air.temperature_c, out.updates[-1].position_m  # doctest: +SKIP
    """
    caps = list(captures)
    numbers = _seqs(caps, seqs)
    fitted, res, err = self_calibrate(scene, caps, seqs=numbers, fit=fit, max_captures=max_captures,
                                      locate_options=locate_options, progress=progress)
    tracker = Tracker(LocatorMeasurer(Locator(fitted, locate_options)), options or TrackOptions())
    for c, seq in zip(caps, numbers, strict=True):
        tracker.update(c, seq=seq)
    updates = _smooth(tracker) if smooth else list(tracker.updates)
    return CalibratedTrack(updates=updates, scene=fitted, stated=scene, calibration=res, error=err)
