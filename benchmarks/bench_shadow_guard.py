"""Stage 8b (workbench/match/shadow.py) on its own on blocked-LoS captures: how many would it
turn into a far-off ``ok`` if stage 9 did not run first?

    NUMBA_NUM_THREADS=1 python benchmarks/bench_shadow_guard.py [--seeds 2001,2002,2101,2102]
        [--body-seeds 2201]

The captures are ``bench_blocked.py``'s (a person box between the receiver and the base
station, the LoS blocked; ``--body-seeds``: a body of another size, 0.40 x 0.25 x 1.65 m),
15 per seed. Stage 9 is made a no-op *in this process only* (``Locator._off_sphere`` is
replaced by one that returns the decision unchanged), so that stage 8b runs on every capture
stage 8 rejects. This measures stage 8b's specificity, not the locator's behaviour: in the
locator stage 9 runs first and locates most of these. Seeds 2001-2102 and 2201 are
development seeds of bench_blocked.py. Prints every capture stage 8b ran on, and a summary.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from workbench.match import Locator
from workbench.scene import load_scene
from workbench.testing import World, holder_capture

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_blocked import other_body_capture  # noqa: E402

N_PER_SEED = 15


def main() -> None:
    args = sys.argv[1:]
    seeds = ([int(s) for s in args[args.index("--seeds") + 1].split(",") if s] if "--seeds" in args
             else [2001, 2002, 2101, 2102])
    body_seeds = ([int(s) for s in args[args.index("--body-seeds") + 1].split(",") if s]
                  if "--body-seeds" in args else [2201])
    locate_mod = sys.modules[Locator.__module__]
    locate_mod.Locator._off_sphere = (  # type: ignore[method-assign]
        lambda self, meas, hyp, window, dec, axis, starts: (dec, None))
    office = load_scene("dijk2003-office")
    world = World.from_scene(office)
    loc = Locator(office)
    print(f"# stage 8b alone (stage 9 a no-op), {N_PER_SEED} per seed, load average "
          f"{os.getloadavg()[0]:.1f} at the start", flush=True)
    tot = ran = won = far = 0
    sets = [("blocked", s) for s in seeds] + [("body", s) for s in body_seeds]
    for kind, seed in sets:
        rng = np.random.default_rng(seed)
        for i in range(N_PER_SEED):
            cap = (holder_capture(world, rng, towards=True) if kind == "blocked"
                   else other_body_capture(world, rng, (0.40, 0.25, 1.65)))
            r = loc.locate(cap.samples, t0_s=cap.t0_s)
            tot += 1
            if "shadow" not in r.timings_s:
                continue
            ran += 1
            err = (float(np.linalg.norm(r.position_m - cap.position_m)) if r.position_m is not None
                   else float("nan"))
            won += r.status in ("ok", "ambiguous")
            far += r.status == "ok" and err > 0.30
            print(f"{kind} {seed} #{i:<2} {r.status:<11} err {err * 100:7.1f} cm chi2 "
                  f"{r.chi2 or np.nan:.2f} 8b {r.timings_s['shadow']:.1f}s | {r.message[:160]}",
                  flush=True)
    print(f"# {tot} blocked captures, stage 8b ran on {ran} (stage 8 rejected), overturned {won}, "
          f"of them ok beyond 30 cm: {far}")


if __name__ == "__main__":
    main()
