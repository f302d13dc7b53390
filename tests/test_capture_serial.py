"""The live serial source on real pseudo-terminals (and a 127.0.0.1 socket)."""

from __future__ import annotations

import os
import socket
import threading
import time
import tty
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    CaptureSource,
    Frame,
    SerialSource,
    SourceState,
    encode_frame,
    paired,
)
from workbench.errors import ParameterError

TIMEOUT = 20.0  # generous upper bounds; nothing here asserts a timing


def wait_until(pred: Callable[[], bool], timeout: float = TIMEOUT) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def capture(seq: int, n: int = 500) -> CaptureFrame:
    rng = np.random.default_rng(seq)
    samples = rng.integers(-2048, 2048, size=n).astype(np.int16)
    return CaptureFrame(seq=seq, sample_rate_hz=250_000, t0_ns=0, samples=samples)


def stream(seqs: range, *, truth: bool = True) -> bytes:
    out = b""
    for s in seqs:
        out += encode_frame(capture(s))
        if truth:
            out += encode_frame(AnnotationFrame(seq=s, data={"seq": s, "truth_m": [1.0, 2.0, s]}))
    return out


class PtyDevice:
    """A "device" on a real pty; ``link`` is a stable symlink to its slave, like udev's."""

    def __init__(self, link: Path) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        tmp = link.with_name(link.name + ".new")
        if tmp.is_symlink():
            tmp.unlink()
        tmp.symlink_to(os.ttyname(self.slave))
        os.replace(tmp, link)

    def send(self, data: bytes, chunk: int = 997) -> None:
        for i in range(0, len(data), chunk):
            view = memoryview(data)[i : i + chunk]
            while view:
                view = view[os.write(self.master, view) :]

    def unplug(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture
def link(tmp_path: Path) -> Path:
    return tmp_path / "ttyEMU"


@pytest.fixture
def device(link: Path) -> Iterator[PtyDevice]:
    dev = PtyDevice(link)
    yield dev
    dev.unplug()


def collect(source: SerialSource, n_captures: int) -> list[Frame]:
    got: list[Frame] = []
    end = time.monotonic() + TIMEOUT
    while sum(isinstance(f, CaptureFrame) for f in got) < n_captures and time.monotonic() < end:
        frame = source.get(timeout=0.1)
        if frame is not None:
            got.append(frame)
    return got


def drain(source: SerialSource, timeout: float = 0.5) -> list[Frame]:
    out: list[Frame] = []
    while (frame := source.get(timeout=timeout)) is not None:
        out.append(frame)
    return out


def test_every_capture_arrives_in_order(device: PtyDevice, link: Path) -> None:
    taps: list[bytes] = []
    with SerialSource(str(link), baudrate=921_600, on_bytes=taps.append, max_queue=1000) as src:
        assert isinstance(src, CaptureSource)
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        data = stream(range(40))
        device.send(data)
        got = collect(src, 40)
        assert wait_until(lambda: src.stats.decoder.annotations == 40)
        got += drain(src)
        pairs = list(paired(got))
        assert [c.seq for c, _ in pairs] == list(range(40))
        assert all(a is not None and a.data["truth_m"][2] == c.seq for c, a in pairs)
        assert pairs[7][0] == capture(7)
        stats = src.stats
        assert stats.decoder.errors == 0 and stats.decoder.seq_gaps == 0
        assert stats.dropped_captures == 0 and stats.delivered == 80
    assert b"".join(taps) == data  # the raw tap sees exactly the bytes sent
    assert src.state is SourceState.CLOSED


def test_disconnect_reconnect_loses_only_what_was_sent_while_away(
    device: PtyDevice, link: Path
) -> None:
    states: list[SourceState] = []
    src = SerialSource(str(link), on_state=states.append, max_queue=1000, backoff_s=0.02)
    with src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        device.send(stream(range(0, 10)))
        first = collect(src, 10)
        device.unplug()  # the device disappears: the reader gets EIO
        assert src.wait_for_state((SourceState.DISCONNECTED, SourceState.CONNECTING), TIMEOUT)
        # captures 10..14 are "sent" while nobody listens: lost
        returned = PtyDevice(link)  # the device comes back at the same path
        try:
            assert wait_until(
                lambda: src.stats.reconnects == 1 and src.state is SourceState.CONNECTED
            )
            returned.send(stream(range(15, 25)))
            second = collect(src, 10)
            assert wait_until(lambda: src.stats.decoder.annotations == 20)
        finally:
            returned.unplug()
        stats = src.stats
    seqs = [f.seq for f in first + second if isinstance(f, CaptureFrame)]
    assert seqs == [*range(10), *range(15, 25)]
    assert SourceState.DISCONNECTED in states
    assert states.index(SourceState.DISCONNECTED) < len(states) - 1
    assert states[-1] is SourceState.CLOSED
    assert stats.decoder.seq_gaps == 5  # exactly the captures sent while away
    assert stats.decoder.crc_errors == stats.decoder.framing_errors == 0
    assert stats.last_error is not None


def test_full_queue_drops_oldest_captures(device: PtyDevice, link: Path) -> None:
    with SerialSource(str(link), max_queue=4) as src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        device.send(stream(range(20), truth=False))
        assert wait_until(lambda: src.stats.decoder.captures == 20)
        got = [f.seq for f in drain(src, 0.2)]
        stats = src.stats
    assert got == [16, 17, 18, 19]
    assert stats.dropped_captures == 16
    assert stats.decoder.seq_gaps == 0  # dropped by us, not lost on the wire


def test_garbage_on_the_line_is_skipped(device: PtyDevice, link: Path) -> None:
    with SerialSource(str(link)) as src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        device.send(b"\x13\x37" * 500 + b"\x00" + stream(range(3), truth=False) + b"noise\x00")
        got = collect(src, 3)
        assert wait_until(lambda: src.stats.decoder.framing_errors == 2)
    assert [f.seq for f in got] == [0, 1, 2]


def test_socket_url_on_localhost_with_reconnect() -> None:
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    batches = [(range(0, 5), 5), (range(5, 9), 9)]
    connected = threading.Event()
    received = [0]  # captures decoded so far, for the server to know when to hang up

    def on_state(state: SourceState) -> None:
        # opening a port flushes its input, so the "device" waits until it is open
        (connected.set if state is SourceState.CONNECTED else connected.clear)()

    def serve() -> None:
        for seqs, total in batches:
            conn, _ = server.accept()
            with conn:
                connected.wait(TIMEOUT)
                conn.sendall(stream(seqs))
                wait_until(lambda t=total: received[0] >= t)  # type: ignore[misc]

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    got: list[Frame] = []
    try:
        url = f"socket://127.0.0.1:{port}"
        with SerialSource(url, backoff_s=0.02, max_queue=100, on_state=on_state) as src:
            end = time.monotonic() + TIMEOUT
            while received[0] < 9 and time.monotonic() < end:
                frame = src.get(timeout=0.1)
                if frame is not None:
                    got.append(frame)
                    received[0] += isinstance(frame, CaptureFrame)
            stats = src.stats
    finally:
        thread.join(TIMEOUT)
        server.close()
    assert [f.seq for f in got if isinstance(f, CaptureFrame)] == list(range(9))
    assert stats.reconnects == 1


def test_loop_url_opens() -> None:
    with SerialSource("loop://") as src:
        assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
        assert src.get(timeout=0.05) is None


def test_bad_url_closes_with_error() -> None:
    src = SerialSource("nosuchproto://x")
    src.start()
    assert src.wait_for_state(SourceState.CLOSED, TIMEOUT)
    assert src.get(timeout=0) is None
    assert "nosuchproto" in (src.stats.last_error or "")


def test_missing_port_without_reconnect(tmp_path: Path) -> None:
    with SerialSource(str(tmp_path / "absent"), reconnect=False) as src:
        assert src.wait_for_state(SourceState.CLOSED, TIMEOUT)
        assert list(src) == []
        assert "absent" in (src.stats.last_error or "")


def test_missing_port_keeps_trying_until_it_appears(link: Path) -> None:
    with SerialSource(str(link), backoff_s=0.01, max_backoff_s=0.05) as src:
        assert src.wait_for_state(SourceState.CONNECTING, TIMEOUT)
        assert wait_until(lambda: src.stats.last_error is not None)
        dev = PtyDevice(link)
        try:
            assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
            dev.send(stream(range(2), truth=False))
            assert [f.seq for f in collect(src, 2)] == [0, 1]
            assert src.stats.reconnects == 0  # first connection, not a reconnect
        finally:
            dev.unplug()


def test_stop_ends_iteration(device: PtyDevice, link: Path) -> None:
    src = SerialSource(str(link))
    src.start()
    assert src.wait_for_state(SourceState.CONNECTED, TIMEOUT)
    threading.Timer(0.2, src.stop).start()
    assert list(src) == []
    assert src.state is SourceState.CLOSED


@pytest.mark.parametrize(
    "kw", [{"baudrate": 0}, {"baudrate": 9600.0}, {"max_queue": 0}, {"backoff_s": -1}]
)
def test_bad_options(kw: dict) -> None:
    with pytest.raises(ParameterError):
        SerialSource("loop://", **kw)
    with pytest.raises(ParameterError):
        SerialSource("")
