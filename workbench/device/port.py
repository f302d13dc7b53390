"""Where the emulated device writes: a pseudo-terminal or a real port, never blocking.

:class:`PtyPort` is the master side of a fresh pty whose slave (``/dev/pts/N``,
raw mode) is the device a reader opens. It knows when a reader has the slave
open (the master reports a hang-up while nobody does) and when the reader
flushed its input on opening (``TIOCPKT`` packet mode), so the stream can start
exactly when a reader is listening, like a USB device whose host opened it.

:class:`SerialPort` writes to a port or pyserial URL with non-blocking writes.

:class:`FrameWriter` holds the bytes not written yet, in whole units (one
capture with its annotation): a unit is either written completely or dropped
before its first byte; the pending buffer is bounded, so a reader that does
not read costs dropped captures, counted, never a blocked device.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import select
import struct
import termios
import time
import tty
from collections import deque
from pathlib import Path
from typing import Protocol

import serial

from ..capture.serial_source import open_error_message
from .errors import DeviceError

__all__ = ["DevicePort", "PtyPort", "SerialPort", "FrameWriter"]

_TIOCPKT_FLUSHREAD = 0x01
#: After a reader opened the slave without flushing its input, start anyway after this.
_FLUSH_GRACE_S = 0.3


class DevicePort(Protocol):
    """The byte sink of the device."""

    @property
    def path(self) -> str: ...

    def ready(self) -> bool:
        """Whether a reader is listening (bytes written now will be read)."""

    def wait(self, timeout: float, *, writing: bool = True) -> None:
        """Wait up to ``timeout`` s for a change of state, or (``writing``) room for bytes."""

    def write(self, data: memoryview) -> int:
        """Write what can be written now, without blocking; the number of bytes written."""

    def unread(self) -> int:
        """Bytes written but not read yet (0 if unknown)."""

    def close(self, *, unlink: bool = False) -> None:
        """Close the port; ``unlink`` also removes a symlink the port made."""


def link_to(link: Path, target: str) -> None:
    """Point the symlink ``link`` at ``target`` atomically (create or re-point)."""
    if link.exists() and not link.is_symlink():
        raise DeviceError(f"{link} exists and is not a symlink; refusing to replace it")
    tmp = link.with_name(f".{link.name}.{os.getpid()}.new")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    try:
        tmp.symlink_to(target)
        os.replace(tmp, link)
    except OSError as exc:
        raise DeviceError(f"cannot link {link} to {target}: {exc.strerror or exc}") from None


class PtyPort:
    """A new pseudo-terminal; ``link`` (optional) is a symlink kept pointing at its slave."""

    def __init__(self, *, link: Path | None = None, baudrate: int | None = None) -> None:
        try:
            master, slave = os.openpty()
        except OSError as exc:
            raise DeviceError(f"cannot create a pseudo-terminal: {exc.strerror or exc}") from None
        try:
            tty.setraw(slave)  # bytes pass unchanged (no echo, no CR/LF mapping)
            if baudrate is not None:
                attrs = termios.tcgetattr(slave)
                speed = getattr(termios, f"B{baudrate}", None)
                if speed is not None:
                    attrs[4] = attrs[5] = speed
                    termios.tcsetattr(slave, termios.TCSANOW, attrs)
            self._slave_name = os.ttyname(slave)
            fcntl.ioctl(master, termios.TIOCPKT, struct.pack("i", 1))
            os.set_blocking(master, False)
        except OSError:
            os.close(master)
            raise
        finally:
            os.close(slave)  # a reader's open is seen as the hang-up going away
        self._fd = master
        self._link = link
        if link is not None:
            try:
                link_to(link, self._slave_name)
            except DeviceError:
                os.close(master)
                raise
        self._poll = select.poll()
        self._poll.register(master, select.POLLIN | select.POLLOUT)
        self._reader_since: float | None = None
        self._flushed = False
        self._events = 0

    @property
    def path(self) -> str:
        return str(self._link) if self._link is not None else self._slave_name

    @property
    def slave_name(self) -> str:
        return self._slave_name

    def _service(self, timeout: float, *, writing: bool = False) -> int:
        """Poll the master once; read and interpret status packets. Returns the events."""
        if self._fd < 0:
            return 0
        self._poll.modify(self._fd, select.POLLIN | (select.POLLOUT if writing else 0))
        events = self._poll.poll(max(timeout, 0.0) * 1000.0)
        ev = events[0][1] if events else 0
        now = time.monotonic()
        if ev & select.POLLHUP:
            self._reader_since = None
            self._flushed = False
        elif self._reader_since is None:
            self._reader_since = now
            self._flushed = False
        if ev & select.POLLIN:
            try:
                packet = os.read(self._fd, 4096)
            except OSError:
                packet = b""
            if packet and packet[0] & _TIOCPKT_FLUSHREAD and not ev & select.POLLHUP:
                self._flushed = True
        self._events = ev
        return ev

    def ready(self) -> bool:
        self._service(0.0)
        since = self._reader_since
        if since is None:
            return False
        return self._flushed or time.monotonic() - since >= _FLUSH_GRACE_S

    def wait(self, timeout: float, *, writing: bool = True) -> None:
        ev = self._service(timeout, writing=writing)
        if ev & select.POLLHUP or (writing and not ev & select.POLLOUT):
            # a hang-up keeps poll returning at once: sleep instead of spinning
            time.sleep(max(min(timeout, 0.02), 0.0))

    def write(self, data: memoryview) -> int:
        try:
            return os.write(self._fd, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EAGAIN):
                return 0
            raise DeviceError(f"cannot write to {self.path}: {exc.strerror or exc}") from None

    def unread(self) -> int:
        """Bytes waiting in the slave's input queue (FIONREAD on a transient slave fd)."""
        try:
            fd = os.open(self._slave_name, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return 0
        try:
            buf = fcntl.ioctl(fd, termios.FIONREAD, struct.pack("i", 0))
            return int(struct.unpack("i", buf)[0])
        except OSError:
            return 0
        finally:
            os.close(fd)

    def close(self, *, unlink: bool = False) -> None:
        """Close the master (the reader sees a hang-up); ``unlink`` removes our symlink too."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        link = self._link
        if unlink and link is not None and link.is_symlink():
            with contextlib.suppress(OSError):
                if os.readlink(link) == self._slave_name:
                    link.unlink()


class SerialPort:
    """A serial port or pyserial URL opened for non-blocking writes."""

    def __init__(self, url: str, *, baudrate: int) -> None:
        try:
            self._port = serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=0)
        except (ValueError, serial.SerialException, OSError) as exc:
            raise DeviceError(open_error_message(url, exc)) from None
        self._url = url
        self._fd: int | None = None
        if type(self._port) is serial.Serial:  # a posix port: write its fd, non-blocking
            self._fd = self._port.fileno()
            os.set_blocking(self._fd, False)

    @property
    def path(self) -> str:
        return self._url

    def ready(self) -> bool:
        return True

    def wait(self, timeout: float, *, writing: bool = True) -> None:
        if not writing:
            time.sleep(max(min(timeout, 0.05), 0.0))
            return
        try:
            fd = self._port.fileno()
        except (AttributeError, NotImplementedError, serial.SerialException, OSError):
            time.sleep(max(min(timeout, 0.005), 0.0))
            return
        select.select([], [fd], [], max(timeout, 0.0))

    def write(self, data: memoryview) -> int:
        if self._fd is not None:  # pyserial's write blocks on a full port even with timeout 0
            try:
                return os.write(self._fd, data)
            except BlockingIOError:
                return 0
            except OSError as exc:
                raise DeviceError(f"cannot write to {self._url}: {exc.strerror or exc}") from None
        try:
            n = self._port.write(data)
        except serial.SerialTimeoutException:
            return 0
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"cannot write to {self._url}: {exc}") from None
        return int(n or 0)

    def unread(self) -> int:
        try:
            return int(self._port.out_waiting)
        except (AttributeError, NotImplementedError, serial.SerialException, OSError):
            return 0

    def close(self, *, unlink: bool = False) -> None:
        with contextlib.suppress(Exception):
            self._port.close()


class FrameWriter:
    """A bounded buffer of whole units, written without blocking.

    ``max_units`` units may wait (the one being written included); offering one
    more drops the oldest unit not started yet. ``bytes_per_s`` paces the
    writes like a UART (None: as fast as the port takes them).
    """

    def __init__(self, *, max_units: int = 16, bytes_per_s: float | None = None) -> None:
        if isinstance(max_units, bool) or not isinstance(max_units, int) or max_units < 1:
            raise DeviceError(f"max_units must be a positive int, got {max_units!r}")
        if bytes_per_s is not None and not bytes_per_s > 0:
            raise DeviceError(f"bytes_per_s must be positive, got {bytes_per_s}")
        self._max = max_units
        self._rate = bytes_per_s
        self._units: deque[bytes] = deque()
        self._offset = 0  # bytes of the head unit already written
        self._hold_until = 0.0
        self._hold_after: int | None = None  # write this many more bytes, then hold
        self._stall_s = 0.0
        self._credit = 0.0
        self._credit_at = time.monotonic()
        self.dropped_units = 0
        self.written_units = 0
        self.written_bytes = 0

    @property
    def pending_units(self) -> int:
        return len(self._units)

    @property
    def pending_bytes(self) -> int:
        return sum(len(u) for u in self._units) - self._offset

    @property
    def idle(self) -> bool:
        return not self._units

    def offer(self, unit: bytes) -> None:
        """Queue a unit; drops the oldest unstarted unit if the buffer is full."""
        if len(self._units) >= self._max:
            start = 1 if self._offset else 0
            if start < len(self._units):
                del self._units[start]
            else:  # only a half-written unit ahead: the new one has to go
                self.dropped_units += 1
                return
            self.dropped_units += 1
        self._units.append(unit)

    def clear(self) -> int:
        """Forget everything pending (the reader went away); the number of units lost."""
        n = len(self._units)
        self._units.clear()
        self._offset = 0
        self._hold_after = None
        return n

    def stall(self, seconds: float, *, after_bytes: int) -> None:
        """Write ``after_bytes`` more bytes, then nothing for ``seconds``."""
        self._hold_after = max(after_bytes, 0)
        self._stall_s = seconds

    def pump(self, port: DevicePort) -> None:
        """Write as much as the port takes now."""
        now = time.monotonic()
        if now < self._hold_until:
            return
        if self._rate is not None:
            self._credit = min(self._credit + (now - self._credit_at) * self._rate, 4096.0)
            self._credit_at = now
        while self._units:
            head = self._units[0]
            view = memoryview(head)[self._offset:]
            if self._hold_after is not None:
                view = view[: self._hold_after]
            if self._rate is not None:
                view = view[: int(self._credit)]
            if not view:
                if self._hold_after == 0:
                    self._hold_after = None
                    self._hold_until = time.monotonic() + self._stall_s
                return
            n = port.write(view)
            if n <= 0:
                return
            self._offset += n
            self.written_bytes += n
            if self._hold_after is not None:
                self._hold_after -= n
            if self._rate is not None:
                self._credit -= n
            if self._offset >= len(head):
                self._units.popleft()
                self._offset = 0
                self.written_units += 1
            if self._hold_after == 0:
                self._hold_after = None
                self._hold_until = time.monotonic() + self._stall_s
                return

    @property
    def holding(self) -> bool:
        """True during a stall (nothing will be written until it ends)."""
        return time.monotonic() < self._hold_until
