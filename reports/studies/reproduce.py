"""`mirror reproduce`: the study's experiments (`reports.studies.experiments`) for
every seed, as a sweep of tasks (`reports.sweep.tasks`) on Dask
(`reports.sweep.engine`), then the report.

The sweep is planned from what OUT already holds: a task whose result is
kept under its key is not run again, so an interrupted run (Ctrl-C, a lost
worker or cluster) picks up where it stopped. The results are read back
from disk in the order of seeds and experiments, so `results.json` does
not depend on where, or in which order, the tasks ran. What the sweep
cost (tasks run and kept, wall time, compiles, when each task ran and how
busy the workers were) goes to `OUT/sweep.json`,
apart from the results.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import replace
from pathlib import Path

from mirror_neurons.data.support import atomic
from mirror_neurons.data.support.console import log
from mirror_neurons.reports.render.report import write_report
from mirror_neurons.reports.studies.checks import compare_models
from mirror_neurons.reports.studies.experiments import (
    ALL_EXPERIMENTS,
    Experiment,
    ReproduceConfig,
    frames_read,
    table2_summary,
)
from mirror_neurons.reports.sweep.engine import Compiled, Engine, EngineSettings, Ran, Ref, Task
from mirror_neurons.reports.sweep.layout import OutLayout
from mirror_neurons.reports.sweep.tasks import (
    affordance_key,
    affordance_task,
    experiment_key,
    experiment_task,
    kept_result,
    read_result,
    recording_id,
    recording_state,
    recording_tasks,
)

#: Each kind of task's expected share of a sweep's work, for the progress
#: bar: the task-seconds of one default reproduce on 2 cores, per task.
COST = {"recording": 135.0, "affordance": 100.0, "IV+": 90.0, "IV": 60.0}
#: An experiment not in COST (Exp I-III, appearance only).
COST_OTHER = 8.0


def _log(msg: str) -> None:
    log(f"reproduce: {msg}")


def plan(
    out: Path,
    config: ReproduceConfig,
    experiments=ALL_EXPERIMENTS,
    affordance: bool = True,
    label: str = "",
    say=_log,
    recorded: dict[int, tuple[str, ...]] | None = None,
) -> list[Task]:
    """The tasks whose results OUT does not hold (each kept one logged):
    per seed its recording, `experiments` and (the first seed's, if
    `affordance`) the affordance study; `label` goes before every task's
    key (a sweep of several such plans keeps them apart); `say` logs (by
    default as `mirror reproduce`). `recorded` gives each seed recordings
    to read as they are (`tasks.open_recording`) in place of simulating."""
    if recorded and affordance:
        raise ValueError(
            "the affordance study reads the simulator's truth: not on recordings given"
        )
    tasks: list[Task] = []
    for i, seed in enumerate(config.seeds):
        # Seed by seed: the first seed's recording, then its experiments,
        # come before the next seed's, so that results arrive early.
        priority = -i
        todo: list[Task] = []
        given = recorded[seed] if recorded else None
        recording: str | tuple[str, ...] | Ref = given or str(OutLayout(out).recording(seed))
        made = recording_id(given) if given else None
        name = f"{label}seed {seed}"
        run: list[Experiment] = []  # the experiments to run on this seed's recording
        for exp in experiments:
            path, key = OutLayout(out).run(seed, exp.name), experiment_key(exp, config, seed, made)
            if kept_result(path, key, with_draws=True) is not None:
                say(f"{name} experiment {exp.name}: done before, kept")
                continue
            if path.exists():
                say(f"{name} experiment {exp.name}: kept result is stale "
                     "(another configuration); running it again")  # fmt: skip
            args = (str(out), recording, exp, config, seed, key)
            todo.append(Task(f"{name} experiment {exp.name}", experiment_task, args, priority,
                             COST.get(exp.name, COST_OTHER)))  # fmt: skip
            run.append(exp)
        key = affordance_key(config, seed)
        with_affordance = (
            affordance
            and i == 0
            and kept_result(OutLayout(out).run(seed, "affordance"), key) is None
        )
        if with_affordance:
            args = (str(out), recording, config, seed, key)
            todo.append(Task(f"{name} affordance", affordance_task, args, priority,
                             COST["affordance"]))  # fmt: skip
        if (
            given is None
            and todo
            and (state := recording_state(out, seed, config.simulation)) != "ready"
        ):
            say(f"{name}: " + (
                "the kept recording has another design; simulating it again"
                if state == "other" else "simulating the recording"
            ))  # fmt: skip
            sims, ref = recording_tasks(out, seed, config.simulation, name, priority,
                                        COST["recording"],
                                        frames_read(run, config, with_affordance))  # fmt: skip
            todo = sims + [replace(t, args=(t.args[0], ref, *t.args[2:])) for t in todo]
        tasks += todo
    return tasks


def _describe(task: Task, ran: Ran) -> str:
    r, c = ran.result, ran.compiled
    cost = f"{ran.seconds:.0f} s, {c.programs} programs compiled in {c.compile_seconds:.0f} s"
    if task.fn is experiment_task:
        return (
            f"{task.key}: train {r['train_accuracy']:.3f}, test {r['test_accuracy']:.3f} ({cost})"
        )
    if task.fn is affordance_task:
        return (f"{task.key.split(' affordance')[0]}: the affordance prior on all objects, "
                f"{r['with_prior']:.3f} ({r['flat_prior']:.3f} flat) ({cost})")  # fmt: skip
    return f"{task.key}: simulated ({cost})"


def seconds_by_kind(seconds: dict[str, float]) -> dict[str, float]:
    """Tasks' seconds summed by kind, the part of a key after its seed
    ("recording", "experiment IV+", "affordance"), largest first."""
    kinds: dict[str, float] = {}
    for key, s in seconds.items():
        kind = re.sub(r" part \d+/\d+$", "", re.sub(r"^.*?seed \d+ ", "", key))
        kinds[kind] = kinds.get(kind, 0.0) + s
    return dict(sorted(kinds.items(), key=lambda kv: -kv[1]))


def timeline(ran: dict, began: float) -> list[dict]:
    """Each task's start and end, seconds after `began` (`time.time()`), and
    the process that ran it, in the order they started."""
    rows = [
        {"task": key, "start": round(r.started - began, 2),
         "end": round(r.started - began + r.seconds, 2), "pid": r.pid}
        for key, r in ran.items()
    ]  # fmt: skip
    return sorted(rows, key=lambda row: (row["start"], row["task"]))


def run_sweep(out: Path, config: ReproduceConfig, engine: Engine, tasks=None) -> dict:
    """Runs `tasks` (by default the tasks OUT lacks, `plan`) on `engine` ->
    what it cost (sweep.json)."""
    tasks = plan(out, config) if tasks is None else tasks
    t0, began = time.perf_counter(), time.time()
    ran = engine.run(tasks, _describe)
    wall = time.perf_counter() - t0
    compiled = sum((r.compiled for r in ran.values()), Compiled())
    task_seconds = sum(r.seconds for r in ran.values())
    cost = {
        "mode": engine.settings.mode,
        "workers": engine.workers,
        "tasks_run": len(ran),
        "tasks_run_by_key": sorted(ran),
        "wall_seconds": wall,
        "task_seconds": task_seconds,
        # The share of the workers' time (of this process's, without workers) spent in tasks.
        "busy": task_seconds / (max(engine.workers, 1) * wall) if ran else 0.0,
        "seconds_by_kind": seconds_by_kind({k: r.seconds for k, r in ran.items()}),
        "processes": len({r.pid for r in ran.values()}),
        "compiled": compiled._asdict(),
        "timeline": timeline(ran, began),
    }
    if ran:
        where = f"{cost['workers']} worker(s)" if cost["workers"] else "this process"
        _log(f"{len(ran)} tasks in {cost['wall_seconds']:.0f} s on {where}, busy "
             f"{cost['busy']:.0%} of the time; XLA compiled "
             f"{compiled.programs} programs in {compiled.compile_seconds:.0f} s "
             f"({compiled.cache_hits} read from the cache)")  # fmt: skip
    return cost


def reproduce(
    out: str | Path,
    config: ReproduceConfig = ReproduceConfig(),
    engine: EngineSettings = EngineSettings(),
) -> dict:
    """Runs every experiment for every seed (resuming) on the engine
    `engine` describes, then writes the report -> results.json's content.
    An external scheduler that cannot be reached stops it before any work
    (`engine.EngineError`). OUT is made absolute, so that the workers of an
    external cluster (sharing its file system) write where this process
    reads."""
    out = Path(out).resolve()
    with Engine(engine) as running:
        out.mkdir(parents=True, exist_ok=True)
        cost = run_sweep(out, config, running)
    atomic.write_text(OutLayout(out).sweep, json.dumps(cost, indent=1) + "\n")
    results = [
        read_result(OutLayout(out).run(seed, exp.name), experiment_key(exp, config, seed), True)
        for seed in config.seeds
        for exp in ALL_EXPERIMENTS
    ]
    summary = table2_summary(results, config)
    summary["comparison"] = compare_models(out, config.seeds)
    first = config.seeds[0]
    summary["affordance"] = read_result(
        OutLayout(out).run(first, "affordance"), affordance_key(config, first), False
    )
    write_report(out, summary, results)
    return summary
