"""Features learned from self-observation (`data.encoder`) and fits that use them."""

import json
import shutil
from dataclasses import replace

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mirror_neurons.data.encoder import ConvEncoder, EncoderConfig, fit_encoder, warp
from mirror_neurons.data.features import FeaturePipeline, SegmentationConfig
from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.sequences import recognize_sequences
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.inference.store import ModelFileError, load_model, save_model
from mirror_neurons.reports.cli import main

SMALL = EncoderConfig(channels=(8, 16, 16), hidden=32, epochs=12, batch=32)


def _bars(rng, n):
    """32 x 32 crops of a bright bar of known length and orientation, with
    pixel noise -> (crops (n, 1024), targets (n, 3): length, cos 2a, sin 2a)."""
    length = rng.uniform(8, 26, n)
    angle = rng.uniform(0, np.pi, n)
    crops = np.zeros((n, 32, 32), np.float32)
    for i in range(n):
        dx, dy = 0.5 * length[i] * np.cos(angle[i]), 0.5 * length[i] * np.sin(angle[i])
        centre = rng.uniform(13, 19, 2)
        a = (int(round(centre[0] - dx)), int(round(centre[1] - dy)))
        b = (int(round(centre[0] + dx)), int(round(centre[1] + dy)))
        cv2.line(crops[i], a, b, 1.0, thickness=3)
    crops += rng.normal(0, 0.05, crops.shape).astype(np.float32) * (crops > 0)
    targets = np.stack([length, np.cos(2 * angle), np.sin(2 * angle)], axis=1)
    return crops.reshape(n, -1), targets


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (10 min 36 s on 18 December 2026 with it; this test about 34 s of a core).
@pytest.mark.slow
def test_encoder_learns_a_planted_reading_and_nothing_from_noise():
    rng = np.random.default_rng(0)
    x, y = _bars(rng, 1600)
    xt, yt = _bars(rng, 400)
    mean, sd = y.mean(0), y.std(0)
    enc = fit_encoder(x, (y - mean) / sd, 32, SMALL, key=jax.random.PRNGKey(0))
    err = np.sqrt(((enc(xt) - (yt - mean) / sd) ** 2).mean(0))
    # Standardised units: always predicting the mean scores 1.
    assert (err < 0.3).all(), err
    # Targets unrelated to the crops: nothing generalises.
    shuffled = rng.permutation(len(y))
    noise = fit_encoder(x, ((y - mean) / sd)[shuffled], 32, SMALL, key=jax.random.PRNGKey(0))
    err_noise = np.sqrt(((noise(xt) - (yt - mean) / sd) ** 2).mean(0))
    assert (err_noise > 0.9).all(), err_noise


def test_encoder_is_reproducible_and_round_trips_without_pickle(tmp_path):
    rng = np.random.default_rng(1)
    x, y = _bars(rng, 256)
    y = (y - y.mean(0)) / y.std(0)
    cfg = EncoderConfig(channels=(4, 8, 8), hidden=16, epochs=2, batch=32)
    a = fit_encoder(x, y, 32, cfg, key=jax.random.PRNGKey(3))
    b = fit_encoder(x, y, 32, cfg, key=jax.random.PRNGKey(3))
    c = fit_encoder(x, y, 32, cfg, key=jax.random.PRNGKey(4))
    for k in a.params:
        np.testing.assert_array_equal(a.params[k], b.params[k])
    assert not np.array_equal(a.params["out"], c.params["out"])
    # Outputs do not depend on how the frames are chunked (the last chunk is padded).
    np.testing.assert_allclose(a(x, chunk=100), a(x, chunk=256), rtol=1e-5, atol=1e-6)
    # ... nor on how far a short call is padded (5 frames: to 16; 40: to 64).
    np.testing.assert_allclose(a(x[:5]), a(x)[:5], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a(x[:40]), a(x)[:40], rtol=1e-5, atol=1e-6)
    a.save(tmp_path / "enc.npz")
    loaded = ConvEncoder.load(tmp_path / "enc.npz")
    assert loaded.config == cfg and loaded.crop_size == 32
    np.testing.assert_array_equal(loaded(x), a(x))
    params = dict(a.params)
    del params["dense"]
    ConvEncoder(cfg, 32, params).save(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=r"bad.npz: parameters .* expected"):
        ConvEncoder.load(tmp_path / "bad.npz")


def test_encoder_refuses_bad_input():
    x = np.zeros((64, 1024), np.float32)
    y = np.zeros((64, 2))
    with pytest.raises(ValueError, match=r"64 crops and 64 targets; at least one batch \(128\)"):
        fit_encoder(x, y, 32, key=jax.random.PRNGKey(0))
    x[3, 5] = np.nan
    with pytest.raises(ValueError, match=r"crops or targets hold NaN"):
        fit_encoder(x, y, 32, SMALL, key=jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"dropout must be in \[0, 1\), not 1.0"):
        EncoderConfig(dropout=1.0)
    with pytest.raises(ValueError, match=r"rotation must be in \[0, 180\] degrees, not -5.0"):
        EncoderConfig(rotation=-5.0)
    with pytest.raises(ValueError, match=r"zoom must be in \[0, 1\), not 1.0"):
        EncoderConfig(zoom=1.0)


