"""Stochastic variational inference of the joint model: a mean-field guide
(`inference.guide`), Adam, several starts at once, compiled once per shape.
"""

from __future__ import annotations

import math
import time
from functools import lru_cache, partial

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
from numpyro.infer import SVI, Trace_ELBO

from mirror_neurons.data.support.console import log
from mirror_neurons.inference import prng
from mirror_neurons.inference.affordance import conjugate_draws
from mirror_neurons.inference.guide import mean_field_guide, sample_guide
from mirror_neurons.inference.init import (
    initial_values,
    pad_self_observation,
    pad_to_ladder,
    to_arrays,
)
from mirror_neurons.inference.settings import InferenceSettings
from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import ModelData, grasp_model

#: SVI steps per compiled chunk.
SVI_CHUNK = 250


def step_size_schedule(learning_rate: float, lr_decay: float, steps: int):
    """Adam's step size: `learning_rate` decaying exponentially to `lr_decay`
    times it at step `steps - 1`; the constant itself when `lr_decay` is 1."""
    if lr_decay == 1.0:
        return learning_rate
    rate = math.log(lr_decay) / max(steps - 1, 1)
    return lambda i: learning_rate * jnp.exp(rate * i)


@lru_cache(maxsize=16)
def _svi_program(
    config: ModelConfig,
    learning_rate: float,
    chunk: int,
    lr_decay: float = 1.0,
    steps: int = 1,
    starts: int = 1,
):
    """Compiled SVI init / chunk-of-steps / draw functions for one model
    configuration, reused by every fit of the same shapes and settings.

    Each function runs every start at once: a leading start axis on the
    keys, the starting values and the state; the data are shared. One start
    runs unbatched and gains its start axis outside, because a batch axis
    of one changes how XLA computes a shared map's products, and with them
    the rounding of every step: a single-start fit stays the fit it was
    before starts existed."""
    guide = mean_field_guide(config)
    step_size = step_size_schedule(learning_rate, lr_decay, steps)
    optim = numpyro.optim.ClippedAdam(step_size=step_size, clip_norm=100.0)
    svi = SVI(grasp_model, guide, optim, Trace_ELBO())

    def init_one(key, data, init_values):
        return svi.init(key, config, data, init_values)

    def run_one(state, data, init_values):
        # A scan keeps the whole chunk inside one compiled loop.
        step = lambda st, _: svi.update(st, config, data, init_values)  # noqa: E731
        return jax.lax.scan(step, state, None, length=chunk)

    def draw_one(state, key, n):
        return sample_guide(config, svi.get_params(state), key, n)

    if starts > 1:
        init = jax.jit(jax.vmap(init_one, in_axes=(0, None, 0)))
        run_chunk = jax.jit(jax.vmap(run_one, in_axes=(0, None, 0), out_axes=(0, 1)))
        draw = jax.jit(jax.vmap(draw_one, in_axes=(0, 0, None)), static_argnums=(2,))
        return init, run_chunk, draw

    def lead(tree):
        return jax.tree.map(lambda x: x[None], tree)

    def first(tree):
        return jax.tree.map(lambda x: x[0], tree)

    @jax.jit
    def init(key, data, init_values):
        return lead(init_one(key[0], data, first(init_values)))

    @jax.jit
    def run_chunk(state, data, init_values):
        state, losses = run_one(first(state), data, first(init_values))
        return lead(state), losses[:, None]

    @partial(jax.jit, static_argnums=(2,))
    def draw(state, key, n):
        return lead(draw_one(first(state), key[0], n))

    return init, run_chunk, draw


@partial(jax.jit, static_argnums=(1,))
def _fold_in_starts(key, starts: int):
    """`key`, then `fold_in(key, i)` for i = 1, ..., starts - 1, `(starts, 2)`."""
    rest = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(1, starts))
    return jnp.concatenate([key[None], rest])


def fit_svi(
    key, config: ModelConfig, data: ModelData, run: InferenceSettings, progress: bool = True
):
    """Mean-field SVI from `run.svi_starts` starting points at once; returns
    (draws `(start, draw, ...)`, one chain per start, `run.n_draws` in all;
    diagnostics).

    The affordance and object priors are drawn from their exact posteriors
    (`conjugate_posterior`), not from the guide: a Gaussian on the simplex's
    unconstrained coordinate missed a Beta(7, 1)'s mean by 0.025 and
    its tails more. The guide still carries them (dropping them would
    reorder its random stream, and so every fit); they share no factor
    with the other sites, so what SVI makes of them does not touch the rest."""
    key_init, key_svi, key_draw, key_conj = prng.split(key, 4)
    n_frames = int(np.asarray(data.self_v).shape[0] + np.asarray(data.demo_v).shape[0])
    r = run.svi_starts

    # Start 0 keeps the fit's own keys: it is the fit that one start makes.
    key_init, key_svi, key_draw = (
        prng.host(_fold_in_starts(k, r)) for k in (key_init, key_svi, key_draw)
    )
    starts = [initial_values(k, config, data) for k in key_init]
    init_values = jax.tree.map(lambda *x: np.stack(x), *starts)  # numpy: no program per shape
    data = to_arrays(pad_to_ladder(config, pad_self_observation(config, data)))
    # A fixed chunk length lets every fit of these shapes reuse one compiled loop.
    chunk = math.gcd(run.svi_steps, SVI_CHUNK)
    n_chunks = run.svi_steps // chunk
    # A constant step size does not depend on the number of steps: one program.
    decay = (run.lr_decay, run.svi_steps) if run.lr_decay != 1.0 else ()
    init, run_chunk, draw = _svi_program(config, run.learning_rate, chunk, *decay, starts=r)
    t0 = time.perf_counter()
    state = init(key_svi, data, init_values)
    losses = []
    report = max(n_chunks // 10, 1)
    for i in range(n_chunks):
        state, chunk_losses = run_chunk(state, data, init_values)
        losses.append(np.asarray(chunk_losses))  # (steps, starts)
        if progress and ((i + 1) % report == 0 or i + 1 == n_chunks):
            done = (i + 1) * chunk
            recent = float(losses[-1].mean())
            log(f"svi: step {done}/{run.svi_steps}, loss/frame {recent / n_frames:.3f}")
    losses = np.concatenate(losses)
    if not np.isfinite(losses[-1]).all():
        raise FloatingPointError("SVI diverged: the final loss is not finite")
    draws = draw(state, key_draw, run.n_draws // r)
    draws = {k: np.asarray(v) for k, v in draws.items()}  # (start, draw, ...)
    if data.seq_grasp is not None:
        draws |= conjugate_draws(key_conj, config, data, draws["pi"].shape[:2])
    tail = losses[-max(len(losses) // 10, 1) :]  # (steps, starts)
    diag = {
        "inference": "svi",
        "steps": run.svi_steps,
        "starts": r,
        "seconds": time.perf_counter() - t0,
        "final_loss": float(tail.mean()),
        "loss_per_frame": float(tail.mean() / n_frames),
        # A flat tail means converged; a large relative drop means keep going.
        "tail_relative_change": float(np.max((tail[0] - tail[-1]) / np.abs(tail.mean(axis=0)))),
    }
    if r > 1:
        diag["loss_per_frame_by_start"] = (tail.mean(axis=0) / n_frames).tolist()
    return draws, diag
