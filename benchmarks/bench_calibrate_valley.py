"""Does the data hold the sound speed's valley? Issue 10's self mode, the temperature.

With the positions free, a sound speed (1 + e) times higher is matched almost exactly
by every distance from the base station (1 + e) times longer (the positions and the
fitted walls scaled about it, ``calibrate.along_valley``). This measures the data's
chi^2 along that valley on captures of a foreign walk (``workbench.testing.foreign``,
issue 10's mismatched office), every capture's position and tilt refitted at each
temperature, in three cases:

* ``valley``: the sizes moved along the valley with the temperature (what self mode's
  profile does), every other room-wide parameter at ``--globals``;
* ``walls-fixed``: the temperature alone, the walls held at ``--globals``' sizes (what
  the data say when the room's size is known exactly);

``--globals truth``: the world's true room-wide parameters (the temperature aside);
``--globals stated``: the stated scene's (what a self-calibration starts from);
``--globals fitted``: the tied transducers and floor as a foreign walk's fit left them
(3201: 40285 Hz, Q 11.0, floor 0.67), the sizes true. The costs are the data's chi^2 only
(no priors), in the fit's weighting. Positions start at the truth.

Seeds: the walk positions come from ``bench_calibrate.walk`` with ``--seed`` (dev walks
2101 and 3201 were looked at; 3202 and 3203 are held out and must not be used here).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from bench_calibrate import stated_office, synth, true_world, walk  # noqa: E402

from workbench.scene import Room  # noqa: E402
from workbench.study.calibrate import (  # noqa: E402
    _fit_nuisances,
    _measured,
    _Problem,
    _pulse_width,  # noqa: E402
    along_valley,
)
from workbench.study.objective import stated_chain  # noqa: E402

HELD_OUT = {3202, 3203}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=2101)
    ap.add_argument("--n", type=int, default=24, help="captures (spread over a 200-capture walk)")
    ap.add_argument("--globals", default="truth", choices=["truth", "stated", "fitted"])
    ap.add_argument("--cases", default="valley,walls-fixed")
    ap.add_argument("--grid", default="19.5,23.5,0.5", help="lo,hi,step in degC")
    ap.add_argument("--nfev", type=int, default=10)
    ap.add_argument("--start-t", type=float, default=None,
                    help="fit the poses first at this temperature (degC; default the truth's): "
                         "a profile that stays at the truth from elsewhere is not anchored there")
    args = ap.parse_args()
    if args.seed in HELD_OUT:
        print(f"seed {args.seed} is held out: not used for diagnostics", file=sys.stderr)
        return 2
    stated = stated_office()
    world = true_world(stated)
    size = np.asarray(world.room.size_m)
    pts = walk(200, np.random.default_rng(args.seed), size)
    pick = np.unique(np.linspace(0, 199, args.n).round().astype(int))
    t = time.perf_counter()
    caps = synth("foreign", world, pts[pick], args.seed + 50, True)
    print(f"load average {os.getloadavg()[0]:.1f}; seed {args.seed}, {len(caps)} captures "
          f"({time.perf_counter() - t:.0f} s to synthesise); globals {args.globals}", flush=True)
    if args.globals == "truth":
        base = world.replace(receiver_axis=stated.receiver_axis)
    elif args.globals == "stated":
        base = stated.with_air(temperature_c=world.air.temperature_c)
    else:
        g = list(world.room.reflection)
        g[4] = 0.67
        base = world.replace(receiver_axis=stated.receiver_axis,
                             room=Room(size_m=world.room.size_m, reflection=tuple(g)),  # type: ignore[arg-type]
                             transmitter=dataclasses.replace(stated.transmitter, center_hz=40285.0, q=11.0),
                             receiver=dataclasses.replace(stated.receiver, center_hz=40285.0, q=11.0))
    truth = np.array([c.truth_m for c in caps])
    meas, predictor = _measured(base, caps, truth)
    width = _pulse_width(stated_chain(base))
    lo, hi, step = (float(v) for v in args.grid.split(","))
    grid = np.arange(lo, hi + step / 2, step)
    for case in args.cases.split(","):
        variables = [["temperature_c"]] + ([[f"room.size_m.{a}"] for a in "xyz"] if case == "valley" else [])
        prob = _Problem(base, caps, meas, truth, variables, True, predictor, None)
        prob.prior_weight = 0.0
        x = np.zeros(prob.n_global + len(caps) * prob.per)
        if args.start_t is not None:
            x[:prob.n_global] = along_valley(prob, x[:prob.n_global], args.start_t)
        x = _fit_nuisances(prob, x, max_nfev=2 * args.nfev)  # the poses at the start
        costs, moved = [], []
        t = time.process_time()
        for temp in grid:
            y = x.copy()
            y[:prob.n_global] = along_valley(prob, x[:prob.n_global], float(temp))
            y = _fit_nuisances(prob, y, max_nfev=args.nfev)
            f = prob.data(y)
            costs.append(float(f @ f) / width)
            pos, _ = prob.poses(y)
            moved.append(float(np.median(np.linalg.norm(pos - truth, axis=1))))
        c = np.array(costs)
        coef = np.polyfit(grid, c, 2)
        vertex = -coef[1] / (2 * coef[0]) if coef[0] > 0 else float("nan")
        print(f"case {case} (globals {args.globals}, base T {base.air.temperature_c} C, "
              f"{time.process_time() - t:.0f} s CPU): parabola vertex {vertex:.2f} C, "
              f"curvature {coef[0]:.1f} per C^2 (chi^2 / width)")
        for g_, c_, m_ in zip(grid, c, moved, strict=True):
            print(f"  T {g_:6.2f}  cost {c_ - c.min():8.1f}  median |position - truth| {m_ * 1000:6.1f} mm")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
