"""Self mode on both cores (``calibrate(workers=...)``, ``workbench.study.corepool``): the
captures' locates and the profiles' design points are independent pieces, run in worker
processes; the numbers must be the ones one process gives (real processes, no mocks)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from calibration_walk import POSITIONS, walk_captures

from workbench.errors import ParameterError
from workbench.scene import Room
from workbench.study.calibrate import (
    _fit_nuisances,
    _locate_many,
    _measured,
    _Problem,
    _refit_costs,
    along_valley,
)
from workbench.study.corepool import CorePool, chunks, default_workers


def _square(v: int) -> tuple[int, int]:
    import os

    return v * v, os.getpid()


def test_corepool_maps_in_order_over_worker_processes():
    import os

    with CorePool(2) as pool:
        out = pool.map(_square, [(v,) for v in range(7)])
    assert [o[0] for o in out] == [v * v for v in range(7)]
    assert any(pid != os.getpid() for _, pid in out)
    if sys.platform == "linux":  # the workers' CPU, read before they stop (an import each)
        assert pool.worker_cpu_s > 0
    with CorePool(1) as pool:  # one worker: this process
        assert {pid for _, pid in pool.map(_square, [(3,), (4,)])} == {os.getpid()}


def test_corepool_rejects_a_bad_worker_count():
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ParameterError):
            CorePool(bad)  # type: ignore[arg-type]
    assert default_workers() >= 1
    assert chunks(5, 2) == [[0, 1], [2, 3], [4]] and chunks(0, 3) == []


@pytest.fixture
def walk(office):
    world = office.with_air(temperature_c=21.5).replace(
        room=Room(size_m=(3.74, 7.69, 2.97), reflection=office.room.reflection))
    caps = walk_captures(world, POSITIONS, 21)
    return caps


def test_profile_points_on_two_workers_cost_what_one_process_gives(office, walk):
    meas, predictor = _measured(office, walk, POSITIONS)
    variables = [["temperature_c"], ["room.size_m.x"], ["room.size_m.y"]]
    count = [0]

    def tick() -> None:
        count[0] += 1

    prob = _Problem(office, walk, meas, POSITIONS, variables, True, predictor, tick)
    x = _fit_nuisances(prob, np.zeros(3 + 5 * len(walk)), max_nfev=4)
    starts = []
    for t in (19.5, 20.5, 21.5):
        y = x.copy()
        y[:3] = along_valley(prob, x[:3], t)
        starts.append(y)
    count[0] = 0
    one = _refit_costs(prob, starts, 4, None)
    n_one = count[0]
    count[0] = 0
    with CorePool(2) as pool:
        two = _refit_costs(prob, starts, 4, pool)
    np.testing.assert_array_equal(one, two)
    assert n_one > 0 and count[0] == n_one  # the workers' evaluations are counted here


def test_locates_on_two_workers_are_the_ones_one_process_gives(office, walk):
    ticks = [0]

    def tick() -> None:
        ticks[0] += 1

    one = _locate_many(office, None, walk, tick, None)
    with CorePool(2) as pool:
        two = _locate_many(office, None, walk, tick, pool)
    assert ticks[0] == 2 * len(walk)
    assert [r[0] for r in one] == [r[0] for r in two]
    for a, b in zip(one, two, strict=True):
        assert (a[1] is None) == (b[1] is None)
        if a[1] is not None:
            np.testing.assert_array_equal(a[1], b[1])
        assert a[2] == b[2]
    assert sum(r[0] == "ok" for r in one) >= len(walk) - 2


def test_an_evaluation_shared_among_two_workers_gives_each_captures_residuals(office, walk):
    meas, predictor = _measured(office, walk, POSITIONS)
    variables = [["temperature_c"], ["room.size_m.x"], ["room.reflection.z0"]]
    prob = _Problem(office, walk, meas, POSITIONS, variables, True, predictor, None)
    x = np.random.default_rng(4).normal(0, 0.3, 3 + 5 * len(walk))
    one = prob.per_capture(x)
    with CorePool(2) as pool:
        prob.pool = pool
        two = prob.per_capture(x)
        prob.pool = None
    assert len(one) == len(two) == len(walk)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a, b)


def test_command_refuses_a_worker_count_below_one(tmp_path):
    import subprocess

    r = subprocess.run([sys.executable, "-m", "workbench", "calibrate", "dijk2003-office",
                        str(tmp_path / "x.usig"), "-o", str(tmp_path / "o.toml"), "--workers", "0"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--workers must be at least 1" in r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "o.toml").exists()
