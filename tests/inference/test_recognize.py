"""Recognition (`inference.recognize`) against numpy and scipy references: the prior counted
once, unknown objects marginalised, the map's noise convolved, intervals to the bit."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpyro.distributions import constraints
from scipy import special, stats
from synthetic import numpy_map, tiny_config

from mirror_neurons.inference.recognize import (
    draw_chunk,
    grasp_log_posterior,
    offset_nodes,
    pooling,
    recognition_of,
)
from mirror_neurons.model.joint import (
    ModelConfig,
    motor_estimate,
    motor_estimates,
)
from mirror_neurons.model.sites import latent_sites


@pytest.mark.parametrize("n_draws", [1, 2, 7, 200])
def test_recognition_intervals_are_numpys_quantiles_to_the_bit(n_draws):
    from mirror_neurons.inference.recognize import INTERVAL, _quantiles

    rng = np.random.default_rng(n_draws)
    probs = rng.dirichlet([0.5, 0.5], size=(n_draws, 30))
    probs[:, :3] = probs[:1, :3]  # ties across draws
    tail = (1.0 - INTERVAL) / 2.0
    qs = (0.0, tail, 0.5, 1.0 - tail, 1.0)
    for ours, theirs in zip(_quantiles(probs, qs), np.quantile(probs, qs, axis=0), strict=True):
        np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize(("n_draws", "n_grasps"), [(1, 2), (7, 3), (200, 2)])
def test_recognition_summary_against_scipy_and_numpy(n_draws, n_grasps):
    from mirror_neurons.inference.recognize import INTERVAL

    rng = np.random.default_rng(n_draws + n_grasps)
    log_probs = (rng.normal(size=(n_draws, 40, n_grasps)) * 30).astype(np.float32)
    log_probs[:, :3] = log_probs[:1, :3]  # sequences on which every draw agrees
    log_probs[:, 3] = 0.0  # exact ties between grasps: argmax takes the first
    r = recognition_of(log_probs)
    ref = special.log_softmax(log_probs.astype(np.float64), axis=2)
    np.testing.assert_allclose(r.log_draws, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.draws, np.exp(ref), rtol=1e-12, atol=1e-300)
    np.testing.assert_array_equal(r.mean, r.draws.mean(axis=0))
    tail = (1.0 - INTERVAL) / 2.0
    np.testing.assert_array_equal(r.lower, np.quantile(r.draws, tail, axis=0))
    np.testing.assert_array_equal(r.upper, np.quantile(r.draws, 1.0 - tail, axis=0))
    np.testing.assert_array_equal(r.decision, r.mean.argmax(axis=1))
    flips = (r.draws.argmax(axis=2) != r.decision[None]).mean(axis=0)
    np.testing.assert_array_equal(r.uncertain, flips > tail)
    assert r.decision[3] == 0 and not r.uncertain[:4].any()
    assert r.draws.shape == r.log_draws.shape == (n_draws, 40, n_grasps)


def test_recognition_uses_prior_once_and_marginalises_unknown_objects():
    cfg = ModelConfig(
        n_grasps=2,
        n_objects=2,
        cells=((0, 0), (1, 0), (1, 1)),
        n_dims=1,
        n_inputs=1,
        features="visual",
        n_components=1,
    )
    draws = {
        "pi": jnp.asarray([[[0.3, 0.7], [0.0 + 1e-9, 1.0 - 1e-9]]]),
        "rho": jnp.asarray([[0.5, 0.5]]),
        "weights": jnp.ones((1, 3, 1)),
        "loc": jnp.asarray([[[[-1.0]], [[1.0]], [[1.0]]]]),
        "scale": jnp.ones((1, 3, 1, 1)),
    }
    v = jnp.asarray([[[0.5], [0.2]]])
    mask = jnp.ones((1, 2), bool)
    lp = np.asarray(grasp_log_posterior(cfg, draws, v, mask, jnp.asarray([0])))[0, 0]
    ll = [stats.norm(-1, 1).logpdf([0.5, 0.2]).sum(), stats.norm(1, 1).logpdf([0.5, 0.2]).sum()]
    ref = np.log([0.3, 0.7]) + ll
    np.testing.assert_allclose(lp, ref - np.logaddexp(*ref), atol=1e-5)
    per_frame = np.asarray(grasp_log_posterior(cfg, draws, v, mask, jnp.asarray([0]), True))[0, 0]
    ref2 = 2 * np.log([0.3, 0.7]) + ll
    np.testing.assert_allclose(per_frame, ref2 - np.logaddexp(*ref2), atol=1e-5)
    # Unknown object: sum over objects of rho * pi * likelihood; object 1 has no
    # power cell, so it borrows the power mixture of object 0.
    assert pooling(cfg)[0, 1].tolist() == [0.0, -np.inf, -np.inf]
    unk = np.asarray(grasp_log_posterior(cfg, draws, v, mask, jnp.asarray([-1])))[0, 0]
    joint = np.array([[0.5 * 0.3, 0.5 * 0.7], [0.5 * 1e-9, 0.5 * (1 - 1e-9)]]) * np.exp(ll)
    ref3 = np.log(joint.sum(0) / joint.sum())
    np.testing.assert_allclose(unk, ref3, atol=1e-4)
    r = recognition_of(np.stack([lp, lp])[:, None, :])
    assert r.decision.tolist() == [int(np.argmax(lp))]


@pytest.mark.parametrize(("layers", "het"), [((), False), ((4,), False), ((4,), True)])
def test_motor_recognition_matches_a_direct_numpy_reference(layers, het):
    # 23 draws: one full chunk of the map's batched pass and a remainder.
    # A frame-dependent noise (het) excludes the shared offset.
    cfg = dataclasses.replace(
        tiny_config(k=2, din=3, h=2), map_layers=layers, shared_offset=not het, heteroscedastic=het
    )
    rng = np.random.default_rng(11)
    draws = {}
    for name, (shape, support) in latent_sites(cfg).items():
        if getattr(support, "base_constraint", support) is constraints.simplex:
            x = rng.dirichlet(np.ones(shape[-1]), size=(23, *shape[:-1]))
        elif support is constraints.positive:
            x = rng.lognormal(-0.5, 0.3, size=(23, *shape))
        else:
            x = rng.normal(size=(23, *shape))
        draws[name] = x.astype(np.float32)
    n, t = 4, 3
    v = rng.normal(size=(n, t, 3)).astype(np.float32)
    mask = np.ones((n, t), bool)
    mask[2, 1:] = False
    obj = np.array([0, 2, 1, -1])
    got = np.asarray(
        grasp_log_posterior(cfg, draws, jnp.asarray(v), jnp.asarray(mask), jnp.asarray(obj))
    )

    z = offset_nodes(15) if not het else np.zeros((1, 15))
    pool = pooling(cfg)
    ref = np.zeros((23, n, 2))
    for s in range(23):
        p = {k: np.asarray(x[s], np.float64) for k, x in draws.items()}
        flat = v.reshape(n * t, 3).astype(np.float64)
        y = numpy_map(p, flat)
        noise = p["noise"] * np.exp(2.0 * np.tanh(flat @ p["noise_w"] / 2.0)) if het else p["noise"]
        sd = np.sqrt(p["scale"] ** 2 + (noise[:, None, None] if het else noise) ** 2)
        per_node = []
        for shift in z * p.get("offset", 0.0):
            comp = stats.norm(p["loc"], sd).logpdf((y - shift)[:, None, None, :]).sum(-1)
            cells = np.logaddexp.reduce(np.log(p["weights"]) + comp, axis=-1)  # (N*T, C)
            pairs = np.logaddexp.reduce(cells[:, None, None, :] + pool, axis=-1)
            per_node.append((pairs.reshape(n, t, 2, 3) * mask[..., None, None]).sum(1))
        seq = np.logaddexp.reduce(np.stack(per_node), axis=0) - np.log(len(z))  # (N, G, O)
        joint = seq + np.log(p["pi"]).T
        for i, o in enumerate(obj):
            lp = joint[i, :, o] if o >= 0 else np.logaddexp.reduce(joint[i] + np.log(p["rho"]), 1)
            ref[s, i] = lp - np.logaddexp.reduce(lp)
    np.testing.assert_allclose(got, ref, atol=2e-4)
    # Other chunkings of the draws (one by one; three of 6 and a remainder of 5).
    for size in (1, 6):
        chunked = grasp_log_posterior(
            cfg, draws, jnp.asarray(v), jnp.asarray(mask), jnp.asarray(obj), chunk_size=size
        )
        np.testing.assert_allclose(chunked, got, rtol=1e-5, atol=1e-4)
    assert [draw_chunk(f) for f in (12, 2304, 18432, 10**7)] == [20, 20, 5, 1]
    flat = jnp.asarray(v.reshape(n * t, 3))
    np.testing.assert_allclose(
        motor_estimates(draws, flat),
        jax.vmap(lambda p: motor_estimate(p, flat))(draws),
        rtol=1e-5,
        atol=1e-5,
    )


@pytest.mark.parametrize(("extra", "sd"), [({}, 0.5), ({"demo_noise": jnp.full(15, 0.2)}, 0.2)])
def test_motor_recognition_convolves_the_map_noise(extra, sd):
    """One draw, every map output 0.3: each cell N(0, 1) per joint widened by
    the map's `noise` 0.5, or by the demonstrations' own `demo_noise` 0.2
    where the draw has it (`demo_noise="learned"`)."""
    cfg = tiny_config(k=1, din=2, h=1)
    rng = np.random.default_rng(9)
    params = {
        "pi": jnp.asarray([[0.2, 0.8], [0.5, 0.5], [0.5, 0.5]]),
        "rho": jnp.full(3, 1.0 / 3.0),
        "weights": jnp.ones((4, 1)),
        "loc": jnp.zeros((4, 1, 15)),
        "scale": jnp.ones((4, 1, 15)),
        "noise": jnp.full(15, 0.5),
        "w1": jnp.zeros((2, 1, 15)),
        "b1": jnp.zeros((1, 15)),
        "w2": jnp.zeros((1, 15)),
        "b2": jnp.full(15, 0.3),
    }
    draws = {k: x[None] for k, x in (params | extra).items()}
    v = jnp.asarray(rng.normal(size=(1, 3, 2)), jnp.float32)
    lp = grasp_log_posterior(
        cfg, draws, v, jnp.ones((1, 3), bool), jnp.asarray([0]), normalise=False
    )
    frame = stats.norm(0, np.sqrt(1 + sd**2)).logpdf(0.3) * 15
    np.testing.assert_allclose(lp[0, 0], np.log([0.2, 0.8]) + 3 * frame, rtol=1e-5)
