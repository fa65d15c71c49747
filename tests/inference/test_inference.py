"""Inference routes: EM against scikit-learn, backprop, NUTS diagnostics,
model folders, and the fit / recognize / evaluate commands end to end."""

import hashlib
import json
import shutil
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.mixture import GaussianMixture

from mirror_neurons.data.hand import FLEXION_JOINTS, INCLINATION_CHANNELS
from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.affordance import (
    affordance_from_labels,
    affordance_posterior,
    beta_interval,
)
from mirror_neurons.inference.classical import (
    GMM,
    em,
    fit_gmm_bic,
    heldout_components,
    init_gmm,
    train_vmm_backprop,
)
from mirror_neurons.inference.dependence import INDEPENDENT, Dependence
from mirror_neurons.inference.evaluate import (
    calibrated_ece,
    calibration_error,
    dependence_of,
    evaluate,
    recognize_inputs,
    recognize_sequences,
    scores,
    sequence_inputs,
)
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.fitted import map_noise
from mirror_neurons.inference.init import mixture_targets
from mirror_neurons.inference.nuts import RHAT_MAX, convergence, warn_on_diagnostics
from mirror_neurons.inference.prepare import prepare
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.inference.store import ModelFileError, _canonical, load_model, save_model
from mirror_neurons.inference.svi import step_size_schedule
from mirror_neurons.model.vmm import VMMWeights, vmm_forward
from mirror_neurons.reports.cli import main


def _blobs(rng, n=400, k=3, d=4):
    centres = rng.normal(0, 3, size=(k, d))
    lab = rng.integers(k, size=n)
    return centres[lab] + rng.normal(size=(n, d)) * rng.uniform(0.5, 1.5, size=(k, d))[lab]


def _sklearn_from(init: GMM, max_iter: int) -> GaussianMixture:
    """scikit-learn's diagonal mixture started exactly where ours starts."""
    return GaussianMixture(
        len(init.weights),
        covariance_type="diag",
        weights_init=init.weights,
        means_init=init.means,
        precisions_init=1.0 / init.variances,
        max_iter=max_iter,
        tol=1e-3,
        reg_covar=1e-6,
    )


@pytest.mark.parametrize("k", [1, 2, 4])
def test_em_matches_scikit_learn_from_the_same_start(k):
    rng = np.random.default_rng(k)
    x = _blobs(rng)
    init = init_gmm(jax.random.PRNGKey(k), x, k)
    ours, n_iter = em(x, init, max_iter=500, tol=1e-3)
    sk = _sklearn_from(init, max_iter=500).fit(x)
    ll_ours = ours.log_likelihood(x)
    ll_sk = sk.score(x) * len(x)
    assert abs(ll_ours - ll_sk) / abs(ll_sk) < 1e-3
    assert n_iter == sk.n_iter_
    np.testing.assert_allclose(ours.bic(x), sk.bic(x), rtol=1e-6)
    np.testing.assert_allclose(np.sort(ours.weights), np.sort(sk.weights_), atol=1e-6)


def test_bic_choice_agrees_with_scikit_learn():
    rng = np.random.default_rng(11)
    x = _blobs(rng, n=600, k=3, d=3)
    best, bics = fit_gmm_bic(jax.random.PRNGKey(0), x, 6)
    sk_bics = {}
    for k in range(1, 7):
        init = init_gmm(jax.random.split(jax.random.PRNGKey(0), 6)[k - 1], x, k)
        sk = _sklearn_from(init, max_iter=200).fit(x)
        sk_bics[k] = sk.bic(x)
    assert min(bics, key=bics.get) == min(sk_bics, key=sk_bics.get) == len(best.weights) == 3
    for k in bics:
        assert bics[k] == pytest.approx(sk_bics[k], rel=1e-4)


