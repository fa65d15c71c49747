"""The frame likelihood, written once (`model.likelihood`), against scipy and
against numpyro's own mixture, in every layout the model, recognition and
the dependence measure read it in."""

import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
import pytest
from scipy import stats
from scipy.special import logsumexp

from mirror_neurons.model.likelihood import (
    Mixture,
    every_cell_loglik,
    nearest_component,
    observation,
    own_cell_loglik,
    replicate_frames,
)

C, K, D, N = 3, 2, 4, 7


def _case(seed=0, heteroscedastic=False):
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.ones(K), size=C)
    loc = rng.normal(size=(C, K, D))
    scale = rng.uniform(0.3, 1.5, size=(C, K, D))
    v = rng.normal(size=(N, 3))
    y = rng.normal(size=(N, D))
    noise = rng.uniform(0.2, 0.6, size=D)
    noise_w = rng.normal(scale=0.3, size=(3, D)) if heteroscedastic else None
    cell = rng.integers(0, C, N)
    return w, loc, scale, v, y, noise, noise_w, cell


def _scipy(w, loc, scale, y, var):
    """log sum_k w_k N(y | loc_k, diag(scale_k**2 + var)), one frame."""
    comps = [
        np.log(w[k]) + stats.multivariate_normal(loc[k], np.diag(scale[k] ** 2 + var)).logpdf(y)
        for k in range(len(w))
    ]
    return logsumexp(comps)


@pytest.mark.parametrize("heteroscedastic", [False, True])
def test_the_motor_route_convolves_each_component_with_the_maps_noise(heteroscedastic):
    w, loc, scale, v, y, noise, noise_w, cell = _case(1, heteroscedastic)
    nw = None if noise_w is None else jnp.asarray(noise_w)
    obs = observation("motor", jnp.asarray(y), jnp.asarray(noise), nw, jnp.asarray(v))
    var = np.broadcast_to(np.asarray(obs.var), (N, D))
    if heteroscedastic:  # the noise of model.vmm.frame_noise, frame by frame
        expected = noise * np.exp(2.0 * np.tanh(v @ noise_w / 2.0))
        np.testing.assert_allclose(var, expected**2, rtol=1e-5)
    else:
        np.testing.assert_allclose(var, np.broadcast_to(noise**2, (N, D)), rtol=1e-6)
    truth = np.array([[_scipy(w[c], loc[c], scale[c], y[n], var[n]) for n in range(N)]
                      for c in range(C)])  # fmt: skip
    every = every_cell_loglik(obs, Mixture(jnp.log(w), jnp.asarray(loc), jnp.asarray(scale)))
    np.testing.assert_allclose(every, truth, rtol=1e-4, atol=1e-4)
    own = own_cell_loglik(obs, Mixture(jnp.log(w)[cell], loc[cell], scale[cell]))
    np.testing.assert_allclose(own, truth[cell, np.arange(N)], rtol=1e-4, atol=1e-4)


def test_the_visual_route_is_numpyros_mixture_of_the_features():
    w, loc, scale, v, _, _, _, cell = _case(2)
    x = np.random.default_rng(3).normal(size=(N, D))
    obs = observation("visual", None, None, None, jnp.asarray(x))
    assert obs.var is None and obs.y is not None
    own = own_cell_loglik(obs, Mixture(jnp.log(w)[cell], loc[cell], scale[cell]))
    theirs = dist.MixtureSameFamily(  # what the model's observed sites use
        dist.Categorical(logits=jnp.log(w)[cell]),
        dist.Independent(dist.Normal(loc[cell], scale[cell]), 1),
    ).log_prob(jnp.asarray(x))
    np.testing.assert_allclose(own, theirs, rtol=1e-5)


def test_the_nearest_component_is_the_most_responsible_one():
    w, loc, scale, v, y, noise, _, cell = _case(4)
    obs = observation("motor", jnp.asarray(y), jnp.asarray(noise), None, jnp.asarray(v))
    k, var = nearest_component(obs, Mixture(jnp.log(w)[cell], loc[cell], scale[cell]))
    np.testing.assert_allclose(var, scale[cell] ** 2 + noise**2, rtol=1e-6)
    for n in range(N):
        c = cell[n]
        cov = [np.diag(scale[c, j] ** 2 + noise**2) for j in range(K)]
        resp = [
            np.log(w[c, j]) + stats.multivariate_normal(loc[c, j], cov[j]).logpdf(y[n])
            for j in range(K)
        ]
        assert int(k[n]) == int(np.argmax(resp))


