"""Benchmark of the viewer's server-side work (no browser).

    python benchmarks/bench_viewer.py

A viewer on a free loopback port replays a recording made with ``workbench
simulate``. Measured, as medians over repeats:

* one drag update: the job a receiver-gizmo drag posts (arrivals, predicted
  signature, match value, reflection paths, the point-cloud / path / plot /
  text handle assignments), at positions along a line through the room;
* the model call of that update alone (``Session.pose``);
* a new capture: locating it (``Session.locate``) and recomputing + repainting
  the match map (sphere mesh, per-vertex colours, GLB, flat image, markers);
* drag to prediction, end to end on the server: from the drag's position
  assignment (``Viewer.set_receiver``, what the gizmo callback does) until the
  viewer holds the predicted signature of that position, while captures are
  located back to back on the slow runner; the baseline in the same run is the
  old single-runner design (the pose job queued behind the locator's jobs);
* idle CPU: ``workbench view`` (emulator) and ``workbench view --replay`` as a
  user starts them, no browser connected, CPU seconds per wall second over
  10 s; and a replay (``--replay`` without ``--loop``) after its end.

The budgets: a drag update under 10 ms; a capture's map within the 100 ms
capture period; drag to prediction under 50 ms while locating (issue 14 item
8); idle nearly nothing.

    python benchmarks/bench_viewer.py > benchmarks/results/viewer.txt
"""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_ms  # noqa: E402

from workbench.app.viewer import Viewer  # noqa: E402
from workbench.capture import CaptureFrame, ReplaySource, read_usig  # noqa: E402
from workbench.cli import main as cli_main  # noqa: E402
from workbench.scene import load_scene  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> int:
    rx = (2.6, 1.7, 1.27)
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "bench.usig"
        cli_main(["simulate", "dijk2003-office", "--rx", *map(str, rx), "--frames", "1",
                  "--seed", "1", "-o", str(rec)])
        frames, _ = read_usig(rec)
        scene = load_scene("dijk2003-office")
        viewer = Viewer(scene, source=ReplaySource(rec, rate_hz=None), source_kind="replay",
                        port=free_port(), receiver_m=rx, require_client=False)
        viewer.replay_control(paused=True)
        viewer.start()
        try:
            viewer.wait_idle(60)
            assert viewer.session is not None
            path = np.linspace([0.5, 1.0, 0.5], [3.2, 6.5, 2.2], 41)
            state = {"i": 0}

            def drag() -> None:
                state["i"] = (state["i"] + 1) % len(path)
                viewer.h_receiver.position = tuple(path[state["i"]])
                with viewer.worker.lock if viewer.worker else nullcontext():
                    viewer._update_pose()  # the pose job itself, as the runner calls it

            def pose_only() -> None:
                state["i"] = (state["i"] + 1) % len(path)
                viewer.session.pose(path[state["i"]], viewer.receiver_axis())  # type: ignore[union-attr]

            print(f"# bench_viewer on {platform.processor() or platform.machine()}, "
                  f"python {platform.python_version()}")
            print("# the match map figure (matplotlib) is in the repaint; a live source "
                  "redraws it at most once a second")
            med, p90 = median_ms(pose_only, repeat=41)
            print(f"pose model call (Session.pose)   median {med:7.2f} ms   p90 {p90:7.2f} ms")
            med, p90 = median_ms(drag, repeat=41)
            print(f"drag update (server side, all)   median {med:7.2f} ms   p90 {p90:7.2f} ms"
                  "   budget 10 ms")
            cap = next(f for f in frames if isinstance(f, CaptureFrame))
            ann = next((f for f in frames if not isinstance(f, CaptureFrame)), None)
            cv = viewer.session.locate(cap, ann)
            med, p90 = median_ms(lambda: viewer.session.locate(cap, ann),  # type: ignore
                                 repeat=11)
            print(f"locate one capture               median {med:7.2f} ms   p90 {p90:7.2f} ms")

            def repaint() -> None:  # the figures are drawn on the figure worker: wait for them
                with viewer.worker.lock if viewer.worker else nullcontext():
                    viewer._show_capture(cv)
                assert viewer.figures is not None and viewer.figures.wait_idle(60)

            med, p90 = median_ms(repaint, repeat=11)
            print(f"match map recompute + repaint    median {med:7.2f} ms   p90 {p90:7.2f} ms"
                  "   (+ locate: budget 100 ms)")
            # a live source: the figures are redrawn at most once a second (the figure
            # worker's interval), so these repaints, 11 in a row, do not wait for them
            viewer.source_kind = "emulator"

            def live_repaint() -> None:
                with viewer.worker.lock if viewer.worker else nullcontext():
                    viewer._show_capture(cv)

            med, p90 = median_ms(live_repaint, repeat=11)
            print(f"  the same without the figure    median {med:7.2f} ms   p90 {p90:7.2f} ms"
                  "   (live sources, between redraws)")
            viewer.source_kind = "replay"
            drag_latency(viewer, cap, ann, path)
        finally:
            viewer.stop()
        idle_cpu(rec)
    return 0


