"""A blocked line of sight (issue 13, deliverable 3): the locator on foreign captures
where a person the scene does not know of stands between the receiver and the base
station, and on a clear-LoS control set.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_blocked.py [--n 20] [--seeds 2001,2002] [--detail]
        [--other-body 0.40,0.25,1.65 --other-seed 2201] [--timing 8 [--timing-seed 2601]] [--screen]

``--screen``: every set located again with stage 9 behind its screen
(``OffSphereSchedule(screen=True)``), rows ``blocked-s`` / ``clear-s`` / ``body-b-s``.

Captures from :mod:`workbench.testing.foreign` in the exact world of the shipped scene
``dijk2003-office``, SNR 24-30 dB, positions uniform in the room (0.2 m from the walls,
heights 1.0-1.6 m).

* **blocked**: a person box (0.45 x 0.30 x 1.80 m, :func:`workbench.testing.person`)
  centred ``0.35-0.6 m`` from the receiver on the horizontal line towards the base
  station, facing it; positions are redrawn until the foreign simulator reports the LoS
  blocked (``ForeignCapture.los_blocked``).
* **clear**: the same person placed 0.35-0.6 m from the receiver on the horizontal line
  *away* from the base station (behind the holder); the LoS stays clear (redrawn otherwise).

* **body-b** (``--other-body W,D,H``): as blocked, with a body box of another size than
  the issue's person (the off-sphere search assumes 0.45 x 0.30 x 1.80 m), 0.3-0.6 m away.

Seeds: blocked set ``seed``, clear set ``seed + 500``. Development looked at seeds
2001-2003 / 2501-2503 (the goodness-of-fit test and the off-sphere search); the figures
in ``benchmarks/results/blocked.txt`` are on seeds 2101-2103 / 2601-2603, not looked at
before that run (one earlier run of the same seeds, with the off-sphere search
triggered only above chi^2 1, showed two ``ok`` answers 87 and 141 cm off, which led to
running it on every capture), and body-b seed 2201. The screen and the side test
(this session) were developed on all of those (now development seeds); held out and run
once: 2301-2303 / 2801-2803 and body-b 2401 (at fca6e70), 2304-2306 / 2804-2806 and body-b
2402 (2304, 2305, 2402 at bb43e06, 2306 at a8e22f7), 2307 / 2807 (at f097bb3), 2921 / 3421
and body-b 2421 (at b8f76e9; development since: rerun before and after the shadow fix),
2941, 2942 / 3441, 3442 and body-b 2441 (at 94d8df3); timing seeds 2901-2903.

Columns: counts per status; median and p90 error (cm) of the reported positions; the
largest error among ``ok``; ``ok`` answers more than 30 cm off; ``los_blocked`` answers
with a position (located off the LoS sphere from the reflections,
:mod:`workbench.match.offsphere`) within and beyond 30 cm; median locate time; median
and largest time of the off-sphere stage where it ran (ms); how many captures the screen
sent to it (``s9ran``; :func:`workbench.match.offsphere.screen`).

``--timing K [--timing-seed S]``: K clear captures of seed S (default 2601) located four
ways, interleaved: stage 9 behind its screen (the default), the same without the side
test's grid on the LoS sphere (``side_grid=False``), stage 9 on every capture without the
screen and without the side test (the revision before the screen, but with H1's finer step
on spheres beyond 4.8 m), and without stage 9; median and mean times and their ratios in
the same run.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections import Counter

import numpy as np

from workbench.match import Locator
from workbench.scene import load_scene
from workbench.testing import ForeignCapture, World, holder_capture, random_positions
from workbench.testing.foreign import BoxObstacle

Res = list[tuple[str, float, float, float]]


def other_body_capture(world: World, rng: np.random.Generator,
                       size_m: tuple[float, float, float]) -> ForeignCapture:
    """As :func:`holder_capture` (towards the base station, LoS blocked), with a body box
    of another size (across, along, height) than the issue's person, 0.3-0.6 m away."""
    base = np.asarray(world.base_position_m)
    size = np.asarray(world.room_m)
    w, d, h = size_m
    while True:
        p = random_positions(world, 1, rng)[0]
        hv = base[:2] - p[:2]
        if np.linalg.norm(hv) < 0.8:
            continue
        u = hv / np.linalg.norm(hv)
        c = p[:2] + float(rng.uniform(0.3, 0.6)) * u
        ww, dd = (w, d) if abs(u[1]) >= abs(u[0]) else (d, w)
        body = BoxObstacle((c[0] - ww / 2, c[1] - dd / 2, 0.0), (c[0] + ww / 2, c[1] + dd / 2, h),
                           reflection=0.3, name="holder")
        if not (np.all(c > 0.25) and np.all(c < size[:2] - 0.25)) or body.contains(base) \
                or body.contains(p):
            continue
        cap = world.capture(p, snr_db=float(rng.uniform(24, 30)), seed=rng,
                            extra_obstacles=(body,))
        if cap.los_blocked:
            return cap


