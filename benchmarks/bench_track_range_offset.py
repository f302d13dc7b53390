"""Why the online range scale recovers only part of the range bias (issue 12): profiles.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_track_range_offset.py --seed S [--seed S ...]
        [--every 4] [--cache DIR]

The walk of ``bench_track.py`` (foreign simulator, the mismatched office). For every
``every``-th capture, the capture's fit (chi^2 per sample at full rate, the tracker's
window) summed over the captures, ``sum k_eff chi^2``, on a grid of

* a sound-speed scale s (relative to the scene's stated speed; the truth's air is
  +0.26 %), and
* a common time offset delta (the capture's sampling start moved by delta: every arrival
  delta later, every range c delta longer; the transducers' resonance and Q, 40.4 kHz /
  Q 10 against 40 kHz / Q 12, shift the matched filter's group delay, a fixed time, not
  a scale),

in three ways: ``held``, at the true position (what an estimator with the positions known
would see); ``free``, the position polished at each (s, delta) from the truth scaled about
the base station and moved radially by c delta (what the range scale sees: the positions are
free); ``free, from the fix``, the same from the tracker's own fix. The grid's minimum and
the profile along s at delta = 0 are printed. A flat valley along a line in (s, delta) says
the pair is not identified by the captures.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from bench_track import cached_walk  # noqa: E402

from workbench.match import Locator  # noqa: E402
from workbench.match.polish import polish  # noqa: E402
from workbench.match.refine import ModeFit, with_chi2  # noqa: E402
from workbench.track import Tracker, TrackOptions  # noqa: E402
from workbench.track.measure import LocatorMeasurer  # noqa: E402

SCALES = np.array([-0.1, 0.0, 0.1, 0.15, 0.2, 0.26, 0.3, 0.4]) * 1e-2
OFFSETS = np.arange(-30.0, 30.1, 5.0) * 1e-6


def shifted(cap, delta: float):
    return SimpleNamespace(samples=cap.samples, t0_s=cap.t0_s + delta,
                           sample_rate_hz=cap.sample_rate_hz)


def grid(m: LocatorMeasurer, cap, x_start: np.ndarray, *, free: bool) -> np.ndarray:
    """(len(SCALES), len(OFFSETS)) k_eff chi^2 of one capture."""
    base = m.base_position()
    out = np.full((len(SCALES), len(OFFSETS)), np.nan)
    for j, dl in enumerate(OFFSETS):
        ev = m.prepare(shifted(cap, float(dl)))
        if ev.status != "ok":
            continue
        prep = ev.handle
        problem = dataclasses.replace(m._problem(prep, x_start, 0.05), estimate_speed=False)
        sch = problem.schedule
        c0 = problem.model.speed_m_s
        fits = []
        for s in SCALES:
            c = (1.0 + s) * c0
            x = np.asarray(x_start, float)
            if free:
                u = (x - base) / np.linalg.norm(x - base)
                x0 = base + (1.0 + s) * (x - base) + c * dl * u
                fits.append(polish(problem, prep.ctx_coarse, ModeFit(x0, c, 0.0),
                                   step_m=sch.polish_step_m, reach_m=sch.polish_reach_m))
            else:
                fits.append(ModeFit(x, c, 0.0))
        chi = np.array([f.chi2 for f in with_chi2(problem, prep.ctx, fits)])
        out[:, j] = ev.k_eff * chi
    return out


def show(label: str, tot: np.ndarray, n: int) -> None:
    i, j = np.unravel_index(np.nanargmin(tot), tot.shape)
    print(f"## {label}: {n} captures; minimum at scale {SCALES[i] * 100:+.2f} %, offset "
          f"{OFFSETS[j] * 1e6:+.0f} us, sum k_eff chi^2 {np.nanmin(tot):.0f}; the range correction there "
          f"at 5.2 m: {(SCALES[i] * 5.2 + 343.0 * OFFSETS[j]) * 100:+.2f} cm")
    print("   (sum k_eff chi^2 - its minimum; rows: scale %, columns: offset us)")
    print("   scale\\us " + " ".join(f"{o * 1e6:+6.0f}" for o in OFFSETS))
    for k, s in enumerate(SCALES):
        print(f"   {s * 100:+6.2f}   " + " ".join(f"{v:6.0f}" for v in tot[k] - np.nanmin(tot)))
    j0 = int(np.argmin(np.abs(OFFSETS)))
    prof = tot[:, j0]
    print(f"   offset 0: best scale {SCALES[int(np.nanargmin(prof))] * 100:+.2f} %; with the offset "
          f"free (min over offsets): best scale {SCALES[int(np.nanargmin(np.nanmin(tot, 1)))] * 100:+.2f} %")


def run(seed: int, a: argparse.Namespace) -> None:
    scene, path, caps = cached_walk(seed, a.n, a.cache)
    t = time.process_time()
    m = LocatorMeasurer(Locator(scene))
    tr = Tracker(m, TrackOptions(rate_hz=10.0))
    ups = [tr.update(c, seq=k) for k, c in enumerate(caps)]
    best = dict(tr.best_history)
    fix = {}
    for u in ups:
        h = best.get(u.seq)
        if h is not None and u.status == "ok":
            for st in h.history:
                if st.seq == u.seq and st.z is not None:
                    fix[u.seq] = np.asarray(st.z, float)
    sel = [k for k in range(0, a.n, a.every) if k in fix]
    print(f"# walk seed {seed}: {len(sel)} of {a.n} captures (every {a.every}th, the tracker's ok "
          f"ones); load average {os.getloadavg()[0]:.1f}", flush=True)
    m2 = LocatorMeasurer(Locator(scene))
    tot = {"held at the truth": 0.0, "free, from the truth": 0.0, "free, from the tracker's fix": 0.0}
    for k in sel:
        tot["held at the truth"] = tot["held at the truth"] + grid(m2, caps[k], path[k], free=False)
        tot["free, from the truth"] = tot["free, from the truth"] + grid(m2, caps[k], path[k], free=True)
        tot["free, from the tracker's fix"] = tot["free, from the tracker's fix"] \
            + grid(m2, caps[k], fix[k], free=True)
    for label, v in tot.items():
        show(label, np.asarray(v), len(sel))
    print(f"# cpu {time.process_time() - t:.0f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, action="append", required=True)
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--cache", help="a directory of synthesised walks (bench_track.py --cache)")
    a = ap.parse_args()
    print(f"# range scale and offset profiles; NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')}")
    for s in a.seed:
        run(s, a)


if __name__ == "__main__":
    main()
