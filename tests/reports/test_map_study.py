"""The map study (`reports/studies/map_study.py`): its measures held to planted
truth on synthetic readings, and `mirror study map` end to end on the tiny
recording (slow)."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from mirror_neurons.inference.dataset import SequenceFeatures
from mirror_neurons.inference.plain_rule import nearest_class_mean
from mirror_neurons.reports.cli import main
from mirror_neurons.reports.studies import map_study as ms

J = 15


@dataclass(frozen=True)
class Seq:
    sequence: str
    viewpoint: str
    grasp: str
    object: str


def _planted(rng, offsets: dict, n_per=6, frames=10, noise=4.0):
    """Demonstrations of a box by two grasps from three viewpoints; each
    frame's features are (its true angles, its viewpoint's number), and the
    grasps' true angles sit 30 degrees apart on every joint."""
    seqs, feats = [], []
    for k, view in enumerate(offsets):
        for grasp, level in (("power", 60.0), ("precision", 30.0)):
            for t in range(n_per):
                m = level + noise * rng.standard_normal((frames, J))
                v = np.column_stack([m, np.full(frames, k)])
                seqs.append(Seq(f"{view}-{grasp}-t{t}", view, grasp, "box"))
                feats.append(SequenceFeatures(v, np.ones(frames, bool), m))
    return ms._Rows(seqs, feats)


def test_the_map_study_reads_a_planted_bias_and_separation():
    rng = np.random.default_rng(0)
    offsets = {"v0": np.zeros(J), "v1": np.full(J, 4.0), "v2": np.full(J, 30.0)}
    shift = {k: offsets[v] for k, v in enumerate(offsets)}
    demos = _planted(rng, offsets)

    def predict(v):  # the truth, shifted by the frame's viewpoint's offset
        return v[:, :J] + np.stack([shift[int(k)] for k in v[:, J]])

    res = ms._measure(predict, demos, ms._Rows([]), ms.MapStudyConfig(window=8))
    cells = res["bias"]["per_viewpoint_grasp"]
    for view, off in offsets.items():
        for grasp in ("power", "precision"):
            np.testing.assert_allclose(cells[f"{view}/{grasp}"]["mean_error_deg"], off, atol=1e-9)
    np.testing.assert_allclose(
        res["bias_new_mean_length_deg"], np.mean([np.linalg.norm(offsets[v]) for v in ("v1", "v2")])
    )
    assert abs(res["bias"]["between_grasps_true_deg"] - 30.0 * np.sqrt(J)) < 2.0
    # RMSE of a constant offset is its root mean square over the joints
    assert res["rmse_deg"]["per_viewpoint"]["v1"] == pytest.approx(4.0)
    # d' of the true angles: 30 degrees over the pooled sd of 8-frame means
    # (4 / sqrt(8)) on each of 15 joints; the offsets move both grasps alike
    expected = 30.0 / (4.0 / np.sqrt(8)) * np.sqrt(J)
    for view in offsets:
        sep = res["separation"][view]
        assert sep["glove"] == pytest.approx(expected, rel=0.2)
        assert sep["readings"] == pytest.approx(sep["glove"], rel=1e-9)
    # a shift common to both grasps moves them past the training view's
    # boundary where it is large (v2: the precision grips read as power),
    # not where it is small (v1)
    cross = res["cross_view"]
    assert cross["glove"]["accuracy"] == 1.0 and cross["training_view_readings"]["accuracy"] == 1.0
    assert cross["readings"]["accuracy"] == pytest.approx(0.75)
    assert cross["own_glove"] is None and cross["own_readings"] is None
    assert cross["readings"]["n_test"] == 24


def test_the_nearest_class_mean_refuses_to_guess_from_one_class():
    x = np.array([[0.0, 0.0], [1.0, 1.0]])
    assert nearest_class_mean(x, ["a", "a"], x) == ["a", "a"]
    assert nearest_class_mean(np.zeros((0, 2)), [], x) == [None, None]
    got = nearest_class_mean(np.array([[0.0], [0.2], [10.0], [10.2]]), ["b", "b", "a", "a"],
                             np.array([[9.0], [1.0], [np.nan]]))  # fmt: skip
    assert got == ["a", "b", "a"]  # a reading with a NaN goes to the first label


@pytest.mark.slow
def test_mirror_study_map_writes_its_report_and_reads_a_rerun_back(tiny_recording, tmp_path, capsys,
                                                                   monkeypatch):  # fmt: skip
    out = tmp_path / "map"
    argv = [
        "study",
        "map",
        "--tiny",
        "--workers",
        "0",
        "--out",
        str(out),
        str(tiny_recording),
        "--json",
    ]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    results = json.loads((out / "results.json").read_text())
    assert printed == results
    pca = results["recordings"][0]["routes"]["pca"]
    assert set(pca["cross_view"]) == {"readings", "glove", "training_view_readings", "own_glove",
                                      "own_readings"}  # fmt: skip
    assert pca["cross_view"]["glove"]["accuracy"] == 1.0  # the true angles decide the tiny box
    # every classifier is scored on the same sequences: the new viewpoints' box
    scored = [c for c in pca["cross_view"].values() if c and c["accuracy"] is not None]
    assert {c["n_test"] for c in scored} - {
        pca["cross_view"]["training_view_readings"]["n_test"]} == {
        pca["cross_view"]["readings"]["n_test"]}  # fmt: skip
    assert pca["oracle"]["oracle"]["rmse_deg"]["new_views"] > 0
    assert [p["fraction"] for p in results["recordings"][0]["curve"]] == list(ms.tiny().fractions)
    assert "## The map study" in (out / "report.md").read_text()
    assert (out / "figures" / "map_curves.png").stat().st_size > 0
    assert (out / "figures" / "map_bias.png").stat().st_size > 0

    def fail(*args, **kwargs):
        raise AssertionError("a studied recording was studied again")

    monkeypatch.setattr(ms, "study_recording", fail)
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["recordings"] == results["recordings"]
    monkeypatch.undo()
    # the study's features alone: the same numbers for them, no encoder
    assert main([*argv[:-1], "--pca-only", "--out", str(tmp_path / "pca"), "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)["recordings"][0]
    assert set(alone["routes"]) == {"pca"} and alone["encoders"] == []
    assert alone["routes"]["pca"] == pca


def test_mirror_study_map_refuses_a_missing_recording(tmp_path, capsys):
    missing = tmp_path / "nothing"
    assert main(["study", "map", "--out", str(tmp_path / "o"), str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mirror study map: ") and str(missing) in err
    assert not (tmp_path / "o").exists()
