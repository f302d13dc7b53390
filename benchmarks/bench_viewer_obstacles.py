"""Benchmark of the viewer's obstacle work on the server (no browser).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_viewer_obstacles.py > benchmarks/results/viewer_obstacles.txt

Measured on the shipped furnished office (three obstacles), medians over repeats,
with the empty office's numbers in the same run as the baseline:

* ``Session.pose`` (arrivals, predicted signature) and ``Session.paths`` (every
  path with its blocked flag, :func:`workbench.physics.paths.ray_paths`) at one
  receiver;
* one drag update of the receiver, server side, all of it (the job a gizmo drag
  posts: model calls, obstacle rays, handle assignments);
* an obstacle drag to the new prediction: from ``ObstacleLayer.move`` (what the
  gizmo callback does) until both workers are idle, i.e. the model is rebuilt
  with the moved table and the pose re-predicted (no capture to re-locate).
"""

from __future__ import annotations

import os
import platform
import socket
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_ms  # noqa: E402

from workbench.app.session import Session  # noqa: E402
from workbench.app.viewer import Viewer  # noqa: E402
from workbench.scene import load_scene  # noqa: E402

RX = np.array([2.0, 4.8, 1.3])


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> None:
    print(f"# bench_viewer_obstacles on {platform.machine()}, python {platform.python_version()}, "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', '(all)')}, "
          f"load average {os.getloadavg()[0]:.1f} at start")
    furnished, empty = load_scene("dijk2003-office-furnished"), load_scene("dijk2003-office")
    axis = np.array(furnished.receiver_axis)
    rows = []
    for label, scene in (("empty office", empty), ("furnished office", furnished)):
        s = Session(scene)
        pose = median_ms(lambda s=s: s.pose(RX, axis), repeat=31)
        paths = median_ms(lambda s=s: s.paths(RX, axis), repeat=31)
        rows.append((label, pose, paths))
        print(f"{label:18s} Session.pose   median {pose[0]:7.2f} ms   p90 {pose[1]:7.2f} ms")
        print(f"{label:18s} Session.paths  median {paths[0]:7.2f} ms   p90 {paths[1]:7.2f} ms")
    drags = {}
    for label, scene in (("empty office", empty), ("furnished office", furnished)):
        v = Viewer(scene, port=free_port(), receiver_m=tuple(RX), require_client=False)
        v.start()
        try:
            assert v.wait_idle(120)
            drags[label] = median_ms(v._update_pose, repeat=31)
            print(f"{label:18s} drag update (server side, all) median {drags[label][0]:7.2f} ms"
                  f"   p90 {drags[label][1]:7.2f} ms")
            if v.obstacle_layer is None:
                continue
            layer = v.obstacle_layer
            ts = []
            for k in range(11):
                d = (0.0, -0.1 if k % 2 else -0.2, 0.0)
                t = time.perf_counter()
                layer.move("table", d)
                assert v.wait_idle(120)
                ts.append((time.perf_counter() - t) * 1e3)
            assert not v.errors, v.errors
            print(f"{label:18s} table drag to new prediction median {np.median(ts[1:]):7.1f} ms"
                  f"   p90 {np.percentile(ts[1:], 90):7.1f} ms   (model rebuilt on the slow "
                  "worker)")
        finally:
            v.stop()
    ratio = drags["furnished office"][0] / drags["empty office"][0]
    print(f"drag update ratio furnished / empty (medians) {ratio:5.2f}")
    print(f"# load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
