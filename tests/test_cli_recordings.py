"""Issue 14 item 11: a recording that holds no capture is refused, with the decoder's statistics.

Regression: an empty file, random bytes, a text file or a fully corrupted
``.usig`` all gave "frames 0, located 0" with exit 0, and the summary printed
Python ``None``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    NoCaptureError,
    RecordingError,
    ReplaySource,
    encode_frame,
    open_recording,
    read_usig,
)

HANG_GUARD_S = 300.0


def wb(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True,
                          text=True, timeout=HANG_GUARD_S)


def capture(seq: int) -> CaptureFrame:
    rng = np.random.default_rng(seq)
    return CaptureFrame(seq=seq, sample_rate_hz=250_000, t0_ns=0,
                        samples=rng.integers(-50, 50, 400).astype(np.int16))


def corrupted_recording() -> bytes:
    """Three good frames, each with one payload byte changed: every CRC fails."""
    out = b""
    for s in range(3):
        frame = bytearray(encode_frame(capture(s)))
        i = len(frame) // 2
        frame[i] = frame[i] % 255 + 1  # never 0x00 (the delimiter), never the same byte
        out += bytes(frame)
    return out


UNUSABLE = {
    "empty": (b"", "the file is empty"),
    "random": (np.random.default_rng(14).bytes(20_000), "framing errors"),
    "text": (b"seq,x,y,z\n0,1.0,2.0,1.2\n" * 40, "bytes skipped"),
    "corrupted": (corrupted_recording(), "3 CRC errors"),
    "annotations-only": (encode_frame(AnnotationFrame(seq=0, data={"truth_m": [1, 2, 1]})),
                         "annotations only"),
}


@pytest.fixture(params=sorted(UNUSABLE))
def unusable(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, str]:
    data, says = UNUSABLE[request.param]
    path = tmp_path / f"{request.param}.usig"
    path.write_bytes(data)
    return path, says


def test_open_recording_refuses_a_file_without_captures(unusable: tuple[Path, str]) -> None:
    path, says = unusable
    with pytest.raises(NoCaptureError) as info:
        open_recording(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and "holds no capture" in msg and says in msg
    assert isinstance(info.value, RecordingError)
    with pytest.raises(NoCaptureError):
        ReplaySource(path, require_captures=True)
    ReplaySource(path)  # without the check a replay still opens (an empty one)


def test_open_recording_accepts_a_partly_damaged_file(tmp_path: Path) -> None:
    path = tmp_path / "partly.usig"
    path.write_bytes(corrupted_recording() + encode_frame(capture(7)))
    frames, stats = open_recording(path)
    assert [f.seq for f in frames] == [7] and stats.crc_errors == 3
    assert (frames, stats) == read_usig(path)


def test_locate_says_the_file_holds_no_capture(unusable: tuple[Path, str]) -> None:
    path, says = unusable
    r = wb("locate", "dijk2003-office", str(path))
    assert r.returncode != 0, r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("workbench: error:"), r.stderr
    assert "holds no capture" in lines[0] and says in lines[0]
    assert "summary" not in r.stdout


def test_locate_summary_has_no_python_none(tmp_path: Path) -> None:
    """Captures without truth annotations: no error statistics, printed as n/a, not None."""
    rec = tmp_path / "sim.usig"
    r = wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--seed", "3",
           "-o", str(rec))
    assert r.returncode == 0, r.stderr
    frames, _ = read_usig(rec)
    bare = tmp_path / "bare.usig"
    bare.write_bytes(b"".join(encode_frame(f) for f in frames if isinstance(f, CaptureFrame)))
    r = wb("locate", "dijk2003-office", str(bare))
    assert r.returncode == 0, r.stderr
    summary = r.stdout.strip().splitlines()[-1]
    assert summary.startswith("summary: frames 1, located 1")
    assert "None" not in r.stdout and "median_error_m n/a" in summary
