"""Every command refuses bad input before any work: exit 2, one line naming
the file or option and the rule, nothing written, no feature extracted and
no fit started."""

import shutil

import jax
import pytest

from mirror_neurons.data.hand import INCLINATION_CHANNELS
from mirror_neurons.data.recording import SELF_OBSERVATION, load_recording
from mirror_neurons.inference import dataset
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.store import save_model
from mirror_neurons.reports.cli import main

QUICK = ("--preset", "study", "--set", "svi_steps=50", "--set", "n_draws=4", "--set", "window=4")


@pytest.fixture
def no_work(monkeypatch):
    """Fails the test if a frame's features are extracted or a fit's
    inference begins (the fit itself refuses its inputs first)."""

    def forbidden(*args, **kwargs):
        raise AssertionError("work was started before the refusal")

    monkeypatch.setattr(dataset, "raw_features", forbidden)
    for runner in ("fit_svi", "fit_nuts", "fit_classical"):
        monkeypatch.setattr(f"mirror_neurons.inference.fit.{runner}", forbidden)
    monkeypatch.setattr("mirror_neurons.reports.studies.reproduce.reproduce", forbidden)
    monkeypatch.setattr("mirror_neurons.data.simulate.simulate", forbidden)


@pytest.fixture(scope="module")
def model(tiny_recording, tmp_path_factory):
    fitted = fit(
        load_recording(tiny_recording),
        key=jax.random.PRNGKey(0),
        preset="study",
        overrides={"svi_steps": 50, "n_draws": 4, "window": 4, "viewpoints": ("v0",)},
        progress=False,
    )
    return save_model(fitted, tmp_path_factory.mktemp("model") / "m")


def _refused(capsys, argv, message, out=None):
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err == f"mirror {argv[0]}: {message}\n"
    if out is not None:
        assert not out.exists(), f"{out} was written"


def test_fit_into_an_existing_folder_is_refused_before_the_recording_is_read(
    tiny_recording, tmp_path, capsys, no_work, monkeypatch
):
    out = tmp_path / "m"
    out.mkdir()
    (out / "keep").write_text("mine")
    monkeypatch.setattr(
        "mirror_neurons.data.recording.load_recording",
        lambda *a, **k: pytest.fail("the recording was read"),
    )
    _refused(capsys, ["fit", tiny_recording, "--out", out],
             f"{out}: already exists (give --force to replace it)")  # fmt: skip
    assert [p.name for p in out.iterdir()] == ["keep"] and (out / "keep").read_text() == "mine"


def test_fit_refuses_unknown_viewpoints_naming_the_known_ones(
    tiny_recording, tmp_path, capsys, no_work
):
    known = sorted({s.viewpoint for s in load_recording(tiny_recording).sequences})
    out = tmp_path / "m"
    _refused(capsys, ["fit", tiny_recording, "--out", out, "--viewpoints", "v0,v9"],
             f"{tiny_recording}: no viewpoint v9 in the recording (its viewpoints: "
             f"{', '.join(known)})", out)  # fmt: skip
    _refused(capsys, ["fit", tiny_recording, "--out", out, "--viewpoints", ","],
             "--viewpoints needs at least one viewpoint id, e.g. v0,v1", out)  # fmt: skip


def test_fit_refuses_bad_settings_in_the_command_lines_words(
    tiny_recording, tmp_path, capsys, no_work
):
    out = tmp_path / "m"
    rec = tiny_recording
    _refused(capsys, ["fit", rec, "--out", out, "--set", "map_layers=0"],
             "preset 'best' with --set map_layers=0: map_layers must be positive widths, "
             "not (0,)", out)  # fmt: skip
    _refused(capsys, ["fit", rec, "--out", out, "--preset", "nope"],
             "unknown preset 'nope'; the presets are study, study-visual, best-pca, best, "
             "peer-landmarks, mirror-landmarks",
             out)  # fmt: skip
    _refused(capsys, ["fit", rec, "--out", out, "--set", "svi_steps=many"],
             "setting 'svi_steps' needs int, not 'many'", out)  # fmt: skip
    _refused(capsys, ["fit", rec, "--out", out, "--set", "inference=mcmc"],
             "preset 'best' with --set inference=mcmc: inference must be svi, nuts or "
             "classical, not 'mcmc'", out)  # fmt: skip
    _refused(capsys, ["fit", rec, "--out", out, "--set", "svi_steps"],
             "--set takes KEY=VALUE, not 'svi_steps'", out)  # fmt: skip


