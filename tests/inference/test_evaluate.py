"""Scores (`inference.evaluate`) against hand-computed values; the ECE of a calibrated model."""

import numpy as np
import pytest

from mirror_neurons.inference.metrics import calibrated_ece, calibration_error, scores


def test_scores_against_hand_computed_values():
    probs = np.array([[0.9, 0.1], [0.4, 0.6], [0.2, 0.8], [0.7, 0.3]])
    truth = np.array([0, 0, 1, 1])
    s = scores(probs, truth, 2)
    assert s["accuracy"] == 0.5
    assert s["confusion"] == [[1, 1], [1, 1]]
    assert s["brier"] == pytest.approx(np.mean([0.02, 0.72, 0.08, 0.98]))
    assert s["log_loss"] == pytest.approx(-np.mean(np.log([0.9, 0.4, 0.8, 0.3])))
    # bins of confidence: 0.9 (right), 0.6 (wrong), 0.8 (right), 0.7 (wrong)
    assert s["ece"] == pytest.approx(0.25 * (0.1 + 0.6 + 0.2 + 0.7))
    # The same from the decisions' probabilities, and per replicate.
    conf, right = np.array([0.9, 0.6, 0.8, 0.7]), np.array([True, False, True, False])
    assert calibration_error(conf, right) == s["ece"]
    np.testing.assert_array_equal(
        calibration_error(conf, np.stack([right, ~right])),
        [s["ece"], 0.25 * (0.9 + 0.4 + 0.8 + 0.3)],
    )


def test_a_calibrated_models_ece_is_its_sampling_noise():
    from scipy.stats import binom

    rng = np.random.default_rng(3)
    assert np.all(calibrated_ece(np.ones(30), rng, 50) == 0.0)  # always right, as it says
    # Twenty decisions at 0.5 share one bin: ECE = |K / 20 - 0.5|, K ~ Binomial(20, 0.5).
    k = np.arange(21)
    exact = np.sum(binom.pmf(k, 20, 0.5) * np.abs(k / 20 - 0.5))
    replicates = calibrated_ece(np.full(20, 0.5), rng, 20_000)
    assert replicates.mean() == pytest.approx(exact, abs=4 * replicates.std() / np.sqrt(20_000))
    assert exact > 0.08  # far from 0 on so few decisions


def test_the_plain_rule_is_scikit_learns_nearest_centroid_in_pooled_units(
    fitted_motor, tiny_recording
):
    # The baseline the joint model must beat on its own map readings: per
    # object, the nearest class mean in units of the pooled within-class
    # spread, checked against scikit-learn's NearestCentroid on the readings
    # scaled by that spread.
    from sklearn.neighbors import NearestCentroid

    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.inference.plain_rule import plain_rule, sequence_readings

    rec = load_recording(tiny_recording)
    demos = rec.select(role="demonstration")
    train = [s for s in demos if s.viewpoint in ("v0", "v1")]
    test = [s for s in demos if s.viewpoint in ("v2", "v3", "v4")]
    got = plain_rule(fitted_motor, train, test)
    x_train = sequence_readings(fitted_motor, train)
    x_test = sequence_readings(fitted_motor, test)
    assert np.isfinite(x_train).all() and x_train.shape == (len(train), 15)
    expected = []
    for s, x in zip(test, x_test, strict=True):
        rows = [i for i, t in enumerate(train) if t.object == s.object]
        labels = np.array([train[i].grasp for i in rows])
        if len(set(labels)) < 2:
            expected.append(sorted(set(labels))[0])
            continue
        nc = NearestCentroid().fit(x_train[rows], labels)
        centre = nc.centroids_[np.searchsorted(nc.classes_, labels)]
        sd = np.sqrt(((x_train[rows] - centre) ** 2).sum(0) / (len(rows) - len(nc.classes_)))
        expected.append(str(NearestCentroid().fit(x_train[rows] / sd, labels).predict([x / sd])[0]))
    assert got["decisions"] == expected
    assert got["accuracy"] == np.mean([d == s.grasp for d, s in zip(expected, test, strict=True)])
    assert got["n_test"] == len(test)


