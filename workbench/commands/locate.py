"""``workbench locate``: locate every capture of a recording or a live port."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ..capture import (
    AnnotationFrame,
    CaptureFrame,
    DecodeStats,
    SerialSource,
    describe_stats,
    open_recording,
)
from ..errors import WorkbenchError
from ..match import METRICS, LocateOptions, LocateResult, Locator
from ..scene import Scene
from . import _refine, _tracking
from ._common import (
    UsageError,
    add_scene_argument,
    annotation_truth,
    output_folder,
    positive,
    scene_from,
)
from ._export import export_capture


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "locate", help="locate the captures of a .usig recording or a live serial port",
        description="Locate each capture by signature matching (Dijk et al. 2003, section 4, "
                    "with the robust metric and refinement of this workbench). Prints one line "
                    "(or JSON object) per capture and a summary.")
    add_scene_argument(p)
    p.add_argument("capture", nargs="?", help="recording (.usig); omit with --serial")
    p.add_argument("--serial", metavar="PORT", help="read live captures from a port or pyserial URL")
    p.add_argument("--baud", type=int, default=115200, help="baud rate for --serial")
    p.add_argument("--connect-timeout", type=float, default=0.0, metavar="S",
                   help="--serial: if the port cannot be opened, keep retrying for S seconds "
                        "(default 0: fail at once)")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="stop after N captures (--serial: default runs until Ctrl-C)")
    p.add_argument("--metric", default="wls", choices=sorted(METRICS),
                   help="match metric (default wls: noise- and model-weighted least squares)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--grid-rad", type=float, default=None, metavar="RAD",
                   help="candidate spacing in radians (default 0.017, the paper's)")
    g.add_argument("--grid-m", type=float, default=None, metavar="M",
                   help="candidate spacing in metres on the LoS sphere")
    p.add_argument("--window-m", type=float, nargs=2, default=None, metavar=("A", "B"),
                   help="matching window in path metres (default: chosen from the capture's SNR)")
    p.add_argument("--max-height", type=float, default=None, metavar="Z",
                   help="exclude candidates above this height (explicit exclusion)")
    p.add_argument("--min-height", type=float, default=None, metavar="Z",
                   help="exclude candidates below this height")
    p.add_argument("--json", action="store_true", help="one JSON object per capture, then a summary")
    p.add_argument("--export", metavar="DIR", default=None,
                   help="write per capture DIR/seq-N.npz (match map, measured and predicted "
                        "signatures) and CSVs, and DIR/locate.jsonl (docs/commands.md)")
    _tracking.add_arguments(p)
    _refine.add_arguments(p)
    p.set_defaults(func=run)


def _heights(scene: Scene, lo: float | None, hi: float | None) -> None:
    """--min-height / --max-height: finite, lo < hi, and leaving part of the room."""
    room_h = float(scene.room.size_m[2])
    for name, v in (("--min-height", lo), ("--max-height", hi)):
        if v is not None and not math.isfinite(v):
            raise UsageError(f"{name} must be a finite number, got {v}")
    if lo is not None and hi is not None and not lo < hi:
        raise UsageError(f"--min-height {lo:g} must be below --max-height {hi:g}")
    if lo is not None and lo >= room_h:
        raise UsageError(f"--min-height {lo:g} m excludes the whole room (height {room_h:g} m)")
    if hi is not None and hi <= 0:
        raise UsageError(f"--max-height {hi:g} m excludes the whole room (floor at 0 m)")


def options_from(args: argparse.Namespace, scene: Scene | None = None) -> LocateOptions:
    if scene is not None:
        _heights(scene, args.min_height, args.max_height)
    default = LocateOptions()
    window: tuple[float, float] | None = None
    if args.window_m is not None:
        a, b = args.window_m
        if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
            raise UsageError(f"--window-m needs 0 <= A < B, got {a} {b}")
        window = (a, b)
    return LocateOptions(
        metric=args.metric,
        grid_step_rad=default.grid_step_rad if args.grid_rad is None
        else _within("--grid-rad", args.grid_rad, GRID_RAD_RANGE, "rad"),
        grid_step_m=None if args.grid_m is None
        else _within("--grid-m", args.grid_m, GRID_M_RANGE, "m"),
        window_m=window, min_height_m=args.min_height, max_height_m=args.max_height,
    ).validated()


#: Candidate spacings accepted on the command line. Finer than the lower bound the
#: grid holds millions of candidates (memory and minutes per capture: the count
#: grows as 1/step^2); coarser than the upper one it misses the modes.
GRID_RAD_RANGE = (0.002, 0.5)
GRID_M_RANGE = (0.02, 1.0)


def _within(name: str, value: float, bounds: tuple[float, float], unit: str) -> float:
    lo, hi = bounds
    v = positive(name, value)
    if not lo <= v <= hi:
        raise UsageError(f"{name} must be between {lo:g} and {hi:g} {unit}, got {value:g}")
    return v


def frame_locator(locator: Locator, frame: CaptureFrame,
                  cache: dict[tuple[float, float], Locator]) -> Locator:
    """The locator for one frame: its measured temperature and humidity, when it has them,
    override the scene's (rounded to 0.1 C and 1 %RH; one locator kept per air state)."""
    if frame.temperature_c is None and frame.humidity_pct is None:
        return locator
    air = locator.scene.air
    t = air.temperature_c if frame.temperature_c is None else round(float(frame.temperature_c), 1)
    h = air.humidity_pct if frame.humidity_pct is None else round(float(frame.humidity_pct))
    t = min(max(t, -50.0), 60.0)
    h = min(max(h, 0.0), 100.0)
    if (t, h) not in cache:
        cache[(t, h)] = Locator(locator.scene.with_air(temperature_c=t, humidity_pct=h),
                                locator.options)
    return cache[(t, h)]


