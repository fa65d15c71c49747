"""Fitting end to end on the tiny recording: model folders, the dependence of the evidence,
NUTS's diagnostics, unseen labels, frames without a hand, mixtures in the map's space."""

import hashlib
import json
import shutil
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from fits import QUICK

from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.dependence import INDEPENDENT, Dependence
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.init import mixture_targets
from mirror_neurons.inference.nuts import RHAT_MAX, convergence, warn_on_diagnostics
from mirror_neurons.inference.prepare import prepare
from mirror_neurons.inference.sequences import (
    dependence_of,
    recognize_inputs,
    recognize_sequences,
    sequence_inputs,
)
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.inference.store import ModelFileError, _canonical, load_model, save_model
from mirror_neurons.inference.svi import step_size_schedule
from mirror_neurons.model.vmm import VMMWeights, vmm_forward


def test_step_size_decays_to_its_fraction_at_the_last_step():
    assert step_size_schedule(0.01, 1.0, 3000) == 0.01
    schedule = step_size_schedule(0.01, 0.1, 101)
    got = [float(schedule(i)) for i in (0, 50, 100)]
    np.testing.assert_allclose(got, [0.01, 0.01 * np.sqrt(0.1), 0.001], rtol=1e-6)
    assert FitConfig().replace().lr_decay == 1.0


def test_convergence_diagnostics_flag_disagreeing_chains():
    rng = np.random.default_rng(13)
    good = {
        "pi": rng.dirichlet([5, 5], size=(4, 200, 3)),
        "rho": rng.dirichlet([3, 3, 3], size=(4, 200)),
        "weights": rng.dirichlet([1, 1], size=(4, 200, 2)),
    }
    d = convergence(good)
    assert max(d["rhat_max"].values()) < 1.01
    bad = dict(good, pi=good["pi"] + np.arange(4)[:, None, None, None] * 0.1)
    d_bad = convergence(bad)
    assert d_bad["rhat_max"]["pi"] > 1.1
    with pytest.warns(RuntimeWarning) as record:
        msgs = warn_on_diagnostics(d_bad | {"divergences": 3})
    assert [str(w.message) for w in record] == msgs
    assert msgs[0].startswith("R-hat of pi is ")
    assert msgs[-1] == "3 divergent transitions: the posterior is not trusted"


def test_a_quantity_constant_over_draws_has_no_diagnostic_and_no_warning():
    """A prior fixed over draws (a one-component mixture's weight is
    constant too): its R-hat is undefined, NaN, without a warning (arviz
    counts its ESS as the draws'); the rest are still read."""
    import warnings

    rng = np.random.default_rng(5)
    draws = {
        "pi": rng.dirichlet([5, 5], size=(2, 100, 3)),
        "rho": np.full((2, 100, 3), 1.0 / 3.0),
        "weights": np.ones((2, 100, 2, 1)),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = convergence(draws)
    assert np.isnan(d["rhat_max"]["rho"]) and np.isnan(d["rhat_max"]["weights_sorted"])
    assert d["rhat_max"]["pi"] < 1.05 and d["ess_bulk_min"]["pi"] > 50


def test_fit_recognize_round_trip_through_a_model_folder(fitted_motor, tiny_recording, tmp_path):
    rec = load_recording(tiny_recording)
    path = save_model(fitted_motor, tmp_path / "m")
    loaded = load_model(path)
    seqs = rec.select(role="demonstration", viewpoints={"v2"})
    a = recognize_sequences(fitted_motor, seqs)
    b = recognize_sequences(loaded, seqs)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-5)
    assert a.mean.shape == (len(seqs), 2)
    np.testing.assert_allclose(a.mean.sum(1), 1.0, rtol=1e-5)
    assert (a.lower <= a.mean + 1e-6).all() and (a.mean <= a.upper + 1e-6).all()
    with pytest.raises(FileExistsError, match="already exists"):
        save_model(fitted_motor, path)


def test_fit_estimates_the_dependence_recognition_weighs_by(fitted_motor, tiny_recording):
    dep = dependence_of(fitted_motor)
    assert dep == Dependence(**fitted_motor.diagnostics["evidence"]) and dep.dims == 15
    assert 0.0 <= dep.frame_correlation <= 1.0 and 1.0 <= dep.effective_dims <= 15.0
    assert dependence_of(fitted_motor, "naive") == INDEPENDENT
    with pytest.raises(ValueError, match="evidence must be one of"):
        dependence_of(fitted_motor, "both")
    # Weighed evidence is the naive log-likelihood scaled by the weight.
    seqs = load_recording(tiny_recording).select(role="demonstration", viewpoints={"v2"})
    inputs = sequence_inputs(fitted_motor, seqs)
    naive = recognize_inputs(fitted_motor, *inputs, evidence="naive").log_draws
    weighed = recognize_inputs(fitted_motor, *inputs).log_draws
    flat = dict(fitted_motor.draws, pi=np.full_like(fitted_motor.draws["pi"], 0.5))
    flat_fit = replace(fitted_motor, draws=flat)
    lr_naive = np.diff(recognize_inputs(flat_fit, *inputs, evidence="naive").log_draws, axis=2)
    lr_weighed = np.diff(recognize_inputs(flat_fit, *inputs).log_draws, axis=2)
    w = dep.weight(inputs[1].sum(axis=1))
    np.testing.assert_allclose(lr_weighed[..., 0], lr_naive[..., 0] * w, rtol=1e-3, atol=1e-3)
    assert not np.allclose(naive, weighed)