@pytest.mark.parametrize(
    ("degrees", "scale"), [(0.0, 1.0), (90.0, 1.0), (17.0, 1.1), (-30.0, 0.85)]
)
def test_the_augmenting_warp_is_scipys_affine_transform(degrees, scale):
    from scipy import ndimage

    rng = np.random.default_rng(5)
    img = np.zeros((32, 32))
    img[6:26, 6:26] = rng.uniform(0.2, 1.5, (20, 20))  # a zero margin: no edge conventions
    a = np.deg2rad(degrees)
    m = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]) / scale
    c = np.full(2, 15.5)
    ref = ndimage.affine_transform(img, m, offset=c - m @ c, order=1, mode="constant")
    got = warp(jnp.asarray(img[None], jnp.float32), jnp.asarray([a]), jnp.asarray([scale]))[0]
    np.testing.assert_allclose(np.asarray(got), ref, atol=1e-5)
    if degrees == 90.0:  # a quarter turn moves pixels exactly
        np.testing.assert_allclose(np.asarray(got), np.rot90(img), atol=1e-5)


def test_augmenting_rotation_and_zoom_change_the_training_and_only_when_asked():
    rng = np.random.default_rng(6)
    crops, targets = _bars(rng, 64)
    base = EncoderConfig(channels=(4, 8, 8), hidden=16, epochs=1, batch=32)
    key = jax.random.PRNGKey(1)
    plain = fit_encoder(crops, targets, 32, base, key=key).params
    again = fit_encoder(crops, targets, 32, base, key=key).params
    turned = fit_encoder(crops, targets, 32, replace(base, rotation=20.0), key=key).params
    zoomed = fit_encoder(crops, targets, 32, replace(base, zoom=0.2), key=key).params
    for k in plain:
        np.testing.assert_array_equal(plain[k], again[k])
    assert any(not np.array_equal(plain[k], turned[k]) for k in plain)
    assert any(not np.array_equal(plain[k], zoomed[k]) for k in plain)


QUICK = dict(svi_steps=200, n_draws=20, n_components=2, window=4)
TINY_ENCODER = EncoderConfig(channels=(4, 8, 8), hidden=16, epochs=2, batch=8)


@pytest.fixture(scope="module")
def fitted_learned(tiny_recording):
    config = FitConfig().replace(
        **QUICK, viewpoints=("v0", "v1"), learned_features=True, encoder=TINY_ENCODER
    )
    return fit(load_recording(tiny_recording), config, key=jax.random.PRNGKey(0), progress=False)


def test_a_fit_on_learned_features_reads_one_feature_per_motor_channel(
    fitted_learned, tiny_recording, tmp_path
):
    fitted = fitted_learned
    assert fitted.pipeline.pca is None
    assert (
        fitted.pipeline.n_features
        == fitted.model_config.n_inputs
        == fitted.model_config.n_dims
        == 15
    )
    # The map's inputs are whitened over the self-observation frames.
    assert fitted.whiten.mean.shape == (15,) and (fitted.whiten.sd > 0).all()
    path = save_model(fitted, tmp_path / "m")
    assert (path / "features" / "encoder.npz").is_file()
    assert not (path / "features" / "pca.npz").exists()
    assert json.loads((path / "features" / "features.json").read_text())["kind"] == "encoder"
    loaded = load_model(path)
    seqs = load_recording(tiny_recording).select(role="demonstration", viewpoints={"v2"})
    a, b = recognize_sequences(fitted, seqs), recognize_sequences(loaded, seqs)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-5)
    broken = shutil.copytree(path, tmp_path / "broken")
    (broken / "features" / "encoder.npz").unlink()
    with pytest.raises(
        ModelFileError, match=r"features/encoder.npz: missing from the model folder"
    ):
        load_model(broken)
    tampered = shutil.copytree(path, tmp_path / "tampered")
    meta = tampered / "features" / "features.json"
    meta.write_text(meta.read_text().replace('"crop_size": 32', '"crop_size": 64'))
    with pytest.raises(ValueError, match=r"an encoder of 32-pixel crops, segmentation gives 64"):
        FeaturePipeline.load(tampered / "features")


def test_learned_features_need_the_motor_route_and_the_crop_alone(tiny_recording, tmp_path, capsys):
    out = tmp_path / "m"
    args = ["fit", str(tiny_recording), "--out", str(out), "--features", "visual"]
    assert main([*args, "--set", "learned_features=true"]) == 2
    assert capsys.readouterr().err.strip() == (
        "mirror fit: preset 'study-visual' with --set learned_features=true: learned features "
        "are learned from self-observation's glove: they need the motor route, not appearance only"
    )
    assert not out.exists()
    with pytest.raises(ValueError, match=r"learned features read the crop alone"):
        FitConfig().replace(
            learned_features=True, segmentation=SegmentationConfig(descriptors=True)
        )
