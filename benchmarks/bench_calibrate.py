"""Calibration benchmark: the mismatched office of issue 10.

The world: 21.5 C (scene 20), 35 % RH (50), room 3.74 x 7.69 x 2.975 m
(3.73 x 7.70 x 2.97), floor Gamma 0.7 (0.9: the stated scene is the shipped one with the
issue's floor), transmitter
resonance 40.4 kHz (40.0), receiver Q 10 (12), each capture's receiver tilted
6 degrees in a random direction, SNR 24 dB, sampling starting 0-200 us after
the emission (known from the frame's t0).

Captures come from ``--simulator``: ``own`` (this project's synthesiser: it
agrees with the model by construction, so this is the easy case) or
``foreign`` (``workbench.testing.foreign``: pyroomacoustics' image sources,
broadband beampatterns and absorption, its own resonators and burst; its
``mismatched_office`` is this world).

1. Survey: 40 annotated captures at random positions -> fitted values against
   the truth (targets: temperature +-0.5 C, each room dimension +-1 cm, floor
   +-0.1).
2. A separate set of 20 captures located with the fitted scene, the true
   parameters and the stated scene (ok count, median, ok > 30 cm).
3. Self-calibration from 200 captures of a walk (no annotations), and the same
   separate set located with its scene; the time of each calibration.

Seeds: survey 1001, separate set 1002 (none looked at before the first committed
run). Walks: ``--walk-seeds`` (default 3001, 3002, 3003: not looked at while self
mode was developed; the development walks were 2001 and 2002, and 1003 was the
first round's). Over several walks the self-calibrated temperature's error is
compared with its stated uncertainty (the z-score error / sigma): honest
uncertainties give |z| of about 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

from workbench.match import Locator
from workbench.physics.synth import synthesise_capture
from workbench.scene import Room, Scene, load_scene
from workbench.study.calibrate import calibrate
from workbench.study.fitparams import stated_value
from workbench.study.objective import CalCapture
from workbench.study.params import tilted

#: The parameters whose z-scores the summary lists (the transducers are tied: their
#: fitted pair approximates the true pair's product, not each one).
Z_NAMES = ("temperature_c", "room.size_m.x", "room.size_m.y", "room.size_m.z", "room.reflection.z0")


def stated_office() -> Scene:
    """The scene the locator is told in issue 10's benchmarks: the shipped office with the
    issue's stated floor reflection (0.9)."""
    shipped = load_scene("dijk2003-office")
    gam = list(shipped.room.reflection)
    gam[4] = 0.9  # the stated floor
    return shipped.replace(room=Room(size_m=shipped.room.size_m, reflection=tuple(gam)))  # type: ignore[arg-type]


def true_world(stated: Scene) -> Scene:
    w = stated.with_air(temperature_c=21.5, humidity_pct=35.0)
    gam = list(stated.room.reflection)
    gam[4] = 0.7
    w = w.replace(room=Room(size_m=(3.74, 7.69, 2.975), reflection=tuple(gam)))  # type: ignore[arg-type]
    return w.replace(transmitter=dataclasses.replace(stated.transmitter, center_hz=40400.0),
                     receiver=dataclasses.replace(stated.receiver, q=10.0))


def positions(n: int, rng: np.random.Generator, size: np.ndarray) -> np.ndarray:
    return np.column_stack([rng.uniform(0.2, size[0] - 0.2, n), rng.uniform(0.2, size[1] - 0.2, n),
                            rng.uniform(1.0, 1.6, n)])


