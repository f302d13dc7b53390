"""Why does self mode leave the far wall x = Lx short? (issue 10, eighth session: farwall)

One self-calibration of a foreign walk (``bench_calibrate``'s world and walk), instrumented:

1. every stage of ``calibrate._calibrate``'s self-mode loop (the joint fits, the joint
   profile, the wall's own profile, the relocation) prints the temperature and the sizes
   before and after it, and after each relocation (and each fit) the captures' positions
   against the truth (median x, y, z and range error);
2. the same used captures fitted in survey mode (their true positions known): is it the
   data or the unknown positions?
3. the separate set (seed 1002) located with the true, the stated and the self-fitted scene;
4. at the final self-mode globals, a profile of Lx over 24 of the used captures, each
   capture's pose refitted at every value, (a) from self mode's own positions and (b) from
   the true positions: where does each put the wall, and which costs less (a local
   minimum of the fit, or the objective's own)?

Dev walks only (seen): 3501, 3506, 3202, 3203, 3503, 3507, 3508, 2101. Held out: 3801, 3802.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from bench_calibrate import located, positions, stated_office, synth, true_world, walk  # noqa: E402

import workbench.study.calibrate as cal  # noqa: E402

HELD_OUT = {3801, 3802}
NAMES = ("temperature_c", "room.size_m.x", "room.size_m.y", "room.size_m.z")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3506)
    ap.add_argument("--walk", type=int, default=200)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--max-captures", type=int, default=80)
    ap.add_argument("--no-survey", action="store_true")
    ap.add_argument("--no-profile", action="store_true")
    args = ap.parse_args()
    if args.seed in HELD_OUT:
        print(f"seed {args.seed} is held out", file=sys.stderr)
        return 2
    stated = stated_office()
    world = true_world(stated)
    size = np.asarray(world.room.size_m)
    bs = np.asarray(stated.base_position_m)
    t0 = time.perf_counter()
    caps_t = synth("foreign", world, walk(args.walk, np.random.default_rng(args.seed), size),
                   args.seed + 50, True)
    truth = {c.seq: np.asarray(c.truth_m) for c in caps_t}
    caps = [dataclasses.replace(c, truth_m=None) for c in caps_t]
    print(f"load {os.getloadavg()[0]:.1f}; walk {args.seed}, {len(caps)} captures "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)

    def show(tag: str, prob: cal._Problem, x: np.ndarray) -> None:
        v = prob.values(x[:prob.n_global])
        s = "  ".join(f"{n.split('.')[-1] if n != 'temperature_c' else 'T'} "
                      f"{v[n]:.4f}" for n in NAMES if n in v)
        live = [i for i in range(len(prob.caps)) if prob.weights[i] > 0]
        pos, _ = prob.poses(x)
        tr = np.array([truth[prob.caps[i].seq] for i in live])
        d = pos[live] - tr
        dr = np.linalg.norm(pos[live] - bs, axis=1) - np.linalg.norm(tr - bs, axis=1)
        print(f"  {tag:34s} {s}  | pos-truth median x {np.median(d[:, 0]) * 1e3:+.1f} "
              f"y {np.median(d[:, 1]) * 1e3:+.1f} z {np.median(d[:, 2]) * 1e3:+.1f} "
              f"range {np.median(dr) * 1e3:+.1f} mm ({len(live)} live)", flush=True)

    final: dict[str, object] = {}
    orig = {k: getattr(cal, k) for k in ("_fit", "_profile_valley", "_profile_size",
                                           "_relocate", "_uncertainty", "_scan")}

    def wrap(name: str):  # type: ignore[no-untyped-def]
        f = orig[name]

        def g(prob, x, *a, **k):  # type: ignore[no-untyped-def]
            if name == "_uncertainty":
                final["prob"], final["x"] = prob, x.copy()
                return f(prob, x, *a, **k)
            if name != "_relocate":
                show(f"before {name}", prob, x)
            out = f(prob, x, *a, **k)
            xo = out[0] if isinstance(out, tuple) else out
            show(f"after {name}" + (f" {a[0]}" if name == "_profile_size" else ""), prob, xo)
            return out
        return g

    for k in orig:
        setattr(cal, k, wrap(k))
    t = time.process_time()
    res = cal.calibrate(stated, caps, mode="self", workers=args.workers,
                        max_captures=args.max_captures)
    for k, f in orig.items():
        setattr(cal, k, f)
    print(f"self: {time.process_time() - t:.0f} s CPU here; "
          + "  ".join(f"{n} {res.values[n]:.4f}" for n in NAMES), flush=True)
    ev = synth("foreign", world, positions(20, np.random.default_rng(1002), size), 1002 + 50, True)
    for tag, sc in (("true parameters", world.replace(receiver_axis=stated.receiver_axis)),
                    ("stated scene", stated), ("self-fitted", res.scene)):
        r = located(sc, ev)
        print(f"separate set 1002, {tag:16s} ok {r['ok']}  median {r['median_cm']:.2f} cm  "
              f"ok > 30 cm {r['ok_over_30cm']}", flush=True)
    prob: cal._Problem = final["prob"]  # type: ignore[assignment]
    x: np.ndarray = final["x"]  # type: ignore[assignment]
    used = [prob.caps[i] for i in range(len(prob.caps)) if prob.weights[i] > 0]

    if not args.no_survey:
        sv = cal.calibrate(stated, [dataclasses.replace(c, truth_m=truth[c.seq]) for c in used],
                           mode="survey", workers=args.workers)
        print(f"survey on the {len(used)} used captures (true positions): "
              + "  ".join(f"{n} {sv.values[n]:.4f}" for n in NAMES)
              + "  | " + "  ".join(f"{n.split('.', 1)[1]} {sv.values[n]:.4g}" for n in sv.values
                                   if n not in NAMES), flush=True)
        print("self's other globals: " + "  ".join(f"{n.split('.', 1)[1]} {res.values[n]:.4g}"
                                                   for n in res.values if n not in NAMES))
    if args.no_profile:
        return 0
    # Lx profile at self's final globals on 24 captures, poses refitted: self's positions
    # against the true ones
    sub, xs = cal._profile_subset(prob, x, 24)
    i = next(k for k, vs in enumerate(prob.variables) if vs == ["room.size_m.x"])
    scale = cal.FIT_PARAMETERS["room.size_m.x"].scale
    lx = prob.values(x[:prob.n_global])["room.size_m.x"]
    grid = np.round(np.arange(3.724, 3.7461, 0.002), 4)
    for case in ("self positions", "true positions"):
        s2 = sub.subset(range(len(sub.caps)))
        y0 = xs.copy()
        if case == "true positions":
            s2.p0 = np.array([truth[c.seq] for c in s2.caps])
            s2.located_at = s2.scene(xs[:s2.n_global])
            y0[s2.n_global:].reshape(len(s2.caps), s2.per)[:, :3] = 0.0
            y0 = cal._fit_nuisances(s2, y0, max_nfev=15)
        starts = []
        for g in grid:
            y = y0.copy()
            y[i] = xs[i] + (g - lx) / scale
            starts.append(y)
        c = np.array(cal._refit_piece(s2, starts, 10, here=True)[0])
        vtx, sd = cal.profile_vertex(grid, c)
        print(f"Lx profile, {case} (others at self's fit): "
              + "  ".join(f"{g:.3f}:{v - c.min():.0f}" for g, v in zip(grid, c, strict=True))
              + f"  -> parabola vertex {vtx:.4f} +- {sd:.4f}; lowest cost {c.min():.0f} (absolute: data"
              f" chi^2 + priors of these {len(s2.caps)} captures, comparable between the two cases)",
              flush=True)
    print(f"total {time.perf_counter() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
