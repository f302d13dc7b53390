"""Mirror ambiguity in other rooms, before and after the general mirror search (issue 14, item 17).

    python benchmarks/bench_locate_mirrors.py [--n 20] [--seed 77]

"before": the mirror search of vertical mid-planes only, whatever the base
station's axis (``RefineSchedule(mirror_diagonals=False, mirror_axis_deg=180)``);
"after": the default (mid-planes and the 45-degree planes through a vertical
edge of the room that turn the base station's axis by at most 10 degrees).
Both in the same process on the same captures (``make_set``, ``n`` positions,
seed 77, exact model and the model mismatch). Per room and variant: ok,
ambiguous, the median error of the estimate, "ok > 30 cm" (reported ok but
wrong), "miss" (an ambiguous result none of whose positions is within 10 cm of
the truth: what issue 14 found), and the median time. Where a capture's mirror
planes are the same for both variants (the code path is then the same), the
"before" result is the "after" one, not computed twice.

Rooms: the two other rooms of ``bench_locate.py``, the issue's 6 x 5 x 3 m room
with the base station in a corner at (0.1, 0.1, 2.95) (axis into the room,
receiver facing up), a square 5 x 5 x 3 m room with the base station in a
corner (its diagonal is an exact symmetry plane) and, as a control, the paper's
office (no mirror).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from workbench.match import LocateOptions, Locator
from workbench.match.evaluate import MISMATCH, make_set
from workbench.match.modes import mirror_planes
from workbench.match.schedule import RefineSchedule
from workbench.scene import Room, Scene, load_scene


def rooms(office: Scene) -> dict[str, Scene]:
    return {
        "5x4x2.8, base at ceiling centre": office.replace(
            room=Room(size_m=(5.0, 4.0, 2.8), reflection=office.room.reflection),
            base_position_m=(2.5, 2.0, 2.75), base_axis=(0.0, 0.0, -1.0)),
        "6x3.5x3.2, base in a corner": office.replace(
            room=Room(size_m=(6.0, 3.5, 3.2), reflection=(0.9, 0.9, 0.95, 0.9, 0.8, 1.0)),
            base_position_m=(0.1, 0.1, 3.1), base_axis=(0.6, 0.6, -0.5)),
        "6x5x3, corner (issue 14), rx up": office.replace(
            room=Room(size_m=(6.0, 5.0, 3.0), reflection=office.room.reflection),
            base_position_m=(0.1, 0.1, 2.95), base_axis=(0.6, 0.6, -0.5),
            receiver_axis=(0.0, 0.0, 1.0)),
        "5x5x3, corner, rx up": office.replace(
            room=Room(size_m=(5.0, 5.0, 3.0), reflection=office.room.reflection),
            base_position_m=(0.1, 0.1, 2.95), base_axis=(0.6, 0.6, -0.5),
            receiver_axis=(0.0, 0.0, 1.0)),
        "office (control)": office,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--seed", type=int, default=77)
    args = ap.parse_args()
    office = load_scene("dijk2003-office")
    before = LocateOptions(schedule=RefineSchedule(mirror_diagonals=False, mirror_axis_deg=180.0))
    print(f"# mirror search before / after ({os.cpu_count()} cores), {args.n} positions, "
          f"seed {args.seed}")
    print(f"{'room':<34} {'set':<8} {'variant':<6} {'ok':>3} {'amb':>4} {'median_cm':>9} "
          f"{'ok>30cm':>7} {'miss':>4} {'ms':>6}")
    for rname, scene in rooms(office).items():
        locs = {"before": Locator(scene, before), "after": Locator(scene)}
        for sname, perturb in (("clean", None), ("mismatch", MISMATCH)):
            caps = make_set(scene, args.n, seed=args.seed, perturb=perturb)
            after = [locs["after"].locate(c.samples) for c in caps]
            results = {"before": [r if _same_mirrors(scene, r.d_los_m, before.schedule)
                                  else locs["before"].locate(c.samples)
                                  for r, c in zip(after, caps, strict=True)],
                       "after": after}
            for vname in locs:
                st, err, over, miss, ms = [], [], 0, 0, []
                for r, c in zip(results[vname], caps, strict=True):
                    st.append(r.status)
                    ms.append(r.timings_s["total"] * 1e3)
                    if r.position_m is None:
                        continue
                    e = float(np.linalg.norm(r.position_m - c.truth_m))
                    err.append(e)
                    over += r.status == "ok" and e > 0.30
                    best = min(float(np.linalg.norm(a - c.truth_m))
                               for a in [r.position_m, *r.alternatives_m])
                    miss += r.status == "ambiguous" and best > 0.10
                print(f"{rname:<34} {sname:<8} {vname:<6} {st.count('ok'):>3} "
                      f"{st.count('ambiguous'):>4} {np.median(err) * 100:9.2f} {over:>7} "
                      f"{miss:>4} {np.median(ms):6.0f}", flush=True)


def _same_mirrors(scene: Scene, d_los: float | None, old: RefineSchedule) -> bool:
    """Whether both variants search the same mirror planes for a capture at d_LoS."""
    if d_los is None:
        return True
    new = RefineSchedule()
    base, room = np.asarray(scene.base_position_m), np.asarray(scene.room.size_m)
    near = new.near_steps * new.scan_grid_step_rad * d_los
    a = mirror_planes(base, room, near_m=near, base_axis=np.asarray(scene.base_axis),
                      max_axis_deg=new.mirror_axis_deg, diagonals=True)
    b = mirror_planes(base, room, near_m=near, base_axis=np.asarray(scene.base_axis),
                      max_axis_deg=old.mirror_axis_deg, diagonals=old.mirror_diagonals)
    return len(a) == len(b) and all(x.same_as(y) for x, y in zip(a, b, strict=True))


if __name__ == "__main__":
    main()
