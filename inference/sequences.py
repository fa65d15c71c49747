"""From a recording's sequences to recognition: their whitened features
(`project_sequences`), windows (`sequence_inputs`), how their frames'
evidence is weighed (`dependence_of`, `evidence_weight`), and the
posterior grasp probabilities (`recognize_sequences`, what
`mirror_neurons.recognize` returns), computed by `inference.recognize`."""

from __future__ import annotations

import numpy as np

from mirror_neurons.data.recording import SequenceInfo
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.dependence import INDEPENDENT, Dependence
from mirror_neurons.inference.fitted import FittedModel
from mirror_neurons.inference.recognize import Recognition, grasp_log_posterior, recognition_of
from mirror_neurons.inference.settings import RecognitionSettings
from mirror_neurons.inference.shapes import SEQUENCE_BLOCK, pad_rows, row_blocks, time_steps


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
    w = fitted.config.data.window if window == "fit" else window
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
        RecognitionSettings(evidence).evidence if evidence else fitted.config.recognition.evidence
    )
    est = fitted.diagnostics.get("evidence")
    return Dependence(**est) if evidence == "dependent" and est else INDEPENDENT


def groups_of(fitted: FittedModel, sequences: list[SequenceInfo]) -> np.ndarray | None:
    """Which `sequences` recognition decides together: with
    `recognition.binocular`, the eyes of one trial (`dataset.trial_ids`);
    otherwise None, each alone."""
    if not fitted.config.recognition.binocular:
        return None
    return ds.trial_ids(sequences)


def smoothness(fitted: FittedModel) -> float | None:
    """The lag-one correlation of a sequence's latent trajectory where
    recognition reads one (`recognition.trajectory="smooth"`): the training
    demonstrations' (`Dependence.lag_correlation`); None reads frames."""
    if fitted.config.recognition.trajectory != "smooth":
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
    # In blocks of a fixed number of sequences, their frames padded to a
    # multiple of `TIME_BLOCK` (`inference.shapes`): one program for any
    # number of sequences and any length up to it. Padded frames are
    # masked; padded sequences see no frame, decide alone (a group of their
    # own) and are dropped.
    n, t = np.shape(mask)
    frames = time_steps(t)
    v = np.pad(np.asarray(v, np.float32), ((0, 0), (0, frames - t), (0, 0)))
    mask = np.pad(np.asarray(mask, bool), ((0, 0), (0, frames - t)))
    objs, weight = np.asarray(objs), np.asarray(weight, np.float32)
    (config, draws), smooth = fitted.fixed_components(max_draws), smoothness(fitted)
    out = None
    for rows in sequence_blocks(n, group):
        local = None
        if group is not None:  # ids in [0, block): the block's groups, then the padding's
            local = np.unique(np.asarray(group)[rows], return_inverse=True)[1].astype(np.int32)
            first = int(local.max()) + 1
            extra = np.arange(first, first + SEQUENCE_BLOCK - len(rows), dtype=np.int32)
            local = np.concatenate([local, extra])
        logp = grasp_log_posterior(
            config,
            draws,
            # numpy in, so that the arguments are not each converted by a dispatch.
            pad_rows(v[rows], SEQUENCE_BLOCK),
            pad_rows(mask[rows], SEQUENCE_BLOCK),
            pad_rows(objs[rows], SEQUENCE_BLOCK),
            prior_per_frame,
            normalise=False,
            weight=pad_rows(weight[rows], SEQUENCE_BLOCK),
            group=local,
            smooth=smooth,
        )
        logp = np.asarray(logp)[:, : len(rows)]
        if out is None:
            out = np.empty((logp.shape[0], n, logp.shape[2]), logp.dtype)
        out[:, rows] = logp
    if out is None:  # no sequence
        out = np.zeros((len(draws["pi"]), 0, fitted.model_config.n_grasps))
    return out


def sequence_blocks(n: int, group: np.ndarray | None = None) -> list[np.ndarray]:
    """The sequences `[0, n)` in blocks of at most `SEQUENCE_BLOCK`, each
    group of sequences decided together (`group`, ids) within one block,
    as index arrays."""
    if group is None:
        return [np.arange(r.start, r.stop) for r in row_blocks(n, SEQUENCE_BLOCK)]
    members: dict[int, list[int]] = {}
    for i, g in enumerate(np.asarray(group).tolist()):
        members.setdefault(g, []).append(i)
    blocks: list[list[int]] = [[]]
    for idx in members.values():
        if len(idx) > SEQUENCE_BLOCK:
            raise ValueError(
                f"{len(idx)} sequences decided together exceed a block of {SEQUENCE_BLOCK}"
            )
        if len(blocks[-1]) + len(idx) > SEQUENCE_BLOCK:
            blocks.append([])
        blocks[-1] += idx
    return [np.array(b) for b in blocks if b]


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
