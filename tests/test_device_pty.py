"""``workbench emulate`` on real pseudo-terminals, read through pyserial by SerialSource."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    Frame,
    SerialSource,
    SourceState,
    SourceStats,
    paired,
)
from workbench.device import Emulator
from workbench.scene import Scene

RX = ("2.6", "1.7", "1.27")
TIMEOUT = 60.0  # a hang guard, not a timing assertion

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux ptys")


class Device:
    """A ``workbench emulate`` subprocess; ``path`` is the first stdout line's device."""

    def __init__(self, *args: str) -> None:
        cmd = [sys.executable, "-m", "workbench", "emulate", "dijk2003-office", "--pty", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, cwd=Path(__file__).resolve().parents[1])
        assert self.proc.stdout is not None
        first = self.proc.stdout.readline()
        match = re.fullmatch(r"device: (\S+)\n", first)
        if match is None:
            self.proc.kill()
            _, err = self.proc.communicate()
            raise AssertionError(f"first line was {first!r}; stderr: {err}")
        self.path = match.group(1)
        self.stderr = ""

    def finish(self) -> dict[str, int]:
        """Wait for the exit; the counters of the final 'emulate: done:' line."""
        _, self.stderr = self.proc.communicate(timeout=TIMEOUT)
        assert self.proc.returncode == 0, self.stderr
        done = [ln for ln in self.stderr.splitlines() if ln.startswith("emulate: done:")]
        assert len(done) == 1, self.stderr
        return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", done[0])}

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


@pytest.fixture
def devices() -> Iterator[list[Device]]:
    made: list[Device] = []
    yield made
    for d in made:
        d.kill()


def read_all(src: SerialSource, dev: Device) -> list[Frame]:
    """Frames until the device process exited and nothing more came."""
    got: list[Frame] = []
    end = time.monotonic() + TIMEOUT
    while time.monotonic() < end:
        frame = src.get(timeout=0.2)
        if frame is not None:
            got.append(frame)
        elif dev.proc.poll() is not None:
            break
    return got


def reference(office: Scene, n: int, seed: int, rate_hz: float) -> list[tuple[AnnotationFrame, CaptureFrame]]:
    emu = Emulator(office, receiver_m=[float(v) for v in RX], seed=seed, rate_hz=rate_hz)
    return [emu.next_frames() for _ in range(n)]


def check_against(pairs: list[tuple[CaptureFrame, AnnotationFrame | None]],
                  ref: list[tuple[AnnotationFrame, CaptureFrame]]) -> None:
    for cap, ann in pairs:
        ref_ann, ref_cap = ref[cap.seq]
        assert cap == ref_cap  # samples and header, bit for bit: the stream is deterministic
        if ann is not None:
            assert ann == ref_ann


def test_every_capture_arrives_with_its_truth(office: Scene, devices: list[Device]) -> None:
    dev = Device("--rx", *RX, "--rate-hz", "20", "--seed", "1", "--frames", "10")
    devices.append(dev)
    with SerialSource(dev.path, baudrate=921_600, max_queue=1000, reconnect=False) as src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        frames = read_all(src, dev)
        stats: SourceStats = src.stats
    counters = dev.finish()
    pairs = list(paired(frames))
    assert [c.seq for c, _ in pairs] == list(range(10))
    assert all(a is not None and a.data["truth_m"] == [2.6, 1.7, 1.27] for _, a in pairs)
    assert stats.decoder.errors == 0 and stats.decoder.seq_gaps == 0
    check_against(pairs, reference(office, 10, seed=1, rate_hz=20.0))
    assert counters["made"] == counters["sent"] == 10
    assert counters["dropped"] == counters["lost"] == 0


def test_bit_flips_cost_only_the_damaged_frames(office: Scene, devices: list[Device]) -> None:
    n = 12
    dev = Device("--rx", *RX, "--rate-hz", "20", "--seed", "7", "--frames", str(n),
                 "--flip-bits", "0.4")
    devices.append(dev)
    with SerialSource(dev.path, baudrate=921_600, max_queue=1000, reconnect=False) as src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        frames = read_all(src, dev)
        stats = src.stats
    counters = dev.finish()
    damaged = counters["damaged_frames"]
    assert damaged >= 2  # the seed damages some frames ...
    assert len(frames) == 2 * n - damaged  # ... and exactly those are lost
    assert stats.decoder.crc_errors >= 1
    assert stats.decoder.errors >= damaged
    check_against(list(paired(frames)), reference(office, n, seed=7, rate_hz=20.0))


