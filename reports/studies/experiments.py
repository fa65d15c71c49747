# Longer than 400 lines: the study's experiments and ours, their split, fit and scoring, one design
# every study reads.
"""The source study's four experiments (its Table 2) and ours beyond them:
their splits, one experiment's fit and scores, the affordance study, and
the summary over seeds. `reports.sweep.tasks` wraps them as a sweep's units of
work, `reports.studies.reproduce` runs the sweep; the checks of each fit live in
`reports.studies.checks`, the report in `reports.render.report`.

The experiments use the ambiguous object, the box, where both grasps occur
(as the study did). Trials, not sequences, are split between training and
test, so the two eyes of one trial never fall on both sides.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, replace

import jax
import numpy as np

from mirror_neurons.data.features import SegmentationConfig
from mirror_neurons.data.recording import SELF_OBSERVATION, Recording, SequenceInfo
from mirror_neurons.data.simulate import SimulationConfig
from mirror_neurons.data.support.keys import keyed
from mirror_neurons.data.world import AFFORDANCES, GRASPS
from mirror_neurons.inference.affordance import affordance_from_labels
from mirror_neurons.inference.calibrate import own_grasp_cells, own_grasp_temper
from mirror_neurons.inference.dataset import trial_key, trial_of
from mirror_neurons.inference.evaluate import evaluate_sequences
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.map_diagnostics import map_error_by_view
from mirror_neurons.inference.metrics import scores
from mirror_neurons.inference.plain_rule import glove_readings, plain_rule
from mirror_neurons.inference.presets import configure
from mirror_neurons.inference.sequences import (
    groups_of,
    project_sequences,
    recognize_inputs,
    sequence_inputs,
)
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.reports.studies.checks import (
    ppc_pvalues,
    predictive_check,
    reconstruction,
)

#: The study's Table 2 (its own numbers, typed in, labelled as such).
STUDY = {
    "I": {
        "features": "5 PCA (visual)",
        "n_train": 16,
        "n_test": 8,
        "train_viewpoints": 1,
        "test_viewpoints": "1 (same)",
        "test_accuracy": 1.00,
    },
    "II": {
        "features": "5 PCA (visual)",
        "n_train": 24,
        "n_test": 96,
        "train_viewpoints": 1,
        "test_viewpoints": "4 (new)",
        "test_accuracy": 0.30,
    },
    "III": {
        "features": "5 PCA (visual)",
        "n_train": 64,
        "n_test": 32,
        "train_viewpoints": 4,
        "test_viewpoints": "4",
        "test_accuracy": 0.80,
    },
    "IV": {
        "features": "15 motor (via the VMM)",
        "n_train": 24,
        "n_test": 96,
        "train_viewpoints": 1,
        "test_viewpoints": "4 (new)",
        "test_accuracy": 0.97,
    },
}


@dataclass(frozen=True)
class Experiment:
    """One row of Table 2: a preset (`inference.presets`) and a split.

    - `preset`: the fit's named configuration; `overrides`: `(setting,
      value)` pairs on top of it, for a variant of a row (e.g.
      `(("learned_features", True),)`), applied after the run's own.
    - `train_fraction`: share of each training viewpoint's trials (per grasp)
      used for training; with `test_views` None the rest of those trials are
      the test set, otherwise every trial of `test_views` is.
    """

    name: str
    preset: str
    train_views: tuple[str, ...]
    train_fraction: float
    test_views: tuple[str, ...] | None
    overrides: tuple[tuple[str, object], ...] = ()


#: Frames counted back from the completed grasp, for the temporal-integration study.
TEMPORAL_WINDOWS = (1, 2, 4, 8, 12, 15)
#: Scores kept for recognition with naive-Bayes evidence, beside the default.
EVIDENCE_SCORES = ("accuracy", "ece", "brier", "log_loss")

EXPERIMENTS = (
    Experiment("I", "study-visual", ("v0",), 2 / 3, None),
    Experiment("II", "study-visual", ("v0",), 1.0, ("v1", "v2", "v3", "v4")),
    Experiment("III", "study-visual", ("v0", "v1", "v2", "v3"), 2 / 3, None),
    Experiment("IV", "study", ("v0",), 1.0, ("v1", "v2", "v3", "v4")),
)
#: Beyond the study: Exp IV's design with our route on the study's features
#: (the `best-pca` preset: one 64-32 tanh map shared by the channels instead
#: of the study's 15-5-1 per joint, a motor state that also holds the hand's
#: inclination, a frame-dependent map noise, four pooled SVI starts of 9,000
#: steps with a decaying step size; why each, measured, in the preset's
#: docstring and reports/findings.md).
BEYOND = (Experiment("IV+", "best-pca", ("v0",), 1.0, ("v1", "v2", "v3", "v4")),)
ALL_EXPERIMENTS = EXPERIMENTS + BEYOND
#: The default preset, `best`, on Exp IV's design: a row of the conditions
#: map (`reports.studies.conditions`), not of `mirror reproduce`.
BEST = Experiment("best", "best", ("v0",), 1.0, ("v1", "v2", "v3", "v4"))
#: Every row an experiment can be run as, in the order that names its
#: random stream (`split_rng`): append, never reorder.
ROWS = ALL_EXPERIMENTS + (BEST,)


@dataclass(frozen=True)
class ReproduceConfig:
    """The whole run: seeds, the simulated design, and `overrides` of every
    experiment's preset (`(setting, value)` pairs; none by default). The
    recordings are the default design without the ground-truth hand masks,
    which no experiment reads (`mirror simulate` writes them)."""

    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    simulation: SimulationConfig = field(
        default_factory=lambda: SimulationConfig(write_masks=False)
    )
    overrides: tuple[tuple[str, object], ...] = ()
    #: The object the experiments train and test on, or `ALL_OBJECTS`.
    object: str = "box"


#: A configuration small enough for CI (same code paths, tiny counts).
TINY = ReproduceConfig(
    seeds=(0,),
    simulation=SimulationConfig(
        trials=(("small_sphere", 1), ("large_sphere", 1), ("box", 6)),
        n_babble=12,
        demo_frames=6,
        babble_frames=8,
        write_masks=False,
    ),
    overrides=(("svi_steps", 250), ("n_draws", 100), ("window", 4), ("n_components", 2)),
)


@functools.cache
def experiment_config(exp: Experiment, config: ReproduceConfig) -> FitConfig:
    """`exp`'s fit: its preset with the run's overrides, then its own
    (resolved once per experiment and run; a `FitConfig` is frozen)."""
    return configure(exp.preset, dict(config.overrides) | dict(exp.overrides))


@functools.cache
def study_config(config: ReproduceConfig) -> FitConfig:
    """The study's motor route with the run's overrides: the affordance
    study's fit, and the window the report's temporal table starts from."""
    return configure("study", dict(config.overrides))


#: `ReproduceConfig.object` for a design on every object (scored on each).
ALL_OBJECTS = "all"


def split(recording: Recording, exp: Experiment, obj: str, rng: np.random.Generator):
    """-> (training sequences, test sequences) of `exp` on the object `obj`
    (or every object, `ALL_OBJECTS`), balanced by grasp."""
    demos = [s for s in recording.select(role="demonstration") if obj in (s.object, ALL_OBJECTS)]
    train, test = [], []
    for view in exp.train_views:
        for grasp in sorted({s.grasp for s in demos}):
            trials = sorted(
                {trial_of(s) for s in demos if s.viewpoint == view and s.grasp == grasp}
            )
            chosen = set(rng.permutation(trials)[: round(exp.train_fraction * len(trials))])
            for s in demos:
                if s.viewpoint == view and s.grasp == grasp:
                    (train if trial_of(s) in chosen else test).append(s)
    if exp.test_views is not None:
        test = [s for s in demos if s.viewpoint in exp.test_views]
    return train, test


def feature_options(fit_cfg: FitConfig) -> list[str]:
    """Which of the options beyond the study an experiment's features use."""
    seen = [
        name for name in ("upright", "descriptors") if getattr(fit_cfg.vision.segmentation, name)
    ]
    seen += ["learned_features"] if fit_cfg.vision.learned_features else []
    return seen + (["inclination"] if fit_cfg.data.inclination != "off" else [])


def split_rng(exp: Experiment, seed: int) -> np.random.Generator:
    """The random stream that splits `exp`'s sequences for `seed`, named by
    the experiment's row: a variant of a row (`dataclasses.replace` of it,
    with more starts, say) trains and tests on the row's sequences."""
    names = [e.name for e in ROWS]
    if exp.name not in names:
        raise ValueError(f"experiment {exp.name!r} is none of {', '.join(names)}")
    return np.random.default_rng([seed, names.index(exp.name)])


def training_rows(recording: Recording, exp: Experiment, config: ReproduceConfig, seed: int):
    """-> (the rows `exp`'s fit reads: its training demonstrations, then all
    self-observation on the motor route; its test sequences; its rng)."""
    rng = split_rng(exp, seed)
    train, test = split(recording, exp, config.object, rng)
    motor = experiment_config(exp, config).features == "motor"
    rows = train + (list(recording.select(role=SELF_OBSERVATION)) if motor else [])
    return rows, train, test, rng


def fit_experiment(recording: Recording, exp: Experiment, config: ReproduceConfig, seed: int):
    """`exp`'s fit for `seed`: its preset (`experiment_config`) on its
    training rows, key `PRNGKey(seed)`, what `mirror fit ROWS --preset P
    --seed S` fits on a recording of those rows -> (fitted, train, test, rng)."""
    rows, train, test, rng = training_rows(recording, exp, config, seed)
    sub = Recording(recording.root, tuple(rows))
    fitted = fit(sub, experiment_config(exp, config), key=jax.random.PRNGKey(seed), progress=False)
    return fitted, train, test, rng


def run_experiment(recording: Recording, exp: Experiment, config: ReproduceConfig, seed: int):
    """Fits one experiment and scores it -> a JSON-able result."""
    t0 = time.perf_counter()
    fitted, train, test, rng = fit_experiment(recording, exp, config, seed)
    fit_cfg = experiment_config(exp, config)
    motor = fit_cfg.features == "motor"
    # The learner's own grasps of the object, and whether the fit's likelihoods learned from them.
    own_all = [s for s in recording.select(role="own") if config.object in (s.object, ALL_OBJECTS)]
    own_all = own_all if motor else []
    learned_own = motor and fitted.config.data.own_grasps != "map"
    own = own_all if learned_own else []
    # Each sequence's features once, for every score, window and the plain rule.
    proj_train = project_sequences(fitted, train)
    proj_own = project_sequences(fitted, own_all) if own_all else []
    train_scores = evaluate_sequences(fitted, train, proj=proj_train, map_error=False)
    kept: list = []
    proj = project_sequences(fitted, test)
    test_scores = evaluate_sequences(fitted, test, keep=kept, proj=proj)
    truth = np.array([fitted.labels.grasps.index(s.grasp) for s in test])
    # The grasp label's predictive log score per draw and held-out sequence.
    log_score = kept[0].log_draws[:, np.arange(len(test)), truth]
    temporal = {}
    group = groups_of(fitted, test)
    naive = recognize_inputs(
        fitted, *sequence_inputs(fitted, test, proj=proj), evidence="naive", group=group
    )
    naive_scores = scores(naive.mean, truth, len(fitted.labels.grasps))
    for w in TEMPORAL_WINDOWS:
        r = recognize_inputs(
            fitted, *sequence_inputs(fitted, test, window=w, proj=proj), group=group
        )
        temporal[str(w)] = float((r.decision == truth).mean())
    n_test = len(test)
    k = round(test_scores.accuracy * n_test)
    # The posterior of the test rate given these n_test decisions (uniform prior).
    draws = rng.beta(1 + k, 1 + n_test - k, 4000)
    result = {
        "experiment": exp.name,
        "seed": seed,
        "features": fit_cfg.features,
        "n_pca": fit_cfg.vision.n_pca,
        "train_viewpoints": list(exp.train_views),
        "test_viewpoints": sorted({s.viewpoint for s in test}),
        "n_train": len(train),
        "n_test": n_test,
        "train_accuracy": train_scores.accuracy,
        "test_accuracy": test_scores.accuracy,
        "test_rate_interval_94": [float(np.quantile(draws, 0.03)), float(np.quantile(draws, 0.97))],
        "modes": fitted.diagnostics["modes"],
        "pi_mean": fitted.diagnostics["pi_mean"],
        "test": {
            k2: test_scores[k2]
            for k2 in (
                "brier",
                "ece",
                "ece_calibrated",
                "log_loss",
                "confusion",
                "per_viewpoint",
                "per_object",
                "uncertain",
                "grasps",
            )
        },
        "evidence": fitted.diagnostics["evidence"],
        "naive_evidence": {k2: naive_scores[k2] for k2 in EVIDENCE_SCORES},
        "map_error": test_scores.map_error or {},
        "map_train": fitted.diagnostics.get("map_train", {}),
        "temporal": temporal,
        "test_sequences": test_scores.sequences,
        "reconstruction": reconstruction(fitted, test) if motor else [],
        # The baseline recognition must beat: the same map readings decided
        # by a nearest class mean (inference.plain_rule.plain_rule).
        "plain_rule": plain_rule(fitted, train, test, proj_train, proj) if motor else None,
        # Like for like where the likelihoods learn from the learner's own
        # grasps: the rule's class means from their readings too.
        "plain_rule_with_own": (
            plain_rule(fitted, train + own, test, proj_train + proj_own, proj) if own else None
        ),
        # The same rule with classes from the learner's own grasps alone: as the
        # map reads them, and as the glove felt them.
        "plain_rule_own_readings": (
            plain_rule(fitted, own_all, test, proj_own, proj) if own_all else None
        ),
        "plain_rule_own_glove": (
            plain_rule(fitted, own_all, test, None, proj, x_train=glove_readings(fitted, own_all))
            if own_all
            else None
        ),
        "box_bias": {
            "others": object_bias(fitted, test, proj, whole=test_scores.map_error),
            "own": object_bias(fitted, own_all, proj_own),
        }
        if motor
        else None,
        "tempered": tempered(fitted, recording.select(role="own"), test, proj),
        "seconds": time.perf_counter() - t0,
    }
    ppc = predictive_check(fitted, train, seed)
    result["ppc_pvalues"] = {k[len("obs_") :]: v for k, v in ppc_pvalues(ppc).items()}
    return result, log_score, ppc


def tempered(fitted, own: list[SequenceInfo], test: list[SequenceInfo], proj) -> dict | None:
    """What recognition with `recognition.temper="own"` decides on `test`
    with the fit as it is: the factor its own grasps `own` give
    (`inference.calibrate`), and the scores with it (the same fit's draws:
    the factor is learned after the fit and changes recognition only).
    None on a fit tempered already, or without own grasps of a cell it knows."""
    if (
        fitted.config.recognition.temper != "off"
        or fitted.config.inference.inference == "classical"
    ):
        return None
    if not own_grasp_cells(fitted, own):
        return None
    factor = own_grasp_temper(fitted, own)
    evidence = fitted.diagnostics["evidence"] | {"temper": factor}
    with_it = replace(fitted, diagnostics=fitted.diagnostics | {"evidence": evidence})
    scored = evaluate_sequences(with_it, test, proj=proj, map_error=False)
    return {"temper": factor, "accuracy": scored.accuracy, "ece": scored.ece,
            "sequences": [{k: r[k] for k in ("decision", "p_decision")}
                          for r in scored.sequences]}  # fmt: skip


def object_bias(
    fitted, sequences: list[SequenceInfo], proj: list, obj: str = "box", whole: dict | None = None
) -> dict | None:
    """The map's bias on the sequences of `obj` (the `bias` of
    `map_error_by_view`, per viewpoint and grasp; None without any): on
    others' demonstrations and on the learner's own grasps, to hold one
    against the other viewpoint by viewpoint. `proj`: the sequences'
    `project_sequences`; `whole`: their `map_error_by_view` if at hand,
    which is the answer when every sequence is of `obj`."""
    here = [i for i, s in enumerate(sequences) if s.object == obj]
    if not here:
        return None
    if whole is not None and len(here) == len(sequences):
        return whole.get("bias") or None
    seqs, their = [sequences[i] for i in here], [proj[i] for i in here]
    return map_error_by_view(fitted, seqs, their).get("bias") or None


def _trials_by_object(seqs: list[SequenceInfo], objects) -> dict[str, int]:
    """Trials (not sequences: a trial's eyes saw one grasp) per object."""
    return {o: len({trial_key(s) for s in seqs if s.object == o}) for o in objects}


#: What the affordance study writes: 2 added the posterior intervals. A kept
#: result of another version is made again.
AFFORDANCE_VERSION = 2


#: The affordance study's split: Exp IV's viewpoints, on every object.
AFFORDANCE_SPLIT = Experiment("affordance", "study", ("v0",), 1.0, ("v1", "v2", "v3", "v4"))


@dataclass(frozen=True)
class FramesRead:
    """Which of a recording's sequences some fit of a sweep reads, and how:
    the segmentation settings its frames are read with (`readers`), the
    demonstrations' `(object, viewpoint)` pairs read (`ALL_OBJECTS` for
    every object), and whether the learner's own sequences (its
    self-observation and its own grasps) are (`own`)."""

    readers: tuple[SegmentationConfig, ...]
    demonstrations: frozenset[tuple[str, str]]
    own: bool

    def reads(self, row: dict) -> bool:
        """Whether a sequence, given as its manifest row, is read."""
        if row.get("actor") == "self":
            return self.own
        view = row.get("viewpoint", "")
        return bool({(row.get("object"), view), (ALL_OBJECTS, view)} & self.demonstrations)


def frames_read(experiments, config: ReproduceConfig, affordance: bool) -> FramesRead:
    """What the fits of `experiments` on one recording, and of the affordance
    study if `affordance`, read of its frames (`FramesRead`): each fit reads
    its split's demonstrations (of `config.object`; the affordance study
    every object's), and a motor fit the learner's own sequences."""
    fits = [(exp, experiment_config(exp, config), config.object) for exp in experiments]
    if affordance:
        fits.append((AFFORDANCE_SPLIT, study_config(config), ALL_OBJECTS))
    readers = {cfg.vision.reader: None for _, cfg, _ in fits}
    return FramesRead(
        readers=tuple(r for r in readers if isinstance(r, SegmentationConfig)),
        demonstrations=frozenset(
            (obj, view) for exp, _, obj in fits for view in exp.train_views + (exp.test_views or ())
        ),
        own=any(cfg.features == "motor" for _, cfg, _ in fits),
    )


def affordance_study(recording: Recording, config: ReproduceConfig, seed: int) -> dict:
    """Canonical neurons at work: Exp IV's design on all three objects, scored
    on the new viewpoints with the learned affordance prior and with a flat
    one, and the learned prior against the simulator's truth."""
    train = recording.select(role="demonstration", viewpoints=set(AFFORDANCE_SPLIT.train_views))
    rows = train + recording.select(role=SELF_OBSERVATION)
    fitted = fit(
        Recording(recording.root, tuple(rows)),
        study_config(config),
        key=jax.random.PRNGKey(seed),
        progress=False,
    )
    test = recording.select(role="demonstration", viewpoints=set(AFFORDANCE_SPLIT.test_views))
    proj = project_sequences(fitted, test)  # the same frames for all three scores
    # (scores of the decisions only: the map's error is the experiments')
    with_prior = evaluate_sequences(fitted, test, proj=proj, map_error=False)
    flat = dict(fitted.draws)
    flat["pi"] = np.full_like(flat["pi"], 1.0 / flat["pi"].shape[-1])
    flat_model = replace(fitted, draws=flat)
    without = evaluate_sequences(flat_model, test, proj=proj, map_error=False)
    naive = evaluate_sequences(fitted, test, evidence="naive", proj=proj, map_error=False)
    truth = {o: dict(zip(GRASPS, p, strict=True)) for o, p in AFFORDANCES.items()}

    def error(learned):
        return float(max(abs(learned[o][g] - truth[o][g]) for o in learned for g in learned[o]))

    learned = fitted.diagnostics["pi_mean"]
    # The prior does not depend on the viewpoint: learned from every viewpoint's
    # demonstrations it is a recovery test with more data. Its posterior rests on
    # the labels alone (`conjugate_posterior`), so no fit is needed: this is what
    # a fit on those demonstrations reports. Not used for the scores above.
    every = recording.select(role="demonstration")
    prior_all = affordance_from_labels(every)
    learned_all = prior_all["pi_mean"]

    return {
        "seed": seed,
        "n_train": len(train),
        "n_train_by_object": _trials_by_object(train, learned),
        "n_test": len(test),
        "pi_learned": learned,
        # (none for the classical route's relative frequencies)
        "pi_interval_94": fitted.diagnostics.get("pi_interval_94", {}),
        "affordance_concentration": fitted.diagnostics.get("affordance_concentration"),
        "pi_true": truth,
        "pi_max_abs_error": error(learned),
        "all_viewpoints": {
            "n_train": len(every),
            "n_train_by_object": _trials_by_object(every, learned_all),
            "pi_learned": learned_all,
            "pi_interval_94": prior_all["pi_interval_94"],
            "affordance_concentration": prior_all["affordance_concentration"],
            "pi_max_abs_error": error(learned_all),
        },
        "with_prior": {
            k: with_prior[k] for k in ("accuracy", "per_object", "ece", "brier", "log_loss")
        },
        "flat_prior": {
            "accuracy": without.accuracy,
            "per_object": without.per_object,
            "ece": without.ece,
        },
        "evidence": fitted.diagnostics["evidence"],
        "with_prior_naive_evidence": {
            k: naive[k] for k in ("accuracy", "per_object") + EVIDENCE_SCORES
        },
    }


def fingerprint(*parts) -> str:
    """A short hash of configurations (dataclasses, dicts, strings): a result
    or recording made under another one is stale."""
    text = json.dumps(
        [keyed(p) for p in parts],
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _evidence_summary(rs: list[dict]) -> dict:
    """Naive against dependence-weighted evidence, means over seeds (empty
    for runs saved before the weighting existed)."""
    if not all("naive_evidence" in r for r in rs):
        return {}
    return {
        "evidence": {
            k: float(np.mean([r["evidence"][k] for r in rs]))
            for k in ("frame_correlation", "effective_dims", "dims")
        },
        "naive_evidence": {
            k: float(np.mean([r["naive_evidence"][k] for r in rs])) for k in EVIDENCE_SCORES
        },
    }


def _plain_rule_summary(rs: list[dict]) -> dict:
    """The plain rule's accuracy on the motor route's readings, by seed and
    on average (nothing on appearance only, which has no map)."""
    if not rs[0].get("plain_rule"):
        return {}
    plain = np.array([r["plain_rule"]["accuracy"] for r in rs])
    return {
        "plain_rule_accuracy": float(plain.mean()),
        "plain_rule_accuracy_by_seed": plain.tolist(),
    }


def table2_summary(results: list[dict], config: ReproduceConfig) -> dict:
    """Mean and spread over seeds of every experiment (results.json)."""
    experiments, beyond = {}, {}
    for exp in ALL_EXPERIMENTS:
        rs = [r for r in results if r["experiment"] == exp.name]
        if not rs:
            continue
        test = np.array([r["test_accuracy"] for r in rs])
        train = np.array([r["train_accuracy"] for r in rs])
        modes = {cell: float(np.mean([r["modes"][cell] for r in rs])) for cell in rs[0]["modes"]}
        cfg = experiment_config(exp, config)
        (experiments if exp in EXPERIMENTS else beyond)[exp.name] = {
            "features": cfg.features,
            "map_layers": list(cfg.model.map_layers),
            "feature_options": feature_options(cfg),
            "svi_starts": cfg.inference.svi_starts,
            "heteroscedastic": cfg.model.heteroscedastic,
            "n_pca": cfg.vision.n_pca,
            "train_viewpoints": rs[0]["train_viewpoints"],
            "test_viewpoints": rs[0]["test_viewpoints"],
            "n_train": rs[0]["n_train"],
            "n_test": rs[0]["n_test"],
            "train_accuracy": float(train.mean()),
            "train_accuracy_sd": float(train.std()),
            "test_accuracy": float(test.mean()),
            "test_accuracy_sd": float(test.std()),
            "test_accuracy_by_seed": test.tolist(),
            "test_rate_interval_94_by_seed": [r["test_rate_interval_94"] for r in rs],
            "ece": float(np.mean([r["test"]["ece"] for r in rs])),
            "brier": float(np.mean([r["test"]["brier"] for r in rs])),
            "log_loss": float(np.mean([r["test"]["log_loss"] for r in rs])),
            "modes": modes,
            **_evidence_summary(rs),
            "temporal": {
                w: float(np.mean([r["temporal"][w] for r in rs])) for w in rs[0]["temporal"]
            },
            **_plain_rule_summary(rs),
            "study": STUDY[exp.name.rstrip("+")],
        }
    return {
        "experiments": experiments,
        "beyond": beyond,
        "seeds": list(config.seeds),
        "object": config.object,
        # The run's own settings, and the frames each sequence's fit counts.
        "config": json.loads(json.dumps(asdict(config), default=str))
        | {"window": study_config(config).data.window},
    }
