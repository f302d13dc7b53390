"""Tracking with a self-calibrated scene (issue 12's "the two together"): plain against calibrated.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_track_calibrated.py --seed S [--seed S ...]
        [--n 200] [--max-captures 80] [--fit NAME ...] [--cache DIR] [--no-truth-scene]

The walk of ``bench_track.py`` (``cached_walk``: the foreign simulator's mismatched
office, 21.5 C against the scene's 20 C, room 3.74 x 7.69 x 2.975 against 3.73 x 7.70 x
2.97 m, floor Gamma 0.7 against 0.9, transmitter resonance 40.4 kHz, receiver Q 10,
receiver axis tilted about 4 deg, SNR 24 dB, 200 captures at 10 Hz). In the same run, on
the same captures:

* **plain**: ``workbench locate --track`` with the scene as stated;
* **calibrated**: ``workbench locate --track --self-calibrate``
  (:func:`workbench.track.calibrated.track_calibrated`'s two stages: self-calibration
  from the walk's own captures, no annotations, then the track with the fitted scene);
* **true parameters** (reference, unless ``--no-truth-scene``): the track with the
  world's room-wide parameters written as the scene (``World.as_scene``), what a perfect
  calibration would give.

Each also smoothed (``--smooth``). Per line: ok, median and p90 counting every capture that
is not ``ok`` as a miss, ``ok`` beyond 30 cm, CPU ms per tracked capture (process time,
NUMBA_NUM_THREADS=1), and for the calibration its CPU seconds and the fitted parameters
against the world's truth. Seeds: 12 and 1302 were dev walks (looked at); 4101-4103 held
out for this benchmark.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from bench_track import cached_walk, timed_update  # noqa: E402

from workbench.match import Locator  # noqa: E402
from workbench.scene_io import scene_to_toml  # noqa: E402
from workbench.testing import foreign  # noqa: E402
from workbench.track import Tracker, TrackOptions, smooth  # noqa: E402
from workbench.track.calibrated import self_calibrate  # noqa: E402
from workbench.track.measure import LocatorMeasurer  # noqa: E402

#: the world's room-wide truth (foreign.mismatched_office), for the fitted values' errors
TRUTH = {"temperature_c": 21.5, "room.size_m.x": 3.74, "room.size_m.y": 7.69,
         "room.size_m.z": 2.975, "room.reflection.z0": 0.7,
         "transducers.transmitter.center_hz": 40400.0, "transducers.receiver.q": 10.0}


def stats(name: str, err: np.ndarray, status: list[str], cpu: np.ndarray | None = None) -> str:
    ok = np.array([s == "ok" for s in status])
    e_miss = np.where(ok & np.isfinite(err), err, np.inf)  # not ok: a miss
    e_ok = err[ok]
    return (f"{name:<26} ok {ok.sum():>3}/{len(ok)}  amb {status.count('ambiguous'):>3}  "
            f"coast {status.count('coasted'):>3}  median "
            f"{np.percentile(e_miss, 50, method='higher') * 100:6.2f} cm  p90 "
            f"{np.percentile(e_miss, 90, method='higher') * 100:7.2f} cm  max ok "
            f"{(e_ok.max() if e_ok.size else float('nan')) * 100:6.1f} cm  ok>30cm "
            f"{int(np.sum(e_ok > 0.30)):>2}"
            + ("" if cpu is None else f"  cpu ms/capture p50 {np.median(cpu):5.1f} mean "
               f"{cpu.mean():5.1f}"))


def track(scene, caps, path) -> tuple[Tracker, np.ndarray, list[str], np.ndarray]:
    tracker = Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(rate_hz=10.0))
    err, st, cpu, ms = [], [], [], []  # bench_track's timed update (its wall ms unused here)
    for k, (c, x) in enumerate(zip(caps, path, strict=True)):
        timed_update(tracker, c, k, x, ms, cpu, st, err)
    return tracker, np.array(err), st, np.array(cpu)


def report(name: str, scene, caps, path) -> None:
    tracker, err, st, cpu = track(scene, caps, path)
    print(stats(name, err, st, cpu))
    sm = smooth(tracker)
    print(stats("  + smoothed", np.array([np.nan if u.position_m is None else
                                           np.linalg.norm(u.position_m - x)
                                           for u, x in zip(sm, path, strict=True)]),
                [u.status for u in sm]), flush=True)


def run(seed: int, n: int, max_captures: int, fit: list[str] | None, cache: str | None,
        truth_scene: bool, save: str | None = None) -> None:
    scene, path, caps = cached_walk(seed, n, cache)
    Locator(scene).locate(caps[0].samples, t0_s=caps[0].t0_s)  # compile before timing
    load0 = os.getloadavg()[0]
    walked = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    print(f"# walk seed {seed}: {n} captures at 10 Hz, {walked:.1f} m; load average {load0:.1f}",
          flush=True)
    report("plain --track", scene, caps, path)
    t, tc = time.perf_counter(), time.process_time()
    fitted, res, err = self_calibrate(scene, caps, fit=fit, max_captures=max_captures)
    wall, cpu = time.perf_counter() - t, time.process_time() - tc
    if res is not None and save is not None:  # kept before anything else can fail
        os.makedirs(save, exist_ok=True)
        with open(os.path.join(save, f"fitted-{seed}.toml"), "w", encoding="utf-8") as fh:
            fh.write(scene_to_toml(fitted, header=res.header()))
    if res is None:
        print(f"self-calibration FAILED ({err}): tracked with the stated scene; {cpu:.0f} s CPU")
    else:
        print(f"self-calibration: {len(res.used)} captures used, chi2/sample {res.chi2_before:.3f}"
              f" -> {res.chi2_after:.3f}; {wall:.0f} s wall, {cpu:.0f} s CPU; load average "
              f"now {os.getloadavg()[0]:.1f}")
        for name, v in res.values.items():
            if name not in TRUTH and name not in res.undetermined:
                continue
            truth = TRUTH.get(name)
            s = res.sigma.get(name, float("nan"))
            print(f"  {name:<36} stated {res.stated_values[name]:10.4f}  fitted {v:10.4f} +- "
                  f"{s:8.4f}" + ("" if truth is None else f"  truth {truth:10.4f}  error "
                                 f"{v - truth:+9.4f}")
                  + ("  (undetermined: left as stated)" if name in res.undetermined else ""))
    report("--track --self-calibrate", fitted, caps, path)
    if truth_scene:
        report("true parameters (ref.)", foreign.mismatched_office(scene).as_scene(scene), caps,
               path)
    print(f"# load average at the end {os.getloadavg()[0]:.1f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, action="append", required=True)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--max-captures", type=int, default=80)
    ap.add_argument("--fit", nargs="+", default=None)
    ap.add_argument("--cache", help="a directory to keep the synthesised walks in")
    ap.add_argument("--no-truth-scene", action="store_true")
    ap.add_argument("--save", metavar="DIR", help="write each walk's fitted scene to DIR")
    a = ap.parse_args()
    try:
        code = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=False).stdout.strip()
    except OSError:
        code = "?"
    print(f"# tracking with a self-calibrated scene ({os.cpu_count()} cores, NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')}, code {code}); foreign simulator, "
          f"mismatched office")
    for s in a.seed:
        run(s, a.n, a.max_captures, a.fit, a.cache, not a.no_truth_scene, a.save)


if __name__ == "__main__":
    main()
