"""The current locator on captures from the foreign simulator (workbench.testing), per issue scenario.

    python benchmarks/bench_foreign.py [--quick] [--n 20] [--only NAME,NAME] [--reseed K] [--screen]
                                       [--no-doubt] [--side-moves] [--no-table] [--detail]
                                       [--side-freedom] [--h1-turns]

``--reseed K`` adds K to every set's seed: new captures of the same sets (held-out runs;
reseeds 1300-1600 were run once in round 2's sixth session, benchmarks/results/foreign.txt).
``--screen``: every set located again with the screen before stage 9 the other way from the
default (``OffSphereSchedule.screen``, on by default since round 2's fifth session: so a row
``screen off``), with how many captures went to stage 9 in that row.
``--no-doubt``: every set located again without the last check of an ``ok`` answer
(``OffSphereSchedule(doubt=False)``, :func:`workbench.match.offsphere.doubt`: the locator as
before it), a row ``doubt off`` after the default's, on the same captures.
``--no-table``: every set located again without stage 9c, the unknown table under the
receiver (``TableSchedule(enabled=False)``, :mod:`workbench.match.furniture`: the locator as
before it), a row ``table off`` after the default's, on the same captures.
``--detail``: one line per capture of each set's default row (LoS blocked or clear, status,
error), for figures pooled over sets.
``--side-moves``: every set located again with stage 9's side move the other way from the
default (``OffSphereSchedule.side_moves``, :func:`workbench.match.offsphere.side_move`: the
side fit is the answer where it fits clearly better; on by default since round 2's seventh
session, so a row ``side moves off``), with its LoS-clear row on e- sets. Reseeds 2000-2300
were run once at the end of that session (held out; benchmarks/results/obstacles_foreign.txt,
section ehside).

``--side-freedom``: every set located again with stage 9's side rival counted the other way
(``OffSphereSchedule.side_rival_freedom``, on by default since round 2's eighth session: a far
side fit's likelihood ratio divided by its body configurations before it can make the answer
``ambiguous``; so a row ``side freedom off``, with ``--detail`` its lines too).
``--h1-turns``: every set located again with H1's body towards the base station only
and judged against the bare sphere (``OffSphereSchedule.h1_turns_deg = (0,)``,
``h1_against_side=False``; the default since round 2's eighth session fits it turned by up
to 30 deg and judges it against the side fit too), a row ``h1 turns off`` with its
LoS-clear and LoS-blocked rows, with ``--detail`` its lines too.

Captures come from :mod:`workbench.testing.foreign` (pyroomacoustics image sources,
its own broadband acoustics); the locator is ``workbench.match.Locator`` with the
shipped scene ``dijk2003-office`` unless a set says otherwise. Positions are uniform
in the room, 0.2 m from the walls, at heights 1.0-1.6 m, clear of furniture; the
gain is unknown (clean peak at 20-90 % of full scale). One seed per set, stated in
the table; every set was run by the simulator's author once the simulator was
finished, nothing in the locator or the simulator was tuned on them.

Sets:
  a   clean, exact world (the scene's parameters), SNR 24-30 dB           seed 1001
  a-n the same captures' world with the beampattern and absorption taken at the
      carrier only (narrowband, the project's model) - tells broadband physics
      apart from everything else                                          seed 1001
  b   a world drawn by random_world per capture, SNR 24-30 dB             seed 1002
  c   issue 10's mismatched office, SNR 24 dB, receiver tilted 6 deg in a random
      direction, sampling starting 0-200 us after emission               seed 1003
  c-t the same captures, located with the true room-wide parameters (World.as_scene)
  c-0 as c without the tilt                                               seed 1003
  d   issue 11: receiver axis uniform within 30 deg of (0, -1, 0), SNR 30 dB,
      model otherwise exact                                               seed 1004
  e   issue 13: furnished office (table top 0.72-0.76 m, cabinet 0.45 x 1.2 x 1.9 m,
      low shelf as a mesh), furniture unknown to the locator, SNR 24-30 dB seed 1005
  e-p a person 0.45 x 0.30 x 1.80 m standing at a random place (>= 0.5 m from the
      receiver), not in the scene; empty room otherwise                  seed 1006
  e-h the holder's own body, not in the scene: the person box centred 0.45 m behind the
      receiver (the device held 0.30 m in front of the chest), facing a uniformly random
      direction; rows split by whether the body blocks the LoS            seed 1007
  e-b as e-h, the holder facing away from the base station (the body between them:
      the LoS is blocked unless the receiver is near the base station)   seed 1008
  e-k the shipped furnished office (dijk2003-office-furnished: table, shelf, cabinet
      mesh), its furniture in the scene the locator is given             seed 1009
  e-u the same captures located with the empty office (furniture unknown)

Columns: ok and ambiguous counts; median and p90 of the error over ok and ambiguous
captures (cm); the largest error among ok; ok answers more than 30 cm off; ok within
5 cm; captures whose LoS an obstacle blocks; median locate time (ms).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections.abc import Callable

import numpy as np

from workbench.match import Locator
from workbench.match.evaluate import Evaluation, summary
from workbench.match.furniture import TableSchedule
from workbench.scene import Scene, load_scene
from workbench.testing import (
    ForeignCapture,
    World,
    furnished_office,
    mismatched_office,
    person,
    random_axis_in_cone,
    random_positions,
    random_world,
    tilted,
)

Maker = Callable[[int, np.random.Generator], tuple[World, ForeignCapture]]


def _snr(rng: np.random.Generator) -> float:
    return float(rng.uniform(24.0, 30.0))


def sets(scene: Scene) -> dict[str, tuple[int, Maker, Scene | None]]:
    """name -> (seed, maker(i, rng) -> (world, capture), scene to locate with or None for the shipped)."""
    exact = World.from_scene(scene)
    narrow = World.from_scene(scene, narrowband=True)
    mism = mismatched_office(scene)
    furn = furnished_office(scene)
    furnished_scene = load_scene("dijk2003-office-furnished")
    furn_known = World.from_scene(furnished_scene)
    axis0 = np.asarray(scene.receiver_axis)

    def one(world: World, rng: np.random.Generator, **kw: object) -> tuple[World, ForeignCapture]:
        p = random_positions(world, 1, rng)[0]
        return world, world.capture(p, seed=rng, **kw)  # type: ignore[arg-type]

    def clean(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        return one(exact, rng, snr_db=_snr(rng))

    def clean_narrow(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        return one(narrow, rng, snr_db=_snr(rng))

    def randomised(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        return one(random_world(scene, rng), rng, snr_db=_snr(rng))

    def mismatch(tilt: float) -> Maker:
        def make(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
            p = random_positions(mism, 1, rng)[0]
            ax = tilted(axis0, 6.0, rng)  # drawn for both variants: the same positions and noise
            ax = ax if tilt else axis0
            return mism, mism.capture(p, axis=ax, snr_db=24.0, seed=rng, t0_s=(0.0, 200e-6))
        return make

    def handheld(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        p = random_positions(exact, 1, rng)[0]
        return exact, exact.capture(p, axis=random_axis_in_cone(axis0, 30.0, rng), snr_db=30.0, seed=rng)

    def furnished(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        return one(furn, rng, snr_db=_snr(rng))

    def bystander(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        p = random_positions(exact, 1, rng)[0]
        size = np.asarray(exact.room_m)
        while True:
            xy = rng.uniform([0.3, 0.3], size[:2] - 0.3)
            body = person(float(xy[0]), float(xy[1]), facing=str(rng.choice(["x", "y"])))
            if np.linalg.norm(xy - p[:2]) >= 0.5 and not body.contains(np.asarray(exact.base_position_m)):
                break
        return exact, exact.capture(p, snr_db=_snr(rng), seed=rng, extra_obstacles=(body,))

    def holder(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        size = np.asarray(exact.room_m)
        base = np.asarray(exact.base_position_m)
        while True:
            p = random_positions(exact, 1, rng)[0]
            phi = rng.uniform(0.0, 2 * np.pi)  # the way the holder faces
            f = np.array([np.cos(phi), np.sin(phi)])
            c = p[:2] - 0.45 * f  # the device 0.30 m in front of the chest
            facing = "y" if abs(f[1]) >= abs(f[0]) else "x"
            body = person(float(c[0]), float(c[1]), facing=facing, name="holder")
            if np.all(c > 0.3) and np.all(c < size[:2] - 0.3) and not body.contains(base):
                break
        return exact, exact.capture(p, snr_db=_snr(rng), seed=rng, extra_obstacles=(body,))

    def back_to_base(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        size = np.asarray(exact.room_m)
        base = np.asarray(exact.base_position_m)
        while True:
            p = random_positions(exact, 1, rng)[0]
            f = p[:2] - base[:2]
            f /= np.linalg.norm(f)  # facing away from the base station
            c = p[:2] - 0.45 * f
            facing = "y" if abs(f[1]) >= abs(f[0]) else "x"
            body = person(float(c[0]), float(c[1]), facing=facing, name="holder")
            if np.all(c > 0.3) and np.all(c < size[:2] - 0.3) and not body.contains(base):
                break
        return exact, exact.capture(p, snr_db=_snr(rng), seed=rng, extra_obstacles=(body,))

    def furnished_known(i: int, rng: np.random.Generator) -> tuple[World, ForeignCapture]:
        return one(furn_known, rng, snr_db=_snr(rng))

    return {
        "a clean exact": (1001, clean, None),
        "a-n clean narrowband": (1001, clean_narrow, None),
        "b random_world": (1002, randomised, None),
        "c mismatched office": (1003, mismatch(6.0), None),
        "c-t true parameters": (1003, mismatch(6.0), mism.as_scene(scene)),
        "c-0 mismatch, no tilt": (1003, mismatch(0.0), None),
        "d axis within 30 deg": (1004, handheld, None),
        "e furnished office": (1005, furnished, None),
        "e-p person in room": (1006, bystander, None),
        "e-h holder's body": (1007, holder, None),
        "e-b holder's back to base": (1008, back_to_base, None),
        "e-k furniture in scene": (1009, furnished_known, furnished_scene),
        "e-u same, not in scene": (1009, furnished_known, None),
    }


def run_set(loc: Locator, seed: int, make: Maker, n: int) -> tuple[Evaluation, list[ForeignCapture]]:
    rng = np.random.default_rng(seed)
    caps, results, errs, times = [], [], [], []
    for i in range(n):
        _, cap = make(i, rng)
        t = time.perf_counter()
        r = loc.locate(cap.samples, t0_s=cap.t0_s)
        times.append(time.perf_counter() - t)
        caps.append(cap)
        results.append(r)
        errs.append(float(np.linalg.norm(r.position_m - cap.position_m)) if r.position_m is not None
                    else np.nan)
        print(f"\r  {i + 1}/{n}", end="", file=sys.stderr, flush=True)
    print("\r", end="", file=sys.stderr)
    ev = Evaluation(truth_m=np.array([c.position_m for c in caps]), results=results,
                    errors_m=np.array(errs), elapsed_s=np.array(times))
    return ev, caps


def _row(name: str, seed: int, ev: Evaluation, caps: list[ForeignCapture]) -> str:
    s = summary(ev)
    ok = np.array([st == "ok" for st in ev.statuses])
    within5 = int(np.sum(ok & (ev.errors_m <= 0.05)))
    blocked = sum(c.los_blocked for c in caps)
    return (f"{name:<24} {seed:>5} {s['ok']:>3} {s['ambiguous']:>4} {s['median_error_m'] * 100:9.2f} "
            f"{s['p90_error_m'] * 100:8.2f} {s['max_error_ok_m'] * 100:9.1f} {s['over_30cm_ok']:>7} "
            f"{within5:>6} {blocked:>7} {s['median_elapsed_ms']:6.0f}")


def main() -> None:
    args = sys.argv[1:]
    n = 5 if "--quick" in args else 20
    if "--n" in args:
        n = int(args[args.index("--n") + 1])
    only = args[args.index("--only") + 1].split(",") if "--only" in args else None
    reseed = int(args[args.index("--reseed") + 1]) if "--reseed" in args else 0
    scene = load_scene("dijk2003-office")
    loc = Locator(scene)
    print(f"# locator on foreign captures (workbench.testing), {n} per set, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at the start (ms: wall time on this shared machine)")
    print(f"{'set':<24} {'seed':>5} {'ok':>3} {'amb':>4} {'median_cm':>9} {'p90_cm':>8} {'max_ok_cm':>9} "
          f"{'ok>30cm':>7} {'ok<5cm':>6} {'LoS_blk':>7} {'ms':>6}", flush=True)
    for name, (seed, make, other) in sets(scene).items():
        if only and name.split()[0] not in only:
            continue
        seed += reseed
        ev, caps = run_set(Locator(other) if other is not None else loc, seed, make, n)
        print(_row(name, seed, ev, caps), flush=True)
        if name.startswith("e-"):  # split by whether the LoS is blocked
            for flag, label in ((False, "LoS clear"), (True, "LoS blocked")):
                idx = [i for i, c in enumerate(caps) if c.los_blocked == flag]
                if idx:
                    sub = Evaluation(truth_m=ev.truth_m[idx], results=[ev.results[i] for i in idx],
                                     errors_m=ev.errors_m[idx], elapsed_s=ev.elapsed_s[idx])
                    print(_row(f"  {label} ({len(idx)})", seed, sub, [caps[i] for i in idx]), flush=True)
        _bad(ev, caps)
        if "--detail" in args:
            _detail(ev, caps)
        if "--no-doubt" in args:  # the same captures, without offsphere.doubt (as before it)
            base = Locator(other) if other is not None else loc
            trusting = base.with_options(off_sphere_schedule=dataclasses.replace(
                base.options.off_sphere_schedule, doubt=False))
            ev_d, caps_d = run_set(trusting, seed, make, n)
            print(_row("  doubt off", seed, ev_d, caps_d), flush=True)
            _bad(ev_d, caps_d)
        if "--no-table" in args:  # the same captures, without stage 9c (as before it)
            base = Locator(other) if other is not None else loc
            ev_t, caps_t = run_set(base.with_options(table_schedule=TableSchedule(enabled=False)),
                                   seed, make, n)
            print(_row("  table off", seed, ev_t, caps_t), flush=True)
            _bad(ev_t, caps_t)
        # the same captures, one of stage 9's switches the other way: the side move, and the
        # side rival's freedom (with --detail, capture by capture)
        for flag, field, label, detail in (("--side-moves", "side_moves", "  side moves", False),
                                           ("--side-freedom", "side_rival_freedom",
                                            "  side freedom", True)):
            if flag not in args:
                continue
            base = Locator(other) if other is not None else loc
            sch = base.options.off_sphere_schedule
            flip = not getattr(sch, field)
            ev_x, caps_x = run_set(base.with_options(
                off_sphere_schedule=dataclasses.replace(sch, **{field: flip})), seed, make, n)
            print(_row(label + ("" if flip else " off"), seed, ev_x, caps_x), flush=True)
            if name.startswith("e-"):
                _by_los(seed, ev_x, caps_x, blocked=False)
            _bad(ev_x, caps_x)
            if detail and "--detail" in args:
                _detail(ev_x, caps_x)
        if "--h1-turns" in args:  # the same captures, H1's body towards the base station only
            base = Locator(other) if other is not None else loc
            straight = base.with_options(off_sphere_schedule=dataclasses.replace(
                base.options.off_sphere_schedule, h1_turns_deg=(0.0,), h1_against_side=False))
            ev_t, caps_t = run_set(straight, seed, make, n)
            print(_row("  h1 turns off", seed, ev_t, caps_t), flush=True)
            if name.startswith("e-"):
                _by_los(seed, ev_t, caps_t, blocked=True)
            _bad(ev_t, caps_t)
            if "--detail" in args:
                _detail(ev_t, caps_t)
        if "--screen" in args:  # the same captures, stage 9 behind its screen
            base = Locator(other) if other is not None else loc
            flip = not base.options.off_sphere_schedule.screen
            screened = base.with_options(off_sphere_schedule=dataclasses.replace(
                base.options.off_sphere_schedule, screen=flip))
            ev_s, caps_s = run_set(screened, seed, make, n)
            sent = sum("off_sphere" in r.timings_s for r in ev_s.results)
            label = "  screen on" if flip else "  screen off"
            print(_row(label, seed, ev_s, caps_s) + f"   stage 9 ran on {sent}", flush=True)
            _bad(ev_s, caps_s)


def _by_los(seed: int, ev: Evaluation, caps: list[ForeignCapture], *, blocked: bool) -> None:
    """The rows of the captures with a clear LoS (and, with ``blocked``, of those without)."""
    for flag, label in ((False, "LoS clear"), (True, "LoS blocked"))[:2 if blocked else 1]:
        idx = [i for i, c in enumerate(caps) if c.los_blocked == flag]
        if idx:
            sub = Evaluation(truth_m=ev.truth_m[idx], results=[ev.results[i] for i in idx],
                             errors_m=ev.errors_m[idx], elapsed_s=ev.elapsed_s[idx])
            print(_row(f"    {label} ({len(idx)})", seed, sub, [caps[i] for i in idx]), flush=True)


def _detail(ev: Evaluation, caps: list[ForeignCapture]) -> None:
    for i, c in enumerate(caps):
        e = ev.errors_m[i]
        print(f"    #{i:<3} {'blocked' if c.los_blocked else 'clear':<8} {ev.statuses[i]:<12} "
              + (f"{e * 100:8.2f} cm" if np.isfinite(e) else "     nan cm"), flush=True)


def _bad(ev: Evaluation, caps: list[ForeignCapture]) -> None:
    bad = [(i, ev.statuses[i], ev.errors_m[i]) for i in range(len(caps))
           if ev.statuses[i] != "ok" or ev.errors_m[i] > 0.30]
    if bad:
        print("    not ok or > 30 cm: " + ", ".join(
            f"#{i} {st} {e * 100:.0f} cm" if np.isfinite(e) else f"#{i} {st}" for i, st, e in bad),
            flush=True)


if __name__ == "__main__":
    main()
