"""A whole self-calibration on this project's simulator, small enough for a loaded machine.

12 captures at test_calibrate.py's positions (seed 8) in a world at 21.5 C, 3.74 x 7.69 x
2.97 m, fitted for the temperature and the room's size in self mode from the shipped
office (20 C, 3.73 x 7.70 x 2.97 m). Prints the CPU time, the fitted values, the header
and self mode's joint profiles (round 5 of issue 10; benchmarks/results/calibrate.txt).
Run from the repository root: ``PYTHONPATH=$PWD python benchmarks/bench_calibrate_own_walk.py``.
"""
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from test_calibrate import POSITIONS, _captures  # noqa: E402

from workbench.scene import Room, load_scene  # noqa: E402
from workbench.study.calibrate import calibrate  # noqa: E402
from workbench.study.objective import CalCapture  # noqa: E402


def main() -> None:
    office = load_scene("dijk2003-office")
    world = office.with_air(temperature_c=21.5).replace(
        room=Room(size_m=(3.74, 7.69, 2.97), reflection=office.room.reflection))
    pts = np.vstack([POSITIONS, POSITIONS[:4] + [0.3, 0.2, 0.1]])
    caps = [CalCapture(samples=c.samples, t0_s=c.t0_s, seq=c.seq) for c in _captures(world, 8, pts)]
    t = time.process_time()
    res = calibrate(office, caps, fit=["temperature_c", "room.size_m"], mode="self")
    print(f"{time.process_time() - t:.0f} s CPU; load average {os.getloadavg()[0]:.1f}")
    print(res.values, res.sigma, res.undetermined, res.warnings)
    print("\n".join(res.header()))
    for vp in res.valley_profiles:
        print(vp.names, vp.vertex, vp.bowl, np.sqrt(np.diag(vp.cov)))


if __name__ == "__main__":
    main()
