"""`mirror bench --sweep`: `mirror reproduce` from nothing in this process
against the embedded Dask cluster of one worker per core, read against
the machine's measured parallel capacity."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from mirror_neurons.data.simulate import SimulationConfig
from mirror_neurons.reports.bench.timing import cpu_seconds
from mirror_neurons.reports.studies.experiments import ReproduceConfig
from mirror_neurons.reports.studies.reproduce import reproduce
from mirror_neurons.reports.sweep.engine import Compiled, EngineSettings

#: The probe of `machine_capacity`: the first trials of seed 0's default
#: design, simulated (kinematics, rendering, noise, PNG files), the
#: largest kind of work in a sweep. 48 trials take about 7 s on a core;
#: rounds of 24 (about 3 s) gave 1.55x and 1.65x, rounds of 48 1.93x and
#: 1.89x (20 December 2026, idle 2-core AMD EPYC), so a round is long and
#: the capacity is the median of several.
PROBE_TRIALS = 48


PROBE_ROUNDS = 3
#: The most programs a reproduce from nothing should compile: a handful per
#: experiment's configuration, shared by every seed.
GOAL_PROGRAMS = 60


def probe(core: int | None, trials: int) -> float:
    """Simulates the first `trials` trials of seed 0's default design into
    a temporary folder, on `core` alone if given -> its wall seconds."""
    from mirror_neurons.data import simulate as sim

    if core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, [core])
    config = SimulationConfig(write_masks=False)
    subjects, jobs, seeds = sim.recording_design(0, config)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        for job, seed in list(zip(jobs, seeds, strict=True))[:trials]:
            sim.run_job(job, seed, subjects, config, tmp)
        return time.perf_counter() - t0


def capacity(alone: float, side_by_side: list[float]) -> float:
    """How many times one copy's work `len(side_by_side)` copies run side
    by side do in the time of the slowest (`alone`: one copy's seconds)."""
    return len(side_by_side) * alone / max(side_by_side)


def median_round(rounds: list[dict]) -> dict:
    """The round of median `capacity` (the lower middle of an even count)."""
    return sorted(rounds, key=lambda r: r["capacity"])[(len(rounds) - 1) // 2]


def machine_capacity(n: int, trials: int = PROBE_TRIALS, rounds: int = PROBE_ROUNDS) -> dict:
    """The parallel capacity of this machine's `n` cores, measured: one
    copy of a probe (`probe`) alone on a core, then `n` copies side by
    side, one per core, each in its own spawned process; `rounds` times,
    and the round of median capacity is the answer (every round is kept in
    `rounds`). A schedule of independent tasks on these cores cannot beat
    the alone copy by more than `capacity`: the ceiling of any speedup on
    them, whatever the engine (n when the cores share nothing)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    cores_ = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pick = [cores_[k % len(cores_)] for k in range(n)] if cores_ else [None] * n
    done = []
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(probe, pick, [1] * n))  # imports and first calls, untimed
        for _ in range(rounds):
            alone = pool.submit(probe, pick[0], trials).result()
            together = list(pool.map(probe, pick, [trials] * n))
            done.append({"alone_seconds": alone, "side_by_side_seconds": together,
                         "capacity": capacity(alone, together)})  # fmt: skip
    return {"cores": n, "trials": trials, **median_round(done), "rounds": done}


def _account(workers: int, wall: float, cpu: float, sweep: dict) -> dict:
    """One run of `bench_sweep`: its times, and what its sweep.json says it compiled."""
    c = Compiled(**sweep["compiled"])
    compiling = c.compile_seconds + c.read_seconds + c.trace_seconds
    return {
        "workers": workers,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "cores_busy": cpu / wall,
        "task_seconds": sweep["task_seconds"],
        "seconds_by_kind": sweep["seconds_by_kind"],
        "tasks": sweep["tasks_run"],
        "compiled": sweep["compiled"],
        "compile_share": compiling / sweep["task_seconds"],
        # Without the persistent cache every read would have been a compile.
        "without_cache": {
            "programs": c.programs + c.cache_hits,
            "compile_seconds": c.compile_seconds + c.read_seconds + c.saved_seconds,
        },
    }


def bench_sweep(
    config: ReproduceConfig, workers: int, unpinned: bool = False, warm: bool = False
) -> tuple[dict, list[str]]:
    """`mirror reproduce` from nothing (an empty output folder and an empty
    compilation cache each time) in this process, then on the embedded
    cluster of `workers` worker processes: wall times, the speedup, and the
    share of the tasks' time spent compiling (XLA's compiles and cache
    reads, and tracing and lowering). The in-process run goes first, while
    this process has compiled nothing (its cache is chosen at its first
    compile). With `unpinned`, a third run on the cluster with its workers
    not pinned to their cores, each XLA then sizing its threads to all.
    With `warm`, a last run on the cluster into a new output folder with
    the compilation cache the cluster's first run left: a user's second
    reproduce.

    Each run's CPU seconds say how many cores it kept busy, and so what
    the cluster can gain at most: its own CPU work spread over `workers`
    cores without a gap takes no less than work / workers seconds, which
    bounds the speedup over the in-process run (`ceiling`). First, what
    the machine's cores do side by side (`machine_capacity`)."""
    machine = machine_capacity(workers)
    runs: dict = {}
    cluster = f"{workers} workers"
    cases = [("in-process", 0, True), (cluster, workers, True)]
    cases += [(f"{workers} workers, not pinned", workers, False)] if unpinned else []
    cases += [(f"{workers} workers, warm cache", workers, True)] if warm else []
    caches: dict[str, Path] = {}
    folders: list[Path] = []
    try:
        for name, n, pin in cases:
            tmp = Path(tempfile.mkdtemp(prefix="mirror-bench-sweep-"))
            folders.append(tmp)
            caches[name] = caches[cluster] if name.endswith("warm cache") else tmp / "jax-cache"
            settings = EngineSettings(workers=n, cache=str(caches[name]), pin=pin)
            t0, cpu0 = time.perf_counter(), cpu_seconds()
            try:
                reproduce(tmp / "out", config, settings)
                wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
                sweep = json.loads((tmp / "out" / "sweep.json").read_text())
            finally:
                shutil.rmtree(tmp / "out", ignore_errors=True)
            runs[name] = _account(n, wall, cpu, sweep)
    finally:
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)
    here, there = runs["in-process"], runs[cluster]
    speedup = here["wall_seconds"] / there["wall_seconds"]
    ceiling = here["wall_seconds"] / (there["cpu_seconds"] / workers)
    result = {
        "sweep": {
            "seeds": len(config.seeds),
            "runs": runs,
            "speedup": speedup,
            "ceiling": ceiling,
            "machine": machine,
            "goal_speedup": 1.6,
            "goal_seconds": 360.0,
            "goal_programs": GOAL_PROGRAMS,
        }
    }
    lines = [f"reproduce from nothing ({len(config.seeds)} seeds, {here['tasks']} tasks):"]
    for name, r in runs.items():
        c, before = r["compiled"], r["without_cache"]
        lines.append(
            f"  {name:<11} {r['wall_seconds']:7.0f} s ({r['task_seconds']:.0f} s in tasks); "
            f"compiled {c['programs']} programs (goal <= {GOAL_PROGRAMS}) in "
            f"{c['compile_seconds']:.0f} s, read {c['cache_hits']} from the cache in "
            f"{c['read_seconds']:.1f} s ({before['programs']} compiles, "
            f"{before['compile_seconds']:.0f} s, without it); compiling is "
            f"{100 * r['compile_share']:.0f} % of the tasks' time; {r['cpu_seconds']:.0f} CPU "
            f"seconds, {r['cores_busy']:.2f} cores busy"
        )
    lines.append(
        f"  speedup {speedup:.2f}x (goal >= 1.6x); {there['wall_seconds'] / 60:.1f} min on "
        f"{workers} workers (goal <= 6 min)"
    )
    kinds = ", ".join(f"{k} {v:.0f} s" for k, v in there["seconds_by_kind"].items())
    lines.append(f"  the {workers} workers' task seconds by kind: {kinds}")
    lines.append(
        f"  at most {ceiling:.2f}x: the cluster's {there['cpu_seconds']:.0f} CPU seconds take "
        f">= {there['cpu_seconds'] / workers:.0f} s on {workers} cores"
    )
    each = ", ".join(f"{r['capacity']:.2f}x" for r in machine["rounds"])
    lines.append(
        f"  this machine: {workers} copies of a simulation side by side do "
        f"{machine['capacity']:.2f}x the work of one alone ({machine['alone_seconds']:.1f} s "
        f"alone, {max(machine['side_by_side_seconds']):.1f} s side by side; the median of "
        f"{len(machine['rounds'])} rounds: {each})"
    )
    return result, lines
