"""`mirror bench --against REV`: the peer read from git, each run a child
process from nothing, its CPU counted with its descendants'."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mirror_neurons.reports.bench import against
from mirror_neurons.reports.cli import main

# A stand-in package: `mirror reproduce --out OUT` writes the result VALUE and
# burns CPU_S CPU seconds in a grandchild, as a cluster's worker would.
FAKE_CLI = """
import json, subprocess, sys, time
from pathlib import Path
VALUE = {value}
BURN = "import time\\nt = time.process_time()\\nwhile time.process_time() - t < {cpu_s}: pass"

def main():
    args = sys.argv[1:]
    assert args[0] == "reproduce" and "--json" in args and "--cache" in args, args
    out = Path(args[args.index("--out") + 1])
    (out / "runs" / "seed0").mkdir(parents=True)
    subprocess.run([sys.executable, "-c", BURN], check=True)
    print("progress of", VALUE, file=sys.stderr)
    (out / "results.json").write_text(json.dumps({{"accuracy": VALUE}}))
    (out / "runs" / "seed0" / "IV.json").write_text(json.dumps({{"decisions": [VALUE]}}))
    (out / "recordings").mkdir()
    (out / "sweep.json").write_text(json.dumps({{
        "compiled": {{"programs": VALUE, "compile_seconds": 1.0}},
        "task_seconds": 2.0, "seconds_by_kind": {{"recording": 2.0}}}}))
    print(json.dumps({{"out": str(out)}}))
    return 0
"""


def _git(root: Path, *args: str) -> str:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.org",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@example.org"}  # fmt: skip
    done = subprocess.run(["git", "-C", str(root), *args], env=env, check=True,
                          capture_output=True, text=True)  # fmt: skip
    return done.stdout.strip()


def _fake_package(root: Path, value: int, cpu_s: float) -> None:
    (root / "reports").mkdir(parents=True, exist_ok=True)
    (root / "__init__.py").write_text("")
    (root / "reports" / "__init__.py").write_text("")
    (root / "reports" / "cli.py").write_text(FAKE_CLI.format(value=value, cpu_s=cpu_s))


@pytest.fixture
def repo(tmp_path):
    """A git repository whose package (at its top) is committed as version 1
    and then changed, uncommitted, to version 2 -> (root, commit of 1)."""
    root = tmp_path / "repo"
    root.mkdir()
    _git(root, "init", "-q")
    _fake_package(root, 1, 0.3)
    _git(root, "add", ".")
    _git(root, "commit", "-q", "-m", "version 1")
    sha = _git(root, "rev-parse", "HEAD")
    _fake_package(root, 2, 0.3)
    return root, sha


def test_the_revision_is_resolved_in_the_packages_own_repository(repo, tmp_path):
    root, sha = repo
    assert against.resolve_revision(root, "HEAD") == (sha, "")
    assert against.resolve_revision(root, sha[:7]) == (sha, "")
    sub = tmp_path / "outer"
    (sub / "pkg").mkdir(parents=True)
    _git(sub, "init", "-q")
    _fake_package(sub / "pkg", 1, 0.0)
    _git(sub, "add", ".")
    _git(sub, "commit", "-q", "-m", "in a folder")
    assert against.resolve_revision(sub / "pkg", "HEAD") == (_git(sub, "rev-parse", "HEAD"), "pkg")


def test_a_revision_that_is_no_commit_is_refused_by_name(repo, tmp_path):
    root, _ = repo
    with pytest.raises(against.PeerError) as err:
        against.resolve_revision(root, "no-such-rev")
    assert str(err.value) == (
        f"--against no-such-rev: no such commit in the git repository at {root.resolve()}"
    )
    alone = tmp_path / "alone"
    alone.mkdir()
    with pytest.raises(against.PeerError) as err:
        against.resolve_revision(alone, "HEAD")
    assert str(err.value) == (
        f"--against HEAD: {alone} is not in a git repository "
        "(the peer is read from this package's own history)"
    )


def test_the_cli_refuses_a_bad_revision_with_exit_code_2(repo, monkeypatch, capsys):
    root, _ = repo
    monkeypatch.setattr(against, "source_root", lambda: root)
    assert main(["bench", "--against", "no-such-rev-anywhere"]) == 2
    assert capsys.readouterr().err.strip() == (
        "mirror bench: --against no-such-rev-anywhere: no such commit in the git repository "
        f"at {root.resolve()}"
    )
    assert main(["bench", "--against", "HEAD", "--sweep"]) == 2
    assert capsys.readouterr().err.strip() == (
        "mirror bench: --against and --sweep are two benchmarks: give one of them"
    )


def test_the_peer_is_the_commits_tree_not_the_working_trees(repo, tmp_path):
    root, sha = repo
    dest = against.export_tree(root, sha, "", tmp_path / "peer" / "mirror_neurons")
    assert "VALUE = 1" in (dest / "reports" / "cli.py").read_text()
    assert "VALUE = 2" in (root / "reports" / "cli.py").read_text()
    assert list((dest / "reports" / "__pycache__").glob("cli.*.pyc"))  # compiled before timing
    assert _git(root, "status", "--porcelain") == "M reports/cli.py"  # the repository untouched


def test_a_run_counts_the_cpu_of_its_descendants(tmp_path):
    """The child only waits while its own child burns 0.5 CPU-seconds."""
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.5: pass"
    cmd = [sys.executable, "-c",
           f"import subprocess, sys; subprocess.run([sys.executable, '-c', {burn!r}]); "
           "print('to stderr', file=sys.stderr); print('to stdout'); sys.exit(3)"]  # fmt: skip
    run = against.run_timed(cmd, dict(os.environ), tmp_path, tmp_path / "o", tmp_path / "e")
    assert run["exit_code"] == 3
    assert run["cpu_seconds"] >= 0.5
    assert run["cpu_seconds"] == run["user_seconds"] + run["system_seconds"]
    assert (tmp_path / "o").read_text() == "to stdout\n"
    assert (tmp_path / "e").read_text() == "to stderr\n"


def test_children_get_the_users_xla_flags_not_the_packages_level():
    """In a fresh process: the package adds its level to XLA_FLAGS when
    imported, and a child is given the flags as they were before."""
    code = textwrap.dedent("""
        import os, json
        import mirror_neurons
        from pathlib import Path
        from mirror_neurons.reports.bench.against import child_env
        env = child_env(Path("/p"), Path("/s"))
        print(json.dumps([os.environ.get("XLA_FLAGS"), env.get("XLA_FLAGS"),
                          env["PYTHONPATH"], env["NUMBA_CACHE_DIR"], env["XDG_CACHE_HOME"]]))
    """)
    base = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    for given in (None, "--xla_cpu_multi_thread_eigen=false"):
        env = base if given is None else {**base, "XLA_FLAGS": given}
        out = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                             capture_output=True, text=True)  # fmt: skip
        here, child, path, numba, xdg = json.loads(out.stdout)
        assert "--xla_backend_optimization_level=2" in here
        assert child == given
        assert (path, numba, xdg) == ("/p", "/s/numba", "/s/xdg")


def test_the_peer_runs_between_two_runs_of_this_package(repo, monkeypatch, capsys):
    """Against a stand-in package: this package (the working tree, version 2)
    runs twice around the peer (the commit, version 1), each from its own
    tree; the runs' CPU includes their workers', the two runs of this
    package agree and the peer's result differs in its two numbers."""
    root, sha = repo
    monkeypatch.setattr(against, "source_root", lambda: root)
    results, lines = against.bench_against("HEAD")
    out = results["against"]
    assert out["peer"] == sha and out["this"] == sha[:12] + "-dirty"
    assert [r["side"] for r in out["runs"]] == ["this", "peer", "this"]
    # Each run's own package: the compiled count is the version's number.
    assert [r["compiled"]["programs"] for r in out["runs"]] == [2, 1, 2]
    assert all(r["cpu_seconds"] >= 0.3 for r in out["runs"])
    this = [r["cpu_seconds"] for r in out["runs"] if r["side"] == "this"]
    peer = out["runs"][1]["cpu_seconds"]
    assert out["ratio"] == pytest.approx(sum(this) / 2 / peer)
    assert out["each"] == pytest.approx([c / peer for c in this])
    assert out["this_runs_identical"] and out["this_runs_differences"] == 0
    assert out["peer_differences"] == 1  # results.json's one number
    assert out["reference_differences"] is None  # (this package commits no reference)
    assert lines[-1].startswith("  this package's two runs: identical, every decision and number")
    assert "progress of 1" in capsys.readouterr().err  # the child's stderr, passed on


