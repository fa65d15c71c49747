"""The command-line reference, `reports/CLI.md`, generated from the parser
itself (`reports.cli.app.build_parser`), so that it cannot drift from the code:

    python -m mirror_neurons.reports.cli.reference     # rewrites reports/CLI.md

A test checks that the committed file is what this module makes.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mirror_neurons.reports.cli.app import build_parser

PATH = Path(__file__).parents[1] / "CLI.md"

INTRO = """# The `mirror` command line

Generated from the parser by `python -m mirror_neurons.reports.cli.reference`;
do not edit by hand. Every command prints readable text, or with `--json` one
JSON object on standard output; logs and progress go to standard error. Exit
status: 0 on success, 2 on bad input (one line naming the file or option and
the rule broken; nothing is written), 1 on anything else. Recordings follow
[the recording format](../data/FORMAT.md); `mirror presets` lists the named
configurations `mirror fit --preset` takes.
"""


def _subcommands(parser: argparse.ArgumentParser):
    """A parser's subcommands -> [(name, help, parser)], or [] without any."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in action._choices_actions}
            return [(name, helps.get(name, ""), p) for name, p in action.choices.items()]
    return []


def reference() -> str:
    """The whole reference as Markdown: a section per command, and one per
    subcommand of a group (`mirror study NAME`)."""
    os.environ["COLUMNS"] = "100"  # argparse wraps help to the terminal: fix it
    parts = [INTRO]

    def section(prog: str, help: str, p: argparse.ArgumentParser, level: str) -> None:
        p.prog = prog
        parts.append(f"{level} `{prog}`\n\n{help}\n\n```\n{p.format_help()}```\n")
        for name, sub_help, sub in _subcommands(p):
            section(f"{prog} {name}", sub_help, sub, level + "#")

    for name, help, p in _subcommands(build_parser()):
        section(f"mirror {name}", help, p, "##")
    return "\n".join(parts)


def main() -> int:
    text = reference()
    if not PATH.exists() or PATH.read_text() != text:
        PATH.write_text(text)
        print(f"wrote {PATH}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
