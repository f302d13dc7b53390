"""``workbench calibrate``: fit the scene's room-wide parameters to a recording."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..capture import read_usig
from ..errors import ParameterError
from ..scene_io import write_scene
from ..study.calibrate import CalibrationError, calibrate, captures_from_frames
from ..study.fitparams import DEFAULT_FIT, FIT_PARAMETERS, GROUPS, expand_fit
from ._common import UsageError, add_scene_argument, scene_from


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "calibrate", help="fit the room's parameters to a recording; write the fitted scene",
        description="Fit the air temperature (sound speed and absorption), the room size per "
                    "axis, the six reflection factors, the transducers' centre frequency and Q "
                    "and (with --fit) small corrections to the base station's position and axis "
                    "to the captures of a recording. Survey mode when annotation frames give "
                    "every capture's true position; self mode (--self, or no annotations) "
                    "locates the captures and fits their positions with the room. Writes a "
                    "complete scene TOML with a header of fitted values +- uncertainty.",
        epilog="Parameters (unit): " + ", ".join(f"{n} ({p.unit})" for n, p in FIT_PARAMETERS.items())
               + ". Groups: " + ", ".join(GROUPS) + ". Default: "
               + ", ".join(sorted({n.rsplit('.', 1)[0] if n.count('.') > 1 else n
                                   for n in DEFAULT_FIT})) + ". Frames that carry a measured "
               "temperature or humidity override the scene's for that capture.")
    add_scene_argument(p)
    p.add_argument("recording", help="the captures (.usig)")
    p.add_argument("-o", "--output", required=True, metavar="FITTED.toml",
                   help="the fitted scene, a complete scene file (refused if it exists, unless "
                        "--overwrite)")
    p.add_argument("--self", dest="self_mode", action="store_true",
                   help="self-calibration: ignore annotations, fit the captures' positions too")
    p.add_argument("--fit", nargs="+", default=None, metavar="NAME",
                   help="parameters or groups to fit (default: air, room, transducers)")
    p.add_argument("--max-captures", type=int, default=80, metavar="N",
                   help="fit at most N captures, spread over the recording (default 80)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes to share the work (default: one per core; 1: this one); "
                        "the result does not depend on it")
    p.add_argument("--move-cycles", action="store_true",
                   help="survey mode: where a room size's neighbouring carrier cycle fits clearly "
                        "better, restart the fit there (off by default: on the development "
                        "surveys it made the sizes right and the located median worse; "
                        "docs/calibration.md)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scene = scene_from(args)
    out = Path(args.output)
    if out.exists() and not args.overwrite:
        raise UsageError(f"{str(out)!r} exists (use --overwrite)")
    if args.max_captures < 1:
        raise UsageError("--max-captures must be at least 1")
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be at least 1")
    try:
        fit = expand_fit(args.fit)
    except ParameterError as exc:
        raise UsageError(str(exc)) from None
    frames, _ = read_usig(args.recording)
    caps = captures_from_frames(frames)
    if not caps:
        raise CalibrationError(f"{args.recording}: no captures in the recording")
    mode = "self" if args.self_mode or any(c.truth_m is None for c in caps) else "survey"

    from tqdm import tqdm

    bar = tqdm(desc=f"calibrate ({mode})", unit="eval", file=sys.stderr)

    def progress(stage: str, count: int) -> None:
        bar.set_postfix_str(stage, refresh=False)
        bar.update(count - bar.n)

    try:
        res = calibrate(scene, caps, fit=fit, mode=mode, max_captures=args.max_captures,
                        progress=progress, workers=args.workers, move_cycles=args.move_cycles)
    finally:
        bar.close()
    try:  # whole, or not at all
        write_scene(res.scene.replace(name=f"{scene.name}-calibrated"), out, header=res.header())
    except ParameterError as exc:
        raise UsageError(str(exc)) from None
    for w in res.warnings:
        print(f"workbench: warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps({**res.report(), "output": str(out)}))
    else:
        print("\n".join(res.header()))
        print(f"wrote {out}")
    return 0
