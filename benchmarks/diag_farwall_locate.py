"""Does the locator place a walk's captures short in x because the scene's far wall is short?

Issue 10, eighth session (farwall). The captures of a foreign walk located with several
scenes (the sound speed held at the scene's, as self mode's relocation does): the median
position error per axis and in range from the base station, over the captures that are
``ok`` in every scene. Dev walks only (held out: 3801, 3802).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from bench_calibrate import stated_office, synth, true_world, walk  # noqa: E402

from workbench.match import LocateOptions, Locator  # noqa: E402
from workbench.scene import Room  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3506)
    ap.add_argument("--n", type=int, default=80)
    args = ap.parse_args()
    if args.seed in (3801, 3802):
        return 2
    stated = stated_office()
    world = true_world(stated).replace(receiver_axis=stated.receiver_axis)
    size = np.asarray(world.room.size_m)
    pts = walk(200, np.random.default_rng(args.seed), size)
    caps = synth("foreign", true_world(stated), pts, args.seed + 50, True)
    caps = [caps[i] for i in np.unique(np.linspace(0, 199, args.n).round().astype(int))]
    bs = np.asarray(stated.base_position_m)

    def sized(s, lx=None, ly=None):  # type: ignore[no-untyped-def]
        sz = list(s.room.size_m)
        if lx is not None:
            sz[0] = lx
        if ly is not None:
            sz[1] = ly
        return s.replace(room=Room(size_m=tuple(sz), reflection=s.room.reflection))  # type: ignore[arg-type]

    scenes = {
        "true world": world,
        "true world, Lx 3.73": sized(world, 3.73),
        "true world, Lx 3.735": sized(world, 3.735),
        "true world, Lx 3.745": sized(world, 3.745),
        "true world, Ly 7.70": sized(world, ly=7.70),
        "true world, T 21.0": world.with_air(temperature_c=21.0),
        "stated room and transducers, true air": stated.with_air(temperature_c=21.5, humidity_pct=35.0),
    }
    opts = dataclasses.replace(LocateOptions(), off_sphere=False, estimate_speed=False)
    rows = {}
    for name, sc in scenes.items():
        loc = Locator(sc, opts)
        out = []
        for c in caps:
            r = loc.locate(c.samples, t0_s=c.t0_s)
            out.append(None if r.status != "ok" or r.position_m is None else np.asarray(r.position_m))
        rows[name] = out
    ok = [i for i in range(len(caps)) if all(rows[n][i] is not None for n in rows)]
    tr = np.array([caps[i].truth_m for i in ok])
    print(f"load {os.getloadavg()[0]:.1f}; walk {args.seed}: {len(caps)} captures, "
          f"{len(ok)} ok in every scene")
    for name, out in rows.items():
        p = np.array([out[i] for i in ok])
        d = (p - tr) * 1e3
        dr = (np.linalg.norm(p - bs, axis=1) - np.linalg.norm(tr - bs, axis=1)) * 1e3
        print(f"  {name:40s} median error x {np.median(d[:, 0]):+5.1f}  y {np.median(d[:, 1]):+5.1f}  "
              f"z {np.median(d[:, 2]):+5.1f}  range {np.median(dr):+5.1f} mm;  |error| median "
              f"{np.median(np.linalg.norm(d, axis=1)):.1f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
