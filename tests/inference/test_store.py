"""A model folder cannot be edited unnoticed: every file of it, against every
edit (a changed value, a truncation, the same file from another model), is
refused on loading with the file named."""

import hashlib
import json
import shutil

import jax
import numpy as np
import pytest

from mirror_neurons.data.encoder import EncoderConfig
from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.store import ModelFileError, _canonical, load_model, save_model

QUICK = {"svi_steps": 50, "n_draws": 4, "n_components": 2, "window": 4}
TINY_ENCODER = EncoderConfig(channels=(4, 8, 8), hidden=16, epochs=1, batch=8)


def _fit(recording, viewpoints, seed, **more):
    overrides = QUICK | {"viewpoints": viewpoints} | more
    return fit(
        recording, key=jax.random.PRNGKey(seed), preset="study", overrides=overrides, progress=False
    )


@pytest.fixture(scope="module")
def folders(tiny_recording, tmp_path_factory):
    """Two models of each kind of feature pipeline (PCA, learned), saved."""
    rec = load_recording(tiny_recording)
    root = tmp_path_factory.mktemp("models")
    learned = {"learned_features": True, "encoder": TINY_ENCODER}
    return {
        ("pca", 0): save_model(_fit(rec, ("v0",), 0), root / "pca0"),
        ("pca", 1): save_model(_fit(rec, ("v0", "v1"), 1), root / "pca1"),
        ("learned", 0): save_model(_fit(rec, ("v0",), 0, **learned), root / "learned0"),
        ("learned", 1): save_model(_fit(rec, ("v0", "v1"), 1, **learned), root / "learned1"),
    }


FILES = {
    "pca": ("model.json", "posterior.nc", "features/features.json", "features/pca.npz"),
    "learned": ("model.json", "posterior.nc", "features/features.json", "features/encoder.npz"),
}


def _changed_value(path):
    """One value changed: a number in JSON (its text otherwise the same), a
    byte in the middle of a binary file."""
    if path.suffix == ".json":
        text = path.read_text()
        meta = json.loads(text)
        if "whiten" in meta:  # model.json: shift the whitening means (what a user might try)
            meta["whiten"]["mean"][0] += 5.0
        else:  # the feature pipeline's description
            meta["segmentation"]["min_area"] += 1
        path.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
        return
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _truncated(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("kind", ["pca", "learned"])
@pytest.mark.parametrize("edit", ["changed value", "truncated", "from another model"])
def test_every_file_against_every_edit_is_refused_naming_it(folders, kind, edit, tmp_path):
    original = folders[(kind, 0)]
    assert load_model(original).config.vision.learned_features == (kind == "learned")
    for name in FILES[kind]:
        folder = shutil.copytree(original, tmp_path / name.replace("/", "_"))
        target = folder / name
        if edit == "changed value":
            _changed_value(target)
        elif edit == "truncated":
            _truncated(target)
        else:
            other = folders[(kind, 1)] / name
            if other.read_bytes() == target.read_bytes():
                # Two learned pipelines of one segmentation describe themselves
                # alike: the same bytes are no edit (their encoder.npz differ).
                assert (kind, name) == ("learned", "features/features.json")
                continue
            shutil.copyfile(other, target)
        assert target.read_bytes() != (original / name).read_bytes(), (name, edit)
        with pytest.raises(ModelFileError) as err:
            load_model(folder)
        assert str(target) in str(err.value), (name, edit, str(err.value))


def test_a_refused_model_json_says_what_rule_it_broke(folders, tmp_path):
    folder = shutil.copytree(folders[("pca", 0)], tmp_path / "m")
    meta_path = folder / "model.json"
    meta = json.loads(meta_path.read_text())
    meta["whiten"]["mean"][0] += 5.0
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError) as err:
        load_model(folder)
    assert str(err.value) == f"{meta_path}: changed since the model was written (digest differs)"
    _truncated(meta_path)
    with pytest.raises(ModelFileError, match=r"model.json: not valid JSON"):
        load_model(folder)
    # Another model's model.json is genuine, but describes other files.
    shutil.copyfile(folders[("pca", 1)] / "model.json", meta_path)
    with pytest.raises(ModelFileError) as err:
        load_model(folder)
    assert str(err.value) == (
        f"{folder / 'posterior.nc'}: changed since the model was written "
        f"(its SHA-256 is not the one {meta_path} records)"
    )


def test_the_digest_covers_model_json_in_canonical_form(folders, tmp_path):
    """Reformatting model.json (whitespace, key order) changes no byte that
    matters; the digest is of its canonical form without the digest."""
    folder = shutil.copytree(folders[("pca", 0)], tmp_path / "m")
    meta = json.loads((folder / "model.json").read_text())
    assert meta["digest"] == hashlib.sha256(_canonical(meta)).hexdigest()
    (folder / "model.json").write_text(json.dumps(meta, indent=4))
    a, b = load_model(folders[("pca", 0)]), load_model(folder)
    np.testing.assert_array_equal(a.whiten.mean, b.whiten.mean)
    assert a.origin == b.origin == {"preset": "study", "overrides": json.loads(
        json.dumps(QUICK | {"viewpoints": ["v0"]}))}  # fmt: skip
