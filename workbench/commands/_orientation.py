"""Receiver-orientation options shared by ``simulate``, ``emulate`` and ``evaluate``.

``--axis-spread DEG`` draws each capture's receiver axis uniformly over the
cone of that half-angle about the scene's (or ``--axis``) axis; ``--imu``
makes each capture carry the orientation an emulated IMU reports
(``docs/capture-format.md``, version 2), with ``--imu-noise-deg``,
``--imu-bias-deg`` and ``--imu-accuracy-deg``.
"""

from __future__ import annotations

import argparse
import math

from ..device.imu import ImuModel
from ..scene import Scene
from ._common import UsageError


def add_axis_spread_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--axis-spread", type=float, default=0.0, metavar="DEG",
                        help="draw each capture's receiver axis uniformly within DEG degrees of "
                             "the axis (0 ... 180, default 0: the axis itself), seeded by --seed")


def add_imu_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("IMU orientation (version-2 frames, seeded by --seed)")
    g.add_argument("--imu", action="store_true",
                   help="each capture carries the orientation an emulated IMU reports")
    g.add_argument("--imu-noise-deg", type=float, default=1.0, metavar="DEG",
                   help="IMU noise per tangent component, degrees (default 1)")
    g.add_argument("--imu-bias-deg", type=float, default=0.0, metavar="DEG",
                   help="a fixed IMU error of DEG degrees in a seeded direction (default 0)")
    g.add_argument("--imu-accuracy-deg", type=float, default=None, metavar="DEG",
                   help="the accuracy the IMU states (default: the noise, at least 1 degree)")


def axis_spread(args: argparse.Namespace) -> float:
    """``--axis-spread``, validated."""
    v = float(args.axis_spread)
    if not (math.isfinite(v) and 0.0 <= v <= 180.0):
        raise UsageError(f"--axis-spread must be in [0, 180] degrees, got {args.axis_spread}")
    return v


def locator_scene(scene: Scene, spread_deg: float) -> Scene:
    """The scene the locator is given for captures made with ``--axis-spread``: the
    scene's own ``axis_spread_deg``, raised to ``spread_deg`` (never lowered)."""
    if spread_deg > scene.receiver_axis_spread_deg:
        return scene.replace(receiver_axis_spread_deg=spread_deg)
    return scene


def imu_model(args: argparse.Namespace) -> ImuModel | None:
    """The :class:`ImuModel` of ``--imu ...``, or None without ``--imu``."""
    if not args.imu:
        return None
    for name in ("imu_noise_deg", "imu_bias_deg", "imu_accuracy_deg"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise UsageError(f"--{name.replace('_', '-')} must be finite, got {v}")
    if not 0.0 <= args.imu_noise_deg <= 90.0:
        raise UsageError(f"--imu-noise-deg must be in [0, 90], got {args.imu_noise_deg}")
    if not 0.0 <= args.imu_bias_deg <= 180.0:
        raise UsageError(f"--imu-bias-deg must be in [0, 180], got {args.imu_bias_deg}")
    if args.imu_accuracy_deg is not None and not 0.0 <= args.imu_accuracy_deg <= 180.0:
        raise UsageError(f"--imu-accuracy-deg must be in [0, 180], got {args.imu_accuracy_deg}")
    seed = getattr(args, "seed", None)
    return ImuModel(noise_deg=args.imu_noise_deg, bias_deg=args.imu_bias_deg,
                    accuracy_deg=args.imu_accuracy_deg,
                    seed=None if seed is None else abs(int(seed)))
