# Longer than 400 lines: the map study's measurements, each a few lines beside its kin, and the run
# that makes them.
"""The map study: what the visuo-motor map carries from the
viewpoint it learned on to new ones, measured by what decides a grasp.

For each recording (one seed of a world) and each feature route, the
study's map -- one 15-5-1 tanh network per joint, trained by the study's
own backprop (`inference.classical.train_vmm_backprop`) on Exp IV's data:
all self-observation and the training viewpoint's demonstrations with
their glove -- reads every demonstration, and is measured by

- **spread and bias**: RMSE per viewpoint; per (viewpoint, grasp) the mean
  signed error per joint over the last frames, its length by frame from
  the end, and the true angles' between-grasp distance beside it
  (`inference.map_diagnostics.map_bias`, the one the joint model reports);
- **separation**: per viewpoint, how far apart the two grasps' mean
  readings of an object are in units of their pooled within-grasp spread
  (a d'), against the same on the true angles;
- **the cross-view classifier**: the plain rule of `inference.plain_rule`
  (`nearest_class_mean`) on sequence readings -- classes from the training
  viewpoint's readings, scored on the new viewpoints' readings; the same on
  the true angles (what the map had to carry); classes from the learner's
  own grasps (their glove; the map's readings of them on new viewpoints);
- **an oracle map** trained also on the glove of the even trials of the new
  viewpoints (what these features hold there), scored on their odd trials
  beside the plain map on the same trials;
- **learning curves**: the same against the share of self-observation
  sequences (study's features), and against the encoder's size (features
  learned from self-observation, `data.encoder`).

    mirror study map --out DIR RECORDING [RECORDING ...] [--seed S] [--tiny]

Every number is per recording; `results.json` holds them with their mean
and spread over recordings, `report.md` the tables and `figures/` the
curves. A recording already studied in DIR (same file stamp and settings)
is read back, not studied again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np

from mirror_neurons.data.encoder import EncoderConfig
from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.data.recording import (
    SELF_OBSERVATION,
    Recording,
    join_recordings,
    load_recording,
    read_motor,
)
from mirror_neurons.data.support import atomic
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.classical import forward_rows, train_vmm_backprop
from mirror_neurons.inference.map_diagnostics import map_bias
from mirror_neurons.inference.plain_rule import nearest_class_mean
from mirror_neurons.inference.settings import VisionSettings
from mirror_neurons.reports.studies.map_study_report import map_study_summary, report, write_figures
from mirror_neurons.reports.studies.study import Study
from mirror_neurons.reports.sweep.engine import Engine, EngineSettings, Task
from mirror_neurons.reports.sweep.layout import OutLayout

RESULT_VERSION = 2  # 2: every classifier scored on the same object's sequences


#: The separation's floor on a joint's within-grasp sd (degrees): a joint
#: the simulator holds fixed within a grasp would otherwise divide by ~0.
SD_FLOOR_DEG = 1.0


@dataclass(frozen=True)
class MapStudyConfig:
    """The study's settings, declared once.

    - `training_view`: the viewpoint of the labelled demonstrations (Exp IV's).
    - `window`: a sequence's closing frames that make its reading (Exp IV's 8).
    - `n_pca`, `n_hidden`: the study's features and map.
    - `fractions`: shares of the self-observation sequences of the curve.
    - `encoders`: (channels, hidden) of the learned features' encoders, the
      last the default `EncoderConfig`'s and the learned route's (none: the
      study's features alone, `pca_only`); `encoder_epochs`, `encoder_batch`
      their training's.
    """

    training_view: str = "v0"
    window: int = 8
    n_pca: int = 15
    n_hidden: int = 5
    fractions: tuple[float, ...] = (0.125, 0.25, 0.5, 1.0)
    encoders: tuple[tuple[tuple[int, int, int], int], ...] = (
        ((8, 16, 32), 64),
        ((16, 32, 64), 128),
        ((32, 64, 128), 256),
    )
    encoder_epochs: int = EncoderConfig().epochs
    encoder_batch: int = EncoderConfig().batch
    max_epochs: int = 1000


def pca_only(config: MapStudyConfig = MapStudyConfig()) -> MapStudyConfig:
    """The study's features alone: no encoder is trained (each costs minutes
    of a core per recording; see reports/benchmarks.md)."""
    return dataclasses.replace(config, encoders=())


def tiny() -> MapStudyConfig:
    """A configuration for tests: two fractions, one small encoder."""
    return MapStudyConfig(
        n_pca=5,
        fractions=(0.5, 1.0),
        encoders=(((4, 8, 8), 16),),
        encoder_epochs=1,
        encoder_batch=16,
        max_epochs=200,
    )


@dataclass
class _Rows:
    """One row per sequence: its per-frame features `v`, glove `m`, `found`,
    and its viewpoint, grasp, object, trial and role."""

    seqs: list
    feats: list = field(default_factory=list)

    def pick(self, keep) -> _Rows:
        idx = [i for i, s in enumerate(self.seqs) if keep(s)]
        return _Rows([self.seqs[i] for i in idx], [self.feats[i] for i in idx])

    def frames(self, window: int | None):
        """Frames with a hand of each sequence's closing `window` frames ->
        (v, m, sequence index, frame counted from the end)."""
        v, m, seq, back = [], [], [], []
        for i, f in enumerate(self.feats):
            n = len(f.found)
            keep = np.zeros(n, bool)
            keep[ds.window(n, window)] = True
            keep &= f.found
            v.append(f.v[keep])
            m.append(f.m[keep])
            seq += [i] * int(keep.sum())
            back.append(n - 1 - np.flatnonzero(keep))
        return np.concatenate(v), np.concatenate(m), np.array(seq, int), np.concatenate(back)


def _features(recording: Recording, route: VisionSettings, selfs, key) -> tuple:
    """The route's feature pipeline, fitted on self-observation as a fit
    does (`inference.prepare`), and its projection of `selfs`."""
    raws = ds.raw_features(selfs, route.segmentation, progress=False)
    if route.learned_features:
        pipe, whiten = ds.fit_learned_features(
            raws, [read_motor(s, FLEXION_JOINTS) for s in selfs], route.segmentation,
            route.encoder, key=key,
        )  # fmt: skip
    else:
        pipe, whiten = ds.fit_features(raws, route.n_pca, route.segmentation)
    return pipe, whiten


def _rows(seqs, pipe, whiten, route: VisionSettings) -> _Rows:
    raws = ds.raw_features(seqs, route.segmentation, progress=False)
    return _Rows(list(seqs), ds.sequence_features(seqs, ds.project(raws, pipe, whiten), True))


def _train_map(key, train: list[_Rows], config: MapStudyConfig):
    """The study's map on the frames of `train` (self-observation whole, the
    demonstrations' closing `config.window` frames) -> predict(v) in degrees."""
    parts = [r.frames(None if r is train[0] else config.window) for r in train]
    v = np.concatenate([p[0] for p in parts])
    m = np.concatenate([p[1] for p in parts])
    motor = ds.Standardiser.fit(m)
    res = train_vmm_backprop(key, v, motor(m), config.n_hidden, max_epochs=config.max_epochs)

    def predict(x: np.ndarray) -> np.ndarray:
        return motor.invert(forward_rows(res.weights, x))

    return predict


