"""What a fit reports of the affordance prior: its exact posterior (against scipy quadrature),
under another hyperprior, its draws, and a learned concentration that leaves the rest alone."""

import jax
import numpy as np
import pytest
from fits import QUICK

from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.affordance import (
    affordance_from_labels,
    affordance_posterior,
    beta_interval,
)
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.settings import FitConfig


def _hierarchical_posterior(counts, rate=1.0, prior=None):
    """By quadrature (scipy): the posterior mean of each pi[o, g] and of the
    concentration alpha, and the posterior mass of pi[o, g] in [lo, hi],
    when pi[o] ~ Dirichlet(alpha) share alpha ~ Exponential(rate) (or the
    density `prior`)."""
    from scipy import integrate, special

    counts = np.asarray(counts, float)
    g = counts.shape[1]
    prior = prior or (lambda a: rate * np.exp(-rate * a))

    def lik(a):
        return prior(a) * np.exp(
            sum(
                special.gammaln(g * a)
                - special.gammaln(n.sum() + g * a)
                + (special.gammaln(n + a) - special.gammaln(a)).sum()
                for n in counts
            )
        )

    def quad(f):
        return integrate.quad(lambda a: lik(a) * f(a), 0, np.inf, limit=500, epsabs=1e-14)[0]

    z = quad(lambda a: 1.0)
    mean = np.array(
        [
            [quad(lambda a, n=n, k=k: (a + n[k]) / (n.sum() + g * a)) / z for k in range(g)]
            for n in counts
        ]
    )

    def mass(o, k, lo, hi):
        def inside(a):
            x, y = a + counts[o, k], counts[o].sum() + g * a - a - counts[o, k]
            return special.betainc(x, y, hi) - special.betainc(x, y, lo)

        return quad(inside) / z

    return mean, quad(lambda a: a) / z, mass


def test_fit_reports_the_exact_posterior_of_the_affordance_prior(fitted_motor, tiny_recording):
    """The hierarchical prior updated by the training trials (both eyes of a
    trial count one), against quadrature of its exact posterior; the trials
    are counted from the recording's labels here."""
    train = load_recording(tiny_recording).select(role="demonstration", viewpoints={"v0", "v1"})
    trials = {s.motor or s.sequence.rsplit("-", 1)[0]: (s.object, s.grasp) for s in train}
    diag = fitted_motor.diagnostics
    objects, grasps = list(diag["pi_mean"]), ["power", "precision"]
    counts = [[sum(t == (o, g) for t in trials.values()) for g in grasps] for o in objects]
    assert all(sum(n) > 0 for n in counts)
    assert [[diag["pi_trials"][o][g] for g in grasps] for o in objects] == counts
    mean, alpha, mass = _hierarchical_posterior(counts)
    for o, obj in enumerate(objects):
        for k, g in enumerate(grasps):
            assert diag["pi_mean"][obj][g] == pytest.approx(mean[o, k], abs=1e-6)
            lo, hi = diag["pi_interval_94"][obj][g]
            assert mass(o, k, lo, hi) == pytest.approx(0.94, abs=2e-3)
    conc = diag["affordance_concentration"]
    assert conc["learned"] and conc["mean"] == pytest.approx(alpha, rel=1e-4)
    # The same from the labels alone, without a fit (as the affordance study uses it).
    alone = affordance_from_labels(train)
    for key in ("pi_mean", "pi_interval_94", "pi_trials", "affordance_concentration"):
        assert alone[key] == diag[key]
    # A fixed concentration gives the Dirichlet's closed form (the study's
    # relative frequencies are its limit at 0).
    fixed = affordance_from_labels(train, concentration=1.0)
    for o, obj in enumerate(objects):
        for k, g in enumerate(grasps):
            assert fixed["pi_mean"][obj][g] == pytest.approx(
                (1 + counts[o][k]) / (2 + sum(counts[o])), abs=1e-12
            )
            a, b = 1 + counts[o][k], 1 + sum(counts[o]) - counts[o][k]
            assert fixed["pi_interval_94"][obj][g] == pytest.approx(beta_interval(a, b), abs=1e-3)


