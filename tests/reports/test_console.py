"""The installed `mirror` console script, and the exit status of each kind
of failure: 0 done, 2 bad input (one line), 1 an internal error (one line;
its traceback only when asked for)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mirror_neurons.inference.presets import PRESETS
from mirror_neurons.reports import cli
from mirror_neurons.reports.cli import models

SCRIPT = Path(sys.executable).with_name("mirror")


def _run(*argv):
    return subprocess.run([str(SCRIPT), *argv], capture_output=True, text=True, timeout=300)


def test_the_installed_script_runs_and_refuses_in_one_line(tmp_path):
    assert SCRIPT.is_file(), f"{SCRIPT}: the package's console script is not installed"
    done = _run("presets", "--json")
    assert done.returncode == 0, done.stderr
    listed = json.loads(done.stdout)
    assert listed["default"] == "best"
    assert {k: v["summary"] for k, v in listed["presets"].items()} == {
        name: p.summary for name, p in PRESETS.items()
    }
    missing = tmp_path / "nowhere"
    bad = _run("inspect", str(missing))
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr == (
        f"mirror inspect: {missing}: not a folder (a recording is a folder with a manifest.csv)\n"
    )


@pytest.fixture
def broken_presets(monkeypatch):
    def boom(args):
        raise RuntimeError("something inside broke")

    monkeypatch.setattr(models, "cmd_presets", boom)
    return cli


def test_an_internal_error_is_one_line_and_exit_1(broken_presets, capsys, monkeypatch):
    monkeypatch.delenv("MIRROR_TRACEBACK", raising=False)
    assert broken_presets.main(["presets"]) == 1
    assert (
        capsys.readouterr().err == "mirror presets: error: RuntimeError: something inside broke\n"
    )


@pytest.mark.parametrize("asked", ["flag", "environment"])
def test_the_traceback_comes_only_when_asked_for(broken_presets, capsys, monkeypatch, asked):
    monkeypatch.delenv("MIRROR_TRACEBACK", raising=False)
    if asked == "environment":
        monkeypatch.setenv("MIRROR_TRACEBACK", "1")
    argv = ["--traceback", "presets"] if asked == "flag" else ["presets"]
    assert broken_presets.main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):\n")
    assert err.endswith("mirror presets: error: RuntimeError: something inside broke\n")
    assert 'in boom\n    raise RuntimeError("something inside broke")' in err
