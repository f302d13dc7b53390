"""A live capture source: a serial port (or any pyserial URL) read on a thread.

:class:`SerialSource` opens ``/dev/ttyACM0``, ``/dev/pts/N``, ``loop://``,
``socket://127.0.0.1:PORT`` ... with :func:`serial.serial_for_url`, reads on a
background thread, decodes with a :class:`~.decoder.StreamDecoder` and queues
the frames in a bounded :class:`~.source.FrameQueue` (a full queue drops the
oldest captures and counts them; the reader never blocks on the consumer).

When the device disappears (unplugged, ``EIO``, port closed) the source goes
``DISCONNECTED``, drops the partial frame in flight and reopens the same path
with exponential backoff; it never takes the program down. Captures sent while
it was away show up as ``stats.decoder.seq_gaps``.

A port that cannot be opened *at the start* is different: a command should say
so at once rather than wait forever. :meth:`SerialSource.connect` starts the
source and waits until the port is open, raising :class:`~.errors.PortError`
("cannot open /dev/ttyX: No such file or directory") when the first open fails,
or, with ``timeout_s``, when it keeps failing for that long (a device about to
be plugged in). :meth:`SerialSource.start` alone keeps the old behaviour of
retrying a missing port until it appears.
"""

from __future__ import annotations

import errno as _errno
import os
import threading
import time
from collections.abc import Callable
from typing import Any, Self

import serial

from ..errors import ParameterError
from .decoder import StreamDecoder
from .errors import CaptureError, PortError
from .source import FrameQueue, QueuedSource, SourceState, SourceStats

__all__ = ["SerialSource", "open_error_message"]

_MAX_READ = 1 << 16
#: :meth:`SerialSource.connect` waits this long beyond its ``timeout_s`` for an
#: open call in flight (a ``socket://`` URL connecting, a slow USB device).
_OPEN_GRACE_S = 10.0


def open_error_message(port: str, exc: BaseException) -> str:
    """One readable line for a port that cannot be opened.

    pyserial nests the reason ("[Errno 2] could not open port X: [Errno 2] No
    such file or directory: 'X'"); this gives "cannot open X: No such file or
    directory" when the OS error number is known, else pyserial's text.
    """
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code in _errno.errorcode:
        return f"cannot open {port}: {os.strerror(code)}"
    return f"cannot open {port}: {exc}"


