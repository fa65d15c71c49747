"""What this process may use of the machine."""

from __future__ import annotations

import ctypes
import os
import platform
import sys
from contextlib import contextmanager


def cores() -> int:
    """The cores this process may run on: its CPU affinity, which a Dask
    worker of the embedded cluster narrows to its share (`os.cpu_count()`
    counts the machine's)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


#: glibc's `mallopt` parameter for the memory kept free at the top of the heap.
_M_TOP_PAD = -2
#: glibc's default for it (`man mallopt`).
_DEFAULT_TOP_PAD = 128 * 1024
_padded: list[int] = []  # the pad of the `roomy_heap` this process is in, if any


def _libc():
    """glibc, or None where the C library is another (its `mallopt` is glibc's)."""
    if sys.platform != "linux" or platform.libc_ver()[0] != "glibc":
        return None
    return ctypes.CDLL(None)


@contextmanager
def roomy_heap(pad: int = 64 << 20):
    """Within it, glibc's allocator keeps `pad` bytes of freed memory at the
    top of the heap instead of handing them back to the kernel.

    Work that allocates and frees arrays of megabytes over and over (the
    renderer's rays, a frame's noise) otherwise maps fresh pages each time,
    and the kernel zeroes every one of them: system time, not the work's.
    On leaving, the pad is glibc's default again (glibc then no longer
    adapts its thresholds to the sizes it has seen). A no-op on other C
    libraries, and within another `roomy_heap` (whose pad stands)."""
    libc = _libc()
    if libc is None or _padded:  # (within another: the outermost sets and restores)
        yield
        return
    libc.mallopt(_M_TOP_PAD, ctypes.c_int(pad))
    _padded.append(pad)
    try:
        yield
    finally:
        _padded.pop()
        libc.mallopt(_M_TOP_PAD, ctypes.c_int(_DEFAULT_TOP_PAD))
