"""Scene loading: the shipped scene, and one clear error per kind of bad input."""

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from workbench.errors import SceneError
from workbench.scene import SURFACES, find_scene, load_scene, shipped_scene_dir, shipped_scenes

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "workbench" / "data" / "scenes" / "dijk2003-office.toml"


def test_shipped_scene_is_the_papers_room():
    s = load_scene(SHIPPED)
    assert s.room.size_m == (3.73, 7.70, 2.97)
    assert s.base_position_m == (0.95, 0.04, 2.95)
    assert s.receiver_axis == (0.0, -1.0, 0.0)
    assert s.room.reflection == (1.0,) * 6
    assert s.signal.decimation == 5
    assert s.base_axis == pytest.approx((0.0, 0.8, -0.6))


def test_bare_name_found_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert load_scene("dijk2003-office").name == "dijk2003-office"
    assert find_scene("dijk2003-office.toml").is_file()
    assert "dijk2003-office" in shipped_scenes()
    assert find_scene(Path("dijk2003-office")) == SHIPPED


def test_shipped_name_ignores_a_local_file_of_the_same_name(tmp_path):
    """Regression: find_scene() looked in ./scenes first, so the working directory chose the file."""
    body = SHIPPED.read_text().replace("size_m = [3.73, 7.70, 2.97]", "size_m = [5.0, 5.0, 3.0]")
    assert body != SHIPPED.read_text()
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "dijk2003-office.toml").write_text(body)
    (tmp_path / "dijk2003-office.toml").write_text(body)
    code = ("from workbench.scene import load_scene; import sys; "
            "print(load_scene(sys.argv[1]).room.size_m, load_scene(sys.argv[2]).room.size_m)")
    r = subprocess.run([sys.executable, "-c", code, "dijk2003-office", "dijk2003-office.toml"],
                       cwd=tmp_path, capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["(3.73,", "7.7,", "2.97)", "(3.73,", "7.7,", "2.97)"]
    # the local file is still reachable, as a path
    r = subprocess.run([sys.executable, "-c", code, "./dijk2003-office.toml", "scenes/dijk2003-office.toml"],
                       cwd=tmp_path, capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["(5.0,", "5.0,", "3.0)", "(5.0,", "5.0,", "3.0)"]


def test_one_file_per_shipped_scene_and_the_wheel_holds_it(tmp_path):
    """The package folder is the only copy (no symlink, no ./scenes twin), and a wheel ships it.

    setuptools' ``build_py`` is the step of ``pip wheel`` that lays out the
    package files; run alone it needs neither the network nor the ``wheel``
    package (``pip wheel . --no-deps`` gives the same files).
    """
    assert not shipped_scene_dir().is_symlink() and not (ROOT / "scenes").exists()
    code = ("import sys; from setuptools.dist import Distribution; "
            "d = Distribution({'script_name': 'setup.py'}); d.parse_config_files(); "
            "c = d.get_command_obj('build_py'); c.build_lib = sys.argv[1]; d.run_command('build_py')")
    r = subprocess.run([sys.executable, "-W", "ignore", "-c", code, str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    built = tmp_path / "workbench" / "data" / "scenes"
    assert sorted(p.name for p in built.glob("*.toml")) == [f"{n}.toml" for n in shipped_scenes()]
    assert (built / "dijk2003-office.toml").read_bytes() == SHIPPED.read_bytes()


def test_axis_is_normalised(tmp_path):
    s = load_scene(write(tmp_path, edit(lambda d: d["base_station"].__setitem__("axis", [0, 2, 0]))))
    assert s.base_axis == (0.0, 1.0, 0.0)


def base() -> dict:
    return tomllib.loads(SHIPPED.read_text())


def edit(fn):
    d = base()
    fn(d)
    return d


def write(tmp_path, data) -> Path:
    lines = []

    def emit(table, prefix):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {toml_value(v)}")
        for k, v in table.items():
            if isinstance(v, dict):
                emit(v, f"{prefix}.{k}" if prefix else k)

    emit(data, "")
    p = tmp_path / "scene.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def set_(path, value):
    def fn(d):
        t = d
        for k in path[:-1]:
            t = t[k]
        t[path[-1]] = value
    return fn


def drop(path):
    def fn(d):
        t = d
        for k in path[:-1]:
            t = t[k]
        del t[path[-1]]
    return fn


BAD = [
    (drop(("room", "size_m")), "room.size_m", "missing key"),
    (set_(("room", "size_m"), [3.0, 4.0]), "room.size_m", "[3.0, 4.0]"),
    (set_(("room", "size_m"), "big"), "room.size_m", "'big'"),
    (set_(("room", "size_m"), [3.0, -1.0, 2.0]), "room.size_m", "-1.0"),
    (set_(("base_station", "position_m"), [0.95, 9.0, 2.95]), "base_station.position_m", "9.0"),
    (set_(("base_station", "axis"), [0.0, 0.0, 0.0]), "base_station.axis", "zero vector"),
    (set_(("receiver", "axis"), [0, 0, 0]), "receiver.axis", "zero vector"),
    (set_(("room", "reflection", "z0"), 1.5), "room.reflection.z0", "1.5"),
    (set_(("room", "reflection", "x1"), -0.1), "room.reflection.x1", "-0.1"),
    (set_(("signal", "adc_rate_hz"), 0), "signal.adc_rate_hz", "0"),
    (set_(("signal", "signature_rate_hz"), -5), "signal.signature_rate_hz", "-5"),
    (set_(("signal", "signature_rate_hz"), 60000), "signal.signature_rate_hz", "60000"),
    (set_(("signal", "adc_rate_hz"), 250000.5), "signal.adc_rate_hz", "250000.5"),
    (set_(("air", "temperature_c"), "warm"), "air.temperature_c", "'warm'"),
    (set_(("air", "humidity_pct"), 140.0), "air.humidity_pct", "140.0"),
    (set_(("transducers", "transmitter", "q"), 0.0), "transducers.transmitter.q", "0.0"),
    (set_(("transducers", "receiver", "kind"), "laser"), "transducers.receiver.kind", "'laser'"),
    (set_(("room", "colour"), "blue"), "room.colour", "unknown key"),
    (drop(("base_station",)), "base_station", "missing table"),
]


@pytest.mark.parametrize(("change", "key", "shown"), BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_scene_names_file_key_and_value(tmp_path, change, key, shown):
    path = write(tmp_path, edit(change))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    msg = str(info.value)
    assert str(path) in msg and key in msg and shown in msg


def test_not_toml_and_missing_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = \n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(p)
    with pytest.raises(SceneError, match="no such scene"):
        load_scene(tmp_path / "absent.toml")


def test_file_transducer(tmp_path):
    ir = tmp_path / "ir.csv"
    ir.write_text("\n".join(["0", "1", "0.5", "-0.25", "0.1"]))
    d = edit(set_(("transducers", "receiver"), {"kind": "file", "path": str(ir),
                                                "sample_rate_hz": 1e6, "piston_radius_m": 0.005}))
    s = load_scene(write(tmp_path, d))
    assert s.receiver.kind == "file" and s.receiver.response == (0.0, 1.0, 0.5, -0.25, 0.1)
    d["transducers"]["receiver"]["path"] = str(tmp_path / "missing.csv")
    with pytest.raises(SceneError, match="transducers.receiver.path"):
        load_scene(write(tmp_path, d))


def test_cli_reports_scene_error_in_one_line(tmp_path):
    path = write(tmp_path, edit(set_(("room", "reflection", "z0"), 2.0)))
    r = subprocess.run([sys.executable, "-m", "workbench", "rays", str(path), "--rx", "1", "1", "1"],
                       capture_output=True, text=True)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "room.reflection.z0" in lines[0] and "Traceback" not in r.stderr


def test_surfaces_order():
    assert SURFACES == ("x0", "x1", "y0", "y1", "z0", "z1")
