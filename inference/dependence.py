"""How much independent evidence a sequence's frames really carry.

Naive Bayes multiplies the likelihood of every frame and of every feature
dimension as if each were a new, independent observation. They are not:
the frames of one trial show one posture from one side, and the map's error
on a stranger's hand seen from a new side is shared by all of them and, in
motor space, by many joints at once. Counted T x D times, the same evidence
makes the decision far too sure of itself.

The fix is the composite-likelihood adjustment in its simplest,
effective-sample-size form. On the training demonstrations, each frame's
residual from its own cell (the observation minus the mean of its most
responsible mixture component, over that component's predictive standard
deviation) gives two numbers:

- `frame_correlation` rho: the pooled within-sequence correlation of the
  residuals; n frames then carry n / (1 + (n - 1) rho) frames' worth.
- `effective_dims`: the participation ratio of the residuals' correlation
  matrix across dimensions, D**2 / ||C||_F**2, between 1 (all dimensions
  move together) and D (independent).
- `lag_correlation`: the correlation of consecutive frames' residuals, for
  recognition that reads a sequence as one smooth latent trajectory
  (`RecognitionSettings.trajectory`).
- `trial_correlation`: rho over the frames of one trial, both eyes of a
  binocular trial together (`inference.dataset.trial_key`), for recognition
  that reads a trial's eyes together (`RecognitionSettings.binocular`):
  its n frames, of both eyes, carry n / (1 + (n - 1) rho_trial).

A sequence's summed frame log-likelihood is multiplied by

    weight(n) = (effective_dims / D) / (1 + (n - 1) rho),

and the prior is counted once, unscaled. With independent frames and
dimensions the weight is 1 (naive Bayes); with n copies of one frame it is
1 / n. The weight is estimated from data the learner has (its own training
demonstrations), so it cannot know how much worse the map does on unseen
viewpoints: it widens the posterior honestly, but not by more than the
training data show.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from mirror_neurons.inference.shapes import FRAME_BLOCK, in_blocks
from mirror_neurons.model.joint import ModelConfig, ModelData, motor_estimate
from mirror_neurons.model.likelihood import Mixture, draw_observation, nearest_component

#: Posterior draws over which the dependence is averaged.
MAX_DRAWS = 20


class Dependence(NamedTuple):
    """Dependence of a sequence's frame evidence (see the module docstring).

    - `frame_correlation`: rho in [0, 1].
    - `effective_dims`: in [1, `dims`].
    - `dims`: D, the dimensions of one frame's observation.
    - `trial_correlation`: rho over a trial's frames, both eyes together;
      None where it was not estimated (a model saved before it was): then
      the eyes count as correlated as one eye's frames, `frame_correlation`.
    - `lag_correlation`: the correlation of consecutive frames' residuals,
      in [0, 1], the smoothness of a sequence's latent trajectory
      (`RecognitionSettings.trajectory="smooth"`); None where not estimated.
    - `temper`: a factor on every weight, learned from the learner's own
      grasps (`inference.calibrate`); 1 where it was not.
    """

    frame_correlation: float
    effective_dims: float
    dims: int
    trial_correlation: float | None = None
    lag_correlation: float | None = None
    temper: float = 1.0

    def weight(self, n_frames, trial: bool = False) -> np.ndarray:
        """The evidence weight of sequences with `n_frames` frames (array-like);
        `trial`: of trials read together with `n_frames` frames over their eyes."""
        n = np.maximum(np.asarray(n_frames, np.float64), 1.0)
        rho = self.frame_correlation
        if trial and self.trial_correlation is not None:
            rho = self.trial_correlation
        return self.temper * (self.effective_dims / self.dims) / (1.0 + (n - 1.0) * rho)


#: Naive Bayes: every frame and dimension counts in full.
INDEPENDENT = Dependence(0.0, 1.0, 1)


def residual_dependence(r: Float[np.ndarray, "F D"], seq: Int[np.ndarray, " F"]) -> Dependence:
    """The dependence of residuals `r` whose rows belong to sequences `seq`.

    Each dimension is scaled to unit root mean square first, so rho and the
    participation ratio describe correlation, not scale."""
    r = np.asarray(r, np.float64)
    seq = np.asarray(seq)
    f, d = r.shape
    if f < 2:
        raise ValueError(f"residual_dependence: {f} residual rows; at least 2 are needed")
    z = r / np.maximum(np.sqrt((r**2).mean(axis=0)), 1e-12)
    _, inverse, counts = np.unique(seq, return_inverse=True, return_counts=True)
    totals = np.zeros((len(counts), d))
    np.add.at(totals, inverse, z)
    # sum over ordered pairs t != t' of z_t z_t', per sequence and dimension
    cross = (totals**2).sum() - (z**2).sum()
    pairs = float((counts * (counts - 1)).sum()) * d
    rho = 0.0 if pairs == 0 else cross / pairs / (z**2).mean()
    corr = (z.T @ z) / f
    corr = corr / np.sqrt(np.outer(np.diag(corr), np.diag(corr)))
    d_eff = d**2 / float((corr**2).sum())
    # consecutive rows of one sequence (its frames in order)
    same = seq[1:] == seq[:-1]
    lag = float((z[1:][same] * z[:-1][same]).sum() / max(same.sum() * d, 1) / (z**2).mean())
    return Dependence(float(np.clip(rho, 0.0, 1.0)), float(np.clip(d_eff, 1.0, d)), d,
                      lag_correlation=float(np.clip(lag, 0.0, 1.0)))  # fmt: skip


@partial(jax.jit, static_argnames=("config",))
def cell_residuals(
    config: ModelConfig, params: dict, v: Float[Array, "F Din"], cell: Int[Array, " F"]
) -> Float[Array, "F D"]:
    """Standardised residual of each frame from its own cell, for one draw:
    the observation (the map's output, or v itself for the appearance-only
    model) minus the mean of the cell's most responsible component, over that
    component's predictive standard deviation."""
    y = None if config.features == "visual" else motor_estimate(params, v)
    obs = draw_observation(config.features, params, y, v)
    loc = params["loc"][cell]
    log_w = jnp.log(params["weights"][cell])
    k, var = nearest_component(obs, Mixture(log_w, loc, params["scale"][cell]))  # (F, K, D)
    y = obs.y
    pick = partial(jnp.take_along_axis, indices=k[:, None, None], axis=1)
    return (y - pick(loc)[:, 0]) / jnp.sqrt(pick(var)[:, 0])


