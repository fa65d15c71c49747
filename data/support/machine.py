"""What this process may use of the machine."""

from __future__ import annotations

import os


def cores() -> int:
    """The cores this process may run on: its CPU affinity, which a Dask
    worker of the embedded cluster narrows to its share (`os.cpu_count()`
    counts the machine's)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
