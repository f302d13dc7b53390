"""The paper room's sensitivity study (its future work 3), as committed in
benchmarks/results/sensitivity/ and docs/sensitivity.md.

20 captures per point, seed 11 (not used anywhere else), SNR 24-30 dB, heights
1.0-1.6 m, on a LocalCluster of one process per core (``--workers`` to change,
``--scheduler tcp://HOST:8786`` for a cluster). The rows of the table are
printed on stdout; the JSON and PNG go to benchmarks/results/sensitivity/.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

VARY = ["temperature_c=0.5,1,2,4", "humidity_pct=-25,25", "room.size_m=0.005,0.01,0.02,0.04",
        "room.reflection.z0=-0.1,-0.3,-0.5", "room.reflection=-0.1,-0.3",
        "transducers.transmitter.center_hz=200,400,800", "transducers.receiver.q=-2,-4",
        "receiver.axis=3,6,10", "base_station.position_m=0.01,0.02,0.05", "base_station.axis=3,6"]


def main() -> int:
    out = Path(__file__).resolve().parent / "results" / "sensitivity"
    cmd = [sys.executable, "-m", "workbench", "sensitivity", "dijk2003-office", "--positions", "20",
           "--seed", "11", "-o", str(out), *sys.argv[1:]]
    for v in VARY:
        cmd += ["--vary", v]
    return subprocess.call(cmd)


if __name__ == "__main__":
    sys.exit(main())
