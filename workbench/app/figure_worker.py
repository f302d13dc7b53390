"""The viewer's capture path without its figures: every capture tracked, drawing coalesced.

A 10 Hz soak of the tracking viewer (issue 12, deliverable 4) answered only 363 of
1200 captures: the capture job located a capture and then drew the LoS sphere
(about 12 ms), the match map (a matplotlib figure, about 0.15-0.2 s when drawn)
and the orientation map (its scores and figure, 0.1-0.3 s) before the next one,
and the latest-wins runner replaced the captures that came meanwhile, so the
tracker never saw them. Two pieces take the figures off that path:

* :class:`CaptureQueue`: the source thread appends every capture to a FIFO and
  posts one "capture" job to the viewer's slow runner; the job tracks the
  queued captures one by one, in order (:meth:`Viewer.on_capture
  <workbench.app.viewer.Viewer.on_capture>`: the tracker, then the capture's
  numbers: status, estimate, alternatives, truth, trail, ellipsoid,
  prediction). Nothing is replaced; only a backlog of more than ``max_backlog``
  captures (a minute at 10 Hz) drops its oldest, and counts it as skipped. With
  tracking off (each capture located alone, no continuity needed) only the newest
  waits, as before.
* :class:`FigureWorker`: the drawing of a capture (the painted LoS sphere and
  its legend, the match map, the orientation map) goes to a thread of its own,
  a :class:`~.worker.LatestWins` runner: a newer request replaces a pending one
  of the same key, so drawing is never queued up behind the captures, and the
  picture is always of the newest capture. ``request(..., min_interval_s=)``
  draws at most that often; a request inside the interval is kept (the newest)
  and drawn when the interval is up, so the last capture of a burst is drawn. While
  captures wait to be tracked (``hold``), a due figure waits too (at most
  :data:`MAX_HOLD_S`): the tracker gets the CPU first.

The figure thread takes none of the slow runner's lock: its jobs read a
capture's immutable :class:`~.session.CaptureView` (and the locator it was made
with) and assign image and mesh handles. viser has no server-side state of the
visible tab (1.1.1), so a hidden tab's figure is drawn too, at its interval.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from .worker import LatestWins

if TYPE_CHECKING:
    from ..capture import AnnotationFrame, CaptureFrame

__all__ = ["CaptureQueue", "FigureWorker", "MAX_BACKLOG"]

#: captures the queue holds before it drops its oldest (a minute at 10 Hz)
MAX_BACKLOG = 600

#: while ``hold()`` says the tracker is behind, a figure waits this long and asks again ...
HOLD_RETRY_S = 0.2
#: ... but never longer than this after the key's last draw
MAX_HOLD_S = 5.0

#: timings kept for the benchmark (the last this many)
_KEEP = 100_000


class FigureWorker:
    """Draw on a thread of its own; per key the newest request wins, at most once per interval.

    ``submit(key, job)`` is :meth:`request` without an interval (the signature the
    layers' ``defer`` hooks take). ``hold``: while it returns True (the viewer: captures
    are waiting to be tracked) a due figure waits, :data:`HOLD_RETRY_S` at a time and at
    most :data:`MAX_HOLD_S` after its key's last draw, so the tracker gets the CPU first.
    ``drawn[key]`` counts the jobs run, ``seconds[key]`` their durations (wall clock, s),
    ``held`` the waits for ``hold``.
    """

    def __init__(self, *, on_error: Callable[[str, BaseException], None] | None = None,
                 on_success: Callable[[str], None] | None = None,
                 hold: Callable[[], bool] | None = None) -> None:
        self.runner = LatestWins(on_error=on_error, on_success=on_success,
                                 name="workbench-view-figures")
        self._hold = hold
        self.held = 0
        self.drawn: dict[str, int] = {}
        self.seconds: dict[str, deque[float]] = {}
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}  # when each key's last job was posted to run
        self._deferred: dict[str, tuple[Callable[[], None], float]] = {}  # newest, waiting
        self._timers: dict[str, threading.Timer] = {}
        self._stopped = False

    def submit(self, key: str, job: Callable[[], None]) -> None:
        self.request(key, job)

    def request(self, key: str, job: Callable[[], None], *, min_interval_s: float = 0.0) -> None:
        """Post ``job`` under ``key``; within ``min_interval_s`` of the key's last run it
        waits for the interval's end (replaced by any newer request meanwhile)."""
        with self._lock:
            if self._stopped:
                return
            self._deferred[key] = (job, min_interval_s)
            if key not in self._timers:
                self._schedule(key)

    def _schedule(self, key: str) -> None:  # under self._lock; key has no timer
        job, interval = self._deferred[key]
        now = time.monotonic()
        last = self._last.get(key, -1e18)
        wait = last + interval - now
        if wait <= 0.0 and self._hold is not None and now - last < MAX_HOLD_S and self._hold():
            wait = HOLD_RETRY_S
            self.held += 1
        if wait <= 0.0:
            del self._deferred[key]
            self._post(key, job)
            return
        t = threading.Timer(wait, self._fire, args=(key,))
        t.daemon = True
        self._timers[key] = t
        t.start()

    def _fire(self, key: str) -> None:
        with self._lock:
            self._timers.pop(key, None)
            if key in self._deferred and not self._stopped:
                self._schedule(key)

    def _post(self, key: str, job: Callable[[], None]) -> None:  # under self._lock
        self._last[key] = time.monotonic()

        def timed() -> None:
            t = time.perf_counter()
            job()
            dt = time.perf_counter() - t
            with self._lock:
                self.drawn[key] = self.drawn.get(key, 0) + 1
                self.seconds.setdefault(key, deque(maxlen=_KEEP)).append(dt)

        self.runner.submit(key, timed)

    def wait_idle(self, timeout: float | None = 10.0) -> bool:
        """Wait until no request is deferred, pending or running; False on timeout."""
        end = time.monotonic() + (timeout if timeout is not None else 1e9)
        while True:
            with self._lock:
                timers = list(self._timers.values())
            for t in timers:
                t.join(max(0.0, end - time.monotonic()))
            if not self.runner.wait_idle(max(0.0, end - time.monotonic())):
                return False
            with self._lock:
                if not self._timers:
                    return True
            if time.monotonic() >= end:
                return False

    def stop(self) -> None:
        with self._lock:
            self._stopped = True
            for t in self._timers.values():
                t.cancel()
            self._timers.clear()
            self._deferred.clear()
        self.runner.stop()


