"""The one place that writes the log: lines on standard error (standard
output is kept for results and `--json`)."""

from __future__ import annotations

import sys


def log(msg: str) -> None:
    """One line of the log, on stderr, flushed at once."""
    print(msg, file=sys.stderr, flush=True)
