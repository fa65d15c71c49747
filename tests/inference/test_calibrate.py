"""The evidence temperature learned from the learner's own grasps
(`inference.calibrate`, `recognition.temper=own`): the grid's scores are
recognition's own posteriors, a planted temperature is recovered, and a
fit with `temper=own` recognises with the factor it learned."""

import copy

import jax
import numpy as np
import pytest
from fits import QUICK

from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.calibrate import (
    GRID,
    log_score,
    own_grasp_temper,
    tempered_log_score,
)
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.sequences import recognize_sequences
from mirror_neurons.inference.settings import FitConfig


def _recognition_log_score(fitted, seqs):
    rec = recognize_sequences(fitted, seqs)
    truth = [fitted.labels.grasps.index(s.grasp) for s in seqs]
    return np.log(rec.mean[np.arange(len(seqs)), truth]).mean()


def test_each_factor_scores_what_recognition_with_that_factor_gives(fitted_motor, tiny_recording):
    seqs = load_recording(tiny_recording).select(role="demonstration", viewpoints={"v2", "v3"})
    factors = np.array([0.1, 1.0, 3.0])
    got = log_score(fitted_motor, seqs, factors)
    for t, score in zip(factors, got, strict=True):
        tempered = copy.copy(fitted_motor)
        tempered.diagnostics = copy.deepcopy(fitted_motor.diagnostics)
        tempered.diagnostics["evidence"]["temper"] = float(t)
        # Each draw's log posterior is linear in the factor: the two-pass grid
        # is recognition itself, to float32's rounding of the evidence.
        assert score == pytest.approx(_recognition_log_score(tempered, seqs), abs=1e-5)


def test_a_grasp_the_prior_rules_out_scores_as_recognition_does(fitted_motor, tiny_recording):
    """Draws whose affordance gives a grasp exactly 0 (a float32 Dirichlet
    draw for a grasp never seen on an object, under a small concentration):
    the grasp is impossible under those draws with or without evidence, and
    the grid's scores stay recognition's own, finite."""
    seqs = load_recording(tiny_recording).select(role="demonstration", viewpoints={"v2", "v3"})
    ruled_out = copy.copy(fitted_motor)
    pi = np.array(fitted_motor.draws["pi"])  # (chain, draw, O, G)
    pi[:, ::2, :, 0] = 0.0
    pi[:, ::2, :, 1] = 1.0
    ruled_out.draws = dict(fitted_motor.draws, pi=pi)
    factors = np.array([0.1, 1.0, 3.0])
    with np.errstate(invalid="raise"):
        got = log_score(ruled_out, seqs, factors)
    assert np.isfinite(got).all()
    for t, score in zip(factors, got, strict=True):
        tempered = copy.copy(ruled_out)
        tempered.diagnostics = copy.deepcopy(ruled_out.diagnostics)
        tempered.diagnostics["evidence"]["temper"] = float(t)
        assert score == pytest.approx(_recognition_log_score(tempered, seqs), abs=1e-5)


@pytest.mark.parametrize("classes", [2, 3])
def test_the_tempered_score_is_the_mean_log_posterior_of_the_truth(classes):
    # Against scipy's softmax over the classes, draw by draw, with classes a
    # draw's prior rules out (-inf) among them.
    from scipy.special import softmax

    rng = np.random.default_rng(7)
    draws, n = 40, 25
    prior = np.log(rng.dirichlet(np.ones(classes), (draws, n)))
    prior[:5, :3, 0] = -np.inf
    evidence = rng.normal(0.0, 20.0, (draws, n, classes))
    truth = rng.integers(0, classes, n)
    factors = [0.02, 0.5, 1.0, 7.0]
    got = tempered_log_score(prior, evidence, truth, factors)
    want = [
        np.log(softmax(prior + t * evidence, axis=-1).mean(axis=0)[np.arange(n), truth]).mean()
        for t in factors
    ]
    np.testing.assert_allclose(got, want, rtol=1e-12)


@pytest.mark.parametrize("planted", [0.3, 2.5])
def test_a_planted_temperature_is_recovered(planted):
    # Two classes, no prior, one draw: class 1's log odds are planted * E,
    # and the truth is drawn from them; the grid's maximum is the MLE.
    rng = np.random.default_rng(4)
    n = 20_000
    e = rng.normal(0.0, 3.0, n)
    truth = (rng.random(n) < 1 / (1 + np.exp(-planted * e))).astype(int)
    evidence = np.stack([np.zeros(n), e], axis=-1)[None]
    scores = tempered_log_score(np.zeros_like(evidence), evidence, truth)
    best = GRID[int(np.argmax(scores))]
    # The MLE's sd at n = 20,000 is about 2 % of the planted value, the
    # grid's step 6.8 %: within 10 %.
    assert best == pytest.approx(planted, rel=0.1)
    # and the score falls away on both sides of it
    assert scores[0] < scores.max() and scores[-1] < scores.max()


def test_a_fit_with_temper_own_recognises_with_the_factor_its_own_grasps_give(tiny_recording):
    rec = load_recording(tiny_recording)
    config = FitConfig().replace(**QUICK, viewpoints=("v0", "v1"), temper="own")
    fitted = fit(rec, config, key=jax.random.PRNGKey(0), progress=False)
    temper = fitted.diagnostics["evidence"]["temper"]
    untempered = copy.copy(fitted)
    untempered.diagnostics = copy.deepcopy(fitted.diagnostics)
    untempered.diagnostics["evidence"]["temper"] = 1.0
    labels = fitted.labels
    cells = {(labels.grasps[g], labels.objects[o]) for g, o in labels.cells}
    every = rec.select(role="own")
    own = [s for s in every if (s.grasp, s.object) in cells]  # the cells the fit knows
    assert own and temper == own_grasp_temper(untempered, every)
    assert temper in GRID
    # recognition reads it: the own grasps score as the grid's best
    assert _recognition_log_score(fitted, own) == pytest.approx(
        log_score(untempered, own).max(), abs=1e-5
    )
    assert _recognition_log_score(fitted, own) >= _recognition_log_score(untempered, own)


def test_temper_refused_where_it_cannot_hold():
    with pytest.raises(ValueError) as err:
        FitConfig().replace(temper="twice")
    assert str(err.value) == "temper must be one of off, own, not 'twice'"
    with pytest.raises(ValueError) as err:
        FitConfig().replace(temper="own", inference="classical")
    assert str(err.value) == (
        "temper=own learns a factor on the evidence weight of a Bayesian fit: the classical "
        "route has none"
    )
