"""The simulator against its reference painter on the same trials: the
recording's own path (`data.simulate.run_job`: every frame of a sequence
rendered at once by `render_frames`, its per-pixel loops compiled, the
sensor's noise drawn for the sequence at once, one lossless video a
sequence) and the reference (each frame rendered alone by `render`, the
whole-array painter, its noise drawn alone by the `normal` sensor and
written as a PNG with its hand mask), with the floor of PNG-encoding the
same frames. All are timed in CPU seconds of this process, in one run, on
the same heap (`machine.roomy_heap`), after one trial that loads the
compiled loops (once per process). The simulator with the reference's
sensor must give the reference's pixels; with its default sensor the
scene is the same and only the noise's draws differ."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from mirror_neurons.data import simulate as sim
from mirror_neurons.data import world
from mirror_neurons.data.recording import frames_at
from mirror_neurons.data.render import HAND, render
from mirror_neurons.data.sensor import SENSORS, record
from mirror_neurons.data.support.machine import roomy_heap

#: The simulator should make at least this many times the reference's frames per CPU-second.
GOAL_RATIO = 4.0


def reference_job(job, seed, subjects, config, root: Path) -> list[np.ndarray]:
    """One trial as the reference painter makes it (the same draws as
    `run_job`, frame by frame, with `config`'s sensor) -> its frames (BGR
    uint8), each written under `root` as a PNG with its hand mask."""
    rng = np.random.default_rng(seed)
    subject, obj, traj = sim._trajectory(job, rng, subjects, config)
    eyes = config.rig.cameras if job.kind == "demo" else config.rig.cameras[:1]
    rig = world.RigConfig(**{**config.rig.__dict__, "cameras": eyes})
    cams = world.rig_cameras(rig, job.azimuth, job.elevation, rng)
    lighting = config.lighting.draw(rng)
    yaw = float(rng.uniform(0.0, 90.0))
    frames = []
    for eye, cam in cams.items():
        bg = sim.scene_background(cam, rng)
        folder = root / f"{job.trial}-{eye}"
        folder.mkdir(parents=True)
        for t in range(len(traj.angles)):
            scene = world.hand_scene(traj, t, subject, obj, yaw)
            img, labels = render(scene, cam, bg, lighting, config.object_occludes)
            frame = record(img, config.noise_sd, rng, config.sensor)
            cv2.imwrite(str(folder / f"{t:03d}.png"), frame)
            cv2.imwrite(str(folder / f"{t:03d}-mask.png"), (labels == HAND).astype(np.uint8) * 255)
            frames.append(frame)
    return frames


def bench_simulator(trials: int = 48, seed: int = 0) -> dict:
    """Times `trials` trials spread over seed `seed`'s default recording
    (demonstrations and self-observation alike) made by the simulator (with
    its default sensor and with the reference's), by the reference painter
    and, for the floor, PNG-encoded only -> frames per CPU-second of each,
    and whether the simulator with the reference's sensor gave its pixels."""
    config = sim.SimulationConfig()
    reference_sensor = dataclasses.replace(config, sensor=SENSORS[1])
    subjects, jobs, seeds = sim.recording_design(seed, config)
    pick = np.linspace(0, len(jobs) - 1, trials).round().astype(int)

    def simulated(design, folder):
        t0 = time.process_time()
        for i in pick:
            sim.run_job(jobs[i], seeds[i], subjects, design, str(root / folder))
        return time.process_time() - t0

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        sim.run_job(jobs[pick[0]], seeds[pick[0]], subjects, config, str(root / "warm"))
        t_sim = simulated(config, "sim")
        t_same = simulated(reference_sensor, "same")
        t0 = time.process_time()
        with roomy_heap():  # as run_job's: the ratio is the renderer's and the writer's
            reference = [
                f
                for i in pick
                for f in reference_job(jobs[i], seeds[i], subjects, reference_sensor, root / "ref")
            ]
        t_ref = time.process_time() - t0
        t0 = time.process_time()
        for frame in reference:
            cv2.imencode(".png", frame)
        t_png = time.process_time() - t0
        made = _frames_of(root / "same", [jobs[i] for i in pick], config)
    n = len(reference)
    return {
        "trials": int(trials),
        "frames": n,
        "same_pixels": len(made) == n and all(map(np.array_equal, made, reference)),
        "simulator_frames_per_cpu_second": n / t_sim,
        "simulator_reference_sensor_frames_per_cpu_second": n / t_same,
        "reference_frames_per_cpu_second": n / t_ref,
        "png_encoding_frames_per_cpu_second": n / t_png,
        "ratio": t_ref / t_sim,
        "goal_ratio": GOAL_RATIO,
    }


def _frames_of(root: Path, jobs, config) -> list[np.ndarray]:
    """The frames `run_job` wrote under `root` for `jobs`, in their order."""
    out = []
    for job in jobs:
        eyes = config.rig.cameras if job.kind == "demo" else config.rig.cameras[:1]
        for eye in eyes:
            seq = f"{job.trial}-{eye}" if job.kind == "demo" else job.trial
            out += list(frames_at(root / "frames" / f"{seq}.avi"))
    return out


def simulator_lines(b: dict) -> list[str]:
    """`bench_simulator`'s results as the report's lines."""
    return [
        f"simulator on {b['trials']} trials ({b['frames']} frames), frames per CPU-second:",
        f"  simulator (render_frames, {SENSORS[0]} sensor, video)  "
        f"{b['simulator_frames_per_cpu_second']:7.0f}",
        f"  simulator, {SENSORS[1]} sensor                      "
        f"{b['simulator_reference_sensor_frames_per_cpu_second']:7.0f}",
        f"  reference painter (render, {SENSORS[1]} sensor, PNG)  "
        f"{b['reference_frames_per_cpu_second']:7.0f}  "
        f"-> {b['ratio']:.2f}x (goal >= {b['goal_ratio']:.0f}x)",
        f"  PNG encoding alone (floor)                     "
        f"{b['png_encoding_frames_per_cpu_second']:7.0f}",
        f"  the reference's pixels with its sensor: {'yes' if b['same_pixels'] else 'NO'}",
    ]
