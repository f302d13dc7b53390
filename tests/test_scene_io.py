"""Scene serialiser: every scene written by scene_to_toml loads back equal."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.scene import Room, Transducer, load_scene, shipped_scene_dir
from workbench.scene_io import scene_to_toml, write_scene

finite = st.floats(min_value=0.01, max_value=50.0, allow_nan=False, allow_infinity=False)


def _same(a, b):
    return dataclasses.replace(a, source="") == dataclasses.replace(b, source="")


def test_shipped_scene_round_trips(tmp_path, office):
    p = write_scene(office, tmp_path / "out.toml", header="fitted by a test\nsecond line")
    text = p.read_text()
    assert text.startswith("# fitted by a test\n# second line\n")
    assert _same(load_scene(p), office)


def test_every_shipped_scene_round_trips(tmp_path):
    for f in sorted(shipped_scene_dir().glob("*.toml")):
        s = load_scene(f)
        p = write_scene(s, tmp_path / f.name)
        assert _same(load_scene(p), s), f.name


@settings(max_examples=40, deadline=None)
@given(size=st.tuples(finite, finite, finite),
       gam=st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6),
       temp=st.floats(-50, 60), hum=st.floats(0, 100), fc=st.floats(1e3, 1e5), q=finite,
       frac=st.tuples(st.floats(0.01, 0.99), st.floats(0.01, 0.99), st.floats(0.01, 0.99)),
       axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 1)))
def test_random_scenes_round_trip(tmp_path_factory, office, size, gam, temp, hum, fc, q, frac, axis):
    ax = np.asarray(axis) / np.linalg.norm(axis)
    s = office.replace(
        name='odd "name"', room=Room(size_m=size, reflection=tuple(gam)),
        base_position_m=tuple(f * L for f, L in zip(frac, size, strict=True)),
        base_axis=tuple(float(v) for v in ax),
        transmitter=dataclasses.replace(office.transmitter, center_hz=fc, q=q)).with_air(
        temperature_c=temp, humidity_pct=hum)
    p = write_scene(s, tmp_path_factory.mktemp("s") / "x.toml")
    back = load_scene(p)
    assert back.room == s.room and back.air == s.air and back.transmitter == s.transmitter
    assert back.base_position_m == s.base_position_m and back.name == s.name
    np.testing.assert_allclose(back.base_axis, s.base_axis, rtol=0, atol=1e-15)


def test_measured_response_is_referred_to_by_path(tmp_path, office):
    h = tmp_path / "h.csv"
    h.write_text("0.0\n1.0\n0.5\n-0.2\n")
    s = office.replace(receiver=Transducer(kind="file", piston_radius_m=0.004, path=str(h),
                                           sample_rate_hz=250000.0, response=(0.0, 1.0, 0.5, -0.2)))
    back = load_scene(write_scene(s, tmp_path / "m.toml"))
    assert back.receiver == s.receiver


def test_text_parses_without_a_file(office):
    import tomllib

    from workbench.scene import parse_scene

    assert _same(parse_scene(tomllib.loads(scene_to_toml(office))), office)