def test_backprop_reaches_the_studys_error_on_a_learnable_map():
    rng = np.random.default_rng(12)
    true = VMMWeights(
        *(
            np.asarray(rng.normal(size=s)) * c
            for s, c in [((15, 5, 15), 0.25), ((15, 5), 0.3), ((15, 5), 1.0), ((15,), 0.3)]
        )
    )
    v = rng.normal(size=(800, 15)).astype(np.float32)
    m = np.asarray(vmm_forward(true, v))
    m = (m - m.mean(0)) / m.std(0)
    res = train_vmm_backprop(jax.random.PRNGKey(0), v, m, max_epochs=1000)
    assert res.mse[-1] < res.mse[0] / 10
    assert res.mse.min() <= 0.01 and res.epochs < 1000  # the study: 0.01 in < 1000 epochs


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


def test_scores_against_hand_computed_values():
    probs = np.array([[0.9, 0.1], [0.4, 0.6], [0.2, 0.8], [0.7, 0.3]])
    truth = np.array([0, 0, 1, 1])
    s = scores(probs, truth, 2)
    assert s["accuracy"] == 0.5
    assert s["confusion"] == [[1, 1], [1, 1]]
    assert s["brier"] == pytest.approx(np.mean([0.02, 0.72, 0.08, 0.98]))
    assert s["log_loss"] == pytest.approx(-np.mean(np.log([0.9, 0.4, 0.8, 0.3])))
    # bins of confidence: 0.9 (right), 0.6 (wrong), 0.8 (right), 0.7 (wrong)
    assert s["ece"] == pytest.approx(0.25 * (0.1 + 0.6 + 0.2 + 0.7))
    # The same from the decisions' probabilities, and per replicate.
    conf, right = np.array([0.9, 0.6, 0.8, 0.7]), np.array([True, False, True, False])
    assert calibration_error(conf, right) == s["ece"]
    np.testing.assert_array_equal(
        calibration_error(conf, np.stack([right, ~right])),
        [s["ece"], 0.25 * (0.9 + 0.4 + 0.8 + 0.3)],
    )


def test_a_calibrated_models_ece_is_its_sampling_noise():
    from scipy.stats import binom

    rng = np.random.default_rng(3)
    assert np.all(calibrated_ece(np.ones(30), rng, 50) == 0.0)  # always right, as it says
    # Twenty decisions at 0.5 share one bin: ECE = |K / 20 - 0.5|, K ~ Binomial(20, 0.5).
    k = np.arange(21)
    exact = np.sum(binom.pmf(k, 20, 0.5) * np.abs(k / 20 - 0.5))
    replicates = calibrated_ece(np.full(20, 0.5), rng, 20_000)
    assert replicates.mean() == pytest.approx(exact, abs=4 * replicates.std() / np.sqrt(20_000))
    assert exact > 0.08  # far from 0 on so few decisions


QUICK = dict(svi_steps=300, n_draws=20, n_pca=5, n_components=2, window=4)


@pytest.fixture(scope="module")
def fitted_motor(tiny_recording):
    rec = load_recording(tiny_recording)
    return fit(
        rec,
        FitConfig().replace(**QUICK, viewpoints=("v0", "v1")),
        key=jax.random.PRNGKey(0),
        progress=False,
    )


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


def _hierarchical_posterior(counts, rate=1.0, prior=None):
    """By quadrature (scipy): the posterior mean of each pi[o, g] and of the
    concentration alpha, and the posterior mass of pi[o, g] in [lo, hi],
    when pi[o] ~ Dirichlet(alpha) share alpha ~ Exponential(rate) (or the
    density `prior`)."""
    from scipy import integrate, special

    counts = np.asarray(counts, float)
    g = counts.shape[1]
    prior = prior or (lambda a: rate * np.exp(-rate * a))

    def lik(a):
        return prior(a) * np.exp(
            sum(
                special.gammaln(g * a)
                - special.gammaln(n.sum() + g * a)
                + (special.gammaln(n + a) - special.gammaln(a)).sum()
                for n in counts
            )
        )

    def quad(f):
        return integrate.quad(lambda a: lik(a) * f(a), 0, np.inf, limit=500, epsabs=1e-14)[0]

    z = quad(lambda a: 1.0)
    mean = np.array(
        [
            [quad(lambda a, n=n, k=k: (a + n[k]) / (n.sum() + g * a)) / z for k in range(g)]
            for n in counts
        ]
    )

    def mass(o, k, lo, hi):
        def inside(a):
            x, y = a + counts[o, k], counts[o].sum() + g * a - a - counts[o, k]
            return special.betainc(x, y, hi) - special.betainc(x, y, lo)

        return quad(inside) / z

    return mean, quad(lambda a: a) / z, mass


