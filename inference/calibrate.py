"""A temperature on the decision's evidence, learned from the learner's own grasps.

The evidence weight (`inference.dependence`) is estimated on the training
demonstrations, seen from the training viewpoints: it cannot know how much
worse, or how differently, the map reads a hand from another side. The
learner's own grasps are seen from those other sides, and the learner knows
which grasp it made. Recognising them through the map, as it recognises
others' grasps, says how far the evidence of a reading should be trusted
there: `temper` is the one factor on every sequence's evidence weight that
maximises the mean log probability of their true grasps (a one-dimensional
maximum likelihood on a grid in log space).

The factor multiplies the frames' log-likelihood and leaves the affordance
prior as it is, so each draw's log posterior is linear in it: two passes of
recognition (no evidence, and the fitted weight) give every point of the
grid. The own grasps' frames also teach the map (all self-observation
does), so the map reads them somewhat better than a stranger's; the factor
is what the learner can know of a new viewpoint, not an oracle's.
"""

from __future__ import annotations

import functools

import numpy as np

from mirror_neurons.data.recording import SequenceInfo
from mirror_neurons.inference.fitted import FittedModel
from mirror_neurons.inference.sequences import (
    evidence_weight,
    groups_of,
    log_evidence,
    sequence_inputs,
)

#: The factors tried, from a fiftieth of the fitted weight to fifty times it.
GRID = np.geomspace(0.02, 50.0, 121)


def log_score(fitted: FittedModel, sequences: list[SequenceInfo], factors=GRID) -> np.ndarray:
    """The mean log probability of each sequence's true grasp, averaged over
    draws' posteriors as recognition does, with the evidence weight
    multiplied by each of `factors` -> `(len(factors),)`."""
    v, mask, objs = sequence_inputs(fitted, sequences)
    group = groups_of(fitted, sequences)
    weight = evidence_weight(fitted, mask, group=group)
    prior = log_evidence(fitted, v, mask, objs, np.zeros_like(weight), group=group)
    full = log_evidence(fitted, v, mask, objs, weight, group=group)
    # A grasp a draw's affordance rules out (pi exactly 0) stays ruled out at
    # every factor: no evidence there, rather than -inf - -inf.
    ruled_out = np.isneginf(prior)
    evidence = np.where(ruled_out, 0.0, full - np.where(ruled_out, 0.0, prior))
    truth = np.array([fitted.labels.grasp_index(s.grasp, s.sequence) for s in sequences])
    return tempered_log_score(prior, evidence, truth, factors)


def tempered_log_score(
    prior: np.ndarray, evidence: np.ndarray, truth: np.ndarray, factors=GRID
) -> np.ndarray:
    """The mean log probability of the true class `truth (N,)` under the
    posterior `prior + t * evidence` (each `(S, N, G)`: draws, sequences,
    classes; normalised per draw, averaged over draws) for each `t` of
    `factors` -> `(len(factors),)`."""
    # Class by class, on `(S, N)` slabs: numpy reduces over a short last
    # axis slowly, and over two slabs elementwise it does the same arithmetic.
    priors = np.moveaxis(np.asarray(prior, np.float64), -1, 0).copy()
    evidences = np.moveaxis(np.asarray(evidence, np.float64), -1, 0).copy()
    truth = np.asarray(truth)
    out = np.empty(len(factors))
    for i, t in enumerate(factors):
        lp = [a + t * b for a, b in zip(priors, evidences, strict=True)]
        top = functools.reduce(np.maximum, lp)
        unnormalised = [np.exp(x - top) for x in lp]
        total = functools.reduce(np.add, unnormalised)
        p_truth = np.choose(truth, [(x / total).mean(axis=0) for x in unnormalised])
        out[i] = np.log(np.maximum(p_truth, 1e-300)).mean()
    return out


def own_grasp_cells(fitted: FittedModel, own: list[SequenceInfo]) -> list[SequenceInfo]:
    """The learner's own grasps `own` of the (grasp, object) cells the model knows."""
    known = {(fitted.labels.grasps[g], fitted.labels.objects[o]) for g, o in fitted.labels.cells}
    return [s for s in own if (s.grasp, s.object) in known]


def own_grasp_temper(fitted: FittedModel, own: list[SequenceInfo]) -> float:
    """The factor on the fitted evidence weight under which the learner's own
    grasps `own` (of cells the model knows, `own_grasp_cells`) are recognised
    best in the mean log score (`log_score`), relative to the weight the
    model holds now; 1.0 for no own grasp."""
    own = own_grasp_cells(fitted, own)
    if not own:
        return 1.0
    return float(GRID[int(np.argmax(log_score(fitted, own)))])
