"""Where a fit starts: the provisional map's guess at demonstrators' motor
states, the held-out choice of the mixtures' size, k-means++ centres and
the starting value of every latent site (`inference.guide.latent_sites`),
and the padding that lets fits of similar sizes share a compiled program.
"""

from __future__ import annotations

from functools import partial

import jax
import numpy as np

from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference import prng
from mirror_neurons.inference.affordance import conjugate_posterior
from mirror_neurons.inference.classical import (
    forward_rows,
    heldout_components,
    kmeans_pp,
    train_vmm_backprop,
)
from mirror_neurons.inference.shapes import bucket, pad_rows
from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import ModelData, map_shapes
from mirror_neurons.model.sites import latent_sites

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
    guess = forward_rows(res.weights, data.demo_v)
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
    k_means, k_w1, k_w2 = prng.split(key, 3)
    c, k, d = config.n_cells, config.n_components, config.n_dims
    target, usable = mixture_targets(config.features, data)
    fallback = np.asarray(data.self_m) if config.features == "motor" else target
    locs = []
    for cell, kk in zip(range(c), prng.split(k_means, c), strict=True):
        # Cells without glove frames start from generic postures of one's own hand.
        x = target[(np.asarray(data.demo_cell) == cell) & usable]
        locs.append(kmeans_pp(kk, x if len(x) else fallback, k))
    # The simplex sites start at their conjugate posterior means given the labels
    # (SVI then moves them with everything else): from the uniform point, a few
    # hundred Adam steps do not reach an affordance near 0 or 1.
    pi, rho = conjugate_posterior(config, data)
    # Starting values are numpy float32 (the values jnp.asarray gives), handed
    # to the compiled SVI program as they are: no program is compiled to
    # convert each shape.
    values = {
        "pi": lambda: _f32(pi.mean()),
        "rho": lambda: _f32(rho / rho.sum()),
        "weights": lambda: _const((c, k), 1.0 / k),
        "loc": lambda: _f32(np.array(locs)),
        "scale": lambda: _const((c, k, d), 0.5),
        "noise": lambda: _const(config.n_dims, 0.5),
        "demo_noise": lambda: _const(config.n_dims, 0.5),
        # a small error shared by joints j = r mod R (at zero its gradient vanishes)
        "error_factor": lambda: (
            np.float32(0.1) * _one_hot_rows(config.n_dims, config.map_error_rank)
        ),
        "offset": lambda: _const(config.n_dims, 0.2),
        # the same noise everywhere
        "noise_w": lambda: _const((config.n_inputs, config.n_dims), 0.0),
    }
    if config.features == "motor" and config.map_layers:
        keys = prng.split(k_w1, len(config.map_layers) + 1)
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


def _f32(x) -> np.ndarray:
    return np.asarray(x, np.float32)


def _const(shape, value: float) -> np.ndarray:
    return np.full(shape, value, np.float32)


def _one_hot_rows(n: int, r: int) -> np.ndarray:
    """`(n, r)`: row j is 1 in column j mod r."""
    return (np.arange(n)[:, None] % r == np.arange(r)[None, :]).astype(np.float32)


def _glorot(key, shape: tuple, fan_in: int) -> np.ndarray:
    # The division in numpy float32: the same rounding as jax's, no program.
    return prng.normal(key, shape) / np.sqrt(np.float32(fan_in))


def pad_self_observation(config: ModelConfig, data: ModelData, bucket: int = SELF_BUCKET):
    """Self-observation rows padded up to a multiple of `bucket` (masked by
    `self_valid`) when SVI subsamples them, so that recordings of similar
    sizes (the seeds of a reproduction) reuse one compiled program; as is
    otherwise."""
    nb = len(data.self_v)
    if not config.subsamples_self(nb) or nb % bucket == 0:
        return data
    return _pad_self_rows(data, nb + bucket - nb % bucket)


def _pad_self_rows(data: ModelData, rows: int) -> ModelData:
    """Self-observation padded to `rows` rows: not valid (`self_valid`), in no sequence."""
    valid = np.ones(len(data.self_v), bool) if data.self_valid is None else data.self_valid
    return data._replace(
        self_v=pad_rows(data.self_v, rows),
        self_m=pad_rows(data.self_m, rows),
        self_seq=None if data.self_seq is None else pad_rows(data.self_seq, rows, -1),
        self_valid=pad_rows(valid, rows, False),
    )


def pad_to_ladder(config: ModelConfig, data: ModelData) -> ModelData:
    """The fit's rows padded to the ladder's sizes (`inference.shapes`), so
    that fits of one design on different recordings share their compiled
    programs; every padded row counts zero in the model's density:

    - demonstration frames: neither seen nor gloved, in sequence 0;
    - demonstration sequences: weight 0 (`seq_weight`);
    - self-observation frames, where SVI does not subsample them (a
      subsample's stream depends on their number, `pad_self_observation`
      pads those): not valid (`self_valid`), in no sequence.

    The padded model's density is the unpadded one's, summed in another
    order (float32 rounding)."""
    f, s = len(data.demo_cell), len(data.seq_object)
    rows_f, rows_s = bucket(f), bucket(s)
    out = data._replace(
        demo_v=pad_rows(data.demo_v, rows_f),
        demo_m=pad_rows(data.demo_m, rows_f),
        demo_cell=pad_rows(data.demo_cell, rows_f),
        demo_glove=pad_rows(data.demo_glove, rows_f, False),
        demo_seen=pad_rows(data.demo_seen, rows_f, False),
        demo_seq=None if data.demo_seq is None else pad_rows(data.demo_seq, rows_f),
        demo_guess=None if data.demo_guess is None else pad_rows(data.demo_guess, rows_f),
        demo_own=None if data.demo_own is None else pad_rows(data.demo_own, rows_f, False),
        seq_object=pad_rows(data.seq_object, rows_s),
        seq_grasp=None if data.seq_grasp is None else pad_rows(data.seq_grasp, rows_s),
        seq_weight=pad_rows(
            np.ones(s) if data.seq_weight is None else data.seq_weight, rows_s, 0.0
        ),
    )
    nb = len(data.self_v)
    if config.features != "motor" or not nb or config.subsamples_self(nb):
        return out
    return _pad_self_rows(out, bucket(nb))


def to_arrays(data: ModelData) -> ModelData:
    """`data` on the device, as jax arrays (a transfer, not a compiled program)."""
    return ModelData(*(None if x is None else jax.device_put(x) for x in data))
