"""The affordance prior's exact posterior (canonical neurons, p(grasp | object)).

With every training sequence's grasp and object observed, the affordance
prior pi, its concentration alpha and the object prior rho appear in no
other factor of the joint model, so their posteriors are conjugate and
exact whatever the rest of the fit does: a mixture of Dirichlets over a
grid of alpha (`model.joint.LOG_ALPHA_GRID`), or one Dirichlet when the
concentration is fixed. Every fit reports these, and draws pi and rho
from them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import betainc

from mirror_neurons.data.recording import SequenceInfo
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference import prng
from mirror_neurons.inference.shapes import in_blocks
from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import LOG_ALPHA_GRID, ModelData


def label_counts(config: ModelConfig, data: ModelData) -> tuple[np.ndarray, np.ndarray]:
    """Training trials per (object, grasp) `(O, G)` and per object `(O,)`; a
    trial's cameras count one grasp between them (`seq_weight`)."""
    once = np.ones(len(data.seq_object)) if data.seq_weight is None else np.asarray(data.seq_weight)
    pairs = np.zeros((config.n_objects, config.n_grasps))
    if data.seq_grasp is not None:
        np.add.at(pairs, (np.asarray(data.seq_object), np.asarray(data.seq_grasp)), once)
    return pairs, np.bincount(np.asarray(data.seq_object), once, minlength=config.n_objects)


def by_object_and_grasp(labels, table: np.ndarray) -> dict[str, dict[str, float]]:
    """An `(O, G)` table keyed by the labels' names: {object: {grasp: value}}."""
    return {
        labels.objects[o]: dict(zip(labels.grasps, map(float, row), strict=True))
        for o, row in enumerate(table)
    }


_lgamma = np.vectorize(math.lgamma, otypes=[float])


class AffordancePosterior(NamedTuple):
    """The affordance prior's exact posterior given the training labels.

    Each pi[o] is Dirichlet(alpha + counts[o]) given the concentration
    alpha; alpha's own posterior (when it is learned) is one-dimensional and
    is held on a grid, so the posterior of pi is a mixture of Dirichlets
    over that grid. A fixed concentration is a grid of one point.

    **Fields:** `counts` `(O, G)` training trials; `alpha` `(A,)` and
    `weight` `(A,)` (summing to 1).
    """

    counts: np.ndarray
    alpha: np.ndarray
    weight: np.ndarray

    def mean(self) -> np.ndarray:
        """The posterior mean of pi `(O, G)`."""
        a = self.alpha[:, None, None]
        conc = a + self.counts
        return np.einsum("a,aog->og", self.weight, conc / conc.sum(-1, keepdims=True))

    def interval(self, prob: float = 0.94) -> np.ndarray:
        """Each pi[o, g]'s shortest interval holding `prob` `(O, G, 2)`, from
        the mixture's exact CDF on 2,001 points of x (the grid of alpha
        taken five points at a time, negligible weights dropped)."""
        weight, alpha = self.weight, self.alpha
        if len(alpha) > 1:
            keep = weight > 1e-9 * weight.max()
            weight, alpha = weight[keep], alpha[keep]
            pad = -len(alpha) % 5
            weight = np.pad(weight, (0, pad)).reshape(-1, 5)
            alpha = np.pad(alpha, (0, pad), mode="edge").reshape(-1, 5)
            alpha = (weight * alpha).sum(1) / np.maximum(weight.sum(1), 1e-300)
            weight = weight.sum(1)
        a = alpha[:, None, None] + self.counts  # (A, O, G)
        b = a.sum(-1, keepdims=True) - a
        x = np.linspace(0.0, 1.0, 2_001)
        each = _cdf_rows(a.reshape(-1), b.reshape(-1), x).reshape(a.shape + x.shape)
        cdf = np.einsum("a,aogx->ogx", weight / weight.sum(), each)
        out = np.empty(self.counts.shape + (2,))
        for o, g in np.ndindex(self.counts.shape):
            out[o, g] = shortest_interval(x, cdf[o, g], prob)
        return out

    def draw(self, key, shape: tuple) -> tuple[np.ndarray | None, np.ndarray]:
        """Draws of alpha `shape` (None when it is fixed) and of pi `shape + (O, G)`.
        They are drawn as one flat batch and shaped after (the same numbers:
        jax's samplers lay a batch out flat), so that one program serves
        every shape of as many draws."""
        shape, n = tuple(shape), math.prod(shape)
        if len(self.alpha) == 1:
            conc = np.asarray(self.counts + self.alpha[0], np.float32)
            pi = _dirichlet(key, conc, (n,) + conc.shape[:1])
            return None, np.asarray(pi).reshape(shape + conc.shape)
        weight, alpha, counts = (
            np.asarray(x, np.float32) for x in (self.weight, self.alpha, self.counts)
        )
        alpha, pi = _mixed_dirichlet(key, weight, alpha, counts, (n,))
        return np.asarray(alpha).reshape(shape), np.asarray(pi).reshape(shape + counts.shape)