def _timeout(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
        raise ParameterError(f"{name} must be a non-negative number or None, got {value!r}")
    return float(value)


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ParameterError(f"{name} must be a positive number, got {value!r}")
    return float(value)


class SerialSource(QueuedSource):
    """Frames from a serial port, read on a background thread.

    ``on_bytes`` is called on the reader thread with every raw chunk, before it
    is decoded (e.g. :meth:`~.recorder.Recorder.write`); if it raises, the source
    closes with ``stats.last_error`` set. ``on_state`` is called on every state
    change. ``reconnect=False`` closes the source at the first failure instead.

    ``connect_timeout_s`` bounds how long a port that cannot be opened at the
    start is retried before the source closes (``stats.last_error`` says why):
    ``None`` (the default) retries until it appears, ``0`` tries once. Use
    :meth:`connect` to start and get a :class:`PortError` instead.
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115_200,
        max_queue: int = 64,
        max_frame_bytes: int | None = None,
        reconnect: bool = True,
        backoff_s: float = 0.05,
        max_backoff_s: float = 2.0,
        read_timeout_s: float = 0.05,
        on_bytes: Callable[[bytes], Any] | None = None,
        on_state: Callable[[SourceState], Any] | None = None,
        connect_timeout_s: float | None = None,
    ) -> None:
        if not isinstance(port, str) or not port:
            raise ParameterError(f"port must be a non-empty path or URL, got {port!r}")
        if isinstance(baudrate, bool) or not isinstance(baudrate, int) or baudrate <= 0:
            raise ParameterError(f"baudrate must be a positive int, got {baudrate!r}")
        self._url = port
        self._baud = baudrate
        self._reconnect = bool(reconnect)
        self._backoff = _positive("backoff_s", backoff_s)
        self._max_backoff = max(_positive("max_backoff_s", max_backoff_s), self._backoff)
        self._read_timeout = _positive("read_timeout_s", read_timeout_s)
        self._connect_timeout = _timeout("connect_timeout_s", connect_timeout_s)
        self._ever_connected = False
        self._on_bytes = on_bytes
        self._on_state = on_state
        self._decoder = StreamDecoder(max_frame_bytes=max_frame_bytes)
        self._queue = FrameQueue(max_queue)
        self._cond = threading.Condition()
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._port: serial.SerialBase | None = None
        self._state = SourceState.IDLE
        self._decoder_stats = self._decoder.stats
        self._delivered = 0
        self._reconnects = 0
        self._last_error: str | None = None

    # ------------------------------------------------------------------ public

    @property
    def port(self) -> str:
        return self._url

    @property
    def state(self) -> SourceState:
        return self._state

    @property
    def stats(self) -> SourceStats:
        with self._cond:
            return SourceStats(
                state=self._state,
                decoder=self._decoder_stats,
                delivered=self._delivered,
                queued=len(self._queue),
                dropped_captures=self._queue.dropped_captures,
                dropped_annotations=self._queue.dropped_annotations,
                reconnects=self._reconnects,
                last_error=self._last_error,
            )

    def start(self) -> None:
        """Start the reader thread (idempotent). A stopped source cannot restart."""
        with self._cond:
            if self._thread is not None:
                return
            if self._state is SourceState.CLOSED:
                raise CaptureError(f"source {self._url!r} is closed and cannot be restarted")
            self._thread = threading.Thread(
                target=self._run, name=f"SerialSource({self._url})", daemon=True
            )
            self._thread.start()

    def connect(self, timeout_s: float = 0.0) -> Self:
        """Start and wait until the port is open; returns ``self``.

        If the port cannot be opened - it does not exist, access is denied, it
        is not a serial device, the URL is bad - the source is stopped and a
        :class:`PortError` with the reason is raised: at the first failed
        attempt with ``timeout_s=0``, or after retrying for ``timeout_s``
        seconds. Once connected, a lost device is reconnected as usual.
        """
        if timeout_s is None:
            raise ParameterError("timeout_s must be a non-negative number, got None")
        wait = float(_timeout("timeout_s", timeout_s) or 0.0)
        with self._cond:
            if self._thread is None:
                self._connect_timeout = wait
        self.start()
        with self._cond:
            self._cond.wait_for(
                lambda: self._ever_connected or self._state is SourceState.CLOSED,
                wait + _OPEN_GRACE_S,
            )
            ok = self._ever_connected
            why = self._last_error
        if ok:
            return self
        self.stop()
        if why is None:
            why = f"cannot open {self._url}: no answer within {wait + _OPEN_GRACE_S:g} s"
        raise PortError(why + (f" (retried for {wait:g} s)" if wait > 0 else ""))

    def stop(self, timeout: float = 5.0) -> None:
        """Stop reading and close the port; queued frames stay available to :meth:`get`."""
        self._stop_event.set()
        with self._cond:
            port = self._port
        if port is not None:
            try:
                port.cancel_read()  # wakes a blocking read where supported
            except Exception:  # best effort; the read times out anyway
                pass
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        self._set_state(SourceState.CLOSED)
        self._queue.close()

    def __repr__(self) -> str:
        return f"SerialSource({self._url!r}, baudrate={self._baud}, state={self._state.value})"

    # ------------------------------------------------------------------ reader thread

    def _set_state(self, state: SourceState) -> None:
        with self._cond:
            if self._state is state or self._state is SourceState.CLOSED:
                return
            self._state = state
            self._cond.notify_all()
        if self._on_state is not None:
            try:
                self._on_state(state)
            except Exception as exc:  # a callback must not kill the reader
                self._error(f"on_state callback failed: {exc!r}")

    def _error(self, message: str) -> None:
        with self._cond:
            self._last_error = message

    def _run(self) -> None:
        delay = self._backoff
        connected_before = False
        started = time.monotonic()
        try:
            while not self._stop_event.is_set():
                self._set_state(SourceState.CONNECTING)
                try:
                    port = serial.serial_for_url(
                        self._url, baudrate=self._baud, timeout=self._read_timeout
                    )
                except ValueError as exc:  # bad URL or settings: retrying cannot help
                    self._error(open_error_message(self._url, exc))
                    return
                except (serial.SerialException, OSError) as exc:
                    self._error(open_error_message(self._url, exc))
                    pause = delay
                    if not connected_before and self._connect_timeout is not None:
                        left = started + self._connect_timeout - time.monotonic()
                        if left <= 0:
                            return  # the first open failed for long enough: give up
                        pause = min(delay, left)
                    if not self._reconnect or self._stop_event.wait(pause):
                        return
                    delay = min(2 * delay, self._max_backoff)
                    continue
                with self._cond:
                    self._port = port
                    self._ever_connected = True
                    if connected_before:
                        self._reconnects += 1
                connected_before = True
                delay = self._backoff
                self._set_state(SourceState.CONNECTED)
                try:
                    ok = self._pump(port)
                finally:
                    with self._cond:
                        self._port = None
                    try:
                        port.close()
                    except Exception:  # the device is gone already
                        pass
                    self._decoder.reset()
                    with self._cond:
                        self._decoder_stats = self._decoder.stats
                if not ok or self._stop_event.is_set():
                    return
                self._set_state(SourceState.DISCONNECTED)
                if not self._reconnect or self._stop_event.wait(delay):
                    return
        finally:
            self._set_state(SourceState.CLOSED)
            self._queue.close()

    def _pump(self, port: serial.SerialBase) -> bool:
        """Read until the port fails (True: reconnect) or the tap fails (False)."""
        decoder = self._decoder
        while not self._stop_event.is_set():
            try:
                waiting = port.in_waiting
                data = port.read(min(max(waiting, 1), _MAX_READ))
            except (serial.SerialException, OSError) as exc:
                self._error(f"{self._url}: {exc}")
                return True
            if not data:
                continue
            if self._on_bytes is not None:
                try:
                    self._on_bytes(data)
                except Exception as exc:  # reported through stats
                    self._error(f"on_bytes callback failed: {exc}")
                    return False
            frames = decoder.feed(data)
            with self._cond:
                self._decoder_stats = decoder.stats
            for frame in frames:
                self._queue.put(frame)
        return True
