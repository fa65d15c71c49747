"""A map error shared across joints (`map_error_rank`), recovered from
self-observation. Planted: a map that is the identity, whose error on every
frame is a per-joint noise plus one direction common to all joints, the
way a map errs on many joints at once when it misreads a hand's closure."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from synthetic import tiny_data

from mirror_neurons.inference.settings import InferenceSettings
from mirror_neurons.inference.svi import fit_svi
from mirror_neurons.model.config import ModelConfig

J = 15
NOISE = 0.1
#: The shared direction: every joint, more on the last ones (length 0.6).
SHARED = 0.6 * np.linspace(0.5, 1.5, J) / np.linalg.norm(np.linspace(0.5, 1.5, J))


def _fit(rank: int, rng):
    m = rng.normal(size=(600, J))
    errors = NOISE * rng.standard_normal(m.shape) + rng.standard_normal((len(m), 1)) * SHARED
    cfg = ModelConfig(
        n_grasps=2, n_objects=1, cells=((0, 0), (1, 0)), n_dims=J, n_inputs=J,
        n_components=1, map_error_rank=rank,
    )  # fmt: skip
    demos = tiny_data(rng, cfg)  # a few labelled frames: the mixtures have data
    data = demos._replace(
        self_v=jnp.asarray(m, jnp.float32),
        self_m=jnp.asarray(m + errors, jnp.float32),
        seq_object=jnp.zeros_like(demos.seq_object),
        demo_cell=demos.demo_cell % 2,
        seq_grasp=demos.seq_grasp % 2,
    )
    draws, _ = fit_svi(
        jax.random.PRNGKey(1), cfg, data,
        InferenceSettings(svi_steps=1500, n_draws=20, learning_rate=0.01), progress=False,
    )  # fmt: skip
    return {k: np.asarray(x).reshape(-1, *x.shape[2:]).mean(0) for k, x in draws.items()}


def test_the_shared_error_is_recovered_and_the_per_joint_noise_is_not_inflated_by_it():
    rng = np.random.default_rng(0)
    low = _fit(1, rng)
    f = low["error_factor"][:, 0]
    cosine = abs(f @ SHARED) / np.linalg.norm(f) / np.linalg.norm(SHARED)
    assert cosine > 0.97
    np.testing.assert_allclose(np.linalg.norm(f), np.linalg.norm(SHARED), rtol=0.15)
    # The shared part leaves each joint's own noise: without the factor the
    # diagonal takes it in, joint by joint (the map's own misfit in both).
    diag = _fit(0, np.random.default_rng(0))
    moved = diag["noise"] ** 2 - low["noise"] ** 2
    # Measured (2 CPUs, beside another suite): moved / SHARED**2 is 0.60-1.67
    # joint by joint, 0.99 over all of them; the single joints are noisy.
    assert np.sum(moved) / np.sum(SHARED**2) == pytest.approx(1.0, abs=0.15)
    np.testing.assert_allclose(moved, SHARED**2, rtol=0.3, atol=0.01)
