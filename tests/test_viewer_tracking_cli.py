"""``workbench view``'s emulator walks the shipped path by default, and captures are tracked.

Issue 12, section 3: a new user sees a receiver move (the default emulator follows
``workbench/data/paths/office-walk.csv``); ``--rx`` holds the device still,
``--path FILE`` walks another path; ``--no-track`` starts with tracking off. No
browser here (tests/test_viewer_tracking.py has the browser).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from workbench.app.viewer import Viewer
from workbench.capture import ReplaySource
from workbench.cli import build_parser
from workbench.cli import main as cli_main
from workbench.commands.view import DEFAULT_WALK, build_viewer, default_walk
from workbench.device.emulator import EmulatorSource
from workbench.device.path import load_path
from workbench.scene import Room, load_scene


def viewer_of(*argv: str) -> Viewer:
    return build_viewer(build_parser().parse_args(["view", "--port", "0", *argv]))


def emulator(v: Viewer) -> EmulatorSource:
    assert isinstance(v.source, EmulatorSource)
    return v.source


def test_the_default_view_walks_the_shipped_path_and_tracks() -> None:
    v = viewer_of()
    assert v.source_kind == "emulator" and v.track
    emu = emulator(v).emulator
    assert emu.path is not None
    shipped = load_path(DEFAULT_WALK)
    np.testing.assert_allclose(emu.path.points_m, shipped.points_m)
    # the device moves: it stands for 2 s, then walks
    p0, p1, p2 = (emu.receiver(seq)[0] for seq in (0, 10, 60))
    np.testing.assert_allclose(p0, p1)
    assert np.linalg.norm(p2 - p0) > 1.0


def test_the_shipped_walk_is_a_closed_walk_inside_the_room() -> None:
    scene = load_scene("dijk2003-office")
    walk = load_path(DEFAULT_WALK)
    walk.check_inside(scene.room.size_m, avoid=scene.base_position_m)
    assert walk.times_s is not None
    np.testing.assert_allclose(walk.points_m[0], walk.points_m[-1])  # a loop does not jump
    speed = np.linalg.norm(np.diff(walk.points_m, axis=0), axis=1) / np.diff(walk.times_s)
    assert 0.6 < float(np.median(speed[speed > 0])) < 1.0 and speed.max() < 1.2  # a walker


def test_rx_holds_the_device_still() -> None:
    v = viewer_of("--rx", "1.0", "2.0", "1.1")
    emu = emulator(v).emulator
    assert emu.path is None
    for seq in (0, 50, 500):
        np.testing.assert_allclose(emu.receiver(seq)[0], [1.0, 2.0, 1.1])
    np.testing.assert_allclose(v.receiver_m, [1.0, 2.0, 1.1])


def test_path_walks_another_file(tmp_path: Path) -> None:
    f = tmp_path / "line.csv"
    f.write_text("t_s,x,y,z\n0,1.0,2.0,1.2\n2,2.0,2.0,1.2\n")
    emu = emulator(viewer_of("--path", str(f))).emulator
    assert emu.path is not None
    np.testing.assert_allclose(emu.receiver(10)[0], [1.5, 2.0, 1.2])


def test_no_track_starts_untracked() -> None:
    assert not viewer_of("--no-track").track


def test_the_walk_is_stretched_to_another_room() -> None:
    office = load_scene("dijk2003-office")
    small = office.replace(room=Room(size_m=(3.0, 4.0, 2.5), reflection=office.room.reflection))
    walk = default_walk(small)
    walk.check_inside(small.room.size_m)
    np.testing.assert_allclose(walk.points_m / [3.0, 4.0, 2.5],
                               load_path(DEFAULT_WALK).points_m / [3.73, 7.70, 2.97])


def run_view(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", "view", "--port", "0", *argv],
                          capture_output=True, text=True, timeout=120, env=os.environ)


def test_path_with_a_replay_is_one_line_error(tmp_path: Path) -> None:
    f = tmp_path / "walk.csv"
    f.write_text("x,y,z\n1,2,1\n")
    r = run_view("--replay", str(f), "--path", str(f))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--path is for the built-in emulator" in lines[0], r.stderr


def test_a_bad_path_file_is_one_line_error_naming_the_line(tmp_path: Path) -> None:
    f = tmp_path / "walk.csv"
    f.write_text("t_s,x,y,z\n0,1,2,1\n1,1,abc,1\n")
    r = run_view("--path", str(f))
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "walk.csv" in lines[0] and "3" in lines[0], r.stderr


def test_a_replay_is_tracked_by_default(tmp_path: Path) -> None:
    """Replayed captures go through the tracker: the first acquires a track, the next are
    tracked by a local search about the prediction."""
    rec = tmp_path / "still.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames",
                     "4", "--seed", "2", "-o", str(rec)]) == 0
    v = Viewer(load_scene("dijk2003-office"), source=ReplaySource(rec, rate_hz=None),
               source_kind="replay", port=0, require_client=False)
    v.replay_control(paused=True)
    with v:
        for k in range(1, 5):  # one step at a time: none is skipped while one is tracked
            v.replay_control(step=True)
            end = time.monotonic() + 120
            while v.captures_shown < k and time.monotonic() < end:
                time.sleep(0.05)
            assert v.wait_idle(60)
        tr = v.tracking
        assert tr is not None and v.captures_shown == 4, v.errors
        assert tr.stats.tracked == 4 and tr.stats.untracked == 0
        assert tr.stats.words.get("acquired") == 1 and tr.stats.words.get("tracked") == 3
        cv = v.last_capture
        assert cv is not None and cv.result.message.startswith("tracked")
        assert tr.last_update is not None and tr.last_update.searched == "local"
        np.testing.assert_allclose(cv.result.position_m, tr.last_update.position_m)
        assert cv.error_m is not None and cv.error_m < 0.05
        # the capture's signature is the measured one of the plot (Session.remember)
        assert v.session is not None and v.session.measured is not None
        assert len(tr.trail) == 4


@pytest.mark.parametrize("flag", ["--no-track"])
def test_help_names_the_walk_and_the_toggle(flag: str) -> None:
    r = subprocess.run([sys.executable, "-m", "workbench", "view", "--help"],
                       capture_output=True, text=True, timeout=60, env=os.environ)
    assert r.returncode == 0 and flag in r.stdout and "office-walk.csv" in r.stdout
