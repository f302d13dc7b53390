"""``workbench view`` as a user runs it: options, errors on stderr, and its idle behaviour.

Regressions of issue 14: a busy ``--port`` silently moved to the next one and
``--host 0.0.0.0`` warned twice (item 12); ``--replay`` of a file without a
capture just ran (item 11, the viewer's own check); with no browser connected the
viewer located every capture, and a replay re-located its capture forever (item 8).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workbench.app.viewer import Viewer
from workbench.capture import ReplaySource
from workbench.cli import main as cli_main
from workbench.device.emulator import EmulatorSource
from workbench.scene import load_scene

RX = ("2.6", "1.7", "1.27")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "office.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", *RX, "--frames", "2", "--seed",
                     "1", "-o", str(path)]) == 0
    return path


def view(*argv: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "workbench", "view", *argv],
                          capture_output=True, text=True, timeout=timeout, env=os.environ)


def test_a_busy_port_is_an_error_not_another_port(recording: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = view("--replay", str(recording), "--port", str(port))
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and f"127.0.0.1:{port}" in err[0] and "in use" in err[0], r.stderr
    assert "http://" not in r.stdout


def test_host_warning_is_printed_once_without_a_python_warning(recording: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "view", "--replay",
                             str(recording), "--host", "0.0.0.0", "--port", str(free_port())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # viser's banner, then ours with the URL
            if line.startswith("workbench view:"):
                break
        assert "http://" in line, line
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    assert err.count("reachable from the network") == 1, err
    assert "UserWarning" not in err and ".py:" not in err, err


@pytest.mark.parametrize("content", [b"", b"hello, this is text\n", bytes(range(256)) * 40])
def test_replay_of_a_file_without_a_capture_is_refused(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "garbage.usig"
    bad.write_bytes(content)
    r = view("--replay", str(bad), "--port", str(free_port()))
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "holds no capture" in err[0] and "frames" in err[0], r.stderr


def test_without_a_browser_nothing_is_located(recording: Path) -> None:
    """Live source, no client: captures are dropped and counted, none located."""
    scene = load_scene("dijk2003-office")
    v = Viewer(scene, source=EmulatorSource(scene, receiver_m=(2.6, 1.7, 1.27)),
               source_kind="emulator", port=free_port())
    v.start()
    try:
        end = time.monotonic() + 60
        while v.captures_without_client < 5 and time.monotonic() < end:
            time.sleep(0.1)
        assert v.captures_without_client >= 5
        assert v.captures_shown == 0 and v.session is not None
        assert v.session.last_capture is None  # never located
    finally:
        v.stop()


def test_a_replay_without_loop_stops_at_its_end(recording: Path) -> None:
    """Each capture is located once; then the source is closed and nothing more runs."""
    v = Viewer(load_scene("dijk2003-office"), source=ReplaySource(recording, rate_hz=None),
               source_kind="replay", port=free_port(), require_client=False)
    v.start()
    try:
        end = time.monotonic() + 120
        while v.captures_shown < 2 and time.monotonic() < end:
            time.sleep(0.1)
        assert v.wait_idle(120)
        assert v.captures_shown == 2
        time.sleep(1.5)
        assert v.captures_shown == 2 and v.source is not None
        assert v.source.state.value == "closed"
        assert v.slow is not None and not v.slow.pending_keys()
    finally:
        v.stop()


def test_a_replay_waits_for_a_browser(recording: Path) -> None:
    v = Viewer(load_scene("dijk2003-office"), source=ReplaySource(recording, rate_hz=None),
               source_kind="replay", port=free_port())
    v.start()
    try:
        time.sleep(2.0)
        assert v.captures_shown == 0 and v.captures_without_client == 0
        assert v.session is not None and v.session.last_capture is None
    finally:
        v.stop()
