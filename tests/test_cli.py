"""The command line: rays, simulate, --help and one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from workbench.capture import AnnotationFrame, CaptureFrame, read_usig


def wb(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(r.stderr)
    return r


def test_rays_json_keys_and_order():
    rows = json.loads(wb("rays", "dijk2003-office", "--rx", "2.60", "1.70", "1.27", "--json").stdout)
    assert len(rows) > 100
    assert set(rows[0]) >= {"distance_m", "delay_s", "amplitude", "order", "image_m"}
    d = [r["distance_m"] for r in rows]
    assert d == sorted(d) and rows[0]["order"] == 0
    assert rows[0]["distance_m"] == pytest.approx(2.881, abs=1e-3)


def test_rays_table():
    out = wb("rays", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--limit", "5").stdout
    assert "direct" in out and "more" in out


def test_simulate_writes_annotated_captures(tmp_path):
    out = tmp_path / "cap.usig"
    wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames", "3", "--seed", "4",
       "-o", str(out))
    frames, stats = read_usig(out)
    kinds = [type(f) for f in frames]
    assert kinds == [AnnotationFrame, CaptureFrame] * 3
    caps = [f for f in frames if isinstance(f, CaptureFrame)]
    assert [c.seq for c in caps] == [0, 1, 2]
    assert caps[0].samples.size == 12500 and caps[0].sample_rate_hz == 250000
    assert frames[0].data["truth_m"] == [2.6, 1.7, 1.27]
    assert not np.array_equal(caps[0].samples, caps[1].samples)  # fresh noise per capture
    assert stats.crc_errors == 0
    # same seed, same bytes
    out2 = tmp_path / "cap2.usig"
    wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames", "3", "--seed", "4",
       "-o", str(out2))
    assert out.read_bytes() == out2.read_bytes()
    r = wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "-o", str(out), check=False)
    assert r.returncode != 0 and "exists" in r.stderr


@pytest.mark.parametrize("args", [
    ("rays", "dijk2003-office", "--rx", "9", "1", "1"),
    ("rays", "dijk2003-office", "--rx", "1", "1", "1", "--axis", "0", "0", "0"),
    ("rays", "no-such-scene", "--rx", "1", "1", "1"),
    ("simulate", "dijk2003-office", "--rx", "1", "1", "1", "--frames", "0", "-o", "x.usig"),
])
def test_errors_are_one_line(args):
    r = wb(*args, check=False)
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert r.stderr.startswith("workbench: error:")


def test_help_on_every_command():
    top = wb("--help").stdout
    for cmd in ("rays", "simulate"):
        assert cmd in top
        assert "usage:" in wb(cmd, "--help").stdout
