"""Issue 14 item 12: numeric options that made no sense were accepted.

Regressions: ``locate --min-height 2 --max-height 1`` was accepted and reported
``no_los``; ``rays --limit -1`` printed nothing; ``rays --max-distance 500`` ran
for 60 s in 5.7 GB. Each bad value is now a one-line error before any work.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.commands._common import MAX_IMAGE_SOURCES, estimated_images
from workbench.physics.rays import arrivals
from workbench.scene import Scene

HANG_GUARD_S = 300.0
RX = ("--rx", "2.6", "1.7", "1.27")


def wb(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True,
                          text=True, timeout=HANG_GUARD_S)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("rec") / "c.usig"
    r = wb("simulate", "dijk2003-office", *RX, "--seed", "2", "-o", str(path))
    assert r.returncode == 0, r.stderr
    return str(path)


LOCATE_BAD = [
    (["--min-height", "2", "--max-height", "1"], "below --max-height"),
    (["--min-height", "1.2", "--max-height", "1.2"], "below --max-height"),
    (["--min-height", "5"], "excludes the whole room"),
    (["--max-height", "-1"], "excludes the whole room"),
    (["--max-height", "nan"], "finite"),
    (["--grid-rad", "1e-6"], "--grid-rad"),
    (["--grid-rad", "3"], "--grid-rad"),
    (["--grid-m", "0"], "--grid-m"),
    (["--grid-m", "40"], "--grid-m"),
    (["--window-m", "nan", "3"], "--window-m"),
    (["--frames", "-1"], "--frames"),
    (["--baud", "0"], "--baud"),
]


@pytest.mark.parametrize(("argv", "says"), LOCATE_BAD, ids=[" ".join(a) for a, _ in LOCATE_BAD])
def test_locate_bad_option_is_one_line(recording: str, argv: list[str], says: str) -> None:
    r = wb("locate", "dijk2003-office", recording, *argv)
    assert r.returncode == 2 and r.stdout == "", r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("workbench: error:") and says in lines[0], lines


OTHER_BAD = [
    (["rays", "dijk2003-office", *RX, "--limit", "-1"], "--limit"),
    (["rays", "dijk2003-office", *RX, "--limit", "0"], "--limit"),
    (["rays", "dijk2003-office", *RX, "--max-distance", "500"], "image sources"),
    (["rays", "dijk2003-office", *RX, "--max-distance", "0"], "--max-distance"),
    (["simulate", "dijk2003-office", *RX, "--max-distance", "500", "-o", "x.usig"],
     "image sources"),
    (["simulate", "dijk2003-office", *RX, "--seed", "-1", "-o", "x.usig"], "--seed"),
    (["simulate", "dijk2003-office", *RX, "--snr-db", "nan", "-o", "x.usig"], "--snr-db"),
    (["simulate", "dijk2003-office", *RX, "--snr-db", "1e9", "-o", "x.usig"], "--snr-db"),
    # (into a missing folder: without the size check nothing is written either)
    (["simulate", "dijk2003-office", *RX, "--frames", "999999", "-o", "no/x.usig"], "GB"),
    (["evaluate", "dijk2003-office", "--positions", "0"], "--positions"),
    (["evaluate", "dijk2003-office", "--seed", "-4"], "--seed"),
    (["evaluate", "dijk2003-office", "--snr-db", "30", "20"], "LO <= HI"),
    (["evaluate", "dijk2003-office", "--snr-db", "inf"], "--snr-db"),
    (["evaluate", "dijk2003-office", "--snr-db", "nan"], "--snr-db"),
    (["evaluate", "dijk2003-office", "--heights", "1.6", "1.0"], "--heights"),
    (["evaluate", "dijk2003-office", "--perturb", "temperature_c=1e9"], "[-70, 40]"),
    (["evaluate", "dijk2003-office", "--perturb", "gamma_z0=3"], "[0, 1]"),
    (["emulate", "dijk2003-office", *RX, "--rate-hz", "0"], "--rate-hz"),
    (["emulate", "dijk2003-office", *RX, "--snr-db", "nan"], "--snr-db"),
    (["emulate", "dijk2003-office", *RX, "--frames", "-3"], "--frames"),
    (["emulate", "dijk2003-office", *RX, "--seed", "-3"], "--seed"),
    (["record", "loop://", "-o", "x.usig", "--frames", "-2"], "--frames"),
    (["record", "loop://", "-o", "x.usig", "--connect-timeout", "nan"], "--connect-timeout"),
    (["locate", "dijk2003-office", "--serial", "loop://", "--connect-timeout", "-1"],
     "--connect-timeout"),
]


def _id(argv: list[str]) -> str:
    return " ".join(a for a in argv if a not in ("dijk2003-office", *RX))


@pytest.mark.parametrize(("argv", "says"), OTHER_BAD, ids=[_id(a) for a, _ in OTHER_BAD])
def test_bad_option_is_one_line(tmp_path: Path, argv: list[str], says: str,
                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    r = wb(*argv)
    assert r.returncode == 2 and r.stdout == "", r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("workbench: error:") and says in lines[0], lines
    assert list(tmp_path.iterdir()) == []  # no output file left behind


def test_image_source_estimate_matches_the_enumeration(office: Scene) -> None:
    """The refusal rests on (4/3) pi d^3 / V; check it against the real ray count."""
    for d in (30.0, 60.0):
        n = len(arrivals(office, np.array([2.6, 1.7, 1.27]), max_distance=d))
        assert estimated_images(office, d) == pytest.approx(n, rel=0.05)
    assert estimated_images(office, 15.0) < MAX_IMAGE_SOURCES  # the default is far inside


def test_rays_limit_shows_that_many(recording: str) -> None:
    out = wb("rays", "dijk2003-office", *RX, "--limit", "3").stdout.splitlines()
    assert len([line for line in out if not line.startswith("#") and "distance_m" not in line
                and "more" not in line]) == 3
    rows = json.loads(wb("rays", "dijk2003-office", *RX, "--max-distance", "100",
                         "--json").stdout)
    assert len(rows) > 10_000  # a long but sane distance is still allowed