def walk(n: int, rng: np.random.Generator, size: np.ndarray) -> np.ndarray:
    """A walk at 1 m/s, 10 Hz: a smooth random path through the room at hand height."""
    p = np.array([size[0] / 2, 1.5, 1.2])
    heading = rng.uniform(0, 2 * np.pi)
    out = []
    for _ in range(n):
        heading += rng.normal(0, 0.25)
        step = 0.1 * np.array([np.cos(heading), np.sin(heading), 0.0])
        q = p + step
        if not (0.3 < q[0] < size[0] - 0.3 and 0.3 < q[1] < size[1] - 0.3):
            heading += np.pi / 2 + rng.uniform(0, np.pi / 2)
            q = p.copy()
        q[2] = 1.2 + 0.25 * np.sin(len(out) / 15.0)
        p = q
        out.append(p.copy())
    return np.array(out)


def synth_own(world: Scene, pts: np.ndarray, seed: int, annotate: bool) -> list[CalCapture]:
    rng = np.random.default_rng(seed)
    caps = []
    for i, x in enumerate(pts):
        axis = tilted(np.asarray(world.receiver_axis), 6.0, rng)
        t0 = float(rng.uniform(0, 200e-6))
        y = synthesise_capture(world, x, receiver_axis=axis, snr_db=24.0, t0_s=t0,
                               headroom=float(rng.uniform(0.2, 0.9)), rng=rng)
        caps.append(CalCapture(samples=y, t0_s=t0, seq=i, truth_m=x if annotate else None))
    return caps


def synth(kind: str, world: Scene, pts: np.ndarray, seed: int, annotate: bool) -> list[CalCapture]:
    if kind == "own":
        return synth_own(world, pts, seed, annotate)
    from workbench.testing import mismatched_office
    from workbench.testing import tilted as f_tilted

    fw = mismatched_office()  # the same world, built by the foreign simulator from the shipped scene
    rng = np.random.default_rng(seed)
    caps = []
    for i, x in enumerate(pts):
        axis = f_tilted(world.receiver_axis, 6.0, rng)
        c = fw.capture(x, axis=axis, snr_db=24.0, seed=rng, t0_s=(0.0, 200e-6))
        caps.append(CalCapture(samples=c.samples, t0_s=c.t0_s, seq=i,
                               truth_m=np.asarray(x) if annotate else None))
    return caps


def located(scene: Scene, caps: list[CalCapture]) -> dict[str, float]:
    loc = Locator(scene)
    st, err = [], []
    for c in caps:
        r = loc.locate(c.samples, t0_s=c.t0_s)
        st.append(r.status)
        err.append(np.nan if r.position_m is None else float(np.linalg.norm(r.position_m - c.truth_m)))
    e = np.array(err)
    ok = np.array([s == "ok" for s in st])
    return {"ok": int(ok.sum()), "ambiguous": st.count("ambiguous"),
            "median_cm": float(np.nanmedian(e) * 100), "ok_over_30cm": int(np.sum(e[ok] > 0.3)),
            "max_ok_cm": float(np.max(e[ok]) * 100) if ok.any() else float("nan")}


def previous_sigma(parts: dict[str, float]) -> float:
    """The stated +- as it was before the eighth session, from the same run's parts:
    max(sqrt(spread^2 + fixed^2), noise), at least the valley's, the profile's vertex added
    in quadrature (calibrate._uncertainty's ``previous``, then _calibrate's profile)."""
    if not parts:
        return float("nan")
    fixed2 = sum(x ** 2 for k, x in parts.items() if k.startswith("fixed"))
    s = max(float(np.sqrt(parts.get("spread", 0.0) ** 2 + fixed2)), parts.get("noise", 0.0))
    if "valley" in parts:
        s = max(s, parts["valley"])
    if "profile" in parts:
        s = float(np.hypot(s, parts["profile"]))
    return s


#: |z| = |fitted - truth| / sigma of every fitted parameter of every fit in this run, with the
#: stated sigma ("new") and the one before the eighth session ("old", :func:`previous_sigma`).
COVERAGE: dict[str, list[float]] = {"old": [], "new": []}


