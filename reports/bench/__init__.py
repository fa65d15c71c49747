"""Benchmarks, printed as ratios against a peer measured side by side in the
same run (never as timed unit tests).

- simulation of the default recording (goal: <= 60 s on 2 cores);
- feature extraction against OpenCV merely decoding the same PNG frames
  (the floor): goal >= 2,000 frames/s;
- the Bayesian joint fit (SVI) against the classical route on the same
  prepared data: scikit-learn GaussianMixture with BIC plus 15
  MLPRegressors, and our own EM + backprop (goal: SVI <= 2x classical);
- recognition throughput, frames/s of grasp posteriors over all posterior
  draws, against scikit-learn scoring the same frames with per-cell
  GaussianMixtures (goal: >= 5x faster, and >= 10,000 frames/s);
- the best preset (learned features): its encoder's training in frames/s
  (one epoch's steady cost, against the same network's forward pass), and
  image to decision -- PNG files decoded, segmented, encoded and
  recognised -- in frames/s against decoding the same files alone (the
  floor);
- `--sweep` alone: `mirror reproduce` from nothing in this process against
  the embedded Dask cluster of one worker per core (goals: >= 1.6x faster
  on 2 cores, and <= 6 minutes).
"""

from __future__ import annotations

import importlib.util
import json
import os
import resource
import shutil
import tempfile
import time
import timeit
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from mirror_neurons.data.encoder import ConvEncoder, EncoderConfig, init_params
from mirror_neurons.data.features import (
    SegmentationConfig,
    extract_raw,
    fit_pca,
    frame_features,
)
from mirror_neurons.data.recording import frame_files, load_recording
from mirror_neurons.data.simulate import SimulationConfig, simulate
from mirror_neurons.data.support.machine import cores
from mirror_neurons.inference.init import mixture_targets
from mirror_neurons.reports.studies.experiments import TINY, ReproduceConfig
from mirror_neurons.reports.studies.reproduce import reproduce
from mirror_neurons.reports.sweep.engine import Compiled, EngineSettings