@pytest.mark.parametrize("value, said", [(2, "identical"), (1, "1 differences")])
def test_this_packages_run_is_compared_to_its_committed_reference(repo, monkeypatch, value, said):
    """The reference in this package's tree (the working tree's, version 2)
    is read: a run of version 2 matches one of value 2, not one of 1."""
    root, _ = repo
    (root / against.REFERENCE).parent.mkdir(parents=True)
    (root / against.REFERENCE).write_text(json.dumps({"accuracy": value}))
    monkeypatch.setattr(against, "source_root", lambda: root)
    results, lines = against.bench_against("HEAD")
    assert results["against"]["reference_differences"] == (0 if value == 2 else 1)
    assert lines[-1] == f"  this package's first run against {against.REFERENCE}: {said}"


def test_a_failing_run_names_its_package_and_shows_its_stderr(repo, monkeypatch):
    root, _ = repo
    (root / "reports" / "cli.py").write_text(
        "import sys\ndef main():\n    print('it broke', file=sys.stderr)\n    return 4\n"
    )
    monkeypatch.setattr(against, "source_root", lambda: root)
    with pytest.raises(RuntimeError) as err:
        against.bench_against("HEAD")
    assert str(err.value).startswith("mirror reproduce with ")
    assert "failed (exit 4); the end of its stderr:\nit broke" in str(err.value)


@pytest.mark.slow
def test_the_tiny_reproduce_against_this_packages_own_head(capsys):
    """The real thing on the tiny reproduce, against this repository's HEAD:
    where the working tree is HEAD's, the three runs decide alike."""
    root = against.source_root()
    if against._git(root, "rev-parse", "HEAD").returncode != 0:
        pytest.skip(f"{root} is not in a git repository: there is no peer to read")
    assert main(["bench", "--against", "HEAD", "--tiny", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["against"]
    assert [r["side"] for r in out["runs"]] == ["this", "peer", "this"]
    assert out["this_runs_identical"]
    if not out["this"].endswith("-dirty"):
        assert out["peer_differences"] == 0
    for r in out["runs"]:
        # The workers' CPU is counted: two of them kept busy exceed the wall time
        # (the tiny reproduce alone: 147 CPU-seconds in 82 s, 2-core AMD EPYC).
        assert r["cpu_seconds"] > r["wall_seconds"]
        assert r["compiled"]["programs"] > 0
