"""Recognition: the posterior probability of each grasp for each sequence,
for every posterior draw, jit-compiled: vectorised across sequences and
frames, and across posterior draws in chunks (`draw_chunk`: a chunk's
hidden activations stay in cache; the whole `(S, N*T, 75)` array would not).

For a sequence with frames t in the window and object o,

    p(g | frames, o) ∝ pi[o, g] * prod_t p(frame_t | g, o)

(naive Bayes over frames, the prior counted once; with
`RecognitionSettings.binocular` the frames of both eyes of a trial, decided
together). The frames' summed
log-likelihood is multiplied by a per-sequence evidence weight (1 is naive
Bayes; `inference.dependence` estimates how much less correlated frames and
dimensions are worth). With an empty object,
o is marginalised under the object prior rho. The study's own formula
multiplies the prior into every frame, which counts the same prior
knowledge T times and drowns the evidence for objects whose affordance is
not certain; it is offered as `prior_per_frame=True`, not as the default.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp
from jaxtyping import Array, Bool, Float, Int

from mirror_neurons.model.joint import ModelConfig, motor_estimates
from mirror_neurons.model.likelihood import (
    Mixture,
    draw_observation,
    every_cell_loglik,
    trajectory_cell_loglik,
)

#: Credible mass of the reported intervals (the spec's 94 %).
INTERVAL = 0.94
#: Posterior draws whose map outputs are computed together: at most
#: `DRAW_CHUNK`, and at most `CHUNK_FRAME_DRAWS` frames times draws, so that a
#: chunk's hidden activations stay in cache (200 draws of 18,432 frames:
#: 18,644 frames/s in chunks of 20 draws, 32,470 in chunks of 5; of 2,304
#: frames, chunks of 20 are fastest).
DRAW_CHUNK = 20
CHUNK_FRAME_DRAWS = 100_000


def draw_chunk(n_frames: int) -> int:
    """Draws per chunk for `n_frames` frames (see `CHUNK_FRAME_DRAWS`)."""
    return max(1, min(DRAW_CHUNK, CHUNK_FRAME_DRAWS // max(n_frames, 1)))


#: Standard-normal nodes over which a sequence's shared map offset is
#: integrated (a fixed, seeded set: recognition is deterministic).
OFFSET_NODES = np.random.default_rng(20261214).standard_normal((16, 15))


def offset_nodes(n_dims: int) -> np.ndarray:
    """`OFFSET_NODES` for a motor space of `n_dims` channels, `(16, n_dims)`."""
    if n_dims == OFFSET_NODES.shape[1]:
        return OFFSET_NODES
    return np.random.default_rng(20261214).standard_normal((16, n_dims))


def pooling(config: ModelConfig) -> np.ndarray:
    """log weights `(G, O, C)` mapping cells to every (grasp, object) pair.

    A pair seen in training uses its own mixture; an unseen pair (e.g. a power
    grasp on the small sphere) borrows the mixtures of the same grasp on the
    other objects, equally weighted, rather than an untrained prior mixture.
    """
    g_n, o_n = config.n_grasps, config.n_objects
    out = np.full((g_n, o_n, config.n_cells), -np.inf)
    for g in range(g_n):
        own = [c for c, (cg, _) in enumerate(config.cells) if cg == g]
        for o in range(o_n):
            if (g, o) in config.cells:
                out[g, o, config.cells.index((g, o))] = 0.0
            elif own:
                out[g, o, own] = -np.log(len(own))
    return out


def pool_gather(config: ModelConfig) -> tuple[np.ndarray, np.ndarray]:
    """`pooling` as a gather: each pair's cells `(G, O, M)` and their log
    weights (-inf where padded), M the most cells a pair pools. Most pairs
    have a cell of their own, so recognition gathers instead of taking a
    log-sum-exp over every cell for every pair."""
    dense = pooling(config)
    m = max(1, int(np.isfinite(dense).sum(axis=-1).max()))
    idx = np.zeros(dense.shape[:2] + (m,), np.int32)
    log_w = np.full(dense.shape[:2] + (m,), -np.inf)
    for g, o in np.ndindex(*dense.shape[:2]):
        cells = np.flatnonzero(np.isfinite(dense[g, o]))
        idx[g, o, : len(cells)] = cells
        log_w[g, o, : len(cells)] = dense[g, o, cells]
    return idx, log_w


@partial(jax.jit, static_argnames=("config", "prior_per_frame", "normalise", "chunk_size"))
def grasp_log_posterior(
    config: ModelConfig,
    draws: dict,
    v: Float[Array, "N T D"],
    mask: Bool[Array, "N T"],
    obj: Int[Array, " N"],
    prior_per_frame: bool = False,
    normalise: bool = True,
    weight: Float[Array, " N"] | None = None,
    chunk_size: int | None = None,
    group: Int[Array, " N"] | None = None,
    smooth: float | None = None,
) -> Float[Array, "S N G"]:
    """log p(g | frames, object) for every draw, sequence and grasp.

    **Arguments:**

    - `draws`: posterior draws, each site with a leading draw axis `S`.
    - `v`: whitened visual features of the window (zeros where masked).
    - `mask`: which frames count (a hand was found, inside the window).
    - `obj`: object index, or -1 to marginalise the object.
    - `weight`: each sequence's evidence weight (None: 1, naive Bayes).
    - `chunk_size`: draws whose map outputs are computed together (None:
      `draw_chunk` of the frames); the result does not depend on it.
    - `smooth`: None reads the frames as independent draws of the cell's
      mixture; a lag-one correlation in [0, 1) reads each sequence as one
      latent trajectory (`model.likelihood.trajectory_cell_loglik`).
    - `group`: sequences decided together (the eyes of a binocular trial),
      as ids in [0, N): each sequence gets its group's posterior, their
      weighted frame evidence summed under one prior (None: each alone).
    - `normalise`: False returns log p(g, frames | object) up to a constant per
      sequence, so that the caller can normalise in float64 (a confident
      posterior's log probability is below float32's resolution near 0).
    """
    n, t, d = v.shape
    pool_idx, pool_w = pool_gather(config)
    motor = config.features == "motor"
    shared = offset_nodes(config.n_dims) if config.shared_offset else np.zeros((1, config.n_dims))
    z = jnp.asarray(shared)

    flat = v.reshape(n * t, d)
    g_n, o_n = config.n_grasps, config.n_objects

    def one(params, y):
        # Frames are the minor axis throughout (see `cell_logpdf_columns`).
        log_w = jnp.log(params["weights"])
        obs = draw_observation(config.features, params, y, flat)
        mix = Mixture(log_w, params["loc"], params["scale"])
        if smooth is not None:
            # One trajectory per sequence and cell, pooled to the (grasp, object) pairs.
            seq_obs = obs._replace(
                y=obs.y.reshape(n, t, -1),
                var=obs.var if obs.var is None or obs.var.ndim == 1 else obs.var.reshape(n, t, -1),
            )
            cell_seq = trajectory_cell_loglik(seq_obs, mix, mask, smooth)  # (C, N)
            return finish(params, to_pairs(cell_seq[None]))  # (1, G, O, N)
        if motor:
            # The map's error is partly shared by a sequence's frames: integrate
            # that offset out (fixed Gauss-Hermite-like nodes), frames independent
            # given it. Without it naive Bayes counts one error T times.
            shifts = z * params["offset"] if config.shared_offset else z  # (L, J)
            cell_ll = jax.vmap(lambda sh: every_cell_loglik(obs, mix, sh))(shifts)  # (L, C, N*T)
        else:
            cell_ll = every_cell_loglik(obs, mix)[None]
        pair_ll = to_pairs(cell_ll).reshape(-1, g_n, o_n, n, t)
        per_node = jnp.sum(jnp.where(mask, pair_ll, 0.0), axis=-1)  # (L, G, O, N)
        return finish(params, per_node)

    def to_pairs(cell_ll):
        # (L, C, F) log-likelihoods of cells -> (L, G, O, F) of (grasp, object) pairs.
        pair = cell_ll[:, pool_idx] + pool_w[..., None]  # (L, G, O, M, F)
        return pair[:, :, :, 0] if pool_w.shape[-1] == 1 else logsumexp(pair, axis=3)

    def finish(params, per_node):
        # Weighted evidence (L, G, O, N) -> the log posterior of each grasp (N, G).
        if weight is not None:
            per_node = per_node * weight
        seq_ll = logsumexp(per_node, axis=0) - jnp.log(per_node.shape[0])  # (G, O, N)
        frames = mask.sum(axis=1)
        if group is not None:
            seq_ll = together(seq_ll)
            frames = together(frames)
        times = frames if prior_per_frame else 1.0
        joint = seq_ll + times * jnp.log(params["pi"]).T[..., None]  # (G, O, N)
        known = jnp.take_along_axis(joint, jnp.maximum(obj, 0)[None, None, :], axis=1)[:, 0]
        unknown = logsumexp(joint + jnp.log(params["rho"])[None, :, None], axis=1)
        logp = jnp.where(obj >= 0, known, unknown).T  # (N, G)
        return logp - logsumexp(logp, axis=1, keepdims=True) if normalise else logp

    def together(x):
        # Each sequence's value summed over its group, given back to each (last axis).
        summed = jax.ops.segment_sum(jnp.moveaxis(x, -1, 0), group, num_segments=n)
        return jnp.moveaxis(summed[group], 0, -1)

    def chunk(params):
        # The map runs on a chunk of draws at once, then the mixtures per draw.
        y = motor_estimates(params, flat) if motor else jnp.zeros((len(params["pi"]), 0))
        return jax.vmap(one)(params, y)

    s = len(draws["pi"])
    size = draw_chunk(n * t) if chunk_size is None else chunk_size
    full = s - s % size
    parts = []
    if full:
        stacked = {k: x[:full].reshape(-1, size, *x.shape[1:]) for k, x in draws.items()}
        parts.append(jax.lax.map(chunk, stacked).reshape(full, n, -1))
    if full < s:
        parts.append(chunk({k: x[full:] for k, x in draws.items()}))
    return jnp.concatenate(parts) if len(parts) > 1 else parts[0]


class Recognition(NamedTuple):
    """Per-sequence result.

    - `mean`: `(N, G)` posterior mean of p(g | frames, object).
    - `lower`, `upper`: `(N, G)` 94 % equal-tailed interval over draws.
    - `decision`: `(N,)` MAP grasp index (argmax of the mean).
    - `uncertain`: `(N,)` whether the decision's interval straddles the
      decision boundary (more than 3 % of draws would decide otherwise).
    - `draws`: `(S, N, G)` the probabilities per draw.
    - `log_draws`: `(S, N, G)` their logarithms, float64.
    """

    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    decision: np.ndarray
    uncertain: np.ndarray
    draws: np.ndarray
    log_draws: np.ndarray


def _quantiles(x: np.ndarray, qs: tuple[float, ...], axis: int = 0) -> list[np.ndarray]:
    """`np.quantile(x, q, axis=axis)` for each q (its default, linear method,
    to the bit) from one sort: `np.quantile`'s own checks cost more than the
    sort for the few hundred draws of a recognition."""
    xs = np.moveaxis(np.sort(x, axis=axis), axis, 0)
    last = len(xs) - 1
    out = []
    for q in qs:
        pos = q * last
        j = min(int(np.floor(pos)), last)
        g = pos - j
        a, b = xs[j], xs[min(j + 1, last)]
        diff = b - a
        # numpy's lerp: from the nearer end, so that g = 0 and g = 1 are exact.
        out.append(b - diff * (1.0 - g) if g >= 0.5 else a + diff * g)
    return out


def _argmax_first(x: np.ndarray) -> np.ndarray:
    """`x.argmax(axis=0)` (ties to the first) for a short leading axis, as
    elementwise comparisons of its slabs."""
    best, idx = x[0], np.zeros(x.shape[1:], np.intp)
    for g in range(1, len(x)):
        better = x[g] > best
        best = np.where(better, x[g], best)
        idx = np.where(better, g, idx)
    return idx


def recognition_of(log_probs: np.ndarray) -> Recognition:
    """Posterior summary of `(S, N, G)` grasp log probabilities (normalised
    here, in float64, if they are not yet).

    The work is laid out grasps first, `(G, S, N)`: every reduction over the
    few grasps is then an elementwise operation on long slabs, where numpy's
    reductions over a last axis of 2 cost ~50x more (the same numbers, to the
    bit, as the `(S, N, G)` layout: the sums run in the same order)."""
    lp = np.ascontiguousarray(np.moveaxis(np.asarray(log_probs, np.float64), -1, 0))
    top = lp.max(axis=0)
    lp = lp - (top + np.log(np.exp(lp - top).sum(axis=0)))
    probs = np.exp(lp)
    mean = probs.mean(axis=1).T  # (N, G)
    tail = (1.0 - INTERVAL) / 2.0
    lower, upper = _quantiles(probs, (tail, 1.0 - tail), axis=1)
    decision = mean.argmax(axis=1)
    flips = (_argmax_first(probs) != decision[None]).mean(axis=0)
    return Recognition(
        mean,
        lower.T,
        upper.T,
        decision,
        flips > tail,
        np.moveaxis(probs, 0, -1),
        np.moveaxis(lp, 0, -1),
    )
