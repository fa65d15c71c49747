"""The joint model: shapes, gradients, coupling, and recovery of known truth."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpyro import handlers
from numpyro.distributions import constraints
from numpyro.infer import Trace_ELBO
from numpyro.infer.util import log_density
from scipy import special, stats

from mirror_neurons.inference.affordance import affordance_posterior, beta_interval
from mirror_neurons.inference.guide import mean_field_guide
from mirror_neurons.inference.init import initial_values, pad_self_observation
from mirror_neurons.inference.recognize import (
    draw_chunk,
    grasp_log_posterior,
    offset_nodes,
    pooling,
    summarise,
)
from mirror_neurons.inference.settings import FitConfig, InferenceSettings
from mirror_neurons.inference.svi import fit_svi
from mirror_neurons.model.joint import (
    HierarchicalDirichlet,
    ModelConfig,
    ModelData,
    grasp_model,
    motor_estimate,
    motor_estimates,
)
from mirror_neurons.model.mixture import (
    cell_logpdf,
    count_modes,
    mixture_logpdf,
)
from mirror_neurons.model.sites import latent_sites
from mirror_neurons.model.vmm import VMMWeights, frame_noise, shared_error_loglik, vmm_forward

CELLS = ((0, 0), (0, 2), (1, 1), (1, 2))  # power: large, box; precision: small, box


def tiny_config(features="motor", k=3, d=4, din=3, h=2):
    return ModelConfig(
        n_grasps=2,
        n_objects=3,
        cells=CELLS,
        n_dims=d if features == "visual" else 15,
        n_inputs=din,
        features=features,
        n_components=k,
        n_hidden=h,
    )


def tiny_data(rng, config, nb=7, s=5, t=3, glove=True):
    f = s * t
    din = config.n_inputs
    d = config.n_dims
    cell = np.repeat(rng.integers(0, config.n_cells, s), t)
    g = np.array([config.cells[c][0] for c in cell[::t]])
    o = np.array([config.cells[c][1] for c in cell[::t]])
    return ModelData(
        self_v=jnp.asarray(rng.normal(size=(nb, din)), jnp.float32),
        self_m=jnp.asarray(rng.normal(size=(nb, 15)), jnp.float32),
        seq_grasp=jnp.asarray(g),
        seq_object=jnp.asarray(o),
        demo_v=jnp.asarray(
            rng.normal(size=(f, din if config.features == "motor" else d)), jnp.float32
        ),
        demo_m=jnp.asarray(rng.normal(size=(f, 15)), jnp.float32),
        demo_cell=jnp.asarray(cell),
        demo_glove=jnp.full(f, glove),
        demo_seen=jnp.ones(f, bool),
    )


def _trace(cfg, data):
    """The model's trace, taken abstractly (no op-by-op compilation)."""
    out = {}

    def run():
        tr = handlers.trace(handlers.seed(grasp_model, 0)).get_trace(cfg, data)
        out.update(tr)
        return 0

    jax.eval_shape(run)
    return out


def test_trace_shapes_of_every_site():
    cfg = tiny_config()
    data = tiny_data(np.random.default_rng(0), cfg)
    tr = _trace(cfg, data)
    shapes = {k: v["value"].shape for k, v in tr.items() if v["type"] == "sample"}
    assert shapes == {
        "pi": (3, 2),
        "rho": (3,),
        "weights": (4, 3),
        "loc": (4, 3, 15),
        "scale": (4, 3, 15),
        "noise": (15,),
        "b2": (15,),
        "b1": (2, 15),
        "w2": (2, 15),
        "w1": (3, 2, 15),
        "object": (5,),
        "grasp": (5,),
        "demo_motor": (15, 15),
        # factors: the map on self-observation and on gloved demonstrations (one
        # term each, sequences sharing errors), and the no-glove coupling per frame
        "self_motor": (0,),
        "demo_map_glove": (0,),
        "demo_map": (15, 0),
    }
    assert tr["demo_map"]["fn"].batch_shape == (15,)
    assert tr["self_motor"]["fn"].batch_shape == ()
    shared = dataclasses.replace(cfg, shared_offset=True)
    assert _trace(shared, tiny_data(np.random.default_rng(0), shared))["offset"]["value"].shape == (
        15,
    )
    het = dataclasses.replace(cfg, heteroscedastic=True)
    assert _trace(het, tiny_data(np.random.default_rng(0), het))["noise_w"]["value"].shape == (
        3,
        15,
    )
    with pytest.raises(ValueError, match=r"needs no shared offset \(shared_offset\)"):
        dataclasses.replace(het, shared_offset=True)
    vis = tiny_config("visual")
    tr = _trace(vis, tiny_data(np.random.default_rng(0), vis))
    assert tr["visual"]["value"].shape == (15, 4)
    assert "w1" not in tr and "self_motor" not in tr  # no map in the appearance-only model


