"""Replay: a recording as a capture source, with pace, seek, pause and loop.

:class:`ReplaySource` has the interface of a live port
(:class:`~.source.CaptureSource`), so the locator and the viewer cannot tell the
two apart. It needs no thread: :meth:`ReplaySource.get` waits until the next
capture is due. Captures are paced at ``rate_hz`` (or delivered as fast as they
are asked for with ``rate_hz=None``); annotations follow their neighbours
without delay. :meth:`pause`, :meth:`resume` and :meth:`seek` may be called from
any thread and wake a waiting :meth:`~ReplaySource.get`.

:func:`open_recording` reads a recording and refuses one that holds no capture
at all (an empty file, random bytes, text, a fully corrupted ``.usig``) with a
:class:`NoCaptureError` that quotes the decoder's statistics, so a command can
say so instead of reporting "0 frames" as a success.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Container, Sequence

from ..errors import ParameterError
from .decoder import DecodeStats, read_usig
from .errors import CaptureError, RecordingError
from .frame import AnnotationFrame, CaptureFrame, Frame
from .source import SourceBase, SourceState, SourceStats

__all__ = ["NoCaptureError", "ReplaySource", "describe_stats", "open_recording"]


class NoCaptureError(RecordingError, ValueError):
    """A recording holds no capture frame (empty, not a recording, or all damaged)."""


def describe_stats(stats: DecodeStats) -> str:
    """The decoder's counters as one readable phrase (for messages and summaries)."""
    if stats.bytes_total == 0:
        return "0 bytes"
    parts = [
        f"{stats.bytes_total} bytes",
        f"{stats.frames} frames decoded ({stats.captures} captures, "
        f"{stats.annotations} annotations)",
        f"{stats.bytes_skipped} bytes skipped",
    ]
    errors = [
        f"{n} {name}"
        for n, name in (
            (stats.framing_errors, "framing errors"),
            (stats.crc_errors, "CRC errors"),
            (stats.payload_errors, "bad annotations"),
            (stats.oversize_frames, "oversize frames"),
            (stats.truncated_frames, "truncated frames"),
        )
        if n
    ]
    if errors:
        parts.append(", ".join(errors))
    return ", ".join(parts)


def open_recording(
    path: str | os.PathLike[str], *, max_frame_bytes: int | None = None
) -> tuple[list[Frame], DecodeStats]:
    """Frames and decoder statistics of a ``.usig`` recording that holds captures.

    Raises :class:`~.errors.RecordingError` if the file cannot be read and
    :class:`NoCaptureError` (one line: the path, why, the decoder's statistics)
    if it decodes to no capture frame. A partly damaged recording is accepted:
    its losses are in the returned statistics.
    """
    frames, stats = read_usig(path, max_frame_bytes=max_frame_bytes)
    if stats.captures == 0:
        name = os.fspath(path)
        if stats.bytes_total == 0:
            why = "the file is empty"
        elif stats.frames == 0:
            why = "not a capture recording, or damaged throughout"
        else:
            why = "it has annotations only"
        raise NoCaptureError(f"{name} holds no capture ({why}): decoder read {describe_stats(stats)}")
    return frames, stats