def drag_latency(viewer: Viewer, cap: CaptureFrame, ann: object, path: np.ndarray) -> None:
    """Drag to prediction while captures are located back to back."""
    stop = threading.Event()

    def feed() -> None:  # a live source: a new capture whenever the last one is done
        while not stop.is_set():
            viewer.submit("capture", lambda: viewer.on_capture(cap, ann))  # type: ignore[arg-type]
            assert viewer.slow is not None
            viewer.slow.wait_idle(5.0)

    def one(i: int, *, old_design: bool) -> float:
        p = path[i % len(path)]
        t = time.perf_counter()
        if old_design:  # one runner for everything: the pose job waits behind a locate
            viewer.h_receiver.position = tuple(p)
            viewer.receiver_m = p
            viewer.submit("model", viewer._update_pose)  # a slow-runner key
        else:
            viewer.set_receiver(p)
        while True:
            pv = viewer.last_pose
            if pv is not None and np.allclose(pv.position_m, p):
                return (time.perf_counter() - t) * 1e3
            time.sleep(0.0005)

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    time.sleep(1.0)
    try:
        for label, old in (("drag to prediction while locating", False),
                           ("  baseline: one runner (old design)", True)):
            ts = []
            for i in range(25):
                ts.append(one(i + (100 if old else 0), old_design=old))
                time.sleep(0.05 + 0.037 * (i % 5))  # drag events at random phases of a locate
            ts_a = np.asarray(ts)
            print(f"{label:36s}median {np.median(ts_a):7.2f} ms   p90 "
                  f"{np.percentile(ts_a, 90):7.2f} ms" + ("   budget 50 ms" if not old else ""))
            if not old:
                new_med = float(np.median(ts_a))
            else:
                print(f"  ratio old / new (medians)         {np.median(ts_a) / new_med:7.1f}")
    finally:
        stop.set()
        th.join(10)


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / tick  # utime + stime


def idle_cpu(rec: Path, seconds: float = 10.0) -> None:
    """CPU of ``workbench view`` with no browser, as a user starts it."""
    for label, extra in (("idle, no browser: view (emulator)", []),
                         ("idle, no browser: view --replay", ["--replay", str(rec)])):
        proc = subprocess.Popen([sys.executable, "-m", "workbench", "view", "--port",
                                 str(free_port()), *extra], stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                if line.startswith("workbench view:"):
                    break
            time.sleep(3.0)  # start-up done
            c0, t0 = _cpu_seconds(proc.pid), time.monotonic()
            time.sleep(seconds)
            c1, t1 = _cpu_seconds(proc.pid), time.monotonic()
            print(f"{label:33s}{(c1 - c0) / (t1 - t0):7.3f} cores over {t1 - t0:.0f} s")
        finally:
            proc.terminate()
            proc.wait(30)
    # a replay with a viewer that locates (as with a browser), after its end
    viewer = Viewer(load_scene("dijk2003-office"), source=ReplaySource(rec, rate_hz=None),
                    source_kind="replay", port=free_port(), require_client=False)
    viewer.start()
    try:
        end = time.monotonic() + 120
        while viewer.captures_shown < 1 and time.monotonic() < end:
            time.sleep(0.1)
        viewer.wait_idle(60)
        time.sleep(1.0)
        c0, t0 = time.process_time(), time.monotonic()
        time.sleep(seconds)
        c1, t1 = time.process_time(), time.monotonic()
        print(f"{'replay after its end (locating)':33s}{(c1 - c0) / (t1 - t0):7.3f} cores over "
              f"{t1 - t0:.0f} s; captures located {viewer.captures_shown} (recording: 1)")
    finally:
        viewer.stop()


if __name__ == "__main__":
    sys.exit(main())
