"""`mirror study NAME`: the studies beyond Table 2, one subcommand per entry
of `reports.studies.registry.STUDIES`."""

from __future__ import annotations

from mirror_neurons.reports.cli.common import emit


def register(sub) -> None:
    from mirror_neurons.reports.studies.registry import STUDIES

    s = sub.add_parser("study", help="the studies beyond Table 2")
    studies = s.add_subparsers(dest="study", required=True, metavar="STUDY")
    for study in STUDIES.values():
        s = studies.add_parser(study.name, help=study.help)
        study.add_arguments(s)
        s.set_defaults(func=lambda args, study=study: _run(study, args))


def _run(study, args) -> None:
    results = study.run(args)
    emit(args, results, lambda r: study.summary(args, r))
