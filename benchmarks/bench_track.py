"""Benchmark of tracking (issue 12): a receiver walking through the mismatched office.

    python benchmarks/bench_track.py [--quick] [--seed S] [--no-untracked] [--range-scale]

Captures from the foreign simulator (workbench.testing: pyroomacoustics' image
sources, not the project's model): issue 10/12's mismatched office (21.5 C
against the scene's 20 C, 35 % RH against 50 %, room 3.74 x 7.69 x 2.975 against
3.73 x 7.70 x 2.97 m, floor Gamma 0.7 against 0.9, transmitter resonance
40.4 kHz against 40.0, receiver Q 10 against 12), the receiver axis tilted
about 4 deg, SNR 24 dB, sampling 0-200 us after emission, and a walk at about
0.8 m/s sampled at 10 Hz (200 captures). Located untracked (each capture on its
own) and tracked, in the same run, on the same captures; then tracked with
--smooth. Every capture that is not ``ok`` counts as a miss in the p90 (as
issue 12 asks). Seeds: 12 and 1201-1203 were looked at while developing the
tracker (round 1: 12; round 2: all four; round 3: 12, 1201, 1203, 1302 printed
capture by capture); 1301-1303 were held out in round 2, run once for its table (and
looked at since); 1501-1503 were held out in round 3, run once for its table;
1601-1603 were held out in round 4, run once for its table. The
untracked locator runs stage 9 (off the LoS sphere, on main since round 2's end); the
tracker's full searches do not (``LocatorMeasurer.full_off_sphere``). Wall-clock
times on a shared machine are inflated by its load (printed per seed); the CPU
time of the process (``time.process_time``, with NUMBA_NUM_THREADS=1) is what the
capture costs, and both ratios are measured interleaved, capture by capture, in
the same run. ``--no-untracked`` skips the untracked locator (stage 9 makes it
about 25 times the tracker's CPU; for development); ``--range-scale`` tracks with
the online sound-speed scale (``TrackOptions(range_scale=True)``) as well, on the
same captures; ``--no-split`` also tracks with ``TrackOptions(split_m=0)`` (no split of a
track whose fix left its prediction: round 4's tracker), on the same captures. Since
c3f5c00 the split is on by default only with the range scale, so the plain "tracked" line
is the same tracker as "no split" (the flag is kept for round 5's table, measured while the
split was on by default). Seeds 1701-1703 and 1704-1706 were held out in round 5, each set
run once for its table (1703 looked at since). Round 6 (the ridge split rule, on by default
in both modes: ``TrackOptions.split_sigma``, ``split_confirms``): ``--before`` also tracks
with round 5's rule (no split without the range scale; with it, any fix beyond 10 cm splits
and the far twin is reported at once), plain and (with ``--range-scale``) range-scaled, on
the same captures; dev walks 12, 1302, 1701, 1703 were looked at, 4201-4203 held out and run
once. Round 7 (farok: a full search where the track's fits rose clearly two captures in a
row, ``TrackOptions.drift_chi2_ratio``, on by default only with the range scale):
``--no-drift`` also tracks plain with the trigger on (``drift_chi2_ratio=1.5``) and (with
``--range-scale``) range-scaled with it off (the tracker before it), on the same
captures; 4201-4203 had become dev walks (4202 printed capture by capture), 4205-4207 were
held out and run once. Eighth session (trackdef: the accuracy radius, ``TrackOptions.noise_window`` and
``range_sd``): every tracker's line is followed by its radius' honesty over its ``ok``
captures (coverage: the fraction with |e| <= accuracy_m; mean |e|^2 / accuracy_m^2, 1 for a
right RMS radius); ``--radius-before`` also tracks plain and (with ``--range-scale``)
range-scaled with ``noise_window=0, range_sd=0`` (the radius before it), on the same captures.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time

import numpy as np
from bench_track_live import walk_captures

sys.path.insert(0, os.path.dirname(__file__))

from workbench.match import Locator  # noqa: E402
from workbench.track import Tracker, TrackOptions, smooth  # noqa: E402
from workbench.track.measure import LocatorMeasurer  # noqa: E402


def stats(name: str, err: np.ndarray, status: list[str], ms: np.ndarray,
          cpu: np.ndarray | None = None) -> str:
    ok = np.array([s == "ok" for s in status])
    e_miss = np.where(ok, err, np.inf)  # every capture not ok is a miss (inf: p90 inf when
    # more than a tenth are misses; "higher" keeps inf - inf out of the interpolation)
    e_ok = err[ok]
    return (f"{name:<22} ok {ok.sum():>3}/{len(ok)}  amb {status.count('ambiguous'):>3}  "
            f"coast {status.count('coasted'):>3}  median "
            f"{np.percentile(e_miss, 50, method='higher') * 100:6.2f} cm  "
            f"p90 {np.percentile(e_miss, 90, method='higher') * 100:7.2f} cm  max ok "
            f"{(e_ok.max() if e_ok.size else float('nan')) * 100:6.1f} cm  ok>30cm "
            f"{int(np.sum(e_ok > 0.30)):>2}  ms p50 {np.median(ms):6.1f} p90 "
            f"{np.percentile(ms, 90):6.1f} max {ms.max():6.1f} mean {ms.mean():6.1f}"
            + ("" if cpu is None else f"  cpu ms p50 {np.median(cpu):5.1f} mean {cpu.mean():5.1f}"))


def radius(updates, path: np.ndarray) -> str:
    """The accuracy radius' honesty over the tracker's ok captures: coverage (|e| <=
    accuracy_m) and mean |e|^2 / accuracy_m^2 (1 where it is a right RMS radius)."""
    e2, a2 = [], []
    for u in updates:
        if u.status == "ok" and u.position_m is not None and u.accuracy_m:
            e2.append(float(np.sum((u.position_m - path[u.seq]) ** 2)))
            a2.append(u.accuracy_m**2)
    if not e2:
        return "  radius: no ok"
    e2a, a2a = np.array(e2), np.array(a2)
    return (f"  radius: coverage {np.mean(e2a <= a2a):4.2f}  mean |e|^2/acc^2 {np.mean(e2a / a2a):6.2f}"
            f"  median {np.median(e2a / a2a):5.2f}  median radius {np.median(np.sqrt(a2a)) * 100:4.2f} cm")


def cached_walk(seed: int, n: int, cache: str | None):
    """walk_captures(seed, n), kept in ``cache`` (a directory) for the next run of the same
    walk (another revision of the tracker on the same captures: the synthesis is most of a
    run's time)."""
    if cache is None:
        return walk_captures(seed, n)
    f = os.path.join(cache, f"walk-{seed}-{n}.pickle")
    if os.path.exists(f):
        with open(f, "rb") as fh:
            return pickle.load(fh)
    got = walk_captures(seed, n)
    os.makedirs(cache, exist_ok=True)
    with open(f + ".tmp", "wb") as fh:
        pickle.dump(got, fh)
    os.replace(f + ".tmp", f)
    return got


def timed_update(tracker, c, k, x, ms, cpu, st, err) -> None:
    """One tracker update of capture ``c`` (seq ``k``, truth ``x``), its wall and CPU
    milliseconds, status and error appended to the given lists."""
    t, tc = time.perf_counter(), time.process_time()
    u = tracker.update(c, seq=k)
    ms.append((time.perf_counter() - t) * 1e3)
    cpu.append((time.process_time() - tc) * 1e3)
    st.append(u.status)
    err.append(np.nan if u.position_m is None else np.linalg.norm(u.position_m - x))


def run(seed: int, n: int, untracked: bool = True, range_scale: bool = False,
        cache: str | None = None, no_split: bool = False, before_too: bool = False,
        no_drift: bool = False, radius_before: bool = False) -> None:
    scene, path, caps = cached_walk(seed, n, cache)
    loc = Locator(scene)
    loc.locate(caps[0].samples, t0_s=caps[0].t0_s)  # compile
    # untracked and tracked alternate capture by capture, so both see the same machine
    tracker = Tracker(LocatorMeasurer(loc), TrackOptions(rate_hz=10.0))
    scaled = Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(rate_hz=10.0, range_scale=True)) \
        if range_scale else None
    unsplit = Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(rate_hz=10.0, split_m=0.0)) \
        if no_split else None
    # round 5's tracker (before the ridge split rule): no split without the range scale, the
    # split at any fix beyond 10 cm with it, the far twin reported at once
    old = {"split_sigma": 0.0, "split_confirms": False}
    before = [(name, Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(
        rate_hz=10.0, range_scale=rs, split_m=None if rs else 0.0, **old)), [], [], [], [])
        for name, rs in (("before: tracked", False), ("before: range scale", True))
        if before_too and (rs is False or range_scale)]
    # round 7's drift trigger (TrackOptions.drift_chi2_ratio; by default on only with the
    # range scale): the plain tracker with it on, the range-scaled one with it off
    before += [(name, Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(
        rate_hz=10.0, range_scale=rs, drift_chi2_ratio=drift)), [], [], [], [])
        for name, rs, drift in (("drift 1.5: tracked", False, 1.5),
                                ("no drift: range scale", True, 0.0))
        if no_drift and (rs is False or range_scale)]
    # the eighth session's radius (TrackOptions.noise_window, range_sd): the trackers without it
    before += [(name, Tracker(LocatorMeasurer(Locator(scene)), TrackOptions(
        rate_hz=10.0, range_scale=rs, noise_window=0, range_sd=0.0)), [], [], [], [])
        for name, rs in (("radius before: tracked", False), ("radius before: range sc.", True))
        if radius_before and (rs is False or range_scale)]
    ns_err, ns_st, ns_ms, ns_cpu = [], [], [], []
    sc_err, sc_st, sc_ms, sc_cpu = [], [], [], []
    un_err, un_st, un_ms, tr_err, tr_st, tr_ms = [], [], [], [], [], []
    un_cpu, tr_cpu = [], []
    load0 = os.getloadavg()[0]
    for k, (c, x) in enumerate(zip(caps, path, strict=True)):
        if untracked:
            t, tc = time.perf_counter(), time.process_time()
            r = loc.locate(c.samples, t0_s=c.t0_s)
            un_ms.append((time.perf_counter() - t) * 1e3)
            un_cpu.append((time.process_time() - tc) * 1e3)
            un_st.append(r.status)
            un_err.append(np.nan if r.position_m is None else np.linalg.norm(r.position_m - x))
        if scaled is not None:
            timed_update(scaled, c, k, x, sc_ms, sc_cpu, sc_st, sc_err)
        if unsplit is not None:
            timed_update(unsplit, c, k, x, ns_ms, ns_cpu, ns_st, ns_err)
        timed_update(tracker, c, k, x, tr_ms, tr_cpu, tr_st, tr_err)
        for _, b_tr, b_ms, b_cpu, b_st, b_err in before:
            timed_update(b_tr, c, k, x, b_ms, b_cpu, b_st, b_err)
    sm = smooth(tracker)
    sm_err = np.array([np.nan if u.position_m is None else np.linalg.norm(u.position_m - x)
                       for u, x in zip(sm, path, strict=True)])
    un_err_a, tr_err_a = np.array(un_err), np.array(tr_err)
    walked = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    print(f"# walk seed {seed}: {n} captures at 10 Hz, {walked:.1f} m; load average "
          f"{load0:.1f} -> {os.getloadavg()[0]:.1f}")
    if untracked:
        print(stats("untracked", un_err_a, un_st, np.array(un_ms), np.array(un_cpu)))
    print(stats("tracked", tr_err_a, tr_st, np.array(tr_ms), np.array(tr_cpu)))
    print(radius(tracker.updates, path))
    print(stats("tracked + smoothed", sm_err, [u.status for u in sm], np.array(tr_ms)))
    print(radius(sm, path))
    if unsplit is not None:
        print(stats("tracked, no split", np.array(ns_err), ns_st, np.array(ns_ms), np.array(ns_cpu)))
    if scaled is not None:
        print(stats("tracked, range scale", np.array(sc_err), sc_st, np.array(sc_ms), np.array(sc_cpu)))
        print(radius(scaled.updates, path))
        ss = smooth(scaled)
        print(stats("  + smoothed", np.array([np.nan if u.position_m is None else
                                               np.linalg.norm(u.position_m - x)
                                               for u in ss for x in [path[u.seq]]]),
                    [u.status for u in ss], np.array(sc_ms)))
        rs = scaled.range_scale
        assert rs is not None
        print(f"range scale: {rs.offset * 100:+.3f} % (sd {rs.sd * 100:.3f} %) after "
              f"{rs.n_profiles} profiles")
    for name, b_tr, b_ms, b_cpu, b_st, b_err in before:
        print(stats(name, np.array(b_err), b_st, np.array(b_ms), np.array(b_cpu)))
        print(radius(b_tr.updates, path))
    if not untracked:
        print(f"full searches {sum(u.searched == 'full' for u in tracker.updates)} of {n}",
              flush=True)
        return
    ratio = np.median(un_ms) / np.median(tr_ms)
    ratio_cpu = np.median(un_cpu) / np.median(tr_cpu)
    print(f"time per capture, median: untracked {np.median(un_ms):.1f} ms, tracked "
          f"{np.median(tr_ms):.1f} ms: {ratio:.1f}x faster (CPU {np.median(un_cpu):.1f} / "
          f"{np.median(tr_cpu):.1f} ms: {ratio_cpu:.1f}x; mean CPU {np.mean(un_cpu):.1f} / "
          f"{np.mean(tr_cpu):.1f} ms: {np.mean(un_cpu) / np.mean(tr_cpu):.1f}x); full searches "
          f"{sum(u.searched == 'full' for u in tracker.updates)} of {n}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, action="append")
    ap.add_argument("--no-untracked", action="store_true")
    ap.add_argument("--range-scale", action="store_true")
    ap.add_argument("--no-split", action="store_true",
                    help="also track with TrackOptions(split_m=0) (round 4's tracker)")
    ap.add_argument("--before", action="store_true",
                    help="also track with round 5's split rule (TrackOptions(split_sigma=0, "
                         "split_confirms=False); no split without the range scale)")
    ap.add_argument("--no-drift", action="store_true",
                    help="also track plain with TrackOptions(drift_chi2_ratio=1.5) and, with "
                         "--range-scale, range-scaled with drift_chi2_ratio=0 (before round 7)")
    ap.add_argument("--radius-before", action="store_true",
                    help="also track with TrackOptions(noise_window=0, range_sd=0) (the accuracy "
                         "radius before the eighth session), plain and with --range-scale")
    ap.add_argument("--cache", help="a directory to keep the synthesised walks in")
    a = ap.parse_args()
    seeds = a.seed or ([12] if a.quick else [12, 1201, 1202, 1203])
    print(f"# tracking benchmark ({os.cpu_count()} cores, NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')}); foreign simulator, mismatched office")
    for s in seeds:
        run(s, 60 if a.quick else 200, untracked=not a.no_untracked, range_scale=a.range_scale,
            cache=a.cache, no_split=a.no_split, before_too=a.before, no_drift=a.no_drift,
            radius_before=a.radius_before)


if __name__ == "__main__":
    main()
