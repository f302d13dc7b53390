"""Tracking live from a real pty at 10 Hz, and a soak run (issue 12, deliverable 4).

    python benchmarks/bench_track_live.py [--soak SECONDS] [--seed S]

Captures of the foreign simulator (workbench.testing: pyroomacoustics' image
sources), a walk at about 0.8 m/s through issue 12's mismatched office (as in
bench_track.py), are encoded as USIG frames and written to a real
pseudo-terminal at 10 Hz by a writer thread; a SerialSource (pyserial) reads the
other side and every capture goes through the tracker as it arrives.

* The live run: the 200 captures of the walk; every one answered? any dropped
  by the source's queue? the accuracy, and the time per capture.
* ``--soak SECONDS`` (600 for issue 12's 10 minutes): the walk's captures are
  sent again and again with increasing sequence numbers for that long (the
  receiver jumps back to the walk's start at each repetition: a re-acquisition
  every 20 s); resident memory is sampled every 10 s, and its growth after the
  first minute is reported with the p50/p99 time per capture and the drops.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
import tty

import numpy as np

from workbench.capture import CaptureFrame, SerialSource, SourceState, encode_frame
from workbench.match import Locator
from workbench.scene import load_scene
from workbench.testing import foreign
from workbench.track import Tracker, TrackOptions
from workbench.track.measure import LocatorMeasurer


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def walk_captures(seed: int, n: int):
    scene = load_scene("dijk2003-office")
    world = foreign.mismatched_office(scene)
    rng = np.random.default_rng(seed)
    path = foreign.walk(world, n, 10.0, 0.8, rng)
    caps = [world.capture(x, axis=foreign.tilted(scene.receiver_axis, 4.0, rng), snr_db=24.0,
                          seed=rng, t0_s=(0.0, 200e-6)) for x in path]
    return scene, path, caps


def run(seed: int, n: int, seconds: float | None) -> None:
    scene, path, caps = walk_captures(seed, n)
    loc = Locator(scene)
    tracker = Tracker(LocatorMeasurer(loc), TrackOptions(rate_hz=10.0))
    loc.locate(caps[0].samples, t0_s=caps[0].t0_s)  # compile before timing
    master, slave = os.openpty()
    tty.setraw(slave)
    src = SerialSource(os.ttyname(slave))
    src.start()
    src.wait_for_state(SourceState.CONNECTED, 10.0)
    total = n if seconds is None else int(seconds * 10.0)
    stop = threading.Event()

    def writer() -> None:
        t_next = time.perf_counter()
        for k in range(total):
            c = caps[k % n]
            data = encode_frame(CaptureFrame(seq=k, sample_rate_hz=int(c.sample_rate_hz),
                                             t0_ns=int(round(c.t0_s * 1e9)), samples=c.samples))
            view = memoryview(data)
            while view and not stop.is_set():
                view = view[os.write(master, view):]
            t_next += 0.1
            time.sleep(max(0.0, t_next - time.perf_counter()))

    th = threading.Thread(target=writer, daemon=True)
    th.start()
    ms, err, status, rss = [], [], [], []
    t_rss = time.perf_counter()
    got = 0
    while got < total:
        fr = src.get(10.0)
        if fr is None:
            break
        if not isinstance(fr, CaptureFrame):
            continue
        t = time.perf_counter()
        u = tracker.update(fr, seq=fr.seq)
        ms.append((time.perf_counter() - t) * 1e3)
        got += 1
        truth = path[fr.seq % n]
        status.append(u.status)
        err.append(np.inf if u.position_m is None or u.status != "ok"
                   else float(np.linalg.norm(u.position_m - truth)))
        if seconds is not None:
            tracker.updates.clear()  # a live consumer keeps no history (smoothing is for files)
            tracker.best_history.clear()
            for h in tracker.hypotheses:
                del h.history[:-2]
        if time.perf_counter() - t_rss >= 10.0:
            rss.append(rss_mb())
            t_rss = time.perf_counter()
    stop.set()
    th.join(5.0)
    stats = src.stats
    src.stop()
    os.close(master)
    e = np.array(err)
    ok = np.isfinite(e)
    m = np.array(ms)
    label = "soak" if seconds is not None else "live"
    print(f"{label} seed {seed}: answered {got}/{total}, dropped by the queue "
          f"{stats.dropped_captures}, lost on the link {stats.decoder.seq_gaps}; ok {ok.sum()} "
          f"({100 * ok.mean():.1f} %), median {np.median(e) * 100:.2f} cm, p90 "
          f"{np.percentile(e, 90) * 100:.2f} cm (not ok counts as a miss); time per capture "
          f"p50 {np.median(m):.1f} ms, p99 {np.percentile(m, 99):.1f} ms, max {m.max():.1f} ms",
          flush=True)
    if seconds is not None and len(rss) >= 7:
        print(f"  resident memory: {rss[0]:.0f} MB at 10 s, {rss[5]:.0f} MB at 60 s, {rss[-1]:.0f} MB "
              f"at the end: growth after the first minute {rss[-1] - rss[5]:+.1f} MB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--soak", type=float, default=None, metavar="SECONDS")
    ap.add_argument("--seed", type=int, default=1201)
    a = ap.parse_args()
    print(f"# live tracking from a pty at 10 Hz ({os.cpu_count()} cores); foreign simulator, "
          "mismatched office, walk at 0.8 m/s")
    run(a.seed, 200, a.soak)


if __name__ == "__main__":
    main()