def coverage_lines() -> list[str]:
    out = []
    for k in ("old", "new"):
        a = np.abs(np.array(COVERAGE[k]))
        a = a[np.isfinite(a)]
        if a.size:
            out.append(f"  {k} +- : {a.size} fitted values, |error| <= 1 sigma {np.mean(a <= 1):.0%}, "
                       f"<= 2 sigma {np.mean(a <= 2):.0%}, median |z| {np.median(a):.2f}, max {a.max():.1f}")
    return out


def show_fit(res, world: Scene) -> None:  # type: ignore[no-untyped-def]
    print(f"  {res.mode}: {len(res.used)} used, {len(res.rejected)} rejected, chi2/sample "
          f"{res.chi2_before:.3f} -> {res.chi2_after:.3f}, {res.elapsed_s:.0f} s, "
          f"{res.evaluations} evaluations")
    for n, v in res.values.items():
        t = stated_value(world, n)
        flag = " (as stated: undetermined)" if n in res.undetermined else ""
        sg = res.sigma.get(n, float("nan"))
        parts = res.sigma_parts.get(n, {})
        fixed = np.sqrt(sum(x ** 2 for k, x in parts.items() if k.startswith("fixed")))
        # the uncertainties with 2 significant digits: a ceiling's +- of 0.045 mm printed
        # with 4 decimals in metres read as 0.0000 (held-out walk 3203)
        print(f"    {n:36s} stated {res.stated_values[n]:10.4f}  fitted {v:10.4f} "
              f"+- {sg:8.2g}  truth {t:10.4f}  error {v - t:+9.4f}  z {(v - t) / sg:+6.2f}"
              f"  (noise {parts.get('noise', np.nan):.2g}, spread {parts.get('spread', np.nan):.2g},"
              f" fixed {fixed:.2g}"
              + (f", valley {parts['valley']:.2g}" if "valley" in parts else "")
              + (f", profile {parts['profile']:.2g}" if "profile" in parts else "")
              + (f", split {parts['split']:.2g}" if "split" in parts else "")
              + (f", ripple {parts['ripple']:.2g}" if "ripple" in parts else "")
              + (f", corr. noise {parts['correlated noise']:.2g}" if "correlated noise" in parts
                 else "")
              + f"; old +- {previous_sigma(parts):.2g} z {(v - t) / previous_sigma(parts):+.2f}"
              + f"){flag}")
        if n not in res.undetermined and parts:
            COVERAGE["new"].append((v - t) / sg)
            COVERAGE["old"].append((v - t) / previous_sigma(parts))
    for w in res.warnings:
        print("    warning:", w)
    for m in getattr(res, "moves", []):
        t = stated_value(world, m["parameter"])
        print(f"    {'MOVED' if m['kept'] else 'not moved'} {m['parameter']}: {m['from']:.4f} "
              f"(error {m['from'] - t:+.4f}) -> {m['to']:.4f} (error {m['to'] - t:+.4f}); check "
              f"{m['check_chi2']:+.3g} chi^2, cost {m['cost_before']:.6g} -> {m['cost_after']:.6g},"
              f" {m['seconds']:.1f} s wall")
    for k, vp in enumerate(getattr(res, "valley_profiles", [])):
        sd = np.sqrt(np.diag(vp.cov))
        kind = ("a bowl" if vp.bowl else "NO BOWL" + (", held " + ", ".join(getattr(vp, "held", []))
                                                      if getattr(vp, "held", []) else ""))
        print(f"    joint profile round {k} ({kind}): vertex "
              + ", ".join(f"{n} {v:.4f} +- {s_:.4f}" for n, v, s_ in zip(vp.names, vp.vertex, sd,
                                                                          strict=True)))
        print("      " + "  ".join("/".join(f"{v:.4g}" for v in p) + f":{c - vp.costs.min():.0f}"
                                   for p, c in zip(vp.points, vp.costs, strict=True)))
    for n, rounds in getattr(res, "profiles", {}).items():
        for k, (grid, cost) in enumerate(rounds):
            print(f"    profile {n} round {k}: " + "  ".join(
                f"{g:.4g}:{c - np.min(cost):.0f}" for g, c in zip(grid, cost, strict=True)))


