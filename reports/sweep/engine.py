# Longer than 400 lines: the engine's settings, its in-process and Dask runs and the compile
# counters they share.
"""Where a sweep's tasks run: on an embedded Dask `LocalCluster` (the
default), on an existing Dask cluster, or in this process.

A sweep is a list of `Task`s: a plain top-level function and its arguments
(primitives and frozen dataclasses of them, which pickle; never jitted
functions or closures), where a `Ref` stands for another task's result.
`Engine.run` runs them and hands each result back as it finishes, with one
progress bar on stderr. What a task makes it writes to disk itself,
atomically, so a sweep that is stopped (Ctrl-C, a lost worker, a lost
cluster) keeps every finished task, and the caller (`reports.studies.reproduce`)
submits only the tasks whose results are missing.

JAX in a worker: the embedded cluster's workers are spawned (JAX must not
be forked), one thread each, and each is pinned to its share of the cores,
because XLA sizes its thread pool from the CPU affinity and not from Dask's
thread count (2 workers on 2 cores otherwise run 2 x 2 XLA threads). Every
task turns on JAX's persistent compilation cache (`EngineSettings.cache`)
before its first compile, so that same-shaped fits, in one run or the next,
compile once; and counts what it compiled (`Compiled`). One program for
every worker needs one string hash seed in all of them: numpyro's ELBO sums
its sites in the order of a set of their names, so the compiled SVI program
(the order of its operations) follows the process's hash seed; the draws,
and so every decision, were measured the same to the bit across processes
(tests/inference/test_determinism.py), the loss's own value not. Dask's
nanny gives every worker the same one (`PYTHONHASHSEED=6640`); a run in
this process has its own, and its SVI programs are then compiled anew by
the next such run.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import dask
import jax
from distributed import Client, LocalCluster, WorkerPlugin, as_completed

from mirror_neurons.data.support.machine import cores, roomy_heap
from mirror_neurons.data.support.validate import SettingError

#: The environment variable that names an existing cluster's scheduler.
SCHEDULER_ENV = "MIRROR_SCHEDULER"

#: Dask's settings for the embedded cluster (its scheduler, nannies and
#: workers; an existing cluster keeps its own). Dask's defaults wake every
#: process many times a second for things a sweep never reads, on the cores
#: the tasks run on. Work stealing stays on: it moves a task the scheduler
#: queued behind a busy worker to an idle one.
EMBEDDED_CLUSTER_CONFIG = {
    # a process per worker, started afresh (no copy of this one's JAX state)
    "distributed.worker.multiprocessing-method": "spawn",
    # no statistical profiler (by default it walks the running task's stack
    # every 10 ms, for a dashboard the embedded cluster does not serve)
    "distributed.worker.profile.enabled": False,
    # each server's check that its event loop is not blocked (default 20 ms)
    "distributed.admin.tick.interval": "1s",
    # the dashboard's CPU, memory and network time series (default 500 ms)
    "distributed.admin.system-monitor.interval": "2s",
    # the workers' memory against `memory_limit` (default 100 ms)
    "distributed.worker.memory.monitor-interval": "500ms",
}


class EngineError(SettingError):
    """The engine cannot run the sweep (an unreachable scheduler, a bad
    setting); the message names the address or the setting, spelled as the
    caller spells it (`SettingError.spelled`)."""


def default_cache() -> Path:
    """JAX's compilation cache for every run of this user:
    `$XDG_CACHE_HOME/mirror-neurons/jax` (`~/.cache/...` by default)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "mirror-neurons" / "jax"


