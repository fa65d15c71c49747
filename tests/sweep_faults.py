"""Faults planted in a sweep's tasks, importable by the Dask workers the
tests start (their processes are spawned with this process's path)."""

import os
import signal
from pathlib import Path


def crash_once(marker: str, fn, *args):
    """Runs `fn(*args)`, but the first attempt kills its own process (a
    worker lost mid-task) after noting its pid in `marker`; every attempt
    appends its pid there, one a line."""
    path = Path(marker)
    first = not path.exists()
    with path.open("a") as fh:
        fh.write(f"{os.getpid()}\n")
    if first:
        os.kill(os.getpid(), signal.SIGKILL)
    return fn(*args)