def test_fit_refuses_a_glove_without_the_columns_its_preset_reads(
    tiny_recording, tmp_path, capsys, no_work
):
    bare = shutil.copytree(tiny_recording, tmp_path / "bare")
    for motor in (bare / "motor").glob("*.csv"):
        rows = [line.split(",")[:-3] for line in motor.read_text().splitlines()]
        motor.write_text("\n".join(",".join(r) for r in rows) + "\n")
    first = load_recording(bare).select(role=SELF_OBSERVATION)[0].motor
    out = tmp_path / "m"
    _refused(capsys, ["fit", bare, "--out", out, *QUICK, "--set", "inclination=on"],
             f"{first}: motor file lacks column(s) {', '.join(INCLINATION_CHANNELS)}, which a "
             "fit of the hand's inclination reads (inclination on; if-present falls back)",
             out)  # fmt: skip


def _malformed(tiny_recording, tmp_path):
    """The tiny recording with one frames folder gone."""
    bad = shutil.copytree(tiny_recording, tmp_path / "bad")
    seq = load_recording(bad).sequences[0]  # the manifest's first row after the header
    shutil.rmtree(seq.frames)
    rel = seq.frames.relative_to(bad)
    return bad, f"{bad / 'manifest.csv'}: row 1: frames path '{rel}' does not exist"


def test_a_malformed_recording_is_refused_by_every_command_that_reads_one(
    tiny_recording, model, tmp_path, capsys, no_work
):
    bad, message = _malformed(tiny_recording, tmp_path)
    out = tmp_path / "m"
    _refused(capsys, ["fit", bad, "--out", out, *QUICK], message, out)
    _refused(capsys, ["recognize", model, bad], message)
    _refused(capsys, ["evaluate", model, bad], message)
    _refused(capsys, ["inspect", bad], message)


def test_evaluate_refuses_viewpoints_with_nothing_to_score(tiny_recording, model, capsys):
    _refused(capsys, ["evaluate", model, tiny_recording, "--viewpoints", "v9"],
             f"{tiny_recording}: no labelled sequences to evaluate in viewpoints v9")  # fmt: skip


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--trials", "0"], "--trials must be >= 1, not 0"),
        (["--frames", "1"], "--frames must be >= 2, not 1"),
        (["--babble", "-1"], "--babble must be >= 0, not -1"),
        (["--preshape-molding", "1.5"], "--preshape-molding must be in [0, 1], not 1.5"),
    ],
)
def test_simulate_refuses_an_empty_or_frozen_design(tmp_path, capsys, no_work, argv, message):
    out = tmp_path / "rec"
    _refused(capsys, ["simulate", out, *argv], message, out)


def test_reproduce_refuses_no_seeds(tmp_path, capsys, no_work):
    out = tmp_path / "run"
    _refused(
        capsys, ["reproduce", "--out", out, "--seeds", "0"], "--seeds must be >= 1, not 0", out
    )


def test_reproduce_takes_repeats_as_the_old_spelling_of_seeds(tmp_path, capsys, no_work):
    out = tmp_path / "run"
    assert main(["reproduce", "--out", str(out), "--repeats", "0"]) == 2
    assert capsys.readouterr().err == (
        "mirror reproduce: --repeats is deprecated: use --seeds\n"
        "mirror reproduce: --seeds must be >= 1, not 0\n"
    )
    assert not out.exists()