@dataclass(frozen=True)
class EngineSettings:
    """Where and how a sweep runs.

    - `workers`: worker processes of the embedded cluster, one thread each
      (`None`: one per core); `0` runs every task in this process, in order
      (for debugging).
    - `scheduler`: the address (`tcp://HOST:PORT`) of an existing cluster's
      scheduler; `None` reads `$MIRROR_SCHEDULER`, and without it the
      cluster is embedded. The workers of an existing cluster are set up
      where they start (their threads, their environment).
    - `cache`: JAX's persistent compilation cache (`None`: `default_cache()`).
    - `connect_timeout`: seconds to reach the scheduler before giving up.
    - `memory_limit`: per worker of the embedded cluster (Dask's spelling:
      "auto" shares the machine's memory between the workers, or "4GiB").
    - `progress`: the progress bar on stderr.
    - `pin`: each worker of the embedded cluster on its share of the cores
      (`PinCores`); off only to measure what it saves.
    """

    workers: int | None = None
    scheduler: str | None = None
    cache: str | None = None
    connect_timeout: float = 10.0
    memory_limit: str = "auto"
    progress: bool = True
    pin: bool = True

    def __post_init__(self):
        if self.workers is not None and self.workers < 0:
            raise EngineError(
                f"{{0}} must be >= 0 (0: in this process), not {self.workers}", "workers"
            )
        if self.workers is not None and self.scheduler:
            raise EngineError(
                "{0} and {1} exclude each other: a cluster has its own workers",
                "workers",
                "scheduler",
            )
        if self.connect_timeout <= 0:
            raise EngineError(
                f"{{0}} must be > 0 seconds, not {self.connect_timeout}", "connect_timeout"
            )

    @property
    def address(self) -> str | None:
        """The scheduler to use, if any: the setting, else `$MIRROR_SCHEDULER`
        unless a number of workers was asked for."""
        if self.scheduler or self.workers is not None:
            return self.scheduler
        return os.environ.get(SCHEDULER_ENV) or None

    @property
    def mode(self) -> str:
        """ "external", "in-process" or "embedded"."""
        if self.address:
            return "external"
        return "in-process" if self.workers == 0 else "embedded"


@dataclass(frozen=True)
class Ref:
    """An argument of a task: the result of the task named `key`."""

    key: str


@dataclass(frozen=True)
class Task:
    """One unit of work: `fn(*args)`, named `key` (unique in its sweep).

    `priority`: a cluster starts the ready task of the highest first, of
    equal ones the costliest, then the first given. `cost`: its expected
    share of the work, in any unit common to the sweep; the progress bar
    counts it, so that its estimate is of the work that remains, not of the
    tasks."""

    key: str
    fn: Callable[..., Any]
    args: tuple = ()
    priority: int = 0
    cost: float = 1.0


class Compiled(NamedTuple):
    """What a task made XLA compile: programs compiled (not read from the
    persistent cache) and the seconds it took; programs read from the cache,
    the seconds that took and the seconds their compiles had taken; seconds
    spent tracing and lowering."""

    programs: int = 0
    compile_seconds: float = 0.0
    cache_hits: int = 0
    read_seconds: float = 0.0
    saved_seconds: float = 0.0
    trace_seconds: float = 0.0

    def __add__(self, other):  # type: ignore[override]
        return Compiled(*(a + b for a, b in zip(self, other, strict=True)))


class Ran(NamedTuple):
    """A finished task: its result, its wall time, what it compiled, the
    process that ran it, and when it started (`time.time()` of the
    process's machine)."""

    result: Any
    seconds: float
    compiled: Compiled
    pid: int
    started: float


# ---------------------------------------------------------------- in a worker

_counts: dict[str, float] = {}
_BACKEND = "/jax/core/compile/backend_compile_duration"
_TRACE = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
)
_HIT = "/jax/compilation_cache/cache_hits"
_READ = "/jax/compilation_cache/cache_retrieval_time_sec"
_SAVED = "/jax/compilation_cache/compile_time_saved_sec"


def _on_duration(event: str, duration: float, **_) -> None:
    if event == _BACKEND:
        _counts["compiles"] = _counts.get("compiles", 0) + 1
        _counts["backend_seconds"] = _counts.get("backend_seconds", 0.0) + duration
    elif event == _READ:
        _counts["read_seconds"] = _counts.get("read_seconds", 0.0) + duration
    elif event == _SAVED:
        _counts["saved_seconds"] = _counts.get("saved_seconds", 0.0) + duration
    elif event in _TRACE:
        _counts["trace_seconds"] = _counts.get("trace_seconds", 0.0) + duration


def _on_event(event: str, **_) -> None:
    if event == _HIT:
        _counts["hits"] = _counts.get("hits", 0) + 1


def _snapshot() -> Compiled:
    hits, read = int(_counts.get("hits", 0)), _counts.get("read_seconds", 0.0)
    return Compiled(
        int(_counts.get("compiles", 0)) - hits,
        _counts.get("backend_seconds", 0.0) - read,
        hits,
        read,
        _counts.get("saved_seconds", 0.0),
        _counts.get("trace_seconds", 0.0),
    )


_setup = threading.Lock()


