"""Diagonal Gaussian mixtures, marginalised exactly with logsumexp.

`mixture_logpdf` optionally adds a per-dimension variance to every
component: that is the analytic convolution of the mixture with the
visuo-motor map's Gaussian measurement noise, which marginalises a latent
motor state m out of p(f(v) | m) p(m | grasp, object).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp
from jaxtyping import Array, Float

LOG_2PI = 1.8378770664093453


def component_logpdf(
    x: Float[Array, "N D"],
    loc: Float[Array, "N K D"] | Float[Array, "K D"],
    var: Float[Array, "N K D"] | Float[Array, "K D"],
) -> Float[Array, "N K"]:
    """log N(x | loc_k, diag(var_k)) for every frame and component."""
    diff = x[..., None, :] - loc
    return -0.5 * jnp.sum(diff**2 / var + jnp.log(var) + LOG_2PI, axis=-1)


def lowrank_logpdf(
    diff: Float[Array, "*batch D"], var: Float[Array, "*batch D"], factor: Float[Array, "D R"]
) -> Float[Array, "*batch"]:
    """log N(diff | 0, diag(var) + factor factor') by the Woodbury identity:
    the map's error shared across joints (`factor`, rank R) on top of each
    joint's own (`var`); `var` broadcasts against `diff`."""
    wd = factor / var[..., :, None]  # (..., D, R): diag(var)^-1 F
    cap = jnp.eye(factor.shape[-1]) + jnp.einsum("...dr,ds->...rs", wd, factor)  # (..., R, R)
    u = jnp.einsum("...d,...dr->...r", diff, wd)  # F' diag(var)^-1 diff
    quad = jnp.sum(diff**2 / var, axis=-1) - jnp.einsum(
        "...r,...r->...", u, jnp.linalg.solve(cap, u[..., None])[..., 0]
    )
    logdet = jnp.sum(jnp.log(var), axis=-1) + jnp.linalg.slogdet(cap)[1]
    return -0.5 * (quad + logdet + diff.shape[-1] * LOG_2PI)


def lowrank_mixture_logpdf(
    x: Float[Array, "N D"],
    log_weights: Float[Array, "N K"] | Float[Array, " K"],
    loc: Float[Array, "N K D"] | Float[Array, "K D"],
    var: Float[Array, "N K D"] | Float[Array, "K D"],
    factor: Float[Array, "D R"],
) -> Float[Array, " N"]:
    """log sum_k w_k N(x | loc_k, diag(var_k) + factor factor'): a diagonal
    mixture convolved with a map error that is low rank plus diagonal."""
    comp = lowrank_logpdf(x[..., None, :] - loc, var, factor)  # (N, K)
    return logsumexp(log_weights + comp, axis=-1)


def pad_components(weights: np.ndarray, loc: np.ndarray, scale: np.ndarray, k: int):
    """A mixture's parameters (numpy: `weights (..., K)`, `loc`, `scale`
    `(..., K, D)`) with components of zero weight appended up to `k` (at the
    origin, unit scale): the same mixture in a fixed shape (their log weight
    is -inf: they add 0 to every density)."""
    extra = k - weights.shape[-1]
    if extra < 0:
        raise ValueError(f"{weights.shape[-1]} components do not fit in {k}")

    def pad(x, fill, axis):
        widths = [(0, 0)] * x.ndim
        widths[axis] = (0, extra)
        return np.pad(x, widths, constant_values=fill)

    return pad(weights, 0, -1), pad(loc, 0, -2), pad(scale, 1, -2)


def mixture_logpdf(
    x: Float[Array, "N D"],
    log_weights: Float[Array, "N K"] | Float[Array, " K"],
    loc: Float[Array, "N K D"] | Float[Array, "K D"],
    scale: Float[Array, "N K D"] | Float[Array, "K D"],
    extra_var: Float[Array, " D"] | Float[Array, "N 1 D"] | None = None,
) -> Float[Array, " N"]:
    """log sum_k w_k N(x | loc_k, diag(scale_k**2 + extra_var)); `extra_var`
    is one per dimension or one per frame and dimension."""
    var = scale**2 if extra_var is None else scale**2 + extra_var
    return logsumexp(log_weights + component_logpdf(x, loc, var), axis=-1)


def cell_logpdf_columns(
    xt: Float[Array, "D N"],
    log_weights: Float[Array, "C K"],
    loc: Float[Array, "C K D"],
    scale: Float[Array, "C K D"],
    extra_var: Float[Array, " D"] | Float[Array, "D N"] | None = None,
) -> Float[Array, "C N"]:
    """Mixture log density of every frame (a column of `xt`) under every
    cell's mixture, `(D, N) -> (C, N)`.

    The quadratic form is expanded into two matrix products, so no
    `(C, K, D, N)` array is ever formed. Frames are the minor axis: with a
    handful of cells and components an `(N, C)` layout has too short a
    minor axis to vectorise over, and the log-sum-exps that follow would
    dominate recognition.

    `extra_var` of one variance per frame and dimension, `(D, N)`, does not
    factor so: the `(C K, D, N)` terms are then formed in full."""
    c, k, d = loc.shape
    if extra_var is not None and extra_var.ndim == 2:
        var = scale.reshape(c * k, d, 1) ** 2 + extra_var  # (C K, D, N)
        diff = xt - loc.reshape(c * k, d, 1)
        comp = -0.5 * (jnp.sum(diff**2 / var + jnp.log(var), axis=1) + d * LOG_2PI)
        return logsumexp(log_weights[..., None] + comp.reshape(c, k, -1), axis=1)
    var = scale**2 if extra_var is None else scale**2 + extra_var
    prec = 1.0 / var  # (C, K, D)
    const = jnp.sum(loc**2 * prec + jnp.log(var) + LOG_2PI, axis=-1).reshape(c * k, 1)
    quad = prec.reshape(c * k, d) @ (xt**2) - 2.0 * (loc * prec).reshape(c * k, d) @ xt
    comp = (-0.5 * (quad + const)).reshape(c, k, xt.shape[1])
    return logsumexp(log_weights[..., None] + comp, axis=1)


def _root(parent: dict, k):
    while parent[k] != k:
        k = parent[k]
    return k


def count_modes(
    weights: np.ndarray, loc: np.ndarray, scale: np.ndarray, threshold: float = 0.05
) -> np.ndarray:
    """Number of modes of each mixture, label-invariant.

    Components holding less than `threshold` of the weight are dropped; the
    rest are grouped when their means are closer than two (root-mean-square)
    standard deviations in the standardised distance, the separation below
    which two equal Gaussians make a single mode. Surplus components that
    duplicate one cluster therefore count once.

    **Arguments:** `weights (..., K)`, `loc (..., K, D)`, `scale (..., K, D)`.
    **Returns:** `(...)` integer mode counts.
    """
    weights, loc, scale = (np.asarray(a, float) for a in (weights, loc, scale))
    flat_w = weights.reshape(-1, weights.shape[-1])
    flat_l = loc.reshape(-1, *loc.shape[-2:])
    flat_s = scale.reshape(-1, *scale.shape[-2:])
    out = np.zeros(len(flat_w), int)
    for i, (w, mu, sd) in enumerate(zip(flat_w, flat_l, flat_s, strict=True)):
        keep = np.flatnonzero(w >= threshold)
        parent = {k: k for k in keep}
        for a in keep:
            for b in keep:
                if a < b:
                    pooled = np.sqrt((sd[a] ** 2 + sd[b] ** 2) / 2.0)
                    if np.linalg.norm((mu[a] - mu[b]) / pooled) < 2.0:
                        parent[_root(parent, b)] = _root(parent, a)
        out[i] = len({_root(parent, k) for k in keep})
    return out.reshape(weights.shape[:-1])