def test_affordance_posterior_takes_another_hyperprior():
    """For measuring how much the hyperprior matters: a log-normal prior on
    alpha against quadrature; the Exponential given as a function is the
    default to the bit."""
    from scipy import stats

    counts = np.array([[6.0, 6.0], [6.0, 0.0], [0.0, 6.0]])
    same = affordance_posterior(counts, log_prior=lambda a: -a)
    np.testing.assert_array_equal(same.weight, affordance_posterior(counts).weight)
    lognormal = stats.lognorm(1.0)
    post = affordance_posterior(counts, log_prior=lognormal.logpdf)
    mean, alpha, _ = _hierarchical_posterior(counts, prior=lognormal.pdf)
    np.testing.assert_allclose(post.mean(), mean, atol=1e-6)
    assert post.weight @ post.alpha == pytest.approx(alpha, rel=1e-4)


def test_affordance_draws_follow_their_exact_posterior(fitted_motor):
    """The fit's own draws of pi and alpha (drawn from their exact posterior,
    not the guide's) against that posterior, within Monte Carlo error."""
    draws, diag = fitted_motor.draws, fitted_motor.diagnostics
    assert draws["alpha"].shape == draws["pi"].shape[:2]
    pi = draws["pi"].reshape(-1, *draws["pi"].shape[2:])  # (n, objects, grasps)
    alpha = draws["alpha"].reshape(-1)
    n = len(pi)
    exact = affordance_posterior(
        np.array(
            [[diag["pi_trials"][o][g] for g in ("power", "precision")] for o in diag["pi_mean"]]
        )
    )
    ref_alpha, ref_pi = exact.draw(jax.random.PRNGKey(1), (20_000,))
    ref_alpha, ref_pi = np.asarray(ref_alpha), np.asarray(ref_pi)
    # (float32 rounds a share within 6e-8 of 1 to 1; the other stays above 0)
    assert (pi > 0).all() and (pi <= 1).all() and np.allclose(pi.sum(-1), 1.0, atol=1e-5)
    # Each object's share of power, standardised by the exact posterior: n
    # draws a object, three objects. Their mean is within 4 standard errors
    # of 0 and their spread is the posterior's: the chi-square bounds of a sd
    # from 3n values at 99.9 % are about [0.78, 1.25] for n = 20. A fit that
    # kept the guide's pi, or one value of it, has no such spread.
    z = (pi[..., 0] - ref_pi[..., 0].mean(0)) / ref_pi[..., 0].std(0)
    assert abs(z.mean()) < 4 / np.sqrt(z.size)
    assert 0.7 < z.std() < 1.35
    # The concentration alike, against its exact posterior's mean and spread.
    za = (alpha - ref_alpha.mean()) / ref_alpha.std()
    assert abs(za.mean()) < 4 / np.sqrt(n)
    assert 0.5 < za.std() < 1.6  # about the 99.9 % chi-square bounds for n = 20
    # and the exact draws themselves are the posterior the diagnostics report
    np.testing.assert_allclose(ref_pi.mean(0), exact.mean(), atol=0.01)
    assert ref_alpha.mean() == pytest.approx(diag["affordance_concentration"]["mean"], rel=0.03)


def test_learning_the_affordance_concentration_leaves_the_rest_of_the_fit_alone(tiny_recording):
    """The concentration is integrated out of the model, and pi shares no
    factor with the rest: with it fixed or learned, every other site's
    draws are the same to the bit (the self-observation subsampled, so the
    model's random stream is checked too)."""
    rec = load_recording(tiny_recording)
    config = FitConfig().replace(**QUICK, viewpoints=("v0", "v1"), self_batch=64)
    fixed = fit(
        rec,
        config.replace(affordance_concentration=1.0),
        key=jax.random.PRNGKey(2),
        progress=False,
    )
    learned = fit(rec, config, key=jax.random.PRNGKey(2), progress=False)
    assert set(learned.draws) == set(fixed.draws) | {"alpha"}
    for site, x in fixed.draws.items():
        if site != "pi":
            np.testing.assert_array_equal(learned.draws[site], x, err_msg=site)
    assert not fixed.diagnostics["affordance_concentration"]["learned"]
    with pytest.raises(ValueError, match="affordance_concentration must be positive, not 0.0"):
        FitConfig().replace(affordance_concentration=0.0)
