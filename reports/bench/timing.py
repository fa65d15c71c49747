"""How the benchmarks time their work: the best of a few runs, the
per-call cost of a quick function, and the CPU seconds of this process and
its children."""

from __future__ import annotations

import resource
import time
import timeit


def best_of(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def per_call(fn, repeats: int = 5) -> float:
    """Seconds per call of a quick `fn`, as `timeit` measures: each of
    `repeats` rounds times enough calls to last at least 0.2 s, and the best
    round counts. Three single calls of a millisecond (`best_of`) are at the
    mercy of one scheduler tick; both sides of a ratio are timed so."""
    timer = timeit.Timer(fn)
    number, _ = timer.autorange()
    return min(timer.repeat(repeats, number)) / number


def cpu_seconds() -> float:
    """CPU seconds (user and system) of this process and of its children
    that have ended: a closed cluster's worker processes, the simulation's."""
    here = resource.getrusage(resource.RUSAGE_SELF)
    ended = resource.getrusage(resource.RUSAGE_CHILDREN)
    return here.ru_utime + here.ru_stime + ended.ru_utime + ended.ru_stime