@pytest.mark.parametrize(
    ("features", "layers", "shared", "het"),
    [
        ("visual", (), False, False),
        ("motor", (), False, False),
        ("motor", (), True, False),
        ("motor", (4,), True, False),
        ("motor", (4,), False, True),
    ],
)
def test_guide_and_start_cover_every_latent_site(features, layers, shared, het):
    cfg = dataclasses.replace(
        tiny_config(features), map_layers=layers, shared_offset=shared, heteroscedastic=het
    )
    data = tiny_data(np.random.default_rng(2), cfg)
    tr = _trace(cfg, data)
    latent = {
        k: v["value"].shape for k, v in tr.items() if v["type"] == "sample" and not v["is_observed"]
    }
    assert {k: shape for k, (shape, _) in latent_sites(cfg).items()} == latent
    init = initial_values(jax.random.PRNGKey(0), cfg, data)
    assert {k: np.shape(x) for k, x in init.items()} == latent


def test_elbo_gradient_is_finite():
    cfg = tiny_config()
    data = tiny_data(np.random.default_rng(1), cfg, glove=False)
    init = initial_values(jax.random.PRNGKey(0), cfg, data)
    guide = mean_field_guide(cfg)
    params = {}
    params = jax.jit(
        lambda: {
            k: v["value"]
            for k, v in _trace_guide(guide, cfg, data, init).items()
            if v["type"] == "param"
        }
    )()

    def loss(p):
        return Trace_ELBO().loss(jax.random.PRNGKey(2), p, grasp_model, guide, cfg, data, init)

    value, grad = jax.jit(jax.value_and_grad(loss))(params)
    assert np.isfinite(value)
    assert all(np.isfinite(np.asarray(g)).all() for g in jax.tree.leaves(grad))


@pytest.mark.parametrize(("layers", "shared", "het"), [((), False, True), ((4,), True, False)])
def test_guide_density_is_each_sites_transformed_normal(layers, shared, het):
    """The flat guide's log q (auxiliary normal plus the Jacobians of the sites'
    Delta) equals the sum over sites of numpyro's own TransformedDistribution
    of each site's slice, and `sample_guide` unpacks in the guide's order."""
    from numpyro.distributions import Normal, TransformedDistribution
    from numpyro.distributions.transforms import biject_to

    from mirror_neurons.inference.guide import sample_guide

    cfg = dataclasses.replace(
        tiny_config(), map_layers=layers, shared_offset=shared, heteroscedastic=het
    )
    data = tiny_data(np.random.default_rng(4), cfg)
    init = initial_values(jax.random.PRNGKey(0), cfg, data)
    guide = mean_field_guide(cfg)
    start_loc = _trace_guide(guide, cfg, data, init)["latent_loc"]["value"]
    size = int(start_loc.size)
    rng = np.random.default_rng(5)
    params = {
        "latent_loc": jnp.asarray(rng.normal(size=size), jnp.float32),
        "latent_scale": jnp.asarray(rng.uniform(0.1, 0.9, size), jnp.float32),
    }
    tr = handlers.trace(handlers.seed(handlers.substitute(guide, data=params), 3)).get_trace(
        cfg, data, init
    )
    ours = sum(
        float(jnp.sum(v["fn"].log_prob(v["value"]))) for v in tr.values() if v["type"] == "sample"
    )
    reference, start = 0.0, 0
    for name, (_, support) in latent_sites(cfg).items():
        t = biject_to(support)
        x = t.inv(tr[name]["value"])
        n = x.size
        loc = params["latent_loc"][start : start + n].reshape(x.shape)
        scale = params["latent_scale"][start : start + n].reshape(x.shape)
        start += n
        q = TransformedDistribution(Normal(loc, scale).to_event(t.domain.event_dim), t)
        reference += float(jnp.sum(q.log_prob(tr[name]["value"])))
    assert start == size
    assert ours == pytest.approx(reference, rel=1e-5)
    # With no spread, a draw is the starting point, site by site.
    still = {"latent_loc": start_loc, "latent_scale": jnp.zeros(size)}
    for name, x in sample_guide(cfg, still, jax.random.PRNGKey(0), 2).items():
        np.testing.assert_allclose(x[1], init[name], rtol=1e-5, atol=1e-6)


