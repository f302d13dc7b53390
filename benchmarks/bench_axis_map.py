"""Benchmark of the viewer's "match over orientation" map (issue 11, section 4).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_axis_map.py > benchmarks/results/axis_map.txt

On a capture from :mod:`workbench.testing.foreign` (the paper's office, SNR
30 dB, the receiver axis tilted 20 degrees), located with ``axis_spread_deg =
30``, medians over repeats of:

* the map at the estimate, 41 x 41 axes (``orientation_map``, one vectorised
  call of the scorer per 2048 axes);
* the same axes scored one ``Locator.score`` call at a time (the slow
  reference of the tests; the baseline of the ratio, in the same run);
* the map's figure (``axis_map_figure`` and its rendering to RGB);
* the capture's locate, for scale.

The budget: map and figure together well under the viewer's 1 s redraw
interval of a live source, and small against the locate that precedes them.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_ms  # noqa: E402

from workbench.app import state  # noqa: E402
from workbench.app.figures import to_rgb  # noqa: E402
from workbench.app.orientation import axis_map_figure, map_marks  # noqa: E402
from workbench.match import Locator  # noqa: E402
from workbench.match.axis_map import orientation_map  # noqa: E402
from workbench.physics.orientation import angle_deg  # noqa: E402
from workbench.scene import load_scene  # noqa: E402
from workbench.testing import foreign  # noqa: E402


def main() -> int:
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    print(f"# python benchmarks/bench_axis_map.py   (run {time.strftime('%Y-%m-%dT%H:%MZ', time.gmtime())}"
          f" at {rev}; {platform.machine()}, {os.cpu_count()} cores; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')})")
    office = load_scene("dijk2003-office")
    rng = np.random.default_rng(3111)
    axis = foreign.tilted(office.receiver_axis, 20.0, rng)
    cap = foreign.World.from_scene(office).capture(np.array([2.2, 3.1, 1.3]), axis=axis,
                                                    snr_db=30.0, seed=7)
    loc = Locator(office.replace(receiver_axis_spread_deg=30.0))
    res = loc.locate(cap)
    print(f"capture: foreign simulator, axis tilted 20 deg; locate: {res.status}, position error "
          f"{np.linalg.norm(res.position_m - cap.position_m) * 100:.2f} cm, axis error "
          f"{angle_deg(res.axis, axis):.2f} deg; window {res.context.s.size} samples")
    amap = orientation_map(loc, res)
    axes = amap.axes().reshape(-1, 3)
    print(f"map: {amap.values.shape[0]} x {amap.values.shape[1]} = {len(axes)} axes, "
          f"{amap.step_deg:.2f} deg apart; best axis {angle_deg(amap.best_axis(), axis):.2f} deg "
          "from the truth")
    t_map = median_ms(lambda: orientation_map(loc, res), repeat=11)
    t_loop = median_ms(lambda: [loc.score(res, res.position_m, receiver_axis=v) for v in axes],
                       repeat=3, warmup=1)
    values, vmin, vmax, legend = state.scale_values(amap.values.reshape(-1), "rank")
    marks = map_marks(amap, estimate=res.axis, error_deg=res.axis_error_deg,
                      prior_spread_deg=30.0, truth=axis)
    t_fig = median_ms(lambda: to_rgb(axis_map_figure(amap, values, vmin=vmin, vmax=vmax,
                                                     scale_label=legend, marks=marks)),
                      repeat=11)
    t_loc = median_ms(lambda: loc.locate(cap), repeat=5, warmup=1)
    print(f"orientation_map (vectorised)      median {t_map[0]:8.1f} ms   p90 {t_map[1]:8.1f} ms")
    print(f"Locator.score per axis (loop)     median {t_loop[0]:8.1f} ms   p90 {t_loop[1]:8.1f} ms"
          f"   ratio loop / vectorised {t_loop[0] / t_map[0]:.1f}")
    print(f"map figure (matplotlib, to RGB)   median {t_fig[0]:8.1f} ms   p90 {t_fig[1]:8.1f} ms")
    print(f"locate of the capture (spread 30) median {t_loc[0]:8.1f} ms   p90 {t_loc[1]:8.1f} ms"
          f"   map + figure / locate {(t_map[0] + t_fig[0]) / t_loc[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