def _readings(rows: _Rows, predict, window: int):
    """Per sequence, the mean map reading and the mean true angles over its
    closing frames with a hand -> (readings (N, J), glove (N, J)); NaN rows
    for a sequence with no such frame."""
    v, m, seq, _ = rows.frames(window)
    pred = predict(v) if len(v) else np.zeros((0, m.shape[1]))
    n = len(rows.seqs)
    out = np.full((2, n, m.shape[1]), np.nan)
    for i in range(n):
        here = seq == i
        if here.any():
            out[0, i], out[1, i] = pred[here].mean(axis=0), m[here].mean(axis=0)
    return out[0], out[1]


def _separation(x: np.ndarray, grasps: list, objects: list) -> float | None:
    """d' of the two grasps of the one object with both: the length of the
    difference of their means in units of the pooled within-grasp sd
    (floored at `SD_FLOOR_DEG`)."""
    for obj in sorted(set(objects)):
        here = np.array([o == obj for o in objects]) & np.isfinite(x).all(axis=1)
        kinds = sorted({g for g, h in zip(grasps, here, strict=True) if h})
        if len(kinds) != 2:
            continue
        g = np.array(grasps)
        by = [x[here & (g == k)] for k in kinds]
        if min(len(b) for b in by) < 2:
            return None
        dof = sum(len(b) for b in by) - 2
        var = sum(((b - b.mean(axis=0)) ** 2).sum(axis=0) for b in by) / dof
        z = (by[0].mean(axis=0) - by[1].mean(axis=0)) / np.sqrt(np.maximum(var, SD_FLOOR_DEG**2))
        return float(np.linalg.norm(z))
    return None


