"""workbench sensitivity: the world errors, the sweep on a real LocalCluster, the command."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.study.params import PARAMETERS, parse_vary, world
from workbench.study.sensitivity import SweepSpec, _capture, rows_from, run_chunk, sensitivity


def _rng():
    return np.random.default_rng(5)


def test_room_axis_error_moves_one_wall(office):
    w, _ = world(office, "room.size_m.y", 0.02, _rng())
    assert w.room.size_m == pytest.approx((3.73, 7.72, 2.97))
    w, _ = world(office, "room.size_m", -0.01, _rng())
    assert w.room.size_m == pytest.approx((3.72, 7.69, 2.96))


def test_reflection_error_is_added_and_clipped(office):
    w, _ = world(office, "room.reflection.z0", -0.3, _rng())
    assert w.room.reflection == pytest.approx((1, 1, 1, 1, 0.7, 1))
    w, _ = world(office, "room.reflection", +0.5, _rng())
    assert w.room.reflection == (1.0,) * 6


def test_tilts_and_displacements_have_the_stated_size(office):
    for deg in (3.0, 10.0):
        _, ax = world(office, "receiver.axis", deg, _rng())
        angle = np.degrees(np.arccos(np.clip(ax @ np.asarray(office.receiver_axis), -1, 1)))
        assert angle == pytest.approx(deg, abs=1e-9)
        w, _ = world(office, "base_station.axis", deg, _rng())
        angle = np.degrees(np.arccos(np.clip(np.dot(w.base_axis, office.base_axis), -1, 1)))
        assert angle == pytest.approx(deg, abs=1e-9)
    w, _ = world(office, "base_station.position_m", 0.05, _rng())
    d = np.asarray(w.base_position_m) - office.base_position_m
    assert np.linalg.norm(d) == pytest.approx(0.05)
    assert np.all(np.asarray(w.base_position_m) < np.asarray(office.room.size_m) - 0.005)
    w, _ = world(office, "base_station.position_m.x", -0.1, _rng())
    assert w.base_position_m == pytest.approx((0.85, 0.04, 2.95))


def test_transducer_error(office):
    w, _ = world(office, "transducers.transmitter.center_hz", 400, _rng())
    assert w.transmitter.center_hz == 40400 and w.receiver == office.receiver


def test_impossible_worlds_are_refused(office):
    with pytest.raises(ParameterError, match="outside"):
        world(office, "base_station.position_m.z", 0.05, _rng())
    with pytest.raises(ParameterError, match="positive"):
        world(office, "transducers.receiver.q", -20, _rng())
    with pytest.raises(ParameterError, match="unknown parameter"):
        world(office, "room.colour", 1, _rng())
    with pytest.raises(ParameterError, match="not a number"):
        parse_vary("temperature_c=1,x")
    assert parse_vary("room.size_m.x=0.01, 0.02") == ("room.size_m.x", [0.01, 0.02])


def test_same_draws_for_every_parameter(office):
    spec = SweepSpec(positions=3, seed=9)
    a = _capture(office, "temperature_c", 0.0, spec, 2)
    b = _capture(office, "room.reflection.z0", -0.3, spec, 2)
    c = _capture(office, "receiver.axis", 0.0, spec, 2)
    np.testing.assert_array_equal(a.truth_m, b.truth_m)
    np.testing.assert_array_equal(a.samples, c.samples)  # zero tilt: the very same capture
    assert not np.array_equal(a.samples, b.samples)


def test_rows_statistics_by_hand():
    caps = [{"index": 0, "status": "ok", "error_m": 0.01},
            {"index": 1, "status": "ok", "error_m": 0.50},
            {"index": 2, "status": "ambiguous", "error_m": 0.03},
            {"index": 3, "status": "no_los", "error_m": None}]
    (r,) = rows_from({("temperature_c", 1.0): caps})
    assert r["n"] == 4 and r["ok"] == 2 and r["ok_frac"] == 0.5 and r["gross"] == 1
    assert r["median_m"] == pytest.approx(0.03) and r["no_los"] == 1
    assert r["p90_m"] == pytest.approx(np.percentile([0.01, 0.5, 0.03], 90))


def test_local_cluster_gives_the_serial_answer(office):
    from distributed import Client, LocalCluster

    spec = SweepSpec(positions=2, seed=3)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        seen = []
        rows = sensitivity(office, [("temperature_c", [2.0])], spec, client=client, chunk=1,
                           progress=lambda d, t: seen.append((d, t)))
    assert [r["parameter"] for r in rows] == ["none", "temperature_c"]
    assert seen[-1] == (4, 4)
    serial = rows_from({("none", 0.0): run_chunk(office, "none", 0.0, spec, [0, 1]),
                        ("temperature_c", 2.0): run_chunk(office, "temperature_c", 2.0, spec, [0, 1])})
    assert rows == serial
    assert rows[0]["n"] == 2 and rows[0]["ok"] >= 1


def wb(*args):
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True)


def test_help_gives_every_key_with_its_unit():
    out = wb("sensitivity", "--help").stdout.replace("\n", " ")
    for key, (unit, _) in PARAMETERS.items():
        assert f"{key} [{unit}]" in " ".join(out.split())


def test_bad_vary_is_one_line_error(tmp_path):
    r = wb("sensitivity", "dijk2003-office", "--vary", "room.size=0.01", "-o", str(tmp_path))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "unknown parameter" in r.stderr


def test_command_writes_json_png_and_table(tmp_path):
    r = wb("sensitivity", "dijk2003-office", "--vary", "room.reflection.z0=-0.3", "--positions", "2",
           "--workers", "1", "--seed", "4", "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "sensitivity.json").read_text())
    assert [row["parameter"] for row in doc["rows"]] == ["none", "room.reflection.z0"]
    assert set(doc["rows"][1]) >= {"parameter", "error", "n", "median_m", "p90_m", "ok_frac", "gross"}
    assert (tmp_path / "sensitivity.png").read_bytes()[:4] == b"\x89PNG"
    assert "| room.reflection.z0 | -0.3 1 | 2 |" in r.stdout
    assert "sensitivity" in r.stderr  # the progress bar
