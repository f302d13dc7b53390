"""Benchmark of the locator: speed on the paper's grid, and accuracy on synthetic sets.

    python benchmarks/bench_locate.py [--quick]

Speed: one capture at the paper's Fig. 2 position (d_LoS = 2.88 m, ~13k
candidates on the 0.017 rad grid), located end to end (median of repeats), with
the stage breakdown; the fast expected signature of one pose; and, as the
baseline measured in the same run, the exact frequency-domain expected
signature per candidate (the paper's FFT method), extrapolated to the grid.

Accuracy: sets of 20 random positions at heights 1.0-1.6 m, SNR 24-30 dB,
unknown gain, exact model ("clean") and with the issue's model mismatch
(1.5 C, +15 % RH, +1 cm room, floor Gamma 0.7, transmitter resonance +1 %,
receiver tilted 3 deg). Seeds 1-2 were used while developing; seeds 101-103
were held out until the first version of this table (they have been run with
every version since, and nothing was tuned on them); seeds 201-203 were added
when the sphere scans got their LoS-bias correction (one capture of mismatch
set 203, reported ok 1.59 m off, was then investigated and led to the wide
second-opinion scans: that set is no longer held out); seeds 301-303 were added
with that change; their clean medians (1.0-1.15 cm) were seen before the
model-error stage was developed, on the development sets only; seeds 401-403
were added with that stage; seeds 501-503 with the near modes and the equal
refinement of every mode (their results with a slower first version of that
were seen); seeds 601-603 with the version after it; seeds 701-703 when the near
modes were kept to rooms whose base station is on a vertical mid-plane (for
speed), never run before that table.

Other rooms (not the paper's; seed 77, 20 positions each): a 5 x 4 x 2.8 m room
with the base station at the centre of the ceiling pointing down (on two
symmetry planes: mirror positions must come out "ambiguous"), and a 6 x 3.5 x
3.2 m room with the base station in a corner pointing into the room.
"""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_ms  # noqa: E402

from workbench.dsp.expected import expected_signature  # noqa: E402
from workbench.match import Locator  # noqa: E402
from workbench.match.evaluate import MISMATCH, evaluate, make_set, summary  # noqa: E402
from workbench.physics.synth import synthesise_capture  # noqa: E402
from workbench.scene import Room, load_scene  # noqa: E402


def main() -> None:
    quick = "--quick" in sys.argv
    scene = load_scene("dijk2003-office")
    loc = Locator(scene)
    rx = np.array([2.60, 1.70, 1.27])
    caps = [synthesise_capture(scene, rx, snr_db=27.0, rng=i) for i in range(8)]
    loc.locate(caps[0])  # compile
    res = [loc.locate(c) for c in caps]
    stages = {k: np.median([r.timings_s[k] for r in res]) * 1e3 for k in res[0].timings_s}
    t_loc, t90 = median_ms(lambda: loc.locate(caps[1]), repeat=9 if quick else 21)
    t_pred, _ = median_ms(lambda: loc.predict(rx), repeat=51)
    t_exact, _ = median_ms(lambda: expected_signature(scene, rx, chain=loc.chain, n_samples=12500,
                                                      model=loc.model), repeat=11)
    n = res[0].n_candidates
    print(f"# locator benchmark ({os.cpu_count()} cores)")
    print(f"locate one capture, {n} candidates   : median {t_loc:7.1f} ms (p90 {t90:.1f})")
    print("  stages (median ms)                : "
          + ", ".join(f"{k} {v:.1f}" for k, v in stages.items()))
    print(f"expected signature, one pose (fast) : median {t_pred:7.3f} ms")
    print(f"expected signature, one pose (exact): median {t_exact:7.3f} ms  (baseline)")
    print(f"baseline for the grid, {n} x exact  : {n * t_exact / 1e3:7.1f} s = "
          f"{n * t_exact / t_loc:.0f} x the whole locate")
    print()
    print("# accuracy, 20 positions per set, SNR 24-30 dB, heights 1.0-1.6 m")
    print(f"{'set':<22} {'ok':>3} {'amb':>4} {'median_cm':>9} {'p90_cm':>7} {'max_cm':>7} "
          f"{'max_ok_cm':>9} {'ok>30cm':>7} {'ms':>6}")
    seeds = [1, 101] if quick else [1, 2, 101, 102, 103, 201, 202, 203, 301, 302, 303,
                                    401, 402, 403, 501, 502, 503, 601, 602, 603,
                                    701, 702, 703]
    pooled: dict[str, list[tuple[float, str]]] = {"clean": [], "mismatch": []}
    for seed in seeds:
        for name, perturb in (("clean", None), ("mismatch", MISMATCH)):
            ev = evaluate(scene, make_set(scene, 20, seed=seed, perturb=perturb), locator=loc)
            s = summary(ev)
            seen = seed < 100 or (seed == 203 and name == "mismatch")
            if not seen:
                pooled[name] += list(zip(ev.errors_m.tolist(), ev.statuses, strict=True))
            tag = f"{name} seed {seed}" + ("" if seen else " (held out)")
            print(f"{tag:<22} {s['ok']:>3} {s['ambiguous']:>4} {s['median_error_m'] * 100:9.2f} "
                  f"{s['p90_error_m'] * 100:7.2f} {s['max_error_m'] * 100:7.1f} "
                  f"{s['max_error_ok_m'] * 100:9.1f} {s['over_30cm_ok']:>7} "
                  f"{s['median_elapsed_ms']:6.0f}", flush=True)
    print()
    print("# other rooms, seed 77 (ok > 30 cm counts the captures reported ok that are wrong)")
    rooms = {
        "5x4x2.8, base at ceiling centre": scene.replace(
            room=Room(size_m=(5.0, 4.0, 2.8), reflection=scene.room.reflection),
            base_position_m=(2.5, 2.0, 2.75), base_axis=(0.0, 0.0, -1.0)),
        "6x3.5x3.2, base in a corner": scene.replace(
            room=Room(size_m=(6.0, 3.5, 3.2), reflection=(0.9, 0.9, 0.95, 0.9, 0.8, 1.0)),
            base_position_m=(0.1, 0.1, 3.1), base_axis=(0.6, 0.6, -0.5)),
    }
    for rname, rscene in rooms.items():
        rloc = Locator(rscene)
        for name, perturb in (("clean", None), ("mismatch", MISMATCH)):
            ev = evaluate(rscene, make_set(rscene, 20, seed=77, perturb=perturb), locator=rloc)
            s = summary(ev)
            print(f"{rname}, {name}: ok {s['ok']}, ambiguous {s['ambiguous']}, median "
                  f"{s['median_error_m'] * 100:.2f} cm, max among ok "
                  f"{s['max_error_ok_m'] * 100:.1f} cm, ok > 30 cm {s['over_30cm_ok']}, "
                  f"{s['median_elapsed_ms']:.0f} ms", flush=True)
    print()
    print("# pooled over the held-out sets")
    for name, rows in pooled.items():
        e = np.array([r[0] for r in rows])
        ok = np.array([r[1] == "ok" for r in rows])
        e_loc = e[~np.isnan(e)]
        if e_loc.size:
            print(f"{name:<9} captures {len(rows)}, ok {ok.sum()}: median {np.median(e_loc) * 100:.2f} cm,"
                  f" p90 {np.percentile(e_loc, 90) * 100:.2f} cm, ok > 30 cm: "
                  f"{int(np.sum(e[ok] > 0.30))}")


if __name__ == "__main__":
    main()
