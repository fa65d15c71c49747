"""`mirror fit`, `recognize` and `evaluate` end to end on the tiny recording: the JSON is the
library's, the tables their own rows', the options reach the model folder and come back."""

import json
import shutil

import numpy as np
import pytest
from fits import recount_evaluation

from mirror_neurons.data.hand import FLEXION_JOINTS, INCLINATION_CHANNELS
from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.dependence import INDEPENDENT
from mirror_neurons.inference.evaluate import evaluate
from mirror_neurons.inference.fitted import map_noise
from mirror_neurons.inference.metrics import calibrated_ece
from mirror_neurons.inference.sequences import dependence_of, recognize_sequences
from mirror_neurons.inference.store import load_model
from mirror_neurons.reports.cli import main


def test_cli_fit_recognize_evaluate(tiny_recording, tmp_path, capsys):
    model = tmp_path / "model"
    args = [
        "fit",
        str(tiny_recording),
        "--out",
        str(model),
        "--viewpoints",
        "v0",
        "--preset",
        "study",
        *("--set", "svi_steps=200", "--set", "n_draws=10", "--set", "n_pca=5"),
        *("--set", "n_components=2", "--set", "window=4", "--set", "use_demo_glove=true"),
        "--json",
    ]
    assert main(args) == 0
    fitted = json.loads(capsys.readouterr().out)
    assert fitted["labels"]["grasps"] == ["power", "precision"]
    assert load_model(model).config.use_demo_glove
    assert main(["recognize", str(model), str(tiny_recording), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    seqs = list(load_recording(tiny_recording).sequences)
    library = recognize_sequences(load_model(model), seqs)
    assert [r["sequence"] for r in printed["sequences"]] == [s.sequence for s in seqs]
    for i, r in enumerate(printed["sequences"]):
        assert r["decision"] == printed["grasps"][library.decision[i]]
        assert r["uncertain"] == bool(library.uncertain[i])
        for k, g in enumerate(printed["grasps"]):
            assert r["probability"][g] == {
                "mean": float(library.mean[i, k]),
                "lower": float(library.lower[i, k]),
                "upper": float(library.upper[i, k]),
            }
    assert (
        main(["evaluate", str(model), str(tiny_recording), "--viewpoints", "v1,v2", "--json"]) == 0
    )
    ev = json.loads(capsys.readouterr().out)
    # The command's numbers are the library's, and its tables its own rows'.
    rec = load_recording(tiny_recording)
    library = evaluate(load_model(model), rec, viewpoints=("v1", "v2"))
    assert ev == json.loads(json.dumps(dict(library)))
    assert set(ev["per_viewpoint"]) == {"v1", "v2"}
    recount_evaluation(ev, {s.sequence: s.object for s in rec.sequences})
    assert main(["evaluate", str(model), str(tiny_recording), "--viewpoints", "v9"]) == 2
    assert "no labelled sequences" in capsys.readouterr().err
    assert main(["recognize", str(tmp_path), str(tiny_recording)]) == 2
    assert "model.json: missing" in capsys.readouterr().err


def test_cli_fits_the_shared_map_on_our_features_and_reloads_it(tiny_recording, tmp_path, capsys):
    model = tmp_path / "shared"
    args = ["fit", str(tiny_recording), "--out", str(model), "--viewpoints", "v0",
            "--preset", "study", "--set", "svi_steps=100", "--set", "n_draws=8",
            "--set", "n_pca=5", "--set", "n_components=2", "--set", "window=4",
            "--set", "map_layers=8,4", "--set", "self_batch=16", "--set", "evidence=naive",
            "--set", "segmentation.upright=true", "--set", "segmentation.descriptors=true",
            "--json"]  # fmt: skip
    assert main(args) == 0
    capsys.readouterr()
    loaded = load_model(model)
    assert loaded.config.map_layers == (8, 4) and loaded.model_config.map_layers == (8, 4)
    # Our features come back with the model: recognition sees what the fit saw.
    seg = loaded.pipeline.segmentation
    assert seg.upright and seg.descriptors and loaded.config.segmentation == seg
    assert loaded.pipeline.pca.scale.shape == (32 * 32 + 17,)
    assert loaded.config.evidence == "naive" and dependence_of(loaded) == INDEPENDENT
    kept = {"frame_correlation", "effective_dims", "dims", "trial_correlation", "lag_correlation",
            "temper"}  # fmt: skip
    assert set(loaded.diagnostics["evidence"]) == kept
    assert loaded.diagnostics["evidence"]["temper"] == 1.0  # recognition.temper off
    assert loaded.draws["map2_w"].shape[-2:] == (4, 15)
    assert main(["evaluate", str(model), str(tiny_recording), "--viewpoints", "v1", "--json"]) == 0
    scored = json.loads(capsys.readouterr().out)
    recount_evaluation(
        scored, {s.sequence: s.object for s in load_recording(tiny_recording).sequences}
    )
    # The decisions not flagged uncertain, counted apart.
    sure = [q["decision"] == q["truth"] for q in scored["sequences"] if not q["uncertain"]]
    assert scored["sure"]["n_sequences"] == len(sure) == scored["n_sequences"] - scored["uncertain"]
    assert scored["sure"]["accuracy"] == (pytest.approx(np.mean(sure)) if sure else None)
    # Beside the ECE, what a calibrated model would score with these probabilities.
    noise = calibrated_ece([q["p_decision"] for q in scored["sequences"]], np.random.default_rng(0))
    assert scored["ece_calibrated"] == {
        "mean": pytest.approx(noise.mean(), abs=1e-12),
        "p95": pytest.approx(np.quantile(noise, 0.95), abs=1e-12),
    }
    assert main(["evaluate", str(model), str(tiny_recording), "--viewpoints", "v1"]) == 0
    human = capsys.readouterr().out
    assert human.startswith(f"accuracy {scored['accuracy']:.3f} on {scored['n_sequences']} ")
    if sure:
        assert f"  sure of {len(sure)} decisions, right on {np.mean(sure):.3f} of them\n" in human
    assert (
        f"  a calibrated model's ECE on as many sequences: {noise.mean():.3f} "
        f"(95 % of the time up to {np.quantile(noise, 0.95):.3f})\n" in human
    )
    bad = ["fit", str(tiny_recording), "--out", str(tmp_path / "x"), "--set", "map_layers=8,x"]
    assert main(bad) == 2
    assert capsys.readouterr().err == (
        "mirror fit: setting 'map_layers' needs tuple of int, not '8,x'\n"
    )
    bad = ["fit", str(tiny_recording), "--out", str(tmp_path / "x"), "--preset", "study",
           "--set", "heteroscedastic=true", "--set", "shared_offset=true"]  # fmt: skip
    assert main(bad) == 2
    assert capsys.readouterr().err == (
        "mirror fit: preset 'study' with --set heteroscedastic=true --set shared_offset=true: "
        "a frame-dependent map noise (heteroscedastic) needs no shared offset (shared_offset)\n"
    )
    bad = ["fit", str(tiny_recording), "--out", str(tmp_path / "x"), "--set", "lr_decay=0"]
    assert main(bad) == 2
    assert capsys.readouterr().err == (
        "mirror fit: preset 'best' with --set lr_decay=0.0: lr_decay must be in (0, 1], not 0.0\n"
    )
    assert not (tmp_path / "x").exists()


def test_cli_fits_the_hands_inclination_with_its_fingers(tiny_recording, tmp_path, capsys):
    model = tmp_path / "incl"
    args = ["fit", str(tiny_recording), "--out", str(model), "--viewpoints", "v0",
            "--preset", "study", "--set", "svi_steps=100", "--set", "n_draws=8",
            "--set", "n_pca=5", "--set", "n_components=2", "--set", "window=4",
            "--set", "self_batch=16", "--set", "inclination=on", "--set", "heteroscedastic=true",
            "--set", "lr_decay=0.1", "--json"]  # fmt: skip
    assert main(args) == 0
    map_train = json.loads(capsys.readouterr().out)["diagnostics"]["map_train"]
    assert len(map_train["per_joint_rmse_deg"]) == 18
    assert {"rmse_deg", "inclination_rmse_deg", "inclination_sd_deg"} <= set(map_train)
    loaded = load_model(model)
    assert loaded.config.motor_channels == FLEXION_JOINTS + INCLINATION_CHANNELS
    assert loaded.config.lr_decay == 0.1
    assert loaded.model_config.n_dims == 18 and loaded.motor.mean.shape == (18,)
    assert loaded.draws["noise"].shape[-1] == 18 and loaded.draws["loc"].shape[-1] == 18
    # The map's noise depends on the frame: one weight per visual feature and channel.
    assert loaded.model_config.heteroscedastic and loaded.draws["noise_w"].shape[-2:] == (5, 18)
    assert main(["evaluate", str(model), str(tiny_recording), "--viewpoints", "v1", "--json"]) == 0
    map_error = json.loads(capsys.readouterr().out)["map_error"]
    assert "inclination_rmse_deg" in map_error
    # What the model says its error is, frame by frame: its noise in degrees.
    assert map_error["noise_per_frame_from_end"].keys() == map_error["per_frame_from_end"].keys()
    v = np.random.default_rng(0).normal(size=(6, 5))
    d = loaded.flat_draws()
    sd = d["noise"][:50, None] * np.exp(
        2.0 * np.tanh(np.einsum("nd,sdj->snj", v, d["noise_w"][:50]) / 2)
    )
    np.testing.assert_allclose(
        map_noise(loaded, v), np.sqrt((sd**2).mean(0)) * loaded.motor.sd, rtol=1e-4
    )

    # A recording whose glove files lack the inclination is refused, naming the file.
    bare = tmp_path / "bare"
    shutil.copytree(tiny_recording, bare)
    for motor in (bare / "motor").glob("*.csv"):
        rows = [line.split(",")[:-3] for line in motor.read_text().splitlines()]
        motor.write_text("\n".join(",".join(r) for r in rows) + "\n")
    args[1], args[3] = str(bare), str(tmp_path / "never")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"{bare / 'motor'}/" in err
    assert f".csv: motor file lacks column(s) {', '.join(INCLINATION_CHANNELS)}" in err
    assert not (tmp_path / "never").exists()
    # Evaluating on it still scores the decisions and the fingers.
    assert main(["evaluate", str(model), str(bare), "--viewpoints", "v1", "--json"]) == 0
    map_error = json.loads(capsys.readouterr().out)["map_error"]
    assert map_error["rmse_deg"] > 0 and "inclination_rmse_deg" not in map_error
