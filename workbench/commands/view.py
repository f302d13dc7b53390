"""``workbench view``: the 3D workbench in a browser (viser), fed by an emulator, a port or a file."""

from __future__ import annotations

import argparse
import sys
import threading
import warnings
from typing import Any

from ..errors import WorkbenchError
from ._common import UsageError, add_scene_argument, receiver_pose, scene_from


class ViewError(WorkbenchError):
    """The viewer cannot start (missing source module, port in use, ...)."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "view", help="open the 3D workbench in a browser (default: the shipped office "
                     "scene with the built-in emulator)",
        description="Start a local web viewer of a scene: the room, base station, image "
                    "sources, LoS sphere and match map; drag the receiver to see the predicted "
                    "signature. Captures come from the built-in emulator (default), a serial "
                    "port or a .usig recording.")
    add_scene_argument(p, optional=True)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--emulate", action="store_true",
                     help="use the built-in device emulator (the default)")
    src.add_argument("--serial", metavar="PORT",
                     help="read captures from a serial port or pyserial URL")
    src.add_argument("--replay", metavar="FILE.usig", help="replay a recording")
    p.add_argument("--baud", type=int, default=115_200, metavar="B",
                   help="serial baud rate (default 115200)")
    p.add_argument("--rx", nargs=3, type=float, metavar=("X", "Y", "Z"), default=None,
                   help="where the receiver (and the emulated device) starts, m")
    p.add_argument("--host", default=None,
                   help="address to bind (default 127.0.0.1; anything else is reachable "
                        "from the network)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    p.set_defaults(func=run)


def build_viewer(args: argparse.Namespace) -> Any:
    """The :class:`~workbench.app.viewer.Viewer` the arguments ask for (not started)."""
    from ..app.viewer import SourceKind, Viewer

    scene = scene_from(args)
    rx_arg = args.rx if args.rx is not None else (2.6, 1.7, 1.27)
    rx, _ = receiver_pose(scene, rx_arg, None)
    if args.baud <= 0:
        raise UsageError(f"--baud must be positive, got {args.baud}")
    if not 0 <= args.port < 65536:
        raise UsageError(f"--port must be in [0, 65535], got {args.port}")
    host = "127.0.0.1"
    if args.host is not None:
        host = args.host
        if host not in ("127.0.0.1", "localhost", "::1"):
            warnings.warn(f"binding to {host}: the viewer is reachable from the network",
                          stacklevel=2)
            print(f"workbench view: warning: binding to {host}; the viewer is reachable "
                  "from the network", file=sys.stderr)
    kind: SourceKind
    source: Any
    if args.replay:
        from ..capture import ReplaySource

        source, kind = ReplaySource(args.replay, rate_hz=None, loop=True), "replay"
    elif args.serial:
        from ..capture import SerialSource

        source, kind = SerialSource(args.serial, baudrate=args.baud), "serial"
    else:
        try:
            from ..device.emulator import EmulatorSource
        except ImportError as exc:
            raise ViewError(f"the built-in emulator is not available ({exc}); use --replay "
                            "FILE.usig or --serial PORT") from None
        source = EmulatorSource(scene, receiver_m=tuple(rx))
        kind = "emulator"
    return Viewer(scene, source=source, source_kind=kind, host=host, port=args.port,
                  receiver_m=(float(rx[0]), float(rx[1]), float(rx[2])))


def run(args: argparse.Namespace) -> int:
    viewer = build_viewer(args)
    try:
        viewer.start()
    except OSError as exc:
        viewer.stop()
        raise ViewError(f"cannot start the viewer on {args.host or '127.0.0.1'}:"
                        f"{args.port}: {exc}") from None
    print(f"workbench view: {viewer.scene.name} ({viewer.source_kind}) at {viewer.url}"
          "  (Ctrl-C stops)", flush=True)
    stop = threading.Event()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        print("workbench view: stopping", file=sys.stderr)
    finally:
        viewer.stop()
    return 0
