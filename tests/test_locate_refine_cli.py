"""``workbench locate --refine-room`` on a real recording file (issue 10, item 2).

The recording is a walk through issue 10's mismatched office from the foreign simulator
(seed 41, not looked at before this test was written), written as USIG frames with
truth annotations; the frames carry no measured air, so the temperature is fitted.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    encode_annotation,
    encode_capture,
    open_recording,
)
from workbench.scene import load_scene
from workbench.testing import mismatched_office, tilted, walk

HANG_GUARD_S = 900.0
N = 24


def wb(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True,
                          text=True, timeout=HANG_GUARD_S)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    stated = load_scene("dijk2003-office")
    world = mismatched_office(stated)
    rng = np.random.default_rng(41)
    path = tmp_path_factory.mktemp("rec") / "walk.usig"
    with open(path, "wb") as f:
        for i, p in enumerate(walk(world, N, 10.0, 0.8, rng)):
            c = world.capture(p, axis=tilted(stated.receiver_axis, 6.0, rng), snr_db=24.0,
                              seed=rng, t0_s=(0.0, 200e-6))
            f.write(encode_capture(CaptureFrame(seq=i, sample_rate_hz=250000,
                                                t0_ns=int(round(c.t0_s * 1e9)),
                                                samples=c.samples)))
            f.write(encode_annotation(AnnotationFrame(seq=i, data={
                "seq": i, "truth_m": [float(v) for v in p]})))
    return path


def test_refine_room_locates_later_captures_with_the_fit_and_writes_it(recording, tmp_path):
    out = tmp_path / "fitted.toml"
    r = wb("locate", "dijk2003-office", str(recording), "--json", "--refine-room",
           "--refine-every", "10", "--refine-window", "20", "--refine-room-out", str(out))
    assert r.returncode == 0, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    rows = [x for x in lines if "seq" in x]
    refits = [x["refit"] for x in lines if "refit" in x]
    summary = lines[-1]["summary"]
    assert len(rows) == N and all("scene_revision" in x for x in rows)
    accepted = [f for f in refits if f["accepted"]]
    assert accepted, refits
    # rows before the first accepted fit were located with the stated scene (revision 0),
    # the rows printed after it with a refined one
    first = next(i for i, x in enumerate(lines) if "refit" in x and x["refit"]["accepted"])
    before = [x["scene_revision"] for x in lines[:first] if "seq" in x]
    after = [x["scene_revision"] for x in lines[first:] if "seq" in x]
    assert set(before) == {0}
    if after:  # (the first accepted fit may be the last one, after the last capture)
        assert min(after) >= 1
    last = accepted[-1]
    assert summary["scene_revision"] == last["revision"] >= 1
    assert summary["refits"] == len(refits)
    assert "refine-room: revision 1" in r.stderr and f"wrote revision {last['revision']}" in r.stderr
    # the written scene: the last accepted fit, loadable, undetermined values as stated
    s = load_scene(out)
    text = out.read_text()
    assert text.startswith(f"# Calibrated online (revision {last['revision']})")
    t = last["parameters"]["temperature_c"]
    stated = load_scene("dijk2003-office")
    assert s.air.temperature_c == pytest.approx(t["fitted"] if t["determined"] else 20.0)
    for a, i in (("x", 0), ("y", 1), ("z", 2)):
        p = last["parameters"][f"room.size_m.{a}"]
        want = p["fitted"] if p["determined"] else stated.room.size_m[i]
        assert s.room.size_m[i] == pytest.approx(want)
    r2 = wb("locate", str(out), str(recording), "--frames", "2", "--json")
    assert r2.returncode == 0, r2.stderr


def test_tracked_refine_room_keeps_the_track_and_measures_with_the_fit(recording, tmp_path):
    """``locate --track --refine-room`` (issue 12's "the two together"): the tracker's rows
    carry scene_revision, the captures after an accepted refit are tracked with its scene,
    and the track goes on through the new revision (no capture after it lost)."""
    out = tmp_path / "fitted.toml"
    r = wb("locate", "dijk2003-office", str(recording), "--json", "--track", "--refine-room",
           "--refine-every", "10", "--refine-window", "12", "--refine-room-out", str(out))
    assert r.returncode == 0, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    rows = [x for x in lines if "seq" in x]
    assert len(rows) == N
    assert all("scene_revision" in x and "velocity_mps" in x and "coasted" in x for x in rows)
    refits = [x["refit"] for x in lines if "refit" in x]
    accepted = [f for f in refits if f["accepted"]]
    assert accepted, refits
    for f in refits:  # self mode's temperature profile along the valley, in every refit
        assert len(f["temperature_profile"]) >= 5
    first = next(i for i, x in enumerate(lines) if "refit" in x and x["refit"]["accepted"])
    assert {x["scene_revision"] for x in lines[:first] if "seq" in x} == {0}
    after = [x for x in lines[first:] if "seq" in x]
    assert after, "the first accepted refit came after the last capture"
    assert min(x["scene_revision"] for x in after) >= 1
    # the track is kept through the new revision: the captures after it are tracked, and
    # their error against the truth is no worse than a few centimetres
    assert all(x["status"] == "ok" and x["position_m"] is not None for x in after)
    frames, _ = open_recording(str(recording))  # (each truth follows its capture)
    truth = {fr.seq: fr.data["truth_m"] for fr in frames if isinstance(fr, AnnotationFrame)}
    err = [np.linalg.norm(np.subtract(x["position_m"], truth[x["seq"]])) for x in after]
    assert float(np.median(err)) < 0.05, err
    summary = lines[-1]["summary"]
    assert summary["scene_revision"] == accepted[-1]["revision"]
    assert load_scene(out).room.size_m == pytest.approx(
        [accepted[-1]["parameters"][f"room.size_m.{a}"]["fitted"] for a in "xyz"])


def test_refine_room_out_without_a_fit_is_an_error_after_the_results(tmp_path):
    rec = tmp_path / "three.usig"
    assert wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames", "3",
              "--seed", "1", "-o", str(rec)).returncode == 0
    out = tmp_path / "fitted.toml"
    r = wb("locate", "dijk2003-office", str(rec), "--refine-room", "--refine-room-out", str(out))
    assert r.returncode == 2
    assert r.stdout.count("\n") == 5  # header, three rows, summary: the results are complete
    assert "no fit yet" in r.stderr and "nothing written" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("workbench: error: --refine-room-out")
    assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (["--refine-room-out", "x.toml"], "--refine-room-out needs --refine-room"),
    (["--refine-every", "3"], "--refine-every needs --refine-room"),
    (["--refine-no-leave-one-out"], "--refine-no-leave-one-out needs --refine-room"),
    (["--refine-room", "--refine-window", "5"], "--refine-window must be at least 10"),
    (["--refine-room", "--refine-fit", "room.colour"], "unknown parameter 'room.colour'"),
])
def test_refine_options_are_checked(tmp_path, args, message):
    r = wb("locate", "dijk2003-office", str(tmp_path / "none.usig"), *args)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1


@pytest.mark.parametrize("viewer", [False, True], ids=["locate", "view"])
def test_the_leave_one_out_screen_is_on_unless_turned_off(viewer):
    """``locate`` and ``view`` share the refinement's options: the refit's leave-one-out
    screen of the room-size scan is on by default, --refine-no-leave-one-out turns it off."""
    import argparse

    from workbench.commands import _refine

    p = argparse.ArgumentParser()
    _refine.add_arguments(p, viewer=viewer)
    assert _refine.options_from(p.parse_args(["--refine-room"])).leave_one_out is True
    off = p.parse_args(["--refine-room", "--refine-no-leave-one-out"])
    _refine.check_arguments(off)
    assert _refine.options_from(off).leave_one_out is False


@pytest.mark.parametrize("track", [[], ["--track"]], ids=["untracked", "tracked"])
def test_live_refine_room_on_the_emulators_pty(track):
    """--serial: the refits run on their own thread while captures keep coming; the rows
    carry scene_revision and the summary counts the refits. (The emulator writes the
    scene's air into every frame, so the temperature is not fitted: a warning says so.)
    The same with --track: the tracker's rows, refined the same way."""
    import re

    root = Path(__file__).resolve().parents[1]
    dev = subprocess.Popen(
        [sys.executable, "-m", "workbench", "emulate", "dijk2003-office", "--pty", "--rx", "2.6",
         "1.7", "1.27", "--rate-hz", "2", "--seed", "5", "--frames", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=root)
    try:
        assert dev.stdout is not None
        m = re.fullmatch(r"device: (\S+)\n", dev.stdout.readline())
        assert m
        r = wb("locate", "dijk2003-office", "--serial", m.group(1), "--frames", "12", "--json",
               "--refine-room", "--refine-every", "10", "--refine-window", "10", *track)
    finally:
        dev.terminate()
        dev.communicate(timeout=60)
    assert r.returncode == 0, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    rows = [x for x in lines if "seq" in x]
    assert len(rows) == 12 and all(x["scene_revision"] >= 0 for x in rows)
    summary = lines[-1]["summary"]
    assert summary["refits"] >= 1 and summary["refits"] == sum("refit" in x for x in lines)
    assert "temperature_c is not fitted" in r.stderr
    if track:
        assert all("velocity_mps" in x for x in rows)
