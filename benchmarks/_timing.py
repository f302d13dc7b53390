"""Timing helper for the benchmarks: medians over repeats, after a warm-up call."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def median_ms(fn: Callable[[], object], *, repeat: int = 21, warmup: int = 2) -> tuple[float, float]:
    """(median, 90th percentile) wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ts)), float(np.percentile(ts, 90))
