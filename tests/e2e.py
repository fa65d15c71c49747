"""The slow suite's end-to-end fits, as tasks of the sweep engine
(`reports.sweep.engine`): each fits one configuration (`CONFIGS`) to the default
recording's viewpoint v0 (its demonstrations, and all self-observation)
with one seed, and returns the scores the tests read (`score`).

The bounds of test_end_to_end.py are taken from the spread of these scores
over fit seeds (and, for the presets that pool several SVI starts, over
their starts), measured by

    python tests/e2e.py reports/reference/e2e_spread.json

on the recording of seed 0 of the shipped default world (`WORLDS`);
reports/reference/e2e_spread.json holds the run the tests cite, with the
command, the machine and the versions that made it. The module is
importable by the engine's workers: `tests/` is on the path of the process
that starts them, and so of theirs.

`--world late-closure` measures the reach of simulator versions before 4,
with the sensor of versions before 7 (`normal`), so that its recordings are
version 3's to the byte (reports/reference/late-closure/e2e_spread.json), the
world the learner's repertoire test (`repertoire_task`) was measured in.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from dataclasses import replace
from importlib import metadata
from pathlib import Path

import jax
import numpy as np

from mirror_neurons.data.features import SegmentationConfig
from mirror_neurons.data.recording import load_recording
from mirror_neurons.data.simulate import SimulationConfig, simulate
from mirror_neurons.inference.evaluate import evaluate
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.presets import configure
from mirror_neurons.reports.sweep.engine import Engine, EngineSettings, Task

NEW = ("v1", "v2", "v3", "v4")
#: The worlds a spread is measured in: the shipped default, and the reach of
#: simulator versions before 4 with their sensor (SimulationConfig overrides).
WORLDS = {"default": {}, "late-closure": {"reach": "late-closure", "sensor": "normal"}}
#: The world test_repertoire's bounds were measured in.
REPERTOIRE_WORLD = WORLDS["late-closure"]

#: The fits: name -> (preset, overrides). The presets, and the levers between
#: the study's motor route and ours (reports/findings.md).
CONFIGS = {
    "visual": ("study-visual", {}),
    "study": ("study", {}),
    "best-pca": ("best-pca", {}),
    "best": ("best", {}),
    # The best preset with others' demonstrations in its likelihoods.
    "best-map": ("best", {"own_grasps": "map"}),
    "descriptors": ("study", {"segmentation": SegmentationConfig(upright=True, descriptors=True)}),
    "inclination": (
        "study",
        {
            "inclination": "on",
            "map_layers": (64, 32),
            "segmentation": SegmentationConfig(descriptors=True),
        },
    ),  # fmt: skip
    "learned": ("study", {"learned_features": True}),
}


def _compact(ev) -> dict:
    keep = ("accuracy", "ece", "log_loss", "n_sequences", "per_object", "per_viewpoint")
    out = {k: ev[k] for k in keep}
    if ev.map_error:
        out["map_error"] = ev.map_error
    return out


def score(fitted, recording) -> dict:
    """What the tests read of one fit: its training viewpoint, the new
    ones (with the fit's evidence weighting and with naive evidence), the
    box alone, and, for a fit of several SVI starts, each start's draws
    alone on the new viewpoints."""
    out = {
        "v0": _compact(evaluate(fitted, recording, viewpoints=("v0",))),
        "v0_box": _compact(evaluate(fitted, recording, viewpoints=("v0",), objects=("box",))),
        "new": _compact(evaluate(fitted, recording, viewpoints=NEW)),
        "new_box": _compact(evaluate(fitted, recording, viewpoints=NEW, objects=("box",))),
        "pi_mean": fitted.diagnostics["pi_mean"],
    }
    if fitted.config.features == "motor":
        out["new_naive"] = _compact(evaluate(fitted, recording, viewpoints=NEW, evidence="naive"))
    starts = next(iter(fitted.draws.values())).shape[0]
    if starts > 1:
        out["starts"] = [
            _compact(
                evaluate(
                    replace(fitted, draws={k: v[i : i + 1] for k, v in fitted.draws.items()}),
                    recording,
                    viewpoints=NEW,
                )
            )  # fmt: skip
            for i in range(starts)
        ]
    return out


def fit_task(recording: str, name: str, seed: int) -> dict:
    """Fits `CONFIGS[name]` on v0 with key `seed` and scores it."""
    preset, overrides = CONFIGS[name]
    rec = load_recording(recording, check_frames=False)
    config = configure(preset, {"viewpoints": ("v0",)} | overrides)
    fitted = fit(rec, config, key=jax.random.PRNGKey(seed), progress=False)
    return score(fitted, rec)


def repertoire_task(folder: str, both: bool) -> dict:
    """test_repertoire's world (seed 1; with `both`, a learner whose own
    precision grips go both ways) and its Exp IV fit on learned features ->
    the experiment's result and the subjects' tucks."""
    from mirror_neurons.reports.studies.experiments import (
        EXPERIMENTS,
        ReproduceConfig,
        run_experiment,
    )

    config = SimulationConfig(write_masks=False, self_both_grips=both, **REPERTOIRE_WORLD)
    rec = simulate(Path(folder) / "rec", seed=1, config=config, progress=False)
    subjects = json.loads((rec / "truth" / "truth.json").read_text())["subjects"]
    exp = replace(EXPERIMENTS[3], overrides=(("learned_features", True),))
    result = run_experiment(load_recording(rec), exp, ReproduceConfig(), 1)[0]
    return {"result": result, "tuck": {name: s["tuck"] for name, s in subjects.items()}}


def run_tasks(tasks: list[Task], workers: int = 2, progress: bool = False) -> dict:
    """`tasks` on an embedded cluster of `workers` -> {key: result}."""
    with Engine(EngineSettings(workers=workers, progress=progress)) as engine:
        return {k: r.result for k, r in engine.run(tasks).items()}


def default_recording(path: Path, world: str = "default") -> Path:
    """The recording of seed 0 of `WORLDS[world]` at `path` (made unless it is there)."""
    if not (path / "manifest.csv").exists():
        config = SimulationConfig(write_masks=False, **WORLDS[world])
        simulate(path, seed=0, config=config, progress=False)
    return path


def run_fits(recording: Path, plan: dict[str, tuple[int, ...]], workers: int = 2,
             progress: bool = False) -> dict[str, list[dict]]:  # fmt: skip
    """Every (configuration, seed) of `plan` on the embedded cluster ->
    {name: [scores by seed]}. The costliest first, so that the cluster's
    workers finish together."""
    cost = {"best": 5, "best-map": 5, "learned": 4, "best-pca": 3}
    order = sorted(((n, s) for n, seeds in plan.items() for s in seeds),
                   key=lambda ns: -cost.get(ns[0], 1))  # fmt: skip
    tasks = [Task(f"{n} seed {s}", fit_task, (str(recording), n, s)) for n, s in order]
    ran = run_tasks(tasks, workers, progress)
    return {n: [ran[f"{n} seed {s}"] for s in seeds] for n, seeds in plan.items()}


def spread(scores: dict[str, list[dict]]) -> dict:
    """Median, minimum and maximum over seeds (and starts) of what the tests bound."""

    def stats(values):
        v = np.asarray(values, float)
        return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()),
                "n": len(v), "values": [round(float(x), 4) for x in v]}  # fmt: skip

    table = {}
    for name, runs in scores.items():
        row = {
            "v0_accuracy": stats([r["v0"]["accuracy"] for r in runs]),
            "new_accuracy": stats([r["new"]["accuracy"] for r in runs]),
            "new_ece": stats([r["new"]["ece"] for r in runs]),
            "new_box_accuracy": stats([r["new_box"]["accuracy"] for r in runs]),
        }
        if "map_error" in runs[0]["new"]:
            row["new_map_rmse_deg"] = stats([r["new"]["map_error"]["rmse_deg"] for r in runs])
        if "new_naive" in runs[0]:
            row["naive_new_ece"] = stats([r["new_naive"]["ece"] for r in runs])
        if "starts" in runs[0]:
            row["start_new_accuracy"] = stats([s["accuracy"] for r in runs for s in r["starts"]])
        table[name] = row
    return table


#: The spread's default plan: configuration -> fit seeds (the pooled presets'
#: four SVI starts each make their seeds' starts twelve).
SPREAD_PLAN = {
    "visual": (0, 1, 2, 3, 4),
    "study": (0, 1, 2, 3, 4),
    "inclination": (0, 1, 2, 3, 4),
    "best-pca": (0, 1, 2),
    "best": (0, 1, 2),
}


def _cpu() -> str:
    """The CPU's model name (Linux), else the platform's word for it."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(argv: list[str], world: str) -> dict:
    """What made a spread: its command, world, machine and versions."""
    packages = ("jax", "jaxlib", "numpyro", "numpy", "opencv-python-headless")
    return {
        "command": " ".join(["python tests/e2e.py", *argv]),
        "world": world,
        "machine": f"{_cpu()}, {len(os.sched_getaffinity(0))} cores",
        "python": platform.python_version(),
        "versions": {p: metadata.version(p) for p in packages},
    }


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="JSON file of the scores and their spread")
    p.add_argument("--seeds", help="fit seeds of every configuration (default: SPREAD_PLAN's)")
    p.add_argument("--configs", default=",".join(SPREAD_PLAN))
    p.add_argument("--world", choices=tuple(WORLDS), default="default")
    p.add_argument("--recording", help="where the recording is kept (default: out/e2e-WORLD)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    names = args.configs.split(",")
    if args.seeds:
        seeds = tuple(int(s) for s in args.seeds.split(","))
        plan = {name: seeds for name in names}
    else:
        plan = {name: SPREAD_PLAN.get(name, (0, 1, 2)) for name in names}
    rec = default_recording(Path(args.recording or f"out/e2e-{args.world}"), args.world)
    scores = run_fits(rec, plan, args.workers, progress=True)
    table = spread(scores)
    result = provenance(argv, args.world) | {
        "seeds": {name: list(s) for name, s in plan.items()},
        "spread": table,
        "scores": scores,
    }
    out = Path(args.out)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    tmp.replace(out)
    print(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    import e2e  # this file by its name, so that the workers import its tasks

    sys.exit(e2e.main())
