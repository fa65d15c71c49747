"""The sweep engine's own rules, on tasks that take milliseconds (the
study's sweep on every kind of cluster is in test_sweep.py, slow)."""

import os
from pathlib import Path

import dask
import jax
import jax.numpy as jnp
import pytest

from mirror_neurons.data.recording import RecordingError
from mirror_neurons.data.support.machine import _libc as machine_libc
from mirror_neurons.reports.cli import main
from mirror_neurons.reports.sweep import engine as eng
from mirror_neurons.reports.sweep.engine import (
    Engine,
    EngineError,
    EngineSettings,
    PinCores,
    Ref,
    Task,
)

HERE = EngineSettings(workers=0, progress=False)


def _square(x):
    return x * x


def _add(a, b):
    return a + b


def _bad(path):
    raise RecordingError(f"{path}: row 3: grasp 'pinch' is not one of power, precision")


@jax.jit
def _scaled(x, k):
    return (x * k).sum()


def _scaled_sum(k):
    """One program, compiled (or read from the persistent cache) at its first call."""
    return float(_scaled(jnp.arange(3.0), k))


def test_tasks_run_after_the_tasks_they_refer_to_and_report_each():
    tasks = [
        Task("a", _square, (3,)),
        Task("b", _square, (4,)),
        Task("sum", _add, (Ref("a"), Ref("b"))),
    ]
    lines = []
    with Engine(HERE) as running:
        ran = running.run(tasks, lambda task, r: lines.append(task.key) or f"{task.key} done")
    assert {k: r.result for k, r in ran.items()} == {"a": 9, "b": 16, "sum": 25}
    assert lines == ["a", "b", "sum"]
    assert {r.pid for r in ran.values()} == {os.getpid()}


def test_a_task_that_meets_bad_input_stops_the_sweep_with_its_error():
    tasks = [Task("bad", _bad, ("rec/manifest.csv",)), Task("after", _square, (2,))]
    with Engine(HERE) as running, pytest.raises(RecordingError) as err:
        running.run(tasks)
    assert str(err.value) == "rec/manifest.csv: row 3: grasp 'pinch' is not one of power, precision"


def test_task_keys_must_be_unique():
    with Engine(HERE) as running, pytest.raises(EngineError, match=r"task keys repeat: \['a'\]"):
        running.run([Task("a", _square, (1,)), Task("a", _square, (2,))])


def test_a_task_refers_only_to_tasks_before_it():
    tasks = [Task("sum", _add, (Ref("a"), 1)), Task("a", _square, (2,))]
    with Engine(HERE) as running, pytest.raises(EngineError) as err:
        running.run(tasks)
    assert str(err.value) == "task 'sum' needs 'a', not a task before it"


class _Futures:
    """A stand-in for Dask's `as_completed`: futures return in the order
    they were handed out (added while iterating, too)."""

    def __init__(self):
        self.queue = []

    def add(self, fut):
        self.queue.append(fut)

    def count(self):
        return len(self.queue)

    def __iter__(self):
        while self.queue:
            yield self.queue.pop(0)


class _Client:
    """A stand-in for a Dask client of `threads` worker threads: each task
    runs when it is handed out; what was handed out, and how many were in
    flight then, is kept."""

    def __init__(self, threads, futures):
        self.threads, self.futures, self.handed = threads, futures, []

    def scheduler_info(self, n_workers):
        return {"workers": {f"w{i}": {"nthreads": 1} for i in range(self.threads)}}

    def submit(self, fn, *args, key, pure, priority):
        self.handed.append((key.split(" [")[0], self.futures.count()))
        value = fn(*(a.result() if isinstance(a, _Done) else a for a in args))
        return _Done(key, value)

    def cancel(self, futures):
        pass

    def close(self):
        pass


class _Done:
    def __init__(self, key, value):
        self.key, self.value = key, value

    def result(self):
        return self.value


