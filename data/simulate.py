# Longer than 400 lines: a recording's design, its parts and their assembly share one seed stream,
# kept together so a split recording stays the same bytes.
"""Writes a synthetic recording (see `data/FORMAT.md`) with its ground truth.

The default design mirrors the source study: two grasps on three objects,
six viewpoints around the table, a binocular rig, demonstrators who differ,
plus self-observation by the learner (motor babbling, and the learner
handling the objects itself), seen from many random viewpoints.

Every trial draws from its own child of one `np.random.SeedSequence`, so a
seed gives byte-identical recordings whatever the number of worker processes.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import shutil
import sys
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from mirror_neurons.data import reach, world
from mirror_neurons.data.hand import (
    GLOVE_CHANNELS,
    INCLINATION_CHANNELS,
    clip_to_range,
    inclination,
)
from mirror_neurons.data.render import HAND, render_frames, table_background
from mirror_neurons.data.sensor import SENSORS, record
from mirror_neurons.data.support import atomic
from mirror_neurons.data.support.machine import cores, roomy_heap
from mirror_neurons.data.support.validate import SettingError

MANIFEST_COLUMNS = (
    "sequence",
    "frames",
    "motor",
    "grasp",
    "object",
    "viewpoint",
    "camera",
    "subject",
    "actor",
    "azimuth",
    "elevation",
)

#: What the simulator writes, beyond its design: 2 added the hand's
#: inclination to the motor files, 3 each trial's grip habit (`tuck`) to
#: `truth.json` (the frames and motor files of 2 unchanged), 4 the
#: human-calibrated reach (`data/reach.py`) as the default and the design's
#: `reach`, `anticipation` and `object_occludes`, 5 the manifest's `actor`
#: column (format 1.1: `self` on the learner's rows, whose handling of an
#: object now names the grasp it made; frames and motor files of 4
#: unchanged), 6 each sequence's frames as one lossless video by default
#: (`SimulationConfig.frame_format`; the pixels and motor files of 5 unchanged),
#: 7 the `quantile` sensor (`data/sensor.py`; `sensor="normal"` writes the
#: frames of 6, and the motor files are those of 6). A recording of another
#: version is stale as a kept result (it is still read, like any recording).
SIMULATOR_VERSION = 7
#: Frames per second of the recordings (the motor files' clock, and the videos').
FRAME_RATE = 15
#: How a sequence's frames are written (`SimulationConfig.frame_format`), the default first.
FRAME_FORMATS = ("video", "png")
#: Trials a simulation process must have, by default, to be worth starting.
JOBS_PER_PROCESS = 100


@dataclass(frozen=True)
class SimulationConfig:
    """The design of a simulated recording.

    **Arguments:**

    - `trials`: demonstration trials per (object, viewpoint); grasps are
      allotted in proportion to the object's affordance (`world.AFFORDANCES`).
    - `n_demonstrators`: people who demonstrate (the learner is another one).
    - `n_babble`: self-observation sequences, each from a random viewpoint;
      `babble_with_object` of them show the learner handling an object.
    - `demo_frames`, `babble_frames`: frames per sequence.
    - `self_both_grips`: the learner also grips the other way people do.
      Half of its self-observation sequences (alternately) fold ring and
      little fingers away in a precision grip and half do not, in babbling
      closures and in handling alike; otherwise it keeps its own habit.
    - `reach`: how hands reach and close (`reach.REACHES`): `human`, the
      default, calibrated on measurements of people (`data/reach.py`), or
      `late-closure`, the reach of simulator versions before 4. The
      learner's own handling reaches as the people do.
    - `anticipation`: how early the grasp shows in a `human` reach, in
      `reach.ANTICIPATION_RANGE`: 1 the measured curve, 0 none before
      contact, above 1 earlier than people.
    - `preshape_molding`: for `late-closure` only, how far its preshape has
      moved toward the grasp's final posture (`world.grasp_trajectory`'s
      `molding`): 0 gives both grasps one preshape.
    - `object_occludes`: the object is drawn where it is in front of the
      hand (True, as rendered), or always behind it, so that it never hides
      the fingers (False: a diagnostic, not a world).
    - `rig`, `people`, `lighting`: the cameras (`world.RigConfig`), the
      population people and the learner are drawn from (`world.People`) and
      the room's light (`world.LightingPool`). `SimulationConfig.world(name)`
      gives a named world's (`world.WORLDS`).
    - `noise_sd`, `sensor`: the camera's read noise, Gaussian of SD
      `noise_sd` grey levels, drawn as `sensor` (`data/sensor.py`
      `SENSORS`: `quantile`, the default, or `normal`, the draws of
      simulator versions before 7).
    - `write_masks`: also write the renderer's hand mask of every frame
      (`truth/masks/`), the ground truth of skin segmentation.
    - `frame_format`: how each sequence's frames are written: `video`, one
      lossless video (HuffYUV in AVI: what is read back is what was
      rendered, bit for bit) as a camera records, or `png`, a folder of
      images. The pixels are the same either way.
    """

    trials: tuple = (("small_sphere", 6), ("large_sphere", 6), ("box", 12))
    n_demonstrators: int = 4
    n_babble: int = 480
    babble_with_object: float = 0.75
    demo_frames: int = 15
    babble_frames: int = 20
    rig: world.RigConfig = world.RigConfig()
    people: world.People = world.People()
    lighting: world.LightingPool = world.LightingPool()
    noise_sd: float = 3.0
    write_masks: bool = False
    self_both_grips: bool = False
    reach: str = "human"
    anticipation: float = 1.0
    preshape_molding: float = 0.0
    object_occludes: bool = True
    frame_format: str = FRAME_FORMATS[0]
    sensor: str = SENSORS[0]

    @classmethod
    def world(cls, name: str = "default", **changes) -> SimulationConfig:
        """The design of the named world (`world.WORLDS`), with `changes`."""
        if name not in world.WORLDS:
            raise ValueError(f"world must be one of {', '.join(world.WORLDS)}, not {name!r}")
        return cls(**(world.WORLDS[name] | changes))

    @classmethod
    def tiny(cls, **changes) -> SimulationConfig:
        """A tiny design that still covers every object, grasp and viewpoint
        (one trial per sphere, two on the box, six self-observation
        sequences, six frames): seconds to simulate, for tests and examples."""
        design = dict(
            trials=(("small_sphere", 1), ("large_sphere", 1), ("box", 2)),
            n_babble=6,
            demo_frames=6,
            babble_frames=6,
        )
        return cls(**(design | changes))

    def __post_init__(self):
        # (SettingError: the command line names the settings as its flags)
        if self.reach not in reach.REACHES:
            raise SettingError(
                f"{{0}} must be one of {', '.join(reach.REACHES)}, not {self.reach!r}", "reach"
            )
        lo, hi = reach.ANTICIPATION_RANGE
        if not lo <= self.anticipation <= hi:
            raise SettingError(
                f"{{0}} must be in [{lo:g}, {hi:g}], not {self.anticipation:g}", "anticipation"
            )
        if not 0.0 <= self.preshape_molding <= 1.0:
            raise SettingError(
                f"{{0}} must be in [0, 1], not {self.preshape_molding:g}", "preshape_molding"
            )
        if self.preshape_molding and self.reach != "late-closure":
            raise SettingError("{0} applies to {1} late-closure only", "preshape_molding", "reach")
        if self.frame_format not in FRAME_FORMATS:
            raise SettingError(
                f"{{0}} must be one of {', '.join(FRAME_FORMATS)}, not {self.frame_format!r}",
                "frame_format",
            )
        if self.sensor not in SENSORS:
            raise SettingError(
                f"{{0}} must be one of {', '.join(SENSORS)}, not {self.sensor!r}", "sensor"
            )
        if self.anticipation != 1.0 and self.reach != "human":
            raise SettingError("{0} applies to {1} human only", "anticipation", "reach")


def scene_background(camera, rng):
    """The table and wall behind a scene, their colours drawn from `rng`."""
    table = np.array([128.0, 130.0, 126.0]) * rng.uniform(0.9, 1.1)
    wall = np.array([168.0, 178.0, 196.0]) * rng.uniform(0.9, 1.08)
    return table_background(camera, table, wall)


def _render_sequence(traj, subject, obj, cameras, rng, config):
    """Renders every frame for every eye of `config`'s design -> {eye:
    (images (T,H,W,3) BGR uint8, masks)}."""
    lighting = config.lighting.draw(rng)
    yaw = float(rng.uniform(0.0, 90.0))
    # The scene of each frame, shared by the eyes (it draws nothing at random).
    scenes = world.hand_scenes(traj, subject, obj, yaw)
    out = {}
    for eye, cam in cameras.items():
        bg = scene_background(cam, rng)
        images, labels = render_frames(scenes, cam, bg, lighting, config.object_occludes)
        out[eye] = (record(images, config.noise_sd, rng, config.sensor), labels == HAND)
    return out


@dataclass(frozen=True)
class _Job:
    index: int
    kind: str  # "demo", "babble", "handle"
    trial: str
    object: str
    grasp: str
    subject: int
    viewpoint: str
    azimuth: float
    elevation: float


def _plan(config: SimulationConfig, rng: np.random.Generator) -> list[_Job]:
    jobs = []
    rig = config.rig
    for obj, n in config.trials:
        pi = np.array(world.AFFORDANCES[obj])
        for v, az in enumerate(rig.viewpoints):
            # Grasps allotted to the affordance, with the remainder drawn from it.
            counts = np.floor(pi * n).astype(int)
            extra = rng.choice(len(pi), n - counts.sum(), p=pi, replace=False)
            counts[extra] += 1
            grasps = [g for g, c in zip(world.GRASPS, counts, strict=True) for _ in range(c)]
            for k, g in enumerate(grasps):
                jobs.append(
                    _Job(
                        len(jobs),
                        "demo",
                        f"demo-{obj}-v{v}-t{k:02d}",
                        obj,
                        g,
                        int(rng.integers(config.n_demonstrators)),
                        f"v{v}",
                        az,
                        rig.elevation_of(v),
                    )
                )
    for i in range(config.n_babble):
        handle = i < round(config.babble_with_object * config.n_babble)
        obj = world.OBJECTS[rng.integers(len(world.OBJECTS))] if handle else ""
        grasp = world.GRASPS[rng.integers(2)] if handle else ""
        az = float(rng.uniform(0.0, 360.0))
        el = float(rng.uniform(*rig.babble_elevation))
        jobs.append(
            _Job(
                len(jobs),
                "handle" if handle else "babble",
                f"self-{i:03d}",
                obj,
                grasp,
                -1,
                f"az{int(az):03d}",
                az,
                el,
            )
        )
    return jobs


def _trajectory(job: _Job, rng: np.random.Generator, subjects, config):
    """Job's subject, object and movement, drawn first from its `rng`."""
    subject = subjects[job.subject]
    if job.subject == -1 and config.self_both_grips:
        subject = replace(subject, tuck=job.index % 2 == 0)
    obj = world.OBJECT_SPECS[job.object] if job.object else None
    if job.kind == "babble":
        traj = world.babble_trajectory(subject, rng, config.babble_frames)
    else:
        n = config.demo_frames if job.kind == "demo" else config.babble_frames
        traj = reach.reach_trajectory(
            config.reach, job.grasp, obj, subject, rng, n,
            anticipation=config.anticipation, molding=config.preshape_molding,
        )  # fmt: skip
        if job.kind == "handle":
            # The learner explores: closure and orientation vary beyond a clean grasp.
            explore = rng.normal(0.0, 6.0, traj.angles.shape[1])
            traj = traj._replace(angles=clip_to_range(traj.angles + explore))
    return subject, obj, traj


