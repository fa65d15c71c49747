"""Named, documented fit configurations: how users pick a route.

`PRESETS` is the one registry. Each preset is a complete `FitConfig` (data
selection, features, model, inference and recognition settings) with a
one-line summary and a docstring of what it is and what it was measured to
do (the measurements and their commands are in `reports/findings.md`).
`mirror fit --preset NAME --set KEY=VALUE`, `mirror presets` and
`mirror_neurons.fit(recording, preset=NAME, overrides={...})` all read it;
`mirror reproduce`'s experiments are presets plus a split.
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass, replace

from mirror_neurons.inference.settings import (
    DataSelection,
    FitConfig,
    InferenceSettings,
    VisionSettings,
    field_type,
    type_name,
)
from mirror_neurons.model.config import ModelSettings


@dataclass(frozen=True)
class Preset:
    """A named configuration: `config`, a one-line `summary` and its `doc`."""

    name: str
    summary: str
    doc: str
    config: FitConfig


_STUDY = FitConfig()
_OURS_PCA = FitConfig(
    data=DataSelection(inclination="if-present"),
    model=ModelSettings(map_layers=(64, 32), heteroscedastic=True),
    inference=InferenceSettings(svi_steps=9000, lr_decay=0.1, svi_starts=4, self_batch=512),
)

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "study",
            "the study's motor route (Exp IV): 15 PCA features, per-joint 15-5-1 tanh maps",
            """The source study's mirror route: the crop's 15 principal components
            feed one 15-5-1 tanh network per finger joint (the visuo-motor map),
            whose outputs, the 15 flexion angles, are classified by Gaussian
            mixtures whose number of modes is learned, under the affordance prior.
            Fitted jointly by SVI (3,000 steps, 200 draws). Reads only the 15
            flexion columns of the glove.""",
            _STUDY,
        ),
        Preset(
            "study-visual",
            "the study's appearance-only baseline (Exp I-III): mixtures on 5 PCA features",
            """The source study's appearance route: Gaussian mixtures on the crop's
            5 principal components, no map. Reads no glove.""",
            _STUDY.replace(features="visual", n_pca=5),
        ),
        Preset(
            "best-pca",
            "ours on the study's 15 PCA features (Exp IV+): one 64-32 shared map, frame noise",
            """Our motor route on the study's features (the reproduction's Exp IV+):
            one 64-32 tanh map shared by the channels, whose noise depends on the
            frame; 9,000 SVI steps with the step size decaying to a tenth; four SVI
            starts pooled, 512 self-observation frames each per step. The motor
            state holds the hand's inclination where the recording's glove has the
            three inclination columns (`data.hand.INCLINATION_CHANNELS`); on a
            recording without them the fit uses the 15 flexion angles and says so
            in one line on stderr.""",
            _OURS_PCA,
        ),
        Preset(
            "best",
            "our strongest route: best-pca on learned features, grasps known as one's own",
            """The default of `mirror fit` and `mirror_neurons.fit`: `best-pca` with
            the visual features learned from self-observation (`data.encoder`, a
            small convolutional network trained on the learner's own frames to
            predict its glove) in place of the PCA, and grasp likelihoods learned
            from the glove the learner felt in its own labelled grasps
            (`own_grasps=only-if-present`): another's grasp is recognised as the
            one the learner would make itself, others' demonstrations giving the
            affordance prior. On a recording without own grasps the likelihoods
            learn from others' demonstrations read through the map, and a line on
            stderr says so. Like `best-pca` it uses the hand's inclination where
            the glove has those columns, and otherwise the 15 flexion angles with
            a one-line notice, so it runs on every recording of the format. Chosen
            across three worlds by the rule in reports/findings.md.""",
            FitConfig(
                data=replace(_OURS_PCA.data, own_grasps="only-if-present"),
                vision=VisionSettings(learned_features=True),
                model=_OURS_PCA.model,
                inference=_OURS_PCA.inference,
            ),
        ),
        Preset(
            "peer-landmarks",
            "a pretrained hand-pose estimator's 15 angles, classified: no map, no self-observation",
            """The peer a user would build: MediaPipe Hands reads each frame's 21
            3-D landmarks (a network trained on real hands; `data.landmarks`), the
            15 flexion angles between consecutive bones are the features, and
            Gaussian mixtures classify them under the affordance prior, as the
            study's appearance route does its PCA. No map, no glove, no
            self-observation; a frame in which the estimator finds no hand carries
            no evidence. Needs the `peers` extra (`make peers`).""",
            _STUDY.replace(features="visual", landmarks=True),
        ),
        Preset(
            "mirror-landmarks",
            "the estimator's angles as the map's input: calibrated to one's own glove by "
            "self-observation",
            """The pretrained estimator (as `peer-landmarks`) calibrated to one's own
            body by watching oneself: its 15 angles are the input of `best-pca`'s
            Bayesian map (one 64-32 tanh network, frame noise), learned on
            self-observation into the learner's own glove space, and grasp
            likelihoods learned from the learner's own grasps where the recording
            has them (as `best`). The motor state is the 15 flexion angles: the
            angles carry no orientation, so the hand's inclination is not read.
            Needs the `peers` extra (`make peers`).""",
            FitConfig(
                data=replace(_OURS_PCA.data, own_grasps="only-if-present", inclination="off"),
                vision=VisionSettings(landmarks=True),
                model=_OURS_PCA.model,
                inference=_OURS_PCA.inference,
            ),
        ),
    )
}
#: The preset of `mirror fit` and `mirror_neurons.fit` when none is named.
DEFAULT = "best"


class PresetError(ValueError):
    """An unknown preset or setting, or a value of the wrong type."""


def preset(name: str) -> Preset:
    """The preset `name`; an unknown name is refused with the valid ones."""
    if name not in PRESETS:
        raise PresetError(f"unknown preset {name!r}; the presets are {', '.join(PRESETS)}")
    return PRESETS[name]


def configure(name: str = DEFAULT, overrides: dict | None = None) -> FitConfig:
    """The preset `name`'s configuration with `overrides` (flat setting names,
    `FitConfig.keys()`, to values of their declared types) applied."""
    overrides = dict(overrides or {})
    keys = FitConfig.keys()
    unknown = [k for k in overrides if k not in keys]
    if unknown:
        raise PresetError(
            f"unknown setting(s) {', '.join(map(repr, unknown))}; the settings are "
            + ", ".join(keys)
        )
    checked = {k: _checked(k, v) for k, v in overrides.items()}
    return preset(name).config.replace(**checked)


def resolve(name: str | None = None, overrides: dict | None = None) -> tuple[FitConfig, dict]:
    """The configuration of preset `name` (None: `DEFAULT`) with `overrides`
    (`configure`), and its origin as a fitted model records it:
    `{"preset": name, "overrides": {...}}`."""
    name = DEFAULT if name is None else name
    return configure(name, overrides), {"preset": name, "overrides": dict(overrides or {})}


def parse_assignment(text: str) -> tuple[str, object]:
    """`KEY=VALUE` (from `--set`) -> (key, value of the setting's type).

    Values: integers, floats, `true`/`false`, `none`, strings, and tuples
    written with commas (`map_layers=64,32`; `viewpoints=v0,v1`)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise PresetError(f"--set takes KEY=VALUE, not {text!r}")
    if key not in FitConfig.keys():
        raise PresetError(
            f"unknown setting {key!r}; the settings are " + ", ".join(FitConfig.keys())
        )
    return key, _parse(key, raw.strip(), field_type(key))


def _parse(key: str, raw: str, tp):
    args = typing.get_args(tp)
    union = isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union
    if union:
        if raw.lower() == "none" and type(None) in args:
            return None
        for a in (a for a in args if a is not type(None)):
            try:
                return _parse(key, raw, a)
            except PresetError:
                continue
        raise _type_error(key, raw, tp)
    if typing.get_origin(tp) is tuple:
        inner = [a for a in args if a is not Ellipsis]
        if not raw and len(inner) <= 1:
            return ()  # `map_layers=`: none
        parts = [p.strip() for p in raw.split(",")]
        if not all(parts):
            raise _type_error(key, raw, tp)
        if len(inner) > 1 and len(inner) != len(parts):
            raise _type_error(key, raw, tp)
        kinds = inner if len(inner) > 1 else inner * len(parts)
        try:
            return tuple(_parse(key, p, a) for p, a in zip(parts, kinds, strict=True))
        except PresetError:
            raise _type_error(key, raw, tp) from None
    if tp is bool:
        if raw.lower() in ("true", "false"):
            return raw.lower() == "true"
        raise _type_error(key, raw, tp)
    if tp is int:
        try:
            return int(raw)
        except ValueError:
            raise _type_error(key, raw, tp) from None
    if tp is float:
        try:
            return float(raw)
        except ValueError:
            raise _type_error(key, raw, tp) from None
    if tp is str:
        return raw
    raise _type_error(key, raw, tp)


def _type_error(key: str, value, tp) -> PresetError:
    return PresetError(f"setting {key!r} needs {type_name(tp)}, not {value!r}")


def _checked(key: str, value):
    """`value` for the setting `key`, if of its type (lists pass as tuples,
    ints as floats where a float is declared)."""
    tp = field_type(key)
    value = tuple(value) if isinstance(value, list) else value
    if not _is(value, tp):
        raise _type_error(key, value, tp)
    wants_float = tp is float or float in typing.get_args(tp)
    return float(value) if wants_float and type(value) is int else value


def _is(value, tp) -> bool:
    args = typing.get_args(tp)
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        return any(_is(value, a) for a in args)
    if tp is type(None):
        return value is None
    if typing.get_origin(tp) is tuple:
        inner = [a for a in args if a is not Ellipsis]
        if not isinstance(value, tuple):
            return False
        kinds = inner if len(inner) > 1 else inner * len(value)
        return len(kinds) == len(value) and all(
            _is(v, a) for v, a in zip(value, kinds, strict=True)
        )
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, tp)
