"""``workbench locate REC.usig --track --self-calibrate``: calibrate from the recording, then track.

Stage 1 reads the whole recording and self-calibrates the scene's room-wide
parameters from its captures (:func:`workbench.track.calibrated.self_calibrate`,
a progress bar on stderr); ``--self-calibrate-out FITTED.toml`` writes the fitted
scene before the tracking starts. Stage 2 tracks the recording with the fitted
scene (``_tracking.tracked_rows``); each row carries ``scene_revision``: 1 the
self-calibrated scene, 0 the stated one (when the calibration failed: a warning on
stderr says why and the track uses the stated scene).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..capture import AnnotationFrame, CaptureFrame
from ..errors import ParameterError
from ..match import Locator
from ..scene_io import write_scene
from ..study.fitparams import expand_fit
from ._common import UsageError


def add_arguments(g: Any) -> None:
    """The options, in the tracking group."""
    g.add_argument("--self-calibrate", action="store_true",
                   help="with --track on a recording: first self-calibrate the room-wide "
                        "parameters from the recording itself (minutes of CPU), then track with "
                        "the fitted scene; rows get scene_revision (docs/track-calibrated.md)")
    g.add_argument("--self-calibrate-out", metavar="FITTED.toml", default=None,
                   help="with --self-calibrate: write the fitted scene (replaced if it exists)")
    g.add_argument("--self-calibrate-fit", nargs="+", default=None, metavar="NAME",
                   help="with --self-calibrate: the parameters or groups to fit, as calibrate "
                        "--fit takes them (default: air, room, transducers)")
    g.add_argument("--self-calibrate-max-captures", type=int, default=80, metavar="N",
                   help="with --self-calibrate: fit at most N captures, spread over the "
                        "recording (default 80)")


def check_arguments(args: argparse.Namespace) -> None:
    """Refuse the combinations that make no sense (one-line errors)."""
    if not args.self_calibrate:
        for opt, v, default in (("--self-calibrate-out", args.self_calibrate_out, None),
                                ("--self-calibrate-fit", args.self_calibrate_fit, None),
                                ("--self-calibrate-max-captures",
                                 args.self_calibrate_max_captures, 80)):
            if v != default:
                raise UsageError(f"{opt} needs --self-calibrate")
        return
    if not args.track:
        raise UsageError("--self-calibrate needs --track")
    if args.serial is not None:
        raise UsageError("--self-calibrate needs a whole recording, not --serial (use "
                         "--refine-room to refine live)")
    if getattr(args, "refine_room", False):
        raise UsageError("--self-calibrate and --refine-room do not go together (both fit the "
                         "room-wide parameters)")
    if args.self_calibrate_max_captures < 1:
        raise UsageError("--self-calibrate-max-captures must be at least 1")
    try:
        expand_fit(args.self_calibrate_fit)
    except ParameterError as exc:
        raise UsageError(f"--self-calibrate-fit: {exc}") from None
    out = args.self_calibrate_out
    if out is not None and not Path(out).resolve().parent.is_dir():  # before minutes of fitting
        raise UsageError(f"--self-calibrate-out: no folder {str(Path(out).parent)!r}")


class SceneInForce:
    """Stands in for ``--refine-room``'s refiner in ``_tracking._track``: one scene
    revision for the whole recording (its locator, its number in the rows)."""

    def __init__(self, locator: Locator, revision: int) -> None:
        self._locator = locator
        self.revision = revision

    def locator(self, locator: Locator, by_air: dict[Any, Locator]) -> Locator:
        return self._locator

    def add(self, frame: Any, update: Any) -> None:
        pass


def calibrate_first(args: argparse.Namespace, locator: Locator,
                    frames: Iterator[CaptureFrame | AnnotationFrame]
                    ) -> tuple[list[CaptureFrame | AnnotationFrame], SceneInForce]:
    """Stage 1: the recording's frames (read whole) and the scene in force for stage 2."""
    from tqdm import tqdm

    from ..track.calibrated import self_calibrate

    recorded = list(frames)
    caps = [f for f in recorded if isinstance(f, CaptureFrame)]
    if args.frames is not None:  # calibrate on the captures that will be tracked
        caps = caps[:args.frames]
    stated = locator.scene
    bar = tqdm(desc="self-calibrate", unit="eval", file=sys.stderr)

    def progress(stage: str, count: int) -> None:
        bar.set_postfix_str(stage, refresh=False)
        bar.update(count - bar.n)

    try:
        fitted, res, err = self_calibrate(stated, caps, fit=args.self_calibrate_fit,
                                          max_captures=args.self_calibrate_max_captures,
                                          locate_options=locator.options, progress=progress)
    finally:
        bar.close()
    if res is None:
        out = "" if args.self_calibrate_out is None else f"; {args.self_calibrate_out} not written"
        print(f"workbench: warning: self-calibration failed ({err}); tracking with the stated "
              f"scene (scene_revision 0){out}", file=sys.stderr)
        return recorded, SceneInForce(locator, 0)
    for w in res.warnings:
        print(f"workbench: warning: self-calibrate: {w}", file=sys.stderr)
    fitted_values = ", ".join(f"{n} {res.values[n]:.6g}" for n in res.values
                              if n not in res.undetermined)
    print(f"workbench: self-calibrated from {len(res.used)} captures ({res.elapsed_s:.0f} s): "
          f"{fitted_values or 'nothing determined'}; tracking with scene_revision 1",
          file=sys.stderr)
    if args.self_calibrate_out is not None:
        head = [f"Written by `workbench locate --track --self-calibrate` from {args.capture}."]
        try:  # whole, or not at all
            write_scene(fitted, Path(args.self_calibrate_out), header=head + res.header())
        except ParameterError as exc:
            raise UsageError(str(exc)) from None
    return recorded, SceneInForce(Locator(fitted, locator.options), 1)
