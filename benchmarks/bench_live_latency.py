"""Live end-to-end latency: from a capture's last byte written to a pty to its estimate.

    python benchmarks/bench_live_latency.py

Two runs: 15 captures at 2 Hz for the latency, then 50 at 10 Hz (the emulator's
default rate) to see whether every capture is located as it arrives or the
source's bounded queue has to drop some.

An in-process emulator writes annotation + capture frames to a real
pseudo-terminal at 2 Hz; a SerialSource (pyserial) reads the other side and
each capture is located as it arrives. Latency = estimate time - time the
capture's last byte was written (same clock, same process).
"""

from __future__ import annotations

import os
import threading
import time
import tty

import numpy as np

from workbench.capture import CaptureFrame, SerialSource, SourceState, encode_frame
from workbench.device import Emulator
from workbench.match import Locator
from workbench.scene import load_scene


def run(n: int, rate_hz: float) -> None:
    scene = load_scene("dijk2003-office")
    loc = Locator(scene)
    emu = Emulator(scene, receiver_m=(2.6, 1.7, 1.27), seed=1)
    master, slave = os.openpty()
    tty.setraw(slave)
    written: dict[int, float] = {}
    src = SerialSource(os.ttyname(slave))
    src.start()
    src.wait_for_state(SourceState.CONNECTED, 10.0)
    loc.locate(emu.next_frames()[1].samples)  # compile before timing

    def writer() -> None:
        for _ in range(n):
            ann, cap = emu.next_frames()
            os.write(master, encode_frame(ann))
            data = encode_frame(cap)
            view = memoryview(data)
            while view:
                k = os.write(master, view)
                view = view[k:]
            written[cap.seq] = time.perf_counter()
            time.sleep(1.0 / rate_hz)

    th = threading.Thread(target=writer)
    th.start()
    lat, loc_ms = [], []
    got = 0
    while got < n:
        fr = src.get(10.0)
        if fr is None:
            break
        if not isinstance(fr, CaptureFrame):
            continue
        t = time.perf_counter()
        loc.locate(fr.samples, t0_s=fr.t0_ns * 1e-9)
        done = time.perf_counter()
        got += 1
        if fr.seq in written:
            lat.append((done - written[fr.seq]) * 1e3)
            loc_ms.append((done - t) * 1e3)
    th.join()
    stats = src.stats
    src.stop()
    os.close(master)
    print(f"{rate_hz:g} Hz: captures located {got}/{n}, dropped by the queue "
          f"{stats.dropped_captures}; last byte -> estimate: median {np.median(lat):.1f} ms "
          f"(p90 {np.percentile(lat, 90):.1f}); of which locating: median {np.median(loc_ms):.1f} ms")


def main() -> None:
    run(15, 2.0)
    run(50, 10.0)


if __name__ == "__main__":
    main()
