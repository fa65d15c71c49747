"""The units of work of a sweep, as `reports.sweep.engine` runs them: plain
top-level functions of primitives and frozen dataclasses, which pickle.

Each task writes what it makes atomically, under its content key, and
returns a small summary:

- `recording_tasks`: one seed's recording, `OUT/recordings/seed<S>/`, as
  `RECORDING_PARTS` tasks of its trials (`simulate_part_task`, each in
  `OUT/recordings/.seed<S>.part<K>of<N>/`) and one that assembles them
  (`assemble_task`), so that the cluster's workers render one recording
  together; it is the same bytes however it is split (`data.simulate`).
  Told what the sweep's fits will read (`experiments.FramesRead`), the
  parts also keep those sequences' raw features in `OUT/features/`,
  computed of the frames they rendered, so that no fit decodes them.
  Its key is its design (the simulation's settings, the simulator's
  version, the seed), kept in the recording's `truth/truth.json`.
- `experiment_task`: one (seed, experiment) fit, scored,
  `OUT/runs/seed<S>/<E>.json` and its `.npz` of log scores and predictive
  draws, both holding the key; the `.npz` is written first, so that the
  JSON marks a finished task. The raw features of the frames it reads are
  kept in `OUT/features/`, so that the tasks of one recording decode and
  segment its frames once between them. Its key (`experiment_key`): the experiment,
  its fit's settings, the recording's design, the object, the seed, the
  result's version (`RESULT_VERSION`) and the versions of this package and
  of the libraries that compute it.
- `affordance_task`: the first seed's affordance study,
  `OUT/runs/seed<S>/affordance.json`, keyed alike.

The keys are computed once, by the process that plans the sweep, and
handed to the tasks. A result whose stored key is not the key of the task
asked for (or that cannot be read) is stale, and the task runs again.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from mirror_neurons.data.recording import Recording, join_recordings, load_recording
from mirror_neurons.data.simulate import (
    SIMULATOR_VERSION,
    SimulationConfig,
    assemble,
    simulate_part,
)
from mirror_neurons.data.support import atomic
from mirror_neurons.data.support.kept import keep
from mirror_neurons.inference.dataset import keep_raw_features_of, keeping_raw_features
from mirror_neurons.reports.studies.experiments import (
    AFFORDANCE_VERSION,
    Experiment,
    FramesRead,
    ReproduceConfig,
    affordance_study,
    experiment_config,
    fingerprint,
    run_experiment,
    study_config,
)
from mirror_neurons.reports.sweep.engine import Ref, Task
from mirror_neurons.reports.sweep.layout import OutLayout

#: The version of what an experiment's result holds and how it is computed
#: (the splits, the scores, the checks): raise it when they change, so that
#: results kept from before are made again.
RESULT_VERSION = 3  # 2: the plain rule beside each decision; 3: its classes from own grasps


def versions() -> dict[str, str]:
    """This package's version and those of the libraries a result depends on."""
    out = {}
    for name in ("mirror-neurons", "jax", "jaxlib", "numpyro", "numpy", "opencv-python-headless"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:  # run from a source tree that is not installed
            out[name] = "unknown"
    return out


def _read_json(path: Path) -> dict | None:
    """The JSON object at `path`, or None if it is missing or unreadable."""
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


# ------------------------------------------------------------- recordings


def recording_state(out: str | Path, seed: int, simulation: SimulationConfig) -> str:
    """State of seed's recording in OUT: "ready" (kept, of this design),
    "other" (kept, of another design) or "missing"."""
    path = OutLayout(out).recording(seed)
    made = _read_json(path / "truth" / "truth.json")
    if not (path / "manifest.csv").exists() or made is None:
        return "missing"
    wanted = json.loads(json.dumps(asdict(simulation)))
    same = made.get("simulator") == SIMULATOR_VERSION and made.get("config") == wanted
    return "ready" if same and made.get("seed") == seed else "other"


#: Tasks a sweep simulates a recording in (`recording_tasks`).
RECORDING_PARTS = 4


def simulate_part_task(out: str, seed: int, simulation: SimulationConfig, part: int,
                       parts: int, frames: FramesRead | None = None) -> list:  # fmt: skip
    """Part `part` of `parts` of seed's recording, rendered in this process
    -> its trials' rows, for `assemble_task`; nothing once the recording is
    made (a cluster runs a task again when the worker that held its result
    is lost). The raw features of the sequences `frames` says are read are
    kept in `OUT/features/` under the paths the assembled recording will
    hold them at."""
    if recording_state(out, seed, simulation) == "ready":
        return []
    layout = OutLayout(out)
    recording = layout.recording(seed)

    def keep_features(row: dict, written: Path, images: np.ndarray) -> None:
        if frames.reads(row):
            for reader in frames.readers:
                keep_raw_features_of(layout.features, recording / row["frames"], written, images,
                                     reader)  # fmt: skip

    on_sequence = keep_features if frames is not None and frames.readers else None
    return simulate_part(layout.part(seed, part, parts), seed, simulation, part, parts,
                         on_sequence)  # fmt: skip


def assemble_task(out: str, seed: int, simulation: SimulationConfig, *parts: list) -> str:
    """Seed's recording in OUT from its parts (`simulate_part_task`'s
    results, in order) -> its path; the recording as it is once made."""
    path = OutLayout(out).recording(seed)
    if recording_state(out, seed, simulation) == "ready":
        return str(path)
    made = [(OutLayout(out).part(seed, k, len(parts)), rows) for k, rows in enumerate(parts)]
    assemble(path, seed, simulation, made, force=path.exists())
    return str(path)


def recording_tasks(out: str | Path, seed: int, simulation: SimulationConfig, name: str,
                    priority: int = 0, cost: float = 1.0,
                    frames: FramesRead | None = None) -> tuple[list[Task], Ref]:  # fmt: skip
    """The tasks that simulate seed's recording in OUT, named after `name`
    (`RECORDING_PARTS` parts, then their assembly), and the reference to
    its path for the tasks that read it; `cost` is the whole recording's;
    `frames`: what the tasks that read it will read (`simulate_part_task`)."""
    n = RECORDING_PARTS
    parts = [
        Task(
            f"{name} recording part {k + 1}/{n}",
            simulate_part_task,
            (str(out), seed, simulation, k, n, frames),
            priority,
            cost / n,
        )  # fmt: skip
        for k in range(n)
    ]
    refs = tuple(Ref(t.key) for t in parts)
    whole = Task(f"{name} recording", assemble_task, (str(out), seed, simulation, *refs),
                 priority, 0.0)  # fmt: skip
    return [*parts, whole], Ref(whole.key)


def open_recording(recording: str | tuple[str, ...]) -> Recording:
    """The recording a task reads: one folder, or several read as one
    (`data.recording.join_recordings`: a learner's and its test recording)."""
    paths = (recording,) if isinstance(recording, str) else tuple(recording)
    return join_recordings([load_recording(p, check_frames=False) for p in paths])


def recording_id(paths: tuple[str, ...]) -> str:
    """What a result made on recordings the sweep did not simulate depends
    on: each one's manifest and motor files, by content (so a recording
    edited in place is read again)."""
    digest = hashlib.sha256()
    for p in paths:
        rec = load_recording(p, check_frames=False)
        digest.update((Path(p) / "manifest.csv").read_bytes())
        for s in rec.sequences:
            if s.motor is not None:
                digest.update(s.motor.read_bytes())
    return digest.hexdigest()[:16]


# ------------------------------------------------------------ experiments


def experiment_key(
    exp: Experiment, config: ReproduceConfig, seed: int, recorded: str | None = None
) -> str:
    """`exp`'s result key for `seed`: on the run's simulated recording, or
    on recordings given as they are (`recorded`, their `recording_id`)."""
    made = (config.simulation, SIMULATOR_VERSION) if recorded is None else ("recorded", recorded)
    return fingerprint(
        exp, experiment_config(exp, config), *made, config.object, seed, RESULT_VERSION, versions()
    )


def kept_result(path: Path, key: str, with_draws: bool = False) -> dict | None:
    """The result kept at `path`, if it was made under `key` (and, `with_draws`,
    its `.npz` too: a run killed between the two files leaves another
    run's `.npz` beside this JSON)."""
    result = _read_json(path)
    if result is None or result.get("fingerprint") != key:
        return None
    if with_draws:
        try:
            with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
                if str(z["fingerprint"]) != key:
                    return None
        except (OSError, ValueError, KeyError):
            return None
    return result


def read_result(path: Path, key: str, with_draws: bool) -> dict:
    """A result the sweep made, checked against its key: a task of another
    run (one cancelled but still running on an external cluster, say) may
    have written over it."""
    result = kept_result(path, key, with_draws)
    if result is None:
        raise RuntimeError(f"{path}: not the result of this run (its key differs); run again")
    return result


def experiment_task(
    out: str,
    recording: str | tuple[str, ...],
    exp: Experiment,
    config: ReproduceConfig,
    seed: int,
    key: str,
) -> dict:
    """Fits and scores `exp` for `seed` on the recording at `recording`,
    (or the recordings read as one, `open_recording`) and
    writes its result under `key` (`experiment_key`) -> the few numbers
    the log shows."""
    with keeping_raw_features(OutLayout(out).features):
        res, log_score, ppc = run_experiment(open_recording(recording), exp, config, seed)
    res["fingerprint"] = key
    path = OutLayout(out).run(seed, exp.name)
    sequences = np.array([r["sequence"] for r in res["test_sequences"]])
    keep(path.with_suffix(".npz"), log_score=log_score, sequences=sequences,
         fingerprint=np.array(key), **ppc)  # fmt: skip
    atomic.write_text(path, json.dumps(res, indent=1, sort_keys=True) + "\n")
    return {k: res[k] for k in ("train_accuracy", "test_accuracy", "seconds")}


# -------------------------------------------------------------- affordance


def affordance_key(config: ReproduceConfig, seed: int) -> str:
    return fingerprint(
        "affordance",
        AFFORDANCE_VERSION,
        study_config(config),
        config.simulation,
        SIMULATOR_VERSION,
        seed,
        versions(),
    )


def affordance_task(out: str, recording: str, config: ReproduceConfig, seed: int, key: str) -> dict:
    """The affordance study (`experiments.affordance_study`) on seed's
    recording, written under `key` -> its accuracy with and without the prior."""
    with keeping_raw_features(OutLayout(out).features):
        res = affordance_study(load_recording(recording, check_frames=False), config, seed)
    res["fingerprint"] = key
    atomic.write_text(
        OutLayout(out).run(seed, "affordance"), json.dumps(res, indent=1, sort_keys=True) + "\n"
    )
    return {
        "with_prior": res["with_prior"]["accuracy"],
        "flat_prior": res["flat_prior"]["accuracy"],
    }
