"""The visuo-motor map: one small network per finger joint, batched, or one
deeper network shared by all joints.

The source study trains 15 separate networks, each with 15 inputs, 5 tanh
hidden units and 1 output. Stacking their weights on a leading joint axis
gives one batched network whose forward pass is two matrix products.

The shared map (`DeepWeights`) is ours: tanh layers common to every joint,
so that the joints' outputs share what the hidden units learn about the
hand (fingers flex together), then one linear output per joint.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

LOG_2PI = 1.8378770664093453


class VMMWeights(NamedTuple):
    """Weights of J per-joint networks with H hidden units and D inputs.

    - `w1`: `(J, H, D)`, `b1`: `(J, H)`, `w2`: `(J, H)`, `b2`: `(J,)`.
    Leading batch dimensions (posterior draws) are allowed on every field.
    """

    w1: Float[Array, "... J H D"]
    b1: Float[Array, "... J H"]
    w2: Float[Array, "... J H"]
    b2: Float[Array, "... J"]


def vmm_forward(weights: VMMWeights, v: Float[Array, "N D"]) -> Float[Array, "N J"]:
    """Motor estimate f(v) of every frame, in standardised motor units."""
    j, h, d = weights.w1.shape
    # One (N, D) x (D, J*H) product is much faster on CPU than a 3-index einsum.
    pre = v @ weights.w1.reshape(j * h, d).T + weights.b1.reshape(j * h)
    hidden = jnp.tanh(pre).reshape(v.shape[0], j, h)
    return jnp.sum(hidden * weights.w2, axis=-1) + weights.b2


class DeepWeights(NamedTuple):
    """Weights of one shared tanh network: `layers[i] = (w (D_i, D_i+1), b (D_i+1,))`,
    the last layer linear. Leading batch dimensions are not allowed."""

    layers: tuple[tuple[Array, Array], ...]


def deep_forward(weights: DeepWeights, v: Float[Array, "N D"]) -> Float[Array, "N J"]:
    """Motor estimate of the shared map, in standardised motor units."""
    h = v
    for w, b in weights.layers[:-1]:
        h = jnp.tanh(h @ w + b)
    w, b = weights.layers[-1]
    return h @ w + b


def map_forward(weights: VMMWeights | DeepWeights, v: Float[Array, "N D"]) -> Float[Array, "N J"]:
    """Either map's output f(v)."""
    return deep_forward(weights, v) if isinstance(weights, DeepWeights) else vmm_forward(weights, v)


NOISE_RANGE = 2.0  # the most the frames move the map's log noise either way


def frame_noise(
    noise: Float[Array, " J"], noise_w: Float[Array, "D J"] | None, v: Float[Array, "N D"]
) -> Float[Array, " J"] | Float[Array, "N J"]:
    """The map's noise sd on each frame: `noise` itself, or, when the map
    also says how sure it is (`noise_w`), widened or narrowed by
    `exp(r tanh(v noise_w / r))` with `r = NOISE_RANGE`: log-linear in the
    visual features near the training frames, and never more than `e**r`
    times either way on frames unlike them."""
    if noise_w is None:
        return noise
    return noise * jnp.exp(NOISE_RANGE * jnp.tanh(v @ noise_w / NOISE_RANGE))


def frame_loglik(
    residual: Float[Array, "N J"], noise: Float[Array, " J"] | Float[Array, "N J"]
) -> Float[Array, " N"]:
    """log N(residual | 0, diag(noise**2)) of every frame (no shared offset);
    `noise` is one per joint or one per frame and joint."""
    return -0.5 * jnp.sum((residual / noise) ** 2 + 2.0 * jnp.log(noise) + LOG_2PI, axis=-1)


def n_weights(n_joints: int, n_hidden: int, n_inputs: int) -> int:
    """Number of parameters of the batched map."""
    return n_joints * (n_hidden * n_inputs + 2 * n_hidden + 1)


def shared_error_loglik(
    residual: Float[Array, "N J"],
    sequence: Int[Array, " N"],
    noise: Float[Array, " J"],
    offset: Float[Array, " J"],
    mask: Bool[Array, " N"] | None = None,
) -> Float[Array, ""]:
    """log density of the map's errors when frames of a sequence share one.

    Within a sequence s, residual[t, j] = b[s, j] + e[t, j] with the shared
    offset b ~ N(0, offset_j**2) and e ~ N(0, noise_j**2): per joint the
    residuals are jointly Gaussian with covariance noise**2 I + offset**2 11'.
    The closed form (Sherman-Morrison) needs only per-sequence sums.

    **Arguments:**

    - `residual`: `(N, J)` motor state minus the map's output.
    - `sequence`: `(N,)` sequence index of every frame, in `[0, N)`.
    - `mask`: `(N,)` frames that count (default all).
    """
    n = residual.shape[0]
    w = jnp.ones(n) if mask is None else mask.astype(residual.dtype)
    s1 = jax.ops.segment_sum(residual * w[:, None], sequence, num_segments=n)  # (S, J)
    s2 = jax.ops.segment_sum(residual**2 * w[:, None], sequence, num_segments=n)
    t = jax.ops.segment_sum(w, sequence, num_segments=n)[:, None]  # (S, 1)
    a, b = noise**2, offset**2
    denom = a + t * b
    logdet = (t - 1.0) * jnp.log(a) + jnp.log(denom)  # 0 for empty segments
    quad = (s2 - b * s1**2 / denom) / a
    return -0.5 * jnp.sum(t * LOG_2PI + logdet + quad)
