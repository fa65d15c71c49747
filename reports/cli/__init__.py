"""The `mirror` command line (reference: `reports/CLI.md`, generated from
the parser by `python -m mirror_neurons.reports.cli.reference`).

One module per command group, each command's options declared beside its
handler and its human-readable formatter: `recordings` (simulate,
inspect), `models` (fit, presets, recognize, evaluate), `reproduce`,
`study` (the studies of `reports.studies.registry`), `tools`
(contact-sheet, bench); `common` holds what they share and `app` the
parser and `main`. Human-readable output by default; `--json` prints one
JSON object on stdout. Progress goes to stderr.
"""

from __future__ import annotations


def main(argv: list[str] | None = None) -> int:
    """Runs `mirror` with `argv` (default: the process's), returns its exit status."""
    from mirror_neurons.reports.cli.app import main as run

    return run(argv)