def test_fit_reports_the_exact_posterior_of_the_affordance_prior(fitted_motor, tiny_recording):
    """The hierarchical prior updated by the training trials (both eyes of a
    trial count one), against quadrature of its exact posterior; the trials
    are counted from the recording's labels here."""
    train = load_recording(tiny_recording).select(role="demonstration", viewpoints={"v0", "v1"})
    trials = {s.motor or s.sequence.rsplit("-", 1)[0]: (s.object, s.grasp) for s in train}
    diag = fitted_motor.diagnostics
    objects, grasps = list(diag["pi_mean"]), ["power", "precision"]
    counts = [[sum(t == (o, g) for t in trials.values()) for g in grasps] for o in objects]
    assert all(sum(n) > 0 for n in counts)
    assert [[diag["pi_trials"][o][g] for g in grasps] for o in objects] == counts
    mean, alpha, mass = _hierarchical_posterior(counts)
    for o, obj in enumerate(objects):
        for k, g in enumerate(grasps):
            assert diag["pi_mean"][obj][g] == pytest.approx(mean[o, k], abs=1e-6)
            lo, hi = diag["pi_interval_94"][obj][g]
            assert mass(o, k, lo, hi) == pytest.approx(0.94, abs=2e-3)
    conc = diag["affordance_concentration"]
    assert conc["learned"] and conc["mean"] == pytest.approx(alpha, rel=1e-4)
    # The same from the labels alone, without a fit (as the affordance study uses it).
    alone = affordance_from_labels(train)
    for key in ("pi_mean", "pi_interval_94", "pi_trials", "affordance_concentration"):
        assert alone[key] == diag[key]
    # A fixed concentration gives the Dirichlet's closed form (the study's
    # relative frequencies are its limit at 0).
    fixed = affordance_from_labels(train, concentration=1.0)
    for o, obj in enumerate(objects):
        for k, g in enumerate(grasps):
            assert fixed["pi_mean"][obj][g] == pytest.approx(
                (1 + counts[o][k]) / (2 + sum(counts[o])), abs=1e-12
            )
            a, b = 1 + counts[o][k], 1 + sum(counts[o]) - counts[o][k]
            assert fixed["pi_interval_94"][obj][g] == pytest.approx(beta_interval(a, b), abs=1e-3)


def test_affordance_posterior_takes_another_hyperprior():
    """For measuring how much the hyperprior matters: a log-normal prior on
    alpha against quadrature; the Exponential given as a function is the
    default to the bit."""
    from scipy import stats

    counts = np.array([[6.0, 6.0], [6.0, 0.0], [0.0, 6.0]])
    same = affordance_posterior(counts, log_prior=lambda a: -a)
    np.testing.assert_array_equal(same.weight, affordance_posterior(counts).weight)
    lognormal = stats.lognorm(1.0)
    post = affordance_posterior(counts, log_prior=lognormal.logpdf)
    mean, alpha, _ = _hierarchical_posterior(counts, prior=lognormal.pdf)
    np.testing.assert_allclose(post.mean(), mean, atol=1e-6)
    assert post.weight @ post.alpha == pytest.approx(alpha, rel=1e-4)


def test_affordance_draws_follow_their_exact_posterior(fitted_motor):
    """The fit's draws of pi and alpha (exact, not the guide's) against the
    posterior means they are drawn from."""
    draws, diag = fitted_motor.draws, fitted_motor.diagnostics
    pi = draws["pi"].reshape(-1, *draws["pi"].shape[2:])
    assert draws["alpha"].shape == draws["pi"].shape[:2]
    big = affordance_posterior(
        np.array(
            [[diag["pi_trials"][o][g] for g in ("power", "precision")] for o in diag["pi_mean"]]
        )
    )
    alpha, many = big.draw(jax.random.PRNGKey(1), (20_000,))
    np.testing.assert_allclose(many.mean(0), big.mean(), atol=0.01)
    assert alpha.mean() == pytest.approx(diag["affordance_concentration"]["mean"], rel=0.03)
    # (float32 rounds a share within 6e-8 of 1 to 1; the other stays above 0)
    assert (pi > 0).all() and (pi <= 1).all() and np.allclose(pi.sum(-1), 1.0, atol=1e-5)


