"""Benchmarks, printed as ratios against a peer measured side by side in the
same run (never as timed unit tests).

- simulation of the default recording (goal: <= 60 s on 2 cores);
- feature extraction against OpenCV merely decoding the same PNG frames
  (the floor): goal >= 2,000 frames/s.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2

from mirror_neurons.data.features import SegmentationConfig, extract_raw, frame_features
from mirror_neurons.data.recording import frame_files, load_recording
from mirror_neurons.data.simulate import SimulationConfig, simulate


def _best_of(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_features(files: list[Path], workers: int) -> dict:
    """Frames per second of decoding alone, features alone, and both."""
    config = SegmentationConfig()
    frames = [cv2.imread(str(f), cv2.IMREAD_COLOR) for f in files]
    n = len(files)

    def decode():
        with ThreadPoolExecutor(workers) as pool:
            return list(
                pool.map(lambda f: cv2.imread(str(f), cv2.IMREAD_COLOR), files, chunksize=32)
            )

    def features():
        extract_raw(frames, config, workers=workers)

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
    t_both = _best_of(decode_and_features)
    return {
        "frames": n,
        "workers": workers,
        "decode_fps": n / t_dec,
        "features_fps": n / t_feat,
        "decode_and_features_fps": n / t_both,
        "features_cost_vs_decode": t_feat / t_dec,
        "pipeline_cost_vs_decode": t_both / t_dec,
    }


def run_benchmarks(args) -> tuple[dict, str]:
    """Runs every benchmark -> (results, human-readable text)."""
    workers = os.cpu_count() or 1
    results: dict = {"cores": workers}
    lines = [f"benchmarks on {workers} cores"]
    tmp = Path(tempfile.mkdtemp(prefix="mirror-bench-"))
    try:
        rec_path = tmp / "recording"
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
            f"{n_frames} frames in {t_sim:.1f} s ({n_frames / t_sim:.0f} frames/s); goal <= 60 s"
        )
        files = [f for s in rec.sequences for f in frame_files(s.frames)]
        files = (files * (args.frames // max(len(files), 1) + 1))[: args.frames]
        feat = bench_features(files, workers)
        results["features"] = feat
        lines += [
            f"features on {feat['frames']} PNG frames, {workers} threads:",
            f"  decode only (floor)     {feat['decode_fps']:9.0f} frames/s",
            f"  features, decoded input {feat['features_fps']:9.0f} frames/s (goal >= 2000)",
            f"  decode + features       {feat['decode_and_features_fps']:9.0f} frames/s",
            f"  features cost {feat['features_cost_vs_decode']:.2f}x decoding; whole pipeline "
            f"{feat['pipeline_cost_vs_decode']:.2f}x decoding",
        ]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return results, "\n".join(lines)
