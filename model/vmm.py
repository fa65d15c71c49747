"""The visuo-motor map: one small network per finger joint, batched.

The source study trains 15 separate networks, each with 15 inputs, 5 tanh
hidden units and 1 output. Stacking their weights on a leading joint axis
gives one batched network whose forward pass is two einsums.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float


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


def n_weights(n_joints: int, n_hidden: int, n_inputs: int) -> int:
    """Number of parameters of the batched map."""
    return n_joints * (n_hidden * n_inputs + 2 * n_hidden + 1)
