"""Argument helpers shared by the subcommands: validated at the boundary, once."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

import numpy as np

from ..errors import WorkbenchError
from ..scene import Scene, load_scene


class UsageError(WorkbenchError):
    """A command-line argument is invalid."""


def add_scene_argument(parser: argparse.ArgumentParser, *, optional: bool = False) -> None:
    kw: dict[str, object] = {"help": "scene file (TOML) or the name of a shipped scene, "
                                     "e.g. dijk2003-office"}
    if optional:
        kw.update(nargs="?", default="dijk2003-office")
    parser.add_argument("scene", **kw)  # type: ignore[arg-type]


def add_receiver_arguments(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    parser.add_argument("--rx", nargs=3, type=float, metavar=("X", "Y", "Z"), required=required,
                        help="receiver position in metres")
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
