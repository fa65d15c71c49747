"""The affordance prior's exact posterior (`inference.affordance`): recovery of a known prior,
a trial's two eyes counted once, SVI's draws the exact ones, intervals, calibration (SBC)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpyro import handlers
from numpyro.infer.util import log_density
from scipy import special, stats
from synthetic import visual_data

from mirror_neurons.inference.affordance import affordance_posterior, beta_interval
from mirror_neurons.inference.init import initial_values
from mirror_neurons.inference.settings import InferenceSettings
from mirror_neurons.inference.svi import fit_svi
from mirror_neurons.model.joint import (
    grasp_model,
)


def test_exact_affordance_posterior_recovers_a_known_prior():
    """300 trials per object: the exact posterior's mean lies within 4 of its
    own standard deviations of the truth in every cell. (Its error is about
    normal with that sd; |z| > 4 has probability 6e-5 per cell, so this bound
    fails for about 1 seed in 2,700, where a fixed 0.05 failed for 1 in 7.)"""
    rng = np.random.default_rng(6)
    truth = np.array([[0.8, 0.2], [0.1, 0.9], [0.5, 0.5]])
    counts = np.stack([rng.multinomial(300, p) for p in truth]).astype(float)
    post = affordance_posterior(counts)
    _, pi = post.draw(jax.random.PRNGKey(1), (4000,))
    sd = pi.std(axis=0)  # (O, G)
    np.testing.assert_allclose(pi.mean(axis=0), post.mean(), atol=4 * sd.max() / np.sqrt(4000))
    z = np.abs(post.mean() - truth) / sd
    assert z.max() < 4.0, z


def test_both_eyes_of_a_trial_count_as_one_grasp():
    rng = np.random.default_rng(8)
    truth = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    planted = {(0, 0): 1, (1, 1): 1, (0, 2): 1, (1, 2): 1}
    cfg, data = visual_data(rng, planted, n_seq=5, t=2, pi=truth)
    counts = np.zeros((3, 2))
    np.add.at(counts, (np.asarray(data.seq_object), np.asarray(data.seq_grasp)), 1)
    # Every trial seen by two cameras: two sequences, each weighing one half.
    twice = data._replace(
        seq_grasp=jnp.repeat(data.seq_grasp, 2),
        seq_object=jnp.repeat(data.seq_object, 2),
        seq_weight=jnp.full(2 * len(data.seq_grasp), 0.5),
    )
    # The same log density at any parameters as one camera per trial ...
    latent = handlers.trace(handlers.seed(grasp_model, 3)).get_trace(cfg, data)
    values = {
        k: v["value"] for k, v in latent.items() if v["type"] == "sample" and not v["is_observed"]
    }
    one, _ = log_density(grasp_model, (cfg, data), {}, values)
    two, _ = log_density(grasp_model, (cfg, twice), {}, values)
    assert float(two) == pytest.approx(float(one), rel=1e-6)
    # ... so the fit's start is the exact posterior of 5 trials, not of 10.
    once = affordance_posterior(counts).mean()
    np.testing.assert_allclose(
        initial_values(jax.random.PRNGKey(0), cfg, twice)["pi"], once, rtol=1e-6
    )
    doubled = affordance_posterior(2 * counts).mean()
    assert np.abs(once - doubled).max() > 0.02  # (the check above tells them apart)


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (10 min 36 s on 18 December 2026 with it; this test about 28 s of a core).
@pytest.mark.slow
def test_affordance_and_object_draws_are_their_exact_posteriors():
    """With the labels observed, pi and rho have exact posteriors (pi a
    mixture of Dirichlets over its concentration, rho a Dirichlet); SVI's
    draws are those (scipy's Beta marginals), not the guide's Gaussian on
    the simplex, with a trial's two cameras counted once."""
    rng = np.random.default_rng(11)
    planted = {(0, 0): 1, (1, 1): 1, (0, 2): 1, (1, 2): 1}
    truth = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])  # like the spheres and the box
    cfg, data = visual_data(rng, planted, n_seq=6, t=2, pi=truth)
    twice = data._replace(
        seq_grasp=jnp.repeat(data.seq_grasp, 2),
        seq_object=jnp.repeat(data.seq_object, 2),
        seq_weight=jnp.full(2 * len(data.seq_grasp), 0.5),
    )
    counts = np.zeros((3, 2))
    np.add.at(counts, (np.asarray(data.seq_object), np.asarray(data.seq_grasp)), 1)
    fit_config = InferenceSettings(svi_steps=300, n_draws=2000, svi_starts=2)
    draws, _ = fit_svi(jax.random.PRNGKey(0), cfg, twice, fit_config, progress=False)
    assert draws["pi"].shape == (2, 1000, 3, 2) and draws["rho"].shape == (2, 1000, 3)
    post = affordance_posterior(counts)
    for o in range(3):
        # The rarer grasp's share: float32 holds it near 0, but rounds near 1.
        k = int(np.argmin(post.mean()[o]))
        p = draws["pi"][..., o, k].ravel()

        def cdf(x, o=o, k=k):
            a = post.alpha + counts[o, k]
            b = post.alpha + counts[o].sum() - counts[o, k]
            return post.weight @ special.betainc(a[:, None], b[:, None], np.atleast_1d(x)[None, :])

        assert stats.kstest(p, cdf).pvalue > 0.001, (o, p.mean(), post.mean()[o])
        q = draws["rho"][..., o].ravel()
        exact_rho = stats.beta(1 + counts[o].sum(), 2 + counts.sum() - counts[o].sum())
        assert stats.kstest(q, exact_rho.cdf).pvalue > 0.001
    np.testing.assert_allclose(draws["pi"].sum(-1), 1.0, rtol=1e-5)


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (7.0, 1.0, (0.06 ** (1 / 7), 1.0)),  # density rising to 1: the interval ends there
        (1.0, 2.0, (0.0, 1 - np.sqrt(0.06))),  # falling from 0
        (7.0, 7.0, tuple(stats.beta(7, 7).ppf([0.03, 0.97]))),  # symmetric: central
        (3.0, 9.0, None),  # skewed: as narrow as any interval of 94 %, and holds 94 %
    ],
)
def test_beta_interval_is_the_shortest_holding_its_mass(a, b, expected):
    lo, hi = beta_interval(a, b, 0.94)
    exact = stats.beta(a, b)
    assert exact.cdf(hi) - exact.cdf(lo) == pytest.approx(0.94, abs=1e-4)
    if expected is not None:
        np.testing.assert_allclose((lo, hi), expected, atol=1e-4)
    p = np.linspace(0, 0.06, 601)
    assert hi - lo <= (exact.ppf(p + 0.94) - exact.ppf(p)).min() + 1e-4


