"""The locator's cost and accuracy against the grid step (issue 14, item 13).

    python benchmarks/bench_locate_grid.py [--n 4] [--repeat 2]

``--grid-m 0.5`` (154 candidates) used to be 10x slower than the default grid
(13,088 candidates): the first scans about each mode covered +-0.75 grid steps
every 3 mm, so their cost grew with the square of the grid step (63,000 points
per mode at 0.5 m, against 625 on the paper's grid). Now a mode of a grid
coarser than ``RefineSchedule.scan_grid_step_rad`` (the paper's 0.017 rad) is
first re-gridded at that step within its cell. ``scan_grid_step_rad=inf``
switches that off and gives the old behaviour, so both are timed here in the
same process, taking turns on the same captures (the paper's position and
``n`` positions of ``make_set`` seed 11, exact model). Printed per grid: the
candidates, the median time, the poses scored in ``workbench.match.refine``
(the scans and the chi^2 fits; not the polish: a count that does not depend on
the machine's load) and the median and largest
error.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import workbench.match.refine as refine_module
from workbench.match import LocateOptions, Locator
from workbench.match.evaluate import make_set
from workbench.match.schedule import RefineSchedule
from workbench.physics.synth import synthesise_capture
from workbench.scene import load_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    scene = load_scene("dijk2003-office")
    rx = np.array([2.6, 1.7, 1.27])
    caps = [(rx, synthesise_capture(scene, rx, snr_db=27.0, rng=1))]
    caps += [(c.truth_m, c.samples) for c in make_set(scene, args.n, seed=11)]
    old = RefineSchedule(scan_grid_step_rad=np.inf)
    grids = [("0.017 rad", {}), ("0.1 m", {"grid_step_m": 0.1}),
             ("0.25 m", {"grid_step_m": 0.25}), ("0.5 m", {"grid_step_m": 0.5})]
    variants = [(f"{g:<9} {'old' if o else 'new'}", Locator(scene, LocateOptions(
        **kw, **({"schedule": old} if o else {})))) for g, kw in grids for o in (True, False)]
    counted = {"n": 0}
    real = refine_module.scores

    def counting(model, x, *a, **k):  # counts the poses the scans score
        counted["n"] += len(x)
        return real(model, x, *a, **k)

    refine_module.scores = counting  # type: ignore[assignment]
    for _, loc in variants:
        loc.locate(caps[0][1])  # compile, warm
    times: dict[str, list[float]] = {name: [] for name, _ in variants}
    scored: dict[str, list[int]] = {name: [] for name, _ in variants}
    errors: dict[str, list[float]] = {name: [] for name, _ in variants}
    ncand: dict[str, int] = {}
    for k in range(args.repeat):
        for i, (truth, y) in enumerate(caps):
            order = variants if (k + i) % 2 == 0 else variants[::-1]
            for name, loc in order:
                counted["n"] = 0
                t = time.perf_counter()
                r = loc.locate(y)
                times[name].append(time.perf_counter() - t)
                if k == 0:
                    scored[name].append(counted["n"])
                    errors[name].append(float(np.linalg.norm(r.position_m - truth))
                                        if r.position_m is not None else np.nan)
                    if i == 0:
                        ncand[name] = r.n_candidates
    print(f"# locator against the grid step ({os.cpu_count()} cores, {len(caps)} captures x "
          f"{args.repeat}, turns alternating; old = scans sized by the grid step)")
    print(f"{'grid':<13} {'cand.':>6} {'median_ms':>9} {'scan_poses':>10} "
          f"{'median_cm':>9} {'max_cm':>7}")
    for name, _ in variants:
        e = np.array(errors[name]) * 100
        print(f"{name:<13} {ncand[name]:>6} {np.median(times[name]) * 1e3:9.1f} "
              f"{int(np.median(scored[name])):>10} {np.nanmedian(e):9.2f} {np.nanmax(e):7.2f}",
              flush=True)


if __name__ == "__main__":
    sys.exit(main())
