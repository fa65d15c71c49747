"""Where a fit starts: the provisional map's guess at demonstrators' motor
states, the held-out choice of the mixtures' size, k-means++ centres and
the starting value of every latent site (`inference.guide.latent_sites`),
and the padding that lets fits of similar sizes share a compiled program.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.affordance import conjugate_posterior
from mirror_neurons.inference.classical import heldout_components, kmeans_pp, train_vmm_backprop
from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import ModelData, map_shapes
from mirror_neurons.model.sites import latent_sites
from mirror_neurons.model.vmm import vmm_forward

#: SVI pads subsampled self-observation rows up to a multiple of this.
SELF_BUCKET = 1024


#: Backprop epochs of the provisional map (`provisional_motor`).
PROVISIONAL_EPOCHS = 300


def lacks_glove(features: str, data: ModelData) -> bool:
    """Whether motor-space mixtures need a guess: a demonstration frame shows
    a hand but carries no glove angles."""
    return features == "motor" and bool(np.any(~np.asarray(data.demo_glove) & data.demo_seen))


def provisional_motor(key, data: ModelData, n_hidden: int = 5) -> np.ndarray:
    """A first guess at the motor state of every demonstration frame: the
    study's per-joint networks trained by backprop on self-observation alone,
    applied to the frames -> `(F, J)`, standardised. It only chooses K and
    starts the mixtures; the joint fit then learns the map and the mixtures
    together."""

    # A guess, not the map: a few hundred full-batch epochs get most of the way.
    res = train_vmm_backprop(
        key,
        np.asarray(data.self_v),
        np.asarray(data.self_m),
        n_hidden,
        max_epochs=PROVISIONAL_EPOCHS,
    )
    guess = np.asarray(vmm_forward(res.weights, jnp.asarray(data.demo_v)))
    if not np.isfinite(guess).all():
        raise ValueError("the provisional map diverged: its motor guesses hold NaN or infinity")
    return guess


def mixture_targets(features: str, data: ModelData) -> tuple[np.ndarray, np.ndarray]:
    """What the mixtures are fitted to -> (values `(F, D)`, usable `(F,)`): the
    visual features where a hand was seen; in motor space the glove angles
    where worn, and the provisional map's guess where a hand was seen without."""
    if features == "visual":
        return np.asarray(data.demo_v), np.asarray(data.demo_seen)
    glove = np.asarray(data.demo_glove)
    if data.demo_guess is None:
        return np.asarray(data.demo_m), glove
    x = np.where(glove[:, None], np.asarray(data.demo_m), np.asarray(data.demo_guess))
    return x, glove | np.asarray(data.demo_seen)


def heldout_choice(
    key, data: ModelData, demos, features: str, n_components: int
) -> tuple[int, list[int]]:
    """The most mixture components per cell, chosen by how well mixtures of
    1..`n_components` predict held-out trials (`classical.heldout_components`),
    and each cell's own choice."""

    x, usable = mixture_targets(features, data)
    trial = np.array([ds.trial_key(s) for s in demos])[np.asarray(data.demo_seq)]
    cell = np.asarray(data.demo_cell)
    cells = [(x[(cell == c) & usable], trial[(cell == c) & usable]) for c in np.unique(cell)]
    cells = [c for c in cells if len(c[0])]
    if not cells:
        return n_components, []
    return heldout_components(key, cells, n_components)


