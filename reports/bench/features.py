"""Feature extraction against OpenCV merely decoding the same PNG frames
(the floor), the learned features against the PCA projection, and the
pretrained hand-pose estimator against decoding."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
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
from mirror_neurons.data.landmarks import estimator_installed, landmark_features
from mirror_neurons.reports.bench.timing import best_of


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

    t_dec = best_of(decode)
    t_feat = best_of(features)
    t_ours = best_of(features_ours)
    t_both = best_of(decode_and_features)
    # The last step of each pipeline on the same crops: the study's PCA
    # projection, and the learned features' network (its speed does not
    # depend on its weights, so an untrained one is timed).
    raw = extract_raw(frames, config, workers=workers)
    crops = raw.values[raw.found]
    pca = fit_pca(crops, 15)
    encoder = ConvEncoder(EncoderConfig(), config.crop_size, _untrained_params(config.crop_size))
    encoder(crops[:1])  # compile once
    t_pca = best_of(lambda: pca.transform(crops))
    t_enc = best_of(lambda: encoder(crops))
    out = {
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
    return out | bench_landmarks(files)


#: Frames the estimator reads in its benchmark (it costs some 20 ms a frame).
LANDMARK_FRAMES = 200


def bench_landmarks(files: list[Path]) -> dict:
    """The pretrained hand-pose estimator's frames per second on one thread
    (a fresh reading: no cache), against decoding the same files on one
    thread; {} without the estimator (`make peers`)."""
    if not estimator_installed():
        return {}
    files = files[:LANDMARK_FRAMES]
    t_dec = best_of(lambda: [cv2.imread(str(f), cv2.IMREAD_COLOR) for f in files])
    some = np.stack([cv2.imread(str(f), cv2.IMREAD_COLOR) for f in files])
    landmark_features(some[:1])  # the estimator's graph is built once per thread
    t = best_of(lambda: landmark_features(some), repeats=1)
    return {"landmarks_fps": len(files) / t, "landmarks_cost_vs_decode": t / t_dec}


def _untrained_params(crop_size: int) -> dict:
    import jax

    params = init_params(jax.random.PRNGKey(0), crop_size, 15, EncoderConfig())
    return {k: np.asarray(v) for k, v in params.items()}
