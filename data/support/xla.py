"""How XLA compiles this package's programs: the one flag it is given.

XLA's CPU compiler hands each program to LLVM at LLVM's `-O3` by default.
At `-O2` the programs of a fit compile much faster and run as fast, and
they computed the same bits as at `-O3` (`reports/benchmarks.md`; a slow
test of `tests/inference/test_determinism.py` holds a fit to the bit under
both). The level is put in `XLA_FLAGS` when the package is imported
(`use_compile_level`), before JAX starts its CPU backend, which reads the
flags once, when it starts: a process whose backend started earlier keeps
the flags it had. A level set in `XLA_FLAGS` already stays as it is.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

#: XLA's flag for the optimisation level of its LLVM backend, and ours.
LEVEL_FLAG = "--xla_backend_optimization_level"
COMPILE_LEVEL = 2
#: `XLA_FLAGS` as this process was started with (None: unset), read when the
#: package is imported, before `use_compile_level` adds the level: what a
#: child process that should start as the user started this one is given.
GIVEN_XLA_FLAGS = os.environ.get("XLA_FLAGS")


def use_compile_level(environ: MutableMapping[str, str] = os.environ) -> None:
    """Adds `LEVEL_FLAG=COMPILE_LEVEL` to `environ["XLA_FLAGS"]` unless it
    sets a level of its own."""
    flags = environ.get("XLA_FLAGS", "")
    if LEVEL_FLAG not in flags:
        environ["XLA_FLAGS"] = f"{flags} {LEVEL_FLAG}={COMPILE_LEVEL}".strip()