@pytest.mark.parametrize(
    "threads, order",
    [
        (1, ["rec", "exp b", "exp a", "rec2", "exp c"]),
        (2, ["rec", "rec2", "exp b", "exp a", "exp c"]),
    ],
)
def test_a_cluster_is_handed_a_task_only_when_a_thread_is_free(monkeypatch, threads, order):
    """Ready tasks go out highest priority first, then the costliest, then
    in the order given; never more at once than the cluster's threads."""
    futures = _Futures()
    monkeypatch.setattr(eng, "as_completed", lambda: futures)
    tasks = [
        Task("rec", _square, (2,), priority=0, cost=5.0),
        Task("exp a", _add, (Ref("rec"), 1), priority=0, cost=1.0),
        Task("exp b", _add, (Ref("rec"), 2), priority=0, cost=3.0),
        Task("rec2", _square, (3,), priority=-1, cost=5.0),
        Task("exp c", _add, (Ref("rec2"), 3), priority=-1, cost=9.0),
    ]
    with Engine(EngineSettings(workers=threads, progress=False)) as running:
        running._client = client = _Client(threads, futures)
        ran = running.run(tasks)
    assert [key for key, _ in client.handed] == order
    assert max(n for _, n in client.handed) == threads - 1  # in flight before each
    assert {k: r.result for k, r in ran.items()} == {
        "rec": 4, "exp a": 5, "exp b": 6, "rec2": 9, "exp c": 12
    }  # fmt: skip


def test_settings_are_checked():
    with pytest.raises(EngineError, match=r"workers must be >= 0 \(0: in this process\), not -1"):
        EngineSettings(workers=-1)
    with pytest.raises(EngineError, match="connect_timeout must be > 0 seconds, not 0"):
        EngineSettings(connect_timeout=0)


def test_the_mode_follows_the_settings_and_the_environment(monkeypatch):
    monkeypatch.delenv(eng.SCHEDULER_ENV, raising=False)
    assert EngineSettings().mode == "embedded" and EngineSettings(workers=0).mode == "in-process"
    monkeypatch.setenv(eng.SCHEDULER_ENV, "tcp://127.0.0.1:1")
    assert EngineSettings().mode == "external" and EngineSettings().address == "tcp://127.0.0.1:1"
    # A number of workers asked for is a cluster of one's own, whatever the environment says.
    assert EngineSettings(workers=0).mode == "in-process"
    assert EngineSettings(workers=2).mode == "embedded"
    assert EngineSettings(scheduler="tcp://10.0.0.1:8786").address == "tcp://10.0.0.1:8786"
    with pytest.raises(EngineError, match="workers and scheduler exclude each other"):
        EngineSettings(workers=2, scheduler="tcp://10.0.0.1:8786")


def test_each_task_counts_what_it_compiled():
    with Engine(HERE) as running:
        ran = running.run([Task("one", _scaled_sum, (7.0,)), Task("two", _scaled_sum, (7.0,))])
    assert ran["one"].result == 21.0
    first, again = ran["one"].compiled, ran["two"].compiled
    assert first.programs + first.cache_hits >= 1 and first.compile_seconds + first.read_seconds > 0
    # the same program again: jit's own cache, neither compiled nor read
    assert again.programs == 0 and again.cache_hits == 0


def test_the_embedded_cluster_runs_without_dasks_background_work():
    """The cluster's worker runs with `EMBEDDED_CLUSTER_CONFIG` (no profiler),
    and its scheduler (in this process, made under it) checks its event loop
    once a second; it still moves a task queued on a busy worker to an idle
    one (work stealing)."""
    with Engine(EngineSettings(workers=1, progress=False)) as running:
        running._start_embedded()
        client = running._client
        keys = sorted(eng.EMBEDDED_CLUSTER_CONFIG)
        seen = client.run(
            lambda dask_worker: (
                [dask.config.get(k) for k in keys],
                sorted(dask_worker.periodic_callbacks),
            )
        )
        scheduler = running._cluster.scheduler
        extensions = sorted(scheduler.extensions)
        tick_ms = scheduler.periodic_callbacks["tick"].callback_time
    ((values, callbacks),) = seen.values()
    assert values == [eng.EMBEDDED_CLUSTER_CONFIG[k] for k in keys]
    assert "heartbeat" in callbacks and "profile" not in callbacks
    assert "stealing" in extensions
    assert tick_ms == 1000


