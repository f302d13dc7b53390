"""``workbench locate --refine-room``: refine the room-wide parameters from the stream.

Each located capture is offered to a :class:`~workbench.study.online.OnlineCalibrator`.
Every ``--refine-every`` good captures it refits the window: on a recording at once
(before the next capture, so a run is reproducible), on a live port on a thread of its
own, off the capture path. An accepted fit is a new *scene revision*: later captures
are located with it, and each row says which revision located it
(``scene_revision``, 0 = the stated scene). ``--refine-room-out FITTED.toml`` writes
the last accepted revision at the end (or on Ctrl-C) as a complete scene file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..capture import CaptureFrame
from ..errors import ParameterError
from ..match import LocateResult, Locator
from ..scene import Scene
from ..study.objective import CalCapture
from ..study.online import DEFAULT_ONLINE_FIT, OnlineCalibrator, OnlineFit, OnlineOptions, RefitThread
from ._common import UsageError, output_file


def add_arguments(p: argparse.ArgumentParser, *, viewer: bool = False) -> None:
    g = p.add_argument_group("online refinement of the room (docs/calibration.md)")
    g.add_argument("--refine-room", action="store_true",
                   help="refine the room-wide parameters from the captures as they come and "
                        "locate later captures with each accepted fit ("
                        + ("the Model tab shows the fit and saves the fitted scene"
                           if viewer else "rows get scene_revision") + "; off by default)")
    g.add_argument("--refine-fit", nargs="+", default=None, metavar="NAME",
                   help="parameters or groups to refine, as calibrate --fit takes them "
                        f"(default: {' '.join(DEFAULT_ONLINE_FIT)})")
    g.add_argument("--refine-every", type=int, default=10, metavar="N",
                   help="refit after every N good captures (default 10)")
    g.add_argument("--refine-window", type=int, default=24, metavar="N",
                   help="fit the last N good captures (default 24; at least 10 are needed)")
    g.add_argument("--refine-no-leave-one-out", action="store_true",
                   help="with --refine-room: turn off the refit's leave-one-out screen of the "
                        "room-size scan (a capture that alone moves the room's x or y scan "
                        "is rejected; on by default)")
    if viewer:
        return
    g.add_argument("--refine-room-out", metavar="FITTED.toml", default=None,
                   help="with --refine-room: at the end (or Ctrl-C) write the last accepted "
                        "fit as a complete scene file (replaced if it exists)")


def check_arguments(args: argparse.Namespace) -> None:
    """The options that do not depend on the scene."""
    refine = args.refine_room
    if not refine:
        for opt, v, default in (("--refine-fit", args.refine_fit, None),
                                ("--refine-room-out", getattr(args, "refine_room_out", None),
                                 None),
                                ("--refine-every", args.refine_every, 10),
                                ("--refine-window", args.refine_window, 24),
                                ("--refine-no-leave-one-out",
                                 getattr(args, "refine_no_leave_one_out", False), False)):
            if v != default:
                raise UsageError(f"{opt} needs --refine-room")
        return
    for opt, v in (("--refine-every", args.refine_every), ("--refine-window", args.refine_window)):
        if v < 1:
            raise UsageError(f"{opt} must be at least 1, got {v}")
    if args.refine_window < 10:
        raise UsageError(f"--refine-window must be at least 10 (a refit needs 10 captures), "
                         f"got {args.refine_window}")
    options_from(args)  # unknown --refine-fit names
    if getattr(args, "refine_room_out", None) is not None:
        output_file("--refine-room-out", args.refine_room_out)


def options_from(args: argparse.Namespace) -> OnlineOptions:
    """The online calibrator's options of --refine-fit, --refine-every, --refine-window
    and --refine-no-leave-one-out."""
    fit = tuple(args.refine_fit) if args.refine_fit else DEFAULT_ONLINE_FIT
    try:
        return OnlineOptions(fit=fit, every=args.refine_every, window=args.refine_window,
                             min_captures=10, leave_one_out=not getattr(
                                 args, "refine_no_leave_one_out", False)).validated()
    except ParameterError as exc:
        raise UsageError(str(exc).replace("--fit", "--refine-fit")) from None


class Refiner:
    """The locate command's side of online refinement (see the module docstring)."""

    def __init__(self, args: argparse.Namespace, scene: Scene, *, json_rows: bool) -> None:
        try:
            self.calibrator = OnlineCalibrator(scene, options_from(args))
        except ParameterError as exc:
            raise UsageError(str(exc)) from None
        self.live = args.serial is not None
        self.json_rows = json_rows
        self.out = None if args.refine_room_out is None else Path(args.refine_room_out)
        self.thread = RefitThread(self.calibrator, on_fit=self._report, on_error=self._failed)
        self._used_revision = 0
        self._reported: list[str] = []

    @property
    def revision(self) -> int:
        return self.calibrator.revision

    def locator(self, locator: Locator, by_air: dict[Any, Locator]) -> Locator:
        """``locator``, or one of the newest accepted revision (the frames' air cache cleared)."""
        rev = self.calibrator.revision
        if rev == self._used_revision:
            return locator
        self._used_revision = rev
        by_air.clear()
        return Locator(self.calibrator.scene_now, locator.options)

    def add(self, frame: CaptureFrame, res: LocateResult | Any) -> None:
        """Offer a located capture: its LocateResult, or with --track its TrackUpdate (the
        tracker's position, status and chi^2)."""
        cap = CalCapture(samples=np.asarray(frame.samples), t0_s=frame.t0_ns * 1e-9, seq=frame.seq,
                         temperature_c=frame.temperature_c, humidity_pct=frame.humidity_pct)
        self.calibrator.add(cap, res)
        if self.live:
            self.thread.poke()
        elif self.calibrator.due():
            self._refit_now()

    def _refit_now(self) -> None:
        try:
            fit = self.calibrator.refit()
        except Exception as exc:
            self._failed(exc)
            return
        if fit is not None:
            self._report(fit)

    def finish(self, *, interrupted: bool) -> dict[str, Any]:
        """After the last capture: a last refit of what came since (not after Ctrl-C), then
        the summary's fields."""
        cal = self.calibrator
        if not interrupted:
            self.thread.wait()
            if cal.pending and len(cal) >= cal.options.min_captures:
                self._refit_now()
        return {"scene_revision": cal.revision, "refits": cal.refits,
                "refine_captures": len(cal)}

    def write(self) -> str | None:
        """Write --refine-room-out; the error message if it cannot be (None when written)."""
        if self.out is None:
            return None
        try:
            p = self.calibrator.write(self.out)
        except ParameterError as exc:
            return f"--refine-room-out: {exc}"
        print(f"workbench: refine-room: wrote revision {self.revision} to {p}", file=sys.stderr)
        return None

    def _report(self, fit: OnlineFit) -> None:
        if self.json_rows:
            sys.stdout.write(json.dumps({"refit": fit.report()}) + "\n")
            sys.stdout.flush()
        head = (f"revision {fit.revision}" if fit.accepted else f"not accepted ({fit.reason})")
        vals = ", ".join(f"{n} {fit.values[n]:.5g}" + ("" if n in fit.undetermined
                                                     else f" +- {fit.sigma[n]:.2g}")
                         for n in fit.stated_values)
        print(f"workbench: refine-room: {head} from {len(fit.used)} captures: {vals}; chi^2 "
              f"{fit.chi2_stated:.3f} -> {fit.chi2_after:.3f} ({fit.elapsed_s:.1f} s)",
              file=sys.stderr, flush=True)
        for w in fit.warnings:  # (the undetermined ones are in the line above)
            if w not in self._reported and "not determined" not in w:
                self._reported.append(w)
                print(f"workbench: warning: refine-room: {w}", file=sys.stderr)

    def _failed(self, exc: BaseException) -> None:
        print(f"workbench: warning: refine-room: a refit failed: {type(exc).__name__}: {exc}",
              file=sys.stderr, flush=True)
