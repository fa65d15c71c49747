"""Scores of decisions: accuracy, multi-class Brier score, log loss, the
expected calibration error (ECE: `ECE_BINS` equal-width bins of the
decision's probability, weighted by the share of sequences in each bin)
and the ECE a calibrated model would score on as many decisions."""

from __future__ import annotations

import numpy as np

ECE_BINS = 10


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
