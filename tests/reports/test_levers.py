"""`mirror study levers` (`reports/studies/levers.py`): tiny, in this process, on
the default world: a lever and its baseline are paired on the same test
sequences, the report reads the grid, a rerun resumes; and its refusals."""

import csv
import json
import shutil

import numpy as np
import pytest

from mirror_neurons.reports.cli import main
from mirror_neurons.reports.studies.lever_table import LEVERS
from mirror_neurons.reports.studies.levers_report import levers_summary

ARGV = ["study", "levers", "--tiny", "--seeds", "1", "--workers", "0", "--worlds", "default"]


@pytest.mark.slow
def test_a_lever_and_its_baseline_see_the_same_sequences(tmp_path, capsys):
    out = tmp_path / "levers"
    assert main([*ARGV, "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert {(e["world"], e["lever"], e["seed"]) for e in results["grid"]} == {
        ("default", "study", 0), ("default", "own-only", 0)}  # fmt: skip
    runs = [json.loads((out / "default" / lever / "runs" / "seed0" / "IV.json").read_text())
            for lever in ("study", "own-only")]  # fmt: skip
    assert [s["sequence"] for s in runs[0]["test_sequences"]] == [
        s["sequence"] for s in runs[1]["test_sequences"]]  # fmt: skip
    # The like-for-like rule only where the likelihoods learn from own grasps.
    assert runs[0]["plain_rule_with_own"] is None
    assert runs[1]["plain_rule_with_own"]["n_test"] == runs[1]["n_test"]
    # one recording, shared by the levers
    assert (out / "default" / "own-only" / "recordings").resolve() == (
        out / "default" / "recordings").resolve()  # fmt: skip
    report = (out / "report.md").read_text()
    assert "`own-only`" in report and "Levers that help on every world" in report
    capsys.readouterr()
    assert main([*ARGV, "--out", str(out)]) == 0
    assert "tasks in" not in capsys.readouterr().err  # resumed: no task run again


def test_the_summary_pairs_each_seed_with_its_baseline():
    grid = [
        {"world": "w", "lever": "study", "seed": s, "test_accuracy": a, "ece": 0.1,
         "plain_rule_accuracy": None, "map_error_last4_deg": None,
         "bias_mean_length_deg": None, "n_test": 10}
        for s, a in ((0, 0.5), (1, 0.9))
    ] + [
        {"world": "w", "lever": "own-only", "seed": s, "test_accuracy": a, "ece": 0.2,
         "plain_rule_accuracy": 0.4, "map_error_last4_deg": 3.0,
         "bias_mean_length_deg": 1.0, "n_test": 10}
        for s, a in ((0, 0.7), (1, 0.8))
    ] + [
        {"world": "w", "lever": lever, "seed": s, "test_accuracy": a, "ece": 0.1,
         "plain_rule_accuracy": 0.5, "n_test": 10}
        for lever, s, a in (("best-pca", 0, 0.9), ("best-pca", 1, 0.45),
                            ("best-pca-own", 0, 0.95), ("best-pca-own", 1, 1.0))
    ]  # fmt: skip
    rows = {r["lever"]: r for r in levers_summary(grid)}
    # Exp IV+'s levers against Exp IV+ itself, not the study's route.
    assert rows["best-pca-own"]["baseline"] == "best-pca"
    assert rows["best-pca-own"]["vs_baseline"] == pytest.approx(0.3)  # (0.05 + 0.55) / 2
    assert "vs_baseline" not in rows["best-pca"]
    # and each against the plain rule on its own readings, seed by seed
    assert rows["own-only"]["vs_rule"] == pytest.approx(0.35)  # (0.3 + 0.4) / 2
    assert rows["best-pca"]["rule_wins"] == 1  # 0.9 and 0.45 against 0.5
    assert rows["best-pca"]["vs_rule_range"] == pytest.approx([-0.05, 0.4])
    assert rows["own-only"]["rule_wins"] == 0
    assert "vs_rule" not in rows["study"]
    assert rows["own-only"]["vs_baseline"] == pytest.approx(0.05)  # (0.2 - 0.1) / 2
    assert rows["own-only"]["vs_baseline_range"] == pytest.approx([-0.1, 0.2])
    assert "vs_baseline" not in rows["study"] and "plain_rule_accuracy" not in rows["study"]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--levers", "study,nope"], "--levers must name some of " + ", ".join(LEVERS)),
        (["--worlds", "mars"], "--worlds must name some of default, shifted, not 'mars'"),
        (["--recordings", "mars=/x"], "--recordings takes WORLD=DIR with WORLD one of"),
        (["--seeds", "0"], "--seeds must be >= 1, not 0"),
    ],
)
def test_mirror_study_levers_refuses_bad_flags(tmp_path, capsys, extra, message):
    assert main(["study", "levers", "--out", str(tmp_path / "o"), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _split_recording(recording, tmp_path):
    """The recording as two, as another lab may ship it: the learner's
    (self-observation, its own grasps, others' demonstrations from v0) and
    a test recording (others' demonstrations from the other viewpoints)."""
    with open(recording / "manifest.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    test = [r for r in rows if r["grasp"] and r["actor"] != "self" and r["viewpoint"] != "v0"]
    parts = {"learner": [r for r in rows if r not in test], "test": test}
    for name, part in parts.items():
        shutil.copytree(recording, tmp_path / name)
        with open(tmp_path / name / "manifest.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(part)
    return tmp_path / "learner", tmp_path / "test"


def test_a_world_given_as_recordings_decides_as_the_same_world_simulated(tmp_path, capsys):
    out = tmp_path / "levers"
    assert main([*ARGV, "--levers", "study", "--object", "all", "--out", str(out)]) == 0
    simulated = json.loads((out / "default" / "study" / "runs" / "seed0" / "IV.json").read_text())
    learner, test = _split_recording(out / "default" / "recordings" / "seed0", tmp_path)
    given = tmp_path / "given"
    argv = [*ARGV[:-2], "--worlds", "none", "--levers", "study", "--object", "all"]
    assert main([*argv, "--out", str(given), "--recorded", f"lab={learner}+{test}"]) == 0
    results = json.loads((given / "results.json").read_text())
    assert results["worlds"] == ["lab"]
    assert results["recorded"] == {"lab": [[str(learner), str(test)]]}
    (entry,) = results["grid"]
    recorded = json.loads((given / "lab" / "study" / "runs" / "seed0" / "IV.json").read_text())
    # The same rows in the same order, the same key's stream: the same decisions.
    assert recorded["test_sequences"] == simulated["test_sequences"]
    assert entry["test_accuracy"] == simulated["test_accuracy"]
    assert {s["object"] for s in recorded["test_sequences"]} == {
        "box", "small_sphere", "large_sphere"}  # fmt: skip
    rows = [s for s in recorded["test_sequences"] if s["object"] == "box"]
    assert entry["box_accuracy"] == np.mean([s["decision"] == s["truth"] for s in rows])
    capsys.readouterr()
    assert main([*argv, "--out", str(given), "--recorded", f"lab={learner}+{test}"]) == 0
    assert "tasks in" not in capsys.readouterr().err  # kept under its recordings' key


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--recorded", "default=/x"],
         "--recorded takes NAME=REC[+REC...] with NAME not one of the simulated worlds "
         "(default, shifted), not 'default=/x'"),
        (["--recorded", "lab="], "--recorded takes NAME=REC[+REC...]"),
        (["--worlds", "none"], "--worlds none leaves no world: give one with --recorded"),
    ],
)  # fmt: skip
def test_recorded_worlds_refused(tmp_path, capsys, extra, message):
    assert main(["study", "levers", "--out", str(tmp_path / "o"), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_recorded_world_that_is_no_recording_is_refused_naming_it(tmp_path, capsys):
    missing = tmp_path / "nowhere"
    argv = ["study", "levers", "--out", str(tmp_path / "o"), "--recorded", f"lab={missing}"]
    assert main(argv) == 2
    assert f"{missing}: not a folder (a recording is a folder with a manifest.csv)" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "o").exists()


def test_the_estimators_levers_are_its_presets():
    """The peer routes measured as levers are the presets a user fits."""
    from mirror_neurons.inference.presets import configure
    from mirror_neurons.reports.studies.experiments import ReproduceConfig, experiment_config

    for name in ("peer-landmarks", "mirror-landmarks"):
        assert experiment_config(LEVERS[name].experiment, ReproduceConfig()) == configure(name)


def test_a_levers_study_on_a_reproduce_runs_recordings_keeps_its_exp_iv(tmp_path, capsys):
    """`--recordings WORLD=DIR` reads a `mirror reproduce` folder's recordings,
    and its Exp IV is the baseline's result, kept: the study lever runs
    nothing and reads what the reproduction decided."""
    run = tmp_path / "run"
    assert main(["reproduce", "--tiny", "--seeds", "1", "--workers", "0", "--out", str(run)]) == 0
    capsys.readouterr()
    out = tmp_path / "levers"
    argv = [*ARGV, "--levers", "study", "--recordings", f"default={run}", "--out", str(out)]
    assert main(argv) == 0
    assert "running it again" not in capsys.readouterr().err
    grid = json.loads((out / "results.json").read_text())["grid"]
    iv = json.loads((run / "runs" / "seed0" / "IV.json").read_text())
    assert [(e["lever"], e["test_accuracy"]) for e in grid] == [("study", iv["test_accuracy"])]
    # Another design's Exp IV is run again in the study's folder, and the
    # reproduction's own result is left as it was.
    kept = (run / "runs" / "seed0" / "IV.json").read_bytes()
    again = tmp_path / "levers-all"
    assert main([*argv[:-1], str(again), "--object", "all"]) == 0
    assert "running it again" in capsys.readouterr().err
    assert (run / "runs" / "seed0" / "IV.json").read_bytes() == kept
    mine = again / "default" / "study" / "runs" / "seed0" / "IV.json"
    assert not mine.is_symlink() and mine.read_bytes() != kept


def test_a_baseline_links_each_kept_result_so_a_rerun_never_writes_into_the_reproduce(tmp_path):
    """`_link_results`: file by file, also where an older run linked the whole runs folder."""
    from mirror_neurons.data.support import atomic
    from mirror_neurons.reports.studies.lever_table import EXP_IV
    from mirror_neurons.reports.studies.levers import _link_results
    from mirror_neurons.reports.sweep.layout import OutLayout

    run, base = OutLayout(tmp_path / "run"), OutLayout(tmp_path / "base")
    for path in (run.run(0, EXP_IV.name), run.draws(0, EXP_IV.name)):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("kept")
    base.runs.parent.mkdir(parents=True)
    base.runs.symlink_to(run.runs)  # the older layout
    _link_results(run, base, (0, 1), EXP_IV)
    assert not base.runs.is_symlink()
    mine = base.run(0, EXP_IV.name)
    assert mine.is_symlink() and mine.read_text() == "kept"
    assert not base.run(1, EXP_IV.name).exists()
    atomic.write_text(mine, "run again")
    assert run.run(0, EXP_IV.name).read_text() == "kept"
    assert mine.read_text() == "run again" and not mine.is_symlink()
