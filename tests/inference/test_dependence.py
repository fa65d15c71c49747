"""How much independent evidence a sequence carries: the dependence estimate
on planted residuals with known correlation, and its use in recognition."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from mirror_neurons.inference.dependence import (
    INDEPENDENT,
    Dependence,
    cell_residuals,
    residual_dependence,
)
from mirror_neurons.inference.recognize import grasp_log_posterior
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.model.joint import ModelConfig


def _residuals(rng, n_seq, n_frames, d, rho_t=0.0, rho_d=0.0):
    """Residuals with a known within-sequence correlation `rho_t` (a shared
    sequence offset) and a known equicorrelation `rho_d` across dimensions."""
    cov = (1 - rho_d) * np.eye(d) + rho_d
    chol = np.linalg.cholesky(cov)
    shared = rng.standard_normal((n_seq, 1, d)) @ chol.T
    own = rng.standard_normal((n_seq, n_frames, d)) @ chol.T
    r = np.sqrt(rho_t) * shared + np.sqrt(1 - rho_t) * own
    return r.reshape(-1, d), np.repeat(np.arange(n_seq), n_frames)


def test_independent_residuals_count_in_full():
    r, seq = _residuals(np.random.default_rng(0), 600, 8, 6)
    dep = residual_dependence(r, seq)
    assert dep.frame_correlation < 0.02
    assert dep.effective_dims == pytest.approx(6, rel=0.02)
    assert dep.weight(8) == pytest.approx(1.0, abs=0.15)


@pytest.mark.parametrize("rho_t", [0.2, 0.5])
def test_within_sequence_correlation_is_recovered(rho_t):
    r, seq = _residuals(np.random.default_rng(1), 1500, 8, 4, rho_t=rho_t)
    assert residual_dependence(r, seq).frame_correlation == pytest.approx(rho_t, abs=0.03)


def test_effective_dimensions_are_the_participation_ratio():
    d, c = 4, 0.5
    r, seq = _residuals(np.random.default_rng(2), 2000, 4, d, rho_d=c)
    truth = d**2 / (d + d * (d - 1) * c**2)  # tr(C)^2 / ||C||_F^2 of the equicorrelation
    assert residual_dependence(r, seq).effective_dims == pytest.approx(truth, rel=0.03)
    same = np.repeat(r[:, :1], d, axis=1)  # every dimension one residual
    assert residual_dependence(same, seq).effective_dims == pytest.approx(1.0)


def test_copied_frames_weigh_as_one():
    r, _ = _residuals(np.random.default_rng(3), 300, 1, 3)
    copies = np.repeat(r, 5, axis=0)
    dep = residual_dependence(copies, np.repeat(np.arange(300), 5))
    assert dep.frame_correlation == pytest.approx(1.0)
    assert dep.weight([1, 5]) * [1, 5] == pytest.approx(dep.effective_dims / 3 * np.ones(2))
    assert INDEPENDENT.weight([1, 8]).tolist() == [1.0, 1.0]


def test_too_few_residuals_are_refused():
    with pytest.raises(ValueError, match="residual_dependence: 1 residual rows; at least 2"):
        residual_dependence(np.zeros((1, 3)), np.zeros(1))


def _two_grasps(d: int, k: int) -> ModelConfig:
    """Appearance-only model of one object that affords both grasps."""
    return ModelConfig(n_grasps=2, n_objects=1, cells=((0, 0), (1, 0)), n_dims=d, n_inputs=d,
                       features="visual", n_components=k)  # fmt: skip


def test_cell_residuals_pick_the_nearest_component():
    cfg = _two_grasps(2, 2)
    params = {
        "weights": jnp.asarray([[0.5, 0.5], [0.9, 0.1]]),
        "loc": jnp.asarray([[[-2.0, 0.0], [2.0, 0.0]], [[0.0, 3.0], [0.0, -3.0]]]),
        "scale": jnp.asarray([[[1.0, 0.5], [0.5, 1.0]], [[2.0, 1.0], [1.0, 1.0]]]),
    }
    v = jnp.asarray([[-1.5, 0.2], [2.2, -0.4], [0.5, -2.0]])
    cell = jnp.asarray([0, 0, 1])
    got = np.asarray(cell_residuals(cfg, params, v, cell))
    want = [[(-1.5 + 2) / 1.0, 0.2 / 0.5], [(2.2 - 2) / 0.5, -0.4 / 1.0], [0.5 / 1.0, 1.0 / 1.0]]
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_recognition_scales_the_frames_evidence_not_the_prior():
    cfg = _two_grasps(1, 1)
    draws = {
        "pi": jnp.asarray([[[0.2, 0.8]]]),
        "rho": jnp.asarray([[1.0]]),
        "weights": jnp.ones((1, 2, 1)),
        "loc": jnp.asarray([[[[-1.0]], [[1.0]]]]),
        "scale": jnp.ones((1, 2, 1, 1)),
    }
    frames = np.array([-0.3, -0.6, -0.1])
    v = jnp.asarray(frames)[None, :, None]
    mask = jnp.ones((1, 3), bool)
    w = 0.25
    lp = grasp_log_posterior(cfg, draws, v, mask, jnp.asarray([0]), weight=jnp.asarray([w]))
    ll = np.array([stats.norm(m, 1).logpdf(frames).sum() for m in (-1.0, 1.0)])
    ref = np.log([0.2, 0.8]) + w * ll
    np.testing.assert_allclose(np.asarray(lp)[0, 0], ref - np.logaddexp(*ref), atol=1e-5)
    # Three copies of one frame, weighed by their dependence, say what one frame says.
    copies = jnp.full((1, 3, 1), -0.3)
    weight = Dependence(1.0, 1.0, 1).weight([3])
    a = grasp_log_posterior(cfg, draws, copies, mask, jnp.asarray([0]), weight=jnp.asarray(weight))
    b = grasp_log_posterior(cfg, draws, copies[:, :1], mask[:, :1], jnp.asarray([0]))
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-5)


def test_unknown_evidence_rule_is_refused():
    with pytest.raises(
        ValueError, match=r"evidence must be one of \('dependent', 'naive'\), not 'x'"
    ):
        FitConfig().replace(evidence="x")
