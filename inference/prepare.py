"""From a recording to the model's data: the training rows, their visual
features (PCA or learned), standardised arrays, the provisional motor
guesses and the sized model configuration (`Prepared`)."""

from __future__ import annotations

import csv
from typing import NamedTuple

import jax
import numpy as np

from mirror_neurons.data.features import FeaturePipeline
from mirror_neurons.data.hand import INCLINATION_CHANNELS
from mirror_neurons.data.landmarks import require_estimator
from mirror_neurons.data.recording import Recording, RecordingError, SequenceInfo, read_motor
from mirror_neurons.data.support.console import log
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference import prng
from mirror_neurons.inference.init import heldout_choice, lacks_glove, provisional_motor
from mirror_neurons.inference.settings import OWN_GRASPS_IF_PRESENT, FitConfig
from mirror_neurons.model.config import ModelConfig, sized
from mirror_neurons.model.joint import ModelData


class Prepared(NamedTuple):
    """What a fit conditions on and how the model is sized.

    - `config`: the fit's settings with `inclination` resolved (`"on"` or
      `"off"`) against the recording.
    - `data`: the standardised arrays (`model.joint.ModelData`).
    - `model`: the sized model configuration.
    - `labels`, `pipeline`, `whiten`, `motor`: what recognition needs to read
      new frames the same way (`motor` is None on the visual route).
    - `selection`: diagnostics of the choices made before the fit.
    - `demo_trial`: each demonstration sequence's trial (an id; the eyes of
      a binocular trial share one), indexed like `data.demo_seq`.
    """

    config: FitConfig
    data: ModelData
    model: ModelConfig
    labels: ds.Labels
    pipeline: FeaturePipeline
    whiten: ds.Standardiser
    motor: ds.Standardiser | None
    selection: dict
    demo_trial: np.ndarray


def resolve_inclination(
    config: FitConfig, selfs: list[SequenceInfo], progress: bool = True
) -> FitConfig:
    """`config` with `inclination` `"on"` or `"off"`: `"if-present"` becomes
    `"on"` where every self-observation glove has the inclination columns
    and `"off"` otherwise (with a one-line notice); `"on"` is refused, naming
    the columns and the first file, where one lacks them."""
    wanted = config.data.inclination
    if config.features != "motor" or wanted == "off":
        return config.replace(inclination="off")  # (no map, or none asked for)
    for s in selfs:
        with open(s.motor, newline="", encoding="utf-8") as f:
            header = [h.strip() for h in next(csv.reader(f), [])]
        missing = [c for c in INCLINATION_CHANNELS if c not in header]
        if missing and wanted == "on":
            raise RecordingError(
                f"{s.motor}: motor file lacks column(s) {', '.join(missing)}, which a fit of "
                "the hand's inclination reads (inclination on; if-present falls back)"
            )
        if missing:
            if progress:
                log(
                    f"fit: {s.motor} has no inclination columns ({', '.join(missing)}): "
                    "the motor state is the 15 flexion angles"
                )
            return config.replace(inclination="off")
    return config.replace(inclination="on")


def check_inputs(
    recording: Recording, config: FitConfig, progress: bool = True
) -> tuple[FitConfig, list[SequenceInfo], list[SequenceInfo]]:
    """Refuses what a fit of `config` cannot use in `recording`, before any
    work: viewpoints it lacks, no demonstrations to fit on, no
    self-observation for the map, glove columns the configuration reads and
    the recording lacks. Returns `config` with `own_grasps` and `inclination` resolved
    (`resolve_inclination`), the self-observation rows the map learns from
    (none on the visual route) and the demonstration rows."""
    if config.vision.landmarks:
        require_estimator()
    selfs, demos = ds.select_training(recording, config.data.viewpoints)
    if config.features != "motor":
        selfs = []  # the appearance-only baseline has no map to learn
    elif not selfs:
        raise ValueError(f"{recording.root}: no self-observation rows to learn the map from")
    own = [s for s in selfs if s.role == "own"]
    if config.data.own_grasps in OWN_GRASPS_IF_PRESENT:
        if not own and progress:
            log(
                f"fit: {recording.root} has none of the learner's own grasps (actor=self, a "
                "motor file and a grasp): the likelihoods learn from others' demonstrations"
            )
        config = config.replace(
            own_grasps=OWN_GRASPS_IF_PRESENT[config.data.own_grasps] if own else "map"
        )
    if config.data.own_grasps != "map":
        if not own:
            raise ValueError(
                f"{recording.root}: own_grasps={config.data.own_grasps} needs the learner's own "
                "grasps (rows with actor=self, a motor file and a grasp; format 1.1), and the "
                "recording has none"
            )
        demos = demos + own  # after the others': their grasps' labels stay first
    return resolve_inclination(config, selfs, progress), selfs, demos


