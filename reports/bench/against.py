"""`mirror bench --against REV`: the default `mirror reproduce` from
nothing, this package beside the package of commit REV of its own git
history, in one run.

Each run is a child process that starts from nothing: a new output folder,
compilation cache, numba cache and `XDG_CACHE_HOME`, and the `XLA_FLAGS`
the user gave (without the compile level this package adds when imported,
so that the peer compiles as it would on its own). The peer is the commit's
tree, exported with `git archive` into a temporary folder (the repository
is not touched) and compiled to bytecode before any run, as this package's
installed source already is. A run's CPU seconds are its process's and
every descendant's (`os.wait4`: the cluster's workers, the simulator's), as
`/usr/bin/time` counts them.

The machine's speed drifts, by a third within an hour on some days, so the
peer runs between two runs of this package (`ORDER`) and the ratio is the
peer's CPU against the mean of the two around it; each run's own figures
are kept beside it. The two runs of this package must decide alike (every
number of `reports.compare`); how far the peer's decisions differ is
counted, since a change may move them within the seeds' spread; and where
this package's tree holds the default reproduce's committed results
(`REFERENCE`), how far its first run's differ from them.
"""

from __future__ import annotations

import compileall
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from pathlib import Path

from mirror_neurons.data.support.console import log
from mirror_neurons.data.support.xla import GIVEN_XLA_FLAGS
from mirror_neurons.reports.compare import compare

#: The runs in order: the peer between two runs of this package.
ORDER = ("this", "peer", "this")
#: This package's CPU seconds against the peer's, at most.
GOAL_RATIO = 1 / 3
#: The default reproduce's committed results, under this package's source:
#: what this package's runs are compared to (`bench_against`).
REFERENCE = Path("reports") / "reference" / "results.json"
#: What a child runs: `mirror` by its entry point, which every version has.
_ENTRY = "import sys; from mirror_neurons.reports.cli import main; sys.exit(main())"


class PeerError(ValueError):
    """The commit `--against` names cannot be read: git is missing, the
    package is in no git repository, or the repository has no such commit."""


def source_root() -> Path:
    """The folder of this package's source (the `mirror_neurons` package)."""
    import mirror_neurons

    return Path(mirror_neurons.__file__).resolve().parent


def _git(root: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True)


def resolve_revision(root: Path, revision: str) -> tuple[str, str]:
    """(`revision`'s full commit id, the package's folder inside the
    repository, '' at its top) in the git repository holding `root`."""
    if shutil.which("git") is None:
        raise PeerError(f"--against {revision}: git is not installed")
    top = _git(root, "rev-parse", "--show-toplevel")
    if top.returncode != 0:
        raise PeerError(
            f"--against {revision}: {root} is not in a git repository "
            "(the peer is read from this package's own history)"
        )
    sha = _git(root, "rev-parse", "--verify", "--quiet", f"{revision}^{{commit}}")
    if sha.returncode != 0:
        raise PeerError(
            f"--against {revision}: no such commit in the git repository at {top.stdout.strip()}"
        )
    inside = root.relative_to(Path(top.stdout.strip()).resolve())
    return sha.stdout.strip(), "" if inside == Path(".") else inside.as_posix()


def describe(root: Path) -> str:
    """This package's commit, with `-dirty` when its files differ from it."""
    out = _git(root, "describe", "--always", "--dirty", "--abbrev=12")
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def export_tree(root: Path, sha: str, inside: str, dest: Path) -> Path:
    """The package's folder as commit `sha` holds it, written to `dest`
    (`git archive`; the repository is not touched), compiled to bytecode."""
    dest.mkdir(parents=True)
    tree = f"{sha}:{inside}" if inside else sha
    with subprocess.Popen(
        ["git", "-C", str(root), "archive", "--format=tar", tree],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    ) as proc:
        with tarfile.open(fileobj=proc.stdout, mode="r|") as tar:
            tar.extractall(dest, filter="data")
        err = proc.stderr.read().decode(errors="replace")
    if proc.returncode != 0:
        raise PeerError(f"--against {sha}: git archive failed: {err.strip()}")
    compileall.compile_dir(dest, quiet=1)
    return dest


