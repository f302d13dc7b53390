"""Argument helpers shared by the subcommands: validated at the boundary, once."""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import WorkbenchError
from ..scene import Scene, load_scene

if TYPE_CHECKING:
    from ..device.person import PersonWalk


class UsageError(WorkbenchError):
    """A command-line argument is invalid."""


def add_scene_argument(parser: argparse.ArgumentParser, *, optional: bool = False) -> None:
    kw: dict[str, object] = {"help": "scene file (TOML) or the name of a shipped scene, "
                                     "e.g. dijk2003-office"}
    if optional:
        kw.update(nargs="?", default="dijk2003-office")
    parser.add_argument("scene", **kw)  # type: ignore[arg-type]


def add_receiver_arguments(parser: argparse.ArgumentParser, *, required: bool = True,
                           axis_only: bool = False) -> None:
    """--rx X Y Z and --axis (``axis_only``: the caller adds --rx, e.g. to a group)."""
    if not axis_only:
        parser.add_argument("--rx", nargs=3, type=float, metavar=("X", "Y", "Z"),
                            required=required, help="receiver position in metres")
    parser.add_argument("--axis", nargs=3, type=float, metavar=("AX", "AY", "AZ"),
                        help="receiver pointing direction (default: the scene's)")


def finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise UsageError(f"{name} must be a finite number, got {value}")
    return value


def positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{name} must be positive, got {value}")
    return value


def non_negative_int(name: str, value: int | None) -> int | None:
    if value is not None and value < 0:
        raise UsageError(f"{name} must be zero or more, got {value}")
    return value


def snr_db(name: str, value: float) -> float | None:
    """An SNR in dB: a finite number, or +inf for no noise (returned as None)."""
    if value == math.inf:
        return None
    if not math.isfinite(value) or not -60.0 <= value <= 200.0:
        raise UsageError(f"{name} must be a number of dB in [-60, 200] or inf, got {value}")
    return value


#: Most image sources a ray listing or a synthesis may trace: about 0.8 KB and
#: 5 us each, so this is about 0.4 GB and a few seconds (500 m in the office
#: room would be 6 million: 60 s and 5.7 GB).
MAX_IMAGE_SOURCES = 500_000


def estimated_images(scene: Scene, max_distance_m: float) -> float:
    """About how many image sources lie within ``max_distance_m`` of a receiver.

    The image rooms tile space, one per room volume V, so a sphere of radius d
    holds about (4/3) pi d^3 / V of them: the count grows as (d/L)^3.
    """
    volume = float(np.prod(scene.room.size_m))
    return 4.0 / 3.0 * math.pi * max_distance_m**3 / volume


def max_distance(scene: Scene, name: str, value: float) -> float:
    """A positive path length whose image-source count stays within MAX_IMAGE_SOURCES."""
    d = positive(name, value)
    n = estimated_images(scene, d)
    if n > MAX_IMAGE_SOURCES:
        volume = float(np.prod(scene.room.size_m))
        limit = (3.0 * volume * MAX_IMAGE_SOURCES / (4.0 * math.pi)) ** (1.0 / 3.0)
        raise UsageError(
            f"{name} {d:g} m would trace about {n:,.0f} image sources (~{n * 0.8e-6:.1f} GB); "
            f"at most {MAX_IMAGE_SOURCES:,} are allowed, i.e. {limit:.0f} m in this room")
    return d


def output_file(name: str, path: str | os.PathLike[str], *, overwrite: bool = True) -> Path:
    """Check, before any work, that ``path`` can be written: its folder exists and is
    writable, it is not a folder, and (unless ``overwrite``) it does not exist."""
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise UsageError(f"{name} {p} is a folder, not a file")
    if not folder.is_dir():
        raise UsageError(f"{name} {p}: the folder {folder} does not exist")
    _probe(name, p, folder)
    if p.exists():
        if not overwrite:
            raise UsageError(f"{p} exists (use --overwrite to replace it)")
        if not os.access(p, os.W_OK):
            raise UsageError(f"{name} {p} exists and is not writable")
    return p


