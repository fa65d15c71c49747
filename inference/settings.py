"""How to fit: the settings of a fit, split by what they configure, each
declared once.

- `DataSelection`: which rows and frames of a recording train the model.
- `VisionSettings`: how frames become visual features.
- `model.config.ModelSettings`: the model's structure and priors.
- `InferenceSettings`: how the posterior is computed.
- `RecognitionSettings`: how recognition weighs a sequence's evidence.

`FitConfig` holds one of each. Its fields are reached by one flat name each
(`FitConfig.keys()`: `svi_steps`, `map_layers`, ...; the nested
segmentation and encoder settings as `segmentation.upright`,
`encoder.epochs`), which is how presets are overridden
(`FitConfig.replace`, `mirror fit --set KEY=VALUE`). A rule that involves
two groups is checked once, in `FitConfig.__post_init__`.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from dataclasses import dataclass, field

from mirror_neurons.data.encoder import EncoderConfig
from mirror_neurons.data.features import SegmentationConfig
from mirror_neurons.data.hand import motor_channels
from mirror_neurons.data.landmarks import LandmarkConfig
from mirror_neurons.data.support.keys import KEYED_WHEN_SET
from mirror_neurons.data.support.validate import at_least
from mirror_neurons.model.config import ModelSettings

#: How recognition counts a sequence's frames (`inference.dependence`).
EVIDENCE = ("dependent", "naive")
#: The inference engines (`classical` is the study's EM + backprop).
ENGINES = ("svi", "nuts", "classical")
#: Whether the motor state holds the hand's inclination: never, always (a
#: recording without those glove columns is refused), or where the
#: recording's glove has them (otherwise the 15 flexion angles, with a
#: one-line notice).
INCLINATION = ("off", "on", "if-present")
#: How recognition reads a sequence's frames: independent draws, or one
#: smooth latent trajectory.
TRAJECTORIES = ("frames", "smooth")
#: Recognition's evidence tempering (`RecognitionSettings.temper`).
TEMPERS = ("off", "own")
#: What the learner's own labelled grasps (format 1.1, `actor=self`) teach.
OWN_GRASPS = ("map", "likelihood", "only", "if-present", "only-if-present")
#: The values of `own_grasps` that depend on the recording: what each is
#: where the recording has own grasps (elsewhere `"map"`, with a notice).
OWN_GRASPS_IF_PRESENT = {"if-present": "likelihood", "only-if-present": "only"}


@dataclass(frozen=True)
class DataSelection:
    """Which rows and frames train the model.

    **Arguments:**

    - `viewpoints`: demonstration viewpoints to train on (None: all).
    - `window`: the last N frames of a sequence that count (None: all).
    - `use_demo_glove`: condition on demonstrators' glove data where worn.
      False (the default, and the study's Exp IV: "15 motor features via the
      VMM"): the demonstrations' motor states are latent, as when observing
      someone else, and only the map reaches them, so the mixtures are learned
      in the space recognition decides in.
    - `inclination`: one of `INCLINATION`. The motor state may also hold the
      hand's inclination (`data.hand.INCLINATION_CHANNELS`, what an inertial
      sensor on the glove reads), so the map reads it from the frames and the
      mixtures decide on it with the 15 flexion angles. `"off"` by default:
      the study's motor space is the flexion angles alone.
    - `own_grasps`: one of `OWN_GRASPS`, what the learner's own grasps teach
      (rows with `actor=self`, a glove and a grasp). They always teach the
      map, from every viewpoint, as all self-observation does. `"map"` (the
      default): nothing more. `"likelihood"`: the grasp likelihoods also
      learn p(m | grasp, object) from the motor states the learner felt in
      its own grasps' last `window` frames, beside the demonstrations of
      others read through the map. `"only"`: from those alone (the purest
      mirror model), the demonstrations of others giving only the
      affordance prior. The learner's choice of grasp is its own, not the
      object's affordance, so own grasps never inform the prior.
      `"if-present"` and `"only-if-present"`: `"likelihood"` and `"only"`
      on a recording that has own grasps, and `"map"` on one that has none
      (a one-line notice on stderr), so that a preset runs on every
      recording of the format.
    """

    viewpoints: tuple[str, ...] | None = None
    window: int | None = 8
    use_demo_glove: bool = False
    inclination: str = "off"
    own_grasps: str = "map"

    def __post_init__(self):
        at_least(1, unit=" frame", window=self.window)
        if self.inclination not in INCLINATION:
            raise ValueError(
                f"inclination must be one of {', '.join(INCLINATION)}, not {self.inclination!r}"
            )
        if self.own_grasps not in OWN_GRASPS:
            raise ValueError(
                f"own_grasps must be one of {', '.join(OWN_GRASPS)}, not {self.own_grasps!r}"
            )
        if self.viewpoints is not None and not (self.viewpoints and all(self.viewpoints)):
            raise ValueError(f"viewpoints must be non-empty names, not {self.viewpoints!r}")

    @property
    def motor_channels(self) -> tuple[str, ...]:
        """The motor files' columns the motor state is made of (`"if-present"`
        counts as on: `inference.prepare` resolves it against the recording)."""
        return motor_channels(self.inclination != "off")


@dataclass(frozen=True)
class VisionSettings:
    """How frames become visual features.

    **Arguments:**

    - `n_pca`: visual features (PCA components of the crop) per frame.
    - `segmentation`: skin segmentation and cropping (`data.features`).
    - `learned_features`: the map reads features learned from
      self-observation (`data.encoder`: a convolutional network trained on
      the learner's own frames to predict its glove) instead of the crop's
      `n_pca` principal components (`n_pca` is then unused); `encoder` says
      how it is built and trained. Off by default: the study's features are
      the PCA.
    - `landmarks`: the features are a pretrained hand-pose estimator's
      reading of the frame (`data.landmarks`: the 15 flexion angles between
      consecutive bones of MediaPipe Hands' 21 world landmarks) instead of
      the crop's; a frame in which it finds no hand carries no evidence.
      Needs the `peers` extra (`make peers`).
    """

    n_pca: int = 15
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    learned_features: bool = False
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    landmarks: bool = field(default=False, metadata=KEYED_WHEN_SET)

    def __post_init__(self):
        at_least(1, unit=" component", n_pca=self.n_pca)
        if self.landmarks and self.learned_features:
            raise ValueError("landmarks and learned_features are two readings of a frame: pick one")
        if self.learned_features and self.segmentation.descriptors:
            raise ValueError("learned features read the crop alone: they take no shape descriptors")

    @property
    def reader(self) -> SegmentationConfig | LandmarkConfig:
        """How a frame's raw features are read: the estimator, or skin segmentation."""
        return LandmarkConfig() if self.landmarks else self.segmentation


@dataclass(frozen=True)
class InferenceSettings:
    """How the posterior is computed.

    **Arguments:**

    - `inference`: one of `ENGINES`: `"svi"` (mean-field, the fast default),
      `"nuts"` (the reference) or `"classical"` (the study's EM + backprop).
    - `svi_steps`, `learning_rate`: Adam steps and step size for SVI;
      `lr_decay`: the step size decays exponentially to `lr_decay` times
      `learning_rate` at the last step (1: constant). At a constant step the
      subsampled gradients' noise keeps the fit moving about its optimum; the
      decay lets it settle.
    - `svi_starts`: SVI runs from this many random starting points at once
      (one compiled program, vectorised over the starts) and keeps
      `n_draws / svi_starts` draws of each, one chain per start: the
      posterior then also holds the optimisation's spread between local
      optima, which a single start hides.
    - `self_batch`: self-observation frames per SVI step, a random subsample
      scaled up to all (None: every frame; NUTS and `shared_offset` always
      use every frame).
    - `n_draws`: posterior draws kept (in all for SVI; per chain for NUTS).
    - `nuts_warmup`, `nuts_chains`: NUTS's warm-up steps and chains.
    - `heldout_components`: choose the most components K in
      1..`n_components` by how well mixtures predict held-out demonstration
      trials (`classical.heldout_components`); the sparse prior on the weights
      then works within it. False: K = `n_components`, the prior alone.
    """

    inference: str = "svi"
    svi_steps: int = 3000
    learning_rate: float = 0.01
    lr_decay: float = 1.0
    svi_starts: int = 1
    self_batch: int | None = 2048
    n_draws: int = 200
    nuts_warmup: int = 500
    nuts_chains: int = 4
    heldout_components: bool = True

    def __post_init__(self):
        if self.inference not in ENGINES:
            raise ValueError(f"inference must be svi, nuts or classical, not {self.inference!r}")
        at_least(1, unit=" frame", self_batch=self.self_batch)
        if not 0.0 < self.lr_decay <= 1.0:
            raise ValueError(f"lr_decay must be in (0, 1], not {self.lr_decay}")
        if self.svi_starts < 1 or self.n_draws % self.svi_starts:
            raise ValueError(
                f"svi_starts must be >= 1 and divide n_draws ({self.n_draws}), "
                f"not {self.svi_starts}"
            )
        at_least(1, svi_steps=self.svi_steps, n_draws=self.n_draws, nuts_chains=self.nuts_chains)


@dataclass(frozen=True)
class RecognitionSettings:
    """How recognition counts a sequence's frames.

    - `evidence`: `"dependent"` weighs a sequence's frame evidence by how
      correlated the training demonstrations show frames and dimensions to
      be (`inference.dependence`); `"naive"`: naive Bayes, every frame and
      dimension in full. The dependence is estimated and saved either way.
    - `binocular`: both eyes of a binocular trial read together: the
      sequences of one trial (`inference.dataset.trial_key`) are decided
      together, their frames' evidence summed under one prior and, with
      dependent evidence, weighed as one sequence of all their frames whose
      correlation is the training trials' (`Dependence.trial_correlation`);
      each eye's sequence gets its trial's posterior. False: each eye alone.
    - `trajectory`: `"frames"` (the default): a sequence's frames are read
      as independent draws of its cell's mixture, their evidence weighed by
      `evidence`. `"smooth"`: they read one latent motor trajectory, under
      each component a stationary AR(1) around its mean whose lag-one
      correlation is the training demonstrations' (`Dependence.lag_correlation`),
      so that frames where the object hides the fingers borrow from those
      where it does not (`model.likelihood.trajectory_cell_loglik`); the
      frames' correlation is then modelled, and `evidence` weighs only the
      dimensions. Recognition only: the fit's mixtures stay frame by frame,
      whose marginal is the trajectory's stationary one.
      Off by default: the two eyes see almost the same error (the
      `binocular` levers, `reports/findings.md`).
    - `temper`: one of `TEMPERS`. `"off"`: the evidence weighed as
      `evidence` says. `"own"`: every weight also multiplied by one factor
      learned after the fit from the learner's own grasps, recognised
      through the map from the viewpoints they were seen from
      (`inference.calibrate`); 1 on a recording without them.
    """

    evidence: str = "dependent"
    binocular: bool = field(default=False, metadata=KEYED_WHEN_SET)
    trajectory: str = field(default="frames", metadata=KEYED_WHEN_SET)
    temper: str = field(default="off", metadata=KEYED_WHEN_SET)

    def __post_init__(self):
        if self.evidence not in EVIDENCE:
            raise ValueError(f"evidence must be one of {EVIDENCE}, not {self.evidence!r}")
        if self.trajectory not in TRAJECTORIES:
            raise ValueError(
                f"trajectory must be one of {', '.join(TRAJECTORIES)}, not {self.trajectory!r}"
            )
        if self.temper not in TEMPERS:
            raise ValueError(f"temper must be one of {', '.join(TEMPERS)}, not {self.temper!r}")
        if self.trajectory == "smooth" and self.binocular:
            raise ValueError(
                "a smooth trajectory (trajectory=smooth) is one eye's: the two eyes of a trial "
                "would read one hand as two trajectories (binocular)"
            )


#: FitConfig's groups, in order, and the class of each.
GROUPS = {
    "data": DataSelection,
    "vision": VisionSettings,
    "model": ModelSettings,
    "inference": InferenceSettings,
    "recognition": RecognitionSettings,
}
#: Settings nested one level down, reached as `NAME.FIELD`.
NESTED = {"segmentation": SegmentationConfig, "encoder": EncoderConfig}


@dataclass(frozen=True)
class FitConfig:
    """Every setting of a fit, by concern (see the module docstring)."""

    data: DataSelection = field(default_factory=DataSelection)
    vision: VisionSettings = field(default_factory=VisionSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    inference: InferenceSettings = field(default_factory=InferenceSettings)
    recognition: RecognitionSettings = field(default_factory=RecognitionSettings)

    def __post_init__(self):
        motor = self.model.features == "motor"
        engine = self.inference.inference
        if self.vision.learned_features and not motor:
            raise ValueError(
                "learned features are learned from self-observation's glove: they need the "
                "motor route, not appearance only"
            )
        if self.data.own_grasps != "map" and not (motor and engine != "classical"):
            raise ValueError(
                f"own_grasps={self.data.own_grasps} learns the likelihoods in motor space from "
                "the learner's glove: it needs the motor route's Bayesian fit, not "
                f"{'appearance only' if not motor else 'the classical route'}"
            )
        if self.recognition.temper != "off" and engine == "classical":
            raise ValueError(
                f"temper={self.recognition.temper} learns a factor on the evidence weight of a "
                "Bayesian fit: the classical route has none"
            )
        only = ("only", "only-if-present")
        if self.data.own_grasps in only and motor and self.model.demo_noise == "learned":
            raise ValueError(
                f"own_grasps={self.data.own_grasps} reads no demonstrations of others, so "
                "their readings' noise cannot be learned (demo_noise=learned): set demo_noise=map"
            )
        if self.model.cut_feedback and engine == "nuts":
            raise ValueError(
                "cut_feedback stops a gradient in the density, which NUTS would follow as if it "
                "were the density's: it needs svi (the classical route is cut already)"
            )
        if self.model.map_layers and engine == "classical":
            raise ValueError("the classical route trains the study's per-joint networks only")
        if self.recognition.trajectory == "smooth" and (
            self.model.map_error_rank or self.model.shared_offset
        ):
            raise ValueError(
                "a smooth trajectory (trajectory=smooth) reads the map's error joint by joint: "
                "it takes neither map_error_rank nor shared_offset"
            )
        if self.model.map_error_rank and engine == "classical":
            raise ValueError(
                "a map error shared across joints (map_error_rank) needs the Bayesian routes"
            )
        if self.model.heteroscedastic and engine == "classical":
            raise ValueError(
                "a frame-dependent map noise (heteroscedastic) needs the Bayesian routes"
            )

    @staticmethod
    @functools.cache
    def keys() -> dict[str, tuple[str, ...]]:
        """Every setting's flat name -> its path of attributes from a FitConfig,
        e.g. `svi_steps` -> `("inference", "svi_steps")`, `encoder.epochs` ->
        `("vision", "encoder", "epochs")`."""
        out: dict[str, tuple[str, ...]] = {}
        for group, cls in GROUPS.items():
            for f in dataclasses.fields(cls):
                out[f.name] = (group, f.name)
                if f.name in NESTED:
                    for g in dataclasses.fields(NESTED[f.name]):
                        out[f"{f.name}.{g.name}"] = (group, f.name, g.name)
        return out

    def get(self, key: str):
        """The value of the setting `key` (a flat name of `keys()`)."""
        value = self
        for part in _path(key):
            value = getattr(value, part)
        return value

    def replace(self, **settings) -> FitConfig:
        """A copy with settings replaced by flat name (`keys()`); a nested one
        may be given as a dict (`replace(**{"encoder.epochs": 2})`)."""
        groups = {g: getattr(self, g) for g in GROUPS}
        nested: dict[tuple[str, str], dict] = {}
        plain: dict[str, dict] = {}
        for key, value in settings.items():
            path = _path(key)
            if len(path) == 3:
                nested.setdefault(path[:2], {})[path[2]] = value
            else:
                plain.setdefault(path[0], {})[path[1]] = value
        for (group, name), values in nested.items():
            inner = getattr(groups[group], name)
            plain.setdefault(group, {})[name] = dataclasses.replace(inner, **values)
        for group, values in plain.items():
            groups[group] = dataclasses.replace(groups[group], **values)
        return FitConfig(**groups)

    def __getattr__(self, name: str):
        # A setting read by its flat name (`config.svi_steps`), as it is set.
        if name.startswith("_") or name not in FitConfig.keys():
            raise AttributeError(f"FitConfig has no setting {name!r}")
        return self.get(name)

    @property
    def motor_channels(self) -> tuple[str, ...]:
        return self.data.motor_channels


def _path(key: str) -> tuple[str, ...]:
    keys = FitConfig.keys()
    if key not in keys:
        raise KeyError(key)
    return keys[key]


def field_type(key: str) -> object:
    """The declared type of the setting `key`, resolved (`int | None`, ...)."""
    *parents, name = _path(key)
    cls = NESTED[parents[1]] if len(parents) == 2 else GROUPS[parents[0]]
    return typing.get_type_hints(cls)[name]


def type_name(tp) -> str:
    """A reader's name of a setting's type: `int`, `int or none`, `tuple of int`."""
    args = typing.get_args(tp)
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        names = [type_name(a) for a in args if a is not type(None)]
        return " or ".join(names) + (" or none" if type(None) in args else "")
    if typing.get_origin(tp) is tuple:
        inner = [a for a in args if a is not Ellipsis]
        return f"tuple of {type_name(inner[0])}" if inner else "tuple"
    return getattr(tp, "__name__", str(tp))
