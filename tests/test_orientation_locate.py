"""The locator with the receiver axis fitted (issue 11), on captures from a simulator not ours.

Captures come from :mod:`workbench.testing.foreign` (its own image sources,
transducers and noise), the paper's office, SNR 30 dB, receivers held within
30 degrees of the scene's axis. Positions and axes are drawn from seed 2024,
which was not used while developing the axis search.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import ImuOrientation
from workbench.match import Locator
from workbench.physics.orientation import angle_deg, quaternion_from_axis, random_axis_in_cone, tilt
from workbench.scene import Scene

foreign = pytest.importorskip("workbench.testing.foreign")

SHIPPED = Path(__file__).resolve().parents[1] / "workbench" / "data" / "scenes" / "dijk2003-office.toml"


@pytest.fixture(scope="module")
def captures(office: Scene):
    """Three captures, tilted 15-30 degrees from the scene's axis (seed 2024)."""
    rng = np.random.default_rng(2024)
    world = foreign.World.from_scene(office)
    size = np.asarray(office.room.size_m)
    out = []
    while len(out) < 3:
        x = np.array([rng.uniform(0.3, size[0] - 0.3), rng.uniform(0.3, size[1] - 0.3),
                      rng.uniform(1.0, 1.6)])
        v = random_axis_in_cone(office.receiver_axis, 30.0, rng)
        if angle_deg(v, office.receiver_axis) < 15.0:
            continue  # the test is about axes that a known-axis locator gets wrong
        out.append(world.capture(x, axis=v, snr_db=30.0, seed=len(out)))
    return out


@pytest.fixture(scope="module")
def spread30(office: Scene) -> Locator:
    return Locator(office.replace(receiver_axis_spread_deg=30.0))


def test_known_axis_result_carries_the_scene_axis(office: Scene, captures):
    res = Locator(office).locate(captures[0])
    assert res.axis_prior == "fixed" and res.axis_error_deg == 0.0
    assert np.allclose(res.axis, office.receiver_axis)


def test_axis_is_fitted_with_the_position(spread30: Locator, captures):
    for cap in captures:
        res = spread30.locate(cap.samples, t0_s=cap.t0_s)
        assert res.status == "ok", res.message
        assert np.linalg.norm(res.position_m - cap.position_m) < 0.03
        assert abs(np.linalg.norm(res.axis) - 1.0) < 1e-9
        assert angle_deg(res.axis, cap.axis) < 5.0
        assert res.axis_prior == "scene" and res.imu_disagrees is None
        assert 0.0 < res.axis_error_deg < 10.0


def test_right_imu_is_used_as_the_prior(spread30: Locator, captures):
    cap = captures[1]
    imu = ImuOrientation(quaternion_from_axis(tilt(cap.axis, 1.0, 0.5)), 2.0)
    res = spread30.locate(cap.samples, t0_s=cap.t0_s, orientation=imu)
    assert res.status == "ok" and res.imu_disagrees is False and res.axis_prior == "imu"
    assert np.linalg.norm(res.position_m - cap.position_m) < 0.03
    assert angle_deg(res.axis, cap.axis) < 3.0


def test_imu_off_by_40_degrees_is_noticed(spread30: Locator, captures):
    """A wrong IMU stating 2 degrees: not a confident wrong position, and said so."""
    cap = captures[2]
    imu = ImuOrientation(quaternion_from_axis(tilt(cap.axis, 40.0, 2.0)), 2.0)
    res = spread30.locate(cap.samples, t0_s=cap.t0_s, orientation=imu)
    assert res.imu_disagrees is True
    assert "IMU" in res.message
    assert res.axis_prior == "scene"
    assert res.status in ("ok", "ambiguous")
    if res.status == "ok":
        assert np.linalg.norm(res.position_m - cap.position_m) < 0.05
    assert angle_deg(res.axis, cap.axis) < 5.0


def test_locate_json_rows_carry_the_axis(tmp_path, office: Scene):
    scene = tmp_path / "spread.toml"
    scene.write_text(SHIPPED.read_text().replace("# axis_spread_deg = 30.0",
                                                 "axis_spread_deg = 30.0"))
    usig = tmp_path / "imu.usig"
    r = subprocess.run([sys.executable, "-m", "workbench", "simulate", str(scene), "--rx", "2.6",
                        "1.7", "1.27", "--axis", "0.3", "-0.95", "0.1", "--frames", "1", "--seed",
                        "5", "--imu", "--imu-noise-deg", "0", "--imu-bias-deg", "40",
                        "--imu-accuracy-deg", "2", "-o", str(usig)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "workbench", "locate", str(scene), str(usig),
                        "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout.splitlines()[0])
    assert row["position_m"] is not None and len(row["axis"]) == 3
    assert row["imu_disagrees"] is True and row["axis_prior"] == "scene"
    assert isinstance(row["axis_error_deg"], float)
    truth_axis = np.array([0.3, -0.95, 0.1]) / np.linalg.norm([0.3, -0.95, 0.1])
    assert angle_deg(row["axis"], truth_axis) < 5.0
    # a known-axis scene and a capture without an IMU: the rows carry the scene's axis
    plain = tmp_path / "plain.usig"
    r = subprocess.run([sys.executable, "-m", "workbench", "simulate", "dijk2003-office", "--rx",
                        "2.6", "1.7", "1.27", "--seed", "5", "-o", str(plain)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "workbench", "locate", "dijk2003-office",
                        str(plain), "--json"], capture_output=True, text=True, timeout=600)
    row = json.loads(r.stdout.splitlines()[0])
    assert row["status"] == "ok" and row["axis"] == [0.0, -1.0, 0.0]
    assert row["axis_error_deg"] == 0.0 and row["axis_prior"] == "fixed"
    assert row["imu_disagrees"] is None


def test_evaluate_with_axis_spread_fits_the_axis(tmp_path):
    """``evaluate --axis-spread 30``: tilted captures, the locator told the spread."""
    r = subprocess.run([sys.executable, "-m", "workbench", "evaluate", "dijk2003-office",
                        "--positions", "2", "--seed", "2024", "--snr-db", "30", "--axis-spread",
                        "30", "--json", "--figures", str(tmp_path / "ev")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout.splitlines()[-1])["summary"]
    assert s["captures"] == 2 and s["ok"] == 2
    assert s["max_error_ok_m"] < 0.05
    assert s["median_axis_error_deg"] < 5.0