def test_affordance_draws_are_calibrated_sbc():
    """Simulation-based calibration of the exact posterior (the one every fit
    reports and draws pi from): with alpha and pi drawn from the model's
    prior and 1-12 trials per object from them, the truth's rank among 99
    posterior draws is uniform (300 data sets, 900 ranks in 10 bins). Its
    intervals are checked against scipy's quadrature in the inference tests."""
    rng = np.random.default_rng(7)
    ranks = []
    for rep in range(300):
        truth = rng.dirichlet(np.full(2, rng.exponential(1.0)), size=3)
        trials = rng.integers(1, 13, 3)
        counts = np.stack([rng.multinomial(n, p) for n, p in zip(trials, truth, strict=True)])
        _, pi = affordance_posterior(counts.astype(float)).draw(jax.random.PRNGKey(rep), (99,))
        p, t = pi[:, :, 0].astype(float), truth[:, 0]
        ties = (p == t).sum(0)  # a grasp never seen, drawn at 0 in float32
        ranks += list((p < t).sum(0) + rng.integers(0, ties + 1))
    hist = np.histogram(ranks, bins=10, range=(0, 100))[0]
    assert stats.chisquare(hist).pvalue > 0.001, hist


def test_beta_cdf_rows_in_blocks_are_scipys_and_share_one_program():
    from scipy import special

    from mirror_neurons.inference import affordance

    rng = np.random.default_rng(2)
    x = np.linspace(0.0, 1.0, 11)
    affordance._cdf_rows(np.ones(3), np.ones(3), x)
    before = affordance._betainc_rows._cache_size()
    for n in (5, affordance.CDF_BLOCK, affordance.CDF_BLOCK + 7):
        a, b = rng.uniform(0.5, 30.0, n), rng.uniform(0.5, 30.0, n)
        out = affordance._cdf_rows(a, b, x)
        assert out.shape == (n, len(x)) and out.dtype == np.float64
        want = special.betainc(a.astype(np.float32)[:, None], b.astype(np.float32)[:, None], x)
        np.testing.assert_allclose(out, want, atol=2e-5)
    assert affordance._betainc_rows._cache_size() == before
