"""The [[obstacles]] scene format: the shipped furnished office, the person mesh, one-line errors."""

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from workbench.errors import SceneError
from workbench.scene import PERSON_MESH, box_obstacle, check_receiver, load_scene, person_obstacle

ROOT = Path(__file__).resolve().parents[1]
OFFICE = ROOT / "scenes" / "dijk2003-office.toml"


def scene_text(obstacles: str) -> str:
    return OFFICE.read_text() + "\n" + obstacles


def write(tmp_path, obstacles: str) -> Path:
    p = tmp_path / "room.toml"
    p.write_text(scene_text(obstacles))
    return p


TABLE = '''
[[obstacles]]
name = "table"
kind = "box"
min_m = [1.4, 3.2, 0.72]
max_m = [2.6, 4.0, 0.76]
reflection = 0.6
'''


def test_furnished_office_loads_three_obstacles():
    s = load_scene("dijk2003-office-furnished")
    assert [o.name for o in s.obstacles] == ["table", "shelf", "cabinet"]
    assert [o.kind for o in s.obstacles] == ["box", "box", "mesh"]
    cab = s.obstacles[2]
    assert np.allclose(np.array(cab.max_m) - np.array(cab.min_m), [0.45, 1.2, 1.9], atol=1e-6)
    assert len(cab.planes) == 6  # the mesh's 12 triangles merge into the box's 6 planes
    assert s.obstacles[0].min_m == (1.4, 3.2, 0.72) and s.obstacles[0].reflection == 0.6
    hash(s)  # scenes stay hashable with meshes in them


def test_mesh_file_relative_to_the_scene_file(tmp_path):
    m = trimesh.creation.box(bounds=[[1.0, 1.0, 0.0], [1.5, 1.4, 0.8]])
    (tmp_path / "meshes").mkdir()
    m.export(tmp_path / "meshes" / "crate.ply")
    p = write(tmp_path, '[[obstacles]]\nname = "crate"\nkind = "mesh"\nfile = "meshes/crate.ply"\n')
    s = load_scene(p)
    assert s.obstacles[0].kind == "mesh" and s.obstacles[0].reflection == 0.5
    assert s.obstacle_at([1.2, 1.2, 0.4]) == "crate" and s.obstacle_at([1.2, 1.2, 0.9]) is None


def open_mesh(tmp_path) -> Path:
    m = trimesh.creation.box(bounds=[[1.0, 1.0, 0.0], [1.5, 1.4, 0.8]])
    m.update_faces(np.arange(len(m.faces)) != 0)  # a hole
    p = tmp_path / "open.stl"
    m.export(p)
    return p


BAD = [
    ("outside", TABLE.replace("[2.6, 4.0, 0.76]", "[2.6, 8.0, 0.76]"), "obstacles[0]", "outside the room"),
    ("inverted", TABLE.replace("[2.6, 4.0, 0.76]", "[1.0, 4.0, 0.76]"), "obstacles[0].max_m", "must exceed"),
    ("nonfinite", TABLE.replace("[1.4, 3.2, 0.72]", "[nan, 3.2, 0.72]"), "obstacles[0].min_m", "finite"),
    ("gamma", TABLE.replace("reflection = 0.6", "reflection = 1.2"), "obstacles[0].reflection", "1.2"),
    ("kind", TABLE.replace('"box"', '"sphere"'), "obstacles[0].kind", "'sphere'"),
    ("key", TABLE + 'colour = "red"\n', "obstacles[0].colour", "unknown key"),
    ("duplicate", TABLE + TABLE, "obstacles[1].name", "duplicate"),
    ("base", TABLE.replace("[1.4, 3.2, 0.72]", "[0.5, 0.0, 2.5]").replace("[2.6, 4.0, 0.76]",
                                                                          "[1.5, 0.5, 2.97]"),
     "obstacles[0]", "base station"),
    ("missing", '[[obstacles]]\nname = "c"\nkind = "mesh"\nfile = "nope.stl"\n', "obstacles[0].file",
     "does not exist"),
]


@pytest.mark.parametrize(("case", "text", "key", "shown"), BAD, ids=[b[0] for b in BAD])
def test_bad_obstacle_is_one_clear_error(tmp_path, case, text, key, shown):
    p = write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        load_scene(p)
    msg = str(info.value)
    assert str(p) in msg and key in msg and shown in msg and "\n" not in msg


def test_open_mesh_is_rejected(tmp_path):
    path = open_mesh(tmp_path)
    p = write(tmp_path, f'[[obstacles]]\nname = "c"\nkind = "mesh"\nfile = "{path.name}"\n')
    with pytest.raises(SceneError, match=r"obstacles\[0\].file.*not watertight"):
        load_scene(p)


def test_receiver_inside_an_obstacle():
    s = load_scene("dijk2003-office-furnished")
    with pytest.raises(SceneError, match="cabinet.*receiver .* is inside it"):
        check_receiver(s, [3.5, 5.5, 1.0])
    check_receiver(s, [2.0, 3.6, 1.0])  # above the table: fine


def test_person_mesh_is_a_watertight_body_and_contains_agrees_with_trimesh():
    m = trimesh.load(ROOT / "assets" / PERSON_MESH, force="mesh")
    assert m.is_watertight and m.volume > 0
    np.testing.assert_allclose(m.extents, [0.45, 0.30, 1.80], atol=1e-6)
    p = person_obstacle(1.8, 2.6)
    assert p.min_m[2] == pytest.approx(0.0) and p.max_m[2] == pytest.approx(1.8)
    rng = np.random.default_rng(5)
    pts = rng.uniform(np.array(p.min_m) - 0.05, np.array(p.max_m) + 0.05, size=(400, 3))
    ref = trimesh.Trimesh(p.vertices, p.faces).contains(pts)  # ray-parity, an independent test
    assert 50 < ref.sum() < 350
    np.testing.assert_array_equal(p.contains(pts), ref)


def test_with_obstacles_validates(office):
    with pytest.raises(SceneError, match="outside the room"):
        office.with_obstacles(box_obstacle("big", [0, 0, 0], [4.0, 1.0, 1.0]))
    with pytest.raises(SceneError, match="base station"):
        office.with_obstacles(box_obstacle("hat", [0.9, 0.0, 2.9], [1.0, 0.1, 2.97]))


def test_cli_error_for_receiver_in_obstacle_is_one_line():
    r = subprocess.run([sys.executable, "-m", "workbench", "rays", "dijk2003-office-furnished",
                        "--rx", "3.5", "5.5", "1.0"], capture_output=True, text=True)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "cabinet" in lines[0] and "Traceback" not in r.stderr


def test_shipped_scene_file_documents_itself():
    data = tomllib.loads((ROOT / "scenes" / "dijk2003-office-furnished.toml").read_text())
    assert len(data["obstacles"]) == 3