def _trace_guide(guide, cfg, data, init):
    return handlers.trace(handlers.seed(guide, 0)).get_trace(cfg, data, init)


def _log_joint(cfg, data, values):
    return float(jax.jit(lambda v: log_density(grasp_model, (cfg, data), {}, v)[0])(values))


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
    r = summarise(log_probs)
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


def test_missing_glove_frames_couple_map_and_mixtures():
    cfg = tiny_config()
    rng = np.random.default_rng(2)
    data = tiny_data(rng, cfg, glove=False)
    values = {k: v for k, v in initial_values(jax.random.PRNGKey(1), cfg, data).items()}
    base = _log_joint(cfg, data, values)
    # A different map changes how well the no-glove frames fit the mixtures ...
    moved = dict(values, b2=values["b2"] + 0.5)
    other = data._replace(self_v=data.self_v[:0], self_m=data.self_m[:0])
    assert _log_joint(cfg, other, moved) != pytest.approx(_log_joint(cfg, other, values))
    # ... and moving a mixture mean changes how the map's outputs are scored.
    shifted = dict(values, loc=values["loc"] + 0.3)
    assert _log_joint(cfg, other, shifted) != pytest.approx(_log_joint(cfg, other, values))
    # With the glove worn, the mixtures see m itself: the map's term is separate.
    glove = data._replace(demo_glove=jnp.ones_like(data.demo_glove))
    d1 = _log_joint(cfg, glove, shifted) - _log_joint(cfg, glove, values)
    glove2 = glove._replace(demo_v=glove.demo_v + 1.0)
    d2 = _log_joint(cfg, glove2, shifted) - _log_joint(cfg, glove2, values)
    assert d1 == pytest.approx(d2, rel=1e-5)
    assert np.isfinite(base)


