"""The visuo-motor maps (`model.vmm`): the per-joint networks, the shared map, the
frame-dependent noise and the shared error's density against numpy and scipy."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats
from synthetic import tiny_config, tiny_data, trace_model

from mirror_neurons.inference.init import initial_values
from mirror_neurons.model.joint import (
    motor_estimate,
)
from mirror_neurons.model.vmm import VMMWeights, frame_noise, shared_error_loglik, vmm_forward


def test_frame_noise_is_log_linear_near_the_data_and_bounded():
    noise = jnp.asarray([0.5, 0.2])
    w = jnp.asarray([[0.1, -0.2], [0.0, 0.3], [0.2, 0.0]])
    assert frame_noise(noise, None, jnp.ones((4, 3))) is noise  # the study's: one per joint
    v = jnp.asarray([[0.01, 0.02, -0.01], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        frame_noise(noise, w, v), noise * np.exp(np.asarray(v) @ np.asarray(w)), rtol=1e-4
    )
    far = frame_noise(noise, w, jnp.asarray([[1e3, 1e3, 1e3], [-1e3, -1e3, -1e3]]))
    np.testing.assert_allclose(far, [noise * np.exp(2.0), noise * np.exp(-2.0)], rtol=1e-5)


def test_shared_error_loglik_matches_scipy():
    rng = np.random.default_rng(14)
    r = rng.normal(size=(7, 3))
    seq = np.array([0, 0, 0, 3, 3, 5, 5])
    mask = np.array([1, 1, 0, 1, 1, 1, 1], bool)
    noise, offset = np.array([0.5, 1.0, 0.8]), np.array([0.3, 0.1, 0.9])
    ref = 0.0
    for s_id in np.unique(seq):
        rows = np.flatnonzero((seq == s_id) & mask)
        for j in range(3):
            cov = noise[j] ** 2 * np.eye(len(rows)) + offset[j] ** 2
            ref += stats.multivariate_normal(np.zeros(len(rows)), cov).logpdf(r[rows, j])
    ours = shared_error_loglik(
        jnp.asarray(r), jnp.asarray(seq), jnp.asarray(noise), jnp.asarray(offset), jnp.asarray(mask)
    )
    assert float(ours) == pytest.approx(ref, rel=1e-5)


def test_vmm_is_fifteen_independent_networks():
    rng = np.random.default_rng(4)
    w = VMMWeights(
        *(jnp.asarray(rng.normal(size=s)) for s in [(15, 5, 15), (15, 5), (15, 5), (15,)])
    )
    v = jnp.asarray(rng.normal(size=(8, 15)))
    out = vmm_forward(w, v)
    for j in (0, 7, 14):
        ref = np.tanh(np.asarray(v) @ np.asarray(w.w1[j]).T + np.asarray(w.b1[j])) @ np.asarray(
            w.w2[j]
        ) + float(w.b2[j])
        np.testing.assert_allclose(out[:, j], ref, rtol=1e-5)


def test_shared_map_sites_and_forward_match_numpy():
    cfg = dataclasses.replace(tiny_config(), map_layers=(4, 3))
    data = tiny_data(np.random.default_rng(3), cfg)
    tr = trace_model(cfg, data)
    shapes = {
        k: v["value"].shape for k, v in tr.items() if k.startswith("map") and v["type"] == "sample"
    }
    assert shapes == {
        "map0_w": (3, 4),
        "map0_b": (4,),
        "map1_w": (4, 3),
        "map1_b": (3,),
        "map2_w": (3, 15),
        "map2_b": (15,),
    }
    assert "w1" not in tr and tr["noise"]["value"].shape == (15,)
    init = initial_values(jax.random.PRNGKey(0), cfg, data)
    v = np.random.default_rng(4).normal(size=(6, 3))
    h = np.tanh(np.tanh(v @ init["map0_w"] + init["map0_b"]) @ init["map1_w"] + init["map1_b"])
    expected = h @ init["map2_w"] + init["map2_b"]
    np.testing.assert_allclose(motor_estimate(init, jnp.asarray(v)), expected, rtol=1e-5)
