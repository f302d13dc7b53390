"""Calibration: survey fits recover what the world changed; wrong captures do not drag it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.capture import AnnotationFrame, CaptureFrame, encode_annotation, encode_capture
from workbench.commands.locate import frame_locator
from workbench.match import Locator
from workbench.physics.synth import synthesise_capture
from workbench.scene import Room, load_scene
from workbench.study.calibrate import CalibrationError, calibrate, captures_from_frames
from workbench.study.fitparams import apply_offsets, expand_fit, stated_value, tilt
from workbench.study.objective import CalCapture

POSITIONS = np.array([[2.6, 1.7, 1.27], [1.0, 3.0, 1.1], [3.0, 5.5, 1.5], [0.6, 6.8, 1.3],
                      [2.2, 4.2, 1.0], [1.6, 2.2, 1.45], [3.2, 3.6, 1.2], [1.2, 5.0, 1.35]])


def _captures(world, seed, positions=POSITIONS, snr=30.0):
    rng = np.random.default_rng(seed)
    out = []
    for i, x in enumerate(positions):
        t0 = float(rng.uniform(0, 200e-6))
        y = synthesise_capture(world, x, snr_db=snr, t0_s=t0, rng=rng,
                               headroom=float(rng.uniform(0.3, 0.9)))
        out.append(CalCapture(samples=y, t0_s=t0, seq=i, truth_m=np.array(x)))
    return out


def test_fit_names_and_offsets(office):
    assert "base_station.position_m.x" not in expand_fit(None)
    assert expand_fit(["room.size_m", "temperature_c"]) == [
        "temperature_c", "room.size_m.x", "room.size_m.y", "room.size_m.z"]
    s = apply_offsets(office, {"room.size_m.y": 7.71, "room.reflection.z0": 1.3,
                               "transducers.receiver.q": 10.0, "base_station.axis.u": 3.0})
    assert s.room.size_m == (3.73, 7.71, 2.97) and s.room.reflection[4] == 1.0
    assert s.receiver.q == 10.0 and stated_value(s, "transducers.receiver.q") == 10.0
    angle = np.degrees(np.arccos(np.dot(s.base_axis, office.base_axis)))
    assert angle == pytest.approx(3.0, abs=1e-9)
    a = tilt(office.receiver_axis, 0.0, 5.0)
    assert np.degrees(np.arccos(a @ np.asarray(office.receiver_axis))) == pytest.approx(5.0)


def test_survey_recovers_temperature_and_room_length(office):
    world = office.with_air(temperature_c=21.5).replace(
        room=Room(size_m=(3.73, 7.69, 2.97), reflection=office.room.reflection))
    res = calibrate(office, _captures(world, 3), fit=["temperature_c", "room.size_m.y"],
                    mode="survey")
    assert res.values["temperature_c"] == pytest.approx(21.5, abs=0.3)
    assert res.values["room.size_m.y"] == pytest.approx(7.69, abs=0.005)
    noise = res.sigma_parts["temperature_c"]["noise"]
    assert 0 < noise < 0.5 and res.chi2_after < res.chi2_before
    # the stated +- adds the room's x and z, held at their stated sizes (1 cm each)
    assert noise <= res.sigma["temperature_c"] < 2.0
    assert res.scene.air.temperature_c == res.values["temperature_c"]
    assert res.scene.room.size_m[1] == res.values["room.size_m.y"]


def test_a_wrongly_annotated_capture_is_rejected_and_does_not_drag(office):
    world = office.with_air(temperature_c=22.0)
    caps = _captures(world, 4)
    bad = caps[2]
    caps[2] = CalCapture(samples=bad.samples, t0_s=bad.t0_s, seq=bad.seq,
                         truth_m=bad.truth_m + np.array([0.0, -1.0, 0.0]))
    res = calibrate(office, caps, fit=["temperature_c"], mode="survey")
    assert 2 in res.rejected and 2 not in res.used
    assert res.values["temperature_c"] == pytest.approx(22.0, abs=0.3)


def test_too_few_captures_is_an_error(office):
    with pytest.raises(CalibrationError, match="at least"):
        calibrate(office, _captures(office, 1, POSITIONS[:3]), fit=["temperature_c"],
                  mode="survey")
    with pytest.raises(CalibrationError, match="truth annotation"):
        calibrate(office, [CalCapture(samples=np.zeros(10, np.int16))] * 6, mode="survey")


def test_a_parameter_the_captures_cannot_see_is_left_as_stated(office):
    # Five noisy captures huddled in the far corner (x ~ 3.1, y ~ 6.8): some of the six
    # reflection factors (the x = 0 wall, the near wall y = 0 behind the base station)
    # leave too little trace in them; the fit must say which and leave them as stated.
    pts = np.array([[3.0, 6.8, 1.2], [3.1, 6.9, 1.3], [3.2, 6.7, 1.25], [3.05, 6.85, 1.1],
                    [3.15, 6.75, 1.35]])
    res = calibrate(office, _captures(office, 5, pts, snr=20.0),
                    fit=["temperature_c", "room.reflection"], mode="survey")
    assert res.undetermined, res.sigma
    for n in res.undetermined:
        assert res.values[n] == stated_value(office, n)
        assert any(n in w for w in res.warnings)


def test_frames_measured_air_overrides_the_scene_in_locate(office):
    loc = Locator(office)
    cache: dict = {}
    fr = CaptureFrame(seq=1, sample_rate_hz=250000, t0_ns=0, samples=np.zeros(4, np.int16),
                      temperature_c=23.44, humidity_pct=40.2)
    got = frame_locator(loc, fr, cache)
    assert got.scene.air.temperature_c == 23.4 and got.scene.air.humidity_pct == 40
    assert frame_locator(loc, fr, cache) is got
    plain = CaptureFrame(seq=2, sample_rate_hz=250000, t0_ns=0, samples=np.zeros(4, np.int16))
    assert frame_locator(loc, plain, cache) is loc


def _recording(path, caps, temperature=None):
    with open(path, "wb") as f:
        for c in caps:
            f.write(encode_capture(CaptureFrame(seq=c.seq, sample_rate_hz=250000,
                                                t0_ns=int(round(c.t0_s * 1e9)), samples=c.samples,
                                                temperature_c=temperature)))
            f.write(encode_annotation(AnnotationFrame(seq=c.seq, data={
                "seq": c.seq, "truth_m": [float(v) for v in c.truth_m]})))


def wb(*args):
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True)


def test_command_writes_a_scene_every_command_accepts(tmp_path, office):
    world = office.with_air(temperature_c=19.0)
    caps = _captures(world, 6, POSITIONS[:6])
    rec = tmp_path / "survey.usig"
    _recording(rec, caps)
    frames = captures_from_frames(__import__("workbench.capture", fromlist=["read_usig"])
                                  .read_usig(rec)[0])
    assert all(f.truth_m is not None for f in frames) and frames[0].temperature_c is None
    out = tmp_path / "fitted.toml"
    r = wb("calibrate", "dijk2003-office", str(rec), "-o", str(out), "--fit", "temperature_c",
           "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["mode"] == "survey" and rep["captures_used"] == list(range(6))
    t = rep["parameters"]["temperature_c"]
    assert t["fitted"] == pytest.approx(19.0, abs=0.3) and t["sigma"] > 0
    fitted = load_scene(out)
    assert fitted.air.temperature_c == pytest.approx(t["fitted"])
    assert "# Calibrated by `workbench calibrate` (survey mode)" in out.read_text()
    assert "+-" in out.read_text()
    r = wb("locate", str(out), str(rec), "--json")
    assert r.returncode == 0, r.stderr
    r = wb("calibrate", "dijk2003-office", str(rec), "-o", str(out), "--fit", "temperature_c")
    assert r.returncode == 2 and "exists" in r.stderr and r.stderr.count("\n") == 1


def test_command_uses_the_frames_temperature(tmp_path, office):
    caps = _captures(office.with_air(temperature_c=24.0), 7, POSITIONS[:6])
    rec = tmp_path / "t.usig"
    _recording(rec, caps, temperature=24.0)
    out = tmp_path / "fitted.toml"
    r = wb("calibrate", "dijk2003-office", str(rec), "-o", str(out), "--fit", "temperature_c",
           "room.size_m.y")
    assert r.returncode == 0, r.stderr
    assert "temperature_c is not fitted" in r.stderr
    s = load_scene(out)
    assert s.air.temperature_c == 24.0
    assert s.room.size_m[1] == pytest.approx(7.70, abs=0.005)


def test_command_bad_fit_name(tmp_path):
    r = wb("calibrate", "dijk2003-office", str(tmp_path / "x.usig"), "-o", str(tmp_path / "o.toml"),
           "--fit", "room.colour")
    assert r.returncode == 2 and "unknown parameter" in r.stderr and r.stderr.count("\n") == 1


def test_self_mode_from_unannotated_captures(office):
    # 12 captures without annotations in a room 1.5 C warmer than stated: located, then
    # fitted with their positions free (development set: this one, seed 8).
    world = office.with_air(temperature_c=21.5)
    pts = np.vstack([POSITIONS, POSITIONS[:4] + [0.3, 0.2, 0.1]])
    caps = [CalCapture(samples=c.samples, t0_s=c.t0_s, seq=c.seq) for c in _captures(world, 8, pts)]
    res = calibrate(office, caps, fit=["temperature_c"])
    assert res.mode == "self" and sorted(res.positions) == list(range(12))
    assert res.values["temperature_c"] == pytest.approx(21.5, abs=1.0)
    err = [np.linalg.norm(np.asarray(p) - pts[s]) for s, p in res.positions.items()]
    assert max(err) < 0.05
    assert res.chi2_after < res.chi2_before


def _foreign_walk(n, seed, rate_hz=2.0, **world_changes):
    from workbench.testing import World, walk

    world = World.from_scene(load_scene("dijk2003-office")).replace(**world_changes)
    rng = np.random.default_rng(seed)
    pts = walk(world, n, rate_hz, 1.0, rng)
    caps = []
    for i, x in enumerate(pts):
        c = world.capture(x, snr_db=30.0, seed=rng, t0_s=(0.0, 200e-6))
        caps.append(CalCapture(samples=c.samples, t0_s=c.t0_s, seq=i))
    return pts, caps


def test_self_mode_does_not_leave_the_temperature_undetermined_on_a_walk(office):
    # Regression (round 2): from an unannotated walk in a room 1.5 C warmer and 1 cm
    # off in every size, self mode reported the temperature as undetermined (a sound
    # speed explained by longer distances: the far walls and the positions scale with
    # it) and left it at the stated 20 C. The rooms' stated sizes are a prior (a tape
    # measure's 1 cm) and the temperature is profiled along that valley. Foreign
    # captures (pyroomacoustics geometry), 30 of a walk at 2 Hz (development seed 21).
    pts, caps = _foreign_walk(30, 21, temperature_c=21.5, room_m=(3.74, 7.69, 2.98))
    res = calibrate(office, caps, fit=["temperature_c", "room.size_m"], mode="self")
    assert "temperature_c" not in res.undetermined, res.undetermined
    assert res.values["temperature_c"] == pytest.approx(21.5, abs=1.0)
    assert 0 < res.sigma_parts["temperature_c"]["noise"] < 1.0
    assert abs(res.values["temperature_c"] - 21.5) <= 3 * res.sigma["temperature_c"]
    assert res.scene.air.temperature_c == res.values["temperature_c"]
    err = [np.linalg.norm(np.asarray(p) - pts[s]) for s, p in res.positions.items()]
    assert np.median(err) < 0.03


@settings(max_examples=25, deadline=None)
@given(dt=st.floats(-5.0, 5.0), t0=st.floats(10.0, 30.0), dx=st.floats(-0.05, 0.05))
def test_along_the_valley_every_fitted_wall_keeps_its_delay_from_the_base_station(dt, t0, dx):
    # The symmetry the self fit profiles over, checked by hand: a wall the fit moves
    # (x = Lx, y = Ly, the ceiling) at distance L - b from the base station is reached
    # in (L - b) / c; moving the temperature along the valley keeps that delay, and
    # moving back returns the start.
    from workbench.study.calibrate import _Problem, along_valley
    from workbench.study.objective import speed

    office = load_scene("dijk2003-office")
    variables = [["temperature_c"], ["room.size_m.x"], ["room.size_m.y"], ["room.size_m.z"]]
    prob = _Problem(office.with_air(temperature_c=t0), [], [], np.zeros((0, 3)), variables, True,
                    None, None)  # type: ignore[arg-type]
    xg = np.array([0.0, dx / 0.01, -dx / 0.01, 0.1])
    v0 = prob.values(xg)
    v1 = prob.values(along_valley(prob, xg, t0 + dt))
    assert v1["temperature_c"] == pytest.approx(t0 + dt)
    b = office.base_position_m
    for k, a in enumerate("xyz"):
        n = f"room.size_m.{a}"
        assert (v1[n] - b[k]) / speed(t0 + dt) == pytest.approx((v0[n] - b[k]) / speed(t0), rel=1e-12)
    back = along_valley(prob, along_valley(prob, xg, t0 + dt), t0)
    np.testing.assert_allclose(back, xg, atol=1e-9)