def print_survey_targets(res, world, base: dict) -> None:
    """Issue 10's survey targets, each with its figure: the fitted temperature, room sizes and
    floor against the world's, and the separate set located with the fitted scene against the
    true parameters' (same captures, same run)."""
    truth, fit_ = base["true parameters"], base["survey-fitted scene"]
    checks = [("temperature within +-0.5 C", "temperature_c", 0.5)]
    checks += [(f"room {a} within +-1 cm", f"room.size_m.{a}", 0.01) for a in "xyz"]
    checks += [("floor reflection within +-0.1", "room.reflection.z0", 0.1)]
    print("survey targets:")
    for label, name, tol in checks:
        err = res.values[name] - stated_value(world, name)
        print(f"  {label:32s} error {err:+.4f}  {'met' if abs(err) <= tol else 'MISSED'}")
    median_bound = max(1.5, truth["median_cm"] + 0.5)
    rows = [(f"ok >= {truth['ok'] - 1} (true parameters' {truth['ok']} - 1)", fit_["ok"],
             fit_["ok"] >= truth["ok"] - 1),
            (f"median <= {median_bound:.2f} cm", fit_["median_cm"], fit_["median_cm"] <= median_bound),
            ("no ok beyond 30 cm", fit_["ok_over_30cm"], fit_["ok_over_30cm"] == 0)]
    for label, value, met in rows:
        shown = f"{value:.2f}" if isinstance(value, float) else f"{value}"
        print(f"  separate set: {label:40s} {shown}  {'met' if met else 'MISSED'}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--survey", type=int, default=40)
    ap.add_argument("--eval", type=int, default=20)
    ap.add_argument("--walk", type=int, default=200)
    ap.add_argument("--walk-seeds", default="3001,3002,3003",
                    help="comma-separated seeds of the self-calibration walks")
    ap.add_argument("--simulator", default="own", choices=["own", "foreign"])
    ap.add_argument("--fit", nargs="*", default=None)
    ap.add_argument("--survey-seed", type=int, default=1001,
                    help="seed of the survey's positions (1001: the committed figures')")
    ap.add_argument("--eval-seed", type=int, default=1002,
                    help="seed of the separate set (1002: the committed figures')")
    ap.add_argument("--max-captures", type=int, default=80,
                    help="calibrate's --max-captures (default 80)")
    ap.add_argument("--move-cycles", action="store_true",
                    help="survey: calibrate(move_cycles=True), the fit restarted at a cheaper "
                         "carrier cycle (off by default since the eighth session)")
    ap.add_argument("--workers", type=int, default=None,
                    help="calibrate's worker processes (default: one per core; 1: one process)")
    args = ap.parse_args()
    stated = stated_office()
    world = true_world(stated)
    size = np.asarray(world.room.size_m)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared machine)")
    print(f"simulator: {args.simulator}; world = issue 10's mismatched office; stated = "
          f"{stated.name}")
    ev = synth(args.simulator, world, positions(args.eval, np.random.default_rng(args.eval_seed), size),
               args.eval_seed + 50, True)
    print("separate set synthesised", flush=True)
    base = {"true parameters": located(world.replace(receiver_axis=stated.receiver_axis), ev),
            "stated scene": located(stated, ev)}
    if args.survey:
        caps = synth(args.simulator, world,
                     positions(args.survey, np.random.default_rng(args.survey_seed), size),
                     args.survey_seed + 50, True)
        t, cpu = time.perf_counter(), time.process_time()
        res = calibrate(stated, caps, fit=args.fit, mode="survey", workers=args.workers,
                        move_cycles=args.move_cycles)
        print(f"survey of {len(caps)} captures, seed {args.survey_seed} "
              f"({time.perf_counter() - t:.0f} s wall, {time.process_time() - cpu:.0f} s CPU here + "
              f"{res.worker_cpu_s:.0f} s in worker processes, {res.workers} worker processes):")
        show_fit(res, world)
        base["survey-fitted scene"] = located(res.scene, ev)
        survey_fit = res
        sys.stdout.flush()
    summary = []
    zs: list[dict[str, float]] = []
    if args.walk:
        for seed in [int(v) for v in args.walk_seeds.split(",") if v.strip()]:
            caps = synth(args.simulator, world, walk(args.walk, np.random.default_rng(seed), size),
                         seed + 50, False)
            t, cpu = time.perf_counter(), time.process_time()
            res = calibrate(stated, caps, fit=args.fit, mode="self", max_captures=args.max_captures,
                            workers=args.workers)
            wall, cpu = time.perf_counter() - t, time.process_time() - cpu
            cpu_workers = res.worker_cpu_s
            print(f"self-calibration from a walk of {len(caps)} captures, seed {seed} ({wall:.0f} s "
                  f"wall, {cpu:.0f} s CPU here + {cpu_workers:.0f} s in worker processes, "
                  f"{res.workers} worker processes):")
            show_fit(res, world)
            row = located(res.scene, ev)
            base[f"self-fitted, walk {seed}"] = row
            t_err = res.values["temperature_c"] - world.air.temperature_c
            summary.append((seed, res.values["temperature_c"], res.sigma.get("temperature_c", np.nan),
                            t_err, row, wall, cpu + cpu_workers))
            zs.append({n: (res.values[n] - stated_value(world, n)) / res.sigma[n]
                       for n in Z_NAMES if n in res.sigma and n not in res.undetermined})
            sys.stdout.flush()
    print(f"separate set of {args.eval} captures (seed {args.eval_seed}):")
    for k, v in base.items():
        print(f"  {k:26s} ok {v['ok']:2d}  ambiguous {v['ambiguous']:2d}  median {v['median_cm']:6.2f} cm"
              f"  ok > 30 cm {v['ok_over_30cm']}  max ok {v['max_ok_cm']:.1f} cm")
    if args.survey:
        print_survey_targets(survey_fit, world, base)
    print("coverage of the stated +- over every fitted (determined) parameter of this run "
          "(honest: about 68 % and 95 %):")
    for line in coverage_lines():
        print(line)
    if summary:
        true_ok = base["true parameters"]["ok"]
        print("self mode per walk (targets: temperature within +-1 C; on the separate set ok >= "
              f"{true_ok - 2} (true parameters' {true_ok} - 2), median <= 2 cm, no ok > 30 cm; "
              "under 10 min wall on 2 cores):")
        for seed, tv, sg, te, row, wall, cpu in summary:
            met = (abs(te) <= 1.0 and row["ok"] >= true_ok - 2 and row["median_cm"] <= 2.0
                   and row["ok_over_30cm"] == 0 and wall < 600)
            print(f"  walk {seed}: temperature {tv:.2f} +- {sg:.2f} C (error {te:+.2f}, z {te / sg:+.1f})"
                  f"  ok {row['ok']}  median {row['median_cm']:.2f} cm  ok > 30 cm "
                  f"{row['ok_over_30cm']}  {wall:.0f} s wall / {cpu:.0f} s CPU (all processes)  "
                  f"{'meets' if met else 'MISSES'} the targets")
        z = np.array([r[3] / r[2] for r in summary])
        print(f"  temperature z-scores: rms {np.sqrt(np.mean(z ** 2)):.2f} over {z.size} walks "
              "(about 1 when the stated uncertainty is honest)")
        print("  z = (fitted - truth) / stated sigma per walk:")
        for n in Z_NAMES:
            vals = [z_[n] for z_ in zs if n in z_]
            if vals:
                print(f"    {n:24s} " + "  ".join(f"{v:+6.2f}" for v in vals)
                      + f"   rms {np.sqrt(np.mean(np.square(vals))):.2f}")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
