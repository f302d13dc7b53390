"""``workbench emulate``: the device emulator on a pseudo-terminal (or a given port).

Prints ``device: PATH`` as the first line of stdout, then streams synthesised
captures (annotation frame, then capture frame) until Ctrl-C, SIGTERM or
``--frames N``. With ``--status`` a status line goes to stderr once per second;
a final ``emulate: done: key=value ...`` line goes there when it ends. (The
periodic line is opt-in: the README runs ``emulate --pty ... &`` in the same
terminal as the commands that read the device.)
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

import numpy as np

from ..device.emulator import Emulator
from ..device.faults import FaultConfig, FaultInjector
from ..device.path import load_path
from ..device.port import DevicePort, PtyPort, SerialPort
from ..device.stream import StreamStats, stream
from ..errors import WorkbenchError
from ..scene import check_receiver
from ._common import (
    UsageError,
    add_holder_argument,
    add_person_argument,
    add_receiver_arguments,
    add_scene_argument,
    person_walk,
    receiver_pose,
    scene_from,
    snr_db,
    world_scene,
)
from ._orientation import add_axis_spread_argument, add_imu_arguments, axis_spread, imu_model

#: Baud rate of ``--port`` when ``--baud`` is not given.
DEFAULT_PORT_BAUD = 921_600
_FAULT_SEED = 0xFA17


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "emulate", help="emulate the device: stream synthesised captures on a pty or a port",
        description="Stream captures synthesised by the model, each preceded by its truth "
                    "annotation, in the wire format (docs/capture-format.md), on a new "
                    "pseudo-terminal (--pty, the default) or a given port. The first line of "
                    "stdout is 'device: PATH'. On a pty the stream starts when a reader opens "
                    "the port; captures made while no reader listens are lost (seq gaps).")
    add_scene_argument(p)
    out = p.add_mutually_exclusive_group()
    out.add_argument("--pty", action="store_true", help="create a pseudo-terminal (default)")
    out.add_argument("--port", metavar="PATH", help="write to this port or pyserial URL instead")
    p.add_argument("--link", metavar="PATH", type=Path,
                   help="keep a symlink at PATH pointing to the pty (stable across disconnects)")
    where = p.add_mutually_exclusive_group(required=True)  # usage: (--rx X Y Z | --path F)
    where.add_argument("--rx", nargs=3, type=float, metavar=("X", "Y", "Z"),
                       help="a fixed receiver position in metres")
    where.add_argument("--path", metavar="FILE.csv", dest="path_file",
                       help="move the receiver along these waypoints (t_s,x,y,z or x,y,z)")
    add_receiver_arguments(p, axis_only=True)
    p.add_argument("--at-end", choices=("loop", "stop"), default="loop",
                   help="at the end of --path start again (default) or stay at the last waypoint")
    p.add_argument("--rate-hz", type=float, default=10.0, metavar="HZ",
                   help="captures per second (default 10)")
    p.add_argument("--snr-db", type=float, default=30.0, metavar="DB",
                   help="peak-to-noise ratio at the ADC in dB (default 30); 'inf' for none")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="noise and fault seed")
    add_person_argument(p)
    add_holder_argument(p)
    p.add_argument("--frames", type=int, default=None, metavar="N", help="stop after N captures")
    p.add_argument("--baud", type=int, default=None, metavar="B",
                   help=f"baud rate: of --port (default {DEFAULT_PORT_BAUD}); on a pty, pace the "
                        "bytes like a UART at B baud (default: unpaced, like USB CDC)")
    p.add_argument("--buffer", type=int, default=16, metavar="N",
                   help="captures that may wait for a slow reader before the oldest is dropped")
    p.add_argument("--no-wait", action="store_true",
                   help="start streaming at once, not when a reader opens the pty")
    add_axis_spread_argument(p)
    add_imu_arguments(p)
    p.add_argument("--status", action="store_true",
                   help="print a status line (made, sent, dropped, lost) to stderr every second")
    f = p.add_argument_group("fault injection (seeded by --seed)")
    f.add_argument("--drop-bytes", type=float, default=0.0, metavar="P",
                   help="probability per frame of losing one random byte")
    f.add_argument("--flip-bits", type=float, default=0.0, metavar="P",
                   help="probability per frame of flipping one random bit")
    f.add_argument("--garbage", type=float, default=0.0, metavar="P",
                   help="probability per capture of random garbage before it")
    f.add_argument("--stall-every", type=int, default=0, metavar="N",
                   help="every N captures, stall the link for --stall-s seconds mid-frame")
    f.add_argument("--stall-s", type=float, default=0.5, metavar="S", help="stall length (0.5 s)")
    f.add_argument("--disconnect-every", type=int, default=0, metavar="N",
                   help="every N captures, disappear for --disconnect-s seconds (new pty)")
    f.add_argument("--disconnect-s", type=float, default=1.0, metavar="S",
                   help="time away (default 1 s)")
    p.set_defaults(func=run)


def _validate(args: argparse.Namespace) -> None:
    if (args.rx is None) == (args.path_file is None):
        raise UsageError("give exactly one of --rx X Y Z and --path FILE.csv")
    if not (np.isfinite(args.rate_hz) and 0 < args.rate_hz <= 1000):
        raise UsageError(f"--rate-hz must be in (0, 1000], got {args.rate_hz}")
    snr_db("--snr-db", args.snr_db)
    if args.frames is not None and args.frames < 1:
        raise UsageError(f"--frames must be at least 1, got {args.frames}")
    if args.baud is not None and args.baud <= 0:
        raise UsageError(f"--baud must be positive, got {args.baud}")
    if not 1 <= args.buffer <= 10_000:
        raise UsageError(f"--buffer must be in [1, 10000], got {args.buffer}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be non-negative, got {args.seed}")
    if args.port is not None and args.link is not None:
        raise UsageError("--link is for --pty only")


def _faults(args: argparse.Namespace) -> FaultInjector:
    try:
        cfg = FaultConfig(drop_bytes=args.drop_bytes, flip_bits=args.flip_bits, garbage=args.garbage,
                          stall_every=args.stall_every, stall_s=args.stall_s,
                          disconnect_every=args.disconnect_every, disconnect_s=args.disconnect_s)
    except WorkbenchError as exc:
        raise UsageError(f"fault option: {exc}") from None
    seed = None if args.seed is None else [args.seed, _FAULT_SEED]
    return FaultInjector(cfg, np.random.default_rng(seed))


@contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGINT and SIGTERM set ``stop`` (for a clean exit) while inside the block."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run(args: argparse.Namespace) -> int:
    _validate(args)
    scene = world_scene(scene_from(args), args.person)
    snr = snr_db("--snr-db", args.snr_db)
    spread, imu = axis_spread(args), imu_model(args)
    if args.path_file is not None:
        if args.holder:
            raise UsageError("--holder is for --rx only (the body does not follow a --path)")
        rpath = load_path(args.path_file, at_end=args.at_end)
        walk = person_walk(args, scene)
        if walk is not None:  # the receiver must not walk into the person: each capture checked
            if args.frames is None:
                raise UsageError("--person-path with --path needs --frames N (each capture's "
                                 "receiver is checked to be outside the person)")
            walk.check_captures([rpath.position(k, args.rate_hz) for k in range(args.frames)],
                                args.rate_hz)
        emulator = Emulator(scene, path=rpath, receiver_axis=args.axis, rate_hz=args.rate_hz,
                            snr_db=snr, seed=args.seed, axis_spread_deg=spread, imu=imu,
                            person=walk)
    else:
        x, v = receiver_pose(scene, args.rx, args.axis)
        if args.holder:
            scene = world_scene(scene, None, holder_at=x)
        check_receiver(scene, x)
        walk = person_walk(args, scene, receiver_m=x)
        emulator = Emulator(scene, receiver_m=x, receiver_axis=v, rate_hz=args.rate_hz,
                            snr_db=snr, seed=args.seed, axis_spread_deg=spread, imu=imu,
                            person=walk)
    faults = _faults(args)

    open_port: Callable[[], DevicePort]
    bytes_per_s: float | None = None
    if args.port is not None:
        url, baud = args.port, args.baud or DEFAULT_PORT_BAUD
        open_port = lambda: SerialPort(url, baudrate=baud)  # noqa: E731
    else:
        link: Path | None = args.link
        baud_pty: int | None = args.baud
        open_port = lambda: PtyPort(link=link, baudrate=baud_pty)  # noqa: E731
        bytes_per_s = None if args.baud is None else args.baud / 10.0

    def on_open(port: DevicePort) -> None:
        print(f"device: {port.path}", flush=True)

    def on_status(s: StreamStats) -> None:
        print(f"emulate: {s.made} made, {s.sent} sent, {s.dropped} dropped (buffer full), "
              f"{s.lost} lost (no reader)", file=sys.stderr, flush=True)

    stop = threading.Event()
    with _stop_on_signals(stop):
        stats = stream(emulator, open_port, faults=faults, stop=stop, frames=args.frames,
                       max_units=args.buffer, bytes_per_s=bytes_per_s,
                       wait_for_reader=not args.no_wait and args.port is None,
                       on_open=on_open, on_status=on_status if args.status else None)
    print(f"emulate: done: {stats.line()}", file=sys.stderr, flush=True)
    return 0
