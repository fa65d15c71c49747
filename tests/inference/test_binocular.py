"""Both eyes of a binocular trial read together (`RecognitionSettings.binocular`):
a trial's sequences decided as one sequence of all their frames, its evidence
weighed by the trials' own correlation, the plain rule reading trials too; and
a setting added late that leaves every kept result's key as it was."""

import dataclasses
import hashlib
import json

import jax.numpy as jnp
import numpy as np
import pytest

from mirror_neurons.inference.dependence import Dependence, residual_dependence
from mirror_neurons.inference.evaluate import evaluate_sequences
from mirror_neurons.inference.plain_rule import plain_rule
from mirror_neurons.inference.recognize import grasp_log_posterior
from mirror_neurons.inference.sequences import groups_of, recognize_inputs, sequence_inputs
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.model.joint import ModelConfig
from mirror_neurons.reports.studies.experiments import fingerprint


def _visual_model():
    cfg = ModelConfig(
        n_grasps=2, n_objects=2, cells=((0, 0), (1, 0), (1, 1)), n_dims=1, n_inputs=1,
        features="visual", n_components=1,
    )  # fmt: skip
    draws = {
        "pi": jnp.asarray([[[0.3, 0.7], [1e-9, 1.0 - 1e-9]]] * 2),
        "rho": jnp.asarray([[0.4, 0.6]] * 2),
        "weights": jnp.ones((2, 3, 1)),
        "loc": jnp.asarray([[[[-1.0]], [[1.0]], [[1.5]]], [[[-0.5]], [[0.8]], [[1.0]]]]),
        "scale": jnp.ones((2, 3, 1, 1)) * jnp.asarray([1.0, 0.7])[:, None, None, None],
    }
    return cfg, draws


@pytest.mark.parametrize("obj", [0, 1, -1])
@pytest.mark.parametrize("prior_per_frame", [False, True])
def test_a_group_is_decided_as_one_sequence_of_all_its_frames(obj, prior_per_frame):
    cfg, draws = _visual_model()
    rng = np.random.default_rng(0)
    v = rng.normal(0.3, 1.0, (3, 4, 1)).astype(np.float32)
    mask = np.array([[1, 1, 1, 0], [1, 0, 1, 1], [1, 1, 0, 0]], bool)
    objs = np.full(3, obj)
    weight = np.asarray([0.5, 0.5, 0.8], np.float32)
    grouped = np.asarray(grasp_log_posterior(
        cfg, draws, v, mask, objs, prior_per_frame, weight=weight, group=np.array([0, 0, 2]),
    ))  # fmt: skip
    # The first two as one sequence of their 3 + 3 frames, the third alone.
    one = np.concatenate([v[0], v[1]])[None]
    one_mask = np.concatenate([mask[0], mask[1]])[None]
    ref = np.asarray(grasp_log_posterior(
        cfg, draws, one, one_mask, objs[:1], prior_per_frame, weight=weight[:1],
    ))  # fmt: skip
    alone = np.asarray(grasp_log_posterior(
        cfg, draws, v[2:], mask[2:], objs[2:], prior_per_frame, weight=weight[2:],
    ))  # fmt: skip
    np.testing.assert_allclose(grouped[:, 0], ref[:, 0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(grouped[:, 1], ref[:, 0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(grouped[:, 2], alone[:, 0], rtol=1e-6, atol=1e-6)


def test_two_eyes_that_see_the_same_carry_one_eyes_worth():
    # Frames independent within an eye, the right eye a copy of the left: a
    # trial's 2T frames hold T frames' evidence, which the trials' correlation
    # (1 / (2T - 1) of the ordered pairs are copies) gives back.
    rng = np.random.default_rng(4)
    n_trials, t, d = 800, 8, 3
    left = rng.standard_normal((n_trials, t, d))
    r = np.concatenate([left, left], axis=1).reshape(-1, d)
    eye = np.repeat(np.arange(2 * n_trials), t)
    trial = np.repeat(np.arange(n_trials), 2 * t)
    alone, together = residual_dependence(r, eye), residual_dependence(r, trial)
    assert alone.frame_correlation < 0.01
    assert together.frame_correlation == pytest.approx(1 / (2 * t - 1), abs=0.01)
    dep = Dependence(alone.frame_correlation, 1.0, 1, together.frame_correlation)
    assert float(dep.weight(2 * t, trial=True)) * 2 * t == pytest.approx(t, rel=0.1)
    # Not estimated (a model saved before): the eyes count as one eye's frames.
    assert Dependence(0.25, 1.0, 1).weight(16, trial=True) == Dependence(0.25, 1.0, 1).weight(16)


def _binocular(fitted):
    fit = fitted.config.replace(binocular=True)
    return dataclasses.replace(fitted, config=fit)


def test_binocular_recognition_gives_each_eye_its_trials_posterior(fitted_motor, tiny_recording):
    from mirror_neurons.data.recording import load_recording

    seqs = [s for s in load_recording(tiny_recording).sequences if s.grasp and s.actor == "other"]
    both = _binocular(fitted_motor)
    group = groups_of(both, seqs)
    assert groups_of(fitted_motor, seqs) is None
    pairs = [np.flatnonzero(group == g) for g in np.unique(group)]
    assert {len(p) for p in pairs} == {2}  # the tiny world's trials have two eyes
    for p in pairs:
        assert len({seqs[i].sequence.rsplit("-", 1)[0] for i in p}) == 1
    rec = recognize_inputs(both, *sequence_inputs(both, seqs), group=group)
    for p in pairs:
        np.testing.assert_array_equal(rec.log_draws[:, p[0]], rec.log_draws[:, p[1]])
    # The trial weighed as one sequence of both eyes' frames, by the trials' correlation.
    dep = Dependence(**both.diagnostics["evidence"])
    assert dep.trial_correlation is not None and 0.0 <= dep.trial_correlation <= 1.0
    v, mask, objs = sequence_inputs(both, seqs)
    i, j = pairs[0]
    trial = (np.concatenate([v[i], v[j]])[None], np.concatenate([mask[i], mask[j]])[None])
    one = recognize_inputs(both, *trial, objs[i : i + 1], group=np.zeros(1, np.int32))
    np.testing.assert_allclose(one.log_draws[:, 0], rec.log_draws[:, i], atol=1e-6)
    scored = evaluate_sequences(both, seqs)
    by_name = {s["sequence"]: s for s in scored.sequences}
    for p in pairs:
        a, b = (by_name[seqs[k].sequence] for k in p)
        assert a["decision"] == b["decision"] and a["p_truth"] == b["p_truth"]
    rule = plain_rule(both, seqs, seqs)
    for p in pairs:
        assert rule["decisions"][p[0]] == rule["decisions"][p[1]]


def test_a_setting_keyed_only_when_set_leaves_kept_keys_as_they_were():
    config = FitConfig()
    old = dataclasses.asdict(config)
    # The configuration as keyed before these settings existed:
    del old["recognition"]["binocular"], old["recognition"]["trajectory"]
    del old["recognition"]["temper"]
    del old["vision"]["encoder"]["rotation"], old["vision"]["encoder"]["zoom"]
    del old["vision"]["landmarks"]
    text = json.dumps([old], sort_keys=True, default=str)
    assert fingerprint(config) == hashlib.sha256(text.encode()).hexdigest()[:16]
    assert fingerprint(config.replace(binocular=True)) != fingerprint(config)
    assert fingerprint(config.replace(temper="own")) != fingerprint(config)
    assert fingerprint(config.replace(**{"encoder.zoom": 0.1})) != fingerprint(config)
    assert fingerprint(config.replace(landmarks=True)) != fingerprint(config)
