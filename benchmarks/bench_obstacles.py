"""Benchmark: the grid stage's ray call with three obstacles against the empty room.

    python benchmarks/bench_obstacles.py

The locator's grid stage evaluates ``RayModel.rays`` for every candidate of the
paper's sphere grid (0.017 rad) about the base station, in chunks of 4096. Here
the same call on the shipped office, empty and furnished (a table and a shelf as
boxes, a cabinet as an STL mesh: dijk2003-office-furnished), and the furnished
office plus a person mesh (128 triangles), interleaved in one run: medians of
repeated calls. Also the model build for the grid's region (done once per
capture) and one whole ``Locator.locate`` of a synthetic capture with its grid
stage time. Target (issue 13): furnished within 2x of empty.

The machine this runs on may be shared: the ray calls are timed with numba's
default thread count and again with one thread (less sensitive to other
processes' load); the ratio against the empty room, measured in the same
rounds, is the figure to read.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numba
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from workbench.match import Locator  # noqa: E402
from workbench.match.candidates import sphere_grid  # noqa: E402
from workbench.physics.rays import RayModel  # noqa: E402
from workbench.physics.synth import synthesise_capture  # noqa: E402
from workbench.scene import load_scene, person_obstacle  # noqa: E402

RX = np.array([2.60, 1.70, 1.27])  # the paper's Fig. 2 position, 2.88 m from the base station


def grid_rays(model: RayModel, x: np.ndarray, chunk: int = 4096) -> float:
    s = 0.0
    for i in range(0, x.shape[0], chunk):
        s += float(model.rays(x[i:i + chunk]).amplitude[0, 0])
    return s


def main() -> None:
    empty = load_scene("dijk2003-office")
    furnished = load_scene("dijk2003-office-furnished")
    person = furnished.with_obstacles(person_obstacle(1.8, 2.6))
    scenes = {"empty": empty, "furnished (3 obstacles)": furnished, "furnished + person": person}
    s = np.asarray(empty.base_position_m)
    grid = sphere_grid(s, float(np.linalg.norm(RX - s)), empty.room.size_m, step_rad=0.017)
    x = grid.positions
    lo = np.maximum(x.min(axis=0) - 0.3, 0.0)
    hi = np.minimum(x.max(axis=0) + 0.3, empty.room.size_m)
    models = {k: RayModel.build(sc, max_distance=15.0, region=(lo, hi)) for k, sc in scenes.items()}
    print(f"# workbench obstacles benchmark: {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, python {platform.python_version()}, numpy {np.__version__}")
    print(f"# paper's grid about the base station, radius {np.linalg.norm(RX - s):.2f} m: "
          f"{len(x)} candidates; rays within 15 m, chunks of 4096 (as the grid stage)")
    for k, m in models.items():
        n_c = len(m.copies) if m.copies is not None else 0
        n_r = m.n_sources - m.n_images
        print(f"#   {k:<24}: {m.n_images} wall images + {n_r} obstacle reflectors, "
              f"{n_c} obstacle copies to test ({n_c / m.n_images:.2f} per image)")
    for m in models.values():  # compile and warm up
        grid_rays(m, x)
    n_threads = numba.get_num_threads()
    for threads in (n_threads, 1):
        numba.set_num_threads(threads)
        times: dict[str, list[float]] = {k: [] for k in models}
        builds: dict[str, list[float]] = {k: [] for k in models}
        for _ in range(15):  # interleaved: every round times each scene once
            for k, m in models.items():
                t = time.perf_counter()
                grid_rays(m, x)
                times[k].append((time.perf_counter() - t) * 1e3)
                t = time.perf_counter()
                RayModel.build(scenes[k], max_distance=15.0, region=(lo, hi))
                builds[k].append((time.perf_counter() - t) * 1e3)
        base = float(np.median(times["empty"]))
        for k in models:
            med = float(np.median(times[k]))
            print(f"grid-stage rays, {threads} thread(s), {k:<24}: median {med:7.2f} ms  (p90 "
                  f"{np.percentile(times[k], 90):7.2f})  {med / base:5.2f} x empty   "
                  f"build {np.median(builds[k]):5.2f} ms")
    numba.set_num_threads(n_threads)
    # whole locate of one capture, interleaved
    locs = {k: Locator(sc) for k, sc in scenes.items() if k != "furnished + person"}
    caps = {k: synthesise_capture(scenes[k], RX, snr_db=30, rng=1) for k in locs}
    for k, loc in locs.items():
        loc.locate(caps[k])
    lt: dict[str, list[float]] = {k: [] for k in locs}
    gt: dict[str, list[float]] = {k: [] for k in locs}
    err: dict[str, float] = {}
    for _ in range(7):
        for k, loc in locs.items():
            t = time.perf_counter()
            r = loc.locate(caps[k])
            lt[k].append((time.perf_counter() - t) * 1e3)
            gt[k].append(r.timings_s.get("grid", float("nan")) * 1e3)
            err[k] = float(np.linalg.norm(r.position_m - RX)) if r.position_m is not None else \
                float("nan")
    b = float(np.median(lt["empty"]))
    for k in locs:
        print(f"locate one capture, {k:<21}: median {np.median(lt[k]):7.2f} ms  "
              f"({np.median(lt[k]) / b:4.2f} x empty), grid stage {np.median(gt[k]):6.2f} ms, "
              f"error {err[k] * 100:.2f} cm")


if __name__ == "__main__":
    main()
