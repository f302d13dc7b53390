"""``workbench record``: record a live capture port to a ``.usig`` file.

The file holds exactly the bytes the device sent (docs/capture-format.md),
written frame by frame, so a crash or kill loses at most the frame in flight.
Progress (frames, bytes, errors) goes to stderr; the command ends after
``--frames N`` captures, after ``--seconds S``, or on Ctrl-C.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import TextIO

from ..capture import PortError, Recorder, SerialSource, SourceState
from ..errors import WorkbenchError

__all__ = ["register", "run"]

#: After the N-th capture, how long to wait for its trailing annotation.
_ANNOTATION_GRACE_S = 1.0
_PROGRESS_EVERY_S = 1.0


class RecordUsageError(WorkbenchError, ValueError):
    """An option of ``workbench record`` is invalid."""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "record",
        help="record a live capture port to a .usig file",
        description="Read frames from a serial port or pyserial URL (/dev/ttyACM0, "
        "/dev/pts/N, socket://HOST:PORT, loop://) and write exactly the bytes received to "
        "a .usig recording, frame by frame. Reconnects if the device disappears. Stops "
        "after --frames captures, after --seconds, or on Ctrl-C.",
    )
    p.add_argument("port", metavar="PORT", help="serial port path or pyserial URL")
    p.add_argument("-o", "--output", required=True, metavar="FILE.usig", help="output file")
    p.add_argument(
        "--baud",
        type=int,
        default=921_600,
        metavar="B",
        help="baud rate (default 921600; ignored by USB CDC devices)",
    )
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--frames", type=int, metavar="N", help="stop after N captures")
    stop.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument(
        "--fsync",
        action="store_true",
        help="force every frame to disk (survives a power cut; slower)",
    )
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=0.0,
        metavar="S",
        help="if the port cannot be opened, keep retrying for S seconds (e.g. a device "
        "about to be plugged in); default 0: fail at once",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress, only the summary")
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    if args.baud <= 0:
        raise RecordUsageError(f"--baud must be positive, got {args.baud}")
    if not args.output:
        raise RecordUsageError("-o needs a file name")
    if args.frames is not None and args.frames < 1:
        raise RecordUsageError(f"--frames must be at least 1, got {args.frames}")
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        raise RecordUsageError(f"--seconds must be a positive number, got {args.seconds}")
    if not (math.isfinite(args.connect_timeout) and args.connect_timeout >= 0):
        raise RecordUsageError(
            f"--connect-timeout must be a non-negative number, got {args.connect_timeout}"
        )


def _progress(rec: Recorder, src: SerialSource, label: str) -> str:
    f, s = rec.stats, src.stats
    return (
        f"record: {label}  {f.captures} captures  {f.annotations} annotations  "
        f"{rec.bytes_written:,} bytes  {s.decoder.errors} errors  "
        f"{s.decoder.seq_gaps} lost  {s.reconnects} reconnects  [{s.state.value}]"
    )


def run(args: argparse.Namespace, *, stderr: TextIO | None = None) -> int:
    """Record until done; returns 0. User errors raise :class:`WorkbenchError`."""
    err = sys.stderr if stderr is None else stderr
    _check(args)
    rec = Recorder(
        args.output, overwrite=args.overwrite, fsync=args.fsync, max_captures=args.frames
    )
    try:
        src = SerialSource(args.port, baudrate=args.baud, on_bytes=rec.write)
        src.connect(args.connect_timeout)  # PortError with the reason if it cannot be opened
        with src:
            print(f"record: connected to {args.port}, writing {args.output}", file=err, flush=True)
            failed = _loop(args, rec, src, err)
            final = _progress(rec, src, "done:")
        if failed:
            raise PortError(f"recording stopped: {src.stats.last_error or 'port closed'}")
    except BaseException:
        rec.close()
        if rec.bytes_written == 0:
            _remove(args.output)
        raise
    rec.close()
    print(final, file=err, flush=True)
    return 0


def _loop(args: argparse.Namespace, rec: Recorder, src: SerialSource, err: TextIO) -> bool:
    """Record until a stop condition; True if the source closed by itself (an error)."""
    failed = False
    start = time.monotonic()
    next_print = start + _PROGRESS_EVERY_S
    reached_at: float | None = None
    tty = err.isatty()
    try:
        while True:
            src.get(timeout=0.1)  # the file is written by the tap; just keep the queue short
            now = time.monotonic()
            if src.state is SourceState.CLOSED:
                failed = not rec.complete
                break
            if rec.complete:
                break
            if args.frames is not None and rec.captures_written >= args.frames:
                reached_at = now if reached_at is None else reached_at
                if now - reached_at >= _ANNOTATION_GRACE_S:
                    break
            if args.seconds is not None and now - start >= args.seconds:
                break
            if not args.quiet and now >= next_print:
                next_print = now + _PROGRESS_EVERY_S
                line = _progress(rec, src, f"{now - start:6.1f} s")
                print(f"\r{line}" if tty else line, end="" if tty else "\n", file=err, flush=True)
    except KeyboardInterrupt:
        pass  # Ctrl-C ends a recording normally
    if tty and not args.quiet:
        print(file=err)
    return failed


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass
