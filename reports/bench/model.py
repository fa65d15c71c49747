"""The Bayesian joint fit and recognition against scikit-learn and the
classical route on the same prepared data, and the best preset from image
to decision against decoding the same files (the floor)."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import cv2
import numpy as np

from mirror_neurons.data.recording import frame_files
from mirror_neurons.inference.init import mixture_targets
from mirror_neurons.reports.bench.timing import best_of, per_call


def _sklearn_classical(data, model_config, seed: int = 0) -> None:
    """The classical peer: GaussianMixture (diag, BIC over K) per cell and one
    MLPRegressor (5 tanh units) per joint, trained on the same arrays."""
    import warnings

    import numpy as np
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture
    from sklearn.neural_network import MLPRegressor

    cells = np.asarray(data.demo_cell)
    x, usable = mixture_targets(model_config.features, data)
    for c in range(model_config.n_cells):
        xc = x[(cells == c) & usable]
        fits = [
            GaussianMixture(k, covariance_type="diag", random_state=seed).fit(xc)
            for k in range(1, model_config.n_components + 1)
        ]
        min(fits, key=lambda g: g.bic(xc))
    seen = np.asarray(data.demo_glove & data.demo_seen)
    v = np.concatenate([np.asarray(data.self_v), np.asarray(data.demo_v)[seen]])
    m = np.concatenate([np.asarray(data.self_m), np.asarray(data.demo_m)[seen]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for j in range(m.shape[1]):
            MLPRegressor(
                hidden_layer_sizes=(model_config.n_hidden,),
                activation="tanh",
                solver="sgd",
                momentum=0.9,
                learning_rate="adaptive",
                max_iter=1000,
                tol=1e-4,
                random_state=seed,
            ).fit(v, m[:, j])


#: How many times the demonstrations are repeated for the recognition at scale.
SCALE = 8


def bench_model(rec, workers: int) -> tuple[dict, list[str]]:
    import jax
    import numpy as np

    from mirror_neurons.inference.classical_fit import fit_classical
    from mirror_neurons.inference.fitted import FittedModel
    from mirror_neurons.inference.prepare import prepare
    from mirror_neurons.inference.presets import configure
    from mirror_neurons.inference.sequences import recognize_inputs, sequence_inputs
    from mirror_neurons.inference.svi import SVI_CHUNK, fit_svi

    config = configure("study", {"viewpoints": ("v0",)})
    prep = prepare(rec, config, key=jax.random.PRNGKey(2), progress=False)
    data, model_config, labels = prep.data, prep.model, prep.labels
    pipe, whiten, motor = prep.pipeline, prep.whiten, prep.motor
    run = config.inference
    # A first fit of one chunk compiles the very programs the timed fit runs
    # (same shapes, chunk length and number of draws): the ratio is taken at
    # steady state, and the compilation is reported beside it.
    warm = replace(run, svi_steps=SVI_CHUNK)
    t0 = time.perf_counter()
    fit_svi(jax.random.PRNGKey(1), model_config, data, warm, progress=False)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    draws, _ = fit_svi(jax.random.PRNGKey(0), model_config, data, run, progress=False)
    t_svi = time.perf_counter() - t0
    t_compile = max(t_first - t_svi * SVI_CHUNK / run.svi_steps, 0.0)
    t0 = time.perf_counter()
    _sklearn_classical(data, model_config)
    t_sk = time.perf_counter() - t0
    t0 = time.perf_counter()
    classical = config.replace(inference="classical")
    fit_classical(rec, classical, key=jax.random.PRNGKey(0), progress=False)
    t_ours = time.perf_counter() - t0  # includes its own feature extraction
    parts = dict(config=config, labels=labels, pipeline=pipe, whiten=whiten, motor=motor)
    fitted = FittedModel(model_config=model_config, draws=draws, diagnostics={}, **parts)

    seqs = rec.select(role="demonstration")
    v, mask, objs = sequence_inputs(fitted, seqs)
    n_frames = int(mask.sum())
    n_draws = fitted.flat_draws()["pi"].shape[0]

    def recognition_seconds(inputs, draw_counts) -> dict[int, float]:
        """Best time of recognising `inputs` with each number of draws."""
        out = {}
        for k in draw_counts:
            recognize_inputs(fitted, *inputs, max_draws=k)  # compile
            out[k] = per_call(lambda k=k: recognize_inputs(fitted, *inputs, max_draws=k))
        return out

    timings = recognition_seconds((v, mask, objs), (n_draws, 100, 1))
    t_rec = timings[n_draws]
    # A frame-dependent map noise (`--heteroscedastic`) costs more: its mixtures
    # are widened frame by frame. Timing only: the same draws, noise weights 0
    # (the same work as any other weights).
    zeros = np.zeros((*draws["noise"].shape[:2], model_config.n_inputs, model_config.n_dims))
    het_config = replace(model_config, heteroscedastic=True)
    het_draws = draws | {"noise_w": zeros.astype(np.float32)}
    het = FittedModel(model_config=het_config, draws=het_draws, diagnostics={}, **parts)
    recognize_inputs(het, v, mask, objs)  # compile
    t_het = per_call(lambda: recognize_inputs(het, v, mask, objs))
    # Peer: scikit-learn scores the same frames under per-cell mixtures.
    from sklearn.mixture import GaussianMixture

    frames = v[mask]
    x, usable = mixture_targets(model_config.features, data)
    gmms = [
        GaussianMixture(model_config.n_components, covariance_type="diag", random_state=0).fit(
            x[(np.asarray(data.demo_cell) == c) & usable]
        )
        for c in range(model_config.n_cells)
    ]

    def sklearn_scores(frames):
        return [g.predict_proba(frames) for g in gmms] + [g.score_samples(frames) for g in gmms]

    t_sk_rec = per_call(lambda: sklearn_scores(frames))
    # The same at SCALE times the frames (the demonstrations repeated): both
    # sides' fixed costs per call (argument checks, dispatch) weigh less.
    big = [np.concatenate([x] * SCALE) for x in (v, mask, objs)]
    big_timings = recognition_seconds(big, (n_draws, 1))
    t_sk_big = per_call(lambda: sklearn_scores(big[0][big[1]]))
    res = {
        "fit": {
            "svi_seconds": t_svi,
            "svi_compile_seconds": t_compile,
            "svi_steps": run.svi_steps,
            "sklearn_classical_seconds": t_sk,
            "ours_classical_seconds": t_ours,
            "svi_vs_sklearn": t_svi / t_sk,
            "goal_ratio": 2.0,
        },
        "recognition": {
            "frames": n_frames,
            "draws": int(n_draws),
            "seconds": t_rec,
            "frames_per_second": n_frames / t_rec,
            "sklearn_frames_per_second": n_frames / t_sk_rec,
            "speedup_vs_sklearn": t_sk_rec / t_rec,
            "speedup_vs_sklearn_one_draw": t_sk_rec / timings[1],
            "heteroscedastic_frames_per_second": n_frames / t_het,
            "scaled": {
                "frames": n_frames * SCALE,
                "frames_per_second": n_frames * SCALE / big_timings[n_draws],
                "frames_per_second_one_draw": n_frames * SCALE / big_timings[1],
                "sklearn_frames_per_second": n_frames * SCALE / t_sk_big,
                "speedup_vs_sklearn_one_draw": t_sk_big / big_timings[1],
            },
            "goal_speedup": 5.0,
            "goal_frames_per_second": 10000.0,
        },
    }
    lines = [
        f"joint fit on {data.self_v.shape[0]} self + {data.demo_v.shape[0]} demo frames:",
        f"  SVI ({run.svi_steps} steps)          {t_svi:7.1f} s   (compiling it once: "
        f"{t_compile:.1f} s more)",
        f"  scikit-learn GMM+15 MLP       {t_sk:7.1f} s   SVI/classical {t_svi / t_sk:.2f}x "
        f"(goal <= 2x); {(t_svi + t_compile) / t_sk:.2f}x with the compilation",
        f"  our EM + backprop (+features) {t_ours:7.1f} s",
        f"recognition of {len(seqs)} sequences ({n_frames} frames), {n_draws} posterior draws:",
        *[f"  ours, {k:3d} draws {n_frames / t:9.0f} frames/s" for k, t in timings.items()],
        f"  ours, {n_draws:3d} draws {n_frames / t_het:9.0f} frames/s with a frame-dependent "
        "map noise",
        f"  scikit-learn    {n_frames / t_sk_rec:9.0f} frames/s (per-cell GMM scores, one point "
        "estimate, no map)",
        f"  ours with {n_draws} draws: {t_sk_rec / t_rec:.2f}x scikit-learn's speed; with one "
        f"draw {t_sk_rec / timings[1]:.2f}x (goals: >= 10000 frames/s, >= 5x)",
        f"the same sequences repeated {SCALE}x ({n_frames * SCALE} frames):",
        *[
            f"  ours, {k:3d} draws {n_frames * SCALE / t:9.0f} frames/s"
            for k, t in big_timings.items()
        ],
        f"  scikit-learn    {n_frames * SCALE / t_sk_big:9.0f} frames/s",
        f"  ours with one draw: {t_sk_big / big_timings[1]:.2f}x scikit-learn's speed",
    ]
    return res, lines


#: The best preset's fit in the benchmark: its architecture (encoder, map,
#: SVI starts and draws, so recognition does the same work), few steps: speed
#: does not depend on how well the weights are trained.
BENCH_BEST = {"viewpoints": ("v0",), "svi_steps": 200, "encoder.epochs": 1}


def bench_best(rec, workers: int) -> tuple[dict, list[str]]:
    import jax

    from mirror_neurons.data.encoder import fit_encoder
    from mirror_neurons.data.recording import SELF_OBSERVATION
    from mirror_neurons.inference import dataset as ds
    from mirror_neurons.inference.fit import fit
    from mirror_neurons.inference.presets import configure
    from mirror_neurons.inference.sequences import recognize_sequences

    config = configure("best", BENCH_BEST)
    vision = config.vision
    # The encoder's training: one epoch and 1 + k, from the same start; their
    # difference is k epochs at steady state (no compilation in it), k enough
    # for some 4,096 frames however small the recording.
    selfs = rec.select(role=SELF_OBSERVATION)
    raws = ds.raw_features(selfs, vision.segmentation, progress=False, workers=workers)
    crops = np.concatenate([v[f] for v, f in raws])[:, : vision.segmentation.crop_size**2]
    targets = np.random.default_rng(0).standard_normal((len(crops), 15)).astype(np.float32)
    per_epoch = (len(crops) // vision.encoder.batch) * vision.encoder.batch
    k = -(-4096 // max(per_epoch, 1))
    seconds = {}
    for epochs in (1, 1 + k):
        enc = replace(vision.encoder, epochs=epochs)
        t0 = time.perf_counter()
        encoder = fit_encoder(crops, targets, vision.segmentation.crop_size, enc,
                              key=jax.random.PRNGKey(0))  # fmt: skip
        seconds[epochs] = time.perf_counter() - t0
    t_train = max(seconds[1 + k] - seconds[1], 1e-9)
    encoder(crops)  # compile for these crops' shape
    t_forward = best_of(lambda: encoder(crops))
    # Image to decision with a fitted best model.
    fitted = fit(rec, config, key=jax.random.PRNGKey(0), progress=False)
    seqs = [s for s in rec.select(role="demonstration") if s.viewpoint != "v0"]
    files = [f for s in seqs for f in frame_files(s.frames)]
    recognize_sequences(fitted, seqs)  # compile

    def image_to_decision():
        ds.forget_raw_features()  # decode and segment again: no frame is served from memory
        recognize_sequences(fitted, seqs)

    def decode():
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(lambda f: cv2.imread(str(f), cv2.IMREAD_COLOR), files, chunksize=32))

    t_decision = best_of(image_to_decision)
    t_decode = best_of(decode)
    res = {
        "best": {
            "encoder_training_frames_per_second": k * per_epoch / t_train,
            "encoder_forward_frames_per_second": len(crops) / t_forward,
            "encoder_training_frames": len(crops),
            "encoder_first_epoch_seconds": seconds[1],
            "image_to_decision_frames_per_second": len(files) / t_decision,
            "decode_frames_per_second": len(files) / t_decode,
            "image_to_decision_cost_vs_decode": t_decision / t_decode,
            "frames": len(files),
            "sequences": len(seqs),
        }
    }
    b = res["best"]
    lines = [
        f"the best preset (learned features), {workers} threads:",
        f"  encoder training     {b['encoder_training_frames_per_second']:9.0f} frames/s "
        f"({k} epoch(s) of {len(crops)} self-observation crops at steady state; the first "
        f"epoch, compiling, {seconds[1]:.1f} s); its forward pass "
        f"{b['encoder_forward_frames_per_second']:.0f} frames/s",
        f"  image to decision    {b['image_to_decision_frames_per_second']:9.0f} frames/s "
        f"({len(seqs)} sequences, {len(files)} PNG frames: decode, segment, encode, recognise)",
        f"  decode only (floor)  {b['decode_frames_per_second']:9.0f} frames/s; image to "
        f"decision costs {b['image_to_decision_cost_vs_decode']:.2f}x decoding",
    ]
    return res, lines
