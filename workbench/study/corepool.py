"""Independent pieces of a calibration on this machine's cores.

Self mode's costly stages are independent pieces: the captures' locates, and the
profiles' design points (each capture's pose refitted at one set of room-wide
values). :class:`CorePool` maps a module-level function over such pieces in worker
processes (``concurrent.futures.ProcessPoolExecutor``), or in this process when it has
one worker: the same function either way, so the results are the same numbers.

Workers come from a fork server (``forkserver``; ``spawn`` where there is none), not a
fork of this process: once a numba kernel has run here on GNU OpenMP threads, a forked
child is terminated ("fork() called from a process already using GNU OpenMP"). Each
worker imports the package once and loads the kernels from numba's cache; the pool
lives for one calibration.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any, TypeVar

from ..errors import ParameterError

__all__ = ["CorePool", "default_workers", "chunks"]

T = TypeVar("T")


def default_workers() -> int:
    """The cores this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def chunks(n: int, size: int) -> list[list[int]]:
    """``range(n)`` in consecutive chunks of at most ``size`` indices."""
    size = max(1, int(size))
    return [list(range(i, min(i + size, n))) for i in range(0, n, size)]


class CorePool:
    """Maps a function over independent pieces, in ``workers`` processes (1: this one).

    Use as a context manager; the worker processes start at the first :meth:`map` that
    has more than one piece, and stop on exit.
    """

    def __init__(self, workers: int | None = None) -> None:
        if workers is None:
            workers = default_workers()
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ParameterError(f"workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self._executor: Executor | None = None

    def __enter__(self) -> CorePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def _pool(self) -> Executor:
        if self._executor is None:
            method = ("forkserver" if "forkserver" in multiprocessing.get_all_start_methods()
                      else "spawn")
            self._executor = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context(method))
        return self._executor

    def imap(self, fn: Callable[..., T], pieces: Sequence[tuple[Any, ...]]) -> Iterator[T]:
        """``fn(*piece)`` for each piece, in order, as each is done."""
        if self.workers == 1 or len(pieces) <= 1:
            for p in pieces:
                yield fn(*p)
            return
        futures = [self._pool().submit(fn, *p) for p in pieces]
        for f in futures:
            yield f.result()

    def map(self, fn: Callable[..., T], pieces: Sequence[tuple[Any, ...]]) -> list[T]:
        """``[fn(*piece) for piece in pieces]``, the pieces shared among the workers."""
        return list(self.imap(fn, pieces))
