"""Issue 14 item 15: the help says what is required, every option has help text, and
``emulate`` stays quiet in the background unless asked for status lines.

(``evaluate --json`` writing no figures unless asked is in test_cli_outputs.py.)
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from workbench.cli import COMMANDS, build_parser

HANG_GUARD_S = 120.0


def wb(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True,
                          text=True, timeout=HANG_GUARD_S)


def test_emulate_synopsis_says_rx_or_path_is_required() -> None:
    usage = " ".join(wb("emulate", "--help").stdout.split())  # unwrap the usage lines
    assert "(--rx X Y Z | --path FILE.csv)" in usage
    r = wb("emulate", "dijk2003-office")
    assert r.returncode == 2 and "one of the arguments --rx --path is required" in r.stderr


def _subparsers() -> dict[str, object]:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return dict(action.choices)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_has_help_text(name: str) -> None:
    sub = _subparsers()[name]
    missing = [a.option_strings or a.dest for a in sub._actions  # type: ignore[attr-defined]
               if not a.help]
    assert missing == [], f"{name}: options without help: {missing}"


def test_evaluate_help_explains_positions_seed_heights() -> None:
    text = wb("evaluate", "--help").stdout
    for opt in ("--positions N", "--seed S", "--heights LO HI"):
        m = re.search(re.escape(opt) + r"\s+(\S.*)", text)
        assert m and len(m.group(1)) > 10, (opt, text)


def test_emulate_prints_no_periodic_status_unless_asked() -> None:
    """The README runs ``emulate --pty ... &``: its stderr must not interleave every second."""
    base = ["emulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--no-wait",
            "--rate-hz", "10", "--frames", "25"]  # 2.5 s of streaming without a reader
    quiet = wb(*base)
    assert quiet.returncode == 0, quiet.stderr
    assert re.fullmatch(r"device: /dev/pts/\d+\n", quiet.stdout), quiet.stdout
    assert quiet.stderr.strip().splitlines() == [
        line for line in quiet.stderr.strip().splitlines() if line.startswith("emulate: done:")]
    assert len(quiet.stderr.strip().splitlines()) == 1
    loud = wb(*base, "--status")
    assert loud.returncode == 0, loud.stderr
    status = [line for line in loud.stderr.splitlines() if re.match(r"emulate: \d+ made", line)]
    assert len(status) >= 1
