"""The study's sweep, tiny, on every engine (slow: `make test-slow`): in this
process, on an embedded cluster of two workers one of which is killed
mid-sweep, on an external scheduler with two workers started here, and
stopped by Ctrl-C then resumed. Every run's results.json is the in-process one, to
the byte. Every process a test starts it stops, by its pid; everything
listens on 127.0.0.1 only."""

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mirror_neurons.data.recording import load_recording
from mirror_neurons.reports.cli import main
from mirror_neurons.reports.studies import reproduce as rp
from mirror_neurons.reports.studies.experiments import TINY
from mirror_neurons.reports.sweep.tasks import RECORDING_PARTS

pytestmark = pytest.mark.slow
#: The recording's parts and their assembly, five experiments, the affordance study.
TASKS = RECORDING_PARTS + 1 + 6
BIN = Path(sys.executable).parent


def _reproduce(out: Path, *flags: str) -> tuple[str, dict]:
    assert main(["reproduce", "--out", str(out), "--tiny", "--seeds", "1", *flags]) == 0
    return (out / "results.json").read_text(), json.loads((out / "sweep.json").read_text())


@pytest.fixture(scope="module")
def in_process_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("here") / "out"
    results, sweep = _reproduce(out, "--workers", "0")
    assert sweep["mode"] == "in-process" and sweep["processes"] == 1
    assert sweep["tasks_run"] == TASKS
    return results, out


@pytest.fixture(scope="module")
def in_process(in_process_run):
    return in_process_run[0]


def test_the_recording_keeps_the_raw_features_of_what_the_fits_read_and_leaves_no_claim(
    in_process_run,
):
    """OUT/features holds a file for each sequence some fit reads, and no
    other file: every demonstration of the viewpoints the experiments name
    (the affordance study reads all objects), the learner's own grasps and
    its self-observation. The recording's tasks wrote every one of them
    (before its manifest), so no fit decoded a frame."""
    from mirror_neurons.data.features import SegmentationConfig
    from mirror_neurons.inference.dataset import stored_at
    from mirror_neurons.reports.studies.experiments import ROWS
    from mirror_neurons.reports.sweep.layout import OutLayout

    layout = OutLayout(in_process_run[1])
    recording = load_recording(layout.recording(0), check_frames=False)
    views = {v for e in ROWS for v in e.train_views + (e.test_views or ())}
    read = [s for s in recording.sequences if s.role != "demonstration" or s.viewpoint in views]
    assert len(read) < len(recording.sequences)  # (the tiny design has a viewpoint none reads)
    files = {stored_at(layout.features, s, SegmentationConfig()) for s in read}
    assert set(layout.features.iterdir()) == files
    made = (layout.recording(0) / "manifest.csv").stat().st_mtime_ns
    assert max(f.stat().st_mtime_ns for f in files) <= made