def recording_design(seed: int, config: SimulationConfig):
    """-> (subjects, jobs, each job's seed): everything but the rendering."""
    root_seq = np.random.SeedSequence(seed)
    plan_seq, subj_seq, job_seq = root_seq.spawn(3)
    plan_rng = np.random.default_rng(plan_seq)
    subj_rngs = [np.random.default_rng(s) for s in subj_seq.spawn(config.n_demonstrators + 1)]
    people = config.people
    subjects = [world.make_subject(r, f"s{i + 1}", people) for i, r in enumerate(subj_rngs[:-1])]
    subjects.append(world.make_subject(subj_rngs[-1], "self", people))
    jobs = _plan(config, plan_rng)
    return subjects, jobs, job_seq.spawn(len(jobs))


def movements(
    seed: int = 0, config: SimulationConfig = SimulationConfig(), kinds=("demo",), objects=None
):
    """The movements a recording of `seed` and `config` holds, without
    rendering it: yields `(kind, grasp, object, subject, trajectory)` for
    each trial of `kinds` ("demo", "handle", "babble") and `objects` (all
    by default), in the recording's order; the same angles its motor files
    hold (to their rounding)."""
    subjects, jobs, seeds = recording_design(seed, config)
    for job, s in zip(jobs, seeds, strict=True):
        if job.kind in kinds and (objects is None or job.object in objects):
            subject, _, traj = _trajectory(job, np.random.default_rng(s), subjects, config)
            yield job.kind, job.grasp, job.object, subject, traj


