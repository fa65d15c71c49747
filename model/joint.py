# Longer than 400 lines: the joint model's density is one function, with the data and shapes it
# reads.
"""The joint generative model of canonical and mirror neurons, in numpyro.

Indices: objects o, grasps g, cells c = (g, o) pairs seen in training,
mixture components k, joints j, frames n.

- Canonical neurons: pi[o] ~ Dirichlet(alpha), grasp[s] ~
  Categorical(pi[object[s]]), with the concentration alpha ~
  Exponential(1), shared by the objects (how sharply an object affords
  one grasp: a hierarchical prior, `HierarchicalDirichlet`, alpha
  integrated out; `affordance_concentration` fixes it instead); an object
  prior rho ~ Dirichlet lets a sequence with no object label be
  recognised by marginalising it.
- Likelihoods: each cell c has a diagonal Gaussian mixture over the motor
  state m (or, for the appearance-only baseline, over the visual features
  v) with weights ~ Dirichlet(mode_concentration / K): a sparse prior, so
  the number of modes the data need emerges from the fit. Component
  assignments are marginalised exactly.
- Mirror neurons: a Bayesian visuo-motor map f (one 15-5-1 tanh network per
  joint, batched), whose output is a noisy measurement of m:
  f(v) ~ N(m, noise_j). Where the glove was worn, m is observed; where it
  was not, m is latent and integrated out analytically (each mixture
  component convolved with the measurement noise), so the map and the
  mixtures inform each other in one log density.
  With `heteroscedastic`, the noise also depends on the frame (the map
  says where it is unsure: `model.vmm.frame_noise`). With
  `demo_noise="learned"` the readings of others' demonstrations have a
  noise of their own, `demo_noise`, learned from them (the map errs on
  other hands, seen from other places, unlike on one's own); with
  `cut_feedback` they train the mixtures but not the map.
  The study's per-joint networks are the default; `map_layers` swaps in
  one deeper network shared by the joints (ours), and `self_batch` fits
  the self-observation on a random subsample per SVI step.

With every `obs` left as None the grasp, object and glove sites are
generative (see the tests, which trace it with no observations).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from jax.scipy.special import gammaln, logsumexp
from jaxtyping import Array, Bool, Float, Int

from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.likelihood import Mixture, observation, own_cell_loglik
from mirror_neurons.model.mixture import lowrank_logpdf
from mirror_neurons.model.subsample import numpyro_subsample
from mirror_neurons.model.vmm import (
    DeepWeights,
    VMMWeights,
    frame_loglik,
    frame_noise,
    map_forward,
    shared_error_loglik,
)


class ModelData(NamedTuple):
    """Everything the model conditions on (all standardised).

    Self-observation frames (glove on, no label) train the map:
    - `self_v`: `(Nb, D_in)`, `self_m`: `(Nb, J)`.
    Demonstration sequences (the affordance prior and the object prior):
    - `seq_grasp`, `seq_object`: `(S,)` ints; `seq_weight`: `(S,)`, one over
      the number of sequences of the same trial (the eyes of a binocular rig
      saw one grasp), None for 1.
    `self_valid`: `(Nb,)` which self-observation rows are real, where the
    rows are padded (so that fits of similar sizes share one compiled
    program); None: all.
    Demonstration frames (the likelihoods; the window of each sequence):
    - `demo_v`: `(F, D_in)`, `demo_m`: `(F, J)` (zeros where no glove),
      `demo_cell`: `(F,)` cell index, `demo_glove`: `(F,)` bool,
      `demo_seen`: `(F,)` bool, whether a hand was found in the frame.
    Not conditioned on: `demo_guess` `(F, J)`, a provisional motor estimate of
    demonstration frames without glove (`inference.init.provisional_motor`),
    which chooses the mixtures' size and starts them; None where unneeded.
    `demo_own`: `(F,)` bool, frames of the learner's own grasps
    (`inference.settings.DataSelection.own_grasps`): their glove is observed
    under their cell's mixture, but the map's error on them is measured among
    self-observation, not again here; None: none.
    """

    self_v: Float[Array, "Nb Din"]
    self_m: Float[Array, "Nb J"]
    seq_grasp: Int[Array, " S"]
    seq_object: Int[Array, " S"]
    demo_v: Float[Array, "F Din"]
    demo_m: Float[Array, "F J"]
    demo_cell: Int[Array, " F"]
    demo_glove: Bool[Array, " F"]
    demo_seen: Bool[Array, " F"]
    self_seq: Int[Array, " Nb"] | None = None
    demo_seq: Int[Array, " F"] | None = None
    demo_guess: Float[Array, "F J"] | None = None
    seq_weight: Float[Array, " S"] | None = None
    self_valid: Bool[Array, " Nb"] | None = None
    demo_own: Bool[Array, " F"] | None = None


#: The grid on which the affordance concentration is integrated out, uniform
#: in log alpha (spacing 0.01, alpha from 1.2e-4 to 1,100).
LOG_ALPHA_GRID = np.linspace(-9.0, 7.0, 1601)


class HierarchicalDirichlet(dist.Distribution):
    """Affordances that share how sharp they are: pi[o] ~ Dirichlet(alpha)
    for each of `n_objects` objects over `n_grasps` grasps, with alpha ~
    Exponential(`rate`) shared, and integrated out.

    The density is a one-dimensional integral over alpha, a sum over
    `LOG_ALPHA_GRID`; sampling draws alpha, then each pi[o]. Event shape
    `(n_objects, n_grasps)`, each row on the simplex.
    """

    arg_constraints = {}
    support = dist.constraints.independent(dist.constraints.simplex, 1)

    def __init__(self, n_objects: int, n_grasps: int, rate: float = 1.0, validate_args=None):
        self.rate = rate
        super().__init__(
            batch_shape=(), event_shape=(n_objects, n_grasps), validate_args=validate_args
        )

    def sample(self, key, sample_shape=()):
        key_alpha, key_pi = jax.random.split(key)
        alpha = jax.random.exponential(key_alpha, sample_shape) / self.rate
        conc = jnp.broadcast_to(alpha[..., None, None], sample_shape + self.event_shape)
        return jax.random.dirichlet(key_pi, conc)

    def log_prob(self, value):
        log_alpha = jnp.asarray(LOG_ALPHA_GRID)
        alpha = jnp.exp(log_alpha)
        step = float(LOG_ALPHA_GRID[1] - LOG_ALPHA_GRID[0])
        # Exponential(rate) as a density in log alpha, times the grid's step.
        log_w = jnp.log(self.rate) - self.rate * alpha + log_alpha + jnp.log(step)  # (A,)
        g = self.event_shape[1]
        log_x = jnp.sum(jnp.log(value), axis=-1)  # (..., O)
        per_object = gammaln(g * alpha) - g * gammaln(alpha) + (alpha - 1) * log_x[..., None]
        return logsumexp(log_w + per_object.sum(axis=-2), axis=-1)


def sample_priors(config: ModelConfig, n_joints: int):
    """Samples every global site -> (pi, rho, mixture params, map weights,
    (noise, offset, noise_w, demo, factor)); `noise_w` is None unless
    `heteroscedastic`; `demo`, the noise of the readings of others'
    demonstrations, is `noise` itself unless `demo_noise="learned"`;
    `factor`, the map's error shared across joints, None unless
    `map_error_rank`."""
    g, o, c, k, d = (
        config.n_grasps,
        config.n_objects,
        config.n_cells,
        config.n_components,
        config.n_dims,
    )
    with numpyro.plate("objects", o, dim=-1):
        if config.affordance_concentration is not None:
            pi = numpyro.sample(
                "pi", dist.Dirichlet(jnp.full(g, config.affordance_concentration))
            )  # (O, G)
    if config.affordance_concentration is None:
        # One site for all objects (they share alpha); the plate above is
        # still entered, so that the model's random stream (the
        # self-observation subsample) is the one a fixed concentration sees.
        pi = numpyro.sample("pi", HierarchicalDirichlet(o, g, config.affordance_rate))
    rho = numpyro.sample("rho", dist.Dirichlet(jnp.ones(o)))  # (O,)
    with numpyro.plate("cells", c, dim=-1):
        weights = numpyro.sample(
            "weights", dist.Dirichlet(jnp.full(k, config.mode_concentration / k))
        )  # (C, K)
    with (
        numpyro.plate("cells_", c, dim=-3),
        numpyro.plate("components", k, dim=-2),
        numpyro.plate("dims", d, dim=-1),
    ):
        loc = numpyro.sample("loc", dist.Normal(0.0, config.loc_scale))  # (C, K, D)
        scale = numpyro.sample("scale", dist.LogNormal(config.scale_loc, config.scale_sd))
    assert pi.shape[-2:] == (o, g) and weights.shape[-2:] == (c, k)
    assert loc.shape[-3:] == (c, k, d) and scale.shape == loc.shape
    if config.features != "motor":
        return pi, rho, (weights, loc, scale), None, (None,) * 5

    j, h, din = n_joints, config.n_hidden, config.n_inputs
    ws = config.weight_scale
    with numpyro.plate("joints", j, dim=-1):
        noise = numpyro.sample("noise", dist.HalfNormal(config.noise_scale))  # (J,)
        # The part of the map's error a whole sequence shares (same view, same hand).
        offset = (
            numpyro.sample("offset", dist.HalfNormal(config.offset_scale))  # (J,)
            if config.shared_offset
            else jnp.zeros(j)
        )
        demo = (
            numpyro.sample("demo_noise", dist.HalfNormal(config.noise_scale))  # (J,)
            if config.demo_noise == "learned"
            else noise
        )
    factor = None
    if config.map_error_rank:
        r = config.map_error_rank
        with numpyro.plate("joints_", j, dim=-2), numpyro.plate("rank", r, dim=-1):
            factor = numpyro.sample(
                "error_factor", dist.Normal(0.0, config.noise_scale / jnp.sqrt(r))
            )  # (J, R)
    noise_w = None
    if config.heteroscedastic:
        with numpyro.plate("joints", j, dim=-1), numpyro.plate("inputs", din, dim=-2):
            noise_w = numpyro.sample(
                "noise_w", dist.Normal(0.0, config.noise_w_scale / jnp.sqrt(din))
            )  # (Din, J)
    noises = (noise, offset, noise_w, demo, factor)
    if config.map_layers:
        return pi, rho, (weights, loc, scale), _deep_map(config, j), noises
    with numpyro.plate("joints", j, dim=-1):
        b2 = numpyro.sample("b2", dist.Normal(0.0, 1.0))
        with numpyro.plate("hidden", h, dim=-2):
            b1 = numpyro.sample("b1", dist.Normal(0.0, 1.0))  # (H, J)
            w2 = numpyro.sample("w2", dist.Normal(0.0, ws / jnp.sqrt(h)))  # (H, J)
            with numpyro.plate("inputs", din, dim=-3):
                w1 = numpyro.sample("w1", dist.Normal(0.0, ws / jnp.sqrt(din)))  # (Din, H, J)
    assert w1.shape[-3:] == (din, h, j) and noise.shape[-1:] == (j,)
    weights_vmm = VMMWeights(
        w1=jnp.transpose(w1, (2, 1, 0)), b1=b1.T, w2=w2.T, b2=b2
    )  # (J, H, Din), (J, H), (J, H), (J,)
    return pi, rho, (weights, loc, scale), weights_vmm, noises


def map_shapes(config: ModelConfig, n_joints: int | None = None) -> list[tuple[int, int]]:
    """(fan-in, fan-out) of every layer of the shared map (`n_joints`
    outputs, by default the motor space's `n_dims`)."""
    dims = (config.n_inputs, *config.map_layers, n_joints or config.n_dims)
    return list(zip(dims[:-1], dims[1:], strict=True))


def _deep_map(config: ModelConfig, n_joints: int) -> DeepWeights:
    """Priors of the shared map: weights N(0, weight_scale / sqrt(fan-in)),
    biases N(0, 1); sites `map{i}_w (fan-in, fan-out)` and `map{i}_b`."""
    layers = []
    for i, (fan_in, fan_out) in enumerate(map_shapes(config, n_joints)):
        with numpyro.plate(f"map{i}_out", fan_out, dim=-1):
            b = numpyro.sample(f"map{i}_b", dist.Normal(0.0, 1.0))
            with numpyro.plate(f"map{i}_in", fan_in, dim=-2):
                w = numpyro.sample(
                    f"map{i}_w", dist.Normal(0.0, config.weight_scale / jnp.sqrt(fan_in))
                )
        layers.append((w, b))
    return DeepWeights(tuple(layers))


def _frame_mixture(log_w, loc, scale) -> dist.Distribution:
    """Each frame's cell mixture, components marginalised: `(F,)` batch, `(D,)` event."""
    return dist.MixtureSameFamily(
        dist.Categorical(logits=log_w), dist.Independent(dist.Normal(loc, scale), 1)
    )


def grasp_model(config: ModelConfig, data: ModelData, init: dict | None = None) -> None:
    """The joint log density over self-observation and demonstrations.

    **Arguments:**

    - `config`: sizes and priors.
    - `data`: standardised arrays (see `ModelData`); `seq_grasp` may be None
      to sample grasps from the affordance prior.
    - `init`: ignored here; the guide takes its starting point from it.
    """
    n_joints = data.self_m.shape[1] if data.self_m.ndim == 2 else config.n_dims
    pi, rho, (weights, loc, scale), vmm, noises = sample_priors(config, n_joints)
    noise, offset, noise_w, demo_noise, factor = noises
    log_w = jnp.log(weights)

    s = data.seq_object.shape[0]
    # A trial's cameras saw one grasp: each of its sequences counts 1 / cameras.
    once = 1.0 if data.seq_weight is None else data.seq_weight
    with numpyro.plate("sequences", s, dim=-1), numpyro.handlers.scale(scale=once):
        obj = numpyro.sample("object", dist.Categorical(rho), obs=data.seq_object)
        numpyro.sample("grasp", dist.Categorical(pi[obj]), obs=data.seq_grasp)

    cell = data.demo_cell
    f = data.demo_cell.shape[0]
    if config.features == "visual":
        # Appearance only: the mixtures explain the visual features directly.
        with numpyro.plate("demo_frames", f, dim=-1), numpyro.handlers.mask(mask=data.demo_seen):
            numpyro.sample(
                "visual",
                _frame_mixture(log_w[cell], loc[cell], scale[cell]),
                obs=data.demo_v,
            )
        return

    # The map learns from watching one's own hand: f(v) measures m.
    nb = data.self_v.shape[0]
    batch = config.self_batch
    if config.subsamples_self(nb):
        # A random subsample per SVI step; the plate scales it up to all nb frames.
        # Padded rows count zero: drawn uniformly from all nb rows and scaled by
        # nb / batch, the real rows' sum stays unbiased.
        with numpyro_subsample(), numpyro.plate("self_frames", nb, subsample_size=batch) as idx:
            v = data.self_v[idx]
            ll = _frame_error_loglik(
                data.self_m[idx] - map_forward(vmm, v), noise, noise_w, v, factor
            )
            if data.self_valid is not None:
                ll = jnp.where(data.self_valid[idx], ll, 0.0)
            numpyro.factor("self_motor", ll)
    elif nb:  # a fit may rest on demonstrators' gloves alone
        seq = data.self_seq if data.self_seq is not None else jnp.arange(nb)
        resid = data.self_m - map_forward(vmm, data.self_v)
        numpyro.factor(
            "self_motor",
            _map_error_loglik(
                resid, seq, noise, offset, noise_w, data.self_v, data.self_valid, factor
            ),
        )

    with numpyro.plate("demo_frames", f, dim=-1):
        # Glove worn: m observed under its cell's mixture, and measured by the map.
        with numpyro.handlers.mask(mask=data.demo_glove):
            numpyro.sample(
                "demo_motor",
                _frame_mixture(log_w[cell], loc[cell], scale[cell]),
                obs=data.demo_m,
            )
        y = map_forward(vmm, data.demo_v)  # (F, J)
        # No glove: m is latent, integrated out against the mixture (frame by
        # frame: the offset a sequence shares is left out of the fit here).
        y_seen, noise_seen, noise_w_seen, factor_seen = _cut(config, y, demo_noise, noise_w, factor)
        obs = observation(
            config.features, y_seen, noise_seen, noise_w_seen, data.demo_v, factor_seen
        )
        marginal = own_cell_loglik(obs, Mixture(log_w[cell], loc[cell], scale[cell]))
        numpyro.factor("demo_map", jnp.where(~data.demo_glove & data.demo_seen, marginal, 0.0))
    # Glove worn: the map's error is measured, shared within each sequence.
    seq = data.demo_seq if data.demo_seq is not None else jnp.arange(f)
    glove = data.demo_glove & data.demo_seen
    if data.demo_own is not None:  # measured among self-observation already
        glove = glove & ~data.demo_own
    numpyro.factor(
        "demo_map_glove",
        _map_error_loglik(
            data.demo_m - y, seq, demo_noise, offset, noise_w, data.demo_v, glove, factor
        ),
    )


def _cut(config: ModelConfig, y, demo_noise, noise_w, factor):
    """The map's readings `y` and its noises (as `observation` takes them) as
    the demonstrations without a glove see them: with `cut_feedback`,
    constants to the map's sites (their gradient stopped), so that those
    frames train only the mixtures and the demonstrations' own noise."""
    if not config.cut_feedback:
        return y, demo_noise, noise_w, factor
    stop = jax.lax.stop_gradient
    own = config.demo_noise == "learned"  # not the map's: it keeps its gradient
    return (
        stop(y),
        demo_noise if own else stop(demo_noise),
        None if noise_w is None else stop(noise_w),
        None if factor is None else stop(factor),
    )


def _map_error_loglik(resid, seq, noise, offset, noise_w, v, mask, factor=None) -> Float[Array, ""]:
    """log density of the map's errors `resid (N, J)` on frames with a glove:
    shared within each sequence (`shared_error_loglik`), or, with a
    frame-dependent noise or an error shared across joints (`factor`; each
    excludes a shared offset), frame by frame."""
    if factor is None and noise_w is None:
        return shared_error_loglik(resid, seq, noise, offset, mask)
    ll = _frame_error_loglik(resid, noise, noise_w, v, factor)
    return jnp.sum(ll if mask is None else jnp.where(mask, ll, 0.0))


def _frame_error_loglik(resid, noise, noise_w, v, factor) -> Float[Array, " N"]:
    """log density of the map's error on each frame, frames independent: per
    joint (its noise, frame-dependent with `noise_w`), or low rank plus
    diagonal across joints (`factor`)."""
    if factor is not None:
        return lowrank_logpdf(resid, frame_noise(noise, noise_w, v) ** 2, factor)
    return frame_loglik(resid, frame_noise(noise, noise_w, v))


def _shared_map_layers(params: dict) -> int:
    """How many layers the shared map of `params` has (0: the per-joint map)."""
    return sum(1 for k in params if k.startswith("map") and k.endswith("_w"))


def _vmm_of(params: dict) -> VMMWeights | DeepWeights:
    if n := _shared_map_layers(params):
        return DeepWeights(tuple((params[f"map{i}_w"], params[f"map{i}_b"]) for i in range(n)))
    return VMMWeights(
        w1=jnp.transpose(params["w1"], (2, 1, 0)),
        b1=params["b1"].T,
        w2=params["w2"].T,
        b2=params["b2"],
    )


def motor_estimate(params: dict, v: Float[Array, "N Din"]) -> Float[Array, "N J"]:
    """The map's output f(v) for one posterior draw (standardised motor units)."""
    return map_forward(_vmm_of(params), v)


def motor_estimates(draws: dict, v: Float[Array, "N Din"]) -> Float[Array, "S N J"]:
    """The map's output f(v) for every draw in `draws` (each site `(S, ...)`).

    Equal to `vmap(motor_estimate)` over the draws, written with the draw axis
    explicit: vmapping a product whose left side is shared puts the draw
    axis last and transposes the `(N, S, H)` hidden activations afterwards,
    which costs more than the product itself."""
    if n := _shared_map_layers(draws):
        h = jnp.einsum("nd,sdk->snk", v, draws["map0_w"]) + draws["map0_b"][:, None]
        for i in range(1, n):
            h = jnp.tanh(h)
            h = jnp.einsum("snk,skl->snl", h, draws[f"map{i}_w"]) + draws[f"map{i}_b"][:, None]
        return h
    # Stored as w1 (S, Din, H, J), b1 and w2 (S, H, J), b2 (S, J).
    pre = jnp.einsum("nd,sdhj->snhj", v, draws["w1"]) + draws["b1"][:, None]
    return jnp.sum(jnp.tanh(pre) * draws["w2"][:, None], axis=2) + draws["b2"][:, None]
