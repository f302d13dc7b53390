"""Tracking with and without online refinement of the room, on the foreign walk.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_track_refine.py --seed S [--seed S ...]
        [--captures 200] [--every 10] [--window 24]

The walk of ``benchmarks/bench_track.py`` (issue 12): a receiver walking at about
0.8 m/s through issue 10's mismatched office (21.5 C against the scene's 20 C, 35 % RH
against 50 %, room 3.74 x 7.69 x 2.975 against 3.73 x 7.70 x 2.97 m, floor Gamma 0.7
against 0.9, transmitter 40.4 kHz, receiver Q 10), receiver axis tilted about 4 deg,
SNR 24 dB, sampling 0-200 us after emission, 10 Hz, synthesised by the foreign
simulator (pyroomacoustics' image sources). The same captures are tracked twice in
the same run, as ``workbench locate --track`` and ``workbench locate --track
--refine-room`` do on a recording (:func:`workbench.commands._tracking.tracked_rows`):

* **tracked**: the stated scene throughout;
* **tracked + refine**: every tracked ``ok`` capture is offered to an
  :class:`~workbench.study.online.OnlineCalibrator`; every ``--every`` good captures
  it refits its window at once (a recording's refit runs before the next capture) and
  an accepted fit's scene measures the later captures (the tracker keeps its track).

Reported per run: ok count, median and p90 (every capture not ``ok`` a miss), ``ok``
beyond 30 cm, over the whole walk and over the captures tracked with a revision >= 1
(the same captures of both runs); each accepted revision's parameters against the
truth with their 1-sigma; the refits' CPU time (``time.process_time``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from bench_calibrate_online import parameter_lines
from bench_track_live import walk_captures

from workbench.commands._tracking import measurer_for
from workbench.match import Locator
from workbench.study.fitparams import stated_value
from workbench.study.objective import CalCapture
from workbench.study.online import OnlineCalibrator, OnlineOptions
from workbench.testing import foreign
from workbench.track import Tracker, TrackOptions


def stats(name: str, err: np.ndarray, ok: np.ndarray) -> str:
    e_miss = np.where(ok, err, np.inf)
    e_ok = err[ok]
    if not len(err):
        return f"{name:<34} (no captures)"
    return (f"{name:<34} ok {int(ok.sum()):>3}/{len(ok)}  median "
            f"{np.percentile(e_miss, 50, method='higher') * 100:6.2f} cm  p90 "
            f"{np.percentile(e_miss, 90, method='higher') * 100:7.2f} cm  ok>30cm "
            f"{int(np.sum(e_ok > 0.30)):>2}")


def run(seed: int, n: int, every: int, window: int) -> None:
    scene, path, caps = walk_captures(seed, n)  # bench_track.py's walk, the same captures
    truth = foreign.mismatched_office(scene).as_scene(scene)
    loc = Locator(scene)
    loc.locate(caps[0].samples, t0_s=caps[0].t0_s)  # compile
    load0 = os.getloadavg()[0]
    plain = Tracker(measurer_for(loc), TrackOptions(rate_hz=10.0))
    refined = Tracker(measurer_for(loc), TrackOptions(rate_hz=10.0))
    cal = OnlineCalibrator(scene, OnlineOptions(every=every, window=window))
    err = {"plain": [], "refine": []}
    ok = {"plain": [], "refine": []}
    rev: list[int] = []
    cpu_track = {"plain": [], "refine": []}
    refits = []
    used_rev = 0
    for k, (c, x) in enumerate(zip(caps, path, strict=True)):
        for name, tr in (("plain", plain), ("refine", refined)):
            if name == "refine" and cal.revision != used_rev:  # a new revision measures
                used_rev = cal.revision
                tr.measurer = measurer_for(Locator(cal.scene_now, loc.options))
            t = time.process_time()
            u = tr.update(c, seq=k)
            cpu_track[name].append(time.process_time() - t)
            err[name].append(np.inf if u.position_m is None
                             else float(np.linalg.norm(u.position_m - x)))
            ok[name].append(u.status == "ok")
            if name == "refine":
                rev.append(cal.revision)
                cal.add(CalCapture(samples=c.samples, t0_s=c.t0_s, seq=k), u)
        if cal.due():
            t = time.process_time()
            f = cal.refit()
            cpu = time.process_time() - t
            assert f is not None
            refits.append((k, f, cpu))
            what = f"revision {f.revision}" if f.accepted else f"not accepted: {f.reason}"
            print(f"refit after capture {k}: {what}; {len(f.used)} used, {len(f.rejected)} "
                  f"rejected; chi2/sample stated {f.chi2_stated:.3f}, previous "
                  f"{f.chi2_previous:.3f}, fitted {f.chi2_after:.3f}; {cpu:.1f} s CPU", flush=True)
            for line in parameter_lines(f, truth):
                print(line, flush=True)
    walked = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    print(f"# walk seed {seed}: {n} captures at 10 Hz, {walked:.1f} m; load average "
          f"{load0:.1f} -> {os.getloadavg()[0]:.1f}")
    r = np.array(rev)
    later = r >= 1
    for name, label in (("plain", "tracked (stated scene)"), ("refine", "tracked + refine-room")):
        e, o = np.array(err[name]), np.array(ok[name])
        print(stats(label + ", whole walk", e, o))
    for name, label in (("plain", "tracked (stated scene)"), ("refine", "tracked + refine-room")):
        e, o = np.array(err[name]), np.array(ok[name])
        print(stats(label + f", revision >= 1 ({int(later.sum())})", e[later], o[later]))
    cpus = [c for _, _, c in refits]
    if cpus:
        print(f"refits: {len(cpus)} ({sum(f.accepted for _, f, _ in refits)} accepted), CPU "
              f"median {np.median(cpus):.1f} s, first {cpus[0]:.1f} s, max {max(cpus):.1f} s; "
              f"tracking CPU per capture median {np.median(cpu_track['plain']) * 1e3:.1f} ms "
              f"(stated) / {np.median(cpu_track['refine']) * 1e3:.1f} ms (refined); refit "
              f"amortised over {every} captures {np.median(cpus) / every * 1e3:.0f} ms", flush=True)
    cur = cal.current
    if cur is not None:
        print(f"last accepted revision {cur.revision}:")
        for p in cur.stated_values:
            tv = stated_value(truth, p)
            s = "undetermined, as stated" if p in cur.undetermined else f"+- {cur.sigma[p]:.4f}"
            print(f"    {p:22s} {cur.values[p]:9.4f} {s}  truth {tv:9.4f}  error "
                  f"{cur.values[p] - tv:+8.4f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, action="append")
    ap.add_argument("--captures", type=int, default=200)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--window", type=int, default=24)
    a = ap.parse_args()
    print(f"# tracking with online refinement ({os.cpu_count()} cores, NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')}); foreign simulator, mismatched "
          f"office; refit every {a.every} good captures, window {a.window}")
    for s in a.seed or [1204]:
        run(s, a.captures, a.every, a.window)
    return 0


if __name__ == "__main__":
    sys.exit(main())
