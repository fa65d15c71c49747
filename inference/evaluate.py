"""Recognising the sequences of a recording and scoring the decisions.

Metrics: accuracy, multi-class Brier score, log loss, expected calibration
error (ECE: 10 equal-width bins of the decision's probability, weighted by
the share of sequences in each bin), the confusion matrix, and accuracy
per viewpoint and per object.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.data.recording import Recording, RecordingError, SequenceInfo, read_motor
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.dependence import INDEPENDENT, Dependence
from mirror_neurons.inference.fitted import FittedModel, map_noise, predict_motor
from mirror_neurons.inference.recognize import Recognition, grasp_log_posterior, recognition_of
from mirror_neurons.inference.settings import RecognitionSettings

ECE_BINS = 10


@dataclass(frozen=True)
class Evaluation(Mapping):
    """Scores of a model on labelled sequences (`evaluate`), also readable as
    the JSON object `mirror evaluate --json` prints (`scores["accuracy"]`,
    `dict(scores)`; `map_error` only on the motor route).

    - `accuracy`, `n_sequences`, `brier`, `log_loss`, `ece`: of the MAP
      decisions and their probabilities (`scores`).
    - `confusion`: `(G, G)` counts, rows the truth, columns the decision,
      in the order of `grasps`.
    - `ece_calibrated`: the ECE a calibrated model would score with the same
      probabilities on as many sequences (`mean`, `p95`).
    - `uncertain`: how many decisions are flagged uncertain; `sure`: the
      others' count and accuracy.
    - `per_viewpoint`, `per_object`: accuracy and count by group.
    - `sequences`: one row per sequence (truth, decision, probabilities).
    - `map_error`: the map's error against the glove (`map_error_by_view`).
    """

    accuracy: float
    n_sequences: int
    brier: float
    log_loss: float
    ece: float
    confusion: list
    ece_calibrated: dict
    grasps: list
    uncertain: int
    sure: dict
    per_viewpoint: dict
    per_object: dict
    sequences: list
    map_error: dict | None = None

    def _present(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None]

    def __getitem__(self, key: str):
        if key not in self._present():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._present())

    def __len__(self) -> int:
        return len(self._present())


def project_sequences(
    fitted: FittedModel, sequences: list[SequenceInfo], progress: bool = False
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The model's whitened visual features of every frame of each sequence ->
    `[(v (T, D), found (T,))]`: the expensive step, done once and shared."""
    raws = ds.raw_features(sequences, fitted.pipeline.segmentation, progress)
    return ds.project(raws, fitted.pipeline, fitted.whiten)


def sequence_inputs(
    fitted: FittedModel,
    sequences: list[SequenceInfo],
    progress: bool = False,
    window: int | None | str = "fit",
    proj: list | None = None,
):
    """Window features of each sequence -> `(V (N, T, D), mask (N, T), object (N,))`.

    `window="fit"` uses the window the model was fitted with; an int or None
    overrides it (the temporal-integration study). `proj`, from
    `project_sequences`, saves extracting the features again."""
    w = fitted.fit.data.window if window == "fit" else window
    if proj is None:
        proj = project_sequences(fitted, sequences, progress)
    t_max = max((len(range(len(v))[ds.window(len(v), w)]) for v, _ in proj), default=1)
    d = fitted.pipeline.n_features
    v_out = np.zeros((len(sequences), t_max, d))
    m_out = np.zeros((len(sequences), t_max), bool)
    for i, (v, found) in enumerate(proj):
        sl = ds.window(len(v), w)
        vv, ff = v[sl], found[sl]
        v_out[i, : len(vv)] = np.where(ff[:, None], vv, 0.0)
        m_out[i, : len(vv)] = ff
    objs = np.array(
        [fitted.labels.object_index(s.object, f"sequence '{s.sequence}'") for s in sequences],
        dtype=int,
    )
    return v_out, m_out, objs


