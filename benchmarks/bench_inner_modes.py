"""Stage 6d, the inner modes (``RefineSchedule.inner_modes``): the same captures located with
and without them, stage 9 off (its input is stage 8's answer, so an unchanged answer there is
an unchanged answer after it), interleaved per capture.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_inner_modes.py e-h:1707:20,clear:2501:15,...

Each item is ``set:seed:n``: a set of ``bench_foreign.py`` by its short name (``a``, ``e``,
``e-h``, ...; the seed as given, not the set's default), ``blocked`` / ``clear`` of
``bench_blocked.py`` (:func:`workbench.testing.holder_capture`), or ``furnished`` /
``person`` of ``bench_obstacles_foreign.py``. Prints every capture whose answer changed, and
per set and variant the statuses, median and p90 of the ``ok`` errors, ``ok`` answers beyond
30 cm and the median and mean locate time (ms).
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter

import numpy as np

from workbench.match import LocateOptions, Locator
from workbench.match.schedule import RefineSchedule
from workbench.scene import Scene, load_scene
from workbench.testing import ForeignCapture, World, holder_capture


def captures(kind: str, seed: int, n: int, scene: Scene) -> list[tuple[ForeignCapture, Scene]]:
    if kind in ("blocked", "clear"):
        rng = np.random.default_rng(seed)
        world = World.from_scene(scene)
        return [(holder_capture(world, rng, towards=kind == "blocked"), scene) for _ in range(n)]
    if kind in ("furnished", "person"):
        import bench_obstacles_foreign as bo
        if kind == "person":
            return [(c, scene) for c in bo.person_captures(World.from_scene(scene), n, seed)]
        fs = load_scene("dijk2003-office-furnished")
        return [(c, fs) for c in bo.furnished_captures(World.from_scene(fs), n, seed)]
    import bench_foreign as bf
    sets = bf.sets(scene)
    name = next(k for k in sets if k.split()[0] == kind)
    _, make, other = sets[name]
    rng = np.random.default_rng(seed)
    return [(make(i, rng)[1], other or scene) for i in range(n)]


def main() -> None:
    scene = load_scene("dijk2003-office")
    locs: dict[tuple[int, int], Locator] = {}

    def locator(sc: Scene, inner: int) -> Locator:
        key = (id(sc), inner)
        if key not in locs:
            locs[key] = Locator(sc, LocateOptions(off_sphere=False,
                                                  schedule=RefineSchedule(inner_modes=inner)))
        return locs[key]

    print(f"# inner modes 0 against the default ({RefineSchedule().inner_modes}), stage 9 off, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start", flush=True)
    for item in sys.argv[1].split(","):
        kind, seed, n = item.split(":")
        caps = captures(kind, int(seed), int(n), scene)
        rows: dict[int, list[tuple[str, float]]] = {0: [], 2: []}
        times: dict[int, list[float]] = {0: [], 2: []}
        for i, (cap, sc) in enumerate(caps):
            for inner in (0, RefineSchedule().inner_modes):
                t = time.perf_counter()
                r = locator(sc, inner).locate(cap.samples, t0_s=cap.t0_s)
                times[min(inner, 2)].append(time.perf_counter() - t)
                e = (float(np.linalg.norm(r.position_m - cap.position_m))
                     if r.position_m is not None else float("nan"))
                rows[min(inner, 2)].append((r.status, e))
            (s0, e0), (s1, e1) = rows[0][-1], rows[2][-1]
            if s0 != s1 or not (abs(e0 - e1) < 1e-6 or (np.isnan(e0) and np.isnan(e1))):
                print(f"  {kind} {seed} #{i}: {s0} {e0 * 100:.1f} cm -> {s1} {e1 * 100:.1f} cm "
                      f"(LoS blocked: {cap.los_blocked})", flush=True)
        for inner in (0, 2):
            st = [s for s, _ in rows[inner]]
            err = np.array([e for _, e in rows[inner]])
            ok = np.array([s == "ok" for s in st])
            med = np.median(err[ok]) * 100 if ok.any() else np.nan
            p90 = np.percentile(err[ok], 90) * 100 if ok.any() else np.nan
            print(f"{kind:<10} {seed} inner={inner} {dict(Counter(st))} ok median {med:.2f} "
                  f"p90 {p90:.2f} cm, ok>30cm {int(np.sum(ok & (err > 0.30)))}, ms median "
                  f"{np.median(times[inner]) * 1000:.0f} mean {np.mean(times[inner]) * 1000:.0f}",
                  flush=True)


if __name__ == "__main__":
    main()