class ReplaySource(SourceBase):
    """Frames of a ``.usig`` recording (or of a sequence of frames).

    ``rate_hz`` is the capture rate to replay at (e.g. the device's 10 Hz);
    ``None`` replays as fast as possible. With ``loop=True`` the recording
    restarts at its end (``stats.loops`` counts the restarts); otherwise the
    source closes at its end. The whole recording is decoded when the source is
    made: a missing file raises :class:`~.errors.RecordingError` right away, and
    with ``require_captures=True`` a recording without a single capture raises
    :class:`NoCaptureError` (see :func:`open_recording`).
    """

    def __init__(
        self,
        recording: str | os.PathLike[str] | Sequence[Frame],
        *,
        rate_hz: float | None = None,
        loop: bool = False,
        max_frame_bytes: int | None = None,
        require_captures: bool = False,
    ) -> None:
        if rate_hz is not None and (
            isinstance(rate_hz, bool)
            or not isinstance(rate_hz, int | float)
            or not math.isfinite(rate_hz)
            or rate_hz <= 0
        ):
            raise ParameterError(f"rate_hz must be a positive number or None, got {rate_hz!r}")
        if isinstance(recording, str | os.PathLike):
            read = open_recording if require_captures else read_usig
            frames, stats = read(recording, max_frame_bytes=max_frame_bytes)
            self._name = os.fspath(recording)
        else:
            frames = list(recording)
            if not all(isinstance(f, CaptureFrame | AnnotationFrame) for f in frames):
                raise ParameterError("recording must be a path or a sequence of frames")
            n_caps = sum(isinstance(f, CaptureFrame) for f in frames)
            if require_captures and n_caps == 0:
                raise NoCaptureError(f"the recording of {len(frames)} frames holds no capture")
            stats = DecodeStats(
                frames=len(frames), captures=n_caps, annotations=len(frames) - n_caps
            )
            self._name = f"<{len(frames)} frames>"
        self._frames: tuple[Frame, ...] = tuple(frames)
        self._file_stats = stats
        self._period = None if rate_hz is None else 1.0 / rate_hz
        self._loop = bool(loop)
        self._cond = threading.Condition()
        self._state = SourceState.IDLE
        self._stopped = False
        self._paused = False
        self._index = 0
        self._next_due = 0.0
        self._delivered = 0
        self._loops = 0

    # ------------------------------------------------------------------ inspection

    @property
    def frames(self) -> tuple[Frame, ...]:
        return self._frames

    @property
    def position(self) -> int:
        """Index of the next frame to deliver."""
        return self._index

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def state(self) -> SourceState:
        return self._state

    @property
    def stats(self) -> SourceStats:
        with self._cond:
            return SourceStats(
                state=self._state,
                decoder=self._file_stats,
                delivered=self._delivered,
                queued=len(self._frames) - self._index,
                loops=self._loops,
            )

    # ------------------------------------------------------------------ control

    def start(self) -> None:
        """Start playing (idempotent). A stopped source cannot restart."""
        with self._cond:
            if self._stopped:
                raise CaptureError(f"replay of {self._name} is stopped and cannot be restarted")
            if self._state is SourceState.IDLE:
                self._next_due = time.monotonic()
                self._set_state(SourceState.CONNECTED)

    def stop(self) -> None:
        """Stop for good; :meth:`get` then returns ``None``."""
        with self._cond:
            self._stopped = True
            self._set_state(SourceState.CLOSED)

    def pause(self) -> None:
        """Hold the replay at the current frame until :meth:`resume`."""
        with self._cond:
            self._paused = True
            self._cond.notify_all()

    def resume(self) -> None:
        """Continue after :meth:`pause`; the next capture is due at once."""
        with self._cond:
            self._paused = False
            self._next_due = time.monotonic()
            self._cond.notify_all()

    def seek(self, seq: int) -> None:
        """Continue at the capture ``seq`` (or the first one after it in the file).

        An annotation of that capture just before it is replayed too. Seeking a
        replay that reached its end plays again. Raises :class:`CaptureError`
        (a ``ValueError``) if no capture has a seq >= ``seq``.
        """
        frames = self._frames
        caps = [i for i, f in enumerate(frames) if isinstance(f, CaptureFrame)]
        index = next((i for i in caps if frames[i].seq == seq), None)
        if index is None:
            index = next((i for i in caps if frames[i].seq > seq), None)
        if index is None:
            raise _SeekError(f"no capture with seq >= {seq} in {self._name}")
        if index > 0 and isinstance(frames[index - 1], AnnotationFrame):
            if frames[index - 1].seq == frames[index].seq:
                index -= 1
        with self._cond:
            self._index = index
            self._next_due = time.monotonic()
            if self._state is SourceState.CLOSED and not self._stopped:
                self._state = SourceState.CONNECTED
            self._cond.notify_all()

    def wait_for_state(
        self, states: SourceState | Container[SourceState], timeout: float | None = None
    ) -> bool:
        """Block until the state is (one of) ``states``; False on timeout."""
        wanted = (states,) if isinstance(states, SourceState) else states
        with self._cond:
            return self._cond.wait_for(lambda: self._state in wanted, timeout)

    # ------------------------------------------------------------------ delivery

    def get(self, timeout: float | None = None) -> Frame | None:
        """The next frame when it is due; ``None`` after ``timeout`` or at the end."""
        deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
        with self._cond:
            while True:
                if self._state is SourceState.CLOSED:
                    return None
                now = time.monotonic()
                if self._state is SourceState.IDLE or self._paused:
                    if not self._wait(deadline, None, now):
                        return None
                    continue
                if self._index >= len(self._frames):
                    if self._loop and self._frames:
                        self._index = 0
                        self._loops += 1
                        continue
                    self._set_state(SourceState.CLOSED)
                    return None
                frame = self._frames[self._index]
                if isinstance(frame, CaptureFrame) and self._period is not None:
                    if now < self._next_due:
                        if not self._wait(deadline, self._next_due, now):
                            return None
                        continue
                    # drift-free schedule, but no burst to catch up after a stall
                    self._next_due = max(self._next_due + self._period, now)
                self._index += 1
                self._delivered += 1
                return frame

    def __repr__(self) -> str:
        return f"ReplaySource({self._name!r}, state={self._state.value})"

    # ------------------------------------------------------------------ internals

    def _set_state(self, state: SourceState) -> None:
        self._state = state
        self._cond.notify_all()

    def _wait(self, deadline: float | None, due: float | None, now: float) -> bool:
        """Wait for a change, until ``due`` at most; False once ``deadline`` passed."""
        if deadline is not None and now >= deadline:
            return False
        ends = [t for t in (deadline, due) if t is not None]
        self._cond.wait(None if not ends else min(ends) - now)
        return True


class _SeekError(CaptureError, ValueError):
    """No capture to seek to."""
