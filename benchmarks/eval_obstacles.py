"""Accuracy of the (unchanged) locator in non-empty rooms, on our own synthetic captures.

    python benchmarks/eval_obstacles.py [N] [SEED] [SET ...]

Two sets of N captures (default 20, seed 1313) at uniform random positions
(heights 1.0-1.6 m, outside every obstacle; SNR 24-30 dB; unknown gain), as
``workbench evaluate`` draws them:

- furnished: dijk2003-office-furnished, the furniture known to the locator
  (its expected signatures include the occlusions and obstacle reflections);
- unknown-furniture: the same captures (same seed), located with the empty
  office: what the locator does where it cannot be told of the furniture;
- person: the empty office with a person (assets/person.stl) standing at
  (1.8, 2.6) in the world only: the locator does not know of it.

- holder (only when asked): the empty office, poses where the holder's body
  (holder_obstacle, unknown to the locator) blocks the LoS.

Prints status counts, ok fraction, median / p90 / max error of the ok answers
and the number of ok answers beyond 30 cm (issue 13's targets).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from workbench.match import Locator
from workbench.physics.rays import RayModel
from workbench.physics.synth import OVERSAMPLE, oversampled_template, synthesise_capture
from workbench.physics.transducer import ray_waveform
from workbench.scene import Scene, holder_obstacle, load_scene, person_obstacle


def run(name: str, world: Scene, model_scene: Scene, n: int, seed: int, *,
        holder: bool = False) -> None:
    rng = np.random.default_rng(seed)
    model = RayModel.build(world)
    table = oversampled_template(ray_waveform(world), factor=OVERSAMPLE)
    loc = Locator(model_scene)
    size = np.asarray(world.room.size_m)
    errs, stats, los_blocked = [], [], 0
    t0 = time.perf_counter()
    for i in range(n):
        while True:
            x = np.array([rng.uniform(0.2, size[0] - 0.2), rng.uniform(0.2, size[1] - 0.2),
                          rng.uniform(1.0, 1.6)])
            if holder:  # keep only poses where the holder's body blocks the LoS
                w = world.with_obstacles(holder_obstacle(world.base_position_m, x))
                if RayModel.build(w).rays(x[None]).amplitude[0, 0] != 0:
                    continue
            if world.obstacle_at(x) is None:
                break
        w = world.with_obstacles(holder_obstacle(world.base_position_m, x)) if holder else world
        if holder:
            model = RayModel.build(w)
        clear = model.rays(x[None]).amplitude[0, 0] != 0
        los_blocked += int(not clear)
        y = synthesise_capture(w, x, snr_db=float(rng.uniform(24, 30)),
                               headroom=float(rng.uniform(0.2, 0.9)), rng=rng, model=model,
                               table=table)
        r = loc.locate(y, t0_s=0.0)
        e = float(np.linalg.norm(r.position_m - x)) if r.position_m is not None else float("nan")
        errs.append(e)
        stats.append(r.status)
        print(f"{name} {i + 1:3d} truth ({x[0]:.2f}, {x[1]:.2f}, {x[2]:.2f}) los "
              f"{'clear  ' if clear else 'BLOCKED'} {r.status:<10} error {e * 100:8.2f} cm",
              flush=True)
    e = np.array(errs)
    ok = np.array([s == "ok" for s in stats])
    eo = e[ok]
    counts = {s: stats.count(s) for s in sorted(set(stats))}
    print(f"{name}: {n} captures ({los_blocked} with the LoS blocked), statuses {counts}; "
          f"ok {ok.mean():.2f}; ok errors median {np.median(eo) * 100:.2f} cm, p90 "
          f"{np.percentile(eo, 90) * 100:.2f} cm, max {eo.max() * 100:.2f} cm; ok beyond 30 cm: "
          f"{int(np.sum(eo > 0.3))}  ({time.perf_counter() - t0:.0f} s)", flush=True)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 1313
    furnished = load_scene("dijk2003-office-furnished")
    office = load_scene("dijk2003-office")
    sets = sys.argv[3:] or ["furnished", "person"]
    if "furnished" in sets:
        run("furnished", furnished, furnished, n, seed)
    if "unknown-furniture" in sets:
        run("unknown-furniture", furnished, office, n, seed)
    if "holder" in sets:  # the holder's body blocks the LoS, unknown to the locator
        run("holder", office, office, n, seed + 2, holder=True)
    if "person" in sets:
        run("person", office.with_obstacles(person_obstacle(1.8, 2.6)), office, n, seed + 1)


if __name__ == "__main__":
    main()