def _signed(meta: dict) -> dict:
    """`meta` with the digest a genuine writer of it would have given it (a
    foreign model, not a tampered one)."""
    return meta | {"digest": hashlib.sha256(_canonical(meta)).hexdigest()}


def test_model_folder_refuses_missing_tampered_or_foreign(fitted_motor, tmp_path):
    path = save_model(fitted_motor, tmp_path / "m")
    broken = shutil.copytree(path, tmp_path / "missing")
    (broken / "features" / "pca.npz").unlink()
    with pytest.raises(ModelFileError, match=r"features/pca.npz: missing from the model folder"):
        load_model(broken)
    tampered = shutil.copytree(path, tmp_path / "tampered")
    with open(tampered / "posterior.nc", "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(ModelFileError, match=r"posterior.nc: changed since the model was written"):
        load_model(tampered)
    foreign = shutil.copytree(path, tmp_path / "foreign")
    meta = json.loads((foreign / "model.json").read_text())
    meta["package_version"] = "7.0.0"
    (foreign / "model.json").write_text(json.dumps(_signed(meta)))
    with pytest.raises(ModelFileError, match=r"written by mirror-neurons 7.0.0, incompatible"):
        load_model(foreign)
    meta["format_version"] = 99
    (foreign / "model.json").write_text(json.dumps(_signed(meta)))
    with pytest.raises(ModelFileError, match=r"model format 99 cannot be read"):
        load_model(foreign)
    with pytest.raises(ModelFileError, match=r"model.json: missing"):
        load_model(tmp_path)


def test_unseen_labels_are_refused(fitted_motor, tiny_recording, tmp_path):
    bad = shutil.copytree(tiny_recording, tmp_path / "rec")
    text = (bad / "manifest.csv").read_text().replace(",box,", ",teapot,", 1)
    (bad / "manifest.csv").write_text(text)
    rec = load_recording(bad)
    seq = next(s for s in rec.sequences if s.object == "teapot")
    with pytest.raises(ValueError, match=r"object 'teapot' was never seen when the model was fit"):
        recognize_sequences(fitted_motor, [seq])
    # An empty object is marginalised, not refused.
    text = (bad / "manifest.csv").read_text().replace(",teapot,", ",,", 1)
    (bad / "manifest.csv").write_text(text)
    seq = next(s for s in load_recording(bad).sequences if s.sequence == seq.sequence)
    assert seq.object is None
    assert recognize_sequences(fitted_motor, [seq]).mean.shape == (1, 2)


def test_only_svi_subsamples_self_observation(tiny_recording):
    rec = load_recording(tiny_recording)
    for inference, batch in (("svi", 5), ("nuts", None)):
        cfg = FitConfig().replace(**QUICK, viewpoints=("v0",), inference=inference, self_batch=5)
        model_config = prepare(rec, cfg, key=jax.random.PRNGKey(0), progress=False).model
        assert model_config.self_batch == batch  # NUTS needs the exact density


def test_frames_without_a_hand_never_reach_the_sampler(tiny_recording, tmp_path):
    import cv2

    bad = shutil.copytree(tiny_recording, tmp_path / "rec")
    rec = load_recording(bad)
    demo = rec.select(role="demonstration", viewpoints={"v0"})[0]
    blank = np.full((128, 128, 3), (200, 120, 60), np.uint8)  # no skin at all
    for f in sorted(demo.frames.iterdir())[-2:]:
        cv2.imwrite(str(f), blank)
    data = prepare(
        load_recording(bad),
        FitConfig().replace(**QUICK, viewpoints=("v0",)),
        key=jax.random.PRNGKey(0),
        progress=False,
    ).data
    for name, arr in data._asdict().items():
        assert arr is None or np.isfinite(np.asarray(arr, float)).all(), name
    assert not np.asarray(data.demo_seen).all()  # the blank frames are masked


# In the slow suite (CI runs it): the fast one must stay under 10 minutes
# (11 min 15 s on 18 December 2026 with it; this test about 40 s of a core).
@pytest.mark.slow
def test_nuts_runs_and_reports_diagnostics(tiny_recording):
    import warnings

    rec = load_recording(tiny_recording)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fitted = fit(
            rec,
            FitConfig().replace(
                features="visual",
                inference="nuts",
                n_pca=3,
                n_components=2,
                window=3,
                nuts_warmup=60,
                n_draws=40,
                nuts_chains=2,
                viewpoints=("v0",),
            ),
            key=jax.random.PRNGKey(1),
            progress=False,
        )
    d = fitted.diagnostics
    # Short chains may not converge: every warning raised is also recorded.
    ours = [
        str(w.message)
        for w in caught
        if issubclass(w.category, RuntimeWarning)
        and ("R-hat" in str(w.message) or "divergent" in str(w.message))
    ]
    # The rule, recomputed from the diagnostics: a warning per R-hat past
    # 1.01 and one for any divergence (whether these short chains trip them
    # or not), each also raised. NUTS against an exact posterior: test_nuts.py.
    expected = [
        f"R-hat of {name} is {r:.3f} > {RHAT_MAX}: chains disagree"
        for name, r in d["rhat_max"].items()
        if r > RHAT_MAX
    ]
    if d["divergences"]:
        expected.append(f"{d['divergences']} divergent transitions: the posterior is not trusted")
    assert d["warnings"] == expected == ours
    assert fitted.draws["pi"].shape[:2] == (2, 40)
    assert set(d["rhat_max"]) == {"pi", "rho", "weights_sorted"}
    assert d["divergences"] == int(d["divergences"]) >= 0


def test_without_the_demonstrators_glove_mixtures_live_in_the_maps_space(tiny_recording):
    rec = load_recording(tiny_recording)
    cfg = FitConfig().replace(**QUICK, viewpoints=("v0", "v1"))
    data = prepare(rec, cfg, key=jax.random.PRNGKey(0), progress=False).data
    assert not np.asarray(data.demo_glove).any()  # the default: no glove on others
    target, usable = mixture_targets("motor", data)
    np.testing.assert_array_equal(target, data.demo_guess)
    np.testing.assert_array_equal(usable, data.demo_seen)
    with_glove = prepare(rec, cfg.replace(use_demo_glove=True), key=jax.random.PRNGKey(0),
                         progress=False).data  # fmt: skip
    assert with_glove.demo_guess is None and np.asarray(with_glove.demo_glove).all()
    # The study's route: EM on what its own backprop map makes of the frames.
    # With the map's noise (the default, demo_noise="map") it is taken out
    # again (recognition adds it back); with the readings' own noise
    # (demo_noise="learned") it stays in the mixtures and recognition adds none.
    for demo_noise in ("learned", "map"):
        fitted = fit(rec, cfg.replace(inference="classical", demo_noise=demo_noise),
                     key=jax.random.PRNGKey(0), progress=False)  # fmt: skip
        d = {k: v[0, 0] for k, v in fitted.draws.items()}
        w = VMMWeights(*(jnp.asarray(x) for x in (np.transpose(d["w1"], (2, 1, 0)), d["b1"].T,
                                                   d["w2"].T, d["b2"])))  # fmt: skip
        out = np.asarray(vmm_forward(w, jnp.asarray(data.demo_v)))
        assert ("demo_noise" in d) == (demo_noise == "learned")
        if demo_noise == "learned":
            np.testing.assert_array_equal(d["demo_noise"], 0.0)
        for c in range(fitted.model_config.n_cells):
            x = out[(np.asarray(data.demo_cell) == c) & np.asarray(data.demo_seen)]
            mean = (d["weights"][c][:, None] * d["loc"][c]).sum(0)
            np.testing.assert_allclose(mean, x.mean(0), atol=2e-3)
            s2, n2 = d["scale"][c] ** 2, d["noise"] ** 2
            # Undo the deconvolution (scale**2 = max(v - noise**2, 0.05 v)): EM's
            # component variances v must give back the guesses' variance.
            v = (
                s2
                if demo_noise == "learned"
                else np.where(s2 < 0.05 * n2 / 0.95, s2 / 0.05, s2 + n2)
            )
            total = (d["weights"][c][:, None] * (v + d["loc"][c] ** 2)).sum(0) - mean**2
            np.testing.assert_allclose(total, x.var(0), rtol=2e-3, atol=2e-3)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_a_standardiser_inverts_to_the_data_and_keeps_the_dtype_of_the_sum(dtype):
    from mirror_neurons.inference.dataset import Standardiser

    rng = np.random.default_rng(3)
    x = rng.normal(5.0, 3.0, (200, 4))
    st = Standardiser.fit(x)
    np.testing.assert_allclose(st.invert(st(x)), x, rtol=1e-12)
    st = Standardiser(st.mean.astype(dtype), st.sd.astype(dtype))
    z = rng.normal(size=(3, 7, 4)).astype(np.float32)
    got = st.invert(z)
    want = z * st.sd + st.mean
    assert got.dtype == want.dtype and np.array_equal(got, want)