def _accuracy(train_x, train_rows: _Rows, test_x, test_rows: _Rows, obj: str | None) -> dict:
    """The plain rule on the test rows of `obj` (the object demonstrated
    with both grasps), classes from (train_x, its rows' grasps) of it;
    accuracy None where the classes hold fewer than two grasps of it."""
    tr = [i for i, s in enumerate(train_rows.seqs)
          if s.object == obj and np.isfinite(train_x[i]).all()]  # fmt: skip
    te = [i for i, s in enumerate(test_rows.seqs) if s.object == obj]
    if len({train_rows.seqs[i].grasp for i in tr}) < 2 or not te:
        return {"accuracy": None, "n_test": 0}
    got = nearest_class_mean(train_x[tr], [train_rows.seqs[i].grasp for i in tr], test_x[te])
    right = sum(d == test_rows.seqs[i].grasp for d, i in zip(got, te, strict=True))
    return {"accuracy": right / len(te), "n_test": len(te)}


def _measure(predict, demos: _Rows, own: _Rows, config: MapStudyConfig, test=None) -> dict:
    """Everything the study reads off one map (see the module docstring);
    `test` selects the new viewpoints' sequences it is scored on."""
    tv = config.training_view
    train = demos.pick(lambda s: s.viewpoint == tv)
    new = demos.pick(test or (lambda s: s.viewpoint != tv))
    # spread and bias, frame by frame
    v, m, seq, back = demos.frames(config.window)
    err = predict(v) - m
    views = np.array([demos.seqs[i].viewpoint for i in seq])
    grasps = np.array([demos.seqs[i].grasp or "" for i in seq])
    scored = {s.sequence for s in new.seqs}
    chosen = np.array([demos.seqs[i].sequence in scored for i in seq]) | (views == tv)
    sq = (err**2).mean(axis=1)
    obj = np.array([demos.seqs[i].object for i in seq])
    box = _two_grasp_object(demos)
    on_box = chosen & (obj == box)
    bias = map_bias(err[on_box], m[on_box], views[on_box], grasps[on_box], back[on_box])
    per_view = {w: float(np.sqrt(sq[chosen & (views == w)].mean()))
                for w in sorted(set(views[chosen]))}  # fmt: skip
    new_lengths = [c["length_deg"] for k, c in bias["per_viewpoint_grasp"].items()
                   if not k.startswith(f"{tv}/") and c["length_deg"] is not None]  # fmt: skip
    # sequence readings, separation and the cross-view classifier
    r_train, g_train = _readings(train, predict, config.window)
    r_new, g_new = _readings(new, predict, config.window)
    sep = {}
    for w in sorted({s.viewpoint for s in train.seqs + new.seqs}):
        rows, (r, g) = (train, (r_train, g_train)) if w == tv else (new, (r_new, g_new))
        here = [i for i, s in enumerate(rows.seqs) if s.viewpoint == w]
        gs, os_ = [rows.seqs[i].grasp for i in here], [rows.seqs[i].object for i in here]
        sep[w] = {"readings": _separation(r[here], gs, os_), "glove": _separation(g[here], gs, os_)}
    own_new = own.pick(lambda s: s.viewpoint != tv)
    r_own = _readings(own_new, predict, config.window)[0] if own_new.seqs else None
    g_own_all = _readings(own, predict, config.window)[1] if own.seqs else None
    return {
        "rmse_deg": {
            "training_view": per_view.get(tv),
            "new_views": float(np.sqrt(sq[chosen & (views != tv)].mean())),
            "per_viewpoint": per_view,
        },  # fmt: skip
        "bias": bias,
        "bias_new_mean_length_deg": float(np.mean(new_lengths)) if new_lengths else None,
        "separation": sep,
        "cross_view": {  # all on the new viewpoints' sequences of the same object
            "readings": _accuracy(r_train, train, r_new, new, box),
            "glove": _accuracy(g_train, train, g_new, new, box),
            "training_view_readings": _accuracy(r_train, train, r_train, train, box),
            "own_glove": _accuracy(g_own_all, own, r_new, new, box) if own.seqs else None,
            "own_readings": _accuracy(r_own, own_new, r_new, new, box) if own_new.seqs else None,
        },
    }


