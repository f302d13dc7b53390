"""``locate --track --self-calibrate`` and ``workbench.track_calibrated``: calibrate, then track.

Kept cheap: a short recorded walk (14 captures at 10 Hz from the emulator) in a room whose
floor reflects less than the scene states (0.6 against 1.0), and only the floor's
reflection fitted. The frames carry the emulator's measured air, so the temperature is
the frames' (calibrate does not fit it). The full figures (the foreign simulator's
mismatched office, 200 captures, the default fit) are benchmarks/bench_track_calibrated.py's.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import workbench as wb
from workbench.capture import CaptureFrame, Recorder, read_usig
from workbench.device import Emulator
from workbench.scene import Room, load_scene

STATED_FLOOR, WORLD_FLOOR = 1.0, 0.6
N_CAPTURES = 14  # two or three are ambiguous to the locator: self mode needs 10 usable


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    office = load_scene("dijk2003-office")
    assert office.room.reflection[4] == STATED_FLOOR
    refl = list(office.room.reflection)
    refl[4] = WORLD_FLOOR
    world = office.replace(room=Room(size_m=office.room.size_m, reflection=tuple(refl)))
    d = tmp_path_factory.mktemp("selfcal")
    csv = d / "walk.csv"
    csv.write_text("t_s,x,y,z\n0,1.2,2.0,1.2\n1.0,1.9,2.5,1.25\n2.0,2.4,3.2,1.3\n")
    emu = Emulator(world, path=csv, seed=4)
    rec = d / "walk.usig"
    with Recorder(rec) as recorder:
        for _ in range(N_CAPTURES):
            ann, cap = emu.next_frames()
            recorder.write_frame(ann)
            recorder.write_frame(cap)
    return rec


def _locate(rec, *extra):
    return subprocess.run([sys.executable, "-m", "workbench", "locate", "dijk2003-office",
                           str(rec), "--track", "--json", *extra], capture_output=True, text=True)


def test_self_calibrate_writes_the_fitted_scene_and_rows_carry_its_revision(recording, tmp_path):
    out = tmp_path / "fitted.toml"
    r = _locate(recording, "--self-calibrate", "--self-calibrate-fit", "room.reflection.z0",
                "--self-calibrate-max-captures", "12", "--self-calibrate-out", str(out))
    assert r.returncode == 0, r.stderr
    assert "self-calibrated from" in r.stderr and "scene_revision 1" in r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    caps, summ = rows[:-1], rows[-1]["summary"]
    assert len(caps) == N_CAPTURES and summ["frames"] == N_CAPTURES
    assert all(row["scene_revision"] == 1 for row in caps)
    assert all(row["status"] == "ok" and row["error_m"] < 0.05 for row in caps), caps
    fitted = load_scene(out)
    assert fitted.name == "dijk2003-office-calibrated"
    text = out.read_text()
    assert "--self-calibrate` from" in text and "self mode" in text
    # the floor moved from the stated 1.0 towards the world's 0.6
    floor = fitted.room.reflection[4]
    assert abs(floor - WORLD_FLOOR) < abs(STATED_FLOOR - WORLD_FLOOR) - 0.1, floor
    assert fitted.room.reflection[:4] == load_scene("dijk2003-office").room.reflection[:4]


def test_a_calibration_that_cannot_decide_tracks_with_the_stated_scene(recording, tmp_path):
    # 6 captures: self mode needs 10 usable ones, so calibrate raises CalibrationError
    out = tmp_path / "fitted.toml"
    r = _locate(recording, "--frames", "6", "--self-calibrate", "--self-calibrate-fit",
                "room.reflection.z0", "--self-calibrate-out", str(out))
    assert r.returncode == 0, r.stderr
    assert "self-calibration failed (" in r.stderr and "needs at least 10" in r.stderr
    assert "tracking with the stated scene" in r.stderr and "not written" in r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()][:-1]
    assert len(rows) == 6 and all(row["scene_revision"] == 0 for row in rows)
    assert all(row["status"] == "ok" and row["error_m"] < 0.05 for row in rows)
    assert not out.exists()


def test_track_calibrated_falls_back_to_the_stated_scene(recording):
    frames = [f for f in read_usig(recording)[0] if isinstance(f, CaptureFrame)][:6]
    office = load_scene("dijk2003-office")
    got = wb.track_calibrated(office, frames, fit=["room.reflection.z0"], smooth=True)
    assert got.calibration is None and got.revision == 0 and got.scene is office
    assert got.error is not None and "at least 10" in got.error
    assert [u.seq for u in got.updates] == [f.seq for f in frames]
    assert all(u.status == "ok" and np.isfinite(u.position_m).all() for u in got.updates)


@pytest.mark.parametrize("extra, message", [
    (["--self-calibrate"], "needs --track"),
    (["--track", "--self-calibrate", "--refine-room"], "do not go together"),
    (["--track", "--self-calibrate-out", "x.toml"], "needs --self-calibrate"),
    (["--track", "--self-calibrate", "--self-calibrate-fit", "room.colour"], "unknown parameter"),
    (["--track", "--self-calibrate", "--self-calibrate-out", "/no/such/folder/x.toml"],
     "no folder"),
])
def test_self_calibrate_refuses_what_makes_no_sense(recording, extra, message):
    r = subprocess.run([sys.executable, "-m", "workbench", "locate", "dijk2003-office",
                        str(recording), *extra], capture_output=True, text=True)
    assert r.returncode != 0 and message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_self_calibrate_refuses_a_live_port():
    r = subprocess.run([sys.executable, "-m", "workbench", "locate", "dijk2003-office",
                        "--serial", "loop://", "--track", "--self-calibrate"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "not --serial" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