def initial_values(key, config: ModelConfig, data: ModelData) -> dict:
    """Starting point: k-means centres for each cell's components, broad
    scales, uniform weights and Glorot-scaled random map weights (an all-zero
    start would leave the hidden units identical)."""
    k_means, k_w1, k_w2 = jax.random.split(key, 3)
    c, k, d = config.n_cells, config.n_components, config.n_dims
    target, usable = mixture_targets(config.features, data)
    fallback = np.asarray(data.self_m) if config.features == "motor" else target
    locs = []
    for cell, kk in zip(range(c), jax.random.split(k_means, c), strict=True):
        # Cells without glove frames start from generic postures of one's own hand.
        x = target[(np.asarray(data.demo_cell) == cell) & usable]
        locs.append(kmeans_pp(kk, x if len(x) else fallback, k))
    # The simplex sites start at their conjugate posterior means given the labels
    # (SVI then moves them with everything else): from the uniform point, a few
    # hundred Adam steps do not reach an affordance near 0 or 1.
    pi, rho = conjugate_posterior(config, data)
    # Constants are made in numpy and handed over as float32 (the values
    # jnp.full gives), so that no program is compiled for each shape.
    values = {
        "pi": lambda: jnp.asarray(pi.mean()),
        "rho": lambda: jnp.asarray(rho / rho.sum()),
        "weights": lambda: _const((c, k), 1.0 / k),
        "loc": lambda: jnp.asarray(np.array(locs)),
        "scale": lambda: _const((c, k, d), 0.5),
        "noise": lambda: _const(config.n_dims, 0.5),
        "demo_noise": lambda: _const(config.n_dims, 0.5),
        # a small error shared by joints j = r mod R (at zero its gradient vanishes)
        "error_factor": lambda: jnp.asarray(
            np.float32(0.1) * _one_hot_rows(config.n_dims, config.map_error_rank)
        ),
        "offset": lambda: _const(config.n_dims, 0.2),
        # the same noise everywhere
        "noise_w": lambda: _const((config.n_inputs, config.n_dims), 0.0),
    }
    if config.features == "motor" and config.map_layers:
        keys = jax.random.split(k_w1, len(config.map_layers) + 1)
        for i, ((fan_in, fan_out), kk) in enumerate(zip(map_shapes(config), keys, strict=True)):
            values[f"map{i}_w"] = partial(_glorot, kk, (fan_in, fan_out), fan_in)
            values[f"map{i}_b"] = partial(_const, fan_out, 0.0)
    elif config.features == "motor":
        j, h, din = config.n_dims, config.n_hidden, config.n_inputs
        values["w1"] = partial(_glorot, k_w1, (din, h, j), din)
        values["b1"] = partial(_const, (h, j), 0.0)
        values["w2"] = partial(_glorot, k_w2, (h, j), h)
        values["b2"] = partial(_const, j, 0.0)
    sites = latent_sites(config)
    unknown = [name for name in sites if name not in values]
    if unknown:
        raise NotImplementedError(f"no starting value for the latent site(s) {unknown}")
    return {name: values[name]() for name in sites}


def _const(shape, value: float):
    return jnp.asarray(np.full(shape, value, np.float32))


def _one_hot_rows(n: int, r: int) -> np.ndarray:
    """`(n, r)`: row j is 1 in column j mod r."""
    return (np.arange(n)[:, None] % r == np.arange(r)[None, :]).astype(np.float32)


def _glorot(key, shape: tuple, fan_in: int):
    return jax.random.normal(key, shape) / jnp.sqrt(fan_in)


def pad_self_observation(config: ModelConfig, data: ModelData, bucket: int = SELF_BUCKET):
    """Self-observation rows padded up to a multiple of `bucket` (masked by
    `self_valid`) when SVI subsamples them, so that recordings of similar
    sizes (the seeds of a reproduction) reuse one compiled program; as is
    otherwise."""
    nb = np.asarray(data.self_v).shape[0]
    batch = config.self_batch
    if not (nb and batch and batch < nb and not config.shared_offset) or nb % bucket == 0:
        return data
    pad = bucket - nb % bucket
    return data._replace(
        self_v=np.concatenate([np.asarray(data.self_v), np.zeros((pad, data.self_v.shape[1]))]),
        self_m=np.concatenate([np.asarray(data.self_m), np.zeros((pad, data.self_m.shape[1]))]),
        self_seq=None
        if data.self_seq is None
        else np.concatenate([np.asarray(data.self_seq), np.full(pad, -1)]),
        self_valid=np.arange(nb + pad) < nb,
    )


def to_arrays(data: ModelData) -> ModelData:
    return ModelData(*(None if x is None else jnp.asarray(x) for x in data))
