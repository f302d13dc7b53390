"""A blocked line of sight (issue 13, deliverable 3): the locator on foreign captures
where a person the scene does not know of stands between the receiver and the base
station, and on a clear-LoS control set.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_blocked.py [--n 20] [--seeds 2001,2002] [--detail]

Captures from :mod:`workbench.testing.foreign` in the exact world of the shipped scene
``dijk2003-office``, SNR 24-30 dB, positions uniform in the room (0.2 m from the walls,
heights 1.0-1.6 m).

* **blocked**: a person box (0.45 x 0.30 x 1.80 m, :func:`workbench.testing.person`)
  centred ``0.35-0.6 m`` from the receiver on the horizontal line towards the base
  station, facing it; positions are redrawn until the foreign simulator reports the LoS
  blocked (``ForeignCapture.los_blocked``).
* **clear**: the same person placed 0.35-0.6 m from the receiver on the horizontal line
  *away* from the base station (behind the holder); the LoS stays clear (redrawn otherwise).

Seeds: blocked set ``seed``, clear set ``seed + 500``. Development looked at seeds 2001
and 2002 (blocked 2001, 2002; clear 2501, 2502); seed 2003 (2003 / 2503) was kept
unseen until the end and run once.

Columns: counts per status; median and p90 error (cm) of the reported positions; the
largest error among ``ok``; ``ok`` answers more than 30 cm off; ``los_blocked`` answers
with a position (located off the LoS sphere from the reflections,
:mod:`workbench.match.offsphere`) within and beyond 30 cm; median locate time; median
and largest time of the off-sphere stage where it ran (ms).
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter

import numpy as np

from workbench.match import Locator
from workbench.scene import load_scene
from workbench.testing import World, holder_capture

Res = list[tuple[str, float, float, float]]


def run(loc: Locator, world: World, seed: int, n: int, *, towards: bool, detail: bool) -> Res:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        cap = holder_capture(world, rng, towards=towards)
        t = time.perf_counter()
        r = loc.locate(cap.samples, t0_s=cap.t0_s)
        dt = time.perf_counter() - t
        err = (float(np.linalg.norm(r.position_m - cap.position_m)) if r.position_m is not None
               else float("nan"))
        out.append((r.status, err, dt, r.timings_s.get("off_sphere", np.nan)))
        if detail:
            k_eff = r.context.s.size / loc.pulses.pulse_width if r.context is not None else np.nan
            print(f"    #{i:<2} {r.status:<10} err {err * 100:7.1f} cm  chi2 {r.chi2 or np.nan:7.3f} "
                  f"k_eff {k_eff:6.1f} me {r.model_error}  d {r.d_los_m}  true d "
                  f"{np.linalg.norm(cap.position_m - np.asarray(world.base_position_m)):.3f} "
                  f"| {r.message}", flush=True)
        print(f"\r  {i + 1}/{n}", end="", file=sys.stderr, flush=True)
    print("\r", end="", file=sys.stderr)
    return out


def row(name: str, seed: int, res: Res) -> str:
    st = Counter(s for s, _, _, _ in res)
    err = np.array([e for _, e, _, _ in res])
    have = np.isfinite(err)
    ok = np.array([s == "ok" for s, _, _, _ in res])
    located = np.array([s == "los_blocked" for s, _, _, _ in res]) & have
    med = np.median(err[have]) * 100 if have.any() else np.nan
    p90 = np.percentile(err[have], 90) * 100 if have.any() else np.nan
    mx = np.max(err[ok]) * 100 if ok.any() else np.nan
    over = int(np.sum(ok & (err > 0.30)))
    ms = np.median([t for _, _, t, _ in res]) * 1000
    off = np.array([o for _, _, _, o in res]) * 1000
    ran = np.isfinite(off)
    off_med = np.median(off[ran]) if ran.any() else np.nan
    off_max = np.max(off[ran]) if ran.any() else np.nan
    counts = " ".join(f"{k}={v}" for k, v in sorted(st.items()))
    return (f"{name:<8} {seed:>5} {len(res):>3}  {counts:<44} {med:9.1f} {p90:8.1f} {mx:9.1f} "
            f"{over:>7} {int(np.sum(located & (err <= 0.30))):>7} "
            f"{int(np.sum(located & (err > 0.30))):>7} {ms:7.0f} {off_med:7.0f} {off_max:7.0f}")


def main() -> None:
    args = sys.argv[1:]
    n = int(args[args.index("--n") + 1]) if "--n" in args else 20
    seeds = ([int(s) for s in args[args.index("--seeds") + 1].split(",")] if "--seeds" in args
             else [2001, 2002, 2003])
    detail = "--detail" in args
    scene = load_scene("dijk2003-office")
    world = World.from_scene(scene)
    loc = Locator(scene)
    print(f"# blocked LoS: locator on foreign captures, {n} per set, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print(f"{'set':<8} {'seed':>5} {'n':>3}  {'statuses':<44} {'median_cm':>9} {'p90_cm':>8} "
          f"{'max_ok_cm':>9} {'ok>30cm':>7} {'loc<=30':>7} {'loc>30':>7} {'ms':>7} "
          f"{'off_ms':>7} {'off_max':>7}", flush=True)
    for seed in seeds:
        for name, towards, s in (("blocked", True, seed), ("clear", False, seed + 500)):
            res = run(loc, world, s, n, towards=towards, detail=detail)
            print(row(name, s, res), flush=True)


if __name__ == "__main__":
    main()
