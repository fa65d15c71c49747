"""From a recording to the standardised arrays the model conditions on.

Visual features: the study's pipeline (`data.features`), PCA whitened by the
training variance of each component. Motor states: the 15 flexion joints
(and the hand's inclination when asked for), standardised per channel.
Frames where no hand was found keep a NaN feature row here and are masked
out before anything reaches a sampler.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections import Counter, OrderedDict
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mirror_neurons.data.encoder import EncoderConfig, fit_encoder
from mirror_neurons.data.features import (
    FeaturePipeline,
    SegmentationConfig,
    descriptor_scale,
    extract_raw,
    fit_pca,
)
from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.data.landmarks import LandmarkConfig, landmark_features
from mirror_neurons.data.recording import (
    SELF_OBSERVATION,
    Recording,
    SequenceInfo,
    frame_files,
    read_frames,
    read_motor,
)
from mirror_neurons.data.support.kept import keep, kept_path, read_kept
from mirror_neurons.data.support.machine import cores
from mirror_neurons.model.joint import ModelData

NO_OBJECT = "none"


@dataclass(frozen=True)
class Standardiser:
    """Per-dimension affine standardisation: z = (x - mean) / sd."""

    mean: np.ndarray
    sd: np.ndarray

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, float) - self.mean) / self.sd

    def invert(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z)
        x = np.multiply(z, self.sd, dtype=np.result_type(z, self.sd, self.mean))
        x += self.mean  # in place: no second array of draws x frames
        return x

    @classmethod
    def fit(cls, x: np.ndarray) -> Standardiser:
        x = np.asarray(x, float)
        x = x[np.isfinite(x).all(axis=1)]
        return cls(x.mean(axis=0), np.maximum(x.std(axis=0), 1e-6))


class SequenceFeatures(NamedTuple):
    """Per-sequence arrays: `v (T, D)` whitened visual features (NaN where no
    hand), `found (T,)`, and `m (T, J)` degrees (J motor channels) or None
    (no glove)."""

    v: np.ndarray
    found: np.ndarray
    m: np.ndarray | None


def trial_of(seq: SequenceInfo) -> str:
    """The trial a sequence belongs to (its two eyes share one): the
    manifest's `trial` column where it has one, or else its name without a
    camera suffix (`-left`, `_left`)."""
    if trial := seq.metadata.get("trial"):
        return trial
    name = seq.sequence
    for sep in "-_":
        if seq.camera and name.endswith(f"{sep}{seq.camera}"):
            return name[: -len(seq.camera) - 1]
    return name


def trial_key(seq: SequenceInfo) -> str:
    """What a sequence shares with the other eye of its trial: the
    manifest's `trial` column, or else the glove file, or else its name
    without the camera suffix."""
    if trial := seq.metadata.get("trial"):
        return f"trial {trial}"
    return str(seq.motor) if seq.motor else trial_of(seq)


def trial_ids(sequences: list[SequenceInfo]) -> np.ndarray:
    """Each sequence's trial as an id in [0, N) (`trial_key`: the eyes of a
    binocular trial share one) -> `(N,)` int32."""
    return np.unique([trial_key(s) for s in sequences], return_inverse=True)[1].astype(np.int32)


def _progress(label: str, done: int, total: int) -> None:
    if done == total or done % max(total // 5, 1) == 0:
        print(f"{label}: {done}/{total} sequences", file=sys.stderr, flush=True)


#: Raw features kept in memory, most recently used first, at most this many
#: frames (~4 KB each): fits of one recording (Exp IV and IV+, the affordance
#: study) then decode and segment each frame once.
CACHE_FRAMES = 40_000
#: A sequence's raw features: values `(T, D)` and whether a hand was found `(T,)`.
RawPair = tuple[np.ndarray, np.ndarray]
_cache: OrderedDict[tuple, RawPair] = OrderedDict()
_cached = {"frames": 0}  # frames held in `_cache`, kept as it changes


def forget_raw_features() -> None:
    """Empties the cache of frames' raw features, so that the next read decodes again."""
    _cache.clear()
    _cached["frames"] = 0


