"""Captures for the calibration tests: one synthesised capture per position, in a world
whose room-wide parameters differ from the stated scene's (the receiver tilted a few
degrees, a random start of sampling and headroom), as each calibration test needs."""

from __future__ import annotations

import numpy as np

from workbench.physics.synth import synthesise_capture
from workbench.scene import Scene
from workbench.study.objective import CalCapture
from workbench.study.params import tilted

POSITIONS = np.array([[2.6, 1.7, 1.27], [1.0, 3.0, 1.1], [3.0, 5.5, 1.5], [0.6, 6.8, 1.3],
                      [2.2, 4.2, 1.0], [1.6, 2.2, 1.45]])


def walk_captures(world: Scene, positions: np.ndarray, seed: int, *, tilt_deg: float = 4.0,
                  snr_db: float = 30.0) -> list[CalCapture]:
    """One capture of ``world`` at each of ``positions`` (n, 3) m, from ``seed``."""
    rng = np.random.default_rng(seed)
    caps = []
    for i, x in enumerate(positions):
        t0 = float(rng.uniform(0, 200e-6))
        y = synthesise_capture(world, x, receiver_axis=tilted(np.asarray(world.receiver_axis),
                                                              tilt_deg, rng),
                               snr_db=snr_db, t0_s=t0, rng=rng, headroom=float(rng.uniform(0.3, 0.9)))
        caps.append(CalCapture(samples=y, t0_s=t0, seq=i))
    return caps
