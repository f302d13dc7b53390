"""What live ports and recordings have in common: the :class:`CaptureSource` protocol.

A source is started, delivers frames through :meth:`CaptureSource.get` (or
iteration) and is stopped; :attr:`CaptureSource.stats` tells how it is doing.
The locator and the viewer only see this interface, so a live port
(:class:`~.serial_source.SerialSource`) and a recording
(:class:`~.replay.ReplaySource`) are interchangeable.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Container, Iterable, Iterator
from dataclasses import dataclass
from enum import Enum
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

from ..errors import ParameterError
from .decoder import DecodeStats
from .frame import AnnotationFrame, CaptureFrame, Frame

__all__ = ["SourceState", "SourceStats", "CaptureSource", "SourceBase", "QueuedSource",
           "FrameQueue", "paired"]


class SourceState(Enum):
    """Connection state of a source."""

    IDLE = "idle"  # made, not started
    CONNECTING = "connecting"  # trying to open the port
    CONNECTED = "connected"  # reading (a replay: playing)
    DISCONNECTED = "disconnected"  # lost the port; will reconnect after a backoff
    CLOSED = "closed"  # stopped, or gave up, or a replay reached its end


@dataclass(frozen=True)
class SourceStats:
    """A snapshot of a source's counters.

    ``dropped_captures`` were decoded but thrown away because the consumer was
    too slow (queue full); a loss on the wire is ``decoder.seq_gaps`` instead.
    """

    state: SourceState
    decoder: DecodeStats
    delivered: int = 0  # frames returned by get()
    queued: int = 0
    dropped_captures: int = 0
    dropped_annotations: int = 0
    reconnects: int = 0
    loops: int = 0
    last_error: str | None = None


@runtime_checkable
class CaptureSource(Protocol):
    """A stream of frames: a live port or a recording."""

    @property
    def state(self) -> SourceState: ...

    @property
    def stats(self) -> SourceStats: ...

    def start(self) -> None:
        """Begin delivering frames (idempotent)."""

    def stop(self) -> None:
        """Stop for good; :meth:`get` then returns what is queued, then ``None``."""

    def get(self, timeout: float | None = None) -> Frame | None:
        """The next frame, or ``None`` after ``timeout`` seconds or once closed."""

    def __iter__(self) -> Iterator[Frame]:
        """Frames until the source is closed."""

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class SourceBase:
    """What every source shares: iteration over :meth:`get` and use as a context manager.

    Subclasses provide ``start``, ``stop`` and ``get``.
    """

    def start(self) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def get(self, timeout: float | None = None) -> Frame | None:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.get(None)) is not None:
            yield frame

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


class QueuedSource(SourceBase):
    """A source whose producer thread fills a :class:`FrameQueue`.

    Subclasses set ``_queue`` (FrameQueue), ``_cond`` (threading.Condition
    guarding ``_state`` and ``_delivered``), ``_state`` and ``_delivered``.
    """

    _queue: FrameQueue
    _cond: threading.Condition
    _state: SourceState
    _delivered: int

    def get(self, timeout: float | None = None) -> Frame | None:
        frame = self._queue.get(timeout)
        if frame is not None:
            with self._cond:
                self._delivered += 1
        return frame

    def wait_for_state(
        self, states: SourceState | Container[SourceState], timeout: float | None = None
    ) -> bool:
        """Block until the state is (one of) ``states``; False on timeout."""
        wanted = (states,) if isinstance(states, SourceState) else states
        with self._cond:
            return self._cond.wait_for(lambda: self._state in wanted, timeout)


class FrameQueue:
    """A bounded, thread-safe frame queue whose :meth:`put` never blocks.

    When full, :meth:`put` drops the oldest *capture* (with any queued
    annotation of the same seq) to make room, and counts it. Annotations are
    only dropped when the queue holds nothing else.
    """

    def __init__(self, maxsize: int) -> None:
        if isinstance(maxsize, bool) or not isinstance(maxsize, int) or maxsize < 1:
            raise ParameterError(f"queue size must be a positive int, got {maxsize!r}")
        self._max = maxsize
        self._items: deque[Frame] = deque()
        self._cond = threading.Condition()
        self._closed = False
        self.dropped_captures = 0
        self.dropped_annotations = 0

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    @property
    def closed(self) -> bool:
        return self._closed

    def put(self, frame: Frame) -> None:
        with self._cond:
            if len(self._items) >= self._max:
                self._drop_oldest()
            self._items.append(frame)
            self._cond.notify()

    def _drop_oldest(self) -> None:
        items = self._items
        victim = next((f for f in items if isinstance(f, CaptureFrame)), None)
        if victim is None:
            items.popleft()
            self.dropped_annotations += 1
            return
        items.remove(victim)
        self.dropped_captures += 1
        orphans = [f for f in items if isinstance(f, AnnotationFrame) and f.seq == victim.seq]
        for orphan in orphans:
            items.remove(orphan)
            self.dropped_annotations += 1

    def get(self, timeout: float | None = None) -> Frame | None:
        """The oldest frame; ``None`` after ``timeout`` or when closed and empty."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait_for(lambda: self._items or self._closed, timeout)
            return self._items.popleft() if self._items else None

    def close(self) -> None:
        """No more frames will come; wakes every waiting :meth:`get`."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def reopen(self) -> None:
        with self._cond:
            self._closed = False


def paired(frames: Iterable[Frame]) -> Iterator[tuple[CaptureFrame, AnnotationFrame | None]]:
    """Pair each capture with its annotation: ``(capture, annotation or None)``.

    An annotation belongs to the capture with the same seq *next to it* in the
    stream (immediately after it, or immediately before). A capture is held
    until the next frame arrives to see whether its annotation follows; at the
    end of the stream it is yielded alone. Stray annotations are skipped.
    """
    held: CaptureFrame | None = None  # waiting for a following annotation
    early: AnnotationFrame | None = None  # annotation seen before its capture
    for frame in frames:
        if isinstance(frame, AnnotationFrame):
            if held is not None and frame.seq == held.seq:
                yield held, frame
                held = None
            else:
                if held is not None:
                    yield held, None
                    held = None
                early = frame
            continue
        if held is not None:
            yield held, None
        if early is not None and early.seq == frame.seq:
            yield frame, early
            held = None
        else:
            held = frame
        early = None
    if held is not None:
        yield held, None
