"""``workbench record`` on a real pty, run as a subprocess."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tty
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    RecordingExistsError,
    encode_frame,
    read_usig,
)
from workbench.commands import record
from workbench.errors import WorkbenchError

DRIVER = (
    "import argparse, sys\n"
    "from workbench.commands import record\n"
    "p = argparse.ArgumentParser(); record.register(p.add_subparsers())\n"
    "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))\n"
)


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    record.register(p.add_subparsers())
    return p.parse_args(["record", *argv])


def test_record_n_frames_from_a_pty(tmp_path: Path) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    out = tmp_path / "run.usig"
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, "record", os.ttyname(slave), "-o", str(out),
         "--frames", "5"],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        assert proc.stderr.readline().startswith("record: connected")
        data = b"\x00"
        for s in range(8):
            data += encode_frame(
                CaptureFrame(seq=s, sample_rate_hz=250_000, t0_ns=0, samples=np.ones(300, np.int16))
            )
            data += encode_frame(AnnotationFrame(seq=s, data={"seq": s}))
        os.write(master, data)
        _, rest = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, rest
    assert "record: done:" in rest and "5 captures" in rest
    frames, stats = read_usig(out)
    assert [f.seq for f in frames if isinstance(f, CaptureFrame)] == list(range(5))
    assert isinstance(frames[-1], AnnotationFrame) and frames[-1].seq == 4
    assert stats.errors == 0


def test_record_refuses_existing_file(tmp_path: Path) -> None:
    out = tmp_path / "x.usig"
    out.write_bytes(b"keep")
    with pytest.raises(RecordingExistsError):
        record.run(parse("loop://", "-o", str(out)))
    assert out.read_bytes() == b"keep"


def test_record_bad_port_is_a_one_line_error_and_leaves_no_file(tmp_path: Path) -> None:
    out = tmp_path / "x.usig"
    with pytest.raises(WorkbenchError, match="absent"):
        record.run(parse(str(tmp_path / "absent"), "-o", str(out), "--connect-timeout", "0.2"))
    assert not out.exists()


@pytest.mark.parametrize(
    "argv", [["--frames", "0"], ["--seconds", "-1"], ["--baud", "0"], ["--connect-timeout", "-1"]]
)
def test_record_bad_options(tmp_path: Path, argv: list[str]) -> None:
    with pytest.raises(WorkbenchError):
        record.run(parse("loop://", "-o", str(tmp_path / "x.usig"), *argv))


def test_record_seconds_on_loop_url(tmp_path: Path) -> None:
    out = tmp_path / "x.usig"
    assert record.run(parse("loop://", "-o", str(out), "--seconds", "0.2", "-q")) == 0
    assert out.read_bytes() == b""