def test_a_worker_is_pinned_to_its_share_of_the_cores():
    before = os.sched_getaffinity(0)
    cores = sorted(before)
    try:
        for index in range(2):

            class Worker:
                name = index

            os.sched_setaffinity(0, before)
            PinCores(2).setup(Worker())
            share = [c for k, c in enumerate(cores) if k % 2 == index] or [cores[0]]
            assert os.sched_getaffinity(0) == set(share)
    finally:
        os.sched_setaffinity(0, before)


def test_a_task_runs_on_a_roomy_heap_set_once_and_restored(monkeypatch):
    # The task (here one that asks for the heap again, as the simulator does)
    # runs with glibc's top pad at 64 MiB; on leaving, glibc's default again.
    from mirror_neurons.data.support import machine

    calls = []

    class Libc:
        def mallopt(self, param, value):
            calls.append((param, value.value))
            return 1

    monkeypatch.setattr(machine, "_libc", Libc)

    def task():
        with machine.roomy_heap(pad=1 << 20):  # within the task's: its pad stands
            return list(machine._padded)

    assert eng.call(task, None).result == [64 << 20]
    assert calls == [(-2, 64 << 20), (-2, 128 * 1024)]
    assert machine._padded == []


@pytest.mark.skipif(machine_libc() is None, reason="the C library is not glibc")
def test_glibc_takes_the_heap_pad():
    # mallopt returns 1 when it takes a setting, 0 when it refuses it
    import ctypes

    assert machine_libc().mallopt(-2, ctypes.c_int(128 * 1024)) == 1


def test_an_unreachable_scheduler_stops_reproduce_before_any_work(tmp_path, capsys, monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("the sweep was started before the refusal")

    monkeypatch.setattr("mirror_neurons.reports.studies.reproduce.run_sweep", forbidden)
    monkeypatch.setenv(eng.SCHEDULER_ENV, "tcp://127.0.0.1:9")  # nothing listens on port 9
    out = tmp_path / "run"
    assert main(["reproduce", "--out", str(out), "--tiny"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "mirror reproduce: cannot reach the Dask scheduler at tcp://127.0.0.1:9 within 10 s "
        "(OSError)\n"
    )
    assert not out.exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--workers", "-2"], "--workers must be >= 0 (0: in this process), not -2"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:9"],
         "--workers and --scheduler exclude each other: a cluster has its own workers"),
        (["--scheduler", "tcp://127.0.0.1:notaport"],
         "cannot reach the Dask scheduler at tcp://127.0.0.1:notaport within 10 s (ValueError)"),
    ],
)  # fmt: skip
def test_reproduce_refuses_bad_engine_options_before_any_work(tmp_path, capsys, flags, message):
    out = tmp_path / "run"
    assert main(["reproduce", "--out", str(out), *flags]) == 2
    assert capsys.readouterr().err == f"mirror reproduce: {message}\n"
    assert not out.exists()


