"""The study's classical route (`inference.classical`, `classical_fit`): EM and BIC against
scikit-learn, backprop to the study's error, the held-out choice of modes, the route end to end."""

import jax
import numpy as np
import pytest
from fits import QUICK, recount_evaluation
from sklearn.mixture import GaussianMixture

from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.classical import (
    GMM,
    em,
    fit_gmm_bic,
    heldout_components,
    init_gmm,
    train_vmm_backprop,
)
from mirror_neurons.inference.evaluate import evaluate
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.model.vmm import VMMWeights, vmm_forward


def _blobs(rng, n=400, k=3, d=4):
    centres = rng.normal(0, 3, size=(k, d))
    lab = rng.integers(k, size=n)
    return centres[lab] + rng.normal(size=(n, d)) * rng.uniform(0.5, 1.5, size=(k, d))[lab]


def _sklearn_from(init: GMM, max_iter: int) -> GaussianMixture:
    """scikit-learn's diagonal mixture started exactly where ours starts."""
    return GaussianMixture(
        len(init.weights),
        covariance_type="diag",
        weights_init=init.weights,
        means_init=init.means,
        precisions_init=1.0 / init.variances,
        max_iter=max_iter,
        tol=1e-3,
        reg_covar=1e-6,
    )


@pytest.mark.parametrize("k", [1, 2, 4])
def test_em_matches_scikit_learn_from_the_same_start(k):
    rng = np.random.default_rng(k)
    x = _blobs(rng)
    init = init_gmm(jax.random.PRNGKey(k), x, k)
    ours, n_iter = em(x, init, max_iter=500, tol=1e-3)
    sk = _sklearn_from(init, max_iter=500).fit(x)
    ll_ours = ours.log_likelihood(x)
    ll_sk = sk.score(x) * len(x)
    assert abs(ll_ours - ll_sk) / abs(ll_sk) < 1e-3
    assert n_iter == sk.n_iter_
    np.testing.assert_allclose(ours.bic(x), sk.bic(x), rtol=1e-6)
    np.testing.assert_allclose(np.sort(ours.weights), np.sort(sk.weights_), atol=1e-6)


def test_bic_choice_agrees_with_scikit_learn():
    rng = np.random.default_rng(11)
    x = _blobs(rng, n=600, k=3, d=3)
    best, bics = fit_gmm_bic(jax.random.PRNGKey(0), x, 6)
    sk_bics = {}
    for k in range(1, 7):
        init = init_gmm(jax.random.split(jax.random.PRNGKey(0), 6)[k - 1], x, k)
        sk = _sklearn_from(init, max_iter=200).fit(x)
        sk_bics[k] = sk.bic(x)
    assert min(bics, key=bics.get) == min(sk_bics, key=sk_bics.get) == len(best.weights) == 3
    for k in bics:
        assert bics[k] == pytest.approx(sk_bics[k], rel=1e-4)


def test_backprop_reaches_the_studys_error_on_a_learnable_map():
    rng = np.random.default_rng(12)
    true = VMMWeights(
        *(
            np.asarray(rng.normal(size=s)) * c
            for s, c in [((15, 5, 15), 0.25), ((15, 5), 0.3), ((15, 5), 1.0), ((15,), 0.3)]
        )
    )
    v = rng.normal(size=(800, 15)).astype(np.float32)
    m = np.asarray(vmm_forward(true, v))
    m = (m - m.mean(0)) / m.std(0)
    res = train_vmm_backprop(jax.random.PRNGKey(0), v, m, max_epochs=1000)
    assert res.mse[-1] < res.mse[0] / 10
    assert res.mse.min() <= 0.01 and res.epochs < 1000  # the study: 0.01 in < 1000 epochs


def test_classical_route_fits_and_recognises(tiny_recording):
    rec = load_recording(tiny_recording)
    fitted = fit(
        rec,
        FitConfig().replace(**QUICK, inference="classical", viewpoints=("v0", "v1")),
        key=jax.random.PRNGKey(0),
        progress=False,
    )
    assert fitted.draws["w1"].shape[:2] == (1, 1)
    assert fitted.diagnostics["pi_mean"]["small_sphere"] == {"power": 0.0, "precision": 1.0}
    res = evaluate(fitted, rec, viewpoints=("v0", "v1"))
    assert res["n_sequences"] == 16
    recount_evaluation(res, {s.sequence: s.object for s in rec.sequences})


def _trials(rng, centres, n_trials, frames=8, spread=1.0, jitter=0.05):
    """Trials whose frames are near-copies of one posture drawn around a centre."""
    x, trial = [], []
    for t in range(n_trials):
        posture = centres[t % len(centres)] + spread * rng.normal(size=centres.shape[1])
        x.append(posture + jitter * rng.normal(size=(frames, centres.shape[1])))
        trial += [t] * frames
    return np.concatenate(x), np.array(trial)


def test_heldout_trials_choose_modes_that_frames_overcount():
    rng = np.random.default_rng(0)
    one = _trials(rng, np.zeros((1, 4)), 9)
    # Frame by frame, every trial looks like a mode of its own ...
    bic_best, _ = fit_gmm_bic(jax.random.PRNGKey(0), one[0], 5)
    assert len(bic_best.weights) >= 4
    # ... held-out trials see one.
    assert heldout_components(jax.random.PRNGKey(0), [one], 5) == (1, [1])
    # A real second mode, with enough trials to estimate both, is kept.
    two = _trials(rng, np.array([[-6.0, 0, 0, 0], [6.0, 0, 0, 0]]), 40)
    assert heldout_components(jax.random.PRNGKey(1), [one, two], 5) == (2, [1, 2])
