"""Issue 14 item 2: output paths are checked before the work, results printed before figures.

Regression: ``workbench evaluate ... --figures DIR/stem`` with a missing folder
ran the whole evaluation, then crashed with a traceback while saving the PNGs:
the table and the summary were never printed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

HANG_GUARD_S = 300.0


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
def a_file(tmp_path: Path) -> Path:
    p = tmp_path / "a-file"
    p.write_text("x")
    return p


def test_evaluate_figures_in_a_missing_folder_fails_before_the_run(tmp_path: Path) -> None:
    r = wb("evaluate", "dijk2003-office", "--positions", "2",
           "--figures", str(tmp_path / "missing" / "ev"))
    line = one_line_error(r)
    assert "does not exist" in line and "missing" in line
    assert "located" not in r.stderr and r.stdout == ""  # refused before any capture was made


def test_evaluate_figures_under_a_file_fails_before_the_run(a_file: Path) -> None:
    r = wb("evaluate", "dijk2003-office", "--positions", "2", "--figures", str(a_file / "ev"))
    one_line_error(r)
    assert "located" not in r.stderr


def test_evaluate_figure_that_is_a_folder_fails_before_the_run(tmp_path: Path) -> None:
    (tmp_path / "ev-errors.png").mkdir()
    r = wb("evaluate", "dijk2003-office", "--positions", "2", "--figures", str(tmp_path / "ev"))
    assert "is a folder" in one_line_error(r)


def test_evaluate_late_write_failure_keeps_the_results(tmp_path: Path) -> None:
    """The figure folder vanishes during the run: the table and summary are printed anyway."""
    folder = tmp_path / "figs"
    folder.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-m", "workbench", "evaluate", "dijk2003-office", "--positions", "3",
         "--seed", "5", "--figures", str(folder / "ev")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stderr is not None and proc.stdout is not None
    seen = b""
    deadline = time.monotonic() + HANG_GUARD_S
    try:
        while b"located 1/3" not in seen and time.monotonic() < deadline:  # the run is under way
            chunk = os.read(proc.stderr.fileno(), 1)
            if not chunk:
                break
            seen += chunk
        shutil.rmtree(folder)
        out, err = proc.communicate(timeout=HANG_GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    stdout, stderr = out.decode(), (seen + err).decode()
    assert proc.returncode != 0
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("workbench: error: cannot write the figures") and "complete" in last
    rows = [line for line in stdout.splitlines() if "truth (" in line]
    assert len(rows) == 3 and "median_error_m" in stdout  # nothing of the run was lost


def test_evaluate_prints_results_before_writing_figures(tmp_path: Path) -> None:
    r = wb("evaluate", "dijk2003-office", "--positions", "2", "--seed", "3",
           "--figures", str(tmp_path / "ev"))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[-1].startswith("figures: ") and "median_error_m" in r.stdout
    for suffix in ("-topview.png", "-errors.png"):
        assert (tmp_path / f"ev{suffix}").read_bytes()[:4] == b"\x89PNG"


def test_simulate_output_in_a_missing_folder(tmp_path: Path) -> None:
    r = wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27",
           "-o", str(tmp_path / "missing" / "x.usig"))
    assert "does not exist" in one_line_error(r)


def test_simulate_output_is_a_folder(tmp_path: Path) -> None:
    r = wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "-o", str(tmp_path),
           "--overwrite")
    assert "is a folder" in one_line_error(r)


def test_record_output_in_a_missing_folder_fails_before_opening_the_port(tmp_path: Path) -> None:
    r = wb("record", "loop://", "-o", str(tmp_path / "missing" / "x.usig"), "--seconds", "30")
    one_line_error(r)
    assert "record: connected" not in r.stderr


def test_locate_export_folder_under_a_file_fails_before_locating(a_file: Path,
                                                                  tmp_path: Path) -> None:
    rec = tmp_path / "c.usig"
    assert wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "-o",
              str(rec)).returncode == 0
    r = wb("locate", "dijk2003-office", str(rec), "--export", str(a_file / "out"))
    one_line_error(r)
    assert r.stdout == ""
    r = wb("locate", "dijk2003-office", str(rec), "--export", str(a_file))
    assert "not a folder" in one_line_error(r)


def test_evaluate_json_writes_no_figures_unless_asked(tmp_path: Path) -> None:
    """Issue 14 item 15: ``evaluate --json`` overwrote ./evaluate-*.png."""
    r = wb("evaluate", "dijk2003-office", "--positions", "2", "--seed", "1", "--json",
           cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout.splitlines()[-1])
    assert doc["summary"]["captures"] == 2 and doc["figures"] == []
    assert list(tmp_path.iterdir()) == []