def test_the_maps_bias_is_its_mean_signed_error_by_viewpoint_and_grasp(
    fitted_motor, tiny_recording
):
    # Against a direct computation: the posterior-mean map (the first 50
    # draws) on each box sequence's frames with a hand, minus the glove.
    from mirror_neurons.data.recording import load_recording, read_motor
    from mirror_neurons.inference.fitted import predict_motor
    from mirror_neurons.inference.map_diagnostics import BIAS_LAST, map_error_by_view
    from mirror_neurons.inference.sequences import project_sequences

    rec = load_recording(tiny_recording)
    seqs = [
        s for s in rec.select(role="demonstration", object="box") if s.viewpoint in ("v2", "v3")
    ]
    bias = map_error_by_view(fitted_motor, seqs)["bias"]
    rows = {}
    for s, (v, found) in zip(seqs, project_sequences(fitted_motor, seqs), strict=True):
        err = predict_motor(fitted_motor, v[found], 50).mean(0) - read_motor(s)[found]
        back = len(v) - 1 - np.flatnonzero(found)
        rows.setdefault(f"{s.viewpoint}/{s.grasp}", []).append((err, read_motor(s)[found], back))
    assert (
        set(bias["per_viewpoint_grasp"])
        == set(rows)
        == {f"{v}/{g}" for v in ("v2", "v3") for g in ("power", "precision")}
    )
    for cell, parts in rows.items():
        err = np.concatenate([e for e, _, _ in parts])
        back = np.concatenate([b for _, _, b in parts])
        got = bias["per_viewpoint_grasp"][cell]
        np.testing.assert_allclose(got["mean_error_deg"], err[back < BIAS_LAST].mean(0), rtol=1e-6)
        assert got["length_deg"] == pytest.approx(np.linalg.norm(err[back < BIAS_LAST].mean(0)))
        assert got["length_by_frame_from_end_deg"][0] == pytest.approx(
            np.linalg.norm(err[back == 0].mean(0))
        )
    truth = {}
    for g in ("power", "precision"):
        frames = [t[b < BIAS_LAST] for c, p in rows.items() if c.endswith(g) for _, t, b in p]
        truth[g] = np.concatenate(frames).mean(0)
    assert bias["between_grasps_true_deg"] == pytest.approx(
        np.linalg.norm(truth["power"] - truth["precision"])
    )


def test_scores_without_the_maps_error_are_the_same_scores(fitted_motor, tiny_recording):
    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.inference.evaluate import evaluate_sequences
    from mirror_neurons.inference.map_diagnostics import map_error_by_view
    from mirror_neurons.inference.sequences import project_sequences
    from mirror_neurons.reports.studies.experiments import object_bias

    rec = load_recording(tiny_recording)
    seqs = rec.select(role="demonstration", viewpoints={"v2", "v3"})
    proj = project_sequences(fitted_motor, seqs)
    full = evaluate_sequences(fitted_motor, seqs, proj=proj)
    short = evaluate_sequences(fitted_motor, seqs, proj=proj, map_error=False)
    assert short.map_error is None and "map_error" not in short
    assert full.map_error == map_error_by_view(fitted_motor, seqs, proj)
    assert dict(short) == {k: v for k, v in full.items() if k != "map_error"}
    # The bias on one object's sequences, from their map error when every
    # sequence is of the object, or computed afresh when not.
    box = [i for i, s in enumerate(seqs) if s.object == "box"]
    assert 0 < len(box) < len(seqs)
    only_box = [seqs[i] for i in box], [proj[i] for i in box]
    whole = map_error_by_view(fitted_motor, *only_box)
    assert object_bias(fitted_motor, *only_box, whole=whole) == whole["bias"]
    assert object_bias(fitted_motor, *only_box) == whole["bias"]
    assert object_bias(fitted_motor, seqs, proj, whole=full.map_error) == whole["bias"]