def prepare(
    recording: Recording, config: FitConfig, *, key: jax.Array, progress: bool = True
) -> Prepared:
    """Features and standardised model data of the training rows.

    `key` drives the choices made before the fit: the provisional map (when
    demonstration frames lack the glove) and the held-out choice of K."""
    key_guess, key_k = prng.split(key)
    config, selfs, demos = check_inputs(recording, config, progress)
    motor_route = config.features == "motor"
    use_glove = config.data.use_demo_glove
    missing = [s.sequence for s in demos if s.motor is None] if motor_route and use_glove else []
    vision = config.vision
    labels = ds.labels_of(demos)
    # An own grasp is read once, among self-observation (`check_inputs`
    # appends it to the demonstrations too).
    unique = [s for s in demos if s.role != "own"]
    raws = ds.raw_features(selfs + unique, vision.reader, progress)
    at = {s.sequence: i for i, s in enumerate(selfs + unique)}
    raws = raws + [raws[at[s.sequence]] for s in demos[len(unique) :]]
    channels = config.motor_channels
    if vision.landmarks:
        pipe, whiten = ds.fit_landmark_features(raws[: len(selfs) + len(unique)], vision.reader)
    elif vision.learned_features:
        # A key of its own (folded in, not split off), so that the other
        # choices' keys are those of a fit on the study's features.
        pipe, whiten = ds.fit_learned_features(
            raws[: len(selfs)],
            [read_motor(s, channels) for s in selfs],
            vision.segmentation,
            vision.encoder,
            key=jax.random.fold_in(key, 1),
            progress=progress,
        )
    else:
        pipe, whiten = ds.fit_features(
            raws[: len(selfs) + len(unique)], vision.n_pca, vision.segmentation
        )
    proj = ds.project(raws, pipe, whiten)
    self_feats = ds.sequence_features(selfs, proj[: len(selfs)], with_motor=True, joints=channels)
    own = np.array([s.role == "own" for s in demos])
    demo_feats = ds.sequence_features(
        demos, proj[len(selfs) :], with_motor=motor_route and use_glove, joints=channels,
        always=own,
    )  # fmt: skip
    motor = None
    if motor_route:
        # (an own grasp's glove once: it is among self-observation too)
        others = [f for f, o in zip(demo_feats, own, strict=True) if not o]
        glove = [f.m for f in self_feats + others if f.m is not None]
        motor = ds.Standardiser.fit(np.concatenate(glove))
        if missing and progress:
            log(f"fit: {len(missing)} demonstrations without glove: their motor states are latent")
    data = ds.build_model_data(
        self_feats, demo_feats, demos, labels, motor, config.data.window, use_demo_glove=use_glove,
        own=own, others_read=config.data.own_grasps != "only",
    )  # fmt: skip
    engine = config.inference.inference
    settings = config.model
    if engine != "classical" and lacks_glove(config.features, data):
        # (the classical route makes its guesses with the map it trains itself)
        data = data._replace(demo_guess=provisional_motor(key_guess, data, settings.n_hidden))
    selection = {}
    n_components = settings.n_components
    if config.inference.heldout_components and engine != "classical" and n_components > 1:
        n_components, per_cell = heldout_choice(key_k, data, demos, config.features, n_components)
        selection = {"heldout_components_per_cell": per_cell}
        if progress:
            log(f"fit: {n_components} components at most per cell (held-out trials)")
    model_config = sized(
        settings,
        n_grasps=len(labels.grasps),
        n_objects=len(labels.objects),
        cells=labels.cells,
        n_dims=len(channels) if motor_route else pipe.n_features,
        n_inputs=pipe.n_features,
        n_components=n_components,
        map_layers=tuple(settings.map_layers),
        heteroscedastic=settings.heteroscedastic and motor_route,
        # Subsamples are for SVI's stochastic gradients; NUTS needs the exact density.
        self_batch=config.inference.self_batch if engine == "svi" else None,
    )
    return Prepared(
        config, data, model_config, labels, pipe, whiten, motor, selection, ds.trial_ids(demos)
    )
