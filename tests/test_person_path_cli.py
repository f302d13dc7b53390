"""--person-path: a person walking through the synthesised world, not in the locator's scene.

Each capture of a walk is checked against an independent run: the capture the same
command makes with ``--person X Y`` standing where the walk puts the person then
(no noise: the same samples within one ADC count). The walk is checked once, at the
boundary, with one-line errors naming the file and line.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_device_pty import Device, read_all

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    SerialSource,
    SourceState,
    paired,
    read_usig,
)
from workbench.device import Emulator
from workbench.device.errors import PathFileError
from workbench.device.path import parse_path
from workbench.device.person import PersonWalk
from workbench.match.evaluate import make_set
from workbench.physics.rays import arrivals
from workbench.scene import load_scene, person_obstacle

RX = np.array([1.6, 3.2, 1.2])


def wb(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    r = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(r.stderr)
    return r


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


def on_los() -> tuple[float, float]:
    """Nine tenths along the LoS to RX in plan view: there the person blocks it."""
    s = load_scene("dijk2003-office")
    base = np.asarray(s.base_position_m)
    px, py = (base + 0.9 * (RX - base))[:2]
    assert 0 not in arrivals(s.with_obstacles(person_obstacle(px, py)), RX).order.tolist()
    return float(px), float(py)


def samples_with_person(tmp_path: Path, x: float, y: float) -> np.ndarray:
    out = tmp_path / f"p{x:.3f}-{y:.3f}.usig"
    wb("simulate", "dijk2003-office", "--rx", *map(str, RX), "--snr-db", "inf", "--person",
       repr(x), repr(y), "-o", str(out))
    frames, _ = read_usig(out)
    cap = frames[1]
    assert isinstance(cap, CaptureFrame)
    return np.asarray(cap.samples, dtype=int)


def test_simulate_walks_the_person_capture_by_capture(tmp_path: Path) -> None:
    px, py = on_los()
    walk = tmp_path / "walk.csv"  # x,y: one waypoint per capture
    stops = [(0.8, 5.5), (px, py), (3.0, 6.5)]
    walk.write_text("# a person crossing the line of sight\nx,y\n"
                    + "".join(f"{x!r},{y!r}\n" for x, y in stops))
    out = tmp_path / "w.usig"
    wb("simulate", "dijk2003-office", "--rx", *map(str, RX), "--snr-db", "inf", "--frames", "3",
       "--person-path", str(walk), "-o", str(out))
    frames, _ = read_usig(out)
    caps = [f for f in frames if isinstance(f, CaptureFrame)]
    notes = [f for f in frames if isinstance(f, AnnotationFrame)]
    assert len(caps) == 3
    for k, (x, y) in enumerate(stops):
        assert notes[k].data["person_m"] == pytest.approx([x, y], abs=1e-12)
        assert notes[k].data["t_s"] == pytest.approx(k / 10)
        want = samples_with_person(tmp_path, x, y)
        got = np.asarray(caps[k].samples, dtype=int)
        assert np.max(np.abs(got - want)) <= 1, k  # the same world, capture by capture
    # the person on the LoS changes the capture: the walk is not one world
    assert not np.array_equal(caps[0].samples, caps[1].samples)


def test_a_timed_walk_is_interpolated_at_ten_captures_a_second(tmp_path: Path) -> None:
    walk = tmp_path / "walk.csv"
    walk.write_text("t_s,x,y\n0.0,1.0,5.0\n1.0,3.0,5.0\n")
    out = tmp_path / "t.usig"
    wb("simulate", "dijk2003-office", "--rx", *map(str, RX), "--snr-db", "inf", "--frames", "6",
       "--person-path", str(walk), "-o", str(out))
    frames, _ = read_usig(out)
    notes = [f for f in frames if isinstance(f, AnnotationFrame)]
    caps = [f for f in frames if isinstance(f, CaptureFrame)]
    np.testing.assert_allclose([n.data["person_m"] for n in notes],
                               [[1.0 + 0.2 * k, 5.0] for k in range(6)], atol=1e-12)
    got = np.asarray(caps[5].samples, dtype=int)
    assert np.max(np.abs(got - samples_with_person(tmp_path, 2.0, 5.0))) <= 1


@pytest.mark.parametrize(("text", "words"), [
    ("t_s,x,y\n0,2.6,1.0\n1.0,2.6,3.0\n", "line 2: walking from [2.6, 1.0] to [2.6, 3.0]"),
    ("t_s,x,y\n0,0.1,3.0\n", "line 2: the person at [0.1, 3.0]"),
    ("t_s,x,y,z\n0,1,3,1\n", "line 1: header must be 't_s,x,y' or 'x,y'"),
    ("x,y\n1,abc\n", "line 2: 'abc' is not a number"),
    ("t_s,x,y\n0,1,3\n0,2,3\n", "line 3: t_s must increase strictly"),
    ("# nothing\n", "no waypoints"),
])
def test_bad_walks_fail_with_one_line_naming_the_line(tmp_path: Path, text: str,
                                                      words: str) -> None:
    walk = tmp_path / "bad.csv"
    walk.write_text(text)
    line = one_line_error(wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27",
                             "--person-path", str(walk), "-o", str(tmp_path / "x.usig"),
                             check=False))
    assert str(walk) in line and words in line, line
    assert not (tmp_path / "x.usig").exists()


def test_person_and_person_path_exclude_each_other_and_a_missing_file_is_named(
        tmp_path: Path) -> None:
    walk = tmp_path / "walk.csv"
    walk.write_text("x,y\n1,3\n")
    line = one_line_error(wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27",
                             "--person", "1", "2", "--person-path", str(walk), "-o",
                             str(tmp_path / "x.usig"), check=False))
    assert "at most one of --person" in line
    line = one_line_error(wb("evaluate", "dijk2003-office", "--positions", "1", "--person-path",
                             str(tmp_path / "nope.csv"), check=False))
    assert "nope.csv" in line and "cannot read" in line


def test_an_untimed_walk_is_checked_at_its_waypoints_only(tmp_path: Path) -> None:
    """One waypoint per capture: the person is never between two, so a jump past the
    receiver is allowed, and a waypoint on it is not."""
    walk = tmp_path / "jump.csv"
    walk.write_text("x,y\n2.6,1.0\n2.6,3.0\n")
    wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames", "2",
       "--person-path", str(walk), "-o", str(tmp_path / "j.usig"))
    walk.write_text("x,y\n2.6,1.0\n2.65,1.72\n")
    line = one_line_error(wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27",
                             "--person-path", str(walk), "-o", str(tmp_path / "k.usig"),
                             check=False))
    assert "line 3" in line and "receiver" in line


def test_evaluate_with_a_walking_person(tmp_path: Path) -> None:
    walk = tmp_path / "walk.csv"
    walk.write_text("t_s,x,y\n0,1.0,2.0\n0.2,2.5,5.0\n")
    r = wb("evaluate", "dijk2003-office", "--positions", "3", "--seed", "2", "--person-path",
           str(walk), "--json")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["summary"]["captures"] == 3


def test_make_set_synthesises_each_capture_in_its_own_world() -> None:
    """Capture i of a walk's set is capture i of a set whose world has the person standing
    where the walk puts it at i (the random draws do not depend on the world)."""
    s = load_scene("dijk2003-office")
    walk = PersonWalk(path=parse_path("x,y\n1.2,2.2\n1.9,2.9\n2.6,3.6\n", plan=True),
                      body=person_obstacle(0.0, 0.0))
    caps = make_set(s, 3, seed=4, world_at=lambda i: walk.world(s, i))
    plain = make_set(s, 3, seed=4)
    for i in range(3):
        x, y = walk.position(i)
        alone = make_set(s, 3, seed=4,
                         world_at=lambda _j, x=x, y=y: s.with_obstacles(person_obstacle(x, y)))
        np.testing.assert_array_equal(caps[i].truth_m, plain[i].truth_m)
        assert np.max(np.abs(caps[i].samples.astype(int) - alone[i].samples.astype(int))) <= 1
    assert any(not np.array_equal(c.samples, q.samples) for c, q in zip(caps, plain, strict=True))


def test_the_emulator_walks_the_person(tmp_path: Path) -> None:
    """The core: capture k of a walk is the capture of a world with the person standing
    where the walk puts it at k / rate (no noise)."""
    s = load_scene("dijk2003-office")
    walk_file = tmp_path / "walk.csv"
    walk_file.write_text("t_s,x,y\n0,1.0,4.5\n0.5,3.5,4.5\n")
    walk = PersonWalk.load(walk_file)
    walk.check(s, receiver_m=RX)
    emu = Emulator(s, receiver_m=RX, rate_hz=10.0, snr_db=None, person=walk)
    for k in range(4):
        ann, cap = emu.next_frames()
        x, y = 1.0 + 0.5 * k, 4.5
        assert ann.data["person_m"] == pytest.approx([x, y])
        still = Emulator(s.with_obstacles(person_obstacle(x, y)), receiver_m=RX, snr_db=None)
        _, ref = still.next_frames()
        assert np.max(np.abs(cap.samples.astype(int) - ref.samples.astype(int))) <= 1, k
    with pytest.raises(PathFileError, match="holds the receiver"):
        walk.check_captures([[1.5, 4.5, 1.0]] * 3)  # at capture 1 the person stands there


def test_emulate_streams_a_walk_on_a_pty(tmp_path: Path) -> None:
    walk_file = tmp_path / "walk.csv"
    walk_file.write_text("t_s,x,y\n0,1.0,4.5\n0.5,3.5,4.5\n")
    dev = Device("--rx", "2.6", "1.7", "1.27", "--rate-hz", "20", "--seed", "1", "--frames", "4",
                 "--person-path", str(walk_file))
    try:
        with SerialSource(dev.path, baudrate=921_600, max_queue=1000, reconnect=False) as src:
            assert src.wait_for_state(SourceState.CONNECTED, 60)
            frames = read_all(src, dev)
        dev.finish()
    finally:
        dev.kill()
    pairs = list(paired(frames))
    assert [c.seq for c, _ in pairs] == [0, 1, 2, 3]
    walk = PersonWalk.load(walk_file)
    ref = Emulator(load_scene("dijk2003-office"), receiver_m=[2.6, 1.7, 1.27], rate_hz=20.0,
                   seed=1, person=walk)
    for cap, ann in pairs:
        r_ann, r_cap = ref.next_frames()
        assert cap == r_cap and ann == r_ann
        assert ann is not None and ann.data["person_m"] == pytest.approx(
            [float(np.interp(cap.seq / 20, [0, 0.5], [1.0, 3.5])), 4.5])


def test_emulate_refuses_a_walk_with_a_path_and_no_frames(tmp_path: Path) -> None:
    walk = tmp_path / "walk.csv"
    walk.write_text("x,y\n1.5,4.5\n")  # standing still where the receiver goes next
    rpath = tmp_path / "rx.csv"
    rpath.write_text("x,y,z\n2.6,1.7,1.27\n1.5,4.5,1.0\n")
    line = one_line_error(wb("emulate", "dijk2003-office", "--path", str(rpath), "--person-path",
                             str(walk), "--no-wait", check=False))
    assert "needs --frames" in line
    line = one_line_error(wb("emulate", "dijk2003-office", "--path", str(rpath), "--person-path",
                             str(walk), "--frames", "3", "--no-wait", check=False))
    assert "at capture 1" in line and "holds the receiver" in line