def test_learning_the_affordance_concentration_leaves_the_rest_of_the_fit_alone(tiny_recording):
    """The concentration is integrated out of the model, and pi shares no
    factor with the rest: with it fixed or learned, every other site's
    draws are the same to the bit (the self-observation subsampled, so the
    model's random stream is checked too)."""
    rec = load_recording(tiny_recording)
    config = FitConfig().replace(**QUICK, viewpoints=("v0", "v1"), self_batch=64)
    fixed = fit(
        rec,
        config.replace(affordance_concentration=1.0),
        key=jax.random.PRNGKey(2),
        progress=False,
    )
    learned = fit(rec, config, key=jax.random.PRNGKey(2), progress=False)
    assert set(learned.draws) == set(fixed.draws) | {"alpha"}
    for site, x in fixed.draws.items():
        if site != "pi":
            np.testing.assert_array_equal(learned.draws[site], x, err_msg=site)
    assert not fixed.diagnostics["affordance_concentration"]["learned"]
    with pytest.raises(ValueError, match="affordance_concentration must be positive, not 0.0"):
        FitConfig().replace(affordance_concentration=0.0)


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
    # The study's route: EM on what its own backprop map makes of the frames,
    # the map's noise taken out again (recognition adds it back).
    fitted = fit(rec, cfg.replace(inference="classical"), key=jax.random.PRNGKey(0),
                 progress=False)  # fmt: skip
    d = {k: v[0, 0] for k, v in fitted.draws.items()}
    w = VMMWeights(*(jnp.asarray(x) for x in (np.transpose(d["w1"], (2, 1, 0)), d["b1"].T,
                                               d["w2"].T, d["b2"])))  # fmt: skip
    out = np.asarray(vmm_forward(w, jnp.asarray(data.demo_v)))
    for c in range(fitted.model.n_cells):
        x = out[(np.asarray(data.demo_cell) == c) & np.asarray(data.demo_seen)]
        mean = (d["weights"][c][:, None] * d["loc"][c]).sum(0)
        np.testing.assert_allclose(mean, x.mean(0), atol=2e-3)
        # Undo the deconvolution (scale**2 = max(v - noise**2, 0.05 v)): EM's
        # component variances v must give back the guesses' variance.
        s2, n2 = d["scale"][c] ** 2, d["noise"] ** 2
        v = np.where(s2 < 0.05 * n2 / 0.95, s2 / 0.05, s2 + n2)
        total = (d["weights"][c][:, None] * (v + d["loc"][c] ** 2)).sum(0) - mean**2
        np.testing.assert_allclose(total, x.var(0), rtol=2e-3, atol=2e-3)


def recount_evaluation(ev, objects: dict[str, str]) -> None:
    """Checks an evaluation's every table against its own per-sequence rows
    (`objects`: each sequence's object), recomputed here independently."""
    rows = ev["sequences"]
    grasps = ev["grasps"]
    right = np.array([r["decision"] == r["truth"] for r in rows])
    p_truth = np.array([r["p_truth"] for r in rows])
    p_decision = np.array([r["p_decision"] for r in rows])
    assert ev["n_sequences"] == len(rows)
    assert ev["accuracy"] == pytest.approx(right.mean(), abs=1e-12)
    confusion = np.zeros((len(grasps), len(grasps)), int)
    for r in rows:
        confusion[grasps.index(r["truth"]), grasps.index(r["decision"])] += 1
    assert ev["confusion"] == confusion.tolist()
    assert ev["log_loss"] == pytest.approx(-np.log(p_truth).mean(), rel=1e-6)
    if len(grasps) == 2:  # the other grasp's probability is the rest
        assert ev["brier"] == pytest.approx((2 * (1 - p_truth) ** 2).mean(), rel=1e-6)
    gaps = {}
    for conf, ok in zip(p_decision, right, strict=True):
        gaps.setdefault(min(int(conf * 10), 9), []).append((conf, ok))
    ece = sum(len(g) / len(rows) * abs(np.mean([o for _, o in g]) - np.mean([c for c, _ in g]))
              for g in gaps.values())  # fmt: skip
    assert ev["ece"] == pytest.approx(ece, abs=1e-9)
    assert ev["uncertain"] == sum(r["uncertain"] for r in rows)
    sure = right[[not r["uncertain"] for r in rows]]
    assert ev["sure"]["n_sequences"] == len(sure)
    for key, group in (("per_viewpoint", lambda r: r["viewpoint"]),
                       ("per_object", lambda r: objects[r["sequence"]])):  # fmt: skip
        table: dict[str, list[bool]] = {}
        for r, ok in zip(rows, right, strict=True):
            table.setdefault(group(r) or "", []).append(bool(ok))
        assert ev[key] == {
            k: {"accuracy": pytest.approx(np.mean(v), abs=1e-12), "n_sequences": len(v)}
            for k, v in sorted(table.items())
        }


