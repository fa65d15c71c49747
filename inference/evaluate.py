"""Scoring a model on the labelled sequences of a recording (`evaluate`):
the decisions' scores (`inference.metrics`) per viewpoint and object, the
map's error and bias (`inference.map_diagnostics`) and the plain rule
beside them (`inference.plain_rule`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from mirror_neurons.data.recording import Recording, SequenceInfo
from mirror_neurons.inference.fitted import FittedModel
from mirror_neurons.inference.map_diagnostics import map_error_by_view
from mirror_neurons.inference.metrics import calibrated_ece, scores
from mirror_neurons.inference.sequences import (
    groups_of,
    project_sequences,
    recognize_inputs,
    sequence_inputs,
)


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
    - `map_error`: the map's error against the glove (`map_error_by_view`;
      not computed when `evaluate_sequences` is told `map_error=False`).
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
    map_error: bool = True,
) -> Evaluation:
    """Scores the model on labelled sequences (see the module docstring).

    `keep`, a list, receives the `Recognition` (per-draw probabilities);
    `proj`, the sequences' `project_sequences` when already at hand;
    `map_error=False` leaves out the map's error (every draw on every frame),
    for a caller that reads only the decisions' scores."""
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
    if map_error and fitted.config.features == "motor":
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
