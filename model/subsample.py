"""A plate's random subsample, the integers numpyro draws, without its loop.

numpyro draws a plate's subsample on a CPU as the last places of a
Fisher-Yates shuffle of `arange(size)` (`numpyro.primitives._subsample_fn`):
step t swaps place i_t = size - 1 - t with a place j_t drawn uniformly in
[0, i_t] by the t-th key of `split(rng_key, subsample_size)`. That is a
loop of `subsample_size` dependent steps inside every SVI step.

`fisher_yates_subsample` computes the same integers from the same draws
without it. Place i_t is never touched after step t, so the subsample's
entry for step t is what place j_t held just before it: j_t itself if no
earlier step wrote there, else what the last earlier step s that swapped
j_t brought in from its own place i_s. What i_s held before step s is, in
turn, i_s or what the last step before s that swapped i_s brought, so that
each entry is the end of a chain of earlier steps: one sort finds the
first link, a scatter the others, and pointer jumping the chain's end.

`numpyro_subsample` puts it in the place of numpyro's draw for the plates
made inside it (on a CPU, where numpyro's own draw is the loop).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax, random
from jaxtyping import Array, Int
from numpyro.primitives import Messenger, _subsample_fn


def fisher_yates_subsample(
    size: int, subsample_size: int, rng_key: Array | None = None
) -> Int[Array, " subsample_size"]:
    """`subsample_size` distinct indices in [0, size): numpyro's CPU
    subsample of a plate of `size` for `rng_key`, to the integer."""
    if rng_key is None:
        # A plate's draw always has a key under numpyro's `seed`: a missing one
        # is refused by numpyro's own function, with its message.
        return _subsample_fn(size, subsample_size, rng_key)
    k = subsample_size
    t = jnp.arange(k)
    i = size - 1 - t
    keys = random.split(rng_key, k)
    j = jax.vmap(lambda key, bound: random.randint(key, (), 0, bound))(keys, i + 1)

    # The last earlier step that swapped place j_t: sorted by (j, t), the
    # neighbour before a step with the same place.
    if size * k < 2**32:  # one unsigned key sorts much faster than two
        order = lax.sort(j.astype(jnp.uint32) * k + t.astype(jnp.uint32))
        j_sorted, t_sorted = (order // k).astype(t.dtype), (order % k).astype(t.dtype)
    else:
        j_sorted, t_sorted = lax.sort((j, t), num_keys=2)
    same = j_sorted[1:] == j_sorted[:-1]
    first = jnp.full(k, -1).at[t_sorted[1:]].set(jnp.where(same, t_sorted[:-1], -1))

    # The last earlier step that swapped place i_s (every step that swaps i_s
    # as its j comes before s; a step swapping a place with itself moves nothing).
    last = jnp.full(size, -1).at[j].max(jnp.where(j != i, t, -1))
    link = last[i]
    # What place i_s held before step s: i_r, r the end of s's chain of links.
    end = jnp.where(link < 0, t, link)
    for _ in range(max(math.ceil(math.log2(k)), 1)):
        end = end[end]
    held = size - 1 - end

    entry = jnp.where(first < 0, j, held[jnp.maximum(first, 0)])
    return entry[::-1]  # place size - k first, as numpyro's `val[-k:]`


class numpyro_subsample(Messenger):  # noqa: N801 (used as a handler, as numpyro's are)
    """Inside it, a plate made with `subsample_size` draws its indices by
    `fisher_yates_subsample` where numpyro would run its loop (a CPU)."""

    def process_message(self, msg):
        # The handler stays on for the plate's body: only the plate's draw is asked
        # for the backend.
        if msg["type"] == "plate" and msg["fn"] is _subsample_fn:
            if jax.default_backend() == "cpu":
                msg["fn"] = fisher_yates_subsample
