"""What a study is to the command line: `mirror study NAME` runs one.

A study is one module of `reports.studies` that declares one `Study`, and
one entry in `reports.studies.registry.STUDIES`; the `mirror study`
subcommands and their reference (`reports/CLI.md`) are generated from the
registry. A study on the sweep's engine takes `cli.common.add_sweep_arguments`
(its folder, seeds, the tiny configuration, the engine) and runs its fits
as tasks of `reports.sweep.engine.Engine`, under the result keys of
`reports.sweep.tasks`, so that a run is resumed where it stopped.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Study:
    """One study of the command line.

    **Arguments:**

    - `name`: the subcommand, `mirror study NAME`.
    - `help`: its one-line description in `mirror study --help`.
    - `add_arguments`: declares its options on its parser.
    - `run`: the parsed options -> its results (a JSON object); it raises
      `cli.common.UsageError` on bad input, before any work.
    - `summary`: the options and the results -> the line printed without `--json`.
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], dict]
    summary: Callable[[argparse.Namespace, dict], str]