def output_folder(name: str, path: str | os.PathLike[str]) -> Path:
    """Make (if needed) and check a writable output folder, before any work."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{name} {p} exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{name} {p}: cannot make the folder: {exc.strerror or exc}") from None
    _probe(name, p, p)
    return p


def _probe(name: str, path: Path, folder: Path) -> None:
    """Create and remove a file in ``folder``: the one sure test that it is writable."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".workbench-probe-")
    except OSError as exc:
        raise UsageError(f"{name} {path}: cannot write in {folder}: "
                         f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)


def receiver_pose(scene: Scene, rx: Sequence[float] | None, axis: Sequence[float] | None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Validate --rx (inside the room) and --axis (non-zero, normalised)."""
    if rx is None:
        raise UsageError("--rx X Y Z is required")
    x = np.asarray([finite("--rx", float(v)) for v in rx])
    size = np.asarray(scene.room.size_m)
    if np.any(x < 0) or np.any(x > size):
        raise UsageError(f"--rx {x.tolist()} is outside the room {size.tolist()}")
    if np.allclose(x, scene.base_position_m):
        raise UsageError("--rx is at the base station itself")
    if axis is None:
        v = np.asarray(scene.receiver_axis)
    else:
        v = np.asarray([finite("--axis", float(a)) for a in axis])
        n = float(np.linalg.norm(v))
        if n < 1e-12:
            raise UsageError("--axis must not be the zero vector")
        v = v / n
    return x, v


def scene_from(args: argparse.Namespace) -> Scene:
    return load_scene(args.scene)


def add_person_argument(parser: argparse.ArgumentParser) -> None:
    """--person X Y: a person (the shipped mesh) in the world but not in the locator's scene."""
    parser.add_argument("--person", type=float, nargs=2, default=None, metavar=("X", "Y"),
                        help="a person (assets/person.stl, 0.45 x 0.30 x 1.80 m) standing at "
                             "X, Y on the floor: in the synthesised world only, not in the scene")
    parser.add_argument("--person-path", default=None, metavar="FILE.csv",
                        help="the same person walking along these floor waypoints (t_s,x,y or "
                             "x,y, looping; capture seq is at seq / 10 Hz, in emulate at "
                             "seq / --rate-hz): in the synthesised world only (docs/obstacles.md)")


def person_walk(args: argparse.Namespace, scene: Scene, *,
                receiver_m: Sequence[float] | np.ndarray | None = None) -> PersonWalk | None:
    """The walk of ``--person-path`` checked against ``scene`` (and a fixed receiver), or None."""
    from ..device.person import PersonWalk

    file = getattr(args, "person_path", None)
    if file is None:
        return None
    if getattr(args, "person", None) is not None:
        raise UsageError("give at most one of --person X Y and --person-path FILE.csv")
    walk = PersonWalk.load(file)
    walk.check(scene, receiver_m=receiver_m)
    return walk


def add_holder_argument(parser: argparse.ArgumentParser) -> None:
    """--holder: the body of the person holding the receiver, between it and the base station."""
    parser.add_argument("--holder", action="store_true",
                        help="put the holder's body (assets/person.stl) 0.25 m from the receiver "
                             "towards the base station, in the synthesised world only (--rx only)")


def world_scene(scene: Scene, person: Sequence[float] | None, *,
                holder_at: Sequence[float] | np.ndarray | None = None) -> Scene:
    """The scene the captures are synthesised in: ``scene`` plus the person and the holder, if any."""
    from ..scene import holder_obstacle, person_obstacle

    if person is not None:
        x, y = (finite("--person", float(v)) for v in person)
        scene = scene.with_obstacles(person_obstacle(x, y))
    if holder_at is not None:
        scene = scene.with_obstacles(holder_obstacle(scene.base_position_m, holder_at))
    return scene


def annotation_truth(frame: object) -> list[float] | None:
    """The true position ``truth_m`` an annotation frame gives its capture, if any."""
    data = getattr(frame, "data", None)
    t = data.get("truth_m") if isinstance(data, dict) else None
    if isinstance(t, list) and len(t) == 3:
        return [float(v) for v in t]
    return None
