"""``workbench evaluate``: synthesise captures at random positions, locate them, report errors."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..match import METRICS, LocateOptions
from ..match.evaluate import PERTURBATIONS, evaluate, make_set, summary, write_figures
from ..scene import Scene
from ._common import (
    UsageError,
    add_person_argument,
    add_scene_argument,
    output_file,
    person_walk,
    scene_from,
    snr_db,
    world_scene,
)
from ._orientation import add_axis_spread_argument, axis_spread, locator_scene

#: Most positions one run may synthesise and locate (about 0.1-0.5 s each).
MAX_POSITIONS = 100_000


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "evaluate", help="error statistics of the locator on synthetic captures",
        description="Synthesise captures at random receiver positions (optionally in a world "
                    "that differs from the scene: --perturb), locate them with the scene as "
                    "the model, print the error statistics and, with --figures, write the "
                    "paper's Fig. 8 (top view) and Fig. 9 (error bars) as PNG.")
    add_scene_argument(p)
    p.add_argument("--positions", type=int, default=20, metavar="N",
                   help="number of random receiver positions, one capture each (default 20)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the positions, noise and perturbations (default 0); the same "
                        "seed gives the same set")
    p.add_argument("--snr-db", type=float, nargs="+", default=[24.0, 30.0], metavar="DB",
                   help="one SNR, or a range LO HI drawn uniformly (default 24 30)")
    p.add_argument("--heights", type=float, nargs=2, default=[1.0, 1.6], metavar=("LO", "HI"),
                   help="receiver heights drawn uniformly in [LO, HI] metres (default 1.0 1.6)")
    p.add_argument("--perturb", nargs="*", default=[], metavar="KEY=VALUE",
                   help=f"world/model mismatch; keys: {', '.join(PERTURBATIONS)}")
    p.add_argument("--metric", default="wls", choices=sorted(METRICS),
                   help="match metric of the locator (default wls, as in `workbench locate`)")
    p.add_argument("--figures", default=None, metavar="STEM",
                   help="also write the figures STEM-topview.png and STEM-errors.png "
                        "(e.g. --figures out/evaluate); none are written without it")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_axis_spread_argument(p)
    add_person_argument(p)
    p.set_defaults(func=run)


#: Accepted range of each --perturb value (a perturbation, not a new world).
PERTURB_RANGES: dict[str, tuple[float, float]] = {
    "humidity_pct": (-100.0, 100.0), "room_m": (-0.5, 0.5), "tx_center_rel": (-0.2, 0.2),
    "tilt_deg": (0.0, 90.0), **{k: (0.0, 1.0) for k in PERTURBATIONS if k.startswith("gamma_")}}


def parse_perturb(items: list[str], scene: Scene | None = None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in PERTURBATIONS:
            raise UsageError(f"--perturb {item!r}: expected KEY=VALUE with KEY one of "
                             f"{', '.join(PERTURBATIONS)}")
        try:
            v = float(value)
        except ValueError:
            raise UsageError(f"--perturb {item!r}: {value!r} is not a number") from None
        lo, hi = PERTURB_RANGES.get(key, (-math.inf, math.inf))
        if key == "temperature_c" and scene is not None:  # the world's air stays in the
            lo, hi = -50.0 - scene.air.temperature_c, 60.0 - scene.air.temperature_c  # scene range
        if not (math.isfinite(v) and lo <= v <= hi):
            raise UsageError(f"--perturb {item!r}: {key} must be a number in [{lo:g}, {hi:g}]")
        out[key] = v
    return out


def _check(args: argparse.Namespace, scene: Scene) -> tuple[tuple[float, float], list[Path]]:
    """Every option and the figure paths, before any work; returns (SNR range, PNG paths)."""
    if not 1 <= args.positions <= MAX_POSITIONS:
        raise UsageError(f"--positions must be in [1, {MAX_POSITIONS}], got {args.positions}")
    if args.seed < 0:
        raise UsageError(f"--seed must be zero or more, got {args.seed}")
    if len(args.snr_db) not in (1, 2):
        raise UsageError("--snr-db takes one value or a range LO HI")
    if any(snr_db("--snr-db", v) is None for v in args.snr_db):
        raise UsageError("--snr-db must be finite here (synthetic captures need noise)")
    lo_snr, hi_snr = float(args.snr_db[0]), float(args.snr_db[-1])
    if lo_snr > hi_snr:
        raise UsageError(f"--snr-db range needs LO <= HI, got {lo_snr:g} {hi_snr:g}")
    lo, hi = args.heights
    if not 0 < lo <= hi < scene.room.size_m[2]:
        raise UsageError(f"--heights must lie inside the room, got {lo} {hi}")
    figures: list[Path] = []
    if args.figures is not None:
        stem = Path(args.figures)
        figures = [output_file("--figures", stem.with_name(stem.name + suffix))
                   for suffix in ("-topview.png", "-errors.png")]
    return (lo_snr, hi_snr), figures


def run(args: argparse.Namespace) -> int:
    # stages: check options and output paths, synthesise, locate, print, then figures
    scene = scene_from(args)
    snr, planned = _check(args, scene)
    perturb = parse_perturb(args.perturb, scene)
    spread = axis_spread(args)
    # the locator is told what the captures are made with, unless the scene says more
    scene = locator_scene(scene, spread)

    def progress(i: int, n: int) -> None:
        print(f"\rlocated {i}/{n}", end="" if i < n else "\n", file=sys.stderr, flush=True)

    world = world_scene(scene, args.person)  # the locator is given scene, not the person
    walk = person_walk(args, world)
    caps = make_set(world, args.positions, seed=args.seed, snr_db=snr,
                    heights_m=(args.heights[0], args.heights[1]), perturb=perturb,
                    axis_spread_deg=spread,
                    world_at=None if walk is None else (lambda i: walk.world(world, i)))
    ev = evaluate(scene, caps, options=LocateOptions(metric=args.metric), progress=progress)
    s = summary(ev)
    if not args.json:  # the results first: a failure to write a figure cannot lose them
        for i, (t, r, e) in enumerate(zip(ev.truth_m, ev.results, ev.errors_m, strict=True)):
            print(f"{i + 1:3d} truth ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f})  {r.status:<10} "
                  f"error {e * 100:7.2f} cm")
        for k, v in s.items():
            print(f"{k:>18}: {v:.4f}" if isinstance(v, float) else f"{k:>18}: {v}")
        sys.stdout.flush()
    figs: list[Path] = []
    failure: str | None = None
    if planned:
        try:
            figs = write_figures(scene, ev, Path(args.figures))
        except (OSError, RuntimeError, ValueError) as exc:
            failure = f"cannot write the figures {args.figures}-*.png: " \
                      f"{getattr(exc, 'strerror', None) or exc}"
    if args.json:
        print(json.dumps({"summary": s, "figures": [str(f) for f in figs]}))
    elif figs:
        print("figures: " + ", ".join(str(f) for f in figs))
    if failure is not None:
        raise UsageError(f"{failure} (the results above are complete)")
    return 0
