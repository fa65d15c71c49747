"""`mirror reproduce` in a tiny configuration: a complete, valid report, and resume."""

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mirror_neurons.inference.affordance import affordance_posterior
from mirror_neurons.reports.cli import main
from mirror_neurons.reports.render.report import validate_results


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "out"
    # In this process: the embedded cluster's runs, equal to it, are the slow suite's.
    assert main(["reproduce", "--out", str(out), "--tiny", "--seeds", "1", "--workers", "0"]) == 0
    return out


def test_report_is_complete_and_valid(tiny_run):
    results = json.loads((tiny_run / "results.json").read_text())
    validate_results(results)
    exps = results["experiments"]
    assert exps["I"]["n_train"] == 8 and exps["I"]["n_test"] == 4  # 2/3 of 6 trials x 2 eyes
    assert exps["II"]["n_test"] == 4 * 12 and exps["IV"]["n_test"] == 4 * 12
    assert exps["III"]["n_train"] == 4 * 8
    assert exps["IV"]["features"] == "motor" and exps["I"]["n_pca"] == 5
    report = (tiny_run / "report.md").read_text()
    assert "| Exp IV | motor (15 flexion angles, the map's reading of 15 PCA) |" in report
    assert "| | N=1 | N=2 | N=4 | N=8 | N=12 | N=15 |" in report  # in numeric order
    assert "study's claim (0.97)" in report
    assert "## Model comparison" in report and "## Temporal integration" in report
    assert "| | ECE | calibrated: mean | calibrated: 95th percentile | the measured ECE is |" in (
        report
    )
    assert f"| Exp IV | {exps['IV']['ece']:.3f} | " in report
    # The plain rule on the motor route's own readings, beside its decisions.
    assert "plain_rule_accuracy" not in exps["II"]  # appearance only: no map
    plain = exps["IV"]["plain_rule_accuracy_by_seed"]
    assert len(plain) == len(exps["IV"]["test_accuracy_by_seed"])
    assert exps["IV"]["plain_rule_accuracy"] == pytest.approx(np.mean(plain))
    assert "## Recognition against a plain rule on the same readings" in report
    assert f"| {exps['IV']['plain_rule_accuracy']:.3f} | " in report
    aff = results["affordance"]
    assert set(aff["pi_learned"]) == {"box", "large_sphere", "small_sphere"}
    # One trial per sphere, seen by both eyes, is one grasp (three of each
    # grasp on the box), and the fit reports the exact posterior of those
    # counts (the hierarchical prior's; tested against quadrature elsewhere).
    counts = np.array([[3.0, 3.0], [1.0, 0.0], [0.0, 1.0]])  # box, large, small sphere
    post = affordance_posterior(counts)
    assert aff["pi_learned"]["small_sphere"]["power"] == pytest.approx(post.mean()[2, 0], abs=1e-9)
    lo, hi = aff["pi_interval_94"]["small_sphere"]["power"]
    np.testing.assert_allclose((lo, hi), post.interval()[2, 0], atol=1e-9)
    assert lo == 0.0 and 0.5 < hi < 1.0
    assert aff["affordance_concentration"]["learned"]
    assert {"with_prior", "flat_prior"} <= set(aff)
    # From every viewpoint: 6 views x 1 trial of each sphere (x 2 eyes).
    every = aff["all_viewpoints"]
    assert every["n_train_by_object"]["small_sphere"] == 6
    every_post = affordance_posterior(6 * counts)
    assert every["pi_learned"]["small_sphere"]["power"] == pytest.approx(
        every_post.mean()[2, 0], abs=1e-9
    )
    assert every["pi_max_abs_error"] < aff["pi_max_abs_error"]
    assert "demonstrations of every viewpoint" in report
    assert "(within 0.05 would take n ≥ 18)" in report
    assert "The prior is hierarchical" in report
    assert "The truth lies in 6 of the 6 94 % posterior intervals" in report
    assert results["comparison"]["per_seed"][0]["n_sequences"] == exps["IV"]["n_test"]
    assert set(exps["IV"]["temporal"]) == {"1", "2", "4", "8", "12", "15"}
    assert "## Posterior predictive checks" in report
    assert "In motor space the data are the map's readings of the training frames" in report
    assert "Reading:\n\n- Exp I: " in report and "\n- Exp IV: the " in report
    # Beyond the study: Exp IV's design with the hand's inclination and a
    # shared map, on the same test sequences.
    plus = results["beyond"]["IV+"]
    assert plus["map_layers"] == [64, 32] and plus["n_test"] == exps["IV"]["n_test"]
    assert plus["feature_options"] == ["inclination"]
    assert exps["IV"]["feature_options"] == []
    assert plus["svi_starts"] == 4 and exps["IV"]["svi_starts"] == 1
    run = json.loads((tiny_run / "runs" / "seed0" / "IV+.json").read_text())
    assert len(run["map_train"]["per_joint_rmse_deg"]) == 18
    assert "inclination_rmse_deg" in run["map_error"]
    assert (
        "| Exp IV+ (ours: the hand's inclination in the motor state + one 64-32 map for "
        "all joints + a map noise that depends on the frame + 4 SVI starts pooled) | motor "
        "(15 flexion angles + 3 of the hand's inclination, the map's "
        "reading of 15 PCA) |" in report
    )
    runs = [json.loads(p.read_text()) for p in (tiny_run / "runs" / "seed0").glob("I*.json")]
    if any(q["uncertain"] for r in runs for q in r["test_sequences"]):
        assert (tiny_run / "figures" / "uncertain.png").exists()
    for fig in (
        "table2.png",
        "map_error.png",
        "calibration.png",
        "temporal.png",
        "reconstruction.png",
        "imitation.png",
        "ppc_II.png",
        "ppc_IV.png",
        "pava_II.png",
        "pava_IV.png",
        "pava_IV+.png",
    ):
        assert (tiny_run / "figures" / fig).stat().st_size > 1000
    assert "![calibration, Exp IV](figures/pava_IV.png)" in report