def setup_jax(cache: str | None) -> None:
    """In this process, once, before its first compile: JAX's persistent
    compilation cache in `cache` (None: the one `JAX_COMPILATION_CACHE_DIR`
    names, else `default_cache()`), for every program however quick to
    compile, and the listeners that count compiles (per process: tasks
    that run side by side in one process share the counts). JAX reads
    the folder at its first compile: a process that has compiled before
    keeps the cache it had."""
    with _setup:
        if "ready" in _counts:
            return
        if cache is not None or not jax.config.jax_compilation_cache_dir:
            jax.config.update("jax_compilation_cache_dir", str(cache or default_cache()))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        jax.monitoring.register_event_listener(_on_event)
        _counts["ready"] = 1


def call(fn: Callable[..., Any], cache: str | None, *args) -> Ran:
    """Runs one task where it is sent: `fn(*args)`, the results of the
    tasks it depends on (`Ran`) unwrapped first."""
    setup_jax(cache)
    before, started, t0 = _snapshot(), time.time(), time.perf_counter()
    with roomy_heap():  # fits and renderers free and make arrays of megabytes over and over
        result = fn(*(a.result if isinstance(a, Ran) else a for a in args))
    after = _snapshot()
    spent = Compiled(*(b - a for a, b in zip(before, after, strict=True)))
    return Ran(result, time.perf_counter() - t0, spent, os.getpid(), started)


class PinCores(WorkerPlugin):
    """A Dask worker plugin: worker `name` (0, 1, ... in a `LocalCluster`)
    of `n` runs on its share of this process's cores, so that XLA, which
    sizes its thread pool from the affinity, uses that share only."""

    def __init__(self, n: int):
        self.n = n

    def setup(self, worker) -> None:
        if not hasattr(os, "sched_setaffinity"):  # not on this system (macOS)
            return
        available = sorted(os.sched_getaffinity(0))
        index = int(worker.name) % self.n
        share = [c for k, c in enumerate(available) if k % self.n == index]
        os.sched_setaffinity(0, share or [available[index % len(available)]])


# ---------------------------------------------------------------- the client


