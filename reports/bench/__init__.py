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
  on 2 cores, and <= 6 minutes);
- `--against REV` alone: `mirror reproduce` from nothing, this package
  beside the package of commit REV of its own history, each in a process of
  its own (goal: at most a third of the peer's CPU seconds).

One module per benchmark (`features`, `model`, `sweep`, `against`); `timing` is how
they time; `run_benchmarks` runs what `BenchOptions` asks for.
"""

from __future__ import annotations

import importlib.util
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from mirror_neurons.data.recording import frame_files, load_recording
from mirror_neurons.data.simulate import SimulationConfig, simulate
from mirror_neurons.data.support.machine import cores
from mirror_neurons.reports.bench.against import bench_against
from mirror_neurons.reports.bench.features import bench_features
from mirror_neurons.reports.bench.model import bench_best, bench_model
from mirror_neurons.reports.bench.simulator import bench_simulator, simulator_lines
from mirror_neurons.reports.bench.sweep import bench_sweep
from mirror_neurons.reports.studies.experiments import TINY, ReproduceConfig


@dataclass(frozen=True)
class BenchOptions:
    """What `mirror bench` is asked to measure (its options, `mirror bench --help`)."""

    frames: int = 3000
    skip_simulate: bool = False
    recording: str | None = None
    skip_model: bool = False
    sweep: bool = False
    tiny: bool = False
    unpinned: bool = False
    warm: bool = False
    against: str | None = None


class MissingPeer(RuntimeError):
    """A benchmark's peer library is not installed."""


def run_benchmarks(args: BenchOptions) -> tuple[dict, str]:
    """Runs every benchmark -> (results, human-readable text). The model
    benchmarks' peer is scikit-learn, the `bench` extra: without it they are
    refused before any work (`MissingPeer`)."""
    if args.against is not None:
        results, lines = bench_against(args.against, tiny=args.tiny)
        return results, "\n".join(lines)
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
            # Images, which the feature benchmarks read one file at a time.
            if args.skip_simulate:
                config = SimulationConfig(trials=(("box", 4),), n_babble=8, frame_format="png")
            else:
                config = SimulationConfig(frame_format="png")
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
            results["simulator"] = bench_simulator(12 if args.skip_simulate else 48)
            lines += simulator_lines(results["simulator"])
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
        if "landmarks_fps" in feat:
            lines.append(
                f"  the pretrained hand-pose estimator (MediaPipe, one thread) "
                f"{feat['landmarks_fps']:9.0f} frames/s ({feat['landmarks_cost_vs_decode']:.0f}x "
                "decoding)"
            )
        else:
            lines.append("  the pretrained hand-pose estimator: not installed (make peers)")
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