def affordance_posterior(
    counts: np.ndarray,
    concentration: float | None = None,
    rate: float = 1.0,
    log_prior: Callable[[np.ndarray], np.ndarray] | None = None,
) -> AffordancePosterior:
    """The exact posterior of the affordance prior given trial `counts`
    `(O, G)`: with the concentration fixed, or learned under an
    `Exponential(rate)` prior (`model.joint`), its marginal likelihood being
    each object's Dirichlet-multinomial (the counts' order aside).

    `log_prior`, if given, replaces the Exponential: the log density of
    alpha (up to a constant) at an array of alphas, to measure how much the
    hyperprior matters."""
    counts = np.asarray(counts, float)
    if concentration is not None:
        return AffordancePosterior(counts, np.array([float(concentration)]), np.ones(1))
    alpha = np.exp(LOG_ALPHA_GRID)[:, None]
    g = counts.shape[1]
    n = counts.sum(-1)
    per_grasp = _lgamma(counts[None] + alpha[..., None]) - _lgamma(alpha[..., None])  # (A, O, G)
    loglik = (_lgamma(g * alpha) - _lgamma(n + g * alpha) + per_grasp.sum(-1)).sum(-1)
    log_density = -rate * alpha[:, 0] if log_prior is None else log_prior(alpha[:, 0])
    # A uniform grid in log alpha: the density in alpha times alpha.
    log_post = loglik + log_density + LOG_ALPHA_GRID
    weight = np.exp(log_post - log_post.max())
    return AffordancePosterior(counts, alpha[:, 0], weight / weight.sum())


@jax.jit
def _betainc_rows(a, b, x):
    return betainc(a[:, None], b[:, None], x[None, :])


#: Rows of `_cdf_rows` per call of one program.
CDF_BLOCK = 512


