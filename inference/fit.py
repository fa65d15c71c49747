"""Fitting the joint model: SVI (the fast default), NUTS (the reference) or
the study's classical route, from a named preset (`inference.presets`) or
a configuration (`inference.settings.FitConfig`).

The Bayesian routes condition one log density (`model.joint.grasp_model`)
on self-observation and demonstrations together; nothing is fitted in
stages. The study's classical route (EM + backprop) lives in
`inference.classical_fit`.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from mirror_neurons.data.recording import Recording
from mirror_neurons.data.support.console import log
from mirror_neurons.inference import prng
from mirror_neurons.inference.affordance import affordance_summary, conjugate_posterior
from mirror_neurons.inference.calibrate import own_grasp_temper
from mirror_neurons.inference.classical_fit import fit_classical
from mirror_neurons.inference.fitted import FittedModel, evidence_dependence, map_error, modes
from mirror_neurons.inference.nuts import fit_nuts, warn_on_diagnostics
from mirror_neurons.inference.prepare import prepare
from mirror_neurons.inference.presets import resolve
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.inference.svi import fit_svi


def fit(
    recording: Recording,
    config: FitConfig | None = None,
    *,
    key: jax.Array,
    preset: str | None = None,
    overrides: dict | None = None,
    origin: dict | None = None,
    progress: bool = True,
) -> FittedModel:
    """Fits the joint model to a recording.

    **Arguments:**

    - `recording`: self-observation rows train the map; demonstration rows
      (in the configuration's `viewpoints` when given) the affordance prior
      and the likelihoods. What a fit of the configuration cannot use is
      refused before any work (`inference.prepare.check_inputs`).
    - `config`: how; or else `preset`, a name of `inference.presets.PRESETS`
      (default `"best"`), with `overrides` (flat setting names to values,
      `FitConfig.keys()`). The fitted model records the preset and overrides;
      with `config`, `origin` says where it came from (as
      `inference.presets.resolve` returns it; default: given directly).
    - `key`: the PRNG key; the same key gives the same fit.
    """
    if config is not None and (preset is not None or overrides):
        raise ValueError("fit takes either config or preset (and overrides), not both")
    if config is None:
        config, origin = resolve(preset, overrides)
    origin = origin or {"preset": None, "overrides": {}}
    if config.inference.inference == "classical":
        return fit_classical(recording, config, key=key, origin=origin, progress=progress)
    key_prep, key = prng.split(key)
    prep = prepare(recording, config, key=key_prep, progress=progress)
    config, data, model_config = prep.config, prep.data, prep.model
    engine = config.inference.inference
    if progress:
        log(
            f"fit: {len(data.seq_grasp)} demonstrations, {data.demo_v.shape[0]} demo frames, "
            f"{data.self_v.shape[0]} self-observation frames; {engine}"
        )
    runner = fit_svi if engine == "svi" else fit_nuts
    draws, diag = runner(key, model_config, data, config.inference, progress)
    draft = FittedModel(
        config=config,
        model_config=model_config,
        labels=prep.labels,
        pipeline=prep.pipeline,
        whiten=prep.whiten,
        motor=prep.motor,
        draws=draws,
        diagnostics={},
        origin=origin,
    )  # what the diagnostics below read; the model is built with them
    diag["modes"] = modes(draft)
    diag["evidence"] = evidence_dependence(draft, data, prep.demo_trial)
    if config.recognition.temper == "own":
        own = recording.select(role="own")
        if not own and progress:
            log(f"fit: {recording.root} has none of the learner's own grasps: temper stays 1")
        diag["evidence"]["temper"] = own_grasp_temper(
            dataclasses.replace(draft, diagnostics=diag), own
        )
    diag["n_components"] = model_config.n_components
    diag |= prep.selection
    pi, _ = conjugate_posterior(model_config, data)  # exact, whichever the inference
    diag |= affordance_summary(prep.labels, pi)
    if config.features == "motor":
        sv, sm = np.asarray(data.self_v), prep.motor.invert(np.asarray(data.self_m))
        diag["map_train"] = map_error(draft, sv, sm)
    if engine == "nuts":
        diag["warnings"] = warn_on_diagnostics(diag)
    return dataclasses.replace(draft, diagnostics=diag)
