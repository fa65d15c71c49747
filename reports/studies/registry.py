"""The studies `mirror study` runs: one entry per study module."""

from __future__ import annotations

from mirror_neurons.reports.studies import conditions, levers, map_study
from mirror_neurons.reports.studies.study import Study

#: The studies by subcommand name, in the order `mirror study --help` lists them.
STUDIES: dict[str, Study] = {s.name: s for s in (conditions.STUDY, levers.STUDY, map_study.STUDY)}