def package_path(folder: Path, source: Path) -> Path:
    """A folder to put on `PYTHONPATH` whose `mirror_neurons` is `source`."""
    folder.mkdir(parents=True)
    (folder / "mirror_neurons").symlink_to(source, target_is_directory=True)
    return folder


def child_env(pythonpath: Path, scratch: Path) -> dict[str, str]:
    """The environment of a run from nothing: `pythonpath`'s package, new
    numba and XDG caches under `scratch`, the user's own `XLA_FLAGS`."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(pythonpath)
    if GIVEN_XLA_FLAGS is None:
        env.pop("XLA_FLAGS", None)
    else:
        env["XLA_FLAGS"] = GIVEN_XLA_FLAGS
    env["NUMBA_CACHE_DIR"] = str(scratch / "numba")
    env["XDG_CACHE_HOME"] = str(scratch / "xdg")
    return env


def run_timed(cmd: list[str], env: dict, cwd: Path, stdout: Path, stderr: Path) -> dict:
    """Runs `cmd`, its stdout into the file `stdout` and its stderr (its
    progress bar) both onto this process's stderr and into the file
    `stderr` -> its exit code, wall seconds and the CPU seconds of it and
    of every descendant it waited for (user, system)."""
    t0 = time.perf_counter()
    with open(stdout, "wb") as out, open(stderr, "wb") as log_file:
        proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=out, stderr=subprocess.PIPE)
        echo = threading.Thread(target=_copy, args=(proc.stderr, log_file), daemon=True)
        echo.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        finally:
            echo.join(timeout=30)  # the pipe ends when the last descendant holding it does
            proc.stderr.close()
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
    return {
        "exit_code": proc.returncode,
        "wall_seconds": time.perf_counter() - t0,
        "user_seconds": usage.ru_utime,
        "system_seconds": usage.ru_stime,
        "cpu_seconds": usage.ru_utime + usage.ru_stime,
    }


def _copy(pipe, log_file) -> None:
    """Everything `pipe` carries, into `log_file` and onto this process's stderr."""
    for chunk in iter(lambda: pipe.read1(1 << 16), b""):
        log_file.write(chunk)
        sys.stderr.buffer.write(chunk)
        sys.stderr.flush()


def _tail(path: Path, lines: int = 15) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])


def reproduce_run(package: Path, folder: Path, tiny: bool) -> dict:
    """`mirror reproduce` from nothing with `package` (a `package_path`)
    into `folder` -> `run_timed`'s figures and what its `sweep.json` says.
    Of its output only `results.json` stays, as `folder / "results.json"`
    (every decision and number; `runs/` names each frame's file by its
    folder, which differs from run to run)."""
    folder.mkdir(parents=True)
    out = folder / "out"
    cmd = [sys.executable, "-c", _ENTRY, "reproduce", "--out", str(out)]
    cmd += ["--cache", str(folder / "jax"), "--json"] + (["--tiny"] if tiny else [])
    stdout, stderr = folder / "stdout.json", folder / "stderr.txt"
    run = run_timed(cmd, child_env(package, folder), folder, stdout, stderr)
    if run["exit_code"] != 0:
        raise RuntimeError(
            f"mirror reproduce with {package / 'mirror_neurons'} failed (exit "
            f"{run['exit_code']}); the end of its stderr:\n{_tail(stderr)}"
        )
    sweep = json.loads((out / "sweep.json").read_text())
    (out / "results.json").rename(folder / "results.json")
    shutil.rmtree(out)
    shutil.rmtree(folder / "jax", ignore_errors=True)
    return run | {
        "compiled": sweep["compiled"],
        "task_seconds": sweep["task_seconds"],
        "seconds_by_kind": sweep["seconds_by_kind"],
    }