#: Called with each sequence as it is written: its manifest row, the path
#: its frames were written at, and its frames `(T, H, W, 3)` BGR.
OnSequence = Callable[[dict, Path, np.ndarray], None]


def run_job(job: _Job, seed: np.random.SeedSequence, subjects, config, root: str,
            on_sequence: OnSequence | None = None):  # fmt: skip
    """Renders one job of `recording_design` (a trial's sequences) under `root`."""
    with roomy_heap():  # the renderer's arrays are freed and made again frame after frame
        return _run_job(job, seed, subjects, config, root, on_sequence)


def _run_job(job: _Job, seed: np.random.SeedSequence, subjects, config, root: str,
             on_sequence: OnSequence | None = None):  # fmt: skip
    rng = np.random.default_rng(seed)
    subject, obj, traj = _trajectory(job, rng, subjects, config)
    eyes = config.rig.cameras if job.kind == "demo" else config.rig.cameras[:1]
    rig = world.RigConfig(**{**asdict(config.rig), "cameras": eyes})
    cams = world.rig_cameras(rig, job.azimuth, job.elevation, rng)
    views = _render_sequence(traj, subject, obj, cams, rng, config)

    root_p = Path(root)
    motor_rel = f"motor/{job.trial}.csv"
    _write_motor(root_p / motor_rel, traj.angles, inclination(traj.rotation))
    rows = []
    for eye, (images, masks) in views.items():
        seq = f"{job.trial}-{eye}" if job.kind == "demo" else job.trial
        frames_rel = f"frames/{seq}" + (".avi" if config.frame_format == "video" else "")
        _write_frames(root_p / frames_rel, images)
        if config.write_masks:
            masks_dir = root_p / "truth" / "masks" / seq
            masks_dir.mkdir(parents=True)
            for t, mask in enumerate(masks):
                cv2.imwrite(str(masks_dir / f"{t:03d}.png"), mask.astype(np.uint8) * 255)
        rows.append(
            {
                "sequence": seq,
                "frames": frames_rel,
                "motor": motor_rel,
                "grasp": job.grasp if job.kind in ("demo", "handle") else "",
                "object": job.object,
                "viewpoint": job.viewpoint,
                "camera": eye,
                "subject": subject.name,
                "actor": "other" if job.kind == "demo" else "self",
                "azimuth": f"{job.azimuth:.1f}",
                "elevation": f"{job.elevation:.1f}",
            }
        )
        if on_sequence is not None:
            on_sequence(rows[-1], root_p / frames_rel, images)
    truth = {
        "trial": job.trial,
        "kind": job.kind,
        "grasp": job.grasp,
        "object": job.object,
        "subject": subject.name,
        "tuck": subject.tuck,
        "sequences": [r["sequence"] for r in rows],
    }
    return job.index, rows, truth


