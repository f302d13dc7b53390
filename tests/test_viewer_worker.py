"""The latest-wins worker of the viewer, and the ``view`` command's argument handling."""

from __future__ import annotations

import argparse
import threading
from pathlib import Path

import pytest

from workbench.app.worker import LatestWins
from workbench.cli import build_parser
from workbench.cli import main as cli_main
from workbench.commands._common import UsageError
from workbench.commands.view import build_viewer


def test_a_burst_of_jobs_of_one_key_runs_the_newest_only() -> None:
    gate = threading.Event()
    ran: list[str] = []
    w = LatestWins()
    try:
        w.submit("block", lambda: (gate.wait(10), ran.append("block")) and None)
        for i in range(50):  # a drag: many posts while the runner is busy
            w.submit("pose", lambda i=i: ran.append(f"pose{i}"))
        w.submit("capture", lambda: ran.append("capture"))
        gate.set()
        assert w.wait_idle(10)
        assert ran == ["block", "pose49", "capture"]
        assert w.replaced == 49
    finally:
        w.stop()


def test_errors_are_reported_and_do_not_stop_the_runner() -> None:
    seen: list[tuple[str, str]] = []
    w = LatestWins(on_error=lambda key, exc: seen.append((key, str(exc))))
    out: list[int] = []
    try:
        w.submit("bad", lambda: 1 / 0 and None)
        w.submit("good", lambda: out.append(1))
        assert w.wait_idle(10)
        assert seen == [("bad", "division by zero")] and out == [1]
    finally:
        w.stop()
    w.submit("late", lambda: out.append(2))  # ignored once stopped
    assert out == [1]


def test_jobs_run_under_the_lock() -> None:
    w = LatestWins()
    held: list[bool] = []
    try:
        w.submit("k", lambda: held.append(w.lock._is_owned()))  # type: ignore[attr-defined]
        assert w.wait_idle(10)
        assert held == [True]
    finally:
        w.stop()


def _args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["view", *argv])


def test_view_arguments(tmp_path: Path) -> None:
    a = _args()
    assert a.scene == "dijk2003-office" and a.port == 8080 and a.host is None
    rec = tmp_path / "r.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "-o",
                     str(rec)]) == 0
    v = build_viewer(_args("--replay", str(rec), "--port", "0"))
    assert v.source_kind == "replay" and v.host == "127.0.0.1" and v.server is None
    v = build_viewer(_args("--replay", str(rec), "--host", "0.0.0.0"))
    assert v.host == "0.0.0.0"
    with pytest.raises(UsageError):
        build_viewer(_args("--replay", str(rec), "--rx", "99", "1", "1"))
    with pytest.raises(UsageError):
        build_viewer(_args("--replay", str(rec), "--port", "70000"))
    assert cli_main(["view", "--replay", str(tmp_path / "missing.usig")]) == 2
    with pytest.raises(SystemExit):
        _args("--replay", str(rec), "--serial", "/dev/null")
