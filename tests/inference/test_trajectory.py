"""A sequence read as one smooth latent motor trajectory
(`RecognitionSettings.trajectory="smooth"`): the Kalman filter against a dense
Gaussian of the whole sequence (scipy), the frame likelihood it reduces to, the
smoothness recovered from planted residuals, and its refusals."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from mirror_neurons.inference.dependence import residual_dependence
from mirror_neurons.inference.recognize import grasp_log_posterior
from mirror_neurons.inference.sequences import recognize_inputs, sequence_inputs, smoothness
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.model.joint import ModelConfig
from mirror_neurons.model.likelihood import (
    Mixture,
    Observation,
    every_cell_loglik,
    trajectory_cell_loglik,
)

C, K, N, T, D = 3, 2, 4, 5, 3


def _case(seed):
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.ones(K), size=C)
    loc, scale = rng.normal(size=(C, K, D)), rng.uniform(0.3, 1.5, (C, K, D))
    y, var = rng.normal(size=(N, T, D)), rng.uniform(0.1, 0.5, (N, T, D))
    mask = rng.random((N, T)) > 0.3
    mask[:, 0] = True
    return w, loc, scale, y, var, mask


@pytest.mark.parametrize("noise", ["per frame", "per joint", "none"])
@pytest.mark.parametrize("phi", [0.0, 0.7, 0.99])
def test_the_trajectory_is_a_dense_gaussian_of_the_whole_sequence_to_scipy(noise, phi):
    """Per joint, the seen frames' readings are jointly normal around the
    component's mean with covariance scale**2 phi**|t - t'| + the map's noise
    on the diagonal; frames without a hand drop out; components mix per sequence."""
    w, loc, scale, y, var, mask = _case(1)
    var = {"per frame": var, "per joint": np.broadcast_to(var[0, 0], var.shape), "none": 0 * var}[
        noise
    ]
    obs_var = {"per frame": jnp.asarray(var), "per joint": jnp.asarray(var[0, 0]), "none": None}
    obs = Observation(jnp.asarray(y), obs_var[noise])
    got = trajectory_cell_loglik(obs, Mixture(jnp.log(w), jnp.asarray(loc), jnp.asarray(scale)),
                                 jnp.asarray(mask), phi)  # fmt: skip
    lag = np.abs(np.subtract.outer(np.arange(T), np.arange(T)))
    ref = np.zeros((C, N))
    for c in range(C):
        for n in range(N):
            ix = np.flatnonzero(mask[n])
            comps = []
            for k in range(K):
                cov = [scale[c, k, d] ** 2 * phi ** lag[np.ix_(ix, ix)] + np.diag(var[n, ix, d])
                       for d in range(D)]  # fmt: skip
                comps.append(np.log(w[c, k]) + sum(
                    stats.multivariate_normal(np.full(len(ix), loc[c, k, d]), cov[d]).logpdf(
                        y[n, ix, d]) for d in range(D)))  # fmt: skip
            ref[c, n] = logsumexp(comps)
    np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-5, atol=1e-4)


def test_an_unsmooth_trajectory_of_one_component_is_the_frames_summed():
    w, loc, scale, y, var, mask = _case(2)
    mix = Mixture(jnp.zeros((C, 1)), jnp.asarray(loc[:, :1]), jnp.asarray(scale[:, :1]))
    seq = trajectory_cell_loglik(Observation(jnp.asarray(y), jnp.asarray(var)), mix,
                                 jnp.asarray(mask), 0.0)  # fmt: skip
    frames = every_cell_loglik(
        Observation(jnp.asarray(y.reshape(N * T, D)), jnp.asarray(var.reshape(N * T, D))), mix
    ).reshape(C, N, T)
    np.testing.assert_allclose(seq, np.where(mask, frames, 0.0).sum(-1), rtol=1e-5, atol=1e-5)


def test_recognition_of_a_smooth_trajectory_reduces_to_the_frames_when_it_is_not_smooth():
    cfg = ModelConfig(n_grasps=2, n_objects=2, cells=((0, 0), (1, 0), (1, 1)), n_dims=1,
                      n_inputs=1, features="visual", n_components=1)  # fmt: skip
    draws = {
        "pi": jnp.asarray([[[0.3, 0.7], [1e-9, 1.0 - 1e-9]]]),
        "rho": jnp.asarray([[0.4, 0.6]]),
        "weights": jnp.ones((1, 3, 1)),
        "loc": jnp.asarray([[[[-1.0]], [[1.0]], [[1.5]]]]),
        "scale": jnp.ones((1, 3, 1, 1)),
    }
    rng = np.random.default_rng(3)
    v = rng.normal(size=(3, 4, 1)).astype(np.float32)
    mask = np.array([[1, 1, 1, 0], [1, 0, 1, 1], [1, 1, 0, 0]], bool)
    for obj in ([0, 1, -1], [1, 0, 0]):
        args = (cfg, draws, v, mask, np.asarray(obj))
        frames = np.asarray(grasp_log_posterior(*args))
        np.testing.assert_allclose(np.asarray(grasp_log_posterior(*args, smooth=0.0)), frames,
                                   atol=1e-5)  # fmt: skip
        smooth = np.asarray(grasp_log_posterior(*args, smooth=0.9))
        assert np.abs(smooth - frames).max() > 1e-2
    # Correlated frames count for less, and in the same direction: a sequence
    # of one posture seen three or four times moves the log odds of the
    # grasps away from the prior's by less than as many independent frames
    # do, and by more than one frame alone, with the same sign.
    still = np.repeat(v[:, :1], 4, axis=1)
    obj = np.zeros(3, int)  # the object both grasps afford

    def log_odds(m, smooth=None):
        lp = np.asarray(grasp_log_posterior(cfg, draws, still, m, obj, smooth=smooth))[0]
        prior = np.asarray(grasp_log_posterior(cfg, draws, still, np.zeros_like(m), obj))[0]
        return (lp[:, 1] - lp[:, 0]) - (prior[:, 1] - prior[:, 0])

    frames, smooth = log_odds(mask), log_odds(mask, smooth=0.9)
    one = log_odds(np.eye(4, dtype=bool)[[0, 0, 0]])
    assert (np.sign(smooth) == np.sign(frames)).all() and (np.sign(one) == np.sign(frames)).all()
    assert (np.abs(one) < np.abs(smooth)).all() and (np.abs(smooth) < np.abs(frames)).all()
    # independent frames: exactly as many times one frame's evidence
    np.testing.assert_allclose(frames, one * mask.sum(axis=1), rtol=1e-4)


def test_the_smoothness_is_the_residuals_lag_one_correlation():
    rng = np.random.default_rng(4)
    n_seq, t, d, phi = 1500, 8, 3, 0.6
    x = np.empty((n_seq, t, d))
    x[:, 0] = rng.standard_normal((n_seq, d))
    for i in range(1, t):
        x[:, i] = phi * x[:, i - 1] + np.sqrt(1 - phi**2) * rng.standard_normal((n_seq, d))
    dep = residual_dependence(x.reshape(-1, d), np.repeat(np.arange(n_seq), t))
    assert dep.lag_correlation == pytest.approx(phi, abs=0.02)
    iid = residual_dependence(rng.standard_normal((n_seq * t, d)), np.repeat(np.arange(n_seq), t))
    assert iid.lag_correlation < 0.02


def test_a_fit_read_as_smooth_trajectories(fitted_motor, tiny_recording):
    from mirror_neurons.data.recording import load_recording

    seqs = [s for s in load_recording(tiny_recording).sequences if s.grasp and s.actor == "other"]
    smooth = dataclasses.replace(
        fitted_motor, config=fitted_motor.config.replace(trajectory="smooth")
    )
    phi = smoothness(smooth)
    assert phi == pytest.approx(fitted_motor.diagnostics["evidence"]["lag_correlation"])
    assert smoothness(fitted_motor) is None
    inputs = sequence_inputs(smooth, seqs)
    a, b = recognize_inputs(smooth, *inputs), recognize_inputs(fitted_motor, *inputs)
    np.testing.assert_allclose(a.mean.sum(axis=1), 1.0, atol=1e-9)
    assert not np.allclose(a.log_draws, b.log_draws)
    old = dataclasses.replace(smooth, diagnostics={**smooth.diagnostics, "evidence": {}})
    with pytest.raises(ValueError, match="saved without: fit it again"):
        smoothness(old)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (dict(trajectory="wavy"), "trajectory must be one of frames, smooth, not 'wavy'"),
        (dict(trajectory="smooth", binocular=True),
         "a smooth trajectory (trajectory=smooth) is one eye's: the two eyes of a trial would "
         "read one hand as two trajectories (binocular)"),
        (dict(trajectory="smooth", map_error_rank=1),
         "a smooth trajectory (trajectory=smooth) reads the map's error joint by joint: it takes "
         "neither map_error_rank nor shared_offset"),
    ],
)  # fmt: skip
def test_smooth_trajectory_refusals(settings, message):
    with pytest.raises(ValueError) as err:
        FitConfig().replace(**settings)
    assert str(err.value) == message
