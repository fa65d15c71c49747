"""SVI (`inference.svi`) recovers planted truth: the number of modes, a map, a
frame-dependent noise; several starts at once, the first the single-start fit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from synthetic import CELLS, map_data, random_vmm, visual_data

from mirror_neurons.inference.settings import FitConfig, InferenceSettings
from mirror_neurons.inference.svi import fit_svi
from mirror_neurons.model.joint import (
    ModelConfig,
    motor_estimate,
    motor_estimates,
)
from mirror_neurons.model.mixture import (
    count_modes,
)
from mirror_neurons.model.vmm import VMMWeights, frame_noise, vmm_forward


def test_recovers_planted_numbers_of_modes():
    rng = np.random.default_rng(5)
    planted = {(0, 0): 1, (1, 1): 2, (0, 2): 3, (1, 2): 2}
    cfg, data = visual_data(rng, planted, n_seq=40, t=6)
    draws, _ = fit_svi(
        jax.random.PRNGKey(0),
        cfg,
        data,
        InferenceSettings(svi_steps=3000, n_draws=100),
        progress=False,
    )
    n_modes = np.median(count_modes(draws["weights"][0], draws["loc"][0], draws["scale"][0]), 0)
    assert dict(zip(cfg.cells, n_modes.tolist(), strict=True)) == planted


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (10 min 36 s on 18 December 2026 with it; this test about 23 s of a core).
@pytest.mark.slow
def test_svi_starts_run_at_once_and_the_first_is_the_single_start_fit():
    rng = np.random.default_rng(15)
    cfg, data = visual_data(rng, {(0, 0): 1, (1, 1): 2, (0, 2): 2, (1, 2): 1}, n_seq=12, t=4)
    one_draws, one = fit_svi(
        jax.random.PRNGKey(4),
        cfg,
        data,
        InferenceSettings(svi_steps=500, n_draws=2),
        progress=False,
    )
    draws, many = fit_svi(
        jax.random.PRNGKey(4),
        cfg,
        data,
        InferenceSettings(svi_steps=500, n_draws=6, svi_starts=3),
        progress=False,
    )
    assert draws["loc"].shape[:2] == (3, 2) and one_draws["loc"].shape[:2] == (1, 2)
    assert many["starts"] == 3 and len(many["loss_per_frame_by_start"]) == 3
    # Start 0 keeps the fit's keys: vectorised with others, it is the same fit.
    assert many["loss_per_frame_by_start"][0] == pytest.approx(one["loss_per_frame"], rel=1e-5)
    for name, x in one_draws.items():
        np.testing.assert_allclose(draws[name][0], x[0], rtol=1e-4, atol=1e-5)
    # The others start elsewhere.
    assert len(set(np.round(many["loss_per_frame_by_start"], 6))) == 3
    assert not np.allclose(draws["loc"][1], draws["loc"][2])
    # Merged, the chains interleave: the first three draws come from every start.
    from mirror_neurons.inference.fitted import FittedModel

    nothing = dict(config=None, labels=None, pipeline=None, whiten=None, motor=None)
    flat = FittedModel(model_config=cfg, draws=draws, diagnostics=many, **nothing).flat_draws()
    np.testing.assert_array_equal(flat["loc"][:3], draws["loc"][:, 0])
    np.testing.assert_array_equal(flat["loc"][3:], draws["loc"][:, 1])
    # Kept on the device, the first k of the same order; made again when replaced.
    fitted = FittedModel(model_config=cfg, draws=draws, diagnostics=many, **nothing)
    on_device = fitted.device_draws(4)
    assert isinstance(on_device["loc"], jax.Array)
    np.testing.assert_array_equal(on_device["loc"], flat["loc"][:4])
    assert fitted.device_draws(4) is on_device
    fitted.draws = dict(draws, loc=draws["loc"] + 1.0)
    np.testing.assert_array_equal(fitted.device_draws(4)["loc"], flat["loc"][:4] + 1.0)
    assert len(fitted.device_draws()["loc"]) == len(flat["loc"])
    with pytest.raises(ValueError, match=r"svi_starts must be >= 1 and divide n_draws \(200\)"):
        FitConfig().replace(svi_starts=3)


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (11 min 15 s on 18 December 2026 with it; this test 40-50 s of a core).
@pytest.mark.slow
def test_recovers_a_known_map():
    """Ground truth from a known 15-5-1 network: the fitted map predicts
    held-out frames at about the noise level, and learns that noise."""
    rng = np.random.default_rng(8)
    true = random_vmm(rng)
    v = rng.normal(size=(1500, 15))
    m = np.asarray(vmm_forward(true, jnp.asarray(v))) + 0.1 * rng.normal(size=(1500, 15))
    cfg = ModelConfig(n_grasps=2, n_objects=3, cells=CELLS, n_dims=15, n_inputs=15)
    data = map_data(v, m)
    draws, _ = fit_svi(
        jax.random.PRNGKey(2),
        cfg,
        data,
        InferenceSettings(svi_steps=4000, n_draws=50, learning_rate=0.01),
        progress=False,
    )
    d = {k: jnp.asarray(x[0]) for k, x in draws.items()}
    w = VMMWeights(
        jnp.transpose(d["w1"], (0, 3, 2, 1)),
        jnp.swapaxes(d["b1"], 1, 2),
        jnp.swapaxes(d["w2"], 1, 2),
        d["b2"],
    )
    pred = np.asarray(jax.vmap(lambda ww: vmm_forward(ww, jnp.asarray(v[1200:])))(w)).mean(0)
    rmse = np.sqrt(((pred - m[1200:]) ** 2).mean())
    # Measured over fit keys 0-4 on 2 cores of an AMD EPYC (jax 0.12.1): the
    # held-out RMSE 0.111-0.118 against the planted noise's 0.1 (its own
    # sampling sd over 4,500 values is 0.001), the learned noise's median
    # 0.108-0.110 and its largest joint 0.116-0.175 (keys 2 and 4: a joint's
    # network settles in a worse optimum). Each bound is the extreme plus
    # the keys' spread.
    assert m[1200:].std() > 0.6  # the targets' spread is about 1
    assert rmse < 0.125
    noise = np.asarray(d["noise"].mean(0))
    assert 0.1 < np.median(noise) < 0.112  # per-joint noise is learned ...
    assert noise.max() < 0.19  # ... above the planted noise by the map's own error


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (11 min 15 s on 18 December 2026 with it; this test 40-50 s of a core).
@pytest.mark.slow
def test_recovers_a_frame_dependent_noise():
    """Ground truth: a known map whose noise grows with the first visual
    feature, on every joint (sd 0.1 exp(0.6 v_0)). The heteroscedastic map
    learns that slope and no other, and on held-out frames its standardised
    errors have nearly unit spread from the quietest to the noisiest frames
    (within 0.2: on the quietest the map's own error adds a floor that a
    log-linear noise does not have), where one noise per joint is too wide
    by more than 1.6 at one end and too narrow by 1.4 at the other."""
    rng = np.random.default_rng(12)
    true = random_vmm(rng)
    v = rng.normal(size=(3000, 15))
    sd = 0.1 * np.exp(0.6 * v[:, :1])
    m = np.asarray(vmm_forward(true, jnp.asarray(v))) + sd * rng.normal(size=(3000, 15))
    cfg = ModelConfig(
        n_grasps=2, n_objects=3, cells=CELLS, n_dims=15, n_inputs=15, heteroscedastic=True
    )
    draws, _ = fit_svi(
        jax.random.PRNGKey(3),
        cfg,
        map_data(v, m),
        InferenceSettings(svi_steps=4000, n_draws=50, learning_rate=0.01),
        progress=False,
    )
    d = {k: jnp.asarray(x[0]) for k, x in draws.items()}
    w = np.asarray(d["noise_w"]).mean(0)  # (inputs, joints)
    # The map's own error, added to the planted noise, flattens the slope a little.
    assert 0.4 < np.median(w[0]) < 0.7, w[0]
    assert np.median(np.abs(w[1:])) < 0.05 and np.abs(w[1:]).max() < 0.25
    held = jnp.asarray(v[1204:])
    pred = np.asarray(motor_estimates(d, held)).mean(0)
    noise = np.asarray(jax.vmap(lambda n, nw: frame_noise(n, nw, held))(d["noise"], d["noise_w"]))
    z = (m[1204:] - pred) / noise.mean(0)
    z_plain = (m[1204:] - pred) / (m[1204:] - pred).std(axis=0)
    quartile = np.digitize(v[1204:, 0], np.quantile(v[1204:, 0], [0.25, 0.5, 0.75]))
    spread = [z[quartile == q].std() for q in range(4)]
    plain = [z_plain[quartile == q].std() for q in range(4)]
    assert max(abs(x - 1.0) for x in spread) < 0.2, spread
    assert plain[0] < 0.6 and plain[3] > 1.4, plain


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (11 min 15 s on 18 December 2026 with it; this test about 20 s of a core).
@pytest.mark.slow
def test_recovers_a_known_shared_map_from_subsamples():
    """A planted 15-16-15 tanh network, fitted with 256 of 1,200 frames per step."""
    rng = np.random.default_rng(9)
    w1, b1 = rng.normal(size=(15, 16)) / np.sqrt(15), rng.normal(size=16) * 0.3
    w2, b2 = rng.normal(size=(16, 15)) / 2.0, rng.normal(size=15) * 0.3
    v = rng.normal(size=(1500, 15))
    m = np.tanh(v @ w1 + b1) @ w2 + b2 + 0.1 * rng.normal(size=(1500, 15))
    cfg = ModelConfig(n_grasps=2, n_objects=3, cells=CELLS, n_dims=15, n_inputs=15,
                      map_layers=(16,), self_batch=256)  # fmt: skip
    data = map_data(v, m)
    draws, _ = fit_svi(jax.random.PRNGKey(3), cfg, data,
                       InferenceSettings(svi_steps=4000, n_draws=50), progress=False)  # fmt: skip
    d = {k: jnp.asarray(x[0]) for k, x in draws.items()}
    pred = np.asarray(jax.vmap(lambda p: motor_estimate(p, jnp.asarray(v[1200:])))(d)).mean(0)
    rmse = np.sqrt(((pred - m[1200:]) ** 2).mean())
    # Measured over fit keys 0-4 (as above): the held-out RMSE 0.111-0.113
    # against the planted noise's 0.1, the learned noise's median
    # 0.108-0.110; each bound the extreme plus a few times the keys' spread.
    assert m[1200:].std() > 0.6
    assert rmse < 0.118
    assert 0.1 < np.median(np.asarray(d["noise"].mean(0))) < 0.112
