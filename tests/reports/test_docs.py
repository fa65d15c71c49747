"""The documentation stays short, true to the reference run, and self-contained.

Fast and without jax: README.md's length and its generated Table 2, the
relative links of the Markdown documents, and no path that leaves the
repository for the shared workspace.
"""

import json
import re
import subprocess
from pathlib import Path

import pytest

from mirror_neurons.reports.render.headline import (
    BEGIN,
    BLOCKS,
    END,
    RENDER,
    markers,
    table2_markdown,
)
from mirror_neurons.reports.render.headline import DOCUMENTS as HEADLINE_DOCUMENTS

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = (
    "README.md",
    "reports/findings.md",
    "reports/benchmarks.md",
    "reports/CLI.md",
    "data/FORMAT.md",
)
LINK = re.compile(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines (at most 200)"


@pytest.mark.parametrize("doc", HEADLINE_DOCUMENTS)
def test_table2_is_the_reference_run(doc):
    """README.md (and the findings) show Table 2 as generated, never typed
    in, and every other block (`BLOCKS`, the findings' ablations) too."""
    text = (ROOT / doc).read_text(encoding="utf-8")
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    for name, path in BLOCKS.items():
        begin, end = markers(name)
        if name != "table2" and begin not in text:
            continue
        block = text[text.index(begin) + len(begin) : text.index(end)].strip("\n")
        results = json.loads((ROOT / path).read_text(encoding="utf-8"))
        assert block == RENDER.get(name, table2_markdown)(results), (
            f"{doc}'s {name} is stale: run python -m mirror_neurons.reports.render.headline"
        )


def _links(doc: str) -> list[str]:
    text = (ROOT / doc).read_text(encoding="utf-8")
    out = []
    for target in LINK.findall(text):
        if re.match(r"https?://", target) or target.startswith("#"):
            continue
        out.append(target.split("#", 1)[0])
    return out


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_relative_links_resolve(doc):
    assert (ROOT / doc).is_file(), f"{doc} is missing"
    broken = []
    for target in _links(doc):
        path = ((ROOT / doc).parent / target).resolve()
        if not path.is_relative_to(ROOT) or not path.exists():
            broken.append(target)
    assert not broken, f"{doc}: links that do not resolve inside the repository: {broken}"


#: The shared workspace beside a checkout, which a clone does not have (spelt
#: in two parts, so that this file does not mention it itself).
OUTSIDE = "../" + "shared"


def test_no_tracked_file_points_outside_the_repository():
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.split(b"\0")
    here = Path(__file__).resolve()
    offenders = []
    for name in filter(None, files):
        path = ROOT / name.decode()
        if path.resolve() == here or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data:  # binary
            continue
        if OUTSIDE.encode() in data:
            offenders.append(name.decode())
    assert not offenders, f"files that mention {OUTSIDE}: {offenders}"


def test_cli_reference_is_current():
    """reports/CLI.md is what the parser itself says (no hand-kept copy)."""
    from mirror_neurons.reports.cli.reference import PATH, reference

    assert PATH.read_text(encoding="utf-8") == reference(), (
        "reports/CLI.md is stale: run python -m mirror_neurons.reports.cli.reference"
    )


def _code_blocks(doc: str, language: str) -> list[str]:
    text = (ROOT / doc).read_text(encoding="utf-8")
    return re.findall(rf"```{language}\n(.*?)```", text, flags=re.DOTALL)


def test_readme_python_quickstart_runs_as_written(tmp_path, monkeypatch, capsys):
    """The README's Python block, exactly as written, in an empty folder: it
    simulates its tiny recording, fits, recognises, evaluates, saves and
    loads; what it prints is the model's own accuracy and ECE."""
    block = _code_blocks("README.md", "python")[0]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - our own README
    accuracy, ece = map(float, capsys.readouterr().out.split())
    assert accuracy == namespace["scores"].accuracy and ece == namespace["scores"].ece
    assert (tmp_path / "m" / "model.json").is_file()
    assert namespace["model"].origin == {"preset": "study", "overrides": {}}
    assert len(namespace["result"].decision) == len(namespace["rec"].sequences)


def test_readme_slurm_snippet_hands_the_clusters_scheduler_to_reproduce(monkeypatch):
    """The README's SLURM block, as written, against a stand-in for
    dask-jobqueue (no SLURM here): it asks for single-core jobs and runs
    `reproduce` on that cluster's scheduler."""
    import sys
    import types

    from mirror_neurons.reports.studies import reproduce as rp
    from mirror_neurons.reports.sweep.engine import EngineSettings

    block = _code_blocks("README.md", "python")[1]
    made, ran = [], []

    class SLURMCluster:
        scheduler_address = "tcp://10.1.2.3:8786"

        def __init__(self, **kwargs):
            made.append(kwargs)

        def scale(self, jobs):
            made.append({"jobs": jobs})

    monkeypatch.setitem(
        sys.modules, "dask_jobqueue", types.SimpleNamespace(SLURMCluster=SLURMCluster)
    )
    monkeypatch.setattr(rp, "reproduce", lambda out, **kw: ran.append((out, kw)))
    exec(compile(block, "README.md", "exec"), {})  # noqa: S102 - our own README
    assert made[0]["cores"] == 1 and made[0]["processes"] == 1 and made[1] == {"jobs": 16}
    assert ran == [("out/reproduce", {"engine": EngineSettings(scheduler="tcp://10.1.2.3:8786")})]


#: The committed reference runs of both worlds (`mirror reproduce`, and with
#: `--world shifted`).
REFERENCE_RUNS = ("reports/reference/results.json", "reports/reference/shifted/results.json")


#: Every route measured on both worlds, five seeds each (`mirror study levers`;
#: reports/findings.md, "The routes on both worlds").
ROUTES_RUN = "reports/reference/levers-routes/results.json"
#: The routes whose recognition the plain rule does not beat on either world
#: (mean over the seeds), and those it beats on one, as measured.
NOT_BEATEN = ("error-rank-1", "best-pca-rank-1", "best", "best-augment")
BEATEN = ("study", "binocular", "smooth", "best-pca", "best-pca-binocular", "best-pca-own",
          "best-pca-smooth", "best-rank-1")  # fmt: skip


@pytest.mark.parametrize(
    "lever",
    [*NOT_BEATEN]
    + [pytest.param(n, marks=pytest.mark.xfail(strict=True, raises=AssertionError,
                                               reason="beaten by the plain rule"))
       for n in BEATEN],
)  # fmt: skip
def test_each_route_against_the_plain_rule_on_both_worlds(lever):
    """The plain-rule requirement, route by route: on both worlds the joint model's
    decisions on the new viewpoints are at least as accurate, over five
    seeds, as a nearest class mean (pooled spread) on its own map readings.
    A route listed as beaten is a strict expected failure: it turns red the
    day a new reference run shows it is not."""
    r = json.loads((ROOT / ROUTES_RUN).read_text(encoding="utf-8"))
    rows = {(x["world"], x["lever"]): x for x in r["summary"]}
    for world in ("default", "shifted"):
        x = rows[(world, lever)]  # (a KeyError, not the expected failure, for a renamed route)
        if x["seeds"] != 5:
            raise ValueError(f"{lever} on the {world} world has {x['seeds']} seeds, not 5")
        assert x["test_accuracy"] >= x["plain_rule_accuracy"], (
            f"{lever} on the {world} world decides {x['test_accuracy']:.3f}, the plain rule "
            f"{x['plain_rule_accuracy']:.3f}"
        )


# Not met, measured (reports/findings.md, "Recognition against a plain rule"):
# Exp IV 0.827 against 0.831 and Exp IV+ 0.906 against 0.938 in the default
# world, Exp IV 0.327 against 0.375 in the shifted one; none of the measured
# levers (demo_noise, cut_feedback, one mode) wins on both worlds. Strict: the
# test fails as soon as a reference run meets the claim, so that the marker
# goes with it.
@pytest.mark.xfail(
    strict=True, raises=AssertionError, reason="not met by the reference runs (findings)"
)
@pytest.mark.parametrize("path", REFERENCE_RUNS)
def test_recognition_is_not_beaten_by_the_plain_rule_in_the_reference_runs(path):
    """On both worlds, over the five seeds, the joint model decides the new
    viewpoints at least as accurately as a nearest class mean (pooled spread)
    on the same map readings (`inference.plain_rule.plain_rule`): Exp IV and
    IV+, where recognition reads the map."""
    r = json.loads((ROOT / path).read_text(encoding="utf-8"))
    runs = {"IV": r["experiments"]["IV"], "IV+": r["beyond"]["IV+"]}
    for name, x in runs.items():
        if not len(x["test_accuracy_by_seed"]) == len(x["plain_rule_accuracy_by_seed"]) == 5:
            raise ValueError(f"{path}: Exp {name} is not of five seeds with their plain rule")
        assert x["test_accuracy"] >= x["plain_rule_accuracy"], (
            f"{path}: Exp {name} decides {x['test_accuracy']:.3f}, the plain rule "
            f"{x['plain_rule_accuracy']:.3f}"
        )
