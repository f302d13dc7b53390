"""The device's non-blocking writer on a real pty: whole units or nothing."""

from __future__ import annotations

import os
import select

from workbench.device.port import FrameWriter, PtyPort


def test_full_pty_drops_whole_units_only() -> None:
    port = PtyPort()
    fd = os.open(port.slave_name, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        writer = FrameWriter(max_units=3)
        units = [bytes([1 + k % 250]) * 20_000 + b"\x00" for k in range(40)]
        for unit in units:
            writer.offer(unit)
            writer.pump(port)  # the reader is not reading: the pty fills up
        assert writer.dropped_units > 0
        assert writer.pending_units <= 3
        received = bytearray()
        while not writer.idle:  # now read everything, writing the rest as room appears
            writer.pump(port)
            try:
                received += os.read(fd, 1 << 16)
            except BlockingIOError:
                pass
        while select.select([fd], [], [], 0.5)[0]:  # until the pty stays quiet
            received += os.read(fd, 1 << 16)
        # every unit that went out went out whole: the stream is whole units back to back
        pieces = bytes(received).split(b"\x00")[:-1]
        assert pieces and all(len(p) == 20_000 and len(set(p)) == 1 for p in pieces)
        assert len(pieces) == writer.written_units
        assert writer.written_units + writer.dropped_units == len(units)
    finally:
        os.close(fd)
        port.close()
