"""The source study's classical route, as a point-estimate reference.

- Likelihoods: a diagonal Gaussian mixture per (grasp, object) cell fitted
  by EM, the number of components chosen by BIC.
- Affordance prior: relative frequencies.
- Visuo-motor map: the 15 per-joint 15-5-1 tanh networks trained by
  full-batch backpropagation with momentum and an adaptive learning rate
  ("bold driver": grow the rate while the error falls, halve it and undo
  the step when it rises) on standardised data, stopping at a mean squared
  error of 0.01 or after `max_epochs`.

`inference.classical_fit` runs the route end to end; its result is a
`FittedModel` with a single "draw", so recognition, evaluation and saving
are shared with the Bayesian fits.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mirror_neurons.inference import prng
from mirror_neurons.inference.shapes import FRAME_BLOCK, bucket, in_blocks, pad_rows
from mirror_neurons.model.vmm import VMMWeights, vmm_forward

LOG_2PI = np.log(2 * np.pi)

_vmm_forward = jax.jit(vmm_forward)


def forward_rows(weights: VMMWeights, v) -> np.ndarray:
    """`vmm_forward` of the rows of `v` `(N, D)` -> `(N, J)` numpy, in blocks
    of `FRAME_BLOCK` rows (`inference.shapes`): one program for any N."""
    return in_blocks(lambda x: _vmm_forward(weights, x), (np.asarray(v, np.float32),), FRAME_BLOCK)


def kmeans_pp(key, x: np.ndarray, k: int, iters: int = 20) -> np.ndarray:
    """k-means with k-means++ seeding; `(k, D)` centres (used to initialise)."""
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    x = np.asarray(x, float)
    if len(x) < k:
        x = np.concatenate([x, x[rng.integers(len(x), size=k - len(x))] + 1e-3])
    centres = [x[rng.integers(len(x))]]
    for _ in range(1, k):
        d2 = np.min([((x - c) ** 2).sum(1) for c in centres], axis=0)
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(len(x), 1 / len(x))
        centres.append(x[rng.choice(len(x), p=p)])
    centres = np.array(centres)
    for _ in range(iters):
        lab = ((x[:, None] - centres[None]) ** 2).sum(-1).argmin(1)
        for j in range(k):
            if (lab == j).any():
                centres[j] = x[lab == j].mean(0)
    return centres


class GMM(NamedTuple):
    """A diagonal Gaussian mixture: `weights (K,)`, `means (K, D)`, `variances (K, D)`."""

    weights: np.ndarray
    means: np.ndarray
    variances: np.ndarray

    def log_resp(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """-> (log p(x_n) `(N,)`, log responsibilities `(N, K)`)."""
        comp = -0.5 * (
            ((x[:, None, :] - self.means[None]) ** 2 / self.variances[None]).sum(-1)
            + np.log(self.variances).sum(-1)[None]
            + x.shape[1] * LOG_2PI
        )
        joint = comp + np.log(self.weights)[None]
        top = joint.max(axis=1, keepdims=True)
        lse = top[:, 0] + np.log(np.exp(joint - top).sum(axis=1))
        return lse, joint - lse[:, None]

    def log_likelihood(self, x: np.ndarray) -> float:
        return float(self.log_resp(x)[0].sum())

    def n_parameters(self) -> int:
        k, d = self.means.shape
        return 2 * k * d + k - 1

    def bic(self, x: np.ndarray) -> float:
        return -2.0 * self.log_likelihood(x) + self.n_parameters() * np.log(len(x))


def em(
    x: np.ndarray,
    init: GMM,
    max_iter: int = 200,
    tol: float = 1e-3,
    reg_covar: float = 1e-6,
) -> tuple[GMM, int]:
    """EM for a diagonal mixture from `init`, as scikit-learn's
    `GaussianMixture(covariance_type="diag")` does it: the first E-step on
    the initial parameters, stop when the mean log-likelihood changes by
    less than `tol`. Returns (mixture, iterations)."""
    x = np.asarray(x, float)
    gmm = init
    lower = -np.inf
    n_iter = 0
    for it in range(1, max_iter + 1):
        n_iter, prev = it, lower
        lse, log_r = gmm.log_resp(x)
        lower = lse.mean()  # the bound at the parameters before this M-step
        r = np.exp(log_r)
        nk = r.sum(axis=0) + 10 * np.finfo(float).eps
        means = (r.T @ x) / nk[:, None]
        variances = (r.T @ x**2) / nk[:, None] - 2 * means * (r.T @ x) / nk[:, None] + means**2
        gmm = GMM(nk / len(x), means, variances + reg_covar)
        if abs(lower - prev) < tol:
            break
    return gmm, n_iter


def init_gmm(key, x: np.ndarray, k: int, reg_covar: float = 1e-6) -> GMM:
    """k-means++ centres, per-cluster variances and frequencies."""
    centres = kmeans_pp(key, x, k)
    lab = ((x[:, None] - centres[None]) ** 2).sum(-1).argmin(1)
    weights = np.array([(lab == j).mean() for j in range(k)])
    weights = np.maximum(weights, 1.0 / len(x))
    var = np.array([x[lab == j].var(0) if (lab == j).sum() > 1 else x.var(0) for j in range(k)])
    return GMM(weights / weights.sum(), centres, var + reg_covar)


def fit_gmm_bic(key, x: np.ndarray, max_components: int) -> tuple[GMM, dict[int, float]]:
    """EM for K = 1..max_components; the K with the lowest BIC wins."""
    best, bics = None, {}
    keys = prng.split(key, max_components)
    for k in range(1, max_components + 1):
        if len(x) <= k:
            break
        gmm, _ = em(x, init_gmm(keys[k - 1], x, k))
        bics[k] = gmm.bic(x)
        if bics[k] <= min(bics.values()):
            best = gmm
    return best, bics


class BackpropResult(NamedTuple):
    weights: VMMWeights
    mse: np.ndarray  # per epoch, standardised units
    epochs: int


def train_vmm_backprop(
    key,
    v: np.ndarray,
    m: np.ndarray,
    n_hidden: int = 5,
    max_epochs: int = 1000,
    target_mse: float = 0.01,
    rate: float = 0.05,
    momentum: float = 0.9,
) -> BackpropResult:
    """Full-batch backprop with momentum and a bold-driver learning rate,
    for all joints at once (their networks share nothing but the loop).
    The frames are padded to the ladder's size (`inference.shapes`) and the
    padding left out of the error, so that one program serves similar sizes."""
    n, d = v.shape
    j = m.shape[1]
    k1, k2 = prng.split(key)
    # Divisions in numpy float32: the same rounding as jax's, no program per shape.
    w = VMMWeights(
        prng.normal(k1, (j, n_hidden, d)) / np.sqrt(np.float32(d)),
        np.zeros((j, n_hidden), np.float32),
        prng.normal(k2, (j, n_hidden)) / np.sqrt(np.float32(n_hidden)),
        np.zeros(j, np.float32),
    )
    size = bucket(n)
    v, m = (pad_rows(np.asarray(x, np.float32), size) for x in (v, m))
    valid = np.arange(size) < n
    weights, history = _backprop(w, v, m, valid, np.float32(rate), np.float32(momentum),
                                 max_epochs)  # fmt: skip
    history = np.asarray(history)
    hit = np.flatnonzero(history <= target_mse)
    epochs = int(hit[0]) + 1 if hit.size else max_epochs
    return BackpropResult(weights, history, epochs)


@partial(jax.jit, static_argnames=("max_epochs",))
def _backprop(w, v, m, valid, rate, momentum, max_epochs: int):
    """`train_vmm_backprop`'s loop: the weights after `max_epochs` epochs on
    the `valid` rows of `v`, `m`, and the mean squared error of each epoch."""
    count = jnp.sum(valid) * m.shape[1]

    def loss(w):
        err = (vmm_forward(w, v) - m) ** 2
        return jnp.sum(jnp.where(valid[:, None], err, 0.0)) / count

    def epoch(carry, _):
        w, vel, lr, prev = carry
        value, grad = jax.value_and_grad(loss)(w)
        better = value <= prev
        # Bold driver: on a rise undo the last step (keep w), halve the rate, drop momentum.
        lr = jnp.where(better, lr * 1.05, lr * 0.5)
        vel = jax.tree.map(lambda u, g: jnp.where(better, momentum * u - lr * g, 0.0), vel, grad)
        w_new = jax.tree.map(lambda a, u: a + u, w, vel)
        return (w_new, vel, lr, jnp.minimum(value, prev)), value

    vel = jax.tree.map(jnp.zeros_like, w)
    carry = (w, vel, rate, jnp.asarray(jnp.inf, jnp.float32))
    carry, history = jax.lax.scan(epoch, carry, None, length=max_epochs)
    return carry[0], history


def heldout_components(
    key, cells: list[tuple[np.ndarray, np.ndarray]], max_components: int, folds: int = 3
) -> tuple[int, list[int]]:
    """The number of components that best predicts held-out *trials*.

    Frames of one trial (and the two eyes that share its glove) are close to
    copies of each other, so a mixture fitted to frames as if independent
    finds a mode per trial, and BIC or a sparse prior on the weights counts
    every frame as new evidence for it. Scoring whole trials left out does
    not: for every cell `(x (N, D), trial (N,))`, EM on the other trials'
    frames, then the log density per frame of each held-out trial. A cell's
    choice is the smallest K within one standard error (over its held-out
    trials) of the best mean: more modes must earn their place.

    **Returns:** (the largest choice over cells, every cell's choice).
    """
    keys = prng.split(key, len(cells))
    choices = [
        _heldout_k(kk, x, trial, max_components, folds)
        for kk, (x, trial) in zip(keys, cells, strict=True)
    ]
    return max(choices), choices


def _heldout_k(key, x: np.ndarray, trial: np.ndarray, max_components: int, folds: int) -> int:
    groups = np.unique(trial)
    fold = {g: i % folds for i, g in enumerate(groups)}
    f_of = np.array([fold[t] for t in trial])
    per_trial: dict[int, list[float]] = {}
    for k in range(1, max_components + 1):
        values = []
        for f in range(min(folds, len(groups))):
            train = x[f_of != f]
            if len(train) <= k:
                continue
            gmm, _ = em(train, init_gmm(jax.random.fold_in(key, k * folds + f), train, k, 1e-3),
                        reg_covar=1e-3)  # fmt: skip
            values += [float(gmm.log_resp(x[trial == g])[0].mean()) for g in groups
                       if fold[g] == f]  # fmt: skip
        if values:
            per_trial[k] = values
    if not per_trial:
        return 1
    means = {k: float(np.mean(v)) for k, v in per_trial.items()}
    best = max(means, key=means.get)
    spread = per_trial[best]
    se = float(np.std(spread, ddof=1) / np.sqrt(len(spread))) if len(spread) > 1 else 0.0
    return min(k for k in means if means[k] >= means[best] - se)
