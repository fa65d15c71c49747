"""Fitting the joint model: SVI (the fast default) or NUTS (the reference).

Both condition one log density (`model.joint.grasp_model`) on
self-observation and demonstrations together; nothing is fitted in stages.
The study's classical route (EM + backprop) lives in `inference.classical`.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache, partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
from jax.scipy.special import betainc
from numpyro.infer import MCMC, NUTS, SVI, Trace_ELBO, init_to_value

from mirror_neurons.data.encoder import EncoderConfig
from mirror_neurons.data.features import FeaturePipeline, SegmentationConfig
from mirror_neurons.data.hand import FLEXION_JOINTS, motor_channels
from mirror_neurons.data.recording import Recording, SequenceInfo, read_motor
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.dependence import estimate_dependence
from mirror_neurons.inference.guide import mean_field_guide, sample_guide
from mirror_neurons.model.joint import (
    LOG_ALPHA_GRID,
    ModelConfig,
    ModelData,
    grasp_model,
    map_shapes,
    motor_estimates,
)
from mirror_neurons.model.mixture import count_modes
from mirror_neurons.model.vmm import frame_noise, vmm_forward

#: Thresholds that make the fit warn loudly.
RHAT_MAX = 1.01
#: SVI steps per compiled chunk.
SVI_CHUNK = 250
#: SVI pads subsampled self-observation rows up to a multiple of this.
SELF_BUCKET = 1024
#: Backprop epochs of the provisional map (`provisional_motor`).
PROVISIONAL_EPOCHS = 300
#: How recognition counts a sequence's frames (`inference.dependence`).
EVIDENCE = ("dependent", "naive")


@dataclass(frozen=True)
class FitConfig:
    """How to fit.

    **Arguments:**

    - `features`: `"motor"` (through the map) or `"visual"` (appearance only).
    - `n_pca`: visual features (PCA components) per frame.
    - `window`: the last N frames of a sequence that count (None: all).
    - `n_components`: the most mixture components per (grasp, object) cell.
    - `inference`: `"svi"` or `"nuts"`.
    - `svi_steps`, `learning_rate`: Adam steps and step size for SVI;
      `lr_decay`: the step size decays exponentially to `lr_decay` times
      `learning_rate` at the last step (1: constant). At a constant step the
      subsampled gradients' noise keeps the fit moving about its optimum; the
      decay lets it settle (Exp IV+'s loss per frame: 16.64-16.78 over four
      starts at a constant step, 16.40-16.47 over three with the decay).
    - `map_layers`: hidden widths of our shared map (empty: the study's
      per-joint 15-5-1 networks); `self_batch`: self-observation frames per
      SVI step, a random subsample scaled up to all (None: every frame; NUTS
      and `shared_offset` always use every frame).
    - `svi_starts`: SVI runs from this many random starting points at once
      (one compiled program, vectorised over the starts) and keeps
      `n_draws / svi_starts` draws of each, one chain per start: the
      posterior then also holds the optimisation's spread between local
      optima, which a single start hides (see README, "How much one fit
      moves").
    - `n_draws`: posterior draws kept (in all for SVI; per chain for NUTS).
    - `use_demo_glove`: condition on demonstrators' glove data where worn.
      False (the default, and the study's Exp IV: "15 motor features via the
      VMM"): the demonstrations' motor states are latent, as when observing
      someone else, and only the map reaches them, so the mixtures are learned
      in the space recognition decides in. Recognition never has a glove: a
      map that misreads strangers' hands from new sides then errs alike in
      training and test, where mixtures fitted to true angles meet outputs
      they were never fitted to.
    - `viewpoints`: demonstration viewpoints to train on (None: all).
    - `evidence`: `"dependent"` weighs a sequence's frame evidence by how
      correlated the training demonstrations show frames and dimensions to
      be (`inference.dependence`); `"naive"`: naive Bayes, every frame and
      dimension in full. The dependence is estimated and saved either way.
    - `heldout_components`: choose the most components K in
      1..`n_components` by how well mixtures predict held-out demonstration
      trials (`classical.heldout_components`); the sparse prior on the weights
      then works within it. False: K = `n_components`, the prior alone.
    - `inclination`: the motor state also holds the hand's inclination
      (`data.hand.INCLINATION_CHANNELS`, what an inertial sensor on the glove
      reads), so the map reads it from the frames and the mixtures decide on
      it with the 15 flexion angles. Off by default: the study's motor space
      is the flexion angles alone.
    - `heteroscedastic`: the map's noise depends on the frame (log-linear in
      its visual features, bounded: `model.vmm.frame_noise`), learned from
      self-observation like the map, so that recognition widens each frame's
      evidence where the map reads the hand badly. Off by default: the
      study's map has one noise per joint.
    - `learned_features`: the map reads features learned from
      self-observation (`data.encoder`: a convolutional network trained on
      the learner's own frames to predict its glove's motor state, one
      output per motor channel) instead of the crop's `n_pca` principal
      components (`n_pca` is then unused); `encoder` says how it is built
      and trained. Off by default: the study's features are the PCA.
    - `affordance_concentration`: fixes the Dirichlet concentration of each
      object's p(grasp | object); None (the default) learns it, shared by
      the objects (`model.joint.HierarchicalDirichlet`). The classical route
      keeps the study's relative frequencies either way.
    """

    features: str = "motor"
    n_pca: int = 15
    window: int | None = 8
    n_components: int = 5
    mode_concentration: float = 0.5
    n_hidden: int = 5
    map_layers: tuple[int, ...] = ()
    self_batch: int | None = 2048
    shared_offset: bool = False
    inference: str = "svi"
    svi_steps: int = 3000
    learning_rate: float = 0.01
    lr_decay: float = 1.0
    svi_starts: int = 1
    n_draws: int = 200
    nuts_warmup: int = 500
    nuts_chains: int = 4
    use_demo_glove: bool = False
    viewpoints: tuple[str, ...] | None = None
    heldout_components: bool = True
    evidence: str = "dependent"
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    inclination: bool = False
    heteroscedastic: bool = False
    affordance_concentration: float | None = None
    learned_features: bool = False
    encoder: EncoderConfig = field(default_factory=EncoderConfig)

    @property
    def motor_channels(self) -> tuple[str, ...]:
        """The motor files' columns the motor state is made of."""
        return motor_channels(self.inclination)

    def __post_init__(self):
        if self.affordance_concentration is not None and not self.affordance_concentration > 0:
            raise ValueError(
                f"affordance_concentration must be positive, not {self.affordance_concentration!r} "
                "(leave it unset to learn it)"
            )
        if self.features not in ("motor", "visual"):
            raise ValueError(f"features must be 'motor' or 'visual', not {self.features!r}")
        if self.learned_features and self.features != "motor":
            raise ValueError(
                "learned features are learned from self-observation's glove: they need the "
                "motor route, not appearance only"
            )
        if self.learned_features and self.segmentation.descriptors:
            raise ValueError("learned features read the crop alone: they take no shape descriptors")
        if self.inference not in ("svi", "nuts", "classical"):
            raise ValueError(f"inference must be svi, nuts or classical, not {self.inference!r}")
        if self.map_layers and self.inference == "classical":
            raise ValueError("the classical route trains the study's per-joint networks only")
        if self.self_batch is not None and self.self_batch < 1:
            raise ValueError(f"self_batch must be >= 1 frame, not {self.self_batch}")
        if self.evidence not in EVIDENCE:
            raise ValueError(f"evidence must be one of {EVIDENCE}, not {self.evidence!r}")
        if self.heteroscedastic and (self.shared_offset or self.inference == "classical"):
            raise ValueError(
                "a frame-dependent map noise (heteroscedastic) needs the Bayesian routes"
                " and no shared offset"
            )
        if not 0.0 < self.lr_decay <= 1.0:
            raise ValueError(f"lr_decay must be in (0, 1], not {self.lr_decay}")
        if self.svi_starts < 1 or self.n_draws % self.svi_starts:
            raise ValueError(
                f"svi_starts must be >= 1 and divide n_draws ({self.n_draws}), "
                f"not {self.svi_starts}"
            )
        if self.window is not None and self.window < 1:
            raise ValueError(f"window must be >= 1 frame, not {self.window}")


@dataclass
class FittedModel:
    """A fitted model: everything recognition needs, and what the fit saw.

    - `draws`: posterior draws by site, leading axes `(chain, draw)`.
    - `diagnostics`: convergence and fit summaries (JSON-able).
    """

    fit: FitConfig
    model: ModelConfig
    labels: ds.Labels
    pipeline: FeaturePipeline
    whiten: ds.Standardiser
    motor: ds.Standardiser | None
    draws: dict[str, np.ndarray]
    diagnostics: dict
    _on_device: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _on_device_of: tuple = field(default=(), init=False, repr=False, compare=False)

    def device_draws(self, max_draws: int | None = None) -> dict[str, jax.Array]:
        """The first `max_draws` of `flat_draws` (None: all), as device
        arrays, kept for the next call: recognising a few hundred sequences
        then transfers no draws (one draw, 288 sequences: 0.26 of 0.9 ms).
        The copies are made again when an array of `draws` is replaced."""
        source = tuple(self.draws.items())  # held, so that identity means sameness
        same = len(source) == len(self._on_device_of) and all(
            k == k0 and v is v0 for (k, v), (k0, v0) in zip(source, self._on_device_of, strict=True)
        )
        if not same:
            self._on_device, self._on_device_of = {}, source
        if max_draws not in self._on_device:
            flat = self.flat_draws()
            if max_draws is not None:
                flat = {k: x[:max_draws] for k, x in flat.items()}
            self._on_device[max_draws] = jax.device_put(flat)
        return self._on_device[max_draws]

    def flat_draws(self) -> dict[str, np.ndarray]:
        """Draws with chains merged, interleaved (draw 0 of every chain,
        then draw 1, ...), so that the first few draws sample every chain:
        each site `(S, ...)` (numpy arrays, so that taking the first few
        draws costs no device dispatch)."""
        return {
            k: np.swapaxes(np.asarray(v), 0, 1).reshape((-1,) + v.shape[2:])
            for k, v in self.draws.items()
        }


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def prepare(recording: Recording, config: FitConfig, *, key: jax.Array, progress: bool = True):
    """Features and standardised model data of the training rows.

    `key` drives the choices made before the fit: the provisional map (when
    demonstration frames lack the glove) and the held-out choice of K."""
    key_guess, key_k = jax.random.split(key)
    selfs, demos = ds.select_training(recording, config.viewpoints)
    if config.features == "motor":
        if not selfs:
            raise ValueError(f"{recording.root}: no self-observation rows to learn the map from")
        missing = [s.sequence for s in demos if s.motor is None]
        if not config.use_demo_glove:
            missing = []
    else:
        selfs = []  # the appearance-only baseline has no map to learn
    labels = ds.labels_of(demos)
    raws = ds.raw_features(selfs + demos, config.segmentation, progress)
    channels = config.motor_channels
    if config.learned_features:
        # A key of its own (folded in, not split off), so that the other
        # choices' keys are those of a fit on the study's features.
        pipe, whiten = ds.fit_learned_features(
            raws[: len(selfs)],
            [read_motor(s, channels) for s in selfs],
            config.segmentation,
            config.encoder,
            key=jax.random.fold_in(key, 1),
            progress=progress,
        )
    else:
        pipe, whiten = ds.fit_features(raws, config.n_pca, config.segmentation)
    proj = ds.project(raws, pipe, whiten)
    self_feats = ds.sequence_features(selfs, proj[: len(selfs)], with_motor=True, joints=channels)
    demo_feats = ds.sequence_features(
        demos,
        proj[len(selfs) :],
        with_motor=config.features == "motor" and config.use_demo_glove,
        joints=channels,
    )
    motor = None
    if config.features == "motor":
        glove = [f.m for f in self_feats + demo_feats if f.m is not None]
        motor = ds.Standardiser.fit(np.concatenate(glove))
        if missing and progress:
            _log(f"fit: {len(missing)} demonstrations without glove: their motor states are latent")
    data = ds.build_model_data(
        self_feats,
        demo_feats,
        demos,
        labels,
        motor,
        config.window,
        use_demo_glove=config.use_demo_glove,
    )
    if config.inference != "classical" and lacks_glove(config.features, data):
        # (the classical route makes its guesses with the map it trains itself)
        data = data._replace(demo_guess=provisional_motor(key_guess, data, config.n_hidden))
    selection = {}
    n_components = config.n_components
    if config.heldout_components and config.inference != "classical" and n_components > 1:
        n_components, per_cell = _heldout_components(key_k, data, demos, config)
        selection = {"heldout_components_per_cell": per_cell}
        if progress:
            _log(f"fit: {n_components} components at most per cell (held-out trials)")
    model_config = ModelConfig(
        n_grasps=len(labels.grasps),
        n_objects=len(labels.objects),
        cells=labels.cells,
        n_dims=len(channels) if config.features == "motor" else config.n_pca,
        n_inputs=pipe.n_features,
        features=config.features,
        n_components=n_components,
        mode_concentration=config.mode_concentration,
        n_hidden=config.n_hidden,
        shared_offset=config.shared_offset,
        map_layers=tuple(config.map_layers),
        heteroscedastic=config.heteroscedastic and config.features == "motor",
        affordance_concentration=config.affordance_concentration,
        # Subsamples are for SVI's stochastic gradients; NUTS needs the exact density.
        self_batch=config.self_batch if config.inference == "svi" else None,
    )
    return data, model_config, labels, pipe, whiten, motor, selection


def lacks_glove(features: str, data: ModelData) -> bool:
    """Whether motor-space mixtures need a guess: a demonstration frame shows
    a hand but carries no glove angles."""
    return features == "motor" and bool(np.any(~np.asarray(data.demo_glove) & data.demo_seen))


def provisional_motor(key, data: ModelData, n_hidden: int = 5) -> np.ndarray:
    """A first guess at the motor state of every demonstration frame: the
    study's per-joint networks trained by backprop on self-observation alone,
    applied to the frames -> `(F, J)`, standardised. It only chooses K and
    starts the mixtures; the joint fit then learns the map and the mixtures
    together."""
    from mirror_neurons.inference.classical import train_vmm_backprop

    # A guess, not the map: a few hundred full-batch epochs get most of the way.
    res = train_vmm_backprop(
        key,
        np.asarray(data.self_v),
        np.asarray(data.self_m),
        n_hidden,
        max_epochs=PROVISIONAL_EPOCHS,
    )
    guess = np.asarray(vmm_forward(res.weights, jnp.asarray(data.demo_v)))
    if not np.isfinite(guess).all():
        raise ValueError("the provisional map diverged: its motor guesses hold NaN or infinity")
    return guess


def mixture_targets(features: str, data: ModelData) -> tuple[np.ndarray, np.ndarray]:
    """What the mixtures are fitted to -> (values `(F, D)`, usable `(F,)`): the
    visual features where a hand was seen; in motor space the glove angles
    where worn, and the provisional map's guess where a hand was seen without."""
    if features == "visual":
        return np.asarray(data.demo_v), np.asarray(data.demo_seen)
    glove = np.asarray(data.demo_glove)
    if data.demo_guess is None:
        return np.asarray(data.demo_m), glove
    x = np.where(glove[:, None], np.asarray(data.demo_m), np.asarray(data.demo_guess))
    return x, glove | np.asarray(data.demo_seen)


def _heldout_components(key, data: ModelData, demos, config: FitConfig) -> tuple[int, list[int]]:
    from mirror_neurons.inference.classical import heldout_components

    x, usable = mixture_targets(config.features, data)
    trial = np.array([ds.trial_key(s) for s in demos])[np.asarray(data.demo_seq)]
    cell = np.asarray(data.demo_cell)
    cells = [(x[(cell == c) & usable], trial[(cell == c) & usable]) for c in np.unique(cell)]
    cells = [c for c in cells if len(c[0])]
    if not cells:
        return config.n_components, []
    return heldout_components(key, cells, config.n_components)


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
        each = betainc(jnp.asarray(a)[..., None], jnp.asarray(b)[..., None], jnp.asarray(x))
        cdf = np.einsum("a,aogx->ogx", weight / weight.sum(), np.asarray(each, float))
        out = np.empty(self.counts.shape + (2,))
        for o, g in np.ndindex(self.counts.shape):
            out[o, g] = shortest_interval(x, cdf[o, g], prob)
        return out

    def draw(self, key, shape: tuple) -> tuple[np.ndarray | None, np.ndarray]:
        """Draws of alpha `shape` (None when it is fixed) and of pi `shape + (O, G)`."""
        if len(self.alpha) == 1:
            conc = jnp.asarray(self.counts + self.alpha[0], jnp.float32)
            return None, np.asarray(jax.random.dirichlet(key, conc, shape + conc.shape[:1]))
        key_alpha, key_pi = jax.random.split(key)
        which = jax.random.choice(
            key_alpha, len(self.alpha), shape, p=jnp.asarray(self.weight, jnp.float32)
        )
        alpha = jnp.asarray(self.alpha, jnp.float32)[which]
        conc = alpha[..., None, None] + jnp.asarray(self.counts, jnp.float32)
        return np.asarray(alpha), np.asarray(jax.random.dirichlet(key_pi, conc))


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
    key_pi, key_rho = jax.random.split(key)
    pi_post, rho = conjugate_posterior(config, data)
    alpha, pi = pi_post.draw(key_pi, shape)
    rho = jnp.asarray(rho, jnp.float32)
    draws = {"pi": pi, "rho": np.asarray(jax.random.dirichlet(key_rho, rho, shape))}
    if alpha is not None:
        draws["alpha"] = alpha
    return draws


def initial_values(key, config: ModelConfig, data: ModelData) -> dict:
    """Starting point: k-means centres for each cell's components, broad
    scales, uniform weights and Glorot-scaled random map weights (an all-zero
    start would leave the hidden units identical)."""
    k_means, k_w1, k_w2 = jax.random.split(key, 3)
    c, k, d = config.n_cells, config.n_components, config.n_dims
    target, usable = mixture_targets(config.features, data)
    fallback = np.asarray(data.self_m) if config.features == "motor" else target
    locs = []
    for cell, kk in zip(range(c), jax.random.split(k_means, c), strict=True):
        # Cells without glove frames start from generic postures of one's own hand.
        x = target[(np.asarray(data.demo_cell) == cell) & usable]
        locs.append(kmeans_pp(kk, x if len(x) else fallback, k))
    # The simplex sites start at their conjugate posterior means given the labels
    # (SVI then moves them with everything else): from the uniform point, a few
    # hundred Adam steps do not reach an affordance near 0 or 1.
    pi, rho = conjugate_posterior(config, data)
    init = {
        "pi": jnp.asarray(pi.mean()),
        "rho": jnp.asarray(rho / rho.sum()),
        "weights": jnp.full((c, k), 1.0 / k),
        "loc": jnp.asarray(np.array(locs)),
        "scale": jnp.full((c, k, d), 0.5),
    }
    if config.features == "motor" and config.map_layers:
        init["noise"] = jnp.full(config.n_dims, 0.5)
        keys = jax.random.split(k_w1, len(config.map_layers) + 1)
        for i, ((fan_in, fan_out), kk) in enumerate(zip(map_shapes(config), keys, strict=True)):
            init[f"map{i}_w"] = jax.random.normal(kk, (fan_in, fan_out)) / jnp.sqrt(fan_in)
            init[f"map{i}_b"] = jnp.zeros(fan_out)
    elif config.features == "motor":
        j, h, din = config.n_dims, config.n_hidden, config.n_inputs
        init |= {
            "w1": jax.random.normal(k_w1, (din, h, j)) / jnp.sqrt(din),
            "b1": jnp.zeros((h, j)),
            "w2": jax.random.normal(k_w2, (h, j)) / jnp.sqrt(h),
            "b2": jnp.zeros(j),
            "noise": jnp.full(j, 0.5),
        }
    if config.features == "motor" and config.shared_offset:
        init["offset"] = jnp.full(config.n_dims, 0.2)
    if config.features == "motor" and config.heteroscedastic:
        init["noise_w"] = jnp.zeros((config.n_inputs, config.n_dims))  # the same noise everywhere
    return init


def pad_self_observation(config: ModelConfig, data: ModelData, bucket: int = SELF_BUCKET):
    """Self-observation rows padded up to a multiple of `bucket` (masked by
    `self_valid`) when SVI subsamples them, so that recordings of similar
    sizes (the seeds of a reproduction) reuse one compiled program; as is
    otherwise."""
    nb = np.asarray(data.self_v).shape[0]
    batch = config.self_batch
    if not (nb and batch and batch < nb and not config.shared_offset) or nb % bucket == 0:
        return data
    pad = bucket - nb % bucket
    return data._replace(
        self_v=np.concatenate([np.asarray(data.self_v), np.zeros((pad, data.self_v.shape[1]))]),
        self_m=np.concatenate([np.asarray(data.self_m), np.zeros((pad, data.self_m.shape[1]))]),
        self_seq=None
        if data.self_seq is None
        else np.concatenate([np.asarray(data.self_seq), np.full(pad, -1)]),
        self_valid=np.arange(nb + pad) < nb,
    )


def _to_arrays(data: ModelData) -> ModelData:
    return ModelData(*(None if x is None else jnp.asarray(x) for x in data))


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


def fit_svi(key, config: ModelConfig, data: ModelData, fit: FitConfig, progress: bool = True):
    """Mean-field SVI from `fit.svi_starts` starting points at once; returns
    (draws `(start, draw, ...)`, one chain per start, `fit.n_draws` in all;
    diagnostics).

    The affordance and object priors are drawn from their exact posteriors
    (`conjugate_posterior`), not from the guide: a Gaussian on the simplex's
    unconstrained coordinate missed a Beta(7, 1)'s mean by 0.025 and
    its tails more. The guide still carries them (dropping them would
    reorder its random stream, and so every fit); they share no factor
    with the other sites, so what SVI makes of them does not touch the rest."""
    key_init, key_svi, key_draw, key_conj = jax.random.split(key, 4)
    n_frames = int(np.asarray(data.self_v).shape[0] + np.asarray(data.demo_v).shape[0])
    r = fit.svi_starts

    def per_start(k):
        # Start 0 keeps the fit's own keys: it is the fit that one start makes.
        return jnp.stack([k] + [jax.random.fold_in(k, i) for i in range(1, r)])

    key_init, key_svi, key_draw = map(per_start, (key_init, key_svi, key_draw))
    starts = [initial_values(k, config, data) for k in key_init]
    init_values = jax.tree.map(lambda *x: jnp.stack(x), *starts)
    data = _to_arrays(pad_self_observation(config, data))
    # A fixed chunk length lets every fit of these shapes reuse one compiled loop.
    chunk = math.gcd(fit.svi_steps, SVI_CHUNK)
    n_chunks = fit.svi_steps // chunk
    # A constant step size does not depend on the number of steps: one program.
    decay = (fit.lr_decay, fit.svi_steps) if fit.lr_decay != 1.0 else ()
    init, run_chunk, draw = _svi_program(config, fit.learning_rate, chunk, *decay, starts=r)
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
            _log(f"svi: step {done}/{fit.svi_steps}, loss/frame {recent / n_frames:.3f}")
    losses = np.concatenate(losses)
    if not np.isfinite(losses[-1]).all():
        raise FloatingPointError("SVI diverged: the final loss is not finite")
    draws = draw(state, key_draw, fit.n_draws // r)
    draws = {k: np.asarray(v) for k, v in draws.items()}  # (start, draw, ...)
    if data.seq_grasp is not None:
        draws |= conjugate_draws(key_conj, config, data, draws["pi"].shape[:2])
    tail = losses[-max(len(losses) // 10, 1) :]  # (steps, starts)
    diag = {
        "inference": "svi",
        "steps": fit.svi_steps,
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


def fit_nuts(key, config: ModelConfig, data: ModelData, fit: FitConfig, progress: bool = True):
    """NUTS with several chains; returns (draws (chain, draw, ...), diagnostics)."""

    key_init, key_run = jax.random.split(key)
    data = _to_arrays(data)
    kernel = NUTS(
        grasp_model,
        init_strategy=init_to_value(values=initial_values(key_init, config, data)),
        target_accept_prob=0.85,
    )
    mcmc = MCMC(
        kernel,
        num_warmup=fit.nuts_warmup,
        num_samples=fit.n_draws,
        num_chains=fit.nuts_chains,
        chain_method="sequential",
        progress_bar=progress and sys.stderr.isatty(),
    )
    t0 = time.perf_counter()
    mcmc.run(key_run, config, data, None)
    draws = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    divergences = int(np.asarray(mcmc.get_extra_fields(group_by_chain=True)["diverging"]).sum())
    diag = {
        "inference": "nuts",
        "seconds": time.perf_counter() - t0,
        "chains": fit.nuts_chains,
        "divergences": divergences,
    }
    diag |= convergence(draws)
    return draws, diag


def convergence(draws: dict[str, np.ndarray]) -> dict:
    """R-hat and bulk/tail ESS (arviz) of label-invariant summaries: the
    affordance prior, the object prior, the sorted mixture weights and the
    map's noise (hidden units and components are exchangeable, so their raw
    coordinates are not identified)."""
    import arviz as az

    invariant = {
        "pi": draws["pi"],
        "rho": draws["rho"],
        "weights_sorted": np.sort(draws["weights"], axis=-1)[..., ::-1],
    }
    for name in ("alpha", "noise", "offset", "noise_w"):
        if name in draws:
            invariant[name] = draws[name]
    tree = az.from_dict({"posterior": invariant})

    def node(result):
        # arviz 1.x returns the posterior group itself (or a tree holding it).
        return result["posterior"] if "posterior" in getattr(result, "children", {}) else result

    rhat = node(az.rhat(tree))
    ess_bulk = node(az.ess(tree, method="bulk"))
    ess_tail = node(az.ess(tree, method="tail"))
    out = {"rhat_max": {}, "ess_bulk_min": {}, "ess_tail_min": {}}
    for name in invariant:
        out["rhat_max"][name] = float(np.nanmax(rhat[name].values))
        out["ess_bulk_min"][name] = float(np.nanmin(ess_bulk[name].values))
        out["ess_tail_min"][name] = float(np.nanmin(ess_tail[name].values))
    return out


def warn_on_diagnostics(diag: dict) -> list[str]:
    """Loud warnings for R-hat above 1.01 or any divergence; returns them."""
    msgs = []
    for name, r in diag.get("rhat_max", {}).items():
        if r > RHAT_MAX:
            msgs.append(f"R-hat of {name} is {r:.3f} > {RHAT_MAX}: chains disagree")
    if diag.get("divergences", 0):
        msgs.append(f"{diag['divergences']} divergent transitions: the posterior is not trusted")
    for m in msgs:
        warnings.warn(m, RuntimeWarning, stacklevel=2)
        _log(f"WARNING: {m}")
    return msgs


def map_error(fitted: FittedModel, v: np.ndarray, m_deg: np.ndarray, max_draws: int = 50) -> dict:
    """The map's error in degrees on frames with known angles `m_deg (N, J)`
    (the model's motor channels): RMSE of the posterior-mean prediction (over
    at most `max_draws` draws) per channel, and over the 15 flexion joints
    (`rmse_deg`, the study's quantity) and the inclination, if modelled."""
    pred = predict_motor(fitted, v, max_draws)  # (S, N, J) degrees
    sq = (pred.mean(axis=0) - m_deg) ** 2
    flex = len(FLEXION_JOINTS)
    out = {
        "rmse_deg": float(np.sqrt(sq[:, :flex].mean())),
        "per_joint_rmse_deg": np.sqrt(sq.mean(axis=0)).tolist(),
        "angle_sd_deg": float(m_deg[:, :flex].std(axis=0).mean()),
    }
    if sq.shape[1] > flex:
        out["inclination_rmse_deg"] = float(np.sqrt(sq[:, flex:].mean()))
        out["inclination_sd_deg"] = float(m_deg[:, flex:].std(axis=0).mean())
    return out


def predict_motor(fitted: FittedModel, v: np.ndarray, max_draws: int | None = None) -> np.ndarray:
    """The map's output `(S, N, J)` in degrees for each draw (the first
    `max_draws` of them if given)."""
    draws = fitted.flat_draws()
    if max_draws is not None:
        draws = {k: d[:max_draws] for k, d in draws.items()}
    y = motor_estimates(draws, jnp.asarray(v))
    return np.asarray(fitted.motor.invert(np.asarray(y)))


def noise_draws(draws: dict, v: np.ndarray, max_draws: int | None = None) -> np.ndarray:
    """Each of the first `max_draws` draws' map noise sd on each frame of
    `v`, standardised: `(S, N, J)`, or `(S, 1, J)` (one per joint for all
    frames) unless the model is `heteroscedastic`."""
    noise = np.asarray(draws["noise"][:max_draws])
    if "noise_w" not in draws:
        return noise[:, None, :]
    per_draw = jax.vmap(frame_noise, in_axes=(0, 0, None))
    return np.asarray(per_draw(noise, draws["noise_w"][:max_draws], jnp.asarray(v)))


def map_noise(fitted: FittedModel, v: np.ndarray, max_draws: int = 50) -> np.ndarray:
    """The map's noise sd on each frame, in degrees, `(N, J)`: root mean
    square over at most `max_draws` draws (one value per joint for all
    frames unless the model is `heteroscedastic`)."""
    sd = noise_draws(fitted.flat_draws(), v, max_draws)
    rms = np.sqrt((sd**2).mean(axis=0))
    return np.broadcast_to(rms, (len(v), rms.shape[-1])) * fitted.motor.sd


def evidence_dependence(fitted: FittedModel, data: ModelData) -> dict:
    """The training demonstrations' frame dependence (JSON-able), which
    recognition weighs evidence by when `fit.evidence == "dependent"`."""
    return estimate_dependence(fitted.model, fitted.flat_draws(), data)._asdict()


def modes(fitted: FittedModel, threshold: float = 0.05) -> dict[str, float]:
    """Median over draws of the number of modes of each cell's mixture
    (`model.mixture.count_modes`: components with >= `threshold` weight,
    overlapping ones merged)."""
    d = fitted.flat_draws()
    n = count_modes(d["weights"], d["loc"], d["scale"], threshold)  # (S, C)
    out = {}
    for c, (g, o) in enumerate(fitted.labels.cells):
        out[f"{fitted.labels.grasps[g]}/{fitted.labels.objects[o]}"] = float(np.median(n[:, c]))
    return out


def fit(
    recording: Recording,
    config: FitConfig = FitConfig(),
    *,
    key: jax.Array,
    progress: bool = True,
) -> FittedModel:
    """Fits the joint model to a recording.

    **Arguments:**

    - `recording`: babbling rows train the map; demonstration rows (in
      `config.viewpoints` when given) the affordance prior and likelihoods.
    - `config`: how.
    - `key`: the PRNG key; the same key gives the same fit.
    """
    if config.inference == "classical":
        from mirror_neurons.inference.classical import fit_classical

        return fit_classical(recording, config, key=key, progress=progress)
    key_prep, key = jax.random.split(key)
    data, model_config, labels, pipe, whiten, motor, selection = prepare(
        recording, config, key=key_prep, progress=progress
    )
    if progress:
        _log(
            f"fit: {len(data.seq_grasp)} demonstrations, {data.demo_v.shape[0]} demo frames, "
            f"{data.self_v.shape[0]} self-observation frames; {config.inference}"
        )
    runner = fit_svi if config.inference == "svi" else fit_nuts
    draws, diag = runner(key, model_config, data, config, progress)
    fitted = FittedModel(config, model_config, labels, pipe, whiten, motor, draws, diag)
    diag["modes"] = modes(fitted)
    diag["evidence"] = evidence_dependence(fitted, data)
    diag["n_components"] = model_config.n_components
    diag |= selection
    pi, _ = conjugate_posterior(model_config, data)  # exact, whichever the inference
    diag |= affordance_summary(labels, pi)
    if config.features == "motor":
        sv, sm = np.asarray(data.self_v), motor.invert(np.asarray(data.self_m))
        diag["map_train"] = map_error(fitted, sv, sm)
    if config.inference == "nuts":
        diag["warnings"] = warn_on_diagnostics(diag)
    return fitted
