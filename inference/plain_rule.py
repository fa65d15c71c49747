"""The plain rule recognition is held against: the map's mean readings
of a sequence's window, classified by the nearest class mean of the
training sequences' readings (per object), with no mixtures, prior or
uncertainty."""

from __future__ import annotations

import numpy as np

from mirror_neurons.data.recording import SequenceInfo, read_motor
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.fitted import FittedModel, predict_motor
from mirror_neurons.inference.sequences import groups_of, sequence_inputs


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
    channels = fitted.config.motor_channels
    out = np.full((len(sequences), len(channels)), np.nan)
    for i, s in enumerate(sequences):
        m = read_motor(s, channels)
        if len(m):
            out[i] = m[ds.window(len(m), fitted.config.data.window)].mean(axis=0)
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
