"""Timing of one jitted call for the benchmark scripts (after a warm-up call that compiles it)."""

from __future__ import annotations

import statistics
import time


def median_time(fn, repeats, warm=0):
    """Median wall time (s) of ``repeats`` calls ``fn()`` after ``warm`` untimed ones."""
    for _ in range(warm):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def timed_call(fn, args, repeats, stat=statistics.median):
    """``stat`` (median by default; ``min`` on a shared machine) of ``repeats`` timed calls ``fn(*args)``, s."""
    import jax

    jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return stat(ts)