#: Resuming in this process (the embedded cluster's own runs are the
#: fixture's and the slow suite's): the same cache, no cluster to start.
HERE = ["--workers", "0"]


def test_the_sweeps_account_has_every_task_on_its_timeline(tiny_run):
    """sweep.json: each task run once on the timeline, in the order they
    started; in this process they run one after another, each its own
    seconds long, so the timeline never overlaps and the busy share is the
    tasks' seconds over the wall time, at most 1."""
    sweep = json.loads((tiny_run / "sweep.json").read_text())
    rows = sweep["timeline"]
    assert sorted(r["task"] for r in rows) == sweep["tasks_run_by_key"]
    starts = [r["start"] for r in rows]
    assert starts == sorted(starts) and starts[0] >= 0.0
    assert all(
        a["end"] <= b["start"] + 0.02 for a, b in zip(rows[:-1], rows[1:], strict=True)
    )  # rounding
    assert sum(r["end"] - r["start"] for r in rows) == pytest.approx(
        sweep["task_seconds"], abs=0.01 * len(rows)
    )
    assert rows[-1]["end"] <= sweep["wall_seconds"] + 0.01
    assert sweep["busy"] == pytest.approx(sweep["task_seconds"] / sweep["wall_seconds"])
    assert 0.5 < sweep["busy"] <= 1.0
    assert {r["pid"] for r in rows} == {os.getpid()}


def test_resume_keeps_finished_experiments(tiny_run, capsys):
    before = json.loads((tiny_run / "results.json").read_text())
    (tiny_run / "runs" / "seed0" / "III.json").unlink()
    assert main(["reproduce", "--out", str(tiny_run), "--tiny", "--seeds", "1", *HERE]) == 0
    err = capsys.readouterr().err
    assert err.count("done before, kept") == 4  # I, II, IV and IV+
    assert "experiment III: train" in err
    assert "the affordance prior on all objects" not in err  # kept too
    after = json.loads((tiny_run / "results.json").read_text())
    for name in ("I", "II", "IV"):
        assert after["experiments"][name] == before["experiments"][name]
    assert after["beyond"]["IV+"] == before["beyond"]["IV+"]
    # A result made under another configuration is not reused.
    path = tiny_run / "runs" / "seed0" / "II.json"
    path.write_text(path.read_text().replace(json.loads(path.read_text())["fingerprint"], "old"))
    assert main(["reproduce", "--out", str(tiny_run), "--tiny", "--seeds", "1", *HERE]) == 0
    err = capsys.readouterr().err
    assert "experiment II: kept result is stale (another configuration); running it again" in err
    assert err.count("done before, kept") == 4  # I, III, IV and IV+
    assert json.loads(path.read_text())["fingerprint"] != "old"
    # The affordance study, lost, is made again after the first seed's
    # experiments (all kept here), the same as before.
    (tiny_run / "runs" / "seed0" / "affordance.json").unlink()
    assert main(["reproduce", "--out", str(tiny_run), "--tiny", "--seeds", "1", *HERE]) == 0
    err = capsys.readouterr().err
    assert err.index("experiment IV+: done before, kept") < err.index(
        "seed 0: the affordance prior on all objects"
    )
    after = json.loads((tiny_run / "results.json").read_text())
    assert after["affordance"] == before["affordance"]


