"""mirror-neurons: grasp recognition the way area F5 is thought to do it.

What is seen is mapped into what one's own hand would do (a Bayesian
visuo-motor map learned by watching one's own hand), and the grasp is
decided there, under an affordance prior: one numpyro generative model,
fitted jointly. The public surface::

    import jax
    import mirror_neurons as mn

    rec = mn.simulate("rec", seed=0, config=mn.SimulationConfig.tiny())
    model = mn.fit(rec, preset="study", key=jax.random.key(0))
    mn.recognize(model, rec)      # per-sequence grasp posteriors
    mn.evaluate(model, rec)       # accuracy, ECE, confusion, ...

The subpackages hold the rest: `mirror_neurons.data` (recordings, the
simulated world, visual features), `mirror_neurons.model` (the generative
model), `mirror_neurons.inference` (fitting, recognition, evaluation, model
folders) and `mirror_neurons.reports` (the study's reproduction, the CLI).
"""

from __future__ import annotations

import os
from pathlib import Path

from mirror_neurons.data.support.xla import use_compile_level

use_compile_level()  # before JAX's CPU backend starts, which reads XLA_FLAGS then

from mirror_neurons.data.recording import Recording, RecordingError, load_recording
from mirror_neurons.data.simulate import SimulationConfig
from mirror_neurons.data.simulate import simulate as _simulate
from mirror_neurons.inference.evaluate import evaluate
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.fitted import FittedModel
from mirror_neurons.inference.presets import PRESETS, Preset, configure
from mirror_neurons.inference.recognize import Recognition
from mirror_neurons.inference.sequences import recognize_sequences as _recognize_sequences
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.inference.store import ModelFileError, load_model, save_model

__all__ = [
    "FitConfig",
    "FittedModel",
    "ModelFileError",
    "PRESETS",
    "Preset",
    "Recognition",
    "Recording",
    "RecordingError",
    "SimulationConfig",
    "configure",
    "evaluate",
    "fit",
    "load_model",
    "load_recording",
    "presets",
    "recognize",
    "save_model",
    "simulate",
]


def simulate(
    out: str | os.PathLike,
    seed: int = 0,
    config: SimulationConfig | None = None,
    *,
    force: bool = False,
    progress: bool = True,
) -> Recording:
    """Simulates a recording into the folder `out` (see
    `mirror_neurons.data.simulate.simulate`) and loads it."""
    path = _simulate(
        Path(out), seed=seed, config=config or SimulationConfig(), force=force, progress=progress
    )
    return load_recording(path)


def recognize(model: FittedModel, recording: Recording) -> Recognition:
    """Posterior grasp probabilities (mean, 94 % interval, decision, whether
    uncertain) of every sequence of `recording`, in its order (what
    `mirror recognize` prints)."""
    return _recognize_sequences(model, list(recording.sequences))


def presets() -> dict[str, str]:
    """The named fit configurations: name -> one-line summary."""
    return {name: p.summary for name, p in PRESETS.items()}