def _write_frames(path: Path, images: np.ndarray) -> None:
    """Writes BGR `images` `(T, H, W, 3)` as a lossless `.avi` video at
    `path`, or as `NNN.png` images in the folder `path`."""
    if path.suffix == ".avi":
        path.parent.mkdir(parents=True, exist_ok=True)
        h, w = images.shape[1:3]
        video = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"HFYU"), FRAME_RATE, (w, h))
        if not video.isOpened():
            raise RuntimeError(f"{path}: OpenCV cannot write a HuffYUV video here")
        try:
            for img in np.ascontiguousarray(images):  # (a copy only if not already)
                video.write(img)
        finally:
            video.release()
        return
    path.mkdir(parents=True)
    for t, img in enumerate(images):
        cv2.imwrite(str(path / f"{t:03d}.png"), img)


def _write_motor(path: Path, angles: np.ndarray, incline: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(("time",) + GLOVE_CHANNELS + INCLINATION_CHANNELS)
        for t, row in enumerate(np.concatenate([angles, incline], axis=1)):
            w.writerow([f"{t / FRAME_RATE:.4f}"] + [f"{x:.3f}" for x in row])


def _progress(done: int, total: int, label: str) -> None:
    if sys.stderr.isatty() or done == total or done % max(total // 10, 1) == 0:
        end = "\n" if done == total else ("\r" if sys.stderr.isatty() else "\n")
        print(f"{label}: {done}/{total} trials", end=end, file=sys.stderr, flush=True)


def _render(jobs, seeds, subjects, config, root: Path, workers: int, progress: bool,
            on_sequence: OnSequence | None = None) -> list:  # fmt: skip
    """Renders `jobs` into `root` with `workers` processes -> their
    `(index, rows, truth)`, in the order of `jobs`; `on_sequence` (in this
    process: one worker only) sees each sequence as it is written."""
    args = [(j, s, subjects, config, str(root)) for j, s in zip(jobs, seeds, strict=True)]
    if workers == 1:
        done, pool = map(lambda a: run_job(*a, on_sequence=on_sequence), args), None
    elif on_sequence is not None:
        raise ValueError("on_sequence runs in this process: it needs workers=1")
    else:
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        done = (f.result() for f in [pool.submit(run_job, *a) for a in args])
    results = []
    try:
        for k, result in enumerate(done):
            results.append(result)
            if progress:
                _progress(k + 1, len(jobs), "simulate")
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return results


def _finish(root: Path, seed: int, config: SimulationConfig, subjects, results: list) -> None:
    """The manifest and the truth of a recording whose trials `results`
    (`(index, rows, truth)`, any order) are rendered in `root`."""
    results = sorted(results, key=lambda r: r[0])
    _write_manifest(root / "manifest.csv", [row for _, rows, _ in results for row in rows])
    _write_truth(root / "truth" / "truth.json", seed, config, subjects, [t for *_, t in results])


def simulate(
    out: str | os.PathLike,
    seed: int = 0,
    config: SimulationConfig = SimulationConfig(),
    workers: int | None = None,
    force: bool = False,
    progress: bool = True,
) -> Path:
    """Simulates a recording into the folder `out` (written atomically).

    **Arguments:**

    - `out`: folder to create; refused if it exists, unless `force`.
    - `seed`: the only source of randomness.
    - `config`: the design.
    - `workers`: processes (default: one per core, fewer for a design of
      fewer than `JOBS_PER_PROCESS` trials a core); results do not depend on it.

    **Returns:** the path of the recording.
    """
    out = Path(out)
    if out.exists() and not force:  # refuse before any work
        raise FileExistsError(f"{out}: already exists (pass force=True to replace it)")
    subjects, jobs, seeds = recording_design(seed, config)
    # By default a process per core, but none for a small design: starting
    # one (spawn, imports) costs more than a hundred trials do.
    workers = workers or min(cores(), max(1, len(jobs) // JOBS_PER_PROCESS))
    with atomic.directory(out, force=force) as tmp:
        results = _render(jobs, seeds, subjects, config, tmp, workers, progress)
        _finish(tmp, seed, config, subjects, results)
    return out


def simulate_part(
    out: str | os.PathLike,
    seed: int,
    config: SimulationConfig,
    part: int,
    parts: int,
    on_sequence: OnSequence | None = None,
) -> list:
    """Renders the trials `part`, `part + parts`, ... of the recording of
    `seed` and `config` into the folder `out` (replaced, atomically), in
    this process -> their `(index, rows, truth)`, for `assemble`.
    `on_sequence` sees each sequence's frames as they are written (into a
    temporary folder that becomes `out`: the files are moved, not changed).

    Every trial draws from its own child of the seed's stream, so the
    recording `assemble` makes of the parts is byte-identical to
    `simulate`'s, however many parts it is split into."""
    if not 0 <= part < parts:
        raise ValueError(f"part must be in [0, {parts}), not {part}")
    subjects, jobs, seeds = recording_design(seed, config)
    mine = list(range(part, len(jobs), parts))
    with atomic.directory(out, force=True) as tmp:
        results = _render([jobs[i] for i in mine], [seeds[i] for i in mine], subjects, config,
                          tmp, workers=1, progress=False, on_sequence=on_sequence)  # fmt: skip
    return results


def assemble(
    out: str | os.PathLike,
    seed: int,
    config: SimulationConfig,
    parts: list[tuple[str | os.PathLike, list]],
    force: bool = False,
) -> Path:
    """The recording of `seed` and `config` at `out` (written atomically)
    from its parts, each `(folder, results)` of `simulate_part`, which
    must hold every trial once; the parts' folders are moved into it."""
    out = Path(out)
    subjects, jobs, _ = recording_design(seed, config)
    results = [r for _, rs in parts for r in rs]
    counts = Counter(r[0] for r in results)
    missing = [i for i in range(len(jobs)) if i not in counts]
    repeated = sorted(i for i, c in counts.items() if c > 1)
    if missing or repeated:
        said = [f"{w} {_spans(i)}" for w, i in (("missing", missing), ("repeated", repeated)) if i]
        raise ValueError(f"{out}: the parts must hold each of the recording's {len(jobs)} "
                         f"trials once; {'; '.join(said)}")  # fmt: skip
    with atomic.directory(out, force=force) as tmp:
        for folder, _ in parts:
            _merge(Path(folder), tmp)
        _finish(tmp, seed, config, subjects, results)
    for folder, _ in parts:
        shutil.rmtree(folder, ignore_errors=True)
    return out


def _merge(src: Path, dst: Path) -> None:
    """Moves the tree `src` into `dst`, folder by folder (renames, no copies)."""
    for item in src.iterdir():
        target = dst / item.name
        if item.is_dir() and target.exists():
            _merge(item, target)
        else:
            item.rename(target)


def _spans(indices: list[int]) -> str:
    """Sorted distinct `[0, 1, 2, 5]` -> "0-2, 5"."""
    out, i = [], 0
    while i < len(indices):
        j = i
        while j + 1 < len(indices) and indices[j + 1] == indices[j] + 1:
            j += 1
        out.append(str(indices[i]) if i == j else f"{indices[i]}-{indices[j]}")
        i = j + 1
    return ", ".join(out)


def _write_manifest(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=MANIFEST_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def _write_truth(path: Path, seed, config, subjects, trials) -> None:
    truth = {
        "seed": seed,
        "simulator": SIMULATOR_VERSION,
        "grasps": list(world.GRASPS),
        "objects": list(world.OBJECTS),
        "affordances": {o: list(p) for o, p in world.AFFORDANCES.items()},
        "viewpoints": {f"v{i}": az for i, az in enumerate(config.rig.viewpoints)},
        "config": json.loads(json.dumps(asdict(config))),
        "subjects": {
            s.name: {
                "scale": s.shape.scale,
                "finger_scale": s.shape.finger_scale,
                "skin_rgb": list(s.skin_rgb),
                "tuck": s.tuck,
                "noise_deg": s.noise_deg,
                "side_deg": s.side_deg,
            }
            for s in subjects
        },
        "trials": trials,
        "masks": "truth/masks/<sequence>/<frame>.png (255 = hand visible)",
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(truth, indent=1, sort_keys=True) + "\n")