def test_a_recording_of_another_simulator_version_is_stale(tiny_run):
    from mirror_neurons.reports.studies.experiments import TINY
    from mirror_neurons.reports.sweep.tasks import recording_state

    assert recording_state(tiny_run, 0, TINY.simulation) == "ready"
    truth = tiny_run / "recordings" / "seed0" / "truth" / "truth.json"
    kept = truth.read_text()
    try:
        made = json.loads(kept)
        made["simulator"] = 1  # before the motor files held the inclination
        truth.write_text(json.dumps(made))
        assert recording_state(tiny_run, 0, TINY.simulation) == "other"
    finally:
        truth.write_text(kept)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda r: r["experiments"].pop("II"), "must hold exactly I, II, III and IV"),
        (lambda r: r["experiments"]["I"].pop("modes"), "experiment I lacks 'modes'"),
        (lambda r: r["experiments"]["IV"].update(test_accuracy=1.5), "test_accuracy 1.5 not in"),
        (lambda r: r["experiments"]["III"].update(n_test=3.0), "n_train / n_test must be integ"),
    ],
)
def test_results_schema_is_checked(tiny_run, mutate, message):
    results = json.loads((tiny_run / "results.json").read_text())
    mutate(results)
    with pytest.raises(ValueError, match=message):
        validate_results(results)


def test_a_variant_of_a_row_splits_as_the_row_does(tiny_recording):
    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.reports.studies.experiments import BEYOND, EXPERIMENTS, split, split_rng

    recording = load_recording(tiny_recording)
    row = EXPERIMENTS[3]  # Exp IV
    variant = replace(row, overrides=(("svi_starts", 2), ("heteroscedastic", True)))

    def names(exp, seed):
        return [
            [s.sequence for s in part]
            for part in split(recording, exp, "box", split_rng(exp, seed))
        ]

    assert names(variant, 0) == names(row, 0)
    # The stream is the row's, not the variant's; other rows and seeds have their own.
    first = split_rng(variant, 0).random(3)
    np.testing.assert_array_equal(first, split_rng(row, 0).random(3))
    assert not np.array_equal(first, split_rng(EXPERIMENTS[2], 0).random(3))
    assert not np.array_equal(first, split_rng(row, 1).random(3))
    with pytest.raises(ValueError, match=r"experiment 'V' is none of I, II, III, IV, IV\+"):
        split_rng(replace(BEYOND[0], name="V"), 0)


def test_sure_decisions_are_counted_apart_from_the_uncertain_ones():
    from mirror_neurons.reports.render.sections import sure

    def run(name, *seqs):
        keys = ("uncertain", "truth", "decision")
        return {
            "experiment": name,
            "test_sequences": [dict(zip(keys, q, strict=True)) for q in seqs],
        }

    results = [
        run("IV", (False, "power", "power"), (True, "power", "precision")),
        run("IV", (False, "precision", "power"), (False, "power", "power")),
        run("I", (False, "power", "power")),
    ]
    lines = sure(results)
    assert "| Exp IV | 3 | 0.667 | 1 | 0.000 |" in lines
    assert "| Exp I | 1 | 1.000 | 0 | – |" in lines


def test_ppc_reading_names_the_misses_and_their_side():
    from mirror_neurons.reports.render.sections import ppc_reading

    motor = {"power__box": {"mean": 0.71, "sd": 0.0}, "precision__box": {"mean": 0.6, "sd": 0.04}}
    text = ppc_reading(motor, "motor")
    assert text.startswith(
        "the mean fits in every cell; the spread misses in power/box, precision/box "
        "(replicates narrower than the data). The mixtures and the map's noise are diagonal"
    )
    visual = {"power__box": {"mean": 0.99, "sd": 0.5}, "precision__box": {"mean": 0.02, "sd": 0.97}}
    assert ppc_reading(visual, "visual") == (
        "the mean misses in power/box, precision/box (replicates higher/lower than the data); "
        "the spread misses in precision/box (replicates wider than the data)."
    )


def test_a_recordings_tasks_run_again_once_it_is_made_change_nothing(tmp_path):
    """A cluster runs a task again when the worker holding its result is
    lost: the parts and the assembly of a recording already made leave it
    as it is."""
    from mirror_neurons.reports.studies.experiments import TINY
    from mirror_neurons.reports.sweep.layout import OutLayout
    from mirror_neurons.reports.sweep.tasks import (
        RECORDING_PARTS,
        assemble_task,
        simulate_part_task,
    )

    sim = TINY.simulation
    n = RECORDING_PARTS
    parts = [simulate_part_task(str(tmp_path), 0, sim, k, n) for k in range(n)]
    path = assemble_task(str(tmp_path), 0, sim, *parts)
    assert path == str(OutLayout(tmp_path).recording(0))
    made = {p: p.stat().st_mtime_ns for p in Path(path).rglob("*")}
    again = [simulate_part_task(str(tmp_path), 0, sim, k, n) for k in range(n)]
    assert again == [[]] * n
    assert assemble_task(str(tmp_path), 0, sim, *parts) == path
    assert {p: p.stat().st_mtime_ns for p in Path(path).rglob("*")} == made
    assert not any(OutLayout(tmp_path).part(0, k, n).exists() for k in range(n))