def dependence_of(fitted: FittedModel, evidence: str | None = None) -> Dependence:
    """How recognition counts a sequence's frames: `evidence` ("dependent" or
    "naive"; None: as the model was fitted to) -> the `Dependence` to weigh by.
    A model without an estimate counts naively."""
    # (RecognitionSettings checks the name)
    evidence = (
        RecognitionSettings(evidence).evidence if evidence else fitted.fit.recognition.evidence
    )
    est = fitted.diagnostics.get("evidence")
    return Dependence(**est) if evidence == "dependent" and est else INDEPENDENT


def groups_of(fitted: FittedModel, sequences: list[SequenceInfo]) -> np.ndarray | None:
    """Which `sequences` recognition decides together: with
    `recognition.binocular`, the eyes of one trial (`dataset.trial_ids`);
    otherwise None, each alone."""
    if not fitted.fit.recognition.binocular:
        return None
    return ds.trial_ids(sequences)


def smoothness(fitted: FittedModel) -> float | None:
    """The lag-one correlation of a sequence's latent trajectory where
    recognition reads one (`recognition.trajectory="smooth"`): the training
    demonstrations' (`Dependence.lag_correlation`); None reads frames."""
    if fitted.fit.recognition.trajectory != "smooth":
        return None
    lag = (fitted.diagnostics.get("evidence") or {}).get("lag_correlation")
    if lag is None:
        raise ValueError(
            "trajectory=smooth reads the demonstrations' lag-one correlation, which this model "
            "was saved without: fit it again"
        )
    return float(min(lag, 0.999))


def recognize_inputs(
    fitted: FittedModel,
    v,
    mask,
    objs,
    prior_per_frame: bool = False,
    max_draws: int | None = None,
    evidence: str | None = None,
    group: np.ndarray | None = None,
) -> Recognition:
    """Recognition of `sequence_inputs`; `group` (from `groups_of`): which
    sequences are decided together, weighed as one trial of all their frames."""
    weight = evidence_weight(fitted, mask, evidence, group)
    logp = log_evidence(fitted, v, mask, objs, weight, prior_per_frame, max_draws, group)
    return recognition_of(logp)


def evidence_weight(
    fitted: FittedModel, mask, evidence: str | None = None, group: np.ndarray | None = None
) -> np.ndarray:
    """Each sequence's evidence weight `(N,)` (`inference.dependence`): of its
    window's frames with a hand (`mask (N, T)`), or of its group's."""
    frames = np.asarray(mask).sum(axis=1)
    dep = dependence_of(fitted, evidence)
    if smoothness(fitted) is not None:  # the frames' correlation is modelled: dimensions only
        return dep.weight(np.ones_like(frames))
    if group is None:
        return dep.weight(frames)
    group = np.asarray(group, np.int32)
    return dep.weight(np.bincount(group, frames, minlength=len(frames))[group], trial=True)


