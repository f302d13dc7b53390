"""``workbench locate --serial`` on the emulator's real pty equals locating its recording."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 120.0  # a hang guard, not a timing assertion


def emulator(seed: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "workbench", "emulate", "dijk2003-office", "--pty", "--rx", "2.6",
         "1.7", "1.27", "--rate-hz", "5", "--seed", seed, "--frames", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = re.fullmatch(r"device: (\S+)\n", line)
    assert m, line
    return proc, m.group(1)


def wb(*args: str) -> subprocess.CompletedProcess[str]:
    r = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True,
                       timeout=TIMEOUT, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return r


def test_live_locate_equals_recorded_locate(tmp_path):
    rec = tmp_path / "run.usig"
    dev, path = emulator("7")
    try:
        wb("record", path, "-o", str(rec), "--frames", "3", "-q")
    finally:
        dev.communicate(timeout=TIMEOUT)
    dev, path = emulator("7")  # the same seed streams the same captures again
    try:
        live = wb("locate", "dijk2003-office", "--serial", path, "--frames", "3", "--json")
    finally:
        dev.communicate(timeout=TIMEOUT)
    offline = wb("locate", "dijk2003-office", str(rec), "--json")
    rows_live = [json.loads(x) for x in live.stdout.splitlines()]
    rows_file = [json.loads(x) for x in offline.stdout.splitlines()]
    assert [r["seq"] for r in rows_live[:-1]] == [0, 1, 2]
    for a, b in zip(rows_live[:-1], rows_file[:-1], strict=True):
        assert a["status"] == b["status"] == "ok"
        assert a["position_m"] == b["position_m"]
        assert a["truth_m"] == b["truth_m"] == [2.6, 1.7, 1.27]
        assert a["error_m"] < 0.05
    assert rows_live[-1]["summary"]["frames"] == 3
    assert rows_live[-1]["summary"]["lost_captures"] == 0


def test_tracked_live_rows_are_in_the_summary_after_ctrl_c():
    """``locate --serial --track`` stopped by Ctrl-C: the summary counted 0 frames (the
    tracked rows were handed back only at the end of the stream), now every row printed."""
    import signal

    dev = subprocess.Popen(
        [sys.executable, "-m", "workbench", "emulate", "dijk2003-office", "--pty", "--rx", "2.6",
         "1.7", "1.27", "--rate-hz", "5", "--seed", "8"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert dev.stdout is not None
        m = re.fullmatch(r"device: (\S+)\n", dev.stdout.readline())
        assert m
        loc = subprocess.Popen([sys.executable, "-m", "workbench", "locate", "dijk2003-office",
                                "--serial", m.group(1), "--track", "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        assert loc.stdout is not None
        rows = [json.loads(loc.stdout.readline()) for _ in range(3)]
        loc.send_signal(signal.SIGINT)
        rest, _ = loc.communicate(timeout=TIMEOUT)
        rows += [json.loads(x) for x in rest.splitlines()]
    finally:
        dev.terminate()
        dev.communicate(timeout=TIMEOUT)
    summary = rows[-1]["summary"]
    assert "status" in rows[0] and "velocity_mps" in rows[0]
    assert summary["frames"] == len(rows) - 1 >= 3
    assert summary["located"] >= 3