def _keep(key: tuple, raw: RawPair) -> None:
    """Puts `raw` in the cache, dropping the least recently used beyond `CACHE_FRAMES`."""
    if key in _cache:
        _cached["frames"] -= len(_cache.pop(key)[1])
    _cache[key] = raw
    _cached["frames"] += len(raw[1])
    while _cached["frames"] > CACHE_FRAMES and len(_cache) > 1:
        _cached["frames"] -= len(_cache.popitem(last=False)[1][1])


def _stamp(path: Path) -> tuple[int, int, int]:
    """(files, newest mtime, total bytes) of a frame folder or video: a changed
    file changes the stamp, so the cache never serves stale features."""
    stats = [f.stat() for f in frame_files(path)] if path.is_dir() else [path.stat()]
    return len(stats), max(st.st_mtime_ns for st in stats), sum(st.st_size for st in stats)


def _raw_key(seq: SequenceInfo, config: SegmentationConfig) -> tuple:
    return (str(seq.frames), _stamp(seq.frames), config)


#: Where raw features are kept on disk beside the memory (`keeping_raw_features`).
_store: dict[str, Path | None] = {"folder": None}


@contextlib.contextmanager
def keeping_raw_features(folder: str | Path | None) -> Iterator[None]:
    """Within the block, the raw features computed of a sequence are kept in
    `folder` (one file per sequence, under its frames' path and stamp and the
    segmentation's settings) and read back from it, so that processes that
    read one recording decode and segment each frame once between them
    (None: memory only)."""
    before = _store["folder"]
    _store["folder"] = Path(folder) if folder is not None else None
    try:
        yield
    finally:
        _store["folder"] = before


def _extract(seq: SequenceInfo, stamp: tuple, config, share: bool = False) -> RawPair | None:
    """`seq`'s raw features, its frames' files stamped `stamp` (`_stamp`);
    None where `share` and another process is computing them for the store
    (`_segmented`)."""
    if isinstance(config, LandmarkConfig):  # the estimator's reading, kept on disk
        raw = landmark_features(read_frames(seq), config, source=seq.frames, stamp=stamp)
    else:
        raw = _segmented(seq, stamp, config, share)
    if raw is None:
        return None
    for arr in raw:
        arr.flags.writeable = False  # shared between callers
    return raw[0], raw[1]


def stored_at(folder: Path, seq: SequenceInfo, config: SegmentationConfig,
              stamp: tuple | None = None) -> Path:  # fmt: skip
    """The file of `seq`'s raw features in the store `folder`: under its
    frames' path and `stamp` (`_stamp`, taken now if not given) and the
    segmentation's settings."""
    stamp = _stamp(seq.frames) if stamp is None else stamp
    return _stored_at(folder, seq.frames, stamp, config)


def _stored_at(folder: Path, frames: Path, stamp: tuple, config: SegmentationConfig) -> Path:
    return kept_path(folder, str(Path(frames).resolve()), list(stamp), asdict(config))


def keep_raw_features_of(
    folder: str | Path,
    frames: str | Path,
    written: str | Path,
    images: np.ndarray,
    config: SegmentationConfig,
) -> None:
    """Keeps in the store `folder` (`keeping_raw_features`) the raw features
    of `images`, the frames just written at `written` (a video or a folder
    of images), for a sequence whose frames will be read at `frames`:
    `written` moved there (the same files, so the same stamp, `_stamp`). A
    fit that reads the sequence there then reads them from the store instead
    of decoding its frames; they are what it would compute of the decoded
    frames, since the formats the simulator writes are lossless."""
    values, found = extract_raw(images, config, workers=1)
    keep(_stored_at(Path(folder), Path(frames), _stamp(Path(written)), config),
         values=values, found=found)  # fmt: skip


