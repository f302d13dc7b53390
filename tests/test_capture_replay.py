"""Replay: order, pace (loosely), seek, pause/resume, loop; the source interface."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureError,
    CaptureFrame,
    CaptureSource,
    Frame,
    RecordingError,
    ReplaySource,
    SourceState,
    encode_frame,
    paired,
)
from workbench.errors import ParameterError


def capture(seq: int) -> CaptureFrame:
    return CaptureFrame(
        seq=seq, sample_rate_hz=250_000, t0_ns=0, samples=np.full(10, seq, np.int16)
    )


def ann(seq: int) -> AnnotationFrame:
    return AnnotationFrame(seq=seq, data={"seq": seq, "truth_m": [0.0, 0.0, float(seq)]})


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    path = tmp_path / "rec.usig"
    path.write_bytes(b"".join(encode_frame(f) for s in range(10) for f in (capture(s), ann(s))))
    return path


def seqs(frames: list[Frame]) -> list[int]:
    return [f.seq for f in frames if isinstance(f, CaptureFrame)]


def test_fast_replay_delivers_everything_in_order(recording: Path) -> None:
    with ReplaySource(recording) as src:
        assert isinstance(src, CaptureSource)
        frames = list(src)
        assert src.state is SourceState.CLOSED
    assert seqs(frames) == list(range(10))
    assert [(c.seq, a.seq if a else None) for c, a in paired(frames)] == [(s, s) for s in range(10)]
    assert src.stats.delivered == 20 and src.stats.decoder.captures == 10


def test_paced_replay_is_roughly_at_rate(recording: Path) -> None:
    with ReplaySource(recording, rate_hz=50.0) as src:
        t0 = time.monotonic()
        frames = list(src)
        elapsed = time.monotonic() - t0
    assert seqs(frames) == list(range(10))
    assert elapsed >= 9 / 50 * 0.9  # loose lower bound only: 9 periods between 10 captures


def test_get_times_out_before_next_capture_is_due(recording: Path) -> None:
    with ReplaySource(recording, rate_hz=0.5) as src:
        assert src.get(timeout=1) == capture(0)
        assert src.get(timeout=1) == ann(0)
        assert src.get(timeout=0.05) is None  # capture 1 is due in 2 s
        src.seek(5)  # seeking delivers at once
        assert src.get(timeout=1) == capture(5)


def test_seek(recording: Path) -> None:
    src = ReplaySource(recording)
    src.start()
    src.seek(7)
    assert seqs(list(src)) == [7, 8, 9]
    src.seek(3)  # a replay that reached its end plays again after a seek
    assert src.state is SourceState.CONNECTED
    assert seqs(list(src)) == list(range(3, 10))
    with pytest.raises(CaptureError):
        src.seek(99)
    assert isinstance(CaptureError("x"), Exception)


def test_seek_keeps_a_preceding_annotation() -> None:
    frames: list[Frame] = [ann(0), capture(0), ann(1), capture(1)]
    src = ReplaySource(frames)
    src.start()
    src.seek(1)
    assert list(src) == [ann(1), capture(1)]


def test_pause_and_resume(recording: Path) -> None:
    src = ReplaySource(recording)
    src.start()
    assert src.get(timeout=1) == capture(0)
    src.pause()
    assert src.paused and src.get(timeout=0.05) is None
    threading.Timer(0.1, src.resume).start()
    assert src.get(timeout=10) == ann(0)  # a waiting get wakes on resume
    assert seqs(list(src)) == list(range(1, 10))


def test_loop(recording: Path) -> None:
    src = ReplaySource(recording, loop=True)
    src.start()
    frames = [src.get(timeout=1) for _ in range(44)]  # 2 loops + 2 pairs
    src.stop()
    assert seqs([f for f in frames if f is not None]) == [*range(10), *range(10), *range(2)]
    assert src.stats.loops == 2
    assert src.get(timeout=0) is None and src.state is SourceState.CLOSED
    with pytest.raises(CaptureError):
        src.start()


def test_stop_wakes_waiting_get(recording: Path) -> None:
    src = ReplaySource(recording, rate_hz=0.01)
    src.start()
    src.get(timeout=1)
    src.get(timeout=1)
    threading.Timer(0.1, src.stop).start()
    assert src.get(timeout=None) is None


def test_get_before_start_waits(recording: Path) -> None:
    src = ReplaySource(recording)
    assert src.state is SourceState.IDLE
    assert src.get(timeout=0.02) is None
    src.start()
    assert src.get(timeout=1) == capture(0)


def test_damaged_recording_replays_the_good_frames(tmp_path: Path) -> None:
    path = tmp_path / "bad.usig"
    good = [encode_frame(capture(s)) for s in range(4)]
    path.write_bytes(good[0] + b"garbage\x00" + good[1] + good[2][:-9] + b"\x00" + good[3][:5])
    src = ReplaySource(path)
    with src:
        assert seqs(list(src)) == [0, 1]
    stats = src.stats.decoder
    assert stats.framing_errors + stats.crc_errors == 2 and stats.truncated_frames == 1


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(RecordingError):
        ReplaySource(tmp_path / "missing.usig")
    for rate in (0, -1, float("inf"), True):
        with pytest.raises(ParameterError):
            ReplaySource([], rate_hz=rate)
    with pytest.raises(ParameterError):
        ReplaySource([b"x"])  # type: ignore[list-item]
