"""How far does a map from appearance features to joint angles transfer,
and how much of the grasp decision does its error cost?

A diagnostic table, independent of the Bayesian model: maps fitted with
scikit-learn (a test-only dependency) on the study's features, scored in
degrees of RMSE on the last `window` frames of demonstrations, against the
spread of those angles (the error of always predicting their mean). The
last column is the grasp decided from the MLP map's angles by Exp IV's
classifier in motor space: one diagonal Gaussian per (grasp, object) on
the glove angles of viewpoint v0's demonstrations, widened by the map's
error on its own training frames, naive Bayes over the window's frames and
the grasps' relative frequency as the prior. It is scored on the test
sequences of the box, the object of Table 2 (both grasps occur on it).

    python -m mirror_neurons.reports.studies.map_transfer RECORDING [--window 8]
        [--upright] [--descriptors] [--inclination]

With `--inclination` the maps also read the hand's inclination (3 more
outputs), the classifier decides on all 18 channels, and a column gives the
inclination's RMSE; the RMSE columns stay over the 15 flexion joints.

Rows: the glove itself (no map: the classifier's ceiling); trained on
self-observation, with and without v0's demonstrations (Exp IV's data),
tested on v1-v4; trained on demonstrations of three viewpoints and tested
on the other three; the oracle, whose map has also seen the even trials of
v1-v4 and is tested on their odd trials (the best these features allow at
the test viewpoints); trained and tested within one viewpoint (alternate
trials).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from typing import NamedTuple

import numpy as np

from mirror_neurons.data.features import SegmentationConfig, descriptor_scale, fit_pca
from mirror_neurons.data.hand import FLEXION_JOINTS, motor_channels
from mirror_neurons.data.recording import SELF_OBSERVATION, load_recording, read_motor
from mirror_neurons.inference import dataset as ds

NEW_VIEWS = ("v1", "v2", "v3", "v4")


class Frames(NamedTuple):
    """Frames with a hand: raw features `x`, glove `m`, and per frame the
    viewpoint, trial number, sequence index, grasp and object."""

    x: np.ndarray
    m: np.ndarray
    view: np.ndarray
    trial: np.ndarray
    seq: np.ndarray
    grasp: np.ndarray
    obj: np.ndarray

    def __getitem__(self, sel):  # row selection on every field
        return Frames(*(f[sel] for f in self))


def _trial_number(name: str) -> int:
    return int(name.rsplit("-t", 1)[-1].split("-")[0]) if "-t" in name else 0


def _stack(seqs, raws, window=None, first_seq: int = 0, joints=FLEXION_JOINTS) -> Frames:
    parts = []
    for i, (s, (v, found)) in enumerate(zip(seqs, raws, strict=True)):
        sl = ds.window(len(v), window)
        keep = found[sl]
        n = int(keep.sum())
        parts.append(
            (v[sl][keep], read_motor(s, joints)[sl][keep], [s.viewpoint] * n,
             [_trial_number(s.sequence)] * n, [first_seq + i] * n,
             [s.grasp or ""] * n, [s.object or ""] * n)
        )  # fmt: skip
    return Frames(*(np.concatenate([np.asarray(p[k]) for p in parts]) for k in range(7)))


FLEX = len(FLEXION_JOINTS)
INCLINATION_COLUMN = "inclination RMSE (MLP)"


def _rmse(pred, truth, cols=slice(0, FLEX)) -> float:
    """RMSE in degrees over the flexion joints (by default); `pred` may be
    one row for every frame."""
    return float(np.sqrt(((pred[..., cols] - truth[..., cols]) ** 2).mean()))


def grasp_accuracy(
    reference: Frames, test: Frames, pred: np.ndarray, error_var: np.ndarray, obj: str = "box"
) -> float | None:
    """Exp IV's classifier on predicted angles -> accuracy over the test
    sequences of `obj` (None unless both grasps of it are in `reference`)."""
    correct = total = 0
    for o in [obj]:
        grasps = sorted(set(reference.grasp[reference.obj == o]))
        if len(grasps) < 2:
            continue
        cells = []
        for g in grasps:
            r = reference[(reference.obj == o) & (reference.grasp == g)]
            n_seq = len(np.unique(r.seq))
            cells.append((r.m.mean(0), r.m.var(0) + error_var, np.log(n_seq)))
        for s in np.unique(test.seq[test.obj == o]):
            rows = test.seq == s
            y = pred[rows]
            ll = [
                lp - 0.5 * np.sum((y - mu) ** 2 / var + np.log(2 * np.pi * var))
                for mu, var, lp in cells
            ]
            correct += grasps[int(np.argmax(ll))] == test.grasp[rows][0]
            total += 1
    return correct / total if total else None


def transfer_table(
    recording,
    window: int = 8,
    n_pca: int = 15,
    seed: int = 0,
    cfg: SegmentationConfig = SegmentationConfig(),
    inclination: bool = False,
) -> list[dict]:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import Ridge
    from sklearn.neural_network import MLPRegressor

    selfs = recording.select(role=SELF_OBSERVATION)
    demos = [s for s in recording.select(role="demonstration") if s.motor is not None]
    joints = motor_channels(inclination)
    own = _stack(selfs, ds.raw_features(selfs, cfg, progress=False), None, len(demos), joints)
    demo = _stack(demos, ds.raw_features(demos, cfg, progress=False), window, joints=joints)
    reference = demo[demo.view == "v0"]

    def models():
        yield "linear (ridge)", Ridge(alpha=1.0)
        yield "MLP 128-64", MLPRegressor(hidden_layer_sizes=(128, 64), max_iter=300,
                                         alpha=1e-2, early_stopping=True,
                                         random_state=seed)  # fmt: skip

    def score(train: Frames, test: Frames):
        pca = fit_pca(train.x, n_pca, descriptor_scale(train.x, cfg))
        w = np.sqrt(pca.explained_variance)
        mu, sd = train.m.mean(0), train.m.std(0) + 1e-9
        out = {}
        for name, model in models():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                model.fit(pca.transform(train.x) / w, (train.m - mu) / sd)
            pred = model.predict(pca.transform(test.x) / w) * sd + mu
            out[name] = _rmse(pred, test.m)
        fitted = model.predict(pca.transform(train.x) / w) * sd + mu
        if inclination:
            out[INCLINATION_COLUMN] = _rmse(pred, test.m, slice(FLEX, None))
        out["spread (predict the mean)"] = _rmse(test.m.mean(0), test.m)
        out["box grasp accuracy (MLP map)"] = grasp_accuracy(
            reference, test, pred, ((fitted - train.m) ** 2).mean(0)
        )
        return out

    def joined(*parts: Frames) -> Frames:
        return Frames(*(np.concatenate(f) for f in zip(*parts, strict=True)))

    new = demo[np.isin(demo.view, NEW_VIEWS)]
    spread = _rmse(new.m.mean(0), new.m)
    zero = np.zeros(new.m.shape[1])
    rows = [
        {"train": "none: the glove's own angles", "test": "demonstrations v1-v4",
         "linear (ridge)": 0.0, "MLP 128-64": 0.0,
         **({INCLINATION_COLUMN: 0.0} if inclination else {}),
         "spread (predict the mean)": spread,
         "box grasp accuracy (MLP map)": grasp_accuracy(reference, new, new.m, zero)},
        {"train": "self-observation (all viewpoints)", "test": "demonstrations v1-v4",
         **score(own, new)},
        {"train": "self-observation + demonstrations v0", "test": "demonstrations v1-v4",
         **score(joined(own, reference), new)},
    ]  # fmt: skip
    uniq = sorted(set(demo.view))
    half = uniq[::2]
    tr = np.isin(demo.view, half)
    rows.append({"train": f"demonstrations {','.join(half)}",
                 "test": f"demonstrations {','.join(v for v in uniq if v not in half)}",
                 **score(demo[tr], demo[~tr])})  # fmt: skip
    even = new.trial % 2 == 0
    rows.append({"train": "oracle: self + v0 + even trials of v1-v4", "test": "odd trials of v1-v4",
                 **score(joined(own, reference, new[even]), new[~even])})  # fmt: skip
    for v in uniq[:2]:
        sel = demo.view == v
        a, b = sel & (demo.trial % 2 == 0), sel & (demo.trial % 2 == 1)
        rows.append({"train": f"{v}, even trials", "test": f"{v}, odd trials",
                     **score(demo[a], demo[b])})  # fmt: skip
    return rows


def _cell(column: str, x: float | None) -> str:
    return "–" if x is None else f"{x:.3f}" if "accuracy" in column else f"{x:.1f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("recording")
    p.add_argument("--window", type=int, default=8)
    p.add_argument("--upright", action="store_true", help="turn the crops upright (ours)")
    p.add_argument("--descriptors", action="store_true", help="add shape descriptors (ours)")
    p.add_argument("--inclination", action="store_true", help="also map the hand's inclination")
    args = p.parse_args(argv)
    cfg = SegmentationConfig(upright=args.upright, descriptors=args.descriptors)
    try:
        rows = transfer_table(
            load_recording(args.recording), args.window, cfg=cfg, inclination=args.inclination
        )
    except ImportError:
        print("map_transfer needs scikit-learn (pip install -e '.[test]')", file=sys.stderr)
        return 1
    cols = [k for k in rows[0] if k not in ("train", "test")]
    print("| train | test | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for r in rows:
        print(f"| {r['train']} | {r['test']} | " + " | ".join(_cell(c, r[c]) for c in cols) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
