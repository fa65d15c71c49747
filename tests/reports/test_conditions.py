"""`mirror study conditions`, tiny, in this process, on Exp II alone (the
motor route's fits are the reproduce's, tested there): the grid's entries,
its worlds, its figures and report, and a rerun that resumes."""

import json

import numpy as np
import pytest

from mirror_neurons.data.recording import load_recording, read_frames, read_motor
from mirror_neurons.reports.cli import main

ARGV = ["study", "conditions", "--tiny", "--seeds", "1", "--workers", "0", "--experiments", "II"]
KEYS = {"anticipation", "occlusion", "experiment", "seed", "test_accuracy", "ece",
        "map_error_last4_deg", "n_test"}  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("conditions") / "out"
    assert main([*ARGV, "--out", str(out)]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_the_grid_has_one_entry_per_condition_experiment_and_seed(run):
    out, results = run
    grid = results["grid"]
    cells = {(e["occlusion"], e["anticipation"], e["experiment"], e["seed"]) for e in grid}
    assert len(cells) == len(grid) == 2 * 2  # occlusions x anticipations
    assert {e["anticipation"] for e in grid} == {0.0, 1.0}
    assert {e["occlusion"] for e in grid} == {"rendered", "behind"}
    for e in grid:
        assert set(e) == KEYS
        assert 0.0 <= e["test_accuracy"] <= 1.0 and e["n_test"] > 0
        assert e["experiment"] == "II" and e["map_error_last4_deg"] is None  # no map
    assert (out / "figures" / "accuracy.png").stat().st_size > 0
    assert (out / "figures" / "map_error.png").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "Exp IV reaches the study's 0.97" in report and "Exp II falls to" in report


def test_each_condition_is_its_own_world(run):
    out, _ = run
    recs = {
        name: load_recording(out / name / "recordings" / "seed0")
        for name in ("anticipation0.00-rendered", "anticipation1.00-rendered",
                     "anticipation1.00-behind")
    }  # fmt: skip

    def demo(rec):
        return next(s for s in rec.sequences if s.grasp and s.viewpoint == "v0")

    late, human, behind = (demo(r) for r in recs.values())
    # Anticipation moves the hand; the object drawn behind it changes only the frames.
    assert not np.allclose(read_motor(late), read_motor(human))
    np.testing.assert_array_equal(read_motor(human), read_motor(behind))
    assert not np.array_equal(read_frames(human), read_frames(behind))


def test_a_second_run_resumes_and_runs_nothing(run, capsys):
    out, results = run
    assert main([*ARGV, "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["grid"] == results["grid"]
    assert json.loads((out / "sweep.json").read_text())["tasks_run"] == 0


def test_kept_reports_what_the_folder_holds_and_runs_nothing(run, tmp_path, capsys):
    """--kept on a finished map gives its grid again; on a map with one
    fit missing, the grid without that fit; nothing is fitted either way."""
    import shutil

    out, results = run
    assert main([*ARGV, "--out", str(out), "--kept", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["grid"] == results["grid"]
    part = tmp_path / "part"
    shutil.copytree(out, part)
    (part / "anticipation1.00-behind" / "runs" / "seed0" / "II.json").unlink()
    assert main([*ARGV, "--out", str(part), "--kept", "--json"]) == 0
    grid = json.loads(capsys.readouterr().out)["grid"]
    assert grid == [e for e in results["grid"]
                    if (e["anticipation"], e["occlusion"]) != (1.0, "behind")]  # fmt: skip
    assert not (part / "anticipation1.00-behind" / "runs" / "seed0" / "II.json").exists()


def test_kept_on_a_folder_without_the_map_is_refused(tmp_path, capsys):
    out = tmp_path / "none"
    assert main([*ARGV, "--out", str(out), "--kept"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err == f"mirror study conditions: --kept: {out}: no such folder, so nothing is kept there"
    )
    assert not out.exists()


def test_the_maps_error_is_its_last_four_frames():
    from mirror_neurons.reports.studies.conditions import STUDY_EXPERIMENTS, _entry

    per_frame = {str(t): float(t) for t in range(15)}  # 0, 1, 2, 3 degrees at the end
    result = {"test_accuracy": 0.5, "test": {"ece": 0.1}, "n_test": 96,
              "map_error": {"per_frame_from_end": per_frame}}  # fmt: skip
    entry = _entry(0.5, "rendered", STUDY_EXPERIMENTS[1], 3, result)
    assert set(entry) == KEYS and entry["map_error_last4_deg"] == 1.5
    assert (entry["experiment"], entry["seed"], entry["n_test"]) == ("IV", 3, 96)


def test_no_seeds_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["study", "conditions", "--out", str(out), "--seeds", "0"]) == 2
    assert capsys.readouterr().err.strip() == "mirror study conditions: --seeds must be >= 1, not 0"
    assert not out.exists()


def test_an_unknown_experiment_is_refused_naming_the_known_ones(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["study", "conditions", "--out", str(out), "--experiments", "II,V"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err == "mirror study conditions: --experiments must name some of II, IV, best, not 'II,V'"
    )
    assert not out.exists()


def test_every_experiment_of_the_map_splits_as_its_row(tiny_recording):
    # Every row of the map must be one the experiments know how to split
    # (the `best` row once was not, and failed only in the full map): best
    # trains and tests on Exp IV's sequences, from a random stream of its own.
    from mirror_neurons.reports.studies.conditions import STUDY_EXPERIMENTS
    from mirror_neurons.reports.studies.experiments import TINY, split_rng, training_rows

    rec = load_recording(tiny_recording, check_frames=False)
    rows = {e.name: training_rows(rec, e, TINY, 0) for e in STUDY_EXPERIMENTS}
    assert set(rows) == {"II", "IV", "best"}
    names = {k: ([s.sequence for s in r[1]], [s.sequence for s in r[2]]) for k, r in rows.items()}
    assert names["best"] == names["IV"] == names["II"]
    draws = {e.name: split_rng(e, 0).random() for e in STUDY_EXPERIMENTS}
    assert len(set(draws.values())) == 3


def test_the_effects_are_paired_seed_by_seed():
    """A grid whose accuracies are a known sum: occlusion adds 0.2 + 0.1 s
    (seed s), anticipation 1 adds 0.3 as rendered and 0.1 behind (one cell
    left out); each
    effect is that arithmetic, over the seeds both cells have."""
    from mirror_neurons.reports.studies.conditions import effects, report

    def acc(occ, a, s):
        return 0.5 + (0.2 + 0.1 * s) * (occ == "behind") + a * (0.3 if occ == "rendered" else 0.1)

    grid = [{"experiment": "IV", "occlusion": occ, "anticipation": a, "seed": s,
             "test_accuracy": acc(occ, a, s)}
            for occ in ("rendered", "behind") for a in (0.0, 1.0) for s in (0, 1)]  # fmt: skip
    grid = [e for e in grid if (e["occlusion"], e["anticipation"], e["seed"]) != ("behind", 0.0, 1)]
    got = {(e["change"], e["where"]): e for e in effects(grid)}
    assert set(got) == {
        ("object behind the hand", "anticipation 0"),
        ("object behind the hand", "anticipation 1"),
        ("anticipation 0 -> 1", "object rendered"),
        ("anticipation 0 -> 1", "object behind"),
    }
    at0, at1 = (
        got["object behind the hand", "anticipation 0"],
        got["object behind the hand", "anticipation 1"],
    )
    assert at0["seeds"] == 1 and at0["mean"] == pytest.approx(0.2)  # seed 1 lacks a cell
    # At anticipation 1 occlusion adds 0.2 + 0.1 s - 0.2: 0 on seed 0 (not a raise), 0.1 on seed 1.
    assert at1["seeds"] == 2 and at1["mean"] == pytest.approx(0.05) and at1["up"] == 1
    assert at1["range"] == pytest.approx([0.0, 0.1])
    assert got["anticipation 0 -> 1", "object rendered"]["mean"] == pytest.approx(0.3)
    assert got["anticipation 0 -> 1", "object behind"]["seeds"] == 1
    text = report({"summary": [], "seeds": [0, 1], "experiments": ["IV"], "occlusions": [],
                   "anticipations": [], "effects": effects(grid)})  # fmt: skip
    assert (
        "| Exp IV | anticipation 0 -> 1 | object rendered | +0.300 [+0.300, +0.300] | 2 of 2 |"
        in text
    )


def test_the_report_counts_a_cells_seeds_and_reads_best_against_its_goal():
    """A map partway done (`best` on 2 of 5 seeds): its cells say so, and
    the report names where `best` is at or above 0.99 and where not."""
    from mirror_neurons.reports.studies.conditions import report

    def row(a, exp, acc, seeds):
        return {"occlusion": "rendered", "anticipation": a, "experiment": exp, "seeds": seeds,
                "test_accuracy": acc, "test_accuracy_range": [acc, acc]}  # fmt: skip

    summary = [row(0.0, "IV", 0.5, 5), row(0.0, "best", 0.98, 2), row(1.0, "IV", 0.8, 5),
               row(1.0, "best", 1.0, 2)]  # fmt: skip
    text = report({"summary": summary, "seeds": [0, 1, 2, 3, 4], "experiments": ["IV", "best"],
                   "occlusions": ["rendered"], "anticipations": [0.0, 1.0]})  # fmt: skip
    assert "| rendered | 0 | 0.500 [0.500, 0.500] | 0.980 [0.980, 0.980] (2 seeds) | – |" in text
    assert "- `best` at or above 0.99 (the goal from anticipation 0.5 up): rendered at 1\n" in text