def _two_grasp_object(demos: _Rows) -> str | None:
    """The object demonstrated with both grasps (the box of Table 2)."""
    for obj in sorted({s.object for s in demos.seqs}):
        if len({s.grasp for s in demos.seqs if s.object == obj}) == 2:
            return obj
    return None


def _even(seq) -> bool:
    return int(hashlib.sha256(ds.trial_key(seq).encode()).hexdigest(), 16) % 2 == 0


def study_recording(recording: Recording, config: MapStudyConfig, *, key) -> dict:
    """The map study of one recording (see the module docstring)."""
    selfs = recording.select(role=SELF_OBSERVATION)
    own_seqs = recording.select(role="own")
    demo_seqs = [s for s in recording.select(role="demonstration") if s.motor is not None]
    if not any(s.viewpoint == config.training_view for s in demo_seqs):
        raise ValueError(
            f"{recording.root}: no demonstration with a glove from the training viewpoint "
            f"{config.training_view!r}"
        )
    out: dict = {"recording": str(recording.root), "routes": {}, "curve": []}
    k_map, k_curve, k_enc = jax.random.split(key, 3)
    tv = config.training_view

    def route_rows(route: VisionSettings, subset, k):
        pipe, whiten = _features(recording, route, subset, k)
        return (_rows(subset, pipe, whiten, route), _rows(demo_seqs, pipe, whiten, route),
                _rows(own_seqs, pipe, whiten, route))  # fmt: skip

    def study(route: VisionSettings, subset, k, oracle: bool):
        self_rows, demos, own = route_rows(route, subset, k)
        train = [self_rows, demos.pick(lambda s: s.viewpoint == tv)]
        predict = _train_map(k, train, config)
        res = _measure(predict, demos, own, config)
        if oracle:
            odd = lambda s: s.viewpoint != tv and not _even(s)  # noqa: E731
            seen = demos.pick(lambda s: s.viewpoint != tv and _even(s))
            oracle_predict = _train_map(k, [*train, seen], config)
            res["oracle"] = {
                "plain": _measure(predict, demos, own, config, test=odd),
                "oracle": _measure(oracle_predict, demos, own, config, test=odd),
            }
        return res

    pca = VisionSettings(n_pca=config.n_pca)
    out["routes"]["pca"] = study(pca, selfs, k_map, oracle=True)
    order = np.asarray(jax.random.permutation(k_curve, len(selfs)))
    for frac in config.fractions:
        subset = [selfs[i] for i in sorted(order[: max(int(round(frac * len(selfs))), 2)])]
        res = out["routes"]["pca"] if frac == 1.0 else study(pca, subset, k_map, oracle=False)
        out["curve"].append({"fraction": frac, "sequences": len(subset), **_curve_point(res)})
    out["encoders"] = []
    for channels, hidden in config.encoders:
        enc = EncoderConfig(
            channels=channels,
            hidden=hidden,
            epochs=config.encoder_epochs,
            batch=config.encoder_batch,
        )
        res = study(VisionSettings(learned_features=True, encoder=enc), selfs, k_enc, oracle=False)
        out["encoders"].append({"channels": list(channels), "hidden": hidden, **_curve_point(res)})
    if config.encoders:  # the last encoder, the default's, is the learned route
        out["routes"]["learned"] = res
    return out


def _curve_point(res: dict) -> dict:
    return {
        "rmse_new_deg": res["rmse_deg"]["new_views"],
        "bias_new_mean_length_deg": res["bias_new_mean_length_deg"],
        "cross_view_readings": res["cross_view"]["readings"]["accuracy"],
    }


