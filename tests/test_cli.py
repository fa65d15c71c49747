"""Every command-line entry point runs once with tiny settings."""

import json
import subprocess
import sys

import cv2

from mirror_neurons.reports.cli import main


def test_simulate_then_inspect_json(tmp_path, capsys):
    out = tmp_path / "rec"
    code = main(
        [
            "simulate",
            str(out),
            "--seed",
            "5",
            "--trials",
            "1",
            "--babble",
            "2",
            "--frames",
            "3",
            "--workers",
            "1",
            "--json",
        ]
    )
    assert code == 0
    sim = json.loads(capsys.readouterr().out)
    assert sim["n_sequences"] == 6 * 3 * 2 + 2
    assert main(["inspect", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["valid"] is True
    assert info["by_role"] == {"demonstration": 36, "self": 2}
    assert info["n_frames"] == sim["n_frames"]


def test_inspect_exit_2_names_file_row_and_rule(tiny_recording, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(tiny_recording, bad)
    lines = (bad / "manifest.csv").read_text().splitlines()
    lines[3] = lines[2]  # row 3 duplicates row 2
    (bad / "manifest.csv").write_text("\n".join(lines) + "\n")
    proc = subprocess.run(
        [sys.executable, "-m", "mirror_neurons.reports.cli", "inspect", str(bad)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.strip().endswith("duplicates row 2")
    assert f"{bad}/manifest.csv: row 3: sequence '" in proc.stderr


def test_simulate_refuses_existing_output(tiny_recording, capsys):
    assert main(["simulate", str(tiny_recording), "--trials", "1"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_contact_sheet(tmp_path, capsys):
    assert main(["contact-sheet", str(tmp_path / "sheet.png")]) == 0
    img = cv2.imread(str(tmp_path / "sheet.png"))
    assert img.shape == (2 * 128 * 5, 2 * 128 * 6, 3)  # 4 grasp rows + babbling, 6 views


def test_bench_small_runs(capsys):
    assert main(["bench", "--skip-simulate", "--skip-model", "--frames", "64", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["features"]["frames"] == 64
    assert res["features"]["decode_fps"] > 0


def test_map_transfer_table(tiny_recording, capsys):
    from mirror_neurons.reports.map_transfer import main as transfer_main

    assert transfer_main([str(tiny_recording), "--window", "4"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| train | test | linear (ridge) | MLP 128-64 |")
    assert len(lines) == 2 + 4  # header, rule, four experiments
    assert all(float(c) > 0 for c in lines[2].strip("|").split("|")[2:])
