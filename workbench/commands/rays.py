"""``workbench rays``: the arrivals at a receiver, sorted by path length."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..physics.rays import arrivals
from ..scene import check_receiver
from ._common import (
    UsageError,
    add_receiver_arguments,
    add_scene_argument,
    max_distance,
    receiver_pose,
    scene_from,
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "rays", help="list the rays (image sources) reaching a receiver",
        description="The arrivals at a receiver position, sorted by path length: distance, "
                    "delay, amplitude (Gamma x beampatterns x spreading x absorption), "
                    "reflection order and image-source position. Paths blocked by the "
                    "scene's obstacles are left out; a reflection off an obstacle face "
                    "shows the obstacle's name in the walls column.")
    add_scene_argument(p)
    add_receiver_arguments(p)
    p.add_argument("--max-distance", type=float, default=15.0, metavar="M",
                   help="longest path length in metres (default 15); refused if it would trace "
                        "more than 500,000 image sources (their number grows as distance^3)")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="print only the first N arrivals (N >= 1; table only)")
    p.add_argument("--json", action="store_true", help="print a JSON array of objects")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.limit is not None and args.limit < 1:
        raise UsageError(f"--limit must be at least 1, got {args.limit}")
    scene = scene_from(args)
    x, v = receiver_pose(scene, args.rx, args.axis)
    check_receiver(scene, x)
    arr = arrivals(scene, x, receiver_axis=v,
                   max_distance=max_distance(scene, "--max-distance", args.max_distance))
    rows: list[dict[str, Any]] = [{"distance_m": float(arr.distance_m[i]), "delay_s": float(arr.delay_s[i]),
             "amplitude": float(arr.amplitude[i]), "order": int(arr.order[i]),
             "image_m": [float(c) for c in arr.image_m[i]],
             "walls": {s: int(n) for s, n in zip(("x0", "x1", "y0", "y1", "z0", "z1"),
                                                 arr.wall_counts[i], strict=True) if n},
             "obstacle": (arr.obstacle_names[arr.obstacle[i]] if arr.obstacle[i] >= 0 else None)}
            for i in range(len(arr))]
    if args.json:
        json.dump(rows, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    shown = rows if args.limit is None else rows[: args.limit]
    out = sys.stdout
    out.write(f"# {scene.name}: {len(rows)} rays within {args.max_distance:g} m of "
              f"rx = ({x[0]:.3f}, {x[1]:.3f}, {x[2]:.3f})\n")
    out.write(f"{'#':>4} {'distance_m':>10} {'delay_ms':>9} {'amplitude':>11} {'order':>5}  "
              f"{'image_m':<26} walls\n")
    for i, r in enumerate(shown):
        img = "({:7.3f}, {:7.3f}, {:7.3f})".format(*r["image_m"])
        walls = (r["obstacle"] or " ".join(f"{k}x{n}" if n > 1 else k
                                           for k, n in r["walls"].items()) or "direct")
        out.write(f"{i:4d} {r['distance_m']:10.4f} {r['delay_s'] * 1e3:9.4f} "
                  f"{r['amplitude']:11.4e} {r['order']:5d}  {img:<26} {walls}\n")
    if len(shown) < len(rows):
        out.write(f"... {len(rows) - len(shown)} more (use --limit or --json)\n")
    return 0
