"""The waypoint CSV parser of the emulator's receiver paths (real files, hypothesis)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.device import PathFileError, ReceiverPath, load_path, parse_path
from workbench.scene import Scene

coord = st.floats(min_value=0.0, max_value=3.0, allow_nan=False, width=32)
point = st.tuples(coord, coord, coord)


def fmt(v: float) -> str:
    return repr(float(v))


@given(points=st.lists(point, min_size=1, max_size=20), header=st.booleans(),
       steps=st.lists(st.floats(min_value=0.01, max_value=5.0), min_size=20, max_size=20))
def test_timed_rows_round_trip(points: list[tuple[float, float, float]], header: bool,
                               steps: list[float]) -> None:
    times = np.cumsum([0.0] + steps[: len(points) - 1]) + 1.5
    lines = ["# a path", ""] + (["t_s, x, y, z"] if header else [])
    lines += [",".join(fmt(v) for v in (t, *p)) for t, p in zip(times, points, strict=True)]
    path = parse_path("\n".join(lines), source="p.csv")
    assert len(path) == len(points)
    np.testing.assert_array_equal(path.points_m, np.asarray(points, dtype=float))
    assert path.times_s is not None
    np.testing.assert_allclose(path.times_s, times - times[0])
    first = 4 if header else 3
    assert path.lines == tuple(range(first, first + len(points)))


@given(points=st.lists(point, min_size=1, max_size=10),
       bad=st.sampled_from(["1,2", "1,2,3,4,5", "a,b,c", "1,nan,2", "1,inf,2", "1,,2"]),
       where=st.integers(min_value=0, max_value=10))
def test_a_bad_line_names_the_file_and_line(points: list[tuple[float, float, float]], bad: str,
                                            where: int) -> None:
    rows = [",".join(fmt(v) for v in p) for p in points]
    k = min(where, len(rows))
    rows.insert(k, bad)
    if k == 0 and bad == "a,b,c":  # a non-numeric first line is a (wrong) header
        message = "header"
    else:
        message = ""
    with pytest.raises(PathFileError) as err:
        parse_path("\n".join(rows), source="route.csv")
    assert err.value.source == "route.csv"
    assert err.value.line == k + 1
    assert f"route.csv: line {k + 1}:" in str(err.value)
    assert message in str(err.value)


@settings(max_examples=50)
@given(ts=st.lists(st.floats(min_value=-10, max_value=10, allow_nan=False), min_size=2, max_size=8))
def test_times_must_increase(ts: list[float]) -> None:
    text = "\n".join(f"{fmt(t)},1,1,1" for t in ts)
    if all(b > a for a, b in zip(ts, ts[1:], strict=False)):
        assert len(parse_path(text)) == len(ts)
    else:
        with pytest.raises(PathFileError, match="increase"):
            parse_path(text)


@pytest.mark.parametrize("text, fragment", [
    ("", "no waypoints"),
    ("# only a comment\n\n", "no waypoints"),
    ("x,y\n1,2", "header"),
    ("t_s,x,y,z\n1,2,3", "expected 4 columns"),
    ("x,y,z\n0,1,2,3", "expected 3 columns"),
    ("1,2,3\n0,1,2,3", "expected 3 columns"),
])
def test_specific_errors(text: str, fragment: str) -> None:
    with pytest.raises(PathFileError, match=fragment):
        parse_path(text)


def test_file_errors_and_room_check(tmp_path: Path, office: Scene) -> None:
    with pytest.raises(PathFileError, match="cannot read"):
        load_path(tmp_path / "missing.csv")
    f = tmp_path / "walk.csv"
    f.write_text("x,y,z\n1,1,1\n2,2,1\n# a comment\n9,2,1\n")
    path = load_path(f)
    with pytest.raises(PathFileError, match=r"walk\.csv: line 5: waypoint \[9\.0, 2\.0, 1\.0\]"):
        path.check_inside(office.room.size_m)


def test_positions_interpolate_loop_and_stop() -> None:
    timed = parse_path("t_s,x,y,z\n0,0,0,0\n1,1,0,0\n2,1,2,0\n")
    np.testing.assert_allclose(timed.position(5, 10.0), [0.5, 0, 0])
    np.testing.assert_allclose(timed.position(15, 10.0), [1, 1, 0])
    np.testing.assert_allclose(timed.position(25, 10.0), [0.5, 0, 0])  # looped: t = 2.5 -> 0.5
    stop = timed.with_at_end("stop")
    np.testing.assert_allclose(stop.position(25, 10.0), [1, 2, 0])
    per_capture = parse_path("1,1,1\n2,2,2\n")
    np.testing.assert_allclose(per_capture.position(3, 10.0), [2, 2, 2])
    np.testing.assert_allclose(per_capture.position(4, 10.0), [1, 1, 1])
    np.testing.assert_allclose(per_capture.with_at_end("stop").position(4, 10.0), [2, 2, 2])
    assert isinstance(parse_path("0,1,1,1"), ReceiverPath)
    np.testing.assert_allclose(parse_path("0,1,1,1").position(7, 10.0), [1, 1, 1])
