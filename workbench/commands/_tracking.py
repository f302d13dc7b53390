"""``workbench locate --track``: the rows of a tracked recording or live port.

The time between captures is the step of their sequence numbers over
``--rate-hz``. Rows keep the fields of untracked rows and add
``velocity_mps``, ``accuracy_m`` (1-sigma radius) and ``coasted``; with
``--smooth`` (recordings only) the rows are printed after the whole recording,
forward-backward smoothed.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from ..capture import AnnotationFrame, CaptureFrame
from ..match import Locator
from ..track import Tracker, TrackOptions, TrackUpdate, smooth
from ..track.measure import LocatorMeasurer
from . import _selfcal
from ._common import UsageError, annotation_truth, positive


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("tracking (a moving receiver)")
    g.add_argument("--track", action="store_true",
                   help="track the receiver over the captures: a motion model and several "
                        "hypotheses bound each search (adds velocity_mps, accuracy_m, coasted)")
    g.add_argument("--smooth", action="store_true",
                   help="with --track on a recording: forward-backward (RTS) smoothed positions, "
                        "printed after the whole recording")
    g.add_argument("--rate-hz", type=float, default=10.0, metavar="HZ",
                   help="captures per second, for the time between sequence numbers (default 10)")
    g.add_argument("--range-scale", action=argparse.BooleanOptionalAction, default=None,
                   help="with --track: estimate a sound-speed (range) scale common to the captures "
                        "online and apply it (docs/tracking.md, 'The range scale'). Default: on, "
                        "unless --refine-room or --self-calibrate (which fit the temperature "
                        "themselves; --range-scale is refused with --refine-room)")
    _selfcal.add_arguments(g)  # --self-calibrate (docs/track-calibrated.md)


def check_arguments(args: argparse.Namespace) -> None:
    if args.smooth and not args.track:
        raise UsageError("--smooth needs --track")
    if args.smooth and args.serial is not None:
        raise UsageError("--smooth needs a whole recording, not --serial")
    if args.track and args.export is not None:
        raise UsageError("--export is not available with --track (export untracked captures)")
    positive("--rate-hz", args.rate_hz)
    if args.range_scale and not args.track:  # an explicit --range-scale (default None)
        raise UsageError("--range-scale needs --track")
    if args.range_scale and getattr(args, "refine_room", None):
        raise UsageError("--range-scale and --refine-room do not go together (both refit the "
                         "sound speed)")
    if hasattr(args, "self_calibrate"):
        _selfcal.check_arguments(args)


def range_scale_on(args: argparse.Namespace) -> bool:
    """Whether the tracker estimates the range scale: ``--range-scale`` /
    ``--no-range-scale`` as given; by default on, unless the room-wide parameters are fitted
    otherwise (``--refine-room``, ``--self-calibrate``: both refit the temperature). The
    default since the eighth session: on held-out walks 4301-4303 the range scale met the
    rule fixed before their run (docs/tracking.md, "Eighth session")."""
    given = getattr(args, "range_scale", None)
    if given is not None:
        return bool(given)
    return not (getattr(args, "refine_room", False) or getattr(args, "self_calibrate", False))


def row(upd: TrackUpdate, truth: list[float] | None, n_candidates: int) -> dict[str, Any]:
    def r4(v: Any) -> list[float] | None:
        return None if v is None else [round(float(x), 4) for x in v]

    err = None
    if truth is not None and upd.position_m is not None:
        err = round(float(np.linalg.norm(upd.position_m - np.asarray(truth))), 4)
    res = upd.result  # the full search's LocateResult, on captures that had one
    full = res is not None and res.position_m is not None
    return {"seq": upd.seq, "status": upd.status, "position_m": r4(upd.position_m),
            "alternatives": [r4(a) for a in upd.alternatives_m],
            # tracked: each alternative's log likelihood ratio against the estimate
            "alternative_scores": [round(v, 3) for v in upd.alternatives_log_ratio],
            "los_distance_m": None if upd.d_los_m is None else round(upd.d_los_m, 4),
            "match": round(res.match_value, 5) if full and res.match_value is not None else None,
            "model_error": [round(float(v), 5) for v in res.model_error]
            if full and res.model_error is not None else None,
            "speed_m_s": round(res.speed_m_s, 3) if full and res.speed_m_s is not None else None,
            "candidates": n_candidates, "truth_m": truth, "error_m": err,
            "elapsed_ms": round(upd.elapsed_s * 1e3, 1), "message": upd.message,
            "chi2": None if upd.chi2 is None else round(upd.chi2, 5),
            "velocity_mps": r4(upd.velocity_mps),
            "accuracy_m": None if upd.accuracy_m is None else round(upd.accuracy_m, 4),
            "coasted": upd.coasted, "searched": upd.searched, "gap": upd.gap}


def measurer_for(locator: Locator) -> LocatorMeasurer:
    """The tracker's measurer of a locator (also when a refined scene revision replaces
    the locator: the track is kept, the measurer's caches are the new scene's)."""
    return LocatorMeasurer(locator)


def tracked_rows(args: argparse.Namespace, locator: Locator,
                 frames: Iterator[CaptureFrame | AnnotationFrame],
                 emit: Callable[[dict[str, Any]], None],
                 refiner: Any = None, rows: list[dict[str, Any]] | None = None
                 ) -> list[dict[str, Any]]:
    """Track every capture of ``frames``; ``emit`` each row as it is made (or, with
    --smooth, all of them at the end); returns the rows, appended to ``rows`` if given
    (so that a caller interrupted by Ctrl-C still has every row made so far; with
    --smooth the captures tracked before the interrupt are smoothed and emitted, then
    the interrupt goes on).

    ``refiner`` (``--refine-room``, :class:`~workbench.commands._refine.Refiner`): each
    tracked capture is offered to it, rows get ``scene_revision``, and when a refit is
    accepted the tracker measures the later captures with its scene (keeping its
    hypotheses).

    ``--self-calibrate``: the recording is first read whole and self-calibrated
    (:func:`~workbench.commands._selfcal.calibrate_first`); its fitted scene tracks it."""
    if getattr(args, "self_calibrate", False):  # stage 1, then the track below is stage 2
        recorded, refiner = _selfcal.calibrate_first(args, locator, frames)
        frames = iter(recorded)
    tracker = Tracker(measurer_for(locator), TrackOptions(
        rate_hz=args.rate_hz, range_scale=range_scale_on(args)))
    rows = [] if rows is None else rows
    kept: list[tuple[list[float] | None, int, int | None]] = []
    try:
        _track(args, tracker, locator, frames, emit, refiner, rows, kept)
    except KeyboardInterrupt:
        if args.smooth:
            _emit_smoothed(tracker, kept, emit, rows)
        raise
    if args.smooth:
        _emit_smoothed(tracker, kept, emit, rows)
    return rows


def _emit_smoothed(tracker: Tracker, kept: list[tuple[list[float] | None, int, int | None]],
                   emit: Callable[[dict[str, Any]], None], rows: list[dict[str, Any]]) -> None:
    for upd, (truth, n, revision) in zip(smooth(tracker), kept, strict=True):
        r = row(upd, truth, n)
        if revision is not None:
            r["scene_revision"] = revision
        rows.append(r)
        emit(r)


def _track(args: argparse.Namespace, tracker: Tracker, locator: Locator,
           frames: Iterator[CaptureFrame | AnnotationFrame],
           emit: Callable[[dict[str, Any]], None], refiner: Any,
           rows: list[dict[str, Any]],
           kept: list[tuple[list[float] | None, int, int | None]]) -> None:
    """The forward pass of :func:`tracked_rows`: rows (or, with --smooth, what the
    smoothed rows need) in ``rows`` / ``kept``."""
    by_air: dict[Any, Locator] = {}
    truths: dict[int, list[float]] = {}
    n_frames = 0
    for fr in frames:
        if isinstance(fr, AnnotationFrame):
            truth = annotation_truth(fr)
            if truth is not None:
                truths[fr.seq] = truth
            continue
        if refiner is not None:  # a newer accepted fit measures from here on
            new = refiner.locator(locator, by_air)
            if new is not locator:
                locator = new
                tracker.measurer = measurer_for(locator)
        t_start = time.perf_counter()
        upd = tracker.update(fr, seq=fr.seq)
        upd_elapsed = time.perf_counter() - t_start
        n = 0 if upd.result is None else int(upd.result.n_candidates)
        truth = truths.pop(fr.seq, None)
        revision = None if refiner is None else refiner.revision
        if args.smooth:
            kept.append((truth, n, revision))
        else:
            r = row(upd, truth, n)
            r["elapsed_ms"] = round(upd_elapsed * 1e3, 1)
            if revision is not None:
                r["scene_revision"] = revision
            rows.append(r)
            emit(r)
        if refiner is not None:
            refiner.add(fr, upd)
        n_frames += 1
        if args.frames is not None and n_frames >= args.frames:
            break
