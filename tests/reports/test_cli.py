"""Every command-line entry point runs once with tiny settings."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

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
            "--self-both-grips",
            "--json",
        ]
    )
    assert code == 0
    sim = json.loads(capsys.readouterr().out)
    truth = json.loads((out / "truth" / "truth.json").read_text())
    assert truth["config"]["self_both_grips"] is True
    tucks = [t["tuck"] for t in truth["trials"] if t["kind"] != "demo"]
    assert tucks in ([True, False], [False, True])
    assert sim["n_sequences"] == 6 * 3 * 2 + 2
    assert main(["inspect", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["valid"] is True
    assert info["by_role"] == {"demonstration": 36, "own": 2}  # the learner handles both objects
    assert info["n_frames"] == sim["n_frames"]


def test_simulate_refuses_a_molding_outside_0_1_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "rec"
    assert main(["simulate", str(out), "--preshape-molding", "1.5"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "mirror simulate: --preshape-molding must be in [0, 1], not 1.5"
    assert not out.exists()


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


def test_fit_refuses_a_concentration_that_is_not_positive(tiny_recording, tmp_path, capsys):
    out = tmp_path / "m"
    args = ["fit", str(tiny_recording), "--out", str(out), "--set", "affordance_concentration=0"]
    assert main(args) == 2
    assert capsys.readouterr().err.strip() == (
        "mirror fit: preset 'best' with --set affordance_concentration=0.0: "
        "affordance_concentration must be positive, not 0.0 (leave it unset to learn it)"
    )
    assert not out.exists()


def test_contact_sheet(tmp_path, capsys):
    assert main(["contact-sheet", str(tmp_path / "sheet.png")]) == 0
    img = cv2.imread(str(tmp_path / "sheet.png"))
    assert img.shape == (2 * 128 * 5, 2 * 128 * 6, 3)  # 4 grasp rows + babbling, 6 views


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (10 min 36 s on 18 December 2026 with it; this test about 32 s of a core).
@pytest.mark.slow
def test_bench_small_runs(capsys):
    assert main(["bench", "--skip-simulate", "--skip-model", "--frames", "64", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["features"]["frames"] == 64
    assert res["features"]["decode_fps"] > 0
    # the simulator and its reference painter made the same pixels of 12 trials
    assert res["simulator"]["same_pixels"] is True and res["simulator"]["trials"] == 12


def test_map_transfer_table(tiny_recording, capsys):
    from mirror_neurons.reports.studies.map_transfer import main as transfer_main

    assert transfer_main([str(tiny_recording), "--window", "4"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| train | test | linear (ridge) | MLP 128-64 |")
    assert lines[0].endswith("| box grasp accuracy (MLP map) |")
    assert len(lines) == 2 + 7  # header, rule, the glove and six maps
    glove = lines[2].strip("|").split("|")
    assert [float(c) for c in glove[2:4]] == [0.0, 0.0]  # no map, no error
    for line in lines[3:]:
        cells = line.strip("|").split("|")[2:]
        assert all(float(c) > 0 for c in cells[:3])
        assert cells[3].strip() == "–" or 0.0 <= float(cells[3]) <= 1.0
    # With the inclination: one more column, its error; RMSE still over the fingers.
    assert transfer_main([str(tiny_recording), "--window", "4", "--inclination"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "| MLP 128-64 | inclination RMSE (MLP) | spread (predict the mean) |" in lines[0]
    assert [float(c) for c in lines[2].strip("|").split("|")[2:5]] == [0.0, 0.0, 0.0]
    assert all(float(line.strip("|").split("|")[4]) > 0 for line in lines[3:])


def test_map_transfer_classifier_decides_by_the_nearer_grasp():
    from mirror_neurons.reports.studies.map_transfer import Frames, grasp_accuracy

    rng = np.random.default_rng(0)

    def frames(n_seq, per_seq, flip=False):
        grasp = np.repeat(np.arange(n_seq) % 2, per_seq)
        m = rng.normal(0.0, 1.0, (len(grasp), 3)) + 6.0 * grasp[:, None]
        names = np.array(["power", "precision"])
        labels = names[1 - grasp] if flip else names[grasp]
        return Frames(m, m, np.full(len(grasp), "v0"), np.zeros(len(grasp), int),
                      np.repeat(np.arange(n_seq), per_seq), labels,
                      np.full(len(grasp), "box"))  # fmt: skip

    ref, test = frames(10, 8), frames(12, 8)
    zero = np.zeros(3)
    assert grasp_accuracy(ref, test, test.m, zero) == 1.0
    assert grasp_accuracy(ref, frames(12, 8, flip=True), test.m, zero) == 0.0
    # A map error as large as the gap between the grasps makes it a coin toss.
    noisy = test.m + rng.normal(0.0, 30.0, test.m.shape)
    assert 0.2 < grasp_accuracy(ref, test, noisy, np.full(3, 900.0)) < 0.8
    assert grasp_accuracy(ref, test, test.m, zero, obj="small_sphere") is None