def test_an_embedded_cluster_of_two_workers_loses_nothing_to_a_killed_worker(
    in_process, tmp_path, monkeypatch
):
    """One task kills its own worker on its first attempt (by its pid,
    mid-task): Dask runs it again on a worker that lives, and the results
    are the in-process ones."""
    from sweep_faults import crash_once

    marker = tmp_path / "attempts"
    plan = rp.plan

    def with_a_fault(*args, **kwargs):
        tasks = plan(*args, **kwargs)
        i = next(i for i, t in enumerate(tasks) if t.key.endswith("experiment IV"))
        t = tasks[i]
        tasks[i] = rp.Task(t.key, crash_once, (str(marker), t.fn, *t.args))
        return tasks

    monkeypatch.setattr(rp, "plan", with_a_fault)
    results, sweep = _reproduce(tmp_path / "out", "--workers", "2")
    assert sweep["mode"] == "embedded" and sweep["workers"] == 2
    assert sweep["tasks_run"] == TASKS
    # The task ran twice, in two processes; the first is gone.
    first, second = map(int, marker.read_text().split())
    assert first != second
    with pytest.raises(ProcessLookupError):
        os.kill(first, 0)
    assert results == in_process


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _started(argv: list[str]):
    """A process (and its children: a worker's nanny spawns the worker) in
    a session of its own, stopped at the end by its pid."""
    proc = subprocess.Popen(argv, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_an_external_scheduler_with_two_workers_gives_the_same_results(in_process, tmp_path):
    from distributed import Client

    address = f"tcp://127.0.0.1:{_free_port()}"
    dask = str(BIN / "dask")
    scheduler = [dask, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                 "--no-dashboard"]  # fmt: skip
    worker = [dask, "worker", address, "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1",
              "--no-dashboard", "--memory-limit", "4GiB"]  # fmt: skip
    with _started(scheduler), _started(worker), _started(worker):
        deadline = time.monotonic() + 60
        while True:  # the scheduler takes a moment to listen
            try:
                with Client(address, timeout=5) as client:
                    client.wait_for_workers(2, timeout=60)
                break
            except OSError:
                assert time.monotonic() < deadline, f"no scheduler at {address}"
        results, sweep = _reproduce(tmp_path / "out", "--scheduler", address)
    assert sweep["mode"] == "external" and sweep["workers"] == 2
    assert results == in_process


def test_a_sweep_stopped_by_ctrl_c_resumes_where_it_stopped(in_process, tmp_path):
    out = tmp_path / "out"
    argv = [str(BIN / "mirror"), "reproduce", "--out", str(out), "--tiny", "--seeds", "1",
            "--workers", "2"]  # fmt: skip
    # SIGINT as Python handles it by default, whatever this process inherited
    # (a shell's background job ignores it, and an ignored signal stays
    # ignored across exec; a handled one is reset).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, start_new_session=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        for line in proc.stderr:
            if f"[{RECORDING_PARTS + 2}/{TASKS}]" in line:  # the recording and one more
                # Ctrl-C as the command sees it (a terminal's would reach
                # the workers of its process group too: not tested here)
                proc.send_signal(signal.SIGINT)
                break
        rest = proc.stderr.read()
        assert proc.wait(timeout=120) == 1
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    # Its own last word (a worker shutting down under load may log after it:
    # seen once on 2 busy cores, 18 December 2026)
    assert "mirror reproduce: interrupted" in [x.strip() for x in rest.splitlines()], rest[-3000:]
    finished = sorted(p.stem for p in (out / "runs" / "seed0").glob("*.json"))
    assert 1 <= len(finished) < TASKS - 1
    assert not (out / "results.json").exists()
    results, sweep = _reproduce(out, "--workers", "0")
    # neither the recording nor those
    assert sweep["tasks_run"] == TASKS - RECORDING_PARTS - 1 - len(finished)
    kept = (
        {"seed 0 recording"}
        | {f"seed 0 recording part {k}/{RECORDING_PARTS}" for k in range(1, RECORDING_PARTS + 1)}
        | {"seed 0 affordance" if n == "affordance" else f"seed 0 experiment {n}" for n in finished}
    )
    assert not kept & set(sweep["tasks_run_by_key"])
    assert results == in_process


def test_bad_input_in_a_task_stops_the_sweep_naming_the_file(tmp_path, capsys):
    from mirror_neurons.data.simulate import simulate
    from mirror_neurons.reports.sweep.layout import OutLayout

    out = tmp_path / "out"
    simulate(OutLayout(out).recording(0), seed=0, config=TINY.simulation, progress=False)
    manifest = OutLayout(out).recording(0) / "manifest.csv"
    lines = manifest.read_text().splitlines()
    head, row = lines[0].split(","), lines[1].split(",")
    row[head.index("frames")] = "frames/gone"
    manifest.write_text("\n".join([lines[0], ",".join(row), *lines[2:]]) + "\n")
    assert main(["reproduce", "--out", str(out), "--tiny", "--seeds", "1", "--workers", "2"]) == 2
    err = capsys.readouterr().err.splitlines()[-1]
    assert err == f"mirror reproduce: {manifest}: row 1: frames path 'frames/gone' does not exist"
    assert not (out / "runs").exists() or not list((out / "runs").rglob("*.json"))