def test_the_persistent_cache_gives_a_second_process_what_the_first_compiled(tmp_path):
    """Two processes (neither with JAX_COMPILATION_CACHE_DIR) run the same
    task with the cache folder given: the first compiles, the second reads."""
    import json
    import subprocess
    import sys

    script = (
        "import json, sys\n"
        "from mirror_neurons.reports.sweep.engine import call\n"
        "import test_engine\n"
        "ran = call(test_engine._scaled_sum, sys.argv[1], 5.0)\n"
        "print(json.dumps(ran.compiled._asdict()))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(__file__), env.get("PYTHONPATH", "")])

    def run():
        out = subprocess.run([sys.executable, "-c", script, str(tmp_path / "cache")], env=env,
                             capture_output=True, text=True, check=True, timeout=300)  # fmt: skip
        return json.loads(out.stdout.splitlines()[-1])

    first, second = run(), run()
    assert first["programs"] >= 1 and first["cache_hits"] == 0
    assert second["programs"] == 0 and second["cache_hits"] == first["programs"]


def test_the_sweep_benchmark_reads_each_runs_own_account(monkeypatch, capsys):
    """`mirror bench --sweep`, its two reproduce runs stubbed by runs that
    write a known sweep.json: the speedup, the compile share, the cores
    kept busy and the speedup's ceiling are those accounts' own
    arithmetic, each run had an empty cache of its own."""
    import json

    from mirror_neurons.reports.bench import sweep as bench
    from mirror_neurons.reports.studies.experiments import TINY

    seen = []

    def fake_reproduce(out, config, settings):
        seen.append(settings)
        n = settings.workers
        compiled = dict(programs=10 if n == 0 else 14, compile_seconds=30.0, cache_hits=4 * n,
                        read_seconds=1.0, saved_seconds=5.0, trace_seconds=9.0)  # fmt: skip
        by_kind = {"recording": 120.0, "experiment IV": 80.0}
        sweep = {"tasks_run": 7, "task_seconds": 200.0, "compiled": compiled,
                 "seconds_by_kind": by_kind}  # fmt: skip
        out.mkdir(parents=True)
        (out / "sweep.json").write_text(json.dumps(sweep))

    clock = iter([0.0, 300.0, 1000.0, 1150.0])
    # CPU seconds so far: the in-process run used 540 (1.8 cores of its
    # 300 s), the cluster 250 (its 150 s could not have been under 125).
    cpu = iter([10.0, 550.0, 600.0, 850.0])
    monkeypatch.setattr(bench, "reproduce", fake_reproduce)
    monkeypatch.setattr(bench.time, "perf_counter", lambda: next(clock))
    monkeypatch.setattr(bench, "cpu_seconds", lambda: next(cpu))
    median = {"capacity": 1.25, "alone_seconds": 10.0, "side_by_side_seconds": [15.0, 16.0]}
    rounds = [dict(median, capacity=1.5), median, dict(median, capacity=1.0)]
    machine = {**median, "rounds": rounds}
    monkeypatch.setattr(bench, "machine_capacity", lambda n: machine)
    results, lines = bench.bench_sweep(TINY, 2)
    assert [s.workers for s in seen] == [0, 2] and len({s.cache for s in seen}) == 2
    sweep = results["sweep"]
    assert sweep["speedup"] == 2.0  # 300 s against 150 s
    two = sweep["runs"]["2 workers"]
    assert two["compile_share"] == pytest.approx(40.0 / 200.0)
    assert two["without_cache"] == {"programs": 22, "compile_seconds": 36.0}
    assert sweep["runs"]["in-process"]["cores_busy"] == pytest.approx(1.8)
    assert two["cpu_seconds"] == 250.0 and sweep["ceiling"] == pytest.approx(300.0 / 125.0)
    assert lines[-3] == "  the 2 workers' task seconds by kind: recording 120 s, experiment IV 80 s"
    assert lines[-4] == "  speedup 2.00x (goal >= 1.6x); 2.5 min on 2 workers (goal <= 6 min)"
    assert lines[-2] == "  at most 2.40x: the cluster's 250 CPU seconds take >= 125 s on 2 cores"
    assert lines[-1] == (
        "  this machine: 2 copies of a simulation side by side do 1.25x the work of one "
        "alone (10.0 s alone, 16.0 s side by side; the median of 3 rounds: 1.50x, 1.25x, 1.00x)"
    )
    assert sweep["machine"] is machine


def test_the_warm_run_reuses_the_clusters_cache_and_nothing_is_left(monkeypatch, tmp_path):
    """With `warm`, a third run on the cluster is handed the cache the
    cluster's run wrote (and finds it there); every folder is removed."""
    import json

    from mirror_neurons.reports.bench import sweep as bench
    from mirror_neurons.reports.studies.experiments import TINY

    seen = []

    def fake_reproduce(out, config, settings):
        cache = Path(settings.cache)
        seen.append((settings.workers, cache, cache.exists()))
        cache.mkdir(parents=True, exist_ok=True)
        compiled = dict(programs=1, compile_seconds=1.0, cache_hits=0, read_seconds=0.0,
                        saved_seconds=0.0, trace_seconds=0.0)  # fmt: skip
        sweep = {"tasks_run": 1, "task_seconds": 10.0, "compiled": compiled,
                 "seconds_by_kind": {"recording": 10.0}}  # fmt: skip
        out.mkdir(parents=True)
        (out / "sweep.json").write_text(json.dumps(sweep))

    monkeypatch.setattr(bench.tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(bench, "reproduce", fake_reproduce)
    one = {"capacity": 2.0, "alone_seconds": 1.0, "side_by_side_seconds": [1.0, 1.0]}
    monkeypatch.setattr(bench, "machine_capacity", lambda n: {**one, "rounds": [one]})
    results, _ = bench.bench_sweep(TINY, 2, warm=True)
    assert list(results["sweep"]["runs"]) == ["in-process", "2 workers", "2 workers, warm cache"]
    (_, here, _), (_, cold, found_cold), (n, warm, found_warm) = seen
    assert n == 2 and warm == cold != here and not found_cold and found_warm
    assert list(tmp_path.iterdir()) == []


def test_cpu_seconds_count_an_ended_child_process():
    """The CPU a child spent counts once it has ended (a closed cluster's
    workers): a child that spins for 0.3 s adds at least 0.25 s."""
    import subprocess
    import sys

    from mirror_neurons.reports.bench.timing import cpu_seconds

    before = cpu_seconds()
    spin = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.3: pass"
    subprocess.run([sys.executable, "-c", spin], check=True)
    assert cpu_seconds() - before >= 0.25


def test_task_seconds_are_summed_by_kind_whatever_the_label():
    """A sweep's account sums its tasks' seconds by what they are, the part
    of the key after the seed, also under a conditions map's label."""
    from mirror_neurons.reports.studies.reproduce import seconds_by_kind

    seconds = {
        "seed 0 recording": 50.0,
        "seed 1 recording": 60.0,
        "seed 0 experiment IV": 30.0,
        "anticipation0.25-behind seed 12 experiment IV": 40.0,
        "anticipation0.25-behind seed 12 recording": 5.0,
        "seed 0 experiment IV+": 200.0,
        "seed 0 affordance": 1.0,
    }
    assert list(seconds_by_kind(seconds).items()) == [
        ("experiment IV+", 200.0),
        ("recording", 115.0),
        ("experiment IV", 70.0),
        ("affordance", 1.0),
    ]


def test_capacity_is_the_work_done_side_by_side_over_the_slowest_copy():
    """Two copies of 10 s of work finishing in 12.5 and 16 s did 20 s of
    work in 16: 1.25 times one alone; cores that share nothing give 2."""
    from mirror_neurons.reports.bench.sweep import capacity

    assert capacity(10.0, [12.5, 16.0]) == pytest.approx(1.25)
    assert capacity(10.0, [10.0, 10.0]) == pytest.approx(2.0)
    assert capacity(8.0, [8.0]) == pytest.approx(1.0)


def test_the_median_round_is_the_middle_capacity_the_lower_of_two():
    from mirror_neurons.reports.bench.sweep import median_round

    rounds = [{"capacity": c} for c in (1.93, 1.55, 1.89)]
    assert median_round(rounds) == {"capacity": 1.89}
    assert median_round(rounds[:2]) == {"capacity": 1.55}
    assert median_round(rounds[:1]) == {"capacity": 1.93}


def test_the_machine_probe_simulates_trials_on_a_core():
    """The probe simulates its trials (a file per frame, timed) and the
    capacity of one core is one copy's work by construction, in each
    round; the answer is one of the rounds it keeps."""
    from mirror_neurons.reports.bench.sweep import machine_capacity, probe

    assert probe(None, 1) > 0.0
    one = machine_capacity(1, trials=1, rounds=2)
    assert one["cores"] == 1 and len(one["rounds"]) == 2
    for r in one["rounds"]:
        assert len(r["side_by_side_seconds"]) == 1
        assert r["capacity"] == pytest.approx(r["alone_seconds"] / r["side_by_side_seconds"][0])
    assert {k: one[k] for k in one["rounds"][0]} in one["rounds"]
