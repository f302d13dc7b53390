"""``workbench sensitivity``: how the located error grows with errors in the scene's parameters."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..errors import ParameterError
from ..match import LocateOptions
from ..study.params import PARAMETERS, parse_vary
from ..study.sensitivity import SweepSpec, format_table, local_client, sensitivity, write_figure
from ._common import UsageError, add_scene_argument, scene_from


def _keys_help() -> str:
    return "; ".join(f"{k} [{u}]" for k, (u, _) in PARAMETERS.items())


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sensitivity", help="located error against errors in the scene's parameters (dask)",
        description="For each --vary PARAM and error size, synthesise N captures in a world where "
                    "that parameter is off by that much while the locator is told the scene, "
                    "locate them and report the median and p90 error, the ok fraction and the "
                    "ok answers beyond 30 cm (a baseline row without error is added). Runs on "
                    "dask.distributed: a LocalCluster on this machine (one process per core) or "
                    "--scheduler ADDRESS. Writes DIR/sensitivity.json and DIR/sensitivity.png.",
        epilog="PARAM keys and the unit of their error: " + _keys_help() + ". Reflection errors "
               "are added and clipped to [0, 1]; room-size errors move the walls at Lx, Ly and the "
               "ceiling; base_station.position_m is a displacement of that length in a random "
               "direction per capture (.x/.y/.z: along one axis); base_station.axis and "
               "receiver.axis are tilts in a random direction per capture.")
    add_scene_argument(p)
    p.add_argument("--vary", action="append", required=True, metavar="PARAM=E1,E2,...",
                   help="a parameter key and its error sizes (repeatable)")
    p.add_argument("--positions", type=int, default=20, metavar="N",
                   help="captures per parameter and error (default 20)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the positions, SNRs, gains and noise (the same for every row)")
    p.add_argument("--snr-db", type=float, nargs="+", default=[24.0, 30.0], metavar="DB",
                   help="one SNR, or a range LO HI drawn uniformly (default 24 30)")
    p.add_argument("--heights", type=float, nargs=2, default=[1.0, 1.6], metavar=("LO", "HI"),
                   help="receiver heights drawn uniformly in [LO, HI] m (default 1.0 1.6)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--chunk", type=int, default=4, metavar="K", help="captures per task")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="folder for sensitivity.json and sensitivity.png (made if missing)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scene = scene_from(args)
    if len(args.snr_db) not in (1, 2):
        raise UsageError("--snr-db takes one value or a range LO HI")
    if args.chunk < 1:
        raise UsageError("--chunk must be at least 1")
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be at least 1")
    try:
        vary = [parse_vary(v) for v in args.vary]
        spec = SweepSpec(positions=args.positions, seed=args.seed,
                         snr_db=(args.snr_db[0], args.snr_db[-1]),
                         heights_m=(args.heights[0], args.heights[1])).validated(scene)
    except ParameterError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create {str(out)!r}: {exc.strerror or exc}") from None

    from tqdm import tqdm

    if args.scheduler:
        from distributed import Client

        try:
            client = Client(args.scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise UsageError(f"cannot reach the scheduler {args.scheduler!r}: {exc}") from None
    else:
        client = local_client(args.workers)
    total = args.positions * (1 + sum(len(e) for _, e in vary))
    bar = tqdm(total=total, unit="capture", desc="sensitivity", file=sys.stderr)

    def progress(done: int, _total: int) -> None:
        bar.update(done - bar.n)

    try:
        rows = sensitivity(scene, vary, spec, client=client, options=LocateOptions(),
                           chunk=args.chunk, progress=progress)
    finally:
        bar.close()
        cluster = getattr(client, "cluster", None)
        client.close()
        if cluster is not None and not args.scheduler:
            cluster.close()
    meta = {"scene": scene.name, "positions": spec.positions, "seed": spec.seed,
            "snr_db": list(spec.snr_db), "heights_m": list(spec.heights_m)}
    (out / "sensitivity.json").write_text(json.dumps({"sweep": meta, "rows": rows}, indent=1) + "\n")
    fig = write_figure(rows, out / "sensitivity.png",
                       title=f"{scene.name}: {spec.positions} captures per point, seed {spec.seed}")
    if args.json:
        print(json.dumps(rows))
    else:
        print(format_table(rows))
        print(f"wrote {out / 'sensitivity.json'}, {fig}")
    return 0
