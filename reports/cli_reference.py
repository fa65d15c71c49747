"""The command-line reference, `reports/CLI.md`, generated from the parser
itself (`reports.cli.build_parser`), so that it cannot drift from the code:

    python -m mirror_neurons.reports.cli_reference     # rewrites reports/CLI.md

A test checks that the committed file is what this module makes.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mirror_neurons.reports.cli import build_parser

PATH = Path(__file__).with_name("CLI.md")

INTRO = """# The `mirror` command line

Generated from the parser by `python -m mirror_neurons.reports.cli_reference`;
do not edit by hand. Every command prints readable text, or with `--json` one
JSON object on standard output; logs and progress go to standard error. Exit
status: 0 on success, 2 on bad input (one line naming the file or option and
the rule broken; nothing is written), 1 on anything else. Recordings follow
[the recording format](../data/FORMAT.md); `mirror presets` lists the named
configurations `mirror fit --preset` takes.
"""


def reference() -> str:
    """The whole reference as Markdown."""
    os.environ["COLUMNS"] = "100"  # argparse wraps help to the terminal: fix it
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    parts = [INTRO]
    for name, p in sub.choices.items():
        p.prog = f"mirror {name}"
        parts.append(f"## `mirror {name}`\n\n{helps.get(name, '')}\n\n```\n{p.format_help()}```\n")
    return "\n".join(parts)


def main() -> int:
    text = reference()
    if not PATH.exists() or PATH.read_text() != text:
        PATH.write_text(text)
        print(f"wrote {PATH}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