def ratios(runs: list[dict]) -> dict:
    """The peer's CPU seconds against this package's runs around it (`ORDER`):
    against their mean, and against each."""
    this = [r["cpu_seconds"] for r in runs if r["side"] == "this"]
    (peer,) = [r["cpu_seconds"] for r in runs if r["side"] == "peer"]
    return {
        "ratio": sum(this) / len(this) / peer,
        "each": [c / peer for c in this],
    }


def bench_against(revision: str, tiny: bool = False) -> tuple[dict, list[str]]:
    """`mirror reproduce` from nothing (the tiny one with `tiny`), this
    package and the package of commit `revision` in the order `ORDER`
    -> (results, lines): each run's wall and CPU seconds, what it
    compiled and its task seconds by kind; this package's CPU against the
    peer's (`ratios`, goal `GOAL_RATIO`); whether this package's runs
    decided alike, and how many of the peer's numbers differ."""
    root = source_root()
    sha, inside = resolve_revision(root, revision)
    scratch = Path(tempfile.mkdtemp(prefix="mirror-bench-against-"))
    try:
        peer_source = export_tree(root, sha, inside, scratch / "peer-source" / "mirror_neurons")
        packages = {
            "this": package_path(scratch / "this-path", root),
            "peer": package_path(scratch / "peer-path", peer_source),
        }
        labels = {"this": describe(root), "peer": sha[:12]}
        runs = []
        for i, side in enumerate(ORDER):
            log(f"bench: run {i + 1} of {len(ORDER)}, {side} ({labels[side]}), from nothing")
            run = reproduce_run(packages[side], scratch / f"run{i}", tiny)
            runs.append({"side": side, "revision": labels[side], **run})
            log(f"bench: {run['wall_seconds']:.0f} s, {run['cpu_seconds']:.0f} CPU seconds")
        kept = [scratch / f"run{i}" / "results.json" for i in range(len(ORDER))]
        this_runs = [k for k, side in zip(kept, ORDER, strict=True) if side == "this"]
        peer_run = kept[ORDER.index("peer")]
        agree = compare(this_runs[0], this_runs[1])
        peer_differences = compare(this_runs[0], peer_run)
        reference = root / REFERENCE
        from_reference = (
            compare(reference, this_runs[0]) if reference.exists() and not tiny else None
        )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    ratio = ratios(runs)
    result = {
        "against": {
            "peer": sha,
            "this": labels["this"],
            "tiny": tiny,
            "runs": runs,
            **ratio,
            "goal_ratio": GOAL_RATIO,
            "this_runs_identical": not agree,
            "this_runs_differences": len(agree),
            "peer_differences": len(peer_differences),
            # None: no reference for the run (--tiny, or a package without reports/).
            "reference_differences": None if from_reference is None else len(from_reference),
        }
    }
    lines = [f"mirror reproduce{' --tiny' if tiny else ''} from nothing, {labels['this']} "
             f"beside {sha[:12]}, in this order:"]  # fmt: skip
    for r in runs:
        c = r["compiled"]
        kinds = ", ".join(f"{k} {v:.0f}" for k, v in r["seconds_by_kind"].items())
        lines.append(
            f"  {r['side']:<4} {r['revision']:<18} {r['wall_seconds']:6.0f} s, "
            f"{r['cpu_seconds']:6.0f} CPU seconds ({r['user_seconds']:.0f} user + "
            f"{r['system_seconds']:.0f} system); compiled {c['programs']} programs in "
            f"{c['compile_seconds']:.0f} s; task seconds: {kinds}"
        )
    each = " and ".join(f"{x:.2f}x" for x in ratio["each"])
    lines.append(
        f"  CPU against the peer: {ratio['ratio']:.2f}x (goal <= {GOAL_RATIO:.2f}x); "
        f"each run of this package: {each}"
    )
    same = "identical, every decision and number" if not agree else f"{len(agree)} differences"
    lines.append(
        f"  this package's two runs: {same}; the peer's results differ from them in "
        f"{len(peer_differences)} places"
    )
    if from_reference is not None:
        said = "identical" if not from_reference else f"{len(from_reference)} differences"
        lines.append(f"  this package's first run against {REFERENCE}: {said}")
    return result, lines
