"""The frame likelihood p(frame | cell): the one copy of its math.

What a cell's (grasp, object) mixture explains of a frame depends on the
route:

- appearance only (`features="visual"`): the frame's visual features v;
- the mirror route (`features="motor"`): the map's reading y = f(v), a
  noisy measurement of the latent motor state m ~ mixture, so each mixture
  component is convolved with the map's noise: its variance grows by the
  map's noise variance, one per joint, or one per frame and joint when the
  map says where it is unsure (`heteroscedastic`, `model.vmm.frame_noise`);
  with `map_error_rank` R > 0 the map also errs on many joints at once, a
  low-rank covariance `factor factor'` on top (`model.mixture.lowrank_logpdf`).

`observation` gives (y, the added variance), `draw_observation` the same
under one posterior draw, with the noise of the readings of others'
demonstrations (`reading_noise`); `own_cell_loglik` scores each
frame under its own cell's mixture (the fit), `every_cell_loglik` under
every cell's (recognition), `trajectory_cell_loglik` a whole sequence read
as one smooth latent trajectory (recognition's `trajectory="smooth"`),
`nearest_component` finds each frame's most
responsible component (the dependence of the evidence), and
`replicate_frames` draws frames from the same density (the predictive
checks). The model (`model.joint.grasp_model`), recognition
(`inference.recognize`), the dependence measure (`inference.dependence`)
and the checks (`reports.studies.checks`) all read it from here.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp
from jaxtyping import Array, Float, Int

from mirror_neurons.model.mixture import (
    cell_logpdf_columns,
    component_logpdf,
    lowrank_logpdf,
    lowrank_mixture_logpdf,
    mixture_logpdf,
)
from mirror_neurons.model.vmm import frame_noise


class Observation(NamedTuple):
    """What the mixtures explain of N frames: `y (N, D)`, and `var`, the
    variance the map's noise adds to every component (`(D,)`, or `(N, D)`
    frame by frame; None on the visual route, which has no map), and
    `factor`, the map's error shared across joints (`(D, R)`, its covariance
    `factor factor'`; None: the error is diagonal, `map_error_rank=0`)."""

    y: Float[Array, "N D"]
    var: Float[Array, " D"] | Float[Array, "N D"] | None
    factor: Float[Array, "D R"] | None = None


class Mixture(NamedTuple):
    """One or more diagonal Gaussian mixtures: `log_w (..., K)`, `loc` and
    `scale (..., K, D)`; a cell's own (`(C, K, ...)`), or each frame's
    gathered from its cell (`(N, K, ...)`)."""

    log_w: Array
    loc: Array
    scale: Array


def reading_noise(params: dict):
    """The per-joint noise of the map's readings of others' demonstrations in
    a draw's `params`: their own (`demo_noise`, when the model learns it), or
    else the map's noise learned on self-observation; None on the visual
    route."""
    return params.get("demo_noise", params.get("noise"))


def draw_observation(features: str, params: dict, y_map, v) -> Observation:
    """`observation` of frames under one posterior draw's `params`: the noise
    of the map's readings of others' demonstrations (`reading_noise`), and
    the draw's frame-dependent noise and shared error where it has them."""
    return observation(
        features, y_map, reading_noise(params), params.get("noise_w"), v,
        params.get("error_factor"),
    )  # fmt: skip


def noise_var(noise, noise_w, v) -> Float[Array, " J"] | Float[Array, "N J"]:
    """The map's measurement variance: one per joint, or per frame and joint
    when it depends on the frame (`noise_w` not None)."""
    return frame_noise(noise, noise_w, v) ** 2


def observation(features: str, y_map, noise, noise_w, v, factor=None) -> Observation:
    """The frames' observation on `features`' route: `v` itself, or the map's
    reading `y_map` (`(N, J)`, f(v)) with the map's noise variance (and its
    error shared across joints, `factor`, where the model has one)."""
    if features == "visual":
        return Observation(v, None)
    return Observation(y_map, noise_var(noise, noise_w, v), factor)


def own_cell_loglik(obs: Observation, mix: Mixture) -> Float[Array, " N"]:
    """log p(frame | its own cell) of every frame, `mix` each frame's cell's
    mixture (`(N, K, ...)`), components marginalised."""
    extra = obs.var if obs.var is None or obs.var.ndim == 1 else obs.var[:, None, :]
    if obs.factor is not None:
        return lowrank_mixture_logpdf(obs.y, mix.log_w, mix.loc, mix.scale**2 + extra, obs.factor)
    return mixture_logpdf(obs.y, mix.log_w, mix.loc, mix.scale, extra)


