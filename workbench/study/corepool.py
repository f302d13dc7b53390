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
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from ..errors import ParameterError

__all__ = ["CorePool", "default_workers", "chunks", "one_blas_thread"]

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
        #: CPU seconds the worker processes used (known on Linux once the pool is closed).
        self.worker_cpu_s = 0.0
        #: Why the workers were given up (None while they work).
        self.broken: str | None = None

    def __enter__(self) -> CorePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._executor is not None:
            self.worker_cpu_s += _cpu_of(getattr(self._executor, "_processes", None) or {})
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def _pool(self) -> Executor:
        if self._executor is None:
            method = ("forkserver" if "forkserver" in multiprocessing.get_all_start_methods()
                      else "spawn")
            self._executor = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context(method),
                initializer=_one_blas_thread)
        return self._executor

    def imap(self, fn: Callable[..., T], pieces: Sequence[tuple[Any, ...]]) -> Iterator[T]:
        """``fn(*piece)`` for each piece, in order, as each is done. When the workers
        cannot run (a worker died, e.g. a script without a main guard re-run by the
        spawned workers), the rest is done in this process and :attr:`broken` says why."""
        if self.workers == 1 or len(pieces) <= 1:
            for p in pieces:
                yield fn(*p)
            return
        try:
            futures = [self._pool().submit(fn, *p) for p in pieces]
        except BrokenProcessPool as exc:
            self._give_up(exc)
            yield from self.imap(fn, pieces)
            return
        for k, f in enumerate(futures):
            try:
                r = f.result()
            except BrokenProcessPool as exc:
                self._give_up(exc)
                yield from self.imap(fn, pieces[k:])
                return
            yield r

    def _give_up(self, exc: BaseException) -> None:
        self.broken = (f"the worker processes stopped ({exc}); the rest ran in one process "
                       "(a script that calls this with workers > 1 must guard its main code "
                       "with `if __name__ == \"__main__\":`)")
        self.close()
        self.workers = 1

    def map(self, fn: Callable[..., T], pieces: Sequence[tuple[Any, ...]]) -> list[T]:
        """``[fn(*piece) for piece in pieces]``, the pieces shared among the workers."""
        return list(self.imap(fn, pieces))


def one_blas_thread() -> Any:
    """A context in which BLAS (numpy's OpenBLAS) runs on one thread.

    The least-squares solver's LSMR iterations are many dot products of vectors of a
    few ten thousand samples; OpenBLAS shares each among its threads, which costs more
    than the product (self mode's profile of a 12-capture walk: 543 of 1276 s in
    ``numpy.linalg.norm``; on a loaded 2-core machine a dot and a norm of 30 000
    samples took 2.4 ms with its threads, 0.16 ms with one). The cores are used by
    the worker processes instead (:class:`CorePool`)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def _one_blas_thread() -> None:
    """A worker's initializer: one BLAS thread for the worker's life."""
    one_blas_thread()


def _cpu_of(processes: dict[int, Any]) -> float:
    """User + system CPU seconds of the running processes ``{pid: ...}`` (Linux /proc; 0
    elsewhere). The workers are the fork server's children, not this process's, so
    ``os.times`` does not see them."""
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    for pid in processes:
        try:
            with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            continue
    return total