@pytest.mark.parametrize("per_frame", [False, True])
def test_mixture_logpdf_matches_scipy(per_frame):
    """Extra variance (the map's noise) one per dimension, or one per frame
    and dimension (a frame-dependent noise)."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(6, 3))
    w = np.array([0.2, 0.5, 0.3])
    loc = rng.normal(size=(3, 3))
    scale = rng.uniform(0.5, 2.0, size=(3, 3))
    extra = rng.uniform(0.05, 0.5, size=(6, 3)) if per_frame else np.array([0.1, 0.2, 0.3])
    rows = np.broadcast_to(extra, x.shape)
    ref = np.log(
        [
            sum(
                w[k] * stats.multivariate_normal(loc[k], np.diag(scale[k] ** 2 + e)).pdf(xi)
                for k in range(3)
            )
            for xi, e in zip(x, rows, strict=True)
        ]
    )
    ours = mixture_logpdf(
        jnp.asarray(x),
        jnp.log(w),
        jnp.asarray(loc),
        jnp.asarray(scale),
        jnp.asarray(extra[:, None, :] if per_frame else extra),
    )
    np.testing.assert_allclose(ours, ref, rtol=1e-5)
    cells = cell_logpdf(
        jnp.asarray(x),
        jnp.log(w)[None].repeat(2, 0),
        jnp.asarray(loc)[None].repeat(2, 0),
        jnp.asarray(scale)[None].repeat(2, 0),
        jnp.asarray(extra),
    )
    np.testing.assert_allclose(cells[:, 1], ref, rtol=1e-5)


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


def test_frame_dependent_noise_enters_every_map_term():
    """With `heteroscedastic`, the log joint's map terms are, frame by frame,
    normal densities (glove) and mixtures widened by that frame's noise
    (no glove), computed here directly with scipy."""
    cfg = dataclasses.replace(tiny_config(k=2), heteroscedastic=True)
    rng = np.random.default_rng(21)
    data = tiny_data(rng, cfg)
    glove = np.arange(15) % 3 == 0
    data = data._replace(demo_glove=jnp.asarray(glove))
    values = initial_values(jax.random.PRNGKey(3), cfg, data)
    values["noise_w"] = jnp.asarray(rng.normal(size=(3, 15)) * 0.4, jnp.float32)
    values["scale"] = jnp.asarray(rng.uniform(0.3, 1.0, size=(4, 2, 15)), jnp.float32)
    p = {k: np.asarray(x, np.float64) for k, x in values.items()}

    def noise(v):
        return p["noise"] * np.exp(2.0 * np.tanh(np.asarray(v, np.float64) @ p["noise_w"] / 2.0))

    def map_of(v):
        return _numpy_map(p, np.asarray(v, np.float64))

    sv, sm = np.asarray(data.self_v), np.asarray(data.self_m)
    dv, dm, cell = np.asarray(data.demo_v), np.asarray(data.demo_m), np.asarray(data.demo_cell)
    y, nd = map_of(dv), noise(dv)
    mixtures = 0.0
    for f in np.flatnonzero(~glove):
        sd = np.sqrt(p["scale"][cell[f]] ** 2 + nd[f] ** 2)  # (K, J)
        comp = stats.norm(p["loc"][cell[f]], sd).logpdf(y[f]).sum(-1)
        mixtures += np.logaddexp.reduce(np.log(p["weights"][cell[f]]) + comp)
    tr = handlers.trace(handlers.substitute(handlers.seed(grasp_model, 0), data=values)).get_trace(
        cfg, data
    )

    def term(name):
        return float(jnp.sum(tr[name]["fn"].log_prob(tr[name]["value"])))

    own = stats.norm(0.0, noise(sv)).logpdf(sm - map_of(sv)).sum()
    assert term("self_motor") == pytest.approx(own, rel=1e-5)
    gloved = stats.norm(0.0, nd[glove]).logpdf(dm[glove] - y[glove]).sum()
    assert term("demo_map_glove") == pytest.approx(gloved, rel=1e-5)
    assert term("demo_map") == pytest.approx(mixtures, rel=1e-5)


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


def _visual_data(rng, cells_modes, n_seq=60, t=4, d=2, pi=None):
    """Sequences whose frames come from planted mixtures with known modes."""
    # Planted modes at least 4 units apart (noise 0.3): unambiguously distinct.
    ring = 4.0 * np.stack([np.cos(np.arange(6)), np.sin(np.arange(6))], 1)[:, :d]
    centres = {c: ring[rng.permutation(6)[:m]] for c, m in cells_modes.items()}
    cfg_cells = tuple(sorted(cells_modes))
    seqs = []
    for o in range(3):
        p = pi[o] if pi is not None else None
        for _ in range(n_seq):
            options = [c for c in cfg_cells if c[1] == o]
            if p is not None:
                g = rng.choice(2, p=p)
                c = (g, o) if (g, o) in cells_modes else options[0]
            else:
                c = options[rng.integers(len(options))]
            seqs.append(c)
    v, cell = [], []
    for c in seqs:
        k = rng.integers(len(centres[c]), size=t)
        v.append(centres[c][k] + 0.3 * rng.normal(size=(t, d)))
        cell += [cfg_cells.index(c)] * t
    f = len(cell)
    data = ModelData(
        self_v=jnp.zeros((0, d)),
        self_m=jnp.zeros((0, 15)),
        seq_grasp=jnp.asarray([c[0] for c in seqs]),
        seq_object=jnp.asarray([c[1] for c in seqs]),
        demo_v=jnp.asarray(np.concatenate(v), jnp.float32),
        demo_m=jnp.zeros((f, 15)),
        demo_cell=jnp.asarray(cell),
        demo_glove=jnp.zeros(f, bool),
        demo_seen=jnp.ones(f, bool),
    )
    cfg = ModelConfig(
        n_grasps=2,
        n_objects=3,
        cells=cfg_cells,
        n_dims=d,
        n_inputs=d,
        features="visual",
        n_components=5,
        mode_concentration=0.5,
    )
    return cfg, data


def test_recovers_planted_numbers_of_modes():
    rng = np.random.default_rng(5)
    planted = {(0, 0): 1, (1, 1): 2, (0, 2): 3, (1, 2): 2}
    cfg, data = _visual_data(rng, planted, n_seq=40, t=6)
    draws, _ = fit_svi(
        jax.random.PRNGKey(0),
        cfg,
        data,
        InferenceSettings(svi_steps=3000, n_draws=100),
        progress=False,
    )
    n_modes = np.median(count_modes(draws["weights"][0], draws["loc"][0], draws["scale"][0]), 0)
    assert dict(zip(cfg.cells, n_modes.tolist(), strict=True)) == planted


def test_svi_starts_run_at_once_and_the_first_is_the_single_start_fit():
    rng = np.random.default_rng(15)
    cfg, data = _visual_data(rng, {(0, 0): 1, (1, 1): 2, (0, 2): 2, (1, 2): 1}, n_seq=12, t=4)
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

    flat = FittedModel(None, cfg, None, None, None, None, draws, many).flat_draws()
    np.testing.assert_array_equal(flat["loc"][:3], draws["loc"][:, 0])
    np.testing.assert_array_equal(flat["loc"][3:], draws["loc"][:, 1])
    # Kept on the device, the first k of the same order; made again when replaced.
    fitted = FittedModel(None, cfg, None, None, None, None, draws, many)
    on_device = fitted.device_draws(4)
    assert isinstance(on_device["loc"], jax.Array)
    np.testing.assert_array_equal(on_device["loc"], flat["loc"][:4])
    assert fitted.device_draws(4) is on_device
    fitted.draws = dict(draws, loc=draws["loc"] + 1.0)
    np.testing.assert_array_equal(fitted.device_draws(4)["loc"], flat["loc"][:4] + 1.0)
    assert len(fitted.device_draws()["loc"]) == len(flat["loc"])
    with pytest.raises(ValueError, match=r"svi_starts must be >= 1 and divide n_draws \(200\)"):
        FitConfig().replace(svi_starts=3)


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
    cfg, data = _visual_data(rng, planted, n_seq=5, t=2, pi=truth)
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


def test_affordance_and_object_draws_are_their_exact_posteriors():
    """With the labels observed, pi and rho have exact posteriors (pi a
    mixture of Dirichlets over its concentration, rho a Dirichlet); SVI's
    draws are those (scipy's Beta marginals), not the guide's Gaussian on
    the simplex, with a trial's two cameras counted once."""
    rng = np.random.default_rng(11)
    planted = {(0, 0): 1, (1, 1): 1, (0, 2): 1, (1, 2): 1}
    truth = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])  # like the spheres and the box
    cfg, data = _visual_data(rng, planted, n_seq=6, t=2, pi=truth)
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


