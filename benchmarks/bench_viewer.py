"""Benchmark of the viewer's server-side work (no browser).

    python benchmarks/bench_viewer.py

A viewer on a free loopback port replays a recording made with ``workbench
simulate``. Measured, as medians over repeats:

* one drag update: the job a receiver-gizmo drag posts (arrivals, predicted
  signature, match value, reflection paths, the point-cloud / path / plot /
  text handle assignments), at positions along a line through the room;
* the model call of that update alone (``Session.pose``);
* a new capture: locating it (``Session.locate``) and recomputing + repainting
  the match map (sphere mesh, per-vertex colours, GLB, flat image, markers).

The issue's budgets: a drag update under 10 ms; a capture's map within the
100 ms capture period.
"""

from __future__ import annotations

import os
import platform
import socket
import sys
import tempfile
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
                        port=free_port(), receiver_m=rx)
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
                    viewer._update_pose()

            def pose_only() -> None:
                state["i"] = (state["i"] + 1) % len(path)
                viewer.session.pose(path[state["i"]], viewer.receiver_axis())  # type: ignore

            print(f"# bench_viewer on {platform.processor() or platform.machine()}, "
                  f"python {platform.python_version()}")
            have = viewer.session.locator is not None
            print(f"# locator: {'yes' if have else viewer.session.locator_error}")
            med, p90 = median_ms(pose_only, repeat=41)
            print(f"pose model call (Session.pose)   median {med:7.2f} ms   p90 {p90:7.2f} ms")
            med, p90 = median_ms(drag, repeat=41)
            print(f"drag update (server side, all)   median {med:7.2f} ms   p90 {p90:7.2f} ms"
                  "   budget 10 ms")
            cap = next(f for f in frames if isinstance(f, CaptureFrame))
            ann = next((f for f in frames if not isinstance(f, CaptureFrame)), None)
            if viewer.session.locator is not None:
                cv = viewer.session.locate(cap, ann)  # type: ignore[arg-type]
                med, p90 = median_ms(lambda: viewer.session.locate(cap, ann),  # type: ignore
                                     repeat=11)
                print(f"locate one capture               median {med:7.2f} ms   p90 {p90:7.2f} ms")

                def repaint() -> None:
                    with viewer.worker.lock if viewer.worker else nullcontext():
                        viewer._show_capture(cv)

                med, p90 = median_ms(repaint, repeat=11)
                print(f"match map recompute + repaint    median {med:7.2f} ms   p90 {p90:7.2f} ms"
                      "   (+ locate: budget 100 ms)")
            else:
                print("locate / match map: skipped, no locator")
        finally:
            viewer.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
