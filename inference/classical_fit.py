"""The study's classical route end to end: backprop trains the 15 per-joint
networks on self-observation (and demonstrators' glove, where worn), EM
with BIC fits each cell's mixture to what the trained map makes of the
demonstrations, and the affordance prior is the study's relative
frequencies. A point estimate (one "draw"), the reference for the
Bayesian routes; its algorithms live in `inference.classical`.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from mirror_neurons.data.recording import Recording
from mirror_neurons.inference import prng
from mirror_neurons.inference.affordance import by_object_and_grasp, label_counts
from mirror_neurons.inference.classical import fit_gmm_bic, forward_rows, train_vmm_backprop
from mirror_neurons.inference.fitted import FittedModel, evidence_dependence, map_error
from mirror_neurons.inference.init import lacks_glove, mixture_targets
from mirror_neurons.inference.prepare import prepare
from mirror_neurons.inference.settings import FitConfig


def fit_classical(
    recording: Recording, config: FitConfig, *, key, origin: dict | None = None,
    progress: bool = True,
) -> FittedModel:  # fmt: skip
    """The study's route end to end (see the module docstring); `origin` as
    `inference.fit.fit` records it."""
    t0 = time.perf_counter()
    key_prep, key = prng.split(key)
    prep = prepare(recording, config, key=key_prep, progress=progress)
    config, data, model_config, labels = prep.config, prep.data, prep.model, prep.labels
    motor = prep.motor
    key_gmm, key_vmm = prng.split(key)
    diag: dict = {"inference": "classical"}
    vmm: dict = {}
    if config.features == "motor":
        sv = np.concatenate(
            [
                np.asarray(data.self_v),
                np.asarray(data.demo_v)[np.asarray(data.demo_glove & data.demo_seen)],
            ]
        )
        sm = np.concatenate(
            [
                np.asarray(data.self_m),
                np.asarray(data.demo_m)[np.asarray(data.demo_glove & data.demo_seen)],
            ]
        )
        res = train_vmm_backprop(key_vmm, sv, sm, model_config.n_hidden)
        w = res.weights
        resid = forward_rows(w, sv) - sm
        vmm = {
            "w1": np.transpose(np.asarray(w.w1), (2, 1, 0)),
            "b1": np.asarray(w.b1).T,
            "w2": np.asarray(w.w2).T,
            "b2": np.asarray(w.b2),
            "noise": resid.std(axis=0),
        }
        diag["backprop"] = {
            "epochs": res.epochs,
            "final_mse": float(res.mse[-1]),
            "reached_target": bool(res.mse.min() <= 0.01),
        }
        if progress:
            print(
                f"backprop: {res.epochs} epochs, final MSE {res.mse[-1]:.3f} (target 0.01)",
                file=sys.stderr,
            )
        if lacks_glove(config.features, data):
            # The study's order: EM on what its trained map makes of the frames.
            guess = forward_rows(w, data.demo_v)
            data = data._replace(demo_guess=guess)
    k_max = model_config.n_components
    c, d = model_config.n_cells, model_config.n_dims
    weights = np.zeros((c, k_max))
    loc = np.zeros((c, k_max, d))
    scale = np.ones((c, k_max, d))
    chosen = {}
    target, usable = mixture_targets(config.features, data)
    deconvolve = data.demo_guess is not None and not np.asarray(data.demo_glove).any()
    if config.features == "motor" and model_config.demo_noise == "learned":
        # Mixtures fitted to the readings hold their noise; fitted to the glove,
        # the readings add the map's.
        vmm["demo_noise"] = np.zeros_like(vmm["noise"]) if deconvolve else vmm["noise"]
    for cell, kk in zip(range(c), prng.split(key_gmm, c), strict=True):
        x = target[(np.asarray(data.demo_cell) == cell) & usable]
        if len(x) < 2:
            raise ValueError(f"cell {labels.cells[cell]} has {len(x)} usable frames: EM needs more")
        gmm, bics = fit_gmm_bic(kk, x, k_max)
        k = len(gmm.weights)
        var = gmm.variances
        if deconvolve and model_config.demo_noise == "map":
            # Fitted to the map's outputs, the mixture already holds the map's
            # noise, which recognition adds again: take it out (floored). With
            # the demonstrations' own noise (`demo_noise="learned"`) the mixture
            # fitted to their readings holds it, as in the study, and
            # recognition adds none (`demo_noise` zero).
            var = np.maximum(var - vmm["noise"] ** 2, 0.05 * var)
        weights[cell, :k], loc[cell, :k], scale[cell, :k] = gmm.weights, gmm.means, np.sqrt(var)
        weights[cell, k:] = 1e-30  # unused slots carry no weight
        g, o = labels.cells[cell]
        chosen[f"{labels.grasps[g]}/{labels.objects[o]}"] = {"components": k, "bic": bics}
    counts, objects = label_counts(model_config, data)
    pi = counts / counts.sum(axis=1, keepdims=True)  # the study's relative frequencies
    rho = objects / objects.sum()
    draws = {"pi": pi, "rho": rho, "weights": weights, "loc": loc, "scale": scale} | vmm
    diag["bic"] = chosen
    draws = {k: np.asarray(v, np.float32)[None, None] for k, v in draws.items()}
    draft = FittedModel(
        config=config,
        model_config=model_config,
        labels=labels,
        pipeline=prep.pipeline,
        whiten=prep.whiten,
        motor=motor,
        draws=draws,
        diagnostics={},
        origin=origin or {"preset": None, "overrides": {}},
    )  # what the diagnostics below read; the model is built with them
    diag["seconds"] = time.perf_counter() - t0
    diag["modes"] = {k: float(v["components"]) for k, v in chosen.items()}
    diag["evidence"] = evidence_dependence(draft, data, prep.demo_trial)
    diag["pi_mean"] = by_object_and_grasp(labels, pi)
    if config.features == "motor":
        diag["map_train"] = map_error(
            draft, np.asarray(data.self_v), motor.invert(np.asarray(data.self_m))
        )
    return dataclasses.replace(draft, diagnostics=diag)
