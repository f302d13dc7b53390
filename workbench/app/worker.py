"""A latest-wins job runner: GUI callbacks post, one thread runs, nothing queues up.

viser runs ``def`` callbacks on its thread pool, so a drag fires many callbacks
at once and out of order. They all :meth:`LatestWins.submit` a job under a key
("drag", "capture", "model", ...) and return at once; a pending job with the
same key is replaced, so a burst of drag events costs one update, the newest.
One thread runs the jobs, in the order their keys were first posted, each under
the runner's lock: model state changes are serialised and the server's event
loop is never blocked. An exception in a job goes to ``on_error`` (the viewer
shows it in the GUI) and does not stop the runner; a job that succeeds calls
``on_success`` with its key (the viewer clears that key's error).
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable

__all__ = ["LatestWins"]


class LatestWins:
    """Run posted jobs on one thread; a newer job replaces a pending one of the same key."""

    def __init__(self, *, on_error: Callable[[str, BaseException], None] | None = None,
                 on_success: Callable[[str], None] | None = None,
                 name: str = "workbench-view-worker") -> None:
        self._on_error = on_error
        self._on_success = on_success
        self._cond = threading.Condition()
        self._pending: dict[str, Callable[[], None]] = {}  # insertion-ordered
        self._busy = False
        self._stopped = False
        self.lock = threading.RLock()  #: held while a job runs; take it to read model state
        self.replaced = 0  #: jobs dropped because a newer one of the same key came
        self.done = 0  #: jobs run
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, key: str, job: Callable[[], None]) -> None:
        """Post ``job`` under ``key``; it replaces a pending job of the same key."""
        with self._cond:
            if self._stopped:
                return
            if key in self._pending:
                self.replaced += 1
                del self._pending[key]  # re-inserted at the end: FIFO by latest post
            self._pending[key] = job
            self._cond.notify()

    def pending_keys(self) -> tuple[str, ...]:
        with self._cond:
            return tuple(self._pending)

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Wait until nothing is pending or running; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._pending and not self._busy, timeout)

    def stop(self, timeout: float | None = 5.0) -> None:
        """Drop pending jobs, let the running one finish, end the thread."""
        with self._cond:
            self._stopped = True
            self._pending.clear()
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending or self._stopped)
                if self._stopped:
                    self._cond.notify_all()
                    return
                key = next(iter(self._pending))
                job = self._pending.pop(key)
                self._busy = True
            try:
                with self.lock:
                    job()
                if self._on_success is not None:
                    self._on_success(key)
            except Exception as exc:  # shown in the GUI, never kills the runner
                if self._on_error is not None:
                    try:
                        self._on_error(key, exc)
                    except Exception:
                        traceback.print_exc()
                else:
                    traceback.print_exc()
            finally:
                with self._cond:
                    self._busy = False
                    self.done += 1
                    self._cond.notify_all()