def every_cell_loglik(
    obs: Observation, mix: Mixture, shift: Float[Array, " D"] | None = None
) -> Float[Array, "C N"]:
    """log p(frame | cell) of every frame under every cell's mixture (`mix`,
    `(C, K, ...)`), frames the minor axis (`model.mixture.cell_logpdf_columns`);
    `shift` is taken off every reading first (a sequence's shared map offset)."""
    y = obs.y if shift is None else obs.y - shift
    if obs.factor is not None:
        # the map's noise per joint (C, 1, K, D), or per frame and joint (C, N, K, D)
        noise = obs.var if obs.var.ndim == 1 else obs.var[:, None, :]
        var = mix.scale[:, None] ** 2 + noise
        comp = lowrank_logpdf(y[None, :, None, :] - mix.loc[:, None], var, obs.factor)
        return logsumexp(mix.log_w[:, None, :] + comp, axis=-1)  # (C, N)
    extra = obs.var if obs.var is None or obs.var.ndim == 1 else obs.var.T
    return cell_logpdf_columns(y.T, mix.log_w, mix.loc, mix.scale, extra)


def trajectory_cell_loglik(
    obs: Observation, mix: Mixture, mask: Array, smooth: float | Array
) -> Float[Array, "C N"]:
    """log p(a sequence's readings | cell) when its frames read one latent
    motor trajectory: under component k the motor state's deviation from
    `loc_k` follows a stationary AR(1) over the frames (sd `scale_k`, lag-one
    correlation `smooth`), and each frame with a hand reads it with the map's
    noise; a frame without one (`mask` False, e.g. the object hides the
    fingers) is not read and borrows from the others through the trajectory.
    One component per sequence, marginalised; joints independent (the map's
    error is diagonal). `smooth` = 0 with one component is the frames
    independent, the frame likelihood summed. A Kalman filter per joint.

    `obs.y (N, T, D)` and `obs.var` `(D,)` or `(N, T, D)` (None: no map noise,
    the visual route), `mask (N, T)`, `mix` every cell's `(C, K, ...)`."""
    y = jnp.moveaxis(obs.y, 1, 0)  # (T, N, D)
    if obs.var is None:
        noise = jnp.zeros_like(y)
    elif obs.var.ndim == 1:
        noise = jnp.broadcast_to(obs.var, y.shape)
    else:
        noise = jnp.moveaxis(obs.var, 1, 0)
    seen = jnp.moveaxis(mask, 1, 0)  # (T, N)
    var = mix.scale[:, :, None, :] ** 2  # (C, K, 1, D)
    loc = mix.loc[:, :, None, :]
    phi = jnp.asarray(smooth, var.dtype)

    def step(carry, inputs):
        m, p, ll = carry  # the deviation's mean and variance given the frames so far
        y_t, r_t, seen_t = inputs
        total = p + r_t
        innovation = y_t - loc - m
        frame = -0.5 * jnp.sum(jnp.log(2 * jnp.pi * total) + innovation**2 / total, axis=-1)
        gain = p / total
        m = jnp.where(seen_t[:, None], m + gain * innovation, m)
        p = jnp.where(seen_t[:, None], (1.0 - gain) * p, p)
        ll = ll + jnp.where(seen_t, frame, 0.0)
        # the next frame's prior: the trajectory moves on
        return (phi * m, phi**2 * p + (1.0 - phi**2) * var, ll), None

    shape = mix.loc.shape[:2] + y.shape[1:]  # (C, K, N, D)
    start = (jnp.zeros(shape), jnp.broadcast_to(var, shape), jnp.zeros(shape[:-1]))
    (_, _, ll), _ = jax.lax.scan(step, start, (y, noise, seen))
    return logsumexp(mix.log_w[:, :, None] + ll, axis=1)  # (C, N)


def nearest_component(
    obs: Observation, mix: Mixture
) -> tuple[Int[Array, " N"], Float[Array, "N K D"]]:
    """Each frame's most responsible component of its own cell's mixture
    (`mix`, `(N, K, ...)`), and every component's predictive variance for it
    (`scale**2` plus the map's noise variance; with an error shared across
    joints, its diagonal, `sum_r factor**2`: the marginal variance, each
    joint on its own)."""
    var = mix.scale**2
    if obs.var is not None:
        var = var + (obs.var if obs.var.ndim == 1 else obs.var[:, None, :])
    if obs.factor is not None:
        var = var + jnp.sum(obs.factor**2, axis=-1)
    return jnp.argmax(mix.log_w + component_logpdf(obs.y, mix.loc, var), axis=-1), var


def replicate_frames(
    rng: np.random.Generator,
    weights: np.ndarray,
    loc: np.ndarray,
    scale: np.ndarray,
    n: int,
    noise_sd: np.ndarray | None = None,
    factor: np.ndarray | None = None,
) -> np.ndarray:
    """`n` frames `(n, D)` drawn from one cell's mixture (`weights (K,)`,
    `loc`, `scale (K, D)`) and, on the mirror route, measured by the map
    (`noise_sd`, `(D,)` or `(n, D)`, and the error shared across joints,
    `factor (D, R)`): the density the frame likelihood is of."""
    w = weights / weights.sum()
    k = rng.choice(len(w), size=n, p=w)
    sample = loc[k] + scale[k] * rng.standard_normal((n, loc.shape[-1]))
    if noise_sd is not None:
        sample = sample + noise_sd * rng.standard_normal(sample.shape)
    if factor is not None:
        sample = sample + rng.standard_normal((n, factor.shape[-1])) @ factor.T
    return sample