@dataclass
class Engine:
    """Runs sweeps under `settings`; a context manager that holds the
    cluster. An external scheduler is reached at once (so that an
    unreachable one stops the command before any work), the embedded
    cluster is started at the first sweep that has tasks."""

    settings: EngineSettings = field(default_factory=EngineSettings)
    _client: Any = None
    _cluster: Any = None

    def __enter__(self) -> Engine:
        if self.settings.mode == "external":
            self._connect(self.settings.address)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        client, cluster, self._client, self._cluster = self._client, self._cluster, None, None
        try:
            if client is not None:
                client.close()
        finally:
            if cluster is not None:
                cluster.close()

    @property
    def cache(self) -> str | None:
        """The compilation cache the tasks are given: the setting, made
        absolute; None lets each process take `default_cache()` (its own
        user's, on a remote worker)."""
        return str(Path(self.settings.cache).resolve()) if self.settings.cache else None

    @property
    def workers(self) -> int:
        """Processes the tasks run in (0: this one)."""
        if self.settings.mode == "in-process":
            return 0
        if self._client is not None:
            return len(self._client.scheduler_info(n_workers=-1)["workers"])
        return self.settings.workers or cores()

    def _connect(self, address: str) -> None:
        try:
            self._client = Client(address, timeout=self.settings.connect_timeout)
        except (OSError, TimeoutError, ValueError) as err:
            raise EngineError(
                f"cannot reach the Dask scheduler at {address} within "
                f"{self.settings.connect_timeout:g} s ({type(err).__name__})"
            ) from None

    def _start_embedded(self) -> None:
        n = self.settings.workers or cores()
        with dask.config.set(EMBEDDED_CLUSTER_CONFIG):
            self._cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                memory_limit=self.settings.memory_limit,
                host="127.0.0.1",
                # no dashboard; the scheduler's own HTTP server (health,
                # metrics) on a free port, not on 8787 beside another cluster
                dashboard_address=":0",
                silence_logs=logging.ERROR,
            )
        self._client = Client(self._cluster)
        if self.settings.pin:
            self._client.register_plugin(PinCores(n), name="mirror-pin-cores")

    def run(
        self, tasks: Sequence[Task], on_done: Callable[[Task, Ran], str] | None = None
    ) -> dict[str, Ran]:
        """Runs `tasks` (each after the tasks its `Ref`s name) -> {key: Ran}.
        `on_done(task, ran)` is called in this process as each finishes,
        and the line it returns is logged. The first task to fail stops the
        sweep with its own exception: the tasks not yet started are
        cancelled; one running on an existing cluster runs to its end (and
        writes its result, which a later run keeps if its key is that run's)."""
        keys = [t.key for t in tasks]
        if len(set(keys)) != len(keys):
            raise EngineError(f"task keys repeat: {sorted({k for k in keys if keys.count(k) > 1})}")
        known = {k: i for i, k in enumerate(keys)}
        for i, t in enumerate(tasks):
            for a in t.args:
                if isinstance(a, Ref) and known.get(a.key, i) >= i:
                    raise EngineError(f"task {t.key!r} needs {a.key!r}, not a task before it")
        if not tasks:
            return {}
        with _progress(sum(t.cost for t in tasks), self.settings.progress) as bar:
            if self.settings.mode == "in-process":
                done = self._run_here(tasks)
            else:
                if self._client is None:
                    self._start_embedded()
                done = self._run_on_cluster(tasks)
            ran: dict[str, Ran] = {}
            try:
                for task, result in done:
                    ran[task.key] = result
                    line = on_done(task, result) if on_done else task.key
                    bar.write(f"[{len(ran)}/{len(tasks)}] {line}")
                    bar.update(task.cost)
            finally:
                done.close()  # pending tasks cancelled now, while the client is open
        return ran

    def _run_here(self, tasks: Sequence[Task]) -> Iterator[tuple[Task, Ran]]:
        results: dict[str, Ran] = {}
        for task in tasks:
            args = [results[a.key] if isinstance(a, Ref) else a for a in task.args]
            results[task.key] = call(task.fn, self.cache, *args)
            yield task, results[task.key]

    def _run_on_cluster(self, tasks: Sequence[Task]) -> Iterator[tuple[Task, Ran]]:
        """Hands the cluster a task only when one of its worker threads is
        free and the task's inputs are made, the first of `_order` among
        the ready ones: a task given to Dask at once waits in the queue of
        the worker Dask picks for it, behind that worker's long tasks,
        while another worker idles."""
        client = self._client
        run = uuid.uuid4().hex[:8]  # one sweep's keys never meet another's on the scheduler
        futures, by_future = {}, {}
        waiting = sorted(tasks, key=_order(tasks))
        made: set[str] = set()
        in_flight = as_completed()

        def hand_out():
            while in_flight.count() < max(self._threads(), 1):
                task = next((t for t in waiting if all(
                    a.key in made for a in t.args if isinstance(a, Ref))), None)  # fmt: skip
                if task is None:
                    return
                waiting.remove(task)
                args = [futures[a.key] if isinstance(a, Ref) else a for a in task.args]
                fut = client.submit(call, task.fn, self.cache, *args, key=f"{task.key} [{run}]",
                                    pure=False, priority=task.priority)  # fmt: skip
                futures[task.key], by_future[fut.key] = fut, task
                in_flight.add(fut)

        try:
            hand_out()
            for fut in in_flight:
                task = by_future[fut.key]
                result = fut.result()
                made.add(task.key)
                hand_out()
                yield task, result
        finally:
            client.cancel(list(futures.values()))

    def _threads(self) -> int:
        """The cluster's worker threads now (workers come and go)."""
        workers = self._client.scheduler_info(n_workers=-1)["workers"]
        return sum(w.get("nthreads", 1) for w in workers.values())


def _order(tasks: Sequence[Task]) -> Callable[[Task], tuple]:
    """The order in which ready tasks start: the highest priority, then the
    costliest (so that a sweep does not end on one long task), then the
    first given."""
    index = {t.key: i for i, t in enumerate(tasks)}
    return lambda t: (-t.priority, -t.cost, index[t.key])


class _Bar:
    """tqdm's bar, or a stand-in that only writes the log lines."""

    def __init__(self, bar):
        self.bar = bar

    def write(self, line: str) -> None:
        if self.bar is None:
            print(line, file=sys.stderr, flush=True)
        else:
            self.bar.write(line, file=sys.stderr)

    def update(self, cost: float) -> None:
        if self.bar is not None:
            self.bar.update(cost)


@contextlib.contextmanager
def _progress(total: float, show: bool) -> Iterator[_Bar]:
    if not show:
        yield _Bar(None)
        return
    from tqdm import tqdm

    fmt = "{l_bar}{bar}| {percentage:.0f}% of the work [{elapsed}<{remaining}]"
    with tqdm(total=total, file=sys.stderr, bar_format=fmt, dynamic_ncols=True) as bar:
        yield _Bar(bar)
