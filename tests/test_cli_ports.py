"""Issue 14 item 1: every command that opens a port fails clearly on one it cannot open.

Regression: ``workbench locate SCENE --serial /dev/ttyNOPE --frames 2`` printed the
table header and waited forever (the source retried the missing port with
backoff). Real files and ptys; the subprocess timeout is a hang guard, not a
timing assertion.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    PortError,
    SerialSource,
    SourceState,
    encode_frame,
)

HANG_GUARD_S = 120.0


def wb(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True,
                          text=True, timeout=HANG_GUARD_S, cwd=cwd)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    assert r.returncode != 0, r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("workbench: error:"), lines[0]
    return lines[0]


@pytest.fixture
def not_a_tty(tmp_path: Path) -> Path:
    p = tmp_path / "plain-file"
    p.write_text("not a serial device\n")
    return p


def test_locate_serial_missing_port_fails_at_once_instead_of_hanging(tmp_path: Path) -> None:
    nope = tmp_path / "ttyNOPE"
    r = wb("locate", "dijk2003-office", "--serial", str(nope), "--frames", "2")
    line = one_line_error(r)
    assert f"cannot open {nope}: No such file or directory" in line
    assert r.stdout == ""  # not even the table header: nothing started


def test_locate_serial_port_that_is_not_a_serial_device(not_a_tty: Path) -> None:
    line = one_line_error(wb("locate", "dijk2003-office", "--serial", str(not_a_tty)))
    assert f"cannot open {not_a_tty}" in line


def test_locate_serial_bad_url() -> None:
    line = one_line_error(wb("locate", "dijk2003-office", "--serial", "nosuchproto://x"))
    assert "nosuchproto" in line


def test_record_missing_port_one_readable_line(tmp_path: Path) -> None:
    out = tmp_path / "x.usig"
    line = one_line_error(wb("record", str(tmp_path / "absent"), "-o", str(out)))
    assert line == f"workbench: error: cannot open {tmp_path / 'absent'}: No such file or directory"
    assert not out.exists()


def test_record_port_that_is_a_folder(tmp_path: Path) -> None:
    line = one_line_error(wb("record", str(tmp_path), "-o", str(tmp_path / "x.usig")))
    assert "Is a directory" in line


def test_emulate_port_missing_one_readable_line(tmp_path: Path) -> None:
    nope = tmp_path / "ttyNOPE"
    line = one_line_error(wb("emulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27",
                             "--port", str(nope), "--frames", "1"))
    assert line == f"workbench: error: cannot open {nope}: No such file or directory"


def test_connect_raises_port_error_and_closes(tmp_path: Path) -> None:
    src = SerialSource(str(tmp_path / "absent"))
    with pytest.raises(PortError, match="absent: No such file or directory"):
        src.connect()
    assert src.state is SourceState.CLOSED


def test_connect_with_timeout_waits_for_a_port_that_appears(tmp_path: Path) -> None:
    """Asked to wait (--connect-timeout), the first open retries until the device is there."""
    link = tmp_path / "ttyLATE"
    master, slave = os.openpty()
    tty.setraw(slave)
    proc = subprocess.Popen(
        [sys.executable, "-m", "workbench", "record", str(link), "-o", str(tmp_path / "r.usig"),
         "--frames", "1", "--connect-timeout", "60"],
        stderr=subprocess.PIPE, text=True)
    try:
        out = tmp_path / "r.usig"
        while not out.exists() and proc.poll() is None:  # record made its file: connecting next
            time.sleep(0.05)
        time.sleep(0.5)  # some failed attempts
        assert proc.poll() is None, "record gave up although asked to wait"
        link.symlink_to(os.ttyname(slave))  # the device shows up
        assert proc.stderr is not None
        assert proc.stderr.readline().startswith("record: connected")
        cap = CaptureFrame(seq=0, sample_rate_hz=250_000, t0_ns=0, samples=np.ones(64, np.int16))
        os.write(master, b"\x00" + encode_frame(cap) + encode_frame(
            AnnotationFrame(seq=0, data={"seq": 0})))
        _, rest = proc.communicate(timeout=HANG_GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, rest


def test_connect_timeout_gives_up_with_the_reason(tmp_path: Path) -> None:
    with pytest.raises(PortError, match=r"No such file or directory \(retried for 0.3 s\)"):
        SerialSource(str(tmp_path / "absent"), backoff_s=0.01).connect(0.3)