def estimate_dependence(
    config: ModelConfig,
    draws: dict,
    data: ModelData,
    max_draws: int = MAX_DRAWS,
    trial: np.ndarray | None = None,
) -> Dependence:
    """The dependence of the training demonstrations' frame evidence, averaged
    over up to `max_draws` posterior draws (each draw is label-consistent, so
    this is safe under label switching). `draws` sites have a leading draw axis;
    `trial`, each demonstration sequence's trial (an id per sequence of
    `data.demo_seq`), gives `trial_correlation` too."""
    seen = np.asarray(data.demo_seen)
    v = np.asarray(data.demo_v, np.float32)[seen]
    cell = np.asarray(data.demo_cell, np.int32)[seen]
    seq = np.asarray(data.demo_seq)[seen]
    n = min(max_draws, len(next(iter(draws.values()))))

    def residuals_of(params):
        # In blocks of a fixed number of frames (`inference.shapes`): one program.
        return in_blocks(lambda x, c: cell_residuals(config, params, x, c), (v, cell), FRAME_BLOCK)

    residuals = [residuals_of({k: x[i] for k, x in draws.items()}) for i in range(n)]
    deps = [residual_dependence(r, seq) for r in residuals]
    rho_trial = None
    if trial is not None:
        frame_trial = np.asarray(trial)[seq]
        rho_trial = float(np.mean([residual_dependence(r, frame_trial).frame_correlation
                                   for r in residuals]))  # fmt: skip
    return Dependence(
        float(np.mean([x.frame_correlation for x in deps])),
        float(np.mean([x.effective_dims for x in deps])),
        deps[0].dims,
        rho_trial,
        float(np.mean([x.lag_correlation for x in deps])),
    )