class CaptureQueue:
    """Every capture of a source, tracked in order on the viewer's slow runner.

    ``post(frame, annotation)`` (the source thread) appends and posts the "capture"
    job through ``submit`` (the viewer's :meth:`~workbench.app.viewer.Viewer.submit`);
    the job (:meth:`drain`) hands the oldest queued capture to ``handle`` (the viewer's
    ``on_capture``) and posts itself again while more wait. ``keep_all`` (default: always):
    when it returns False (the viewer: tracking is off, each capture is located alone,
    a full search slower than 10 Hz) only the newest capture is kept, as before, and the
    older ones count as skipped. ``received``, ``handled``, ``skipped`` (also those
    dropped from a backlog of more than ``max_backlog``), ``max_seen`` (the longest
    backlog) and ``latency_s`` (from ``post`` to the end of ``handle``, per capture) are
    for the benchmark and tests.
    """

    def __init__(self, handle: Callable[[CaptureFrame, AnnotationFrame | None], None],
                 submit: Callable[[str, Callable[[], None]], None], *,
                 max_backlog: int = MAX_BACKLOG,
                 on_skip: Callable[[], None] | None = None,
                 keep_all: Callable[[], bool] | None = None) -> None:
        self._handle = handle
        self._keep_all = keep_all
        self._submit = submit
        self._on_skip = on_skip
        self.max_backlog = max(1, int(max_backlog))
        self._q: deque[tuple[CaptureFrame, AnnotationFrame | None, float]] = deque()
        self._lock = threading.Lock()
        self.received = 0
        self.handled = 0
        self.skipped = 0
        self.max_seen = 0
        self.latency_s: deque[float] = deque(maxlen=_KEEP)
        self._closed = False

    def __len__(self) -> int:
        with self._lock:
            return len(self._q)

    def close(self) -> None:
        """The viewer stops: forget the queued captures, take no more."""
        with self._lock:
            self._closed = True
            self._q.clear()

    def post(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> None:
        limit = (self.max_backlog if self._keep_all is None or self._keep_all() else 1)
        skipped = 0
        with self._lock:
            if self._closed:
                return
            self._q.append((frame, annotation, time.perf_counter()))
            self.received += 1
            while len(self._q) > limit:
                self._q.popleft()
                skipped += 1
            self.skipped += skipped
            self.max_seen = max(self.max_seen, len(self._q))
        if self._on_skip is not None:
            for _ in range(skipped):
                self._on_skip()
        self._submit("capture", self.drain)

    def drain(self) -> None:
        """Handle the oldest queued capture, and post the job again if more wait (a slow
        job: the runner's lock is free between two captures, and a model change posted
        meanwhile runs before the next)."""
        with self._lock:
            if not self._q:
                return
            frame, annotation, t = self._q.popleft()
        try:
            self._handle(frame, annotation)
        finally:
            with self._lock:
                self.handled += 1
                self.latency_s.append(time.perf_counter() - t)
                more = bool(self._q)
            if more:
                self._submit("capture", self.drain)
