"""The emulated device's main loop: captures at the rate, onto a port, with faults.

:func:`stream` makes one capture every ``1 / rate_hz`` seconds (drift-free, no
catch-up burst after a hiccup) and hands its bytes (annotation frame, then
capture frame) to a :class:`~.port.FrameWriter`, which writes them without
blocking. The device keeps counting captures while nobody listens: a capture
made while no reader has the port open, or while the device is "unplugged"
(a disconnect fault), is lost and counted, and the next one a reader sees has a
seq gap -- exactly what a real device does.

On a pty the stream starts when the first reader opens the port (unless
``wait_for_reader=False``), so a reader that opens it after the device path
is announced misses nothing.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..capture import encode_frame
from .emulator import Emulator
from .errors import EmulatorError
from .faults import FaultCounts, FaultInjector
from .port import DevicePort, FrameWriter

__all__ = ["StreamStats", "stream"]

#: Longest wait for a reader to take the last bytes before closing, seconds.
DRAIN_S = 5.0
#: How long the reader's input queue must stay empty to count as drained, seconds.
SETTLE_S = 0.25


@dataclass
class StreamStats:
    """Counters of one run of the device (a plain record owned by :func:`stream`)."""

    made: int = 0  # captures synthesised
    sent: int = 0  # captures whose bytes were all written
    dropped: int = 0  # captures dropped because the output buffer was full
    lost: int = 0  # captures made while no reader listened or while disconnected
    stalls: int = 0
    disconnects: int = 0
    faults: FaultCounts = field(default_factory=FaultCounts)

    def line(self) -> str:
        f = self.faults
        return (f"made={self.made} sent={self.sent} dropped={self.dropped} lost={self.lost} "
                f"damaged_frames={f.damaged_frames} flipped_bits={f.flipped_bits} "
                f"dropped_bytes={f.dropped_bytes} garbage_bursts={f.garbage_bursts} "
                f"stalls={self.stalls} disconnects={self.disconnects}")


def stream(
    emulator: Emulator,
    open_port: Callable[[], DevicePort],
    *,
    faults: FaultInjector,
    stop: threading.Event,
    frames: int | None = None,
    max_units: int = 16,
    bytes_per_s: float | None = None,
    wait_for_reader: bool = True,
    on_open: Callable[[DevicePort], object] | None = None,
    on_status: Callable[[StreamStats], object] | None = None,
    status_every_s: float = 1.0,
) -> StreamStats:
    """Run the device until ``stop`` is set or ``frames`` captures were made.

    ``open_port`` makes the port (again after a disconnect); ``on_open`` is
    called with each new port (e.g. to print its path); ``on_status`` at most
    every ``status_every_s`` seconds. Returns the final counters.
    """
    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, int) or frames < 1):
        raise EmulatorError(f"frames must be a positive int or None, got {frames!r}")
    stats = StreamStats(faults=faults.counts)
    writer = FrameWriter(max_units=max_units, bytes_per_s=bytes_per_s)
    period = 1.0 / emulator.rate_hz
    cfg = faults.config
    first = open_port()
    port: DevicePort | None = first
    if on_open is not None:
        on_open(first)
    last_status = time.monotonic()
    back_at = 0.0  # when a disconnected device comes back

    def service(timeout: float) -> None:
        nonlocal last_status
        if port is not None:
            if not port.ready() and not writer.idle:
                stats.lost += writer.clear()  # the reader went away with these
            writer.pump(port)
            port.wait(min(timeout, 0.05), writing=not writer.idle and not writer.holding)
            writer.pump(port)
        else:
            stop.wait(min(timeout, 0.05))
        stats.sent = writer.written_units
        stats.dropped = writer.dropped_units
        now = time.monotonic()
        if on_status is not None and now - last_status >= status_every_s:
            last_status = now
            on_status(stats)

    try:
        if wait_for_reader:
            while not stop.is_set() and port is not None and not port.ready():
                service(0.05)
        due = time.monotonic()
        while not stop.is_set() and (frames is None or stats.made < frames):
            while (wait := due - time.monotonic()) > 0 and not stop.is_set():
                service(wait)
            if stop.is_set():
                break
            annotation, capture = emulator.next_frames()
            stats.made += 1
            if port is not None and port.ready():
                unit = faults.apply([encode_frame(annotation), encode_frame(capture)])
                writer.offer(unit)
                if faults.stall_due(stats.made):
                    writer.stall(cfg.stall_s, after_bytes=writer.pending_bytes - len(unit) // 2)
                    stats.stalls += 1
                writer.pump(port)
            else:
                stats.lost += 1
            now = time.monotonic()
            if port is not None and faults.disconnect_due(stats.made):
                _drain(port, writer, stop, timeout=min(DRAIN_S, max(cfg.disconnect_s, period)))
                stats.lost += writer.clear()
                port.close()
                port = None
                stats.disconnects += 1
                back_at = now + cfg.disconnect_s
            if port is None and time.monotonic() >= back_at:
                port = open_port()
                if on_open is not None:
                    on_open(port)
            due = max(due + period, time.monotonic())
        if port is not None:
            _drain(port, writer, stop, timeout=DRAIN_S)
    finally:
        stats.sent = writer.written_units
        stats.dropped = writer.dropped_units
        stats.lost += writer.clear()
        if port is not None:
            port.close(unlink=True)
    return stats


def _drain(port: DevicePort, writer: FrameWriter, stop: threading.Event, *, timeout: float) -> None:
    """Write what is pending and wait until the reader took it (``timeout`` at most).

    "Took it" is the reader's input queue staying empty for :data:`SETTLE_S`:
    a pty moves bytes to that queue asynchronously, so one empty look is not enough.
    """
    end = time.monotonic() + timeout
    empty_since: float | None = None
    while time.monotonic() < end and not stop.is_set() and port.ready():
        writer.pump(port)
        now = time.monotonic()
        if writer.idle and port.unread() == 0:
            if empty_since is None:
                empty_since = now
            elif now - empty_since >= SETTLE_S:
                return
        else:
            empty_since = None
        port.wait(0.01, writing=not writer.idle)