def _map_data(v, m, n_train=1200):
    """Frames of a planted map: the first `n_train` as self-observation, four
    gloved demonstration frames (one per cell) to complete the model."""
    return ModelData(
        self_v=jnp.asarray(v[:n_train], jnp.float32),
        self_m=jnp.asarray(m[:n_train], jnp.float32),
        seq_grasp=jnp.asarray([0, 0, 1, 1]),
        seq_object=jnp.asarray([0, 2, 1, 2]),
        demo_v=jnp.asarray(v[n_train : n_train + 4], jnp.float32),
        demo_m=jnp.asarray(m[n_train : n_train + 4], jnp.float32),
        demo_cell=jnp.asarray([0, 1, 2, 3]),
        demo_glove=jnp.ones(4, bool),
        demo_seen=jnp.ones(4, bool),
    )


def _random_vmm(rng) -> VMMWeights:
    """A random 15-5-1 network per joint, 15 joints, to plant as ground truth."""
    return VMMWeights(
        jnp.asarray(rng.normal(size=(15, 5, 15)) / np.sqrt(15)),
        jnp.asarray(rng.normal(size=(15, 5)) * 0.3),
        jnp.asarray(rng.normal(size=(15, 5))),
        jnp.asarray(rng.normal(size=15) * 0.3),
    )


def test_recovers_a_known_map():
    """Ground truth from a known 15-5-1 network: the fitted map predicts
    held-out frames at about the noise level, and learns that noise."""
    rng = np.random.default_rng(8)
    true = _random_vmm(rng)
    v = rng.normal(size=(1500, 15))
    m = np.asarray(vmm_forward(true, jnp.asarray(v))) + 0.1 * rng.normal(size=(1500, 15))
    cfg = ModelConfig(n_grasps=2, n_objects=3, cells=CELLS, n_dims=15, n_inputs=15)
    data = _map_data(v, m)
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
    assert rmse < 0.2  # noise 0.1; the targets' spread is about 1
    assert m[1200:].std() > 0.6
    noise = np.asarray(d["noise"].mean(0))
    assert abs(np.median(noise) - 0.1) < 0.02  # per-joint noise is learned ...
    assert noise.max() < 0.2  # ... though a joint's network can settle in a worse optimum