def run(loc: Locator, world: World, seed: int, n: int, *, towards: bool, detail: bool,
        body_m: tuple[float, float, float] | None = None) -> Res:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        cap = (holder_capture(world, rng, towards=towards) if body_m is None
               else other_body_capture(world, rng, body_m))
        t = time.perf_counter()
        r = loc.locate(cap.samples, t0_s=cap.t0_s)
        dt = time.perf_counter() - t
        err = (float(np.linalg.norm(r.position_m - cap.position_m)) if r.position_m is not None
               else float("nan"))
        out.append((r.status, err, dt, r.timings_s.get("off_sphere", np.nan)))  # nan: screened out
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
    off_med = np.median(off[ran]) if ran.any() else np.nan  # where stage 9 ran
    off_max = np.max(off[ran]) if ran.any() else np.nan
    counts = " ".join(f"{k}={v}" for k, v in sorted(st.items()))
    return (f"{name:<8} {seed:>5} {len(res):>3}  {counts:<44} {med:9.1f} {p90:8.1f} {mx:9.1f} "
            f"{over:>7} {int(np.sum(located & (err <= 0.30))):>7} "
            f"{int(np.sum(located & (err > 0.30))):>7} {ms:7.0f} {off_med:7.0f} {off_max:7.0f} "
            f"{int(ran.sum()):>5}")


def main() -> None:
    args = sys.argv[1:]
    n = int(args[args.index("--n") + 1]) if "--n" in args else 20
    seeds = ([int(s) for s in args[args.index("--seeds") + 1].split(",") if s] if "--seeds" in args
             else [2001, 2002, 2003])
    detail = "--detail" in args
    scene = load_scene("dijk2003-office")
    world = World.from_scene(scene)
    loc = Locator(scene)
    print(f"# blocked LoS: locator on foreign captures, {n} per set, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print(f"{'set':<8} {'seed':>5} {'n':>3}  {'statuses':<44} {'median_cm':>9} {'p90_cm':>8} "
          f"{'max_ok_cm':>9} {'ok>30cm':>7} {'loc<=30':>7} {'loc>30':>7} {'ms':>7} "
          f"{'off_ms':>7} {'off_max':>7} {'s9ran':>5}", flush=True)
    screened = loc.with_options(off_sphere_schedule=dataclasses.replace(
        loc.options.off_sphere_schedule, screen=True))
    for seed in seeds:
        for name, towards, s in (("blocked", True, seed), ("clear", False, seed + 500)):
            res = run(loc, world, s, n, towards=towards, detail=detail)
            print(row(name, s, res), flush=True)
            if "--screen" in args:
                res = run(screened, world, s, n, towards=towards, detail=detail)
                print(row(name + "-s", s, res), flush=True)
    if "--timing" in args:  # stage 9's cost: the same captures located three ways
        k = int(args[args.index("--timing") + 1])
        ts = int(args[args.index("--timing-seed") + 1]) if "--timing-seed" in args else 2601
        rng = np.random.default_rng(ts)
        caps = [holder_capture(world, rng, towards=False) for _ in range(k)]
        sch = loc.options.off_sphere_schedule
        every = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, screen=False,
                                                                         side=False))
        screened = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, screen=True))
        nogrid = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, screen=True,
                                                                          side_grid=False))
        unscreened = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, screen=False))
        ways = (("screened", screened), ("nogrid", nogrid), ("unscreened", unscreened),
                ("every", every),
                ("off", loc.with_options(off_sphere=False)))
        t_of: dict[str, list[float]] = {w: [] for w, _ in ways}
        ran = 0
        for cap in caps:  # interleaved, so that all see the same machine load
            for w, lo in ways:
                t = time.perf_counter()
                r = lo.locate(cap.samples, t0_s=cap.t0_s)
                t_of[w].append(time.perf_counter() - t)
                ran += w == "screened" and "off_sphere" in r.timings_s
        med = {w: float(np.median(v)) for w, v in t_of.items()}
        mean = {w: float(np.mean(v)) for w, v in t_of.items()}
        print(f"# timing, {k} clear captures of seed {ts}, interleaved (stage 9 ran on {ran} of "
              f"them behind the screen): median / mean locate {med['screened'] * 1000:.0f} / "
              f"{mean['screened'] * 1000:.0f} ms with stage 9 screened, "
              f"{med['nogrid'] * 1000:.0f} / {mean['nogrid'] * 1000:.0f} ms screened without "
              f"the side test's sphere grid, {med['unscreened'] * 1000:.0f} / "
              f"{mean['unscreened'] * 1000:.0f} ms unscreened (the default), "
              f"{med['every'] * 1000:.0f} / "
              f"{mean['every'] * 1000:.0f} ms on every capture (no screen, no side test: the "
              f"previous revision's stage 9), {med['off'] * 1000:.0f} / "
              f"{mean['off'] * 1000:.0f} ms without", flush=True)
        print("# ratios to without, median / mean: " + ", ".join(
            f"{w} {med[w] / med['off']:.2f} / {mean[w] / mean['off']:.2f}"
            for w in ("screened", "nogrid", "unscreened", "every")), flush=True)
    if "--other-body" in args:  # the body of another size than the locator's H1 assumes
        w, d, h = (float(v) for v in args[args.index("--other-body") + 1].split(","))
        s = int(args[args.index("--other-seed") + 1]) if "--other-seed" in args else 2201
        res = run(loc, world, s, n, towards=True, detail=detail, body_m=(w, d, h))
        print(row("body-b", s, res) + f"   (body {w} x {d} x {h} m)", flush=True)
        if "--screen" in args:
            res = run(screened, world, s, n, towards=True, detail=detail, body_m=(w, d, h))
            print(row("body-b-s", s, res) + f"   (body {w} x {d} x {h} m)", flush=True)


if __name__ == "__main__":
    main()