def test_classical_route_fits_and_recognises(tiny_recording):
    rec = load_recording(tiny_recording)
    fitted = fit(
        rec,
        FitConfig().replace(**QUICK, inference="classical", viewpoints=("v0", "v1")),
        key=jax.random.PRNGKey(0),
        progress=False,
    )
    assert fitted.draws["w1"].shape[:2] == (1, 1)
    assert fitted.diagnostics["pi_mean"]["small_sphere"] == {"power": 0.0, "precision": 1.0}
    res = evaluate(fitted, rec, viewpoints=("v0", "v1"))
    assert res["n_sequences"] == 16
    recount_evaluation(res, {s.sequence: s.object for s in rec.sequences})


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
    assert load_model(model).fit.use_demo_glove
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
    assert loaded.fit.map_layers == (8, 4) and loaded.model.map_layers == (8, 4)
    # Our features come back with the model: recognition sees what the fit saw.
    seg = loaded.pipeline.segmentation
    assert seg.upright and seg.descriptors and loaded.fit.segmentation == seg
    assert loaded.pipeline.pca.scale.shape == (32 * 32 + 17,)
    assert loaded.fit.evidence == "naive" and dependence_of(loaded) == INDEPENDENT
    assert set(loaded.diagnostics["evidence"]) == {"frame_correlation", "effective_dims", "dims"}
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
    assert loaded.fit.motor_channels == FLEXION_JOINTS + INCLINATION_CHANNELS
    assert loaded.fit.lr_decay == 0.1
    assert loaded.model.n_dims == 18 and loaded.motor.mean.shape == (18,)
    assert loaded.draws["noise"].shape[-1] == 18 and loaded.draws["loc"].shape[-1] == 18
    # The map's noise depends on the frame: one weight per visual feature and channel.
    assert loaded.model.heteroscedastic and loaded.draws["noise_w"].shape[-2:] == (5, 18)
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


def _trials(rng, centres, n_trials, frames=8, spread=1.0, jitter=0.05):
    """Trials whose frames are near-copies of one posture drawn around a centre."""
    x, trial = [], []
    for t in range(n_trials):
        posture = centres[t % len(centres)] + spread * rng.normal(size=centres.shape[1])
        x.append(posture + jitter * rng.normal(size=(frames, centres.shape[1])))
        trial += [t] * frames
    return np.concatenate(x), np.array(trial)


def test_heldout_trials_choose_modes_that_frames_overcount():
    rng = np.random.default_rng(0)
    one = _trials(rng, np.zeros((1, 4)), 9)
    # Frame by frame, every trial looks like a mode of its own ...
    bic_best, _ = fit_gmm_bic(jax.random.PRNGKey(0), one[0], 5)
    assert len(bic_best.weights) >= 4
    # ... held-out trials see one.
    assert heldout_components(jax.random.PRNGKey(0), [one], 5) == (1, [1])
    # A real second mode, with enough trials to estimate both, is kept.
    two = _trials(rng, np.array([[-6.0, 0, 0, 0], [6.0, 0, 0, 0]]), 40)
    assert heldout_components(jax.random.PRNGKey(1), [one, two], 5) == (2, [1, 2])
