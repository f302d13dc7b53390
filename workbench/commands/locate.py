"""``workbench locate``: locate every capture of a recording or a live port."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from ..capture import AnnotationFrame, CaptureFrame, DecodeStats, read_usig
from ..match import METRICS, LocateOptions, LocateResult, Locator
from ._common import UsageError, add_scene_argument, positive, scene_from


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "locate", help="locate the captures of a .usig recording or a live serial port",
        description="Locate each capture by signature matching (Dijk et al. 2003, section 4, "
                    "with the robust metric and refinement of this workbench). Prints one line "
                    "(or JSON object) per capture and a summary.")
    add_scene_argument(p)
    p.add_argument("capture", nargs="?", help="recording (.usig); omit with --serial")
    p.add_argument("--serial", metavar="PORT", help="read live captures from a port or pyserial URL")
    p.add_argument("--baud", type=int, default=115200, help="baud rate for --serial")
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
    p.set_defaults(func=run)


def options_from(args: argparse.Namespace) -> LocateOptions:
    kw: dict[str, Any] = {"metric": args.metric}
    if args.grid_rad is not None:
        kw["grid_step_rad"] = positive("--grid-rad", args.grid_rad)
    if args.grid_m is not None:
        kw["grid_step_m"] = positive("--grid-m", args.grid_m)
    if args.window_m is not None:
        a, b = args.window_m
        if not 0 <= a < b:
            raise UsageError(f"--window-m needs 0 <= A < B, got {a} {b}")
        kw["window_m"] = (a, b)
    kw["max_height_m"] = args.max_height
    kw["min_height_m"] = args.min_height
    return LocateOptions(**kw).validated()


def _from_file(path: str) -> tuple[Iterator[CaptureFrame | AnnotationFrame], list[DecodeStats]]:
    frames, stats = read_usig(path)
    return iter(frames), [stats]


def _row(cap: CaptureFrame, res: LocateResult, truth: list[float] | None, elapsed: float
         ) -> dict[str, Any]:
    pos = None if res.position_m is None else [round(float(v), 4) for v in res.position_m]
    err = None
    if truth is not None and res.position_m is not None:
        err = round(float(np.linalg.norm(res.position_m - np.asarray(truth))), 4)
    return {"seq": cap.seq, "status": res.status, "position_m": pos,
            "alternatives": [[round(float(v), 4) for v in a] for a in res.alternatives_m],
            "los_distance_m": None if res.d_los_m is None else round(res.d_los_m, 4),
            "match": None if res.match_value is None else round(res.match_value, 5),
            "candidates": res.n_candidates, "truth_m": truth, "error_m": err,
            "elapsed_ms": round(elapsed * 1e3, 1), "message": res.message}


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


def run(args: argparse.Namespace) -> int:
    scene = scene_from(args)
    if (args.capture is None) == (args.serial is None):
        raise UsageError("give either a CAPTURE.usig file or --serial PORT")
    if args.frames is not None and args.frames < 1:
        raise UsageError(f"--frames must be at least 1, got {args.frames}")
    locator = Locator(scene, options_from(args))
    by_air: dict[tuple[float, float], Locator] = {}  # frames' measured air (docs/calibration.md)
    out = sys.stdout
    rows: list[dict[str, Any]] = []
    truths: dict[int, list[float]] = {}
    source = None
    if args.serial is not None:
        from ..capture.serial_source import SerialSource

        source = SerialSource(args.serial, baudrate=args.baud)
        source.start()
        frames: Iterator[CaptureFrame | AnnotationFrame] = iter(source)
    else:
        frames, _ = _from_file(args.capture)
    if not args.json:
        out.write(f"{'seq':>5} {'status':<11} {'x':>7} {'y':>7} {'z':>7} {'d_los':>7} "
                  f"{'error_m':>8} {'ms':>7}\n")
    try:
        for fr in frames:
            if isinstance(fr, AnnotationFrame):
                t = fr.data.get("truth_m")
                if isinstance(t, list) and len(t) == 3:
                    truths[fr.seq] = [float(v) for v in t]
                continue
            t_start = time.perf_counter()
            res = frame_locator(locator, fr, by_air).locate(fr.samples, t0_s=fr.t0_ns * 1e-9,
                                                    sample_rate_hz=fr.sample_rate_hz,
                                                    adc_bits=fr.adc_bits)
            row = _row(fr, res, truths.pop(fr.seq, None), time.perf_counter() - t_start)
            rows.append(row)
            if args.json:
                out.write(json.dumps(row) + "\n")
            else:
                p = row["position_m"] or [float("nan")] * 3
                e = "" if row["error_m"] is None else f"{row['error_m']:.4f}"
                d = "" if row["los_distance_m"] is None else f"{row['los_distance_m']:.3f}"
                out.write(f"{row['seq']:5d} {row['status']:<11} {p[0]:7.3f} {p[1]:7.3f} {p[2]:7.3f} "
                          f"{d:>7} {e:>8} {row['elapsed_ms']:7.1f}"
                          + (f"  {row['message']}" if row["message"] else "") + "\n")
            out.flush()
            if args.frames is not None and len(rows) >= args.frames:
                break
    except KeyboardInterrupt:
        pass
    finally:
        if source is not None:
            source.stop()
    if source is not None:
        dstats = source.stats.decoder
        dropped = source.stats.dropped_captures
    else:
        _, (dstats,) = _from_file(args.capture)
        dropped = 0
    errs = np.array([r["error_m"] for r in rows if r["error_m"] is not None])
    summ = {"frames": len(rows), "located": sum(r["position_m"] is not None for r in rows),
            "median_error_m": round(float(np.median(errs)), 4) if errs.size else None,
            "p90_error_m": round(float(np.percentile(errs, 90)), 4) if errs.size else None,
            "skipped_bytes": dstats.bytes_skipped, "bad_frames": dstats.errors,
            "lost_captures": dstats.seq_gaps, "dropped_captures": dropped}
    if args.json:
        out.write(json.dumps({"summary": summ}) + "\n")
    else:
        out.write("summary: " + ", ".join(f"{k} {v}" for k, v in summ.items()) + "\n")
    return 0
