"""``workbench evaluate``: synthesise captures at random positions, locate them, report errors."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..match import METRICS, LocateOptions
from ..match.evaluate import PERTURBATIONS, evaluate, make_set, summary, write_figures
from ._common import UsageError, add_scene_argument, scene_from
from ._orientation import add_axis_spread_argument, axis_spread


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "evaluate", help="error statistics of the locator on synthetic captures",
        description="Synthesise captures at random receiver positions (optionally in a world "
                    "that differs from the scene: --perturb), locate them with the scene as "
                    "the model, print the error statistics and write the paper's Fig. 8 (top "
                    "view) and Fig. 9 (error bars) as PNG.")
    add_scene_argument(p)
    p.add_argument("--positions", type=int, default=20, metavar="N")
    p.add_argument("--seed", type=int, default=0, metavar="S")
    p.add_argument("--snr-db", type=float, nargs="+", default=[24.0, 30.0], metavar="DB",
                   help="one SNR, or a range LO HI drawn uniformly (default 24 30)")
    p.add_argument("--heights", type=float, nargs=2, default=[1.0, 1.6], metavar=("LO", "HI"))
    p.add_argument("--perturb", nargs="*", default=[], metavar="KEY=VALUE",
                   help=f"world/model mismatch; keys: {', '.join(PERTURBATIONS)}")
    p.add_argument("--metric", default="wls", choices=sorted(METRICS))
    p.add_argument("--figures", default="evaluate", metavar="STEM",
                   help="PNG file stem (default ./evaluate-topview.png, ./evaluate-errors.png)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_axis_spread_argument(p)
    p.set_defaults(func=run)


def parse_perturb(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in PERTURBATIONS:
            raise UsageError(f"--perturb {item!r}: expected KEY=VALUE with KEY one of "
                             f"{', '.join(PERTURBATIONS)}")
        try:
            out[key] = float(value)
        except ValueError:
            raise UsageError(f"--perturb {item!r}: {value!r} is not a number") from None
    return out


def run(args: argparse.Namespace) -> int:
    scene = scene_from(args)
    if args.positions < 1:
        raise UsageError("--positions must be at least 1")
    if len(args.snr_db) not in (1, 2):
        raise UsageError("--snr-db takes one value or a range LO HI")
    snr = (args.snr_db[0], args.snr_db[-1])
    lo, hi = args.heights
    if not 0 < lo <= hi < scene.room.size_m[2]:
        raise UsageError(f"--heights must lie inside the room, got {lo} {hi}")
    perturb = parse_perturb(args.perturb)
    spread = axis_spread(args)
    if spread > scene.receiver_axis_spread_deg:
        # the locator is told what the captures are made with, unless the scene says more
        scene = scene.replace(receiver_axis_spread_deg=spread)

    def progress(i: int, n: int) -> None:
        print(f"\rlocated {i}/{n}", end="" if i < n else "\n", file=sys.stderr, flush=True)

    caps = make_set(scene, args.positions, seed=args.seed, snr_db=snr, heights_m=(lo, hi),
                    perturb=perturb, axis_spread_deg=spread)
    ev = evaluate(scene, caps, options=LocateOptions(metric=args.metric), progress=progress)
    s = summary(ev)
    figs = write_figures(scene, ev, Path(args.figures))
    if args.json:
        print(json.dumps({"summary": s, "figures": [str(f) for f in figs]}))
    else:
        for i, (t, r, e) in enumerate(zip(ev.truth_m, ev.results, ev.errors_m, strict=True)):
            print(f"{i + 1:3d} truth ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f})  {r.status:<10} "
                  f"error {e * 100:7.2f} cm")
        for k, v in s.items():
            print(f"{k:>18}: {v:.4f}" if isinstance(v, float) else f"{k:>18}: {v}")
        print("figures: " + ", ".join(str(f) for f in figs))
    return 0