def _cdf_rows(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Beta(a[i], b[i])'s CDF at the points `x` `(N, X)`, float64, for
    `a`, `b` `(N,)` in blocks of `CDF_BLOCK` rows, the last padded with
    Beta(1, 1) (`inference.shapes`): one program for any N."""
    x = np.asarray(x, np.float32)
    ab = (np.asarray(a, np.float32), np.asarray(b, np.float32))
    return in_blocks(lambda a, b: _betainc_rows(a, b, x), ab, CDF_BLOCK, fill=1.0).astype(float)


@partial(jax.jit, static_argnums=(2,))
def _dirichlet(key, conc, shape: tuple):
    return jax.random.dirichlet(key, conc, shape)


@partial(jax.jit, static_argnums=(4,))
def _mixed_dirichlet(key, weight, alpha, counts, shape: tuple):
    """alpha from its grid by `weight`, then pi ~ Dirichlet(alpha + counts):
    `shape` and `shape + (O, G)`."""
    key_alpha, key_pi = jax.random.split(key)
    which = jax.random.choice(key_alpha, len(alpha), shape, p=weight)
    a = alpha[which]
    return a, jax.random.dirichlet(key_pi, a[..., None, None] + counts)


def conjugate_posterior(
    config: ModelConfig, data: ModelData
) -> tuple[AffordancePosterior, np.ndarray]:
    """The exact posteriors of the affordance prior pi (`AffordancePosterior`)
    and of the object prior rho (Dirichlet concentrations `(O,)`): the
    priors' updated by the trials counted (`label_counts`).

    With every training sequence's grasp and object observed, pi, its
    concentration and rho appear in no other factor of the model, so these
    are their exact posteriors whatever the rest of the model does."""
    pairs, objects = label_counts(config, data)
    pi = affordance_posterior(pairs, config.affordance_concentration, config.affordance_rate)
    return pi, objects + 1.0


def affordance_summary(labels, pi: AffordancePosterior) -> dict[str, dict]:
    """`fit`'s diagnostics of the affordance prior from its exact posterior:
    the posterior mean and 94 % shortest interval of each p(grasp | object)
    and the trials counted, each as {object: {grasp: value}}, and the
    concentration's posterior mean and 94 % interval (a point when fixed)."""
    cdf = np.cumsum(pi.weight)
    lo, hi = (float(pi.alpha[min(np.searchsorted(cdf, q), len(cdf) - 1)]) for q in (0.03, 0.97))
    return {
        "pi_mean": by_object_and_grasp(labels, pi.mean()),
        "pi_interval_94": {
            o: dict(zip(labels.grasps, row, strict=True))
            for o, row in zip(labels.objects, pi.interval(0.94).tolist(), strict=True)
        },
        "pi_trials": by_object_and_grasp(labels, pi.counts),
        "affordance_concentration": {
            "learned": len(pi.alpha) > 1,
            "mean": float(pi.weight @ pi.alpha),
            "interval_94": [lo, hi],
        },
    }


def affordance_from_labels(
    demos: list[SequenceInfo],
    concentration: float | None = ModelConfig.affordance_concentration,
    rate: float = ModelConfig.affordance_rate,
) -> dict[str, dict]:
    """The affordance prior's exact posterior from demonstrations' labels
    alone (`affordance_summary`): what `fit` on them reports, without their
    frames (see `conjugate_posterior`)."""
    labels = ds.labels_of(demos)
    grasp, obj, once = ds.sequence_labels(labels, demos)
    pairs = np.zeros((len(labels.objects), len(labels.grasps)))
    np.add.at(pairs, (obj, grasp), once)
    return affordance_summary(labels, affordance_posterior(pairs, concentration, rate))


def beta_interval(a: float, b: float, prob: float = 0.94) -> tuple[float, float]:
    """The shortest interval holding `prob` of Beta(a, b) (its highest-density
    interval, Beta being unimodal for a, b >= 1), from the exact CDF: the
    marginal of one grasp under a Dirichlet posterior is Beta(its
    concentration, the others')."""
    x = np.linspace(0.0, 1.0, 100_001)
    return shortest_interval(
        x, np.asarray(betainc(float(a), float(b), jnp.asarray(x)), float), prob
    )


def shortest_interval(x: np.ndarray, cdf: np.ndarray, prob: float) -> tuple[float, float]:
    """The shortest interval holding `prob` of a distribution on [0, 1] given
    its CDF at the points `x`: of the intervals from each of 2,001 lower
    tails in [0, 1 - prob], the narrowest (inverting the CDF by
    interpolation)."""
    low = np.linspace(0.0, 1.0 - prob, 2_001)
    lo, hi = np.interp(low, cdf, x), np.interp(low + prob, cdf, x)
    best = int(np.argmin(hi - lo))
    return float(lo[best]), float(hi[best])


def conjugate_draws(key, config: ModelConfig, data: ModelData, shape: tuple) -> dict:
    """Draws `shape + (O, G)` of pi (and `shape` of its concentration, when
    learned) and `shape + (O,)` of rho from their exact posteriors
    (`conjugate_posterior`)."""
    key_pi, key_rho = prng.split(key)
    pi_post, rho = conjugate_posterior(config, data)
    alpha, pi = pi_post.draw(key_pi, shape)
    rho = np.asarray(rho, np.float32)
    if len(rho) == 1:  # one object: rho is 1 (what the sampler gives, to the bit)
        rho_draws = np.ones(tuple(shape) + (1,), np.float32)
    else:
        rho_draws = np.asarray(_dirichlet(key_rho, rho, (math.prod(shape),)))
        rho_draws = rho_draws.reshape(tuple(shape) + rho.shape)
    draws = {"pi": pi, "rho": rho_draws}
    if alpha is not None:
        draws["alpha"] = alpha
    return draws
