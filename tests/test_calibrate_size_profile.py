"""Self mode's room-size profile (issue 10's far-wall bias), on real captures from this
project's simulator and from the foreign one (workbench.testing.foreign), no mocks.

The bias: on foreign walks self mode left the far wall x = Lx 7-14 mm short of the truth
(3.74 m, stated 3.73 m). Its cause: the captures were located with the stated room, and a
scan over the wall with their poses (position and tilt) held has its minimum where the
poses were fitted, so the wall stayed where it was stated. The profile refits every
capture's pose at each grid value (``calibrate._profile_size``).
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.physics.synth import synthesise_capture
from workbench.scene import Room, Scene
from workbench.study.calibrate import _fit_nuisances, _measured, _Problem, _profile_size, _scan
from workbench.study.objective import CalCapture
from workbench.study.params import tilted

#: A walk's worth of positions over the room at hand height (the x walls seen from both sides).
POSITIONS = np.array([[2.6, 1.7, 1.27], [1.0, 3.0, 1.1], [3.0, 5.5, 1.5], [0.6, 6.8, 1.3],
                      [2.2, 4.2, 1.0], [1.6, 2.2, 1.45], [3.2, 3.6, 1.2], [1.2, 5.0, 1.35],
                      [2.9, 2.6, 1.3], [0.8, 4.4, 1.2]])
TRUE_LX = 3.74  # the office is stated 3.73 m: the world's wall is 1 cm further


def _world(office: Scene) -> Scene:
    return office.replace(room=Room(size_m=(TRUE_LX, 7.70, 2.97), reflection=office.room.reflection))


def _own(office: Scene, seed: int) -> list[CalCapture]:
    world, rng = _world(office), np.random.default_rng(seed)
    out = []
    for i, x in enumerate(POSITIONS):
        t0 = float(rng.uniform(0, 200e-6))
        y = synthesise_capture(world, x, receiver_axis=tilted(np.asarray(world.receiver_axis), 4.0, rng),
                               snr_db=30.0, t0_s=t0, rng=rng, headroom=float(rng.uniform(0.3, 0.9)))
        out.append(CalCapture(samples=y, t0_s=t0, seq=i, truth_m=x))
    return out


def _foreign(office: Scene, seed: int) -> list[CalCapture]:
    from workbench.testing.foreign import World
    from workbench.testing.foreign import tilted as f_tilted

    world = World.from_scene(office).replace(room_m=(TRUE_LX, 7.70, 2.97))
    rng = np.random.default_rng(seed)
    out = []
    for i, x in enumerate(POSITIONS):
        c = world.capture(x, axis=f_tilted(office.receiver_axis, 4.0, rng), snr_db=30.0, seed=rng,
                          t0_s=(0.0, 200e-6))
        out.append(CalCapture(samples=c.samples, t0_s=c.t0_s, seq=i, truth_m=x))
    return out


def _held_and_profiled(office: Scene, caps: list[CalCapture]) -> tuple[float, float]:
    """Lx from a scan with the poses held and from the profile, both starting where self
    mode starts: poses fitted with the stated room (3.73 m)."""
    meas, predictor = _measured(office, caps, POSITIONS)
    prob = _Problem(office, caps, meas, POSITIONS, [["room.size_m.x"]], True, predictor, None)
    x = _fit_nuisances(prob, np.zeros(1 + 5 * len(caps)), max_nfev=15)  # poses of the stated room
    held = prob.values(_scan(prob, x)[:1])["room.size_m.x"]
    profiled = prob.values(_profile_size(prob, x, "room.size_m.x", half=0.02, step=0.005)[0][:1])
    return held, profiled["room.size_m.x"]


@pytest.mark.parametrize("simulator", [_own, _foreign], ids=["own", "foreign"])
def test_self_mode_far_wall_bias_the_size_profile_finds_a_1cm_error_that_a_held_scan_keeps(
        office, simulator):
    held, profiled = _held_and_profiled(office, simulator(office, 5))
    assert profiled == pytest.approx(TRUE_LX, abs=0.004)
    # the bias it replaces: with the poses held the scan stays near the stated wall
    assert abs(held - 3.73) < abs(profiled - 3.73) - 0.003
