"""Issue 13's targets on captures from the foreign simulator (not ours): furniture in the
scene, and an unknown person with a clear LoS.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_obstacles_foreign.py [--n 20] [--seeds 2101,2102]
        [--detail]

Captures from :mod:`workbench.testing.foreign` (pyroomacoustics image sources, its own
broadband acoustics, its own occlusion and obstacle reflections), SNR 24-30 dB, unknown
gain, positions uniform in the room 0.2 m from the walls at heights 1.0-1.6 m, clear of
furniture (:func:`workbench.testing.random_positions`).

* **furnished**: the world of the shipped ``dijk2003-office-furnished`` (table and shelf
  boxes, the cabinet STL mesh), located with that scene: the furniture is known.
  Target: >= 95 % ``ok``, median <= 1.5 cm, p90 <= 4 cm, no ``ok`` beyond 30 cm.
* **person**: the empty office with a person box (0.45 x 0.30 x 1.80 m,
  :func:`workbench.testing.person`, facing x or y at random) standing at a random place
  at least 0.5 m from the receiver, not in the scene; only captures whose LoS is clear
  (redrawn otherwise). Target: >= 90 % ``ok``, p90 <= 5 cm, no ``ok`` beyond 30 cm.

Seeds: furnished ``seed``, person ``seed + 50``. The median and p90 are over the ``ok``
answers (issue 13's reading); ``all_p90`` is over every answer with a position. ``8b``:
on how many captures stage 8b (an unknown body's shadow, :mod:`workbench.match.shadow`)
ran, and on how many of those the answer is ``ok`` or ``ambiguous`` (it overturned stage
8's ``los_blocked``). ``--detail``: one line per capture (status, error, chi^2, whether
stage 8b ran, the message) before each set's row.

Seeds looked at (development): furnished 2101, 2111; person 2151, 2161 (2161's three
``los_blocked`` were the cases of stage 8b). Held out, run once at the end of stage 8b's
session: 2121, 2122 (person 2171, 2172); both development since (rerun after the shadow
fix). Held out, run once at 94d8df3: 2131, 2132, 2183 (person 2181, 2182, 2233); at 6a80fc1 and
b019eba (round 2, sixth session, ehclear): 2191 (person 2241).
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter

import numpy as np

from workbench.match import Locator
from workbench.scene import load_scene
from workbench.testing import ForeignCapture, World, person, random_positions


def furnished_captures(world: World, n: int, seed: int) -> list[ForeignCapture]:
    rng = np.random.default_rng(seed)
    return [world.capture(random_positions(world, 1, rng)[0], snr_db=float(rng.uniform(24, 30)),
                          seed=rng) for _ in range(n)]


def person_captures(world: World, n: int, seed: int) -> list[ForeignCapture]:
    rng = np.random.default_rng(seed)
    size = np.asarray(world.room_m)
    base = np.asarray(world.base_position_m)
    out: list[ForeignCapture] = []
    while len(out) < n:
        p = random_positions(world, 1, rng)[0]
        xy = rng.uniform([0.3, 0.3], size[:2] - 0.3)
        body = person(float(xy[0]), float(xy[1]), facing=str(rng.choice(["x", "y"])))
        if np.linalg.norm(xy - p[:2]) < 0.5 or body.contains(base):
            continue
        cap = world.capture(p, snr_db=float(rng.uniform(24, 30)), seed=rng,
                            extra_obstacles=(body,))
        if not cap.los_blocked:
            out.append(cap)
    return out


def evaluate(loc: Locator, caps: list[ForeignCapture], *, detail: bool = False
             ) -> list[tuple[str, float, float, bool]]:
    out = []
    lines = []
    for i, cap in enumerate(caps):
        t = time.perf_counter()
        r = loc.locate(cap.samples, t0_s=cap.t0_s)
        dt = time.perf_counter() - t
        e = (float(np.linalg.norm(r.position_m - cap.position_m)) if r.position_m is not None
             else float("nan"))
        out.append((r.status, e, dt, "shadow" in r.timings_s))
        if detail:
            lines.append(f"    #{i:<2} {r.status:<11} err {e * 100:7.2f} cm  chi2 "
                         f"{r.chi2 if r.chi2 is not None else float('nan'):7.3f}  8b "
                         f"{'ran' if 'shadow' in r.timings_s else '-  '} | {r.message}")
        print(f"\r  {i + 1}/{len(caps)}", end="", file=sys.stderr, flush=True)
    print("\r", end="", file=sys.stderr)
    if lines:
        print("\n".join(lines), flush=True)
    return out


def row(name: str, seed: int, res: list[tuple[str, float, float, bool]], *, ok_min: float,
        med_max: float | None, p90_max: float) -> str:
    st = Counter(s for s, _, _, _ in res)
    err = np.array([e for _, e, _, _ in res])
    ok = np.array([s == "ok" for s, _, _, _ in res])
    ran = [s for s, _, _, r in res if r]
    won = sum(s in ("ok", "ambiguous") for s in ran)
    eo = err[ok]
    frac = ok.mean()
    med = float(np.median(eo)) * 100 if eo.size else np.nan
    p90 = float(np.percentile(eo, 90)) * 100 if eo.size else np.nan
    have = np.isfinite(err)
    p90_all = float(np.percentile(err[have], 90)) * 100 if have.any() else np.nan
    over = int(np.sum(eo > 0.30))
    met = frac >= ok_min and p90 <= p90_max and over == 0 and (med_max is None or med <= med_max)
    counts = " ".join(f"{k}={v}" for k, v in sorted(st.items()))
    ms = np.median([t for _, _, t, _ in res]) * 1000
    return (f"{name:<10} {seed:>5} {len(res):>3}  {counts:<36} {frac:5.2f} {med:7.2f} {p90:7.2f} "
            f"{p90_all:8.2f} {over:>7} {ms:7.0f}  {'met' if met else 'NOT met':<7}  "
            f"{len(ran)}/{won}")


def main() -> None:
    args = sys.argv[1:]
    n = int(args[args.index("--n") + 1]) if "--n" in args else 20
    seeds = ([int(s) for s in args[args.index("--seeds") + 1].split(",")] if "--seeds" in args
             else [2101])
    detail = "--detail" in args
    office = load_scene("dijk2003-office")
    furnished = load_scene("dijk2003-office-furnished")
    w_furn, w_empty = World.from_scene(furnished), World.from_scene(office)
    loc_furn, loc_empty = Locator(furnished), Locator(office)
    print(f"# issue 13 targets on foreign captures, {n} per set, {os.cpu_count()} cores, load "
          f"average {os.getloadavg()[0]:.1f} at the start")
    print(f"{'set':<10} {'seed':>5} {'n':>3}  {'statuses':<36} {'ok':>5} {'med_ok':>7} "
          f"{'p90_ok':>7} {'all_p90':>8} {'ok>30cm':>7} {'ms':>7}  target   8b ran/won", flush=True)
    for seed in seeds:
        res = evaluate(loc_furn, furnished_captures(w_furn, n, seed), detail=detail)
        print(row("furnished", seed, res, ok_min=0.95, med_max=1.5, p90_max=4.0), flush=True)
        res = evaluate(loc_empty, person_captures(w_empty, n, seed + 50), detail=detail)
        print(row("person", seed + 50, res, ok_min=0.90, med_max=None, p90_max=5.0), flush=True)


if __name__ == "__main__":
    main()
