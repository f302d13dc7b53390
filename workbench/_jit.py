"""Compiled kernels: numba's on-disk cache, and a first compile that says what it is doing.

Every numba kernel of the package is declared with :func:`kernel` instead of
``numba.njit``: the same options, plus ``cache=True``, so that the machine
code is written to disk by the first process and loaded (in milliseconds) by
every later one. The first process compiles for about ten seconds; it says so
on stderr, one line per kernel as it finishes::

    workbench: compiling kernels (first run only) ...
    workbench:   [1/5] physics._kernels.rays_kernel  2.1 s
    workbench:   [2/5] match._kernels._baseband  1.0 s

and a process that finds its kernels in the cache prints nothing. Only real
compiles are reported (numba's ``numba:compile`` event fires on a cache miss,
not on a cache load), so the message cannot appear with a warm cache.

Where the cache lives (numba's own search order, first usable wins):

1. ``$NUMBA_CACHE_DIR`` if set;
2. ``__pycache__`` beside the source, if writable (an editable install, or a
   package installed by the user who runs it);
3. the user's cache folder, ``~/.cache/numba/...`` (a read-only
   site-packages, e.g. a system-wide install);
4. if none is writable, the kernels are compiled without a cache, every run,
   and the message says so.

Entries are keyed on the source file's contents, the numba version and the
CPU, so an upgrade or another machine recompiles rather than loading stale
code. The announcement is the one piece of process-wide state here: it is
installed with the first kernel (once per process) and only ever writes to
stderr.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numba
from numba.core import event

__all__ = ["kernel", "kernel_names"]

F = TypeVar("F", bound=Callable[..., Any])


class _Announcer(event.Listener):
    """Prints the first-compile progress of the package's kernels on stderr."""

    def __init__(self) -> None:
        self._names: dict[int, str] = {}  # id(dispatcher) -> short name
        self._uncached: set[str] = set()
        self._done: set[str] = set()
        self._started: dict[int, float] = {}
        self._announced = False
        self._lock = threading.Lock()

    def add(self, dispatcher: Any, name: str, *, cached: bool) -> None:
        with self._lock:
            self._names[id(dispatcher)] = name
            if not cached:
                self._uncached.add(name)

    def names(self) -> list[str]:
        with self._lock:
            return list(self._names.values())

    def _name(self, ev: event.Event) -> str | None:
        data = ev.data if isinstance(ev.data, dict) else {}
        return self._names.get(id(data.get("dispatcher")))

    def on_start(self, ev: event.Event) -> None:
        name = self._name(ev)
        if name is None:
            return
        with self._lock:
            self._started[id(ev.data["dispatcher"])] = time.perf_counter()
            if not self._announced:
                self._announced = True
                why = "no writable cache: every run" if name in self._uncached else "first run only"
                _say(f"compiling kernels ({why}) ...")

    def on_end(self, ev: event.Event) -> None:
        name = self._name(ev)
        if name is None:
            return
        with self._lock:
            t0 = self._started.pop(id(ev.data["dispatcher"]), time.perf_counter())
            first = name not in self._done
            self._done.add(name)
            k, n = len(self._done), len(self._names)
        if first:
            _say(f"  [{k}/{n}] {name}  {time.perf_counter() - t0:.1f} s")


def _say(line: str) -> None:
    try:
        print(f"workbench: {line}", file=sys.stderr, flush=True)
    except (OSError, ValueError):  # a closed stderr must not break a computation
        pass


_ANNOUNCER = _Announcer()
_INSTALLED = threading.Event()


def kernel(**options: Any) -> Callable[[F], F]:
    """``numba.njit(cache=True, **options)``, with the first compile announced on stderr.

    Parameters
    ----------
    **options
        Passed to :func:`numba.njit` (``parallel``, ``fastmath``, ...).

    Returns
    -------
    decorator
        Turns a Python function into a numba dispatcher; compilation stays
        lazy (at the first call), as with ``numba.njit``.

    Examples
    --------
    >>> @kernel(fastmath=True)
    ... def twice(x):
    ...     return 2.0 * x
    >>> twice(1.5)
    3.0
    """

    def wrap(fn: F) -> F:
        if not _INSTALLED.is_set():
            _INSTALLED.set()
            event.register("numba:compile", _ANNOUNCER)
        try:
            disp = numba.njit(cache=True, **options)(fn)
            cached = True
        except RuntimeError:  # numba found no writable cache folder at all
            disp = numba.njit(**options)(fn)
            cached = False
        module = fn.__module__.split(".", 1)[-1]  # "match._kernels"
        _ANNOUNCER.add(disp, f"{module}.{fn.__name__}", cached=cached)
        return disp

    return wrap


def kernel_names() -> list[str]:
    """Names of the kernels declared so far (those of the modules imported)."""
    return _ANNOUNCER.names()
