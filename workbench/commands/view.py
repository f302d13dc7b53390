"""``workbench view``: the 3D workbench in a browser (viser), fed by an emulator, a port or a file."""

from __future__ import annotations

import argparse
import socket
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import WorkbenchError
from . import _refine
from ._common import UsageError, add_scene_argument, receiver_pose, scene_from
from ._orientation import (
    add_axis_spread_argument,
    add_imu_arguments,
    axis_spread,
    imu_model,
    locator_scene,
)

if TYPE_CHECKING:  # the viewer (viser, matplotlib) is imported when `view` runs
    from ..app.viewer import Viewer
    from ..device.path import ReceiverPath
    from ..scene import Scene

#: the walk the default emulator's device follows (no --rx, no --path)
DEFAULT_WALK = Path(__file__).resolve().parents[1] / "data" / "paths" / "office-walk.csv"

#: the room the shipped walk was laid out in (dijk2003-office)
_WALK_ROOM_M = (3.73, 7.70, 2.97)


class ViewError(WorkbenchError):
    """The viewer cannot start (port in use, a recording without captures, ...)."""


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
                   help="where the receiver starts, m; with the emulator the device stands "
                        "still there (default: it walks the shipped path, "
                        "workbench/data/paths/office-walk.csv)")
    p.add_argument("--path", metavar="FILE.csv", dest="path_file", default=None,
                   help="the emulated device walks this path (waypoints as for "
                        "`emulate --path`) instead of the shipped walk")
    p.add_argument("--no-track", dest="track", action="store_false",
                   help="locate each capture alone at start (the GUI's 'track the receiver' "
                        "box switches it; default: tracked)")
    p.add_argument("--range-scale", action=argparse.BooleanOptionalAction, default=None,
                   help="the tracker estimates a sound-speed (range) scale online, as "
                        "`locate --track` (default: on, unless --refine-room)")
    p.add_argument("--host", default=None,
                   help="address to bind (default 127.0.0.1; anything else is reachable "
                        "from the network)")
    p.add_argument("--port", type=int, default=8080,
                   help="port (default 8080; a port in use is an error)")
    p.add_argument("--loop", action="store_true",
                   help="with --replay: start the recording again at its end (default: stop)")
    p.add_argument("--export-dir", metavar="DIR", default="figures",
                   help="folder the GUI's 'export figures' button writes PNGs to "
                        "(default ./figures)")
    p.add_argument("--seed", type=int, default=None, metavar="S",
                   help="the built-in emulator's seed (noise, --axis-spread axes, --imu)")
    add_axis_spread_argument(p)  # also tells the locator the spread (as evaluate does)
    add_imu_arguments(p)
    _refine.add_arguments(p, viewer=True)
    p.set_defaults(func=run)


def _check_recording(path: str) -> None:
    """Refuse a recording that holds no decodable capture (one line, with the decoder's counts)."""
    from ..capture import CaptureFrame, read_usig

    frames, st = read_usig(path)
    if not any(isinstance(f, CaptureFrame) for f in frames):
        raise ViewError(f"{path} holds no capture: {st.bytes_total} bytes, {st.frames} frames "
                        f"decoded, {st.crc_errors} CRC errors, {st.framing_errors} framing "
                        f"errors, {st.truncated_frames} truncated")


def _check_port(host: str, port: int) -> None:
    """Fail at once when the port is taken (viser would silently move to the next one)."""
    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ViewError(f"cannot start the viewer on {host}:{port}: the port is in use "
                            f"({exc.strerror or exc}); choose another with --port") from None


def default_walk(scene: Scene) -> ReceiverPath:
    """The shipped walk (:data:`DEFAULT_WALK`), stretched to the scene's room when the room is
    not the one it was laid out in (the same fractions of the room's size)."""
    from ..device.path import ReceiverPath, load_path

    walk = load_path(DEFAULT_WALK)
    size = np.asarray(scene.room.size_m, float)
    if np.allclose(size, _WALK_ROOM_M):
        return walk
    pts = walk.points_m / np.asarray(_WALK_ROOM_M) * size
    return ReceiverPath(pts, walk.times_s, walk.lines, walk.source, walk.at_end)


def build_viewer(args: argparse.Namespace) -> Viewer:
    """The :class:`~workbench.app.viewer.Viewer` the arguments ask for (not started)."""
    from ..app.viewer import SourceKind, Viewer
    from ..capture import CaptureSource, ReplaySource, SerialSource
    from ..device.emulator import EmulatorSource

    _refine.check_arguments(args)
    if getattr(args, "range_scale", None) and args.refine_room:
        raise UsageError("--range-scale and --refine-room do not go together (both refit the "
                         "sound speed)")
    refine = _refine.options_from(args) if args.refine_room else None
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
            print(f"workbench view: warning: binding to {host}; the viewer is reachable "
                  "from the network", file=sys.stderr)
    if args.path_file is not None and (args.replay or args.serial):
        raise UsageError("--path is for the built-in emulator, not --serial or --replay")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be non-negative, got {args.seed}")
    spread, imu = axis_spread(args), imu_model(args)
    if imu is not None and (args.replay or args.serial):
        raise UsageError("--imu is an option of the built-in emulator (a recording or a "
                         "device sends its own orientation)")
    scene = locator_scene(scene, spread)  # the emulator's axes come from `spread` itself
    kind: SourceKind
    source: CaptureSource
    if args.replay:
        _check_recording(args.replay)
        source, kind = ReplaySource(args.replay, rate_hz=None, loop=args.loop), "replay"
    elif args.serial:
        source, kind = SerialSource(args.serial, baudrate=args.baud), "serial"
    elif args.rx is not None and args.path_file is None:  # held still at --rx
        source = EmulatorSource(scene, receiver_m=tuple(rx), seed=args.seed,
                                axis_spread_deg=spread, imu=imu)
        kind = "emulator"
    else:  # a walk: --path, or the shipped one
        from ..device.path import load_path

        walk = load_path(args.path_file) if args.path_file is not None else default_walk(scene)
        walk.check_inside(scene.room.size_m, avoid=scene.base_position_m)
        source = EmulatorSource(scene, path=walk, seed=args.seed,
                                axis_spread_deg=spread, imu=imu)
        kind = "emulator"
    # the receiver gizmo rotates from the start when the axis is not known
    rotatable = scene.receiver_axis_spread_deg > 0 or imu is not None
    return Viewer(scene, source=source, source_kind=kind, host=host, port=args.port,
                  receiver_m=(float(rx[0]), float(rx[1]), float(rx[2])),
                  export_dir=args.export_dir, track=args.track, rotatable_receiver=rotatable,
                  refine_room=refine, range_scale=args.range_scale)


def run(args: argparse.Namespace) -> int:
    viewer = build_viewer(args)
    _check_port(viewer.host, viewer.port)
    try:
        viewer.start()
    except OSError as exc:
        viewer.stop()
        raise ViewError(f"cannot start the viewer on {viewer.host}:{args.port}: {exc}") from None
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