def test_garbage_and_stalls_lose_nothing(office: Scene, devices: list[Device]) -> None:
    n = 8
    dev = Device("--rx", *RX, "--rate-hz", "20", "--seed", "3", "--frames", str(n),
                 "--garbage", "0.7", "--stall-every", "3", "--stall-s", "0.3")
    devices.append(dev)
    with SerialSource(dev.path, baudrate=921_600, max_queue=1000, reconnect=False) as src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        frames = read_all(src, dev)
        stats = src.stats
    counters = dev.finish()
    assert counters["garbage_bursts"] >= 1 and counters["stalls"] == n // 3
    pairs = list(paired(frames))
    assert [c.seq for c, _ in pairs] == list(range(n))
    assert all(a is not None for _, a in pairs)
    assert stats.decoder.bytes_skipped > 0
    check_against(pairs, reference(office, n, seed=3, rate_hz=20.0))


def test_disconnect_and_come_back_on_a_stable_link(office: Scene, devices: list[Device],
                                                   tmp_path: Path) -> None:
    n, every = 15, 5
    link = tmp_path / "ttyEMU"
    dev = Device("--rx", *RX, "--rate-hz", "10", "--seed", "4", "--frames", str(n),
                 "--link", str(link), "--disconnect-every", str(every), "--disconnect-s", "0.5")
    devices.append(dev)
    assert dev.path == str(link) and link.is_symlink()
    states: list[SourceState] = []
    with SerialSource(str(link), baudrate=921_600, max_queue=1000, backoff_s=0.02,
                      max_backoff_s=0.05, on_state=states.append) as src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        frames = read_all(src, dev)
        stats = src.stats
    counters = dev.finish()
    assert SourceState.DISCONNECTED in states
    assert stats.reconnects >= 1 and counters["disconnects"] == n // every
    pairs = list(paired(frames))
    seqs = [c.seq for c, _ in pairs]
    assert seqs == sorted(set(seqs))
    assert seqs[:every] == list(range(every))  # everything before the first disconnect
    missing = set(range(n)) - set(seqs)
    assert len(missing) == counters["lost"]  # lost only what was sent while away ...
    assert all(a is not None for _, a in pairs)  # ... and every capture that came is whole
    check_against(pairs, reference(office, n, seed=4, rate_hz=10.0))
    assert not link.exists()  # the emulator removes its link when it ends


def test_a_reader_that_never_reads_does_not_block_the_device(devices: list[Device]) -> None:
    dev = Device("--rx", *RX, "--rate-hz", "100", "--seed", "5", "--frames", "40", "--buffer", "2")
    devices.append(dev)
    fd = os.open(dev.path, os.O_RDONLY | os.O_NOCTTY)  # opens, never reads
    try:
        counters = dev.finish()  # returns: the device did not block on the full pty
    finally:
        os.close(fd)
    assert counters["made"] == 40
    assert counters["dropped"] > 0  # whole captures dropped, counted
    assert counters["sent"] + counters["dropped"] + counters["lost"] == 40


def test_sigterm_is_a_clean_exit(devices: list[Device]) -> None:
    dev = Device("--rx", *RX, "--rate-hz", "20", "--no-wait")  # endless stream, nobody reads
    devices.append(dev)
    dev.proc.terminate()
    counters = dev.finish()  # exit status 0 and the final summary line
    assert counters["made"] == counters["lost"] + counters["sent"] + counters["dropped"]


def test_bad_options_are_one_line_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x,y,z\n0,1,1,1\n1,1,1\n")
    for args, fragment in ((["--rx", "9", "1", "1"], "outside the room"),
                           (["--path", str(bad)], "bad.csv: line 3"),
                           (["--rx", *RX, "--flip-bits", "2"], "flip_bits"),
                           (["--rx", *RX, "--path", str(bad)], "not allowed with")):
        res = subprocess.run([sys.executable, "-m", "workbench", "emulate", "dijk2003-office", *args],
                             capture_output=True, text=True, timeout=TIMEOUT)
        assert res.returncode == 2 and fragment in res.stderr, res.stderr
        assert "Traceback" not in res.stderr
