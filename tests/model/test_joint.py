"""The joint model (`model.joint`): every site's shape, the guide and the start built from the
sites' table, finite gradients, and how the map and the mixtures share one log density."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpyro import handlers
from numpyro.infer import Trace_ELBO
from numpyro.infer.util import log_density
from scipy import special, stats
from synthetic import numpy_map, tiny_config, tiny_data, trace_model

from mirror_neurons.inference.guide import mean_field_guide
from mirror_neurons.inference.init import initial_values, pad_self_observation
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.model.joint import (
    HierarchicalDirichlet,
    grasp_model,
)
from mirror_neurons.model.sites import latent_sites


def test_trace_shapes_of_every_site():
    cfg = tiny_config()
    data = tiny_data(np.random.default_rng(0), cfg)
    tr = trace_model(cfg, data)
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
    # the readings of others' demonstrations with a noise of their own
    own = dataclasses.replace(cfg, demo_noise="learned")
    assert trace_model(own, tiny_data(np.random.default_rng(0), own))["demo_noise"][
        "value"
    ].shape == (15,)
    assert tr["self_motor"]["fn"].batch_shape == ()
    shared = dataclasses.replace(cfg, shared_offset=True)
    assert trace_model(shared, tiny_data(np.random.default_rng(0), shared))["offset"][
        "value"
    ].shape == (15,)
    het = dataclasses.replace(cfg, heteroscedastic=True)
    assert trace_model(het, tiny_data(np.random.default_rng(0), het))["noise_w"]["value"].shape == (
        3,
        15,
    )
    with pytest.raises(ValueError, match=r"needs no shared offset \(shared_offset\)"):
        dataclasses.replace(het, shared_offset=True)
    vis = tiny_config("visual")
    tr = trace_model(vis, tiny_data(np.random.default_rng(0), vis))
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
    tr = trace_model(cfg, data)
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
        return numpy_map(p, np.asarray(v, np.float64))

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


def test_self_observation_subsample_is_scaled_to_every_frame():
    cfg = dataclasses.replace(tiny_config(), self_batch=3)
    data = tiny_data(np.random.default_rng(5), cfg, nb=12)
    site = trace_model(cfg, data)["self_motor"]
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


@pytest.mark.parametrize("demo_noise", ["learned", "map"])
def test_cut_feedback_stops_only_the_no_glove_frames_pull_on_the_map(demo_noise):
    """With `cut_feedback`, the log joint's value is unchanged, its gradient
    in the map's sites is that of the model without the no-glove frames
    (they no longer move the map), and in the mixtures' sites it is the
    uncut one (those frames still train the mixtures)."""
    cfg = dataclasses.replace(tiny_config(k=2), demo_noise=demo_noise)
    cut = dataclasses.replace(cfg, cut_feedback=True)
    data = tiny_data(np.random.default_rng(4), cfg, glove=False)
    values = initial_values(jax.random.PRNGKey(5), cfg, data)
    values = dict(values, loc=values["loc"] + 0.3, b2=values["b2"] - 0.2)
    unseen = data._replace(demo_seen=jnp.zeros_like(data.demo_seen))

    def grad(c, d):
        return jax.grad(lambda v: log_density(grasp_model, (c, d), {}, v)[0])(values)

    assert _log_joint(cut, data, values) == pytest.approx(_log_joint(cfg, data, values), rel=1e-6)
    full, cut_g, alone = grad(cfg, data), grad(cut, data), grad(cfg, unseen)
    # the map's own noise weighs the no-glove frames only when they have none of their own
    map_sites = ["w1", "b1", "w2", "b2"] + (["noise"] if demo_noise == "map" else [])
    for name in map_sites:
        np.testing.assert_allclose(cut_g[name], alone[name], rtol=1e-5, atol=1e-6)
        assert not np.allclose(full[name], alone[name], rtol=1e-3)  # uncut, they pull it
    for name in ["loc", "scale", "weights"] + (["demo_noise"] if demo_noise == "learned" else []):
        np.testing.assert_allclose(cut_g[name], full[name], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ("self_batch", "heteroscedastic"), [(None, False), (4, False), (None, True)]
)
def test_a_map_error_shared_across_joints_enters_every_map_term(self_batch, heteroscedastic):
    """With `map_error_rank`, the log joint's map terms are, frame by frame,
    multivariate normals with covariance diag(noise**2) + F F' (self-
    observation, whole or subsampled, and gloves; with `heteroscedastic`,
    each frame's own noise) and mixtures widened by it (no glove), computed
    here directly with scipy; the site table, the guide and the start hold
    `error_factor`."""
    cfg = dataclasses.replace(tiny_config(k=2), map_error_rank=2, self_batch=self_batch,
                              heteroscedastic=heteroscedastic)  # fmt: skip
    rng = np.random.default_rng(23)
    data = tiny_data(rng, cfg)
    glove = np.arange(15) % 3 == 0
    data = data._replace(demo_glove=jnp.asarray(glove))
    tr = trace_model(cfg, data)
    assert tr["error_factor"]["value"].shape == (15, 2)
    assert latent_sites(cfg)["error_factor"][0] == (15, 2)
    values = initial_values(jax.random.PRNGKey(3), cfg, data)
    values["error_factor"] = jnp.asarray(rng.normal(size=(15, 2)) * 0.4, jnp.float32)
    values["scale"] = jnp.asarray(rng.uniform(0.3, 1.0, size=(4, 2, 15)), jnp.float32)
    if heteroscedastic:
        values["noise_w"] = jnp.asarray(rng.normal(scale=0.3, size=values["noise_w"].shape),
                                        jnp.float32)  # fmt: skip
    p = {k: np.asarray(x, np.float64) for k, x in values.items()}
    shared = p["error_factor"] @ p["error_factor"].T

    def map_of(v):
        return numpy_map(p, np.asarray(v, np.float64))

    def cov_of(v):  # each frame's covariance (model.vmm.frame_noise, NOISE_RANGE 2)
        sd = np.broadcast_to(p["noise"], (len(v), 15))
        if heteroscedastic:
            sd = p["noise"] * np.exp(2.0 * np.tanh(np.asarray(v, np.float64) @ p["noise_w"] / 2))
        return [np.diag(x**2) + shared for x in sd]

    def error_logpdf(resid, v):
        return np.array([stats.multivariate_normal(np.zeros(15), c).logpdf(r)
                         for r, c in zip(resid, cov_of(v), strict=True)])  # fmt: skip

    sv, sm = np.asarray(data.self_v), np.asarray(data.self_m)
    dv, dm, cell = np.asarray(data.demo_v), np.asarray(data.demo_m), np.asarray(data.demo_cell)
    y = map_of(dv)
    demo_cov = cov_of(dv)
    mixtures = 0.0
    for f in np.flatnonzero(~glove):
        comp = [np.log(p["weights"][cell[f], k]) + stats.multivariate_normal(
            p["loc"][cell[f], k], np.diag(p["scale"][cell[f], k] ** 2) + demo_cov[f]).logpdf(y[f])
            for k in range(2)]  # fmt: skip
        mixtures += special.logsumexp(comp)
    tr = handlers.trace(handlers.substitute(handlers.seed(grasp_model, 0), data=values)).get_trace(
        cfg, data
    )

    def term(name):
        return float(jnp.sum(tr[name]["fn"].log_prob(tr[name]["value"])))

    resid = sm - map_of(sv)
    if self_batch:  # the plate's subsample, scaled up to every frame
        idx = np.asarray(tr["self_frames"]["value"])
        own = error_logpdf(resid[idx], sv[idx]).sum() * len(sv) / self_batch
        assert term("self_motor") * len(sv) / self_batch == pytest.approx(own, rel=1e-5)
    else:
        assert term("self_motor") == pytest.approx(error_logpdf(resid, sv).sum(), rel=1e-5)
    gloved = error_logpdf(dm[glove] - y[glove], dv[glove]).sum()
    assert term("demo_map_glove") == pytest.approx(gloved, rel=1e-5)
    assert term("demo_map") == pytest.approx(mixtures, rel=1e-5)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (dict(map_error_rank=-1), "map_error_rank must be >= 0, not -1"),
        (dict(map_error_rank=2, shared_offset=True),
         "a map error shared across joints (map_error_rank) is the frames' own: it takes no "
         "offset shared by a sequence's frames (shared_offset)"),
        (dict(map_error_rank=2, inference="classical"),
         "a map error shared across joints (map_error_rank) needs the Bayesian routes"),
    ],
)  # fmt: skip
def test_map_error_rank_refusals(settings, message):
    with pytest.raises(ValueError) as err:
        FitConfig().replace(**settings)
    assert str(err.value) == message