def recording_key(recording: tuple[Path, ...], config: MapStudyConfig, seed: int) -> str:
    """The key a recording's study is kept under in OUT: its manifests' paths,
    times and sizes, the configuration, the seed and `RESULT_VERSION`."""
    files = []
    for folder in recording:
        st = (folder / "manifest.csv").stat()
        files.append([str(folder.resolve()), st.st_mtime_ns, st.st_size])
    files = files[0] if len(files) == 1 else files  # one recording's key as it always was
    text = json.dumps([*files, dataclasses.asdict(config), seed, RESULT_VERSION])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _study_task(recording: tuple[str, ...], config: MapStudyConfig, seed: int, i: int,
                path: str) -> dict:  # fmt: skip
    """One recording's study (the i-th), kept at `path`: a task of the engine."""
    rec = join_recordings([load_recording(p) for p in recording])
    res = study_recording(rec, config, key=jax.random.fold_in(jax.random.PRNGKey(seed), i))
    atomic.write_text(Path(path), json.dumps(res, indent=1))
    return res


def study_map(out: str | Path, recordings: list, config: MapStudyConfig, seed: int = 0,
              engine: EngineSettings = EngineSettings(workers=0)) -> dict:  # fmt: skip
    """Study each recording on `engine` (those OUT keeps are read back),
    then write OUT's results.json, report.md and figures -> the results. A
    recording may be a tuple of folders, read as one
    (`data.recording.join_recordings`: a learner's and its test recording)."""
    out = Path(out)
    recordings = [tuple(map(Path, r)) if isinstance(r, (tuple, list)) else (Path(r),)
                  for r in recordings]  # fmt: skip
    for r in recordings:  # each refused, if bad, before any work
        join_recordings([load_recording(p) for p in r])
    paths = [OutLayout(out).studied(i, recording_key(r, config, seed))
             for i, r in enumerate(recordings)]  # fmt: skip
    tasks = [Task(f"map study recording {i}", _study_task,
                  (tuple(map(str, r)), config, seed, i, str(path)))
             for i, (r, path) in enumerate(zip(recordings, paths, strict=True))
             if not path.exists()]  # fmt: skip
    with Engine(engine) as running:
        running.run(tasks)
    per = [json.loads(path.read_text()) for path in paths]
    results = {"version": RESULT_VERSION, "config": dataclasses.asdict(config), "seed": seed,
               "recordings": per, "summary": map_study_summary(per)}  # fmt: skip
    write_figures(results, OutLayout(out).figures)
    atomic.write_text(OutLayout(out).results, json.dumps(results, indent=1))
    atomic.write_text(OutLayout(out).report, report(results))
    return results


def _add_arguments(s) -> None:
    from mirror_neurons.reports.cli.common import add_engine_arguments, add_json

    s.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING",
        help="one per seed or world; REC+REC reads recordings as one (a learner's and its test)",
    )
    s.add_argument(
        "--out", required=True, help="folder to write (a recording studied there is read back)"
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the maps' and encoders' keys")
    s.add_argument(
        "--pca-only",
        action="store_true",
        help="the study's features alone: no encoder trained, no learned route",
    )
    s.add_argument("--tiny", action="store_true", help="a tiny configuration (for tests)")
    add_engine_arguments(s)
    add_json(s)


def _run(args) -> dict:
    from mirror_neurons.reports.cli.common import on_engine

    config = tiny() if args.tiny else MapStudyConfig()
    config = pca_only(config) if args.pca_only else config
    recordings = [tuple(r.split("+")) if "+" in r else r for r in args.recordings]
    return on_engine(
        args, lambda engine: study_map(args.out, recordings, config, args.seed, engine)
    )


def _summary(args, results: dict) -> str:
    s = results["summary"]["pca"]
    return (f"wrote {args.out}/report.md, results.json and figures/ ({len(args.recordings)} "
            f"recordings); cross-view classifier on the map's readings "
            f"{s['cross_view_readings']['mean']:.3f}, on the true angles "
            f"{s['cross_view_glove']['mean']:.3f}")  # fmt: skip


STUDY = Study(
    name="map",
    help="what the visuo-motor map carries to new viewpoints: bias, separation, "
    "the cross-view classifier, an oracle, learning curves (reports/studies/map_study.py)",
    add_arguments=_add_arguments,
    run=_run,
    summary=_summary,
)
