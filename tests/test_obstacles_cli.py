"""The command line with obstacles: rays lists no blocked path and names obstacle reflections;
--person puts a person in the synthesised world only."""

import json
import subprocess
import sys

import numpy as np
import pytest

from workbench.capture import AnnotationFrame, CaptureFrame, read_usig
from workbench.physics.rays import arrivals
from workbench.scene import holder_obstacle, load_scene, person_obstacle


def wb(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(r.stderr)
    return r


def test_rays_under_the_table_has_no_los_and_names_the_table():
    under = json.loads(wb("rays", "dijk2003-office-furnished", "--rx", "2.0", "3.6", "0.5",
                          "--json").stdout)
    assert all(r["order"] > 0 for r in under)  # the table top hides the base station
    above = json.loads(wb("rays", "dijk2003-office-furnished", "--rx", "2.0", "3.6", "1.0",
                          "--json").stdout)
    assert above[0]["order"] == 0
    table = [r for r in above if r["obstacle"] == "table"]
    assert len(table) == 1 and table[0]["order"] == 1 and table[0]["walls"] == {}
    empty = json.loads(wb("rays", "dijk2003-office", "--rx", "2.0", "3.6", "1.0", "--json").stdout)
    assert len(above) - 1 < len(empty)  # blocked paths are gone
    out = wb("rays", "dijk2003-office-furnished", "--rx", "2.0", "3.6", "1.0", "--limit", "8").stdout
    assert any(line.rstrip().endswith("table") for line in out.splitlines())


def test_simulate_with_a_person_on_the_line_of_sight(tmp_path):
    s = load_scene("dijk2003-office")
    rx = np.array([1.6, 3.2, 1.2])
    base = np.array(s.base_position_m)
    # the person nine tenths along the LoS in plan view, where the LoS is 1.38 m high: the
    # torso blocks the direct sound
    px, py = (base + 0.9 * (rx - base))[:2]
    assert 0 in arrivals(s, rx).order.tolist()
    assert 0 not in arrivals(s.with_obstacles(person_obstacle(px, py)), rx).order.tolist()
    a, b = tmp_path / "a.usig", tmp_path / "b.usig"
    wb("simulate", "dijk2003-office", "--rx", *map(str, rx), "--seed", "3", "--snr-db", "inf",
       "-o", str(a))
    wb("simulate", "dijk2003-office", "--rx", *map(str, rx), "--seed", "3", "--snr-db", "inf",
       "--person", str(px), str(py), "-o", str(b))
    fa, _ = read_usig(a)
    fb, _ = read_usig(b)
    assert isinstance(fb[0], AnnotationFrame) and fb[0].data["person_m"] == [px, py]
    assert isinstance(fa[1], CaptureFrame) and isinstance(fb[1], CaptureFrame)
    assert not np.array_equal(fa[1].samples, fb[1].samples)
    # the receiver may not stand inside the person
    r = wb("simulate", "dijk2003-office", "--rx", str(px), str(py), "1.0", "--person", str(px),
           str(py), "-o", str(tmp_path / "c.usig"), check=False)
    assert r.returncode != 0 and "person" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_evaluate_accepts_a_person_unknown_to_the_locator(tmp_path):
    r = wb("evaluate", "dijk2003-office", "--positions", "1", "--seed", "5", "--person", "1.8",
           "2.6", "--figures", str(tmp_path / "ev"), "--json")
    summary = json.loads(r.stdout.strip().splitlines()[-1])["summary"]
    assert summary  # ran: one capture synthesised with the person, located without it
    bad = wb("evaluate", "dijk2003-office", "--positions", "1", "--person", "9", "2",
             "--figures", str(tmp_path / "ev"), check=False)
    assert bad.returncode != 0 and "outside the room" in bad.stderr


def test_holder_body_blocks_the_los_of_a_receiver_held_low(tmp_path):
    s = load_scene("dijk2003-office")
    rx = np.array([1.9, 3.5, 1.1])
    body = holder_obstacle(s.base_position_m, rx)
    centre = 0.5 * (np.array(body.min_m) + np.array(body.max_m))
    to_base = np.array(s.base_position_m)[:2] - rx[:2]
    assert np.dot(centre[:2] - rx[:2], to_base) > 0  # on the base station's side
    assert np.linalg.norm(centre[:2] - rx[:2]) == pytest.approx(0.25, abs=0.01)
    assert 0 not in arrivals(s.with_obstacles(body), rx).order.tolist()
    out = tmp_path / "h.usig"
    wb("simulate", "dijk2003-office", "--rx", *map(str, rx), "--holder", "-o", str(out))
    frames, _ = read_usig(out)
    assert frames[0].data["holder"] is True