def test_recovers_a_frame_dependent_noise():
    """Ground truth: a known map whose noise grows with the first visual
    feature, on every joint (sd 0.1 exp(0.6 v_0)). The heteroscedastic map
    learns that slope and no other, and on held-out frames its standardised
    errors have nearly unit spread from the quietest to the noisiest frames
    (within 0.2: on the quietest the map's own error adds a floor that a
    log-linear noise does not have), where one noise per joint is too wide
    by more than 1.6 at one end and too narrow by 1.4 at the other."""
    rng = np.random.default_rng(12)
    true = _random_vmm(rng)
    v = rng.normal(size=(3000, 15))
    sd = 0.1 * np.exp(0.6 * v[:, :1])
    m = np.asarray(vmm_forward(true, jnp.asarray(v))) + sd * rng.normal(size=(3000, 15))
    cfg = ModelConfig(
        n_grasps=2, n_objects=3, cells=CELLS, n_dims=15, n_inputs=15, heteroscedastic=True
    )
    draws, _ = fit_svi(
        jax.random.PRNGKey(3),
        cfg,
        _map_data(v, m),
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
    r = summarise(np.stack([lp, lp])[:, None, :])
    assert r.decision.tolist() == [int(np.argmax(lp))]


def _numpy_map(p: dict, v: np.ndarray) -> np.ndarray:
    """The map of one draw, in numpy: per-joint networks or the shared one."""
    if "map0_w" in p:
        n = sum(1 for k in p if k.startswith("map") and k.endswith("_w"))
        h = v
        for i in range(n):
            h = h @ p[f"map{i}_w"] + p[f"map{i}_b"]
            h = np.tanh(h) if i < n - 1 else h
        return h
    hidden = np.tanh(np.einsum("nd,dhj->nhj", v, p["w1"]) + p["b1"])  # w1 (Din, H, J)
    return np.sum(hidden * p["w2"], axis=1) + p["b2"]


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
        y = _numpy_map(p, flat)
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


def test_motor_recognition_convolves_the_map_noise():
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
    draws = {k: x[None] for k, x in params.items()}
    v = jnp.asarray(rng.normal(size=(1, 3, 2)), jnp.float32)
    lp = grasp_log_posterior(
        cfg, draws, v, jnp.ones((1, 3), bool), jnp.asarray([0]), normalise=False
    )
    # Every frame's map output is 0.3 on all 15 joints; each cell is N(0, 1)
    # per joint, widened by the map's noise 0.5.
    frame = stats.norm(0, np.sqrt(1 + 0.25)).logpdf(0.3) * 15
    np.testing.assert_allclose(lp[0, 0], np.log([0.2, 0.8]) + 3 * frame, rtol=1e-5)


def test_shared_map_sites_and_forward_match_numpy():
    cfg = dataclasses.replace(tiny_config(), map_layers=(4, 3))
    data = tiny_data(np.random.default_rng(3), cfg)
    tr = _trace(cfg, data)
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


def test_self_observation_subsample_is_scaled_to_every_frame():
    cfg = dataclasses.replace(tiny_config(), self_batch=3)
    data = tiny_data(np.random.default_rng(5), cfg, nb=12)
    site = _trace(cfg, data)["self_motor"]
    assert site["fn"].batch_shape == (3,) and site["scale"] == pytest.approx(12 / 3)
    # Averaged over subsamples, the scaled term is the full self-observation density.
    init = initial_values(jax.random.PRNGKey(1), cfg, data)
    full = dataclasses.replace(cfg, self_batch=None)

    def self_term(c, seed):
        tr = handlers.trace(handlers.seed(handlers.substitute(grasp_model, init), seed)).get_trace(
            c, data
        )
        s = tr["self_motor"]
        return jnp.sum(s["fn"].log_prob(s["value"])) * (s["scale"] or 1.0)

    exact = float(jax.jit(lambda: self_term(full, 0))())
    estimates = jax.jit(jax.vmap(lambda k: self_term(cfg, k)))(
        jax.random.split(jax.random.PRNGKey(2), 400)
    )
    assert float(estimates.mean()) == pytest.approx(exact, rel=0.02)
    assert float(estimates.std()) > 0  # it is a subsample, not the whole
    # Padded to a bucket (so that similar sizes share one compiled program),
    # the padding counts zero and the estimate stays unbiased.
    padded = jax.tree.map(jnp.asarray, pad_self_observation(cfg, data, bucket=16))
    assert padded.self_v.shape[0] == 16 and int(padded.self_valid.sum()) == 12
    assert pad_self_observation(full, data, bucket=16) is data  # no subsample: as is

    def padded_term(seed):
        tr = handlers.trace(handlers.seed(handlers.substitute(grasp_model, init), seed)).get_trace(
            cfg, padded
        )
        return jnp.sum(tr["self_motor"]["fn"].log_prob(tr["self_motor"]["value"])) * (16 / 3)

    padded_estimates = jax.jit(jax.vmap(padded_term))(jax.random.split(jax.random.PRNGKey(3), 400))
    assert float(padded_estimates.mean()) == pytest.approx(exact, rel=0.03)
    with pytest.raises(ValueError, match="self_batch must be >= 1"):
        FitConfig().replace(self_batch=0)
    with pytest.raises(ValueError, match="classical route"):
        FitConfig().replace(map_layers=(8,), inference="classical")


def test_recovers_a_known_shared_map_from_subsamples():
    """A planted 15-16-15 tanh network, fitted with 256 of 1,200 frames per step."""
    rng = np.random.default_rng(9)
    w1, b1 = rng.normal(size=(15, 16)) / np.sqrt(15), rng.normal(size=16) * 0.3
    w2, b2 = rng.normal(size=(16, 15)) / 2.0, rng.normal(size=15) * 0.3
    v = rng.normal(size=(1500, 15))
    m = np.tanh(v @ w1 + b1) @ w2 + b2 + 0.1 * rng.normal(size=(1500, 15))
    cfg = ModelConfig(n_grasps=2, n_objects=3, cells=CELLS, n_dims=15, n_inputs=15,
                      map_layers=(16,), self_batch=256)  # fmt: skip
    data = _map_data(v, m)
    draws, _ = fit_svi(jax.random.PRNGKey(3), cfg, data,
                       InferenceSettings(svi_steps=4000, n_draws=50), progress=False)  # fmt: skip
    d = {k: jnp.asarray(x[0]) for k, x in draws.items()}
    pred = np.asarray(jax.vmap(lambda p: motor_estimate(p, jnp.asarray(v[1200:])))(d)).mean(0)
    rmse = np.sqrt(((pred - m[1200:]) ** 2).mean())
    assert m[1200:].std() > 0.6
    assert rmse < 0.2  # noise 0.1
    assert abs(np.median(np.asarray(d["noise"].mean(0))) - 0.1) < 0.03


def test_hierarchical_dirichlet_integrates_its_concentration_out():
    """Its density against quadrature over alpha (scipy), and its draws
    against the probability, by quadrature, that a grasp takes 90 % of an
    object's affordance."""
    from scipy import integrate

    d = HierarchicalDirichlet(3, 2, rate=1.5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        pi = rng.dirichlet([0.7, 0.7], size=3)

        def integrand(a, pi=pi):
            return stats.expon(scale=1 / 1.5).pdf(a) * np.prod(
                [stats.dirichlet([a, a]).pdf(row) for row in pi]
            )

        ref = integrate.quad(integrand, 0, np.inf, limit=500)[0]
        assert float(d.log_prob(jnp.asarray(pi))) == pytest.approx(np.log(ref), abs=1e-4)
    draws = np.asarray(d.sample(jax.random.PRNGKey(0), (100_000,)))
    assert draws.shape == (100_000, 3, 2) and np.allclose(draws.sum(-1), 1, atol=1e-5)
    sharp = integrate.quad(
        lambda a: stats.expon(scale=1 / 1.5).pdf(a) * 2 * special.betainc(a, a, 0.1), 0, np.inf
    )[0]
    assert (np.abs(draws[:, 0, 0] - 0.5) > 0.4).mean() == pytest.approx(sharp, abs=0.005)
    # The objects share alpha: how sharp one is says how sharp another is.
    a, b = (np.abs(draws[:, k, 0] - 0.5) for k in (0, 1))
    assert np.corrcoef(a, b)[0, 1] > 0.1