def _best_of(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _per_call(fn, repeats: int = 5) -> float:
    """Seconds per call of a quick `fn`, as `timeit` measures: each of
    `repeats` rounds times enough calls to last at least 0.2 s, and the best
    round counts. Three single calls of a millisecond (`_best_of`) are at the
    mercy of one scheduler tick; both sides of a ratio are timed so."""
    timer = timeit.Timer(fn)
    number, _ = timer.autorange()
    return min(timer.repeat(repeats, number)) / number


def bench_features(files: list[Path], workers: int) -> dict:
    """Frames per second of decoding alone, features alone, and both."""
    config = SegmentationConfig()
    ours = SegmentationConfig(upright=True, descriptors=True)
    frames = [cv2.imread(str(f), cv2.IMREAD_COLOR) for f in files]
    n = len(files)

    def decode():
        with ThreadPoolExecutor(workers) as pool:
            return list(
                pool.map(lambda f: cv2.imread(str(f), cv2.IMREAD_COLOR), files, chunksize=32)
            )

    def features():
        extract_raw(frames, config, workers=workers)

    def features_ours():
        extract_raw(frames, ours, workers=workers)

    def decode_and_features():
        with ThreadPoolExecutor(workers) as pool:
            list(
                pool.map(
                    lambda f: frame_features(cv2.imread(str(f), cv2.IMREAD_COLOR), config),
                    files,
                    chunksize=32,
                )
            )

    t_dec = _best_of(decode)
    t_feat = _best_of(features)
    t_ours = _best_of(features_ours)
    t_both = _best_of(decode_and_features)
    # The last step of each pipeline on the same crops: the study's PCA
    # projection, and the learned features' network (its speed does not
    # depend on its weights, so an untrained one is timed).
    raw = extract_raw(frames, config, workers=workers)
    crops = raw.values[raw.found]
    pca = fit_pca(crops, 15)
    encoder = ConvEncoder(EncoderConfig(), config.crop_size, _untrained_params(config.crop_size))
    encoder(crops[:1])  # compile once
    t_pca = _best_of(lambda: pca.transform(crops))
    t_enc = _best_of(lambda: encoder(crops))
    return {
        "frames": n,
        "workers": workers,
        "decode_fps": n / t_dec,
        "features_fps": n / t_feat,
        "features_upright_descriptors_fps": n / t_ours,
        "decode_and_features_fps": n / t_both,
        "features_cost_vs_decode": t_feat / t_dec,
        "pipeline_cost_vs_decode": t_both / t_dec,
        "pca_projection_fps": len(crops) / t_pca,
        "learned_features_fps": len(crops) / t_enc,
    }


def _untrained_params(crop_size: int) -> dict:
    import jax

    params = init_params(jax.random.PRNGKey(0), crop_size, 15, EncoderConfig())
    return {k: np.asarray(v) for k, v in params.items()}


class MissingPeer(RuntimeError):
    """A benchmark's peer library is not installed."""


def run_benchmarks(args) -> tuple[dict, str]:
    """Runs every benchmark -> (results, human-readable text). The model
    benchmarks' peer is scikit-learn, the `bench` extra: without it they are
    refused before any work (`MissingPeer`)."""
    if args.sweep:
        config = TINY if args.tiny else ReproduceConfig()
        results, lines = bench_sweep(config, cores(), unpinned=args.unpinned, warm=args.warm)
        return results, "\n".join(lines)
    if not args.skip_model and importlib.util.find_spec("sklearn") is None:
        raise MissingPeer(
            "the model benchmarks measure against scikit-learn, which is not installed: "
            "pip install 'mirror-neurons[bench]' (or give --skip-model)"
        )
    workers = cores()
    results: dict = {"cores": workers}
    lines = [f"benchmarks on {workers} cores"]
    tmp = Path(tempfile.mkdtemp(prefix="mirror-bench-"))
    try:
        rec_path = tmp / "recording"
        if args.recording:  # a given recording: no simulation timed
            rec = load_recording(args.recording, check_frames=False)
            lines.append(f"on the recording {args.recording} (not simulated here)")
        else:
            if args.skip_simulate:
                config = SimulationConfig(trials=(("box", 4),), n_babble=8, write_masks=False)
            else:
                config = SimulationConfig()
            t0 = time.perf_counter()
            simulate(rec_path, seed=0, config=config, workers=workers, progress=False)
            t_sim = time.perf_counter() - t0
            rec = load_recording(rec_path, check_frames=False)
            n_frames = sum(len(frame_files(s.frames)) for s in rec.sequences)
            results["simulate"] = {
                "default_design": not args.skip_simulate,
                "seconds": t_sim,
                "frames": n_frames,
                "goal_seconds": 60.0,
            }
            lines.append(
                f"simulate ({'default' if not args.skip_simulate else 'small'} design): "
                f"{n_frames} frames in {t_sim:.1f} s ({n_frames / t_sim:.0f} frames/s); "
                "goal <= 60 s"
            )
        files = [f for s in rec.sequences for f in frame_files(s.frames)]
        files = (files * (args.frames // max(len(files), 1) + 1))[: args.frames]
        feat = bench_features(files, workers)
        results["features"] = feat
        lines += [
            f"features on {feat['frames']} PNG frames, {workers} threads:",
            f"  decode only (floor)     {feat['decode_fps']:9.0f} frames/s",
            f"  features, decoded input {feat['features_fps']:9.0f} frames/s (goal >= 2000)",
            f"  ours (upright crop + descriptors) "
            f"{feat['features_upright_descriptors_fps']:9.0f} frames/s "
            f"({feat['features_fps'] / feat['features_upright_descriptors_fps']:.1f}x "
            "the study's cost)",
            f"  decode + features       {feat['decode_and_features_fps']:9.0f} frames/s",
            f"  features cost {feat['features_cost_vs_decode']:.2f}x decoding; whole pipeline "
            f"{feat['pipeline_cost_vs_decode']:.2f}x decoding",
            f"  from crops: PCA projection {feat['pca_projection_fps']:9.0f} frames/s, learned "
            f"features (the network) {feat['learned_features_fps']:9.0f} frames/s "
            f"({feat['pca_projection_fps'] / feat['learned_features_fps']:.0f}x the cost)",
        ]
        if not args.skip_model:
            model_results, model_lines = bench_model(rec, workers)
            results |= model_results
            lines += model_lines
            best_results, best_lines = bench_best(rec, workers)
            results |= best_results
            lines += best_lines
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return results, "\n".join(lines)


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
    from mirror_neurons.inference.evaluate import recognize_inputs, sequence_inputs
    from mirror_neurons.inference.fitted import FittedModel
    from mirror_neurons.inference.prepare import prepare
    from mirror_neurons.inference.presets import configure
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
    fitted = FittedModel(config, model_config, labels, pipe, whiten, motor, draws, {})

    seqs = rec.select(role="demonstration")
    v, mask, objs = sequence_inputs(fitted, seqs)
    n_frames = int(mask.sum())
    n_draws = fitted.flat_draws()["pi"].shape[0]

    def recognition_seconds(inputs, draw_counts) -> dict[int, float]:
        """Best time of recognising `inputs` with each number of draws."""
        out = {}
        for k in draw_counts:
            recognize_inputs(fitted, *inputs, max_draws=k)  # compile
            out[k] = _per_call(lambda k=k: recognize_inputs(fitted, *inputs, max_draws=k))
        return out

    timings = recognition_seconds((v, mask, objs), (n_draws, 100, 1))
    t_rec = timings[n_draws]
    # A frame-dependent map noise (`--heteroscedastic`) costs more: its mixtures
    # are widened frame by frame. Timing only: the same draws, noise weights 0
    # (the same work as any other weights).
    zeros = np.zeros((*draws["noise"].shape[:2], model_config.n_inputs, model_config.n_dims))
    het_config = replace(model_config, heteroscedastic=True)
    het_draws = draws | {"noise_w": zeros.astype(np.float32)}
    het = FittedModel(config, het_config, labels, pipe, whiten, motor, het_draws, {})
    recognize_inputs(het, v, mask, objs)  # compile
    t_het = _per_call(lambda: recognize_inputs(het, v, mask, objs))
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

    t_sk_rec = _per_call(lambda: sklearn_scores(frames))
    # The same at SCALE times the frames (the demonstrations repeated): both
    # sides' fixed costs per call (argument checks, dispatch) weigh less.
    big = [np.concatenate([x] * SCALE) for x in (v, mask, objs)]
    big_timings = recognition_seconds(big, (n_draws, 1))
    t_sk_big = _per_call(lambda: sklearn_scores(big[0][big[1]]))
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
    from mirror_neurons.inference.evaluate import recognize_sequences
    from mirror_neurons.inference.fit import fit
    from mirror_neurons.inference.presets import configure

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
    t_forward = _best_of(lambda: encoder(crops))
    # Image to decision with a fitted best model.
    fitted = fit(rec, config, key=jax.random.PRNGKey(0), progress=False)
    seqs = [s for s in rec.select(role="demonstration") if s.viewpoint != "v0"]
    files = [f for s in seqs for f in frame_files(s.frames)]
    recognize_sequences(fitted, seqs)  # compile

    def image_to_decision():
        ds._cache.clear()  # decode and segment again: no frame is served from memory
        recognize_sequences(fitted, seqs)

    def decode():
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(lambda f: cv2.imread(str(f), cv2.IMREAD_COLOR), files, chunksize=32))

    t_decision = _best_of(image_to_decision)
    t_decode = _best_of(decode)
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


#: The probe of `machine_capacity`: the first trials of seed 0's default
#: design, simulated (kinematics, rendering, noise, PNG files), the
#: largest kind of work in a sweep. 48 trials take about 7 s on a core;
#: rounds of 24 (about 3 s) gave 1.55x and 1.65x, rounds of 48 1.93x and
#: 1.89x (20 December 2026, idle 2-core AMD EPYC), so a round is long and
#: the capacity is the median of several.
PROBE_TRIALS = 48
PROBE_ROUNDS = 3


def _probe(core: int | None, trials: int) -> float:
    """Simulates the first `trials` trials of seed 0's default design into
    a temporary folder, on `core` alone if given -> its wall seconds."""
    from mirror_neurons.data import simulate as sim

    if core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, [core])
    config = SimulationConfig(write_masks=False)
    subjects, jobs, seeds = sim._design(0, config)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        for job, seed in list(zip(jobs, seeds, strict=True))[:trials]:
            sim._run_job(job, seed, subjects, config, tmp)
        return time.perf_counter() - t0


def capacity(alone: float, side_by_side: list[float]) -> float:
    """How many times one copy's work `len(side_by_side)` copies run side
    by side do in the time of the slowest (`alone`: one copy's seconds)."""
    return len(side_by_side) * alone / max(side_by_side)


def median_round(rounds: list[dict]) -> dict:
    """The round of median `capacity` (the lower middle of an even count)."""
    return sorted(rounds, key=lambda r: r["capacity"])[(len(rounds) - 1) // 2]


def machine_capacity(n: int, trials: int = PROBE_TRIALS, rounds: int = PROBE_ROUNDS) -> dict:
    """The parallel capacity of this machine's `n` cores, measured: one
    copy of a probe (`_probe`) alone on a core, then `n` copies side by
    side, one per core, each in its own spawned process; `rounds` times,
    and the round of median capacity is the answer (every round is kept in
    `rounds`). A schedule of independent tasks on these cores cannot beat
    the alone copy by more than `capacity`: the ceiling of any speedup on
    them, whatever the engine (n when the cores share nothing)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    cores_ = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pick = [cores_[k % len(cores_)] for k in range(n)] if cores_ else [None] * n
    done = []
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_probe, pick, [1] * n))  # imports and first calls, untimed
        for _ in range(rounds):
            alone = pool.submit(_probe, pick[0], trials).result()
            together = list(pool.map(_probe, pick, [trials] * n))
            done.append({"alone_seconds": alone, "side_by_side_seconds": together,
                         "capacity": capacity(alone, together)})  # fmt: skip
    return {"cores": n, "trials": trials, **median_round(done), "rounds": done}


def _cpu_seconds() -> float:
    """CPU seconds (user and system) of this process and of its children
    that have ended: a closed cluster's worker processes, the simulation's."""
    here = resource.getrusage(resource.RUSAGE_SELF)
    ended = resource.getrusage(resource.RUSAGE_CHILDREN)
    return here.ru_utime + here.ru_stime + ended.ru_utime + ended.ru_stime


def _account(workers: int, wall: float, cpu: float, sweep: dict) -> dict:
    """One run of `bench_sweep`: its times, and what its sweep.json says it compiled."""
    c = Compiled(**sweep["compiled"])
    compiling = c.compile_seconds + c.read_seconds + c.trace_seconds
    return {
        "workers": workers,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "cores_busy": cpu / wall,
        "task_seconds": sweep["task_seconds"],
        "seconds_by_kind": sweep["seconds_by_kind"],
        "tasks": sweep["tasks_run"],
        "compiled": sweep["compiled"],
        "compile_share": compiling / sweep["task_seconds"],
        # Without the persistent cache every read would have been a compile.
        "without_cache": {
            "programs": c.programs + c.cache_hits,
            "compile_seconds": c.compile_seconds + c.read_seconds + c.saved_seconds,
        },
    }


def bench_sweep(
    config: ReproduceConfig, workers: int, unpinned: bool = False, warm: bool = False
) -> tuple[dict, list[str]]:
    """`mirror reproduce` from nothing (an empty output folder and an empty
    compilation cache each time) in this process, then on the embedded
    cluster of `workers` worker processes: wall times, the speedup, and the
    share of the tasks' time spent compiling (XLA's compiles and cache
    reads, and tracing and lowering). The in-process run goes first, while
    this process has compiled nothing (its cache is chosen at its first
    compile). With `unpinned`, a third run on the cluster with its workers
    not pinned to their cores, each XLA then sizing its threads to all.
    With `warm`, a last run on the cluster into a new output folder with
    the compilation cache the cluster's first run left: a user's second
    reproduce.

    Each run's CPU seconds say how many cores it kept busy, and so what
    the cluster can gain at most: its own CPU work spread over `workers`
    cores without a gap takes no less than work / workers seconds, which
    bounds the speedup over the in-process run (`ceiling`). First, what
    the machine's cores do side by side (`machine_capacity`)."""
    machine = machine_capacity(workers)
    runs: dict = {}
    cluster = f"{workers} workers"
    cases = [("in-process", 0, True), (cluster, workers, True)]
    cases += [(f"{workers} workers, not pinned", workers, False)] if unpinned else []
    cases += [(f"{workers} workers, warm cache", workers, True)] if warm else []
    caches: dict[str, Path] = {}
    folders: list[Path] = []
    try:
        for name, n, pin in cases:
            tmp = Path(tempfile.mkdtemp(prefix="mirror-bench-sweep-"))
            folders.append(tmp)
            caches[name] = caches[cluster] if name.endswith("warm cache") else tmp / "jax-cache"
            settings = EngineSettings(workers=n, cache=str(caches[name]), pin=pin)
            t0, cpu0 = time.perf_counter(), _cpu_seconds()
            try:
                reproduce(tmp / "out", config, settings)
                wall, cpu = time.perf_counter() - t0, _cpu_seconds() - cpu0
                sweep = json.loads((tmp / "out" / "sweep.json").read_text())
            finally:
                shutil.rmtree(tmp / "out", ignore_errors=True)
            runs[name] = _account(n, wall, cpu, sweep)
    finally:
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)
    here, there = runs["in-process"], runs[cluster]
    speedup = here["wall_seconds"] / there["wall_seconds"]
    ceiling = here["wall_seconds"] / (there["cpu_seconds"] / workers)
    result = {
        "sweep": {
            "seeds": len(config.seeds),
            "runs": runs,
            "speedup": speedup,
            "ceiling": ceiling,
            "machine": machine,
            "goal_speedup": 1.6,
            "goal_seconds": 360.0,
        }
    }
    lines = [f"reproduce from nothing ({len(config.seeds)} seeds, {here['tasks']} tasks):"]
    for name, r in runs.items():
        c, before = r["compiled"], r["without_cache"]
        lines.append(
            f"  {name:<11} {r['wall_seconds']:7.0f} s ({r['task_seconds']:.0f} s in tasks); "
            f"compiled {c['programs']} programs in "
            f"{c['compile_seconds']:.0f} s, read {c['cache_hits']} from the cache in "
            f"{c['read_seconds']:.1f} s ({before['programs']} compiles, "
            f"{before['compile_seconds']:.0f} s, without it); compiling is "
            f"{100 * r['compile_share']:.0f} % of the tasks' time; {r['cpu_seconds']:.0f} CPU "
            f"seconds, {r['cores_busy']:.2f} cores busy"
        )
    lines.append(
        f"  speedup {speedup:.2f}x (goal >= 1.6x); {there['wall_seconds'] / 60:.1f} min on "
        f"{workers} workers (goal <= 6 min)"
    )
    kinds = ", ".join(f"{k} {v:.0f} s" for k, v in there["seconds_by_kind"].items())
    lines.append(f"  the {workers} workers' task seconds by kind: {kinds}")
    lines.append(
        f"  at most {ceiling:.2f}x: the cluster's {there['cpu_seconds']:.0f} CPU seconds take "
        f">= {there['cpu_seconds'] / workers:.0f} s on {workers} cores"
    )
    each = ", ".join(f"{r['capacity']:.2f}x" for r in machine["rounds"])
    lines.append(
        f"  this machine: {workers} copies of a simulation side by side do "
        f"{machine['capacity']:.2f}x the work of one alone ({machine['alone_seconds']:.1f} s "
        f"alone, {max(machine['side_by_side_seconds']):.1f} s side by side; the median of "
        f"{len(machine['rounds'])} rounds: {each})"
    )
    return result, lines
