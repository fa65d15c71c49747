"""A study is one module and one entry of the registry: the `mirror study`
subcommands and their reference are made from it."""

import json
import re
from pathlib import Path

import pytest

from mirror_neurons.reports.cli import main
from mirror_neurons.reports.cli.reference import reference
from mirror_neurons.reports.studies import registry
from mirror_neurons.reports.studies.study import Study


def _add_arguments(s):
    s.add_argument("--size", type=int, default=3, help="how many toys to count")
    s.add_argument("--json", action="store_true")


TOY = Study(
    name="toy",
    help="count toys (a study made by a test)",
    add_arguments=_add_arguments,
    run=lambda args: {"toys": list(range(args.size))},
    summary=lambda args, r: f"counted {len(r['toys'])} toys",
)


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(registry.STUDIES, TOY.name, TOY)


def test_a_registered_study_is_a_subcommand_with_its_help(toy, capsys):
    with pytest.raises(SystemExit) as done:
        main(["study", "--help"])
    assert done.value.code == 0
    listed = capsys.readouterr().out
    assert re.search(r"^    toy +count toys \(a study made by a test\)$", listed, re.M), listed


def test_a_registered_study_is_in_the_reference(toy):
    text = reference()
    section = text[text.index("### `mirror study toy`") :]
    assert section.startswith("### `mirror study toy`\n\ncount toys (a study made by a test)\n")
    assert "usage: mirror study toy [-h] [--size SIZE] [--json]" in section
    assert "how many toys to count" in section


def test_a_registered_study_runs_and_prints_its_results(toy, capsys):
    assert main(["study", "toy", "--size", "4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"toys": [0, 1, 2, 3]}
    assert main(["study", "toy"]) == 0
    assert capsys.readouterr().out == "counted 3 toys\n"


def test_the_registry_names_each_study_once_by_its_subcommand():
    assert list(registry.STUDIES) == ["conditions", "levers", "map"]
    assert all(name == s.name for name, s in registry.STUDIES.items())


REFERENCE = Path(__file__).resolve().parents[2] / "reports" / "reference"
#: Each committed study report and the study whose report it is.
STUDY_REPORTS = {
    "conditions": "conditions",
    "levers": "levers",
    "levers-map-error": "levers",
    "levers-routes": "levers",
    "three-worlds": "levers",
    "peers": "levers",
    "map-study/default": "map",
    "map-study/shifted": "map",
    "map-study/foreign": "map",
}


@pytest.mark.parametrize("folder", sorted(STUDY_REPORTS))
def test_a_reference_study_report_is_what_its_results_make(folder):
    """The study's report of its committed results.json is its committed
    report.md, to the byte: the report's code and the reference agree."""
    from mirror_neurons.reports.studies import conditions, levers_report, map_study_report

    report = {"conditions": conditions.report, "levers": levers_report.report,
              "map": map_study_report.report}[STUDY_REPORTS[folder]]  # fmt: skip
    results = json.loads((REFERENCE / folder / "results.json").read_text())
    assert report(results) == (REFERENCE / folder / "report.md").read_text()


def test_every_reference_study_report_is_checked():
    made = {str(p.parent.relative_to(REFERENCE)) for p in REFERENCE.rglob("report.md")}
    assert made - {".", "shifted", "late-closure"} == set(STUDY_REPORTS)