def test_replicated_frames_follow_the_mixture_and_the_maps_noise():
    rng = np.random.default_rng(5)
    w = np.array([0.3, 0.7])
    loc = np.array([[-3.0, 0.0], [2.0, 1.0]])
    scale = np.array([[0.5, 0.5], [1.0, 0.2]])
    noise = np.array([0.4, 0.3])
    x = replicate_frames(rng, w, loc, scale, 200_000, noise)
    mean = w @ loc
    second = w @ (scale**2 + noise**2 + loc**2)
    np.testing.assert_allclose(x.mean(0), mean, atol=0.02)
    np.testing.assert_allclose(x.var(0), second - mean**2, rtol=0.02)


def _scipy_lowrank(w, loc, scale, y, var, factor):
    """log sum_k w_k N(y | loc_k, diag(scale_k**2 + var) + factor factor'), one frame."""
    shared = factor @ factor.T
    comps = [
        np.log(w[k])
        + stats.multivariate_normal(loc[k], np.diag(scale[k] ** 2 + var) + shared).logpdf(y)
        for k in range(len(w))
    ]
    return logsumexp(comps)


@pytest.mark.parametrize(("rank", "heteroscedastic"), [(1, False), (3, False), (2, True)])
def test_a_map_error_shared_across_joints_is_a_full_covariance_to_scipy(rank, heteroscedastic):
    """With `map_error_rank`, every layout scores each component with the
    covariance diag(scale**2 + noise**2) + F F' (Woodbury, against scipy's
    dense multivariate normal; with `heteroscedastic`, each frame's noise);
    the nearest component's variance is its diagonal; replicated frames
    have that covariance."""
    w, loc, scale, v, y, noise, noise_w, cell = _case(6, heteroscedastic)
    factor = np.random.default_rng(7).normal(scale=0.5, size=(D, rank))
    nw = None if noise_w is None else jnp.asarray(noise_w)
    obs = observation("motor", jnp.asarray(y), jnp.asarray(noise), nw, jnp.asarray(v),
                      jnp.asarray(factor))  # fmt: skip
    frame_var = np.broadcast_to(np.asarray(obs.var, np.float64), (N, D))
    if heteroscedastic:
        frame_sd = noise * np.exp(2.0 * np.tanh(v @ noise_w / 2.0))
        np.testing.assert_allclose(frame_var, frame_sd**2, rtol=1e-5)
    truth = np.array([[_scipy_lowrank(w[c], loc[c], scale[c], y[n], frame_var[n], factor)
                       for n in range(N)] for c in range(C)])  # fmt: skip
    every = every_cell_loglik(obs, Mixture(jnp.log(w), jnp.asarray(loc), jnp.asarray(scale)))
    np.testing.assert_allclose(every, truth, rtol=1e-4, atol=1e-4)
    shift = np.random.default_rng(8).normal(size=D)
    np.testing.assert_allclose(
        every_cell_loglik(obs, Mixture(jnp.log(w), jnp.asarray(loc), jnp.asarray(scale)),
                          jnp.asarray(shift)),
        [[_scipy_lowrank(w[c], loc[c], scale[c], y[n] - shift, frame_var[n], factor)
          for n in range(N)] for c in range(C)],
        rtol=1e-4, atol=1e-4,
    )  # fmt: skip
    own = own_cell_loglik(obs, Mixture(jnp.log(w)[cell], loc[cell], scale[cell]))
    np.testing.assert_allclose(own, truth[cell, np.arange(N)], rtol=1e-4, atol=1e-4)
    _, var = nearest_component(obs, Mixture(jnp.log(w)[cell], loc[cell], scale[cell]))
    np.testing.assert_allclose(
        var, scale[cell] ** 2 + frame_var[:, None] + (factor**2).sum(1), rtol=1e-5
    )
    x = replicate_frames(np.random.default_rng(9), np.ones(1), loc[0, :1], scale[0, :1],
                         200_000, noise, factor)  # fmt: skip
    cov = np.diag(scale[0, 0] ** 2 + noise**2) + factor @ factor.T
    np.testing.assert_allclose(np.cov(x.T), cov, atol=0.03 * np.abs(cov).max())
