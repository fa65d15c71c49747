"""How well the visuo-motor map reads the hand on labelled sequences: its
error against the glove by viewpoint and by frame from the end, the noise
it claims, and its bias (the mean signed error per viewpoint and grasp
over the last frames, against how far apart the grasps' true angles are)."""

from __future__ import annotations

import numpy as np

from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.data.recording import RecordingError, SequenceInfo, read_motor
from mirror_neurons.inference.fitted import FittedModel, map_noise, predict_motor
from mirror_neurons.inference.sequences import project_sequences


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
    channels = fitted.config.motor_channels
    flex = len(FLEXION_JOINTS)
    read = []  # (sequence, its readable frames' features, found, glove there)
    for seq, (v, found) in pairs:
        if not found.any():
            continue
        try:
            truth = read_motor(seq, channels)
        except RecordingError:  # a glove without the inclination: score the fingers
            truth = read_motor(seq, FLEXION_JOINTS)
        read.append((seq, v, found, truth[found]))
    if not read:
        return {}
    # The map on every sequence's frames at once: one call in blocks of rows.
    frames = np.concatenate([v[found] for _, v, found, _ in read])
    cut = np.cumsum([len(t) for *_, t in read])[:-1]
    preds = np.split(predict_motor(fitted, frames).mean(axis=0), cut)
    noises = np.split((map_noise(fitted, frames)[:, :flex] ** 2).mean(axis=1), cut)
    sq_err, sq_incl, views, back, sq_noise = [], [], [], [], []
    signed, true_flex, grasps = [], [], []
    for (seq, v, found, truth), pred, noise in zip(read, preds, noises, strict=True):
        diff = pred[:, : truth.shape[1]] - truth
        sq = diff**2
        err = sq[:, :flex].mean(axis=1)
        signed.append(diff[:, :flex])
        true_flex.append(truth[:, :flex])
        grasps += [seq.grasp or ""] * len(err)
        sq_err.append(err)
        sq_noise.append(noise)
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
    out["bias"] = map_bias(
        np.concatenate(signed), np.concatenate(true_flex), views, np.array(grasps), back
    )
    return out


#: The closing frames the map's bias is summarised over (`map_bias`).
BIAS_LAST = 4


def map_bias(err, truth, views, grasps, back) -> dict:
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
