"""The joint model's structure and priors: each setting declared once.

`ModelSettings` is what a user chooses (the route, the mixtures' size and
prior, the map's architecture and priors). `ModelConfig` is those settings
plus the sizes a recording decides (grasps, objects, cells, dimensions) and
the one inference setting the model's density itself reads (`self_batch`).
The fit builds a `ModelConfig` from a `ModelSettings` with `sized`; nothing
copies the fields by hand.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from mirror_neurons.data.support.validate import at_least

#: The routes: classify in motor space through the map, or on appearance alone.
ROUTES = ("motor", "visual")
#: What measures the map's readings of others' demonstrations: a noise of their
#: own, learned from them, or the map's noise learned on self-observation.
DEMO_NOISES = ("learned", "map")


@dataclass(frozen=True)
class ModelSettings:
    """Structure and priors of the joint model (`model.joint.grasp_model`).

    **Arguments:**

    - `features`: `"motor"` (classify in motor space through the map) or
      `"visual"` (the appearance-only baseline: mixtures on v, no map).
    - `n_components`: the most mixture components per cell (K).
    - `mode_concentration`: total Dirichlet concentration over the K
      weights; below 1 it is sparse and switches surplus components off.
    - `affordance_concentration`: Dirichlet concentration of each pi[o];
      None (the default) learns it, shared by the objects, under an
      `Exponential(affordance_rate)` prior (whose mean 1 is the flat
      Dirichlet: `model.joint.HierarchicalDirichlet`).
    - `n_hidden`: hidden tanh units per joint network (the study's 5).
    - `map_layers`: hidden widths of one shared tanh network over all joints
      (ours, e.g. `(64, 32)`); empty: the study's per-joint networks of
      `n_hidden` units.
    - `heteroscedastic`: the map's noise depends on the frame, log-linearly
      in its visual features within a bound (`model.vmm.frame_noise`), so
      that the map can say where it reads the hand badly; its weights
      `noise_w (D_in, J)` have prior `N(0, noise_w_scale / sqrt(D_in))`.
      Ignored on the visual route (there is no map).
    - `shared_offset`: model a per-sequence offset of the map's error, shared
      by the sequence's frames (off by default: `reports/findings.md`,
      "Calibration"); `offset_scale` its half-normal prior scale.
    - `loc_scale`: prior scale of mixture means (data are standardised).
    - `scale_loc`, `scale_sd`: log-normal prior of mixture standard deviations.
    - `weight_scale`: prior scale of the map's weights (times 1/sqrt(fan-in)).
    - `noise_scale`: half-normal prior scale of the map's per-joint noise.
    - `demo_noise`: the noise of the map's readings of others' demonstrations.
      `"map"` (the default): the map's noise learned on self-observation
      measures them too. `"learned"`: one per joint of their own,
      `demo_noise`, learned from those readings (and their glove where worn)
      with the map's noise's prior; the self-observation noise then weighs
      only self-observation. It weighs the joints as the readings' own spread
      does, but learns that spread on the training viewpoint's readings,
      which the map, free to move, clusters; why it is not the default is
      measured in `reports/findings.md` ("The routes on both worlds").
    - `cut_feedback`: the map and its noise learn from self-observation (and
      any glove) alone; the readings of demonstrations without a glove train
      the mixtures (and `demo_noise`) but do not move the map, as in the
      study, where the map was trained before the classifier. A cut model
      (Plummer 2015, Statistics and Computing 25:37), written as a stop of the
      gradient in the density, so only for SVI (measured in
      `reports/findings.md`, "The routes on both worlds").
    - `map_error_rank`: R > 0 gives the map's error a part shared across
      joints, covariance `error_factor error_factor'` (J x R, prior
      N(0, noise_scale / sqrt(R)) per entry) on top of each joint's noise,
      wherever the map is measured or read (self-observation, gloves, the
      demonstrations' readings, recognition, the predictive checks): the
      map errs on many joints at once, which Exp IV's predictive check of
      the closure shows. 0 (the default): diagonal. With `heteroscedastic`,
      the diagonal is each frame's own noise. Measured as the `error-rank-*`
      levers (`reports/findings.md`, "The routes on both worlds").
    """

    features: str = "motor"
    n_components: int = 5
    mode_concentration: float = 0.5
    affordance_concentration: float | None = None
    affordance_rate: float = 1.0
    n_hidden: int = 5
    loc_scale: float = 2.0
    scale_loc: float = -1.0
    scale_sd: float = 0.75
    weight_scale: float = 1.0
    noise_scale: float = 0.5
    offset_scale: float = 0.5
    shared_offset: bool = False
    map_layers: tuple[int, ...] = ()
    heteroscedastic: bool = False
    noise_w_scale: float = 0.5
    demo_noise: str = "map"
    cut_feedback: bool = False
    map_error_rank: int = 0

    def __post_init__(self):
        if self.features not in ROUTES:
            raise ValueError(f"features must be 'motor' or 'visual', not {self.features!r}")
        if self.demo_noise not in DEMO_NOISES:
            raise ValueError(f"demo_noise must be 'learned' or 'map', not {self.demo_noise!r}")
        if self.affordance_concentration is not None and not self.affordance_concentration > 0:
            raise ValueError(
                f"affordance_concentration must be positive, not {self.affordance_concentration!r} "
                "(leave it unset to learn it)"
            )
        if self.heteroscedastic and self.shared_offset:
            raise ValueError(
                "a frame-dependent map noise (heteroscedastic) needs no shared offset "
                "(shared_offset)"
            )
        at_least(1, n_components=self.n_components, n_hidden=self.n_hidden)
        at_least(0, map_error_rank=self.map_error_rank)
        if self.map_error_rank and self.shared_offset:
            raise ValueError(
                "a map error shared across joints (map_error_rank) is the frames' own: it takes "
                "no offset shared by a sequence's frames (shared_offset)"
            )
        if any(int(w) < 1 for w in self.map_layers):
            raise ValueError(f"map_layers must be positive widths, not {self.map_layers}")


@dataclass(frozen=True, kw_only=True)
class ModelConfig(ModelSettings):
    """`ModelSettings` sized for one recording's training data.

    - `n_grasps`, `n_objects`: labels seen in training.
    - `cells`: `(grasp, object)` of each cell, the pairs seen in training.
    - `n_dims`: dimension the mixtures live in (motor channels, or PCA).
    - `n_inputs`: visual features fed to the map.
    - `self_batch`: self-observation frames per SVI step, a random subsample
      whose log density is scaled up to all of them (None: every frame).
      Needs `shared_offset=False` (frames are then independent given the map).
    """

    n_grasps: int
    n_objects: int
    cells: tuple[tuple[int, int], ...]
    n_dims: int
    n_inputs: int
    self_batch: int | None = None

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    def subsamples_self(self, nb: int) -> bool:
        """Whether SVI subsamples `nb` self-observation rows (`self_batch`)."""
        batch = self.self_batch
        return bool(nb and batch and batch < nb and not self.shared_offset)

    @property
    def settings(self) -> ModelSettings:
        """The user's settings, without the sizes."""
        return ModelSettings(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(ModelSettings)}
        )


def sized(settings: ModelSettings, **sizes) -> ModelConfig:
    """`settings` with the sizes of a recording (`ModelConfig`'s own fields);
    a size may also replace a setting (the fit's choice of `n_components`)."""
    values = {f.name: getattr(settings, f.name) for f in dataclasses.fields(ModelSettings)}
    return ModelConfig(**(values | sizes))