def _axis_fields(res: LocateResult) -> dict[str, Any]:
    """The receiver axis of a row with a position (issue 11): the known or fitted axis,
    its 1-sigma error, where its prior came from, and whether an IMU disagreed."""
    if res.position_m is None or res.axis is None:
        return {}
    err = res.axis_error_deg
    return {"axis": [round(float(v), 5) for v in res.axis],
            "axis_error_deg": None if err is None else round(float(err), 3),
            "axis_prior": res.axis_prior, "imu_disagrees": res.imu_disagrees}


def _check(args: argparse.Namespace) -> None:
    """The options that do not depend on the scene."""
    if (args.capture is None) == (args.serial is None):
        raise UsageError("give either a CAPTURE.usig file or --serial PORT")
    if args.frames is not None and args.frames < 1:
        raise UsageError(f"--frames must be at least 1, got {args.frames}")
    if args.baud <= 0:
        raise UsageError(f"--baud must be positive, got {args.baud}")
    if not (math.isfinite(args.connect_timeout) and args.connect_timeout >= 0):
        raise UsageError(f"--connect-timeout must be zero or more seconds, got "
                         f"{args.connect_timeout}")
    _tracking.check_arguments(args)
    _refine.check_arguments(args)


def _row(locator: Locator, cap: CaptureFrame, res: LocateResult, truth: list[float] | None,
         elapsed: float) -> dict[str, Any]:
    pos = None if res.position_m is None else [round(float(v), 4) for v in res.position_m]
    err = None
    if truth is not None and res.position_m is not None:
        err = round(float(np.linalg.norm(res.position_m - np.asarray(truth))), 4)
    # the alternatives scored like the estimate (match value, higher is better)
    alt_scores: list[float | None] = []
    for a in res.alternatives_m:
        try:
            alt_scores.append(round(locator.score(res, a), 5))
        except WorkbenchError:
            alt_scores.append(None)
    return {"seq": cap.seq, "status": res.status, "position_m": pos,
            "alternatives": [[round(float(v), 4) for v in a] for a in res.alternatives_m],
            "alternative_scores": alt_scores,
            "alternative_likelihood_ratios": [round(float(v), 3)
                                              for v in res.alternatives_likelihood_ratio],
            "los_distance_m": _r(res.d_los_m, 4), "match": _r(res.match_value, 5),
            "chi2": _r(res.chi2, 5),
            "model_error": None if res.model_error is None
            else [round(float(v), 5) for v in res.model_error],
            "speed_m_s": _r(res.speed_m_s, 3),
            "candidates": res.n_candidates, "truth_m": truth, "error_m": err,
            "elapsed_ms": round(elapsed * 1e3, 1), "message": res.message}


def _r(v: float | None, digits: int) -> float | None:
    return None if v is None else round(float(v), digits)


def _table_line(row: dict[str, Any]) -> str:
    p = row["position_m"] or [float("nan")] * 3
    e = "" if row["error_m"] is None else f"{row['error_m']:.4f}"
    d = "" if row["los_distance_m"] is None else f"{row['los_distance_m']:.3f}"
    return (f"{row['seq']:5d} {row['status']:<11} {p[0]:7.3f} {p[1]:7.3f} {p[2]:7.3f} "
            f"{d:>7} {e:>8} {row['elapsed_ms']:7.1f}"
            + (f"  {row['message']}" if row["message"] else ""))


def _summary_text(summ: dict[str, Any]) -> str:
    return "summary: " + ", ".join(f"{k} {'n/a' if v is None else v}" for k, v in summ.items())


