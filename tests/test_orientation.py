"""Receiver orientation outside the locator: the scene key, the geometry, the IMU, simulation.

References: scipy's Rotation (an implementation nobody here wrote) for the
quaternion convention, and the closed-form moments of the uniform distribution
over a spherical cap.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.capture import AnnotationFrame, CaptureFrame, read_usig
from workbench.device.emulator import Emulator
from workbench.device.errors import EmulatorError
from workbench.device.imu import ImuModel
from workbench.errors import SceneError
from workbench.physics.orientation import (
    angle_deg,
    axis_from_quaternion,
    quaternion_from_axis,
    random_axis_in_cone,
    tilt,
)
from workbench.scene import load_scene, parse_scene

SHIPPED = Path(__file__).resolve().parents[1] / "workbench" / "data" / "scenes" / "dijk2003-office.toml"
RX = [2.6, 1.7, 1.27]


def scene_dict() -> dict:
    return tomllib.loads(SHIPPED.read_text())


# ----------------------------------------------------------------- scene key


def test_axis_spread_defaults_to_known_axis():
    assert load_scene(SHIPPED).receiver_axis_spread_deg == 0.0


@pytest.mark.parametrize("value", [0, 30, 30.5, 180])
def test_axis_spread_is_read(value):
    d = scene_dict()
    d["receiver"]["axis_spread_deg"] = value
    assert parse_scene(d).receiver_axis_spread_deg == float(value)


@pytest.mark.parametrize(("value", "shown"), [(-1.0, "-1.0"), (180.5, "180.5"), ("wide", "'wide'"),
                                              (float("nan"), "nan"), (float("inf"), "inf"),
                                              (True, "True")])
def test_bad_axis_spread_names_key_and_value(value, shown):
    d = scene_dict()
    d["receiver"]["axis_spread_deg"] = value
    with pytest.raises(SceneError) as info:
        parse_scene(d, source="s.toml")
    msg = str(info.value)
    assert "receiver.axis_spread_deg" in msg and shown in msg and "\n" not in msg


def test_shipped_scene_documents_the_key():
    assert "axis_spread_deg" in SHIPPED.read_text()


# ----------------------------------------------------------------- geometry


@pytest.mark.parametrize("seed", range(5))
def test_quaternion_axis_agrees_with_scipy(seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    ref = Rotation.from_quat([x, y, z, w]).apply([0.0, 0.0, 1.0])  # scipy is scalar-last
    assert np.allclose(axis_from_quaternion(q), ref, atol=1e-12)


@pytest.mark.parametrize("v", [[0, -1, 0], [0.3, 0.2, -0.9], [0, 0, 1], [0, 0, -1], [1, 1, 1]])
def test_quaternion_from_axis_inverts(v):
    q = quaternion_from_axis(v)
    assert math.isclose(np.linalg.norm(q), 1.0, rel_tol=1e-12)
    assert np.allclose(axis_from_quaternion(q), np.asarray(v) / np.linalg.norm(v), atol=1e-12)


def test_angle_and_tilt():
    a = np.array([0.0, -1.0, 0.0])
    assert angle_deg(a, tilt(a, 30.0, 1.2)) == pytest.approx(30.0, abs=1e-9)
    assert angle_deg(a, -a) == pytest.approx(180.0)
    assert angle_deg(a, a) == 0.0


@pytest.mark.parametrize("spread", [5.0, 30.0, 90.0, 180.0])
def test_cone_draws_are_uniform_over_the_cap(spread):
    axis = np.array([0.0, -1.0, 0.0])
    v = random_axis_in_cone(axis, spread, np.random.default_rng(3), size=20000)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    cos_t = v @ axis
    c = math.cos(math.radians(spread))
    assert cos_t.min() >= c - 1e-12
    # uniform in solid angle: cos(tilt) uniform on [c, 1]: mean (1 + c) / 2, var (1 - c)^2 / 12
    n = cos_t.size
    assert abs(cos_t.mean() - (1 + c) / 2) < 4 * (1 - c) / math.sqrt(12 * n)
    assert cos_t.var() == pytest.approx((1 - c) ** 2 / 12, rel=0.05)
    # and the azimuth is uniform: the tangent components average to zero
    perp = v - np.outer(cos_t, axis)
    assert np.all(np.abs(perp.mean(axis=0)) < 0.03)


def test_cone_of_zero_is_the_axis_and_bad_spread_refused():
    a = np.array([0.0, 0.6, -0.8])
    assert np.allclose(random_axis_in_cone(a, 0.0, np.random.default_rng(0)), a)
    with pytest.raises(ValueError):
        random_axis_in_cone(a, 181.0, np.random.default_rng(0))


# ----------------------------------------------------------------- IMU and emulator


def test_imu_bias_is_the_stated_angle_and_noise_its_sigma():
    truth = np.array([0.0, -1.0, 0.0])
    biased = ImuModel(noise_deg=0.0, bias_deg=40.0, accuracy_deg=2.0, seed=5)
    r = biased.reading(truth)
    assert r.accuracy_deg == 2.0
    assert angle_deg(axis_from_quaternion(r.quaternion), truth) == pytest.approx(40.0, abs=1e-4)
    noisy = ImuModel(noise_deg=3.0, seed=1)
    err = np.array([angle_deg(noisy.reported_axis(truth), truth) for _ in range(4000)])
    # two Gaussian tangent components of 3 deg: a Rayleigh tilt with mean 3 sqrt(pi / 2)
    assert err.mean() == pytest.approx(3.0 * math.sqrt(math.pi / 2), rel=0.05)
    assert noisy.accuracy_deg == 3.0


def test_imu_is_seeded():
    a = ImuModel(noise_deg=2.0, bias_deg=10.0, seed=9)
    b = ImuModel(noise_deg=2.0, bias_deg=10.0, seed=9)
    assert [a.reading([0, -1, 0]) for _ in range(3)] == [b.reading([0, -1, 0]) for _ in range(3)]


@pytest.mark.parametrize("kw", [{"noise_deg": -1.0}, {"bias_deg": 200.0},
                                {"accuracy_deg": 181.0}, {"seed": -2}])
def test_imu_refuses_bad_options(kw):
    with pytest.raises(EmulatorError):
        ImuModel(**kw)


def test_emulator_sends_imu_and_spread_without_changing_the_noise(office):
    plain = Emulator(office, receiver_m=RX, seed=4, snr_db=30.0)
    imu = Emulator(office, receiver_m=RX, seed=4, snr_db=30.0,
                   imu=ImuModel(noise_deg=0.0, bias_deg=0.0, seed=4))
    (_, c0), (_, c1) = plain.next_frames(), imu.next_frames()
    assert c0.orientation is None
    assert np.array_equal(c0.samples, c1.samples)  # the IMU has its own generator
    assert c1.orientation is not None
    assert angle_deg(axis_from_quaternion(c1.orientation.quaternion), office.receiver_axis) < 1e-4

    spread = Emulator(office, receiver_m=RX, seed=4, snr_db=30.0, axis_spread_deg=30.0,
                      imu=ImuModel(noise_deg=0.0, seed=4))
    axes = []
    for _ in range(6):
        ann, cap = spread.next_frames()
        axes.append(ann.data["axis"])
        # the IMU reports the capture's own (drawn) axis
        assert angle_deg(axis_from_quaternion(cap.orientation.quaternion), ann.data["axis"]) < 1e-4
    tilts = angle_deg(np.array(axes), office.receiver_axis)
    assert np.all(tilts <= 30.0 + 1e-9) and np.ptp(tilts) > 1.0
    with pytest.raises(EmulatorError, match="axis_spread_deg"):
        Emulator(office, receiver_m=RX, axis_spread_deg=190.0)


# ----------------------------------------------------------------- command line


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True,
                          text=True, timeout=300)


def test_simulate_axis_spread_and_imu(tmp_path):
    out = tmp_path / "s.usig"
    r = run("simulate", "dijk2003-office", "--rx", *map(str, RX), "--frames", "4", "--seed", "3",
            "--axis-spread", "30", "--imu", "--imu-noise-deg", "0", "--imu-bias-deg", "40",
            "--imu-accuracy-deg", "2", "-o", str(out))
    assert r.returncode == 0, r.stderr
    frames, stats = read_usig(out)
    assert stats.errors == 0
    anns = [f for f in frames if isinstance(f, AnnotationFrame)]
    caps = [f for f in frames if isinstance(f, CaptureFrame)]
    axes = np.array([a.data["axis"] for a in anns])
    tilts = angle_deg(axes, [0.0, -1.0, 0.0])
    assert len(caps) == 4 and np.all(tilts <= 30.0 + 1e-9) and len(set(tilts.round(6))) == 4
    for a, c in zip(anns, caps, strict=True):
        assert c.orientation is not None and c.orientation.accuracy_deg == 2.0
        off = angle_deg(axis_from_quaternion(c.orientation.quaternion), a.data["axis"])
        assert off == pytest.approx(40.0, abs=1e-3)
    # each capture is the model at its drawn axis: different axes, different samples
    assert not np.array_equal(caps[0].samples, caps[1].samples)


@pytest.mark.parametrize("cmd", [["simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27",
                                  "-o", "x.usig"],
                                 ["evaluate", "dijk2003-office", "--positions", "1"]])
def test_bad_axis_spread_is_one_line(cmd, tmp_path):
    r = subprocess.run([sys.executable, "-m", "workbench", *cmd, "--axis-spread", "200"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode != 0
    assert "--axis-spread" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux ptys")
def test_emulate_on_a_pty_sends_imu_and_spread():
    """``workbench emulate --axis-spread 30 --imu`` on a real pty, read by SerialSource."""
    import re
    import time

    from workbench.capture import SerialSource

    cmd = [sys.executable, "-m", "workbench", "emulate", "dijk2003-office", "--pty", "--rx", *map(
        str, RX), "--frames", "3", "--rate-hz", "20", "--seed", "2", "--axis-spread", "30",
        "--imu", "--imu-noise-deg", "0", "--imu-bias-deg", "40", "--imu-accuracy-deg", "3"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        m = re.fullmatch(r"device: (\S+)\n", first)
        assert m is not None, first
        got = []
        with SerialSource(m.group(1)) as src:
            end = time.monotonic() + 60.0  # a hang guard, not a timing assertion
            while time.monotonic() < end and sum(isinstance(f, CaptureFrame) for f in got) < 3:
                f = src.get(timeout=0.2)
                if f is not None:
                    got.append(f)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
    anns = {f.seq: f for f in got if isinstance(f, AnnotationFrame)}
    caps = [f for f in got if isinstance(f, CaptureFrame)]
    assert len(caps) == 3
    for c in caps:
        assert c.orientation is not None and c.orientation.accuracy_deg == 3.0
        true_axis = anns[c.seq].data["axis"]
        assert angle_deg(true_axis, [0.0, -1.0, 0.0]) <= 30.0 + 1e-9
        off = angle_deg(axis_from_quaternion(c.orientation.quaternion), true_axis)
        assert off == pytest.approx(40.0, abs=1e-3)
