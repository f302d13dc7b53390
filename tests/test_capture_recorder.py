"""The recorder: exact bytes, whole segments, refusal to overwrite, SIGKILL safety."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    Recorder,
    RecordingError,
    RecordingExistsError,
    encode_frame,
    read_usig,
)
from workbench.errors import WorkbenchError

TIMEOUT = 30.0


def capture(seq: int, n: int = 200) -> CaptureFrame:
    return CaptureFrame(
        seq=seq, sample_rate_hz=250_000, t0_ns=0, samples=np.arange(n, dtype=np.int16) - seq
    )


def test_writes_exact_bytes_in_whole_segments(tmp_path: Path) -> None:
    path = tmp_path / "a.usig"
    data = b"junk\x00" + b"".join(encode_frame(capture(s)) for s in range(5))
    with Recorder(path) as rec:
        for i in range(0, len(data), 333):
            rec.write(data[i : i + 333])
            # the file always ends on a delimiter: a kill now would lose nothing decoded
            on_disk = path.read_bytes()
            assert on_disk == data[: len(on_disk)]
            assert on_disk == b"" or on_disk.endswith(b"\x00")
        rec.write(encode_frame(capture(5))[:50])  # in flight at close: dropped
    assert path.read_bytes() == data
    frames, stats = read_usig(path)
    assert [f.seq for f in frames] == list(range(5))
    assert stats.framing_errors == 1 and stats.truncated_frames == 0
    assert rec.bytes_written == len(data) and rec.bytes_ignored == 50
    assert rec.stats.captures == 5


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "a.usig"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingExistsError, match="exists") as info:
        Recorder(path)
    assert isinstance(info.value, WorkbenchError)
    assert path.read_bytes() == b"precious"
    with Recorder(path, overwrite=True, fsync=True) as rec:
        rec.write_frame(capture(1))
    assert [f.seq for f in read_usig(path)[0]] == [1]


def test_unwritable_path(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="cannot create"):
        Recorder(tmp_path / "no" / "such" / "dir.usig")


def test_write_after_close(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "a.usig")
    rec.close()
    rec.close()
    with pytest.raises(RecordingError, match="closed"):
        rec.write(b"\x00")


def test_max_captures_keeps_trailing_annotation(tmp_path: Path) -> None:
    path = tmp_path / "a.usig"
    data = b""
    for s in range(6):
        data += encode_frame(capture(s)) + encode_frame(AnnotationFrame(seq=s, data={"seq": s}))
    with Recorder(path, max_captures=3) as rec:
        rec.write(data)
        assert rec.complete
    frames, stats = read_usig(path)
    assert [(type(f).__name__, f.seq) for f in frames][-2:] == [
        ("CaptureFrame", 2),
        ("AnnotationFrame", 2),
    ]
    assert stats.captures == 3 and stats.annotations == 3 and stats.errors == 0


def test_garbage_without_delimiters_stays_bounded(tmp_path: Path) -> None:
    path = tmp_path / "a.usig"
    with Recorder(path, max_frame_bytes=1000) as rec:
        for _ in range(10):
            rec.write(b"\x55" * 700)
        assert rec.bytes_written >= 6000  # flushed rather than held in memory
    assert path.stat().st_size == 7000 - rec.bytes_ignored


CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from workbench.capture import CaptureFrame, Recorder, encode_frame
    rec = Recorder(sys.argv[1])
    seq = 0
    while True:
        wire = encode_frame(CaptureFrame(seq=seq, sample_rate_hz=250_000, t0_ns=0,
                                         samples=np.full(3000, seq % 100 + 1, np.int16)))
        third = len(wire) // 3
        for part in (wire[:third], wire[third:2 * third], wire[2 * third:]):
            rec.write(part)
            time.sleep(0.001)
        if seq == 20:
            print("ready", flush=True)
        seq += 1
    """
)


def test_sigkill_mid_write_still_decodes(tmp_path: Path) -> None:
    path = tmp_path / "killed.usig"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(TIMEOUT)
    assert proc.returncode == -signal.SIGKILL
    frames, stats = read_usig(path)
    assert len(frames) >= 21
    assert [f.seq for f in frames] == list(range(len(frames)))
    # Segments are written whole, but Linux may cut a multi-page write() short when
    # SIGKILL arrives during it: at most the frame being written is then partial.
    assert stats.crc_errors == stats.framing_errors == stats.payload_errors == 0
    assert stats.truncated_frames <= 1


def test_sigkill_of_record_from_a_live_pty(tmp_path: Path) -> None:
    """The recorder tapping a live source on a real pty, killed mid-stream."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = tmp_path / "live.usig"
    child = textwrap.dedent(
        """
        import sys, time
        from workbench.capture import Recorder, SerialSource, SourceState
        rec = Recorder(sys.argv[2])
        src = SerialSource(sys.argv[1], on_bytes=rec.write)
        src.start()
        src.wait_for_state(SourceState.CONNECTED, 30)
        print("connected", flush=True)
        for frame in src:
            if frame.seq == 10:
                print("ten", flush=True)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", child, os.ttyname(slave), str(path)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "connected"
        seq = 0
        while True:
            wire = encode_frame(capture(seq, n=2000))
            os.write(master, wire[:1000])
            if seq == 11:
                break  # kill with frame 11 in flight
            os.write(master, wire[1000:])
            if seq == 10:
                assert proc.stdout.readline().strip() == "ten"
            seq += 1
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(TIMEOUT)
        os.close(master)
        os.close(slave)
    frames, stats = read_usig(path)
    assert [f.seq for f in frames] == list(range(11))
    assert stats.crc_errors == stats.framing_errors == 0 and stats.truncated_frames <= 1