def run(args: argparse.Namespace) -> int:
    # stages: check the options and outputs, open the input, locate each capture
    # (print its row at once, then export), summarise.
    _check(args)
    scene = scene_from(args)
    locator = Locator(scene, options_from(args, scene))
    export = None if args.export is None else output_folder("--export", args.export)
    by_air: dict[tuple[float, float], Locator] = {}  # frames' measured air (docs/calibration.md)
    out = sys.stdout
    rows: list[dict[str, Any]] = []
    truths: dict[int, list[float]] = {}
    source: SerialSource | None = None
    file_stats = DecodeStats()
    frames: Iterator[CaptureFrame | AnnotationFrame]
    if args.serial is not None:
        source = SerialSource(args.serial, baudrate=args.baud)
        source.connect(args.connect_timeout)  # one-line PortError if it cannot be opened
        frames = iter(source)
    else:
        recorded, file_stats = open_recording(args.capture)  # NoCaptureError: nothing to locate
        frames = iter(recorded)
    export_error: str | None = None
    refiner = _refine.Refiner(args, scene, json_rows=args.json) if args.refine_room else None
    interrupted = False
    jsonl = None if export is None else _open_jsonl(export / "locate.jsonl")
    if not args.json:
        out.write(f"{'seq':>5} {'status':<11} {'x':>7} {'y':>7} {'z':>7} {'d_los':>7} "
                  f"{'error_m':>8} {'ms':>7}\n")
    def emit(row: dict[str, Any]) -> None:
        out.write((json.dumps(row) if args.json else _table_line(row)) + "\n")
        out.flush()

    try:
        if args.track:  # a motion model and hypotheses bound each search (docs/tracking.md)
            _tracking.tracked_rows(args, locator, frames, emit, refiner, rows)
            frames = iter(())
        for fr in frames:
            if isinstance(fr, AnnotationFrame):
                truth = annotation_truth(fr)
                if truth is not None:
                    truths[fr.seq] = truth
                continue
            if refiner is not None:  # a newer accepted fit locates from here on
                locator = refiner.locator(locator, by_air)
            t_start = time.perf_counter()
            res = frame_locator(locator, fr, by_air).locate(
                fr.samples, t0_s=fr.t0_ns * 1e-9, sample_rate_hz=fr.sample_rate_hz,
                adc_bits=fr.adc_bits, orientation=fr.orientation)
            row = _row(locator, fr, res, truths.pop(fr.seq, None), time.perf_counter() - t_start)
            row.update(_axis_fields(res))
            if refiner is not None:
                row["scene_revision"] = refiner.revision
            rows.append(row)
            out.write((json.dumps(row) if args.json else _table_line(row)) + "\n")
            out.flush()
            if export is not None and export_error is None:
                export_error = _export(export, jsonl, locator, fr, res, row)
            if refiner is not None:
                refiner.add(fr, res)
            if args.frames is not None and len(rows) >= args.frames:
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if source is not None:
            source.stop()
    if source is not None:
        dstats = source.stats.decoder
        dropped = source.stats.dropped_captures
    else:
        dstats, dropped = file_stats, 0
    errs = np.array([r["error_m"] for r in rows if r["error_m"] is not None])
    summ = {"frames": len(rows), "located": sum(r["position_m"] is not None for r in rows),
            "median_error_m": round(float(np.median(errs)), 4) if errs.size else None,
            "p90_error_m": round(float(np.percentile(errs, 90)), 4) if errs.size else None,
            "skipped_bytes": dstats.bytes_skipped, "bad_frames": dstats.errors,
            "lost_captures": dstats.seq_gaps, "dropped_captures": dropped}
    refine_error = None
    if refiner is not None:
        summ.update(refiner.finish(interrupted=interrupted))
        refine_error = refiner.write()
    out.write((json.dumps({"summary": summ}) if args.json else _summary_text(summ)) + "\n")
    out.flush()
    if jsonl is not None and export_error is None:
        try:
            jsonl.write(json.dumps({"summary": summ}) + "\n")
            jsonl.close()
        except OSError as exc:
            export_error = f"cannot write {export}/locate.jsonl: {exc.strerror or exc}"
    if not rows:
        reason = f"decoder read {describe_stats(dstats)}"
        raise UsageError(f"no capture located from {args.serial or args.capture} ({reason})")
    if export_error is not None:
        raise UsageError(f"export stopped: {export_error} (the results above are complete)")
    if refine_error is not None:
        raise UsageError(f"{refine_error} (the results above are complete)")
    return 0


def _open_jsonl(path: Path) -> TextIO:
    try:
        return open(path, "w", encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None


def _export(folder: Path, jsonl: TextIO | None, locator: Locator, cap: CaptureFrame, res: LocateResult,
            row: dict[str, Any]) -> str | None:
    """Export one capture; the error message if it failed (the run goes on, exporting stops)."""
    try:
        export_capture(folder, locator, cap, res, row)
        if jsonl is not None:
            jsonl.write(json.dumps(row) + "\n")
            jsonl.flush()
    except UsageError as exc:
        return str(exc)
    except OSError as exc:
        return f"cannot write in {folder}: {exc.strerror or exc}"
    return None