def log_evidence(
    fitted: FittedModel, v, mask, objs, weight, prior_per_frame: bool = False,
    max_draws: int | None = None, group: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """log p(g, frames | object) per draw, sequence and grasp, `(S, N, G)`,
    up to a constant per sequence, with the frames' evidence weighed by
    `weight (N,)` (`model`'s `grasp_log_posterior`, unnormalised)."""
    logp = grasp_log_posterior(
        fitted.model,
        fitted.device_draws(max_draws),
        # numpy in, so that the arguments are not each converted by a dispatch.
        np.asarray(v, np.float32),
        np.asarray(mask),
        np.asarray(objs),
        prior_per_frame,
        normalise=False,
        weight=np.asarray(weight, np.float32),
        group=None if group is None else np.asarray(group, np.int32),
        smooth=smoothness(fitted),
    )
    return np.asarray(logp)


def recognize_sequences(
    fitted: FittedModel,
    sequences: list[SequenceInfo],
    progress=False,
    prior_per_frame: bool = False,
    evidence: str | None = None,
) -> Recognition:
    """Posterior grasp probabilities of each sequence."""
    if not sequences:
        raise ValueError("no sequences to recognise")
    return recognize_inputs(
        fitted,
        *sequence_inputs(fitted, sequences, progress),
        prior_per_frame=prior_per_frame,
        evidence=evidence,
        group=groups_of(fitted, sequences),
    )


def calibration_error(conf: np.ndarray, correct: np.ndarray) -> np.ndarray:
    """Expected calibration error of decisions made with probabilities `conf
    (N,)`, right where `correct (..., N)` is: over `ECE_BINS` equal-width bins
    of the probability, the share of decisions in a bin times the gap between
    its accuracy and its mean probability. Leading axes of `correct` are
    replicates."""
    conf = np.asarray(conf, float)
    correct = np.asarray(correct)
    ece = np.zeros(correct.shape[:-1])
    edges = np.linspace(0.0, 1.0, ECE_BINS + 1)
    bins = np.clip(np.digitize(conf, edges[1:-1]), 0, ECE_BINS - 1)
    for b in range(ECE_BINS):
        sel = bins == b
        if sel.any():
            ece += sel.mean() * abs(correct[..., sel].mean(axis=-1) - conf[sel].mean())
    return ece


def calibrated_ece(conf: np.ndarray, rng: np.random.Generator, replicates: int = 1000):
    """The ECE `replicates (R,)` that a perfectly calibrated model would score
    with the same probabilities `conf (N,)` on as many decisions: in each
    replicate a decision is right with the probability it states. On a few
    dozen decisions near 0.5 this is far from 0: the sampling noise any
    measured ECE carries."""
    conf = np.asarray(conf, float)
    return calibration_error(conf, rng.random((replicates, len(conf))) < conf)


def scores(probs: np.ndarray, truth: np.ndarray, n_classes: int) -> dict:
    """Accuracy, Brier, log loss, ECE and confusion of `(N, G)` probabilities."""
    probs = np.clip(np.asarray(probs, float), 1e-12, 1.0)
    truth = np.asarray(truth, int)
    onehot = np.eye(n_classes)[truth]
    decision = probs.argmax(axis=1)
    conf = probs.max(axis=1)
    correct = decision == truth
    confusion = np.zeros((n_classes, n_classes), int)
    np.add.at(confusion, (truth, decision), 1)
    return {
        "accuracy": float(correct.mean()),
        "n_sequences": int(len(truth)),
        "brier": float(((probs - onehot) ** 2).sum(axis=1).mean()),
        "log_loss": float(-np.log(probs[np.arange(len(truth)), truth]).mean()),
        "ece": float(calibration_error(conf, correct)),
        "confusion": confusion.tolist(),
    }


def evaluate(
    fitted: FittedModel,
    recording: Recording,
    viewpoints=None,
    objects=None,
    progress: bool = False,
    prior_per_frame: bool = False,
    evidence: str | None = None,
) -> Evaluation:
    """Scores the model on the labelled sequences of a recording (in
    `viewpoints` and of `objects`, when given)."""
    seqs = [
        s
        for s in recording.select(role="demonstration", viewpoints=viewpoints)
        if objects is None or s.object in objects
    ]
    if not seqs:
        where = f" in viewpoints {','.join(viewpoints)}" if viewpoints else ""
        raise ValueError(f"{recording.root}: no labelled sequences to evaluate{where}")
    return evaluate_sequences(fitted, seqs, progress, prior_per_frame, evidence=evidence)


def evaluate_sequences(
    fitted: FittedModel,
    seqs: list[SequenceInfo],
    progress: bool = False,
    prior_per_frame: bool = False,
    keep: list | None = None,
    evidence: str | None = None,
    proj: list | None = None,
) -> Evaluation:
    """Scores the model on labelled sequences (see the module docstring).

    `keep`, a list, receives the `Recognition` (per-draw probabilities);
    `proj`, the sequences' `project_sequences` when already at hand."""
    truth = np.array([fitted.labels.grasp_index(s.grasp, f"sequence '{s.sequence}'") for s in seqs])
    proj = project_sequences(fitted, seqs, progress) if proj is None else proj
    rec = recognize_inputs(
        fitted,
        *sequence_inputs(fitted, seqs, proj=proj),
        prior_per_frame=prior_per_frame,
        evidence=evidence,
        group=groups_of(fitted, seqs),
    )
    if keep is not None:
        keep.append(rec)
    out = scores(rec.mean, truth, len(fitted.labels.grasps))
    # What a calibrated model's ECE would be on these sequences (a fixed seed).
    noise = calibrated_ece(rec.mean.max(axis=1), np.random.default_rng(0))
    out["ece_calibrated"] = {"mean": float(noise.mean()), "p95": float(np.quantile(noise, 0.95))}
    out["grasps"] = list(fitted.labels.grasps)
    out["uncertain"] = int(rec.uncertain.sum())
    sure = ~rec.uncertain
    out["sure"] = {
        "n_sequences": int(sure.sum()),
        "accuracy": float((rec.decision[sure] == truth[sure]).mean()) if sure.any() else None,
    }
    for key, attr in (("per_viewpoint", "viewpoint"), ("per_object", "object")):
        groups: dict[str, list[int]] = {}
        for i, s in enumerate(seqs):
            groups.setdefault(getattr(s, attr) or "", []).append(i)
        out[key] = {
            k: {"accuracy": float((rec.decision[ix] == truth[ix]).mean()), "n_sequences": len(ix)}
            for k, ix in sorted(groups.items())
        }
    if fitted.fit.features == "motor":
        out["map_error"] = map_error_by_view(fitted, seqs, proj)
    out["sequences"] = [
        {
            "sequence": s.sequence,
            "truth": s.grasp,
            "decision": fitted.labels.grasps[rec.decision[i]],
            "viewpoint": s.viewpoint,
            "object": s.object,
            "p_truth": float(rec.mean[i, truth[i]]),
            "p_decision": float(rec.mean[i, rec.decision[i]]),
            "uncertain": bool(rec.uncertain[i]),
        }
        for i, s in enumerate(seqs)
    ]
    return Evaluation(**out)


def map_error_by_view(
    fitted: FittedModel, sequences: list[SequenceInfo], proj: list | None = None
) -> dict:
    """The map's RMSE in degrees (posterior-mean prediction against the glove)
    over the 15 flexion joints, on the frames of labelled sequences that carry
    motor data: overall, per viewpoint, and per frame position counted back
    from the last frame; and over the inclination, if modelled, on the
    sequences whose motor files hold it."""
    if proj is None:
        proj = project_sequences(fitted, sequences)
    pairs = [(s, p) for s, p in zip(sequences, proj, strict=True) if s.motor is not None]
    if not pairs:
        return {}
    channels = fitted.fit.motor_channels
    flex = len(FLEXION_JOINTS)
    sq_err, sq_incl, views, back, sq_noise = [], [], [], [], []
    signed, true_flex, grasps = [], [], []
    for seq, (v, found) in pairs:
        if not found.any():
            continue
        try:
            truth = read_motor(seq, channels)
        except RecordingError:  # a glove without the inclination: score the fingers
            truth = read_motor(seq, FLEXION_JOINTS)
        pred = predict_motor(fitted, v[found]).mean(axis=0)[:, : truth.shape[1]]
        diff = pred - truth[found]
        sq = diff**2
        err = sq[:, :flex].mean(axis=1)
        signed.append(diff[:, :flex])
        true_flex.append(truth[found][:, :flex])
        grasps += [seq.grasp or ""] * len(err)
        sq_err.append(err)
        sq_noise.append((map_noise(fitted, v[found])[:, :flex] ** 2).mean(axis=1))
        if sq.shape[1] > flex:
            sq_incl.append(sq[:, flex:])
        views += [seq.viewpoint] * len(err)
        back.append((len(v) - 1 - np.flatnonzero(found)).astype(int))
    sq_err, back, views = np.concatenate(sq_err), np.concatenate(back), np.array(views)
    sq_noise = np.concatenate(sq_noise)
    ends = sorted(set(back.tolist()))
    out = {
        "rmse_deg": float(np.sqrt(sq_err.mean())),
        "per_viewpoint": {v: float(np.sqrt(sq_err[views == v].mean())) for v in sorted(set(views))},
        "per_frame_from_end": {int(k): float(np.sqrt(sq_err[back == k].mean())) for k in ends},
        # What the model says its error is there (constant unless heteroscedastic).
        "noise_per_frame_from_end": {
            int(k): float(np.sqrt(sq_noise[back == k].mean())) for k in ends
        },
    }
    if sq_incl:
        out["inclination_rmse_deg"] = float(np.sqrt(np.concatenate(sq_incl).mean()))
    out["bias"] = _bias(np.concatenate(signed), np.concatenate(true_flex), views, np.array(grasps),
                        back)  # fmt: skip
    return out


#: The closing frames the map's bias is summarised over (`_bias`).
BIAS_LAST = 4


def _bias(err, truth, views, grasps, back) -> dict:
    """The map's bias, not only its spread: the mean signed error per flexion
    joint (degrees) of each (viewpoint, grasp) over the last `BIAS_LAST`
    frames, its length, and that length by frame counted from the end; and
    beside it the between-grasp distance of the true angles on the same
    frames (the length of the difference of the grasps' mean angles, over
    the sequences given: one object's, to mean a grasp's), which a bias must
    stay well inside for the grasps to stay apart, and that distance as the
    map reads it; `mean_length_deg` is the mean of the cells' lengths."""
    out: dict = {"last_frames": BIAS_LAST, "per_viewpoint_grasp": {}}
    last = back < BIAS_LAST
    for view in sorted(set(views)):
        for grasp in sorted(set(grasps[views == view])):
            here = (views == view) & (grasps == grasp)
            mean = err[here & last].mean(axis=0) if (here & last).any() else None
            by_end = {int(k): float(np.linalg.norm(err[here & (back == k)].mean(axis=0)))
                      for k in sorted(set(back[here].tolist()))}  # fmt: skip
            out["per_viewpoint_grasp"][f"{view}/{grasp}"] = {
                "mean_error_deg": None if mean is None else mean.tolist(),
                "length_deg": None if mean is None else float(np.linalg.norm(mean)),
                "length_by_frame_from_end_deg": by_end,
            }
    kinds = sorted(set(grasps) - {""})
    if len(kinds) == 2:
        means = [truth[last & (grasps == g)].mean(axis=0) for g in kinds]
        out["between_grasps_true_deg"] = float(np.linalg.norm(means[0] - means[1]))
        read = [(truth + err)[last & (grasps == g)].mean(axis=0) for g in kinds]
        out["between_grasps_read_deg"] = float(np.linalg.norm(read[0] - read[1]))
    lengths = [c["length_deg"] for c in out["per_viewpoint_grasp"].values() if c["length_deg"]]
    out["mean_length_deg"] = float(np.mean(lengths)) if lengths else None
    return out


def sequence_readings(
    fitted: FittedModel, sequences: list[SequenceInfo], proj: list | None = None,
    max_draws: int = 50,
) -> np.ndarray:  # fmt: skip
    """What the map reads of each sequence: its posterior-mean motor
    estimate (over at most `max_draws` draws, in degrees) averaged over the
    window's frames with a hand -> `(N, J)`;
    NaN for a sequence with no such frame."""
    v, mask, _ = sequence_inputs(fitted, sequences, proj=proj)
    n, t, d = v.shape
    pred = predict_motor(fitted, v.reshape(n * t, d), max_draws).mean(axis=0).reshape(n, t, -1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (pred * mask[..., None]).sum(axis=1) / mask.sum(axis=1)[:, None]


def nearest_class_mean(x_train: np.ndarray, y_train, x_test: np.ndarray) -> list:
    """Nearest class mean with a pooled spread: one mean per label of
    `y_train` over the rows of `x_train (N, D)`, one standard deviation per
    column pooled within the labels, and each row of `x_test (M, D)` goes
    to the label whose mean is nearest in those units -> M labels (the
    first label, sorted, for a row with a NaN; None for every row when
    `y_train` holds fewer than two labels)."""
    labels = sorted(set(y_train))
    if len(labels) < 2:
        return [labels[0] if labels else None] * len(x_test)
    y = np.asarray(y_train)
    by = [np.asarray(x_train)[y == g] for g in labels]
    means = np.stack([r.mean(axis=0) for r in by])
    dof = sum(len(r) for r in by) - len(by)
    var = sum(((r - mu) ** 2).sum(axis=0) for r, mu in zip(by, means, strict=True)) / max(dof, 1)
    z = (np.asarray(x_test)[:, None, :] - means) / np.sqrt(np.maximum(var, 1e-12))
    dist = np.where(np.isfinite(z).all(axis=2).all(axis=1, keepdims=True), (z**2).sum(axis=2), 0.0)
    return [labels[int(k)] for k in np.argmin(dist, axis=1)]


def by_trial(fitted: FittedModel, sequences: list[SequenceInfo], x: np.ndarray) -> np.ndarray:
    """Readings `x (N, J)` of `sequences`, each replaced by its recognition
    group's mean over the finite ones (`groups_of`; unchanged when each
    sequence is read alone)."""
    group = groups_of(fitted, sequences)
    if group is None:
        return x
    ok = np.isfinite(x).all(axis=1)
    sums = np.zeros((len(x), x.shape[1]))
    np.add.at(sums, group[ok], x[ok])
    counts = np.bincount(group[ok], minlength=len(x))
    with np.errstate(invalid="ignore", divide="ignore"):
        return (sums / counts[:, None])[group]


def glove_readings(fitted: FittedModel, sequences: list[SequenceInfo]) -> np.ndarray:
    """What the glove felt in each sequence: its angles (the model's motor
    channels, degrees) averaged over the fit's window of last frames ->
    `(N, J)`; the sequences must have a motor file."""
    channels = fitted.fit.motor_channels
    out = np.full((len(sequences), len(channels)), np.nan)
    for i, s in enumerate(sequences):
        m = read_motor(s, channels)
        if len(m):
            out[i] = m[ds.window(len(m), fitted.fit.data.window)].mean(axis=0)
    return out


def plain_rule(
    fitted: FittedModel, train: list[SequenceInfo], test: list[SequenceInfo],
    proj_train: list | None = None, proj_test: list | None = None,
    x_train: np.ndarray | None = None,
) -> dict:  # fmt: skip
    """The baseline recognition must beat on its own inputs: the same map
    readings (`sequence_readings`) decided by a nearest class mean with a
    pooled spread. For each object, one mean reading per grasp from the
    `train` sequences, one standard deviation per channel pooled over those
    grasps (within-class), and each `test` sequence of the object goes to
    the grasp whose mean is nearest in those units; no prior, no mixture.
    -> {"accuracy", "n_test", "decisions"} (a sequence without a hand, or of
    an object with fewer than two grasps in `train`, decides the first
    grasp it knows and counts). Where recognition reads a trial's eyes together
    (`recognition.binocular`), so does the rule: each sequence's reading is
    its trial's mean over the eyes that saw a hand. `x_train (N, J)` gives
    the class means' inputs in place of the map's readings of `train` (the
    felt glove of the learner's own grasps, `glove_readings`, say)."""
    if x_train is None:
        x_train = sequence_readings(fitted, train, proj_train)
    x_train = by_trial(fitted, train, x_train)
    x_test = by_trial(fitted, test, sequence_readings(fitted, test, proj_test))
    decisions: list = [None] * len(test)
    for obj in {s.object for s in test}:
        rows = [i for i, t in enumerate(train) if t.object == obj and np.isfinite(x_train[i]).all()]
        here = [i for i, s in enumerate(test) if s.object == obj]
        got = nearest_class_mean(x_train[rows], [train[i].grasp for i in rows], x_test[here])
        for i, d in zip(here, got, strict=True):
            decisions[i] = d
    decisions = [fitted.labels.grasps[0] if d is None else d for d in decisions]
    right = [d == s.grasp for d, s in zip(decisions, test, strict=True)]
    return {"accuracy": float(np.mean(right)), "n_test": len(test), "decisions": decisions}