def _segmented(
    seq: SequenceInfo, stamp: tuple, config: SegmentationConfig, share: bool = False
) -> RawPair | None:
    """The study's raw features of `seq`'s frames, from the store where kept
    there. With `share`, a sequence another process has claimed (a `.claim`
    file beside its features, made before it computes them) is left to it:
    None, and the caller asks again once it has done the rest."""
    folder = _store["folder"]
    if folder is None:
        return extract_raw(read_frames(seq), config, workers=1)
    path = stored_at(folder, seq, config, stamp)
    kept = read_kept(path, ("values", "found"))
    if kept is not None and kept["values"].shape == (len(kept["found"]), config.n_raw):
        return kept["values"], kept["found"]
    claim = path.with_suffix(".claim")
    if share:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.close(os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return None
    try:
        values, found = extract_raw(read_frames(seq), config, workers=1)
        keep(path, values=values, found=found)
    finally:
        if share:
            claim.unlink(missing_ok=True)
    return values, found


def raw_features(
    sequences: list[SequenceInfo],
    config: SegmentationConfig,
    progress: bool = True,
    workers: int | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Pre-PCA features of every sequence -> [(values (T, D), found (T,))],
    read-only (recently computed ones come from an in-memory cache). With a
    `data.landmarks.LandmarkConfig` for `config`, the values are the
    pretrained estimator's 15 flexion angles (missing where it finds no hand).

    Sequences not in the cache are decoded and segmented on `workers`
    threads (default: one per core), a sequence to a thread: OpenCV and
    numpy release the GIL, and a sequence's frames are too few to share
    out among threads themselves. Each frame's features are the same
    whichever thread computes them. Within `keeping_raw_features`, they are
    also read from and kept in its folder, shared with other processes."""
    keys = [_raw_key(seq, config) for seq in sequences]
    found: dict[tuple, RawPair] = {}
    for key in keys:
        if key in _cache:
            _cache.move_to_end(key)
            found[key] = _cache[key]
    todo = {key: seq for key, seq in zip(keys, sequences, strict=True) if key not in found}
    done = len(sequences) - len(todo)
    if progress and not todo:
        _progress("features", done, len(sequences))
    workers = min(workers or cores(), max(len(todo), 1))

    def extract(item: tuple[tuple, SequenceInfo], share: bool) -> RawPair | None:
        (_, stamp, _), seq = item  # the key's stamp: the files are stamped once
        return _extract(seq, stamp, config, share)

    with ThreadPoolExecutor(workers) as pool:
        # Where the store is shared, sequences another process is computing
        # are left to it at first, and read (or computed) after the rest.
        for share in (True, False) if _store["folder"] is not None else (False,):
            computed = pool.map(partial(extract, share=share), todo.items())
            left = {}
            for (key, seq), raw in zip(todo.items(), computed, strict=True):
                if raw is None:
                    left[key] = seq
                    continue
                found[key] = raw
                _keep(key, raw)
                done += 1
                if progress:
                    _progress("features", done, len(sequences))
            todo = left
            if not todo:
                break
    return [found[key] for key in keys]


def fit_features(
    raws: list[tuple[np.ndarray, np.ndarray]], n_components: int, config: SegmentationConfig
) -> tuple[FeaturePipeline, Standardiser]:
    """PCA on the frames with a hand, then whitening of the components."""
    values = np.concatenate([v[f] for v, f in raws])
    if len(values) <= n_components:
        raise ValueError(f"only {len(values)} frames with a hand found: too few for PCA")
    pca = fit_pca(values, n_components, descriptor_scale(values, config))
    whiten = Standardiser(np.zeros(n_components), np.sqrt(pca.explained_variance))
    return FeaturePipeline(config, pca), whiten


def fit_landmark_features(
    raws: list[tuple[np.ndarray, np.ndarray]], config: LandmarkConfig
) -> tuple[FeaturePipeline, Standardiser]:
    """The estimator's angles as features, standardised over the frames in
    which it found a hand."""
    values = np.concatenate([v[f] for v, f in raws])
    if len(values) < 2:
        raise ValueError(
            f"the hand-pose estimator found a hand in only {len(values)} training frames"
        )
    return FeaturePipeline(config), Standardiser.fit(values)


def fit_learned_features(
    raws: list[tuple[np.ndarray, np.ndarray]],
    motor: list[np.ndarray],
    config: SegmentationConfig,
    encoder_config: EncoderConfig,
    *,
    key,
    progress: bool = False,
) -> tuple[FeaturePipeline, Standardiser]:
    """An encoder trained to read the standardised motor states `motor` (one
    `(T, D)` array per sequence of `raws`, the glove of self-observation)
    from the frames with a hand, then whitening of its outputs over them."""
    values = np.concatenate([v[f] for v, f in raws])[:, : config.crop_size**2]
    targets = np.concatenate([m[f] for (_, f), m in zip(raws, motor, strict=True)])
    if len(values) < encoder_config.batch:
        raise ValueError(
            f"only {len(values)} self-observation frames with a hand found: too few to learn "
            f"features from (one batch is {encoder_config.batch})"
        )
    encoder = fit_encoder(
        values,
        Standardiser.fit(targets)(targets),
        config.crop_size,
        encoder_config,
        key=key,
        progress=progress,
    )
    pipe = FeaturePipeline(config, encoder=encoder)
    return pipe, Standardiser.fit(pipe.transform(values))


def project(
    raws: list[tuple[np.ndarray, np.ndarray]], pipe: FeaturePipeline, whiten: Standardiser
) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for values, found in raws:
        z = np.full((len(values), pipe.n_features), np.nan)
        if found.any():
            z[found] = whiten(pipe.transform(values[found]))
        out.append((z, found))
    return out


def window(n_frames: int, size: int | None) -> slice:
    """The last `size` frames of a sequence (all when None)."""
    return slice(max(n_frames - size, 0) if size else 0, n_frames)


@dataclass(frozen=True)
class Labels:
    """The grasp and object vocabularies and the cells seen in training."""

    grasps: tuple[str, ...]
    objects: tuple[str, ...]
    cells: tuple[tuple[int, int], ...]

    def object_index(self, name: str | None, where: str) -> int:
        """Index of an object label; -1 (marginalise) when empty."""
        if name is None:
            return -1
        if name not in self.objects:
            raise ValueError(
                f"{where}: object '{name}' was never seen when the model was fitted "
                f"(known: {', '.join(self.objects)})"
            )
        return self.objects.index(name)

    def grasp_index(self, name: str, where: str) -> int:
        if name not in self.grasps:
            raise ValueError(
                f"{where}: grasp '{name}' was never seen when the model was fitted "
                f"(known: {', '.join(self.grasps)})"
            )
        return self.grasps.index(name)


def sequence_labels(
    labels: Labels, demos: list[SequenceInfo]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each demonstration's grasp and object index, and its weight as
    evidence of its trial's grasp: 1 over the trial's sequences (its cameras),
    so that a trial's eyes count one grasp between them."""
    per_trial = Counter(trial_key(s) for s in demos)
    grasp = np.array([labels.grasps.index(s.grasp) for s in demos], int)
    obj = np.array([labels.objects.index(s.object or NO_OBJECT) for s in demos], int)
    weight = np.array([1.0 / per_trial[trial_key(s)] for s in demos])
    return grasp, obj, weight


def labels_of(demos: list[SequenceInfo]) -> Labels:
    grasps = tuple(sorted({s.grasp for s in demos}))
    objects = tuple(sorted({s.object or NO_OBJECT for s in demos}))
    cells = tuple(
        sorted({(grasps.index(s.grasp), objects.index(s.object or NO_OBJECT)) for s in demos})
    )
    return Labels(grasps, objects, cells)


def build_model_data(
    self_feats: list[SequenceFeatures],
    demo_feats: list[SequenceFeatures],
    demos: list[SequenceInfo],
    labels: Labels,
    motor: Standardiser | None,
    window_size: int | None,
    use_demo_glove: bool = True,
    own: np.ndarray | None = None,
    others_read: bool = True,
) -> ModelData:
    """Stacks standardised arrays for the model; frames without a hand are
    masked, never passed on as NaN.

    `own[i]` marks demonstration row i as the learner's own grasp
    (`demo_own`): its glove is observed under its cell's mixture, the map's
    error on its frames is measured among self-observation only, and its
    label does not inform the affordance prior (weight 0).
    `others_read=False` reads no frame of the others' demonstrations
    (`demo_seen` False): their labels alone remain, for the prior."""
    d_in = (self_feats or demo_feats)[0].v.shape[1]
    d_m = len(FLEXION_JOINTS) if motor is None else len(motor.mean)
    if self_feats:
        sv = np.concatenate([f.v[f.found] for f in self_feats])
        sm = np.concatenate([motor(f.m[f.found]) for f in self_feats])
        s_seq = np.concatenate([np.full(f.found.sum(), i) for i, f in enumerate(self_feats)])
    else:
        sv, sm, s_seq = np.zeros((0, d_in)), np.zeros((0, d_m)), np.zeros(0, int)
    cell_of = {c: i for i, c in enumerate(labels.cells)}
    sg, so, sw = sequence_labels(labels, demos)
    own = np.zeros(len(demos), bool) if own is None else np.asarray(own, bool)
    sw = np.where(own, 0.0, sw)
    dv, dm, dc, dg, ds, dq, do = [], [], [], [], [], [], []
    for i, (f, g, o) in enumerate(zip(demo_feats, sg, so, strict=True)):
        w = window(len(f.v), window_size)
        v = f.v[w]
        seen = f.found[w] & (others_read or own[i])
        glove = ((use_demo_glove and others_read) or own[i]) and f.m is not None
        dv.append(np.where(seen[:, None], v, 0.0))
        dm.append(motor(f.m[w]) if glove and motor is not None else np.zeros((len(v), d_m)))
        dc.append(np.full(len(v), cell_of[(g, o)]))
        dg.append(np.full(len(v), glove))
        ds.append(seen)
        dq.append(np.full(len(v), i))
        do.append(np.full(len(v), own[i]))
    data = ModelData(
        self_v=sv,
        self_m=sm,
        seq_grasp=sg,
        seq_object=so,
        demo_v=np.concatenate(dv),
        demo_m=np.concatenate(dm),
        demo_cell=np.concatenate(dc),
        demo_glove=np.concatenate(dg).astype(bool),
        demo_seen=np.concatenate(ds).astype(bool),
        self_seq=s_seq,
        demo_seq=np.concatenate(dq),
        seq_weight=sw,
        demo_own=np.concatenate(do).astype(bool) if own.any() else None,
    )
    for name, arr in data._asdict().items():
        if arr is not None and not np.isfinite(np.asarray(arr, float)).all():
            raise ValueError(f"model data '{name}' holds NaN or infinity")  # never reach a sampler
    return data


def sequence_features(
    sequences: list[SequenceInfo],
    projected: list[tuple[np.ndarray, np.ndarray]],
    with_motor: bool,
    joints: tuple[str, ...] = FLEXION_JOINTS,
    always: np.ndarray | None = None,
) -> list[SequenceFeatures]:
    """Each sequence's features, and its glove where `with_motor` (or, for
    sequence i, `always[i]`) and one was worn."""
    out = []
    for i, (seq, (v, found)) in enumerate(zip(sequences, projected, strict=True)):
        wanted = with_motor or (always is not None and always[i])
        m = read_motor(seq, joints) if wanted and seq.motor is not None else None
        out.append(SequenceFeatures(v, found, m))
    return out


def select_training(recording: Recording, viewpoints=None) -> tuple[list, list]:
    """Self-observation rows (all viewpoints; the learner's own grasps,
    format 1.1's `actor=self`, among them) and demonstrations of others
    (restricted to `viewpoints` when given)."""
    selfs = recording.select(role=SELF_OBSERVATION)
    known = sorted({s.viewpoint for s in recording.sequences})
    unknown = [v for v in viewpoints or () if v not in known]
    if unknown:
        raise ValueError(
            f"{recording.root}: no viewpoint {', '.join(unknown)} in the recording "
            f"(its viewpoints: {', '.join(known)})"
        )
    demos = recording.select(role="demonstration", viewpoints=viewpoints)
    if not demos:
        where = f" from viewpoints {','.join(viewpoints)}" if viewpoints else ""
        raise ValueError(f"{recording.root}: no demonstration rows{where} to fit on")
    return selfs, demos
