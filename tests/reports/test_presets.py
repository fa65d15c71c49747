"""The presets: the reproduction's experiments are presets plus a split, so
`mirror fit --preset study` on Exp IV's training rows is Exp IV's fit; the
registry lists them; unknown names and settings are refused with the valid
ones named, and values of the wrong type with the type they need."""

import dataclasses
import json
import shutil

import numpy as np
import pytest

from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.presets import DEFAULT, PRESETS, PresetError, configure
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.inference.store import load_model
from mirror_neurons.reports.cli import main
from mirror_neurons.reports.studies.experiments import (
    BEYOND,
    EXPERIMENTS,
    TINY,
    experiment_config,
    fit_experiment,
    training_rows,
)


def test_mirror_fit_with_the_study_preset_is_exp_iv_fit(tiny_recording, tmp_path, capsys):
    rec = load_recording(tiny_recording)
    exp = EXPERIMENTS[3]
    assert exp.name == "IV" and exp.preset == "study"
    fitted, *_ = fit_experiment(rec, exp, TINY, 0)
    rows, *_ = training_rows(rec, exp, TINY, 0)
    # A recording of exactly those rows, in that order.
    sub = shutil.copytree(tiny_recording, tmp_path / "rows")
    header, *body = (sub / "manifest.csv").read_text().splitlines()
    by_name = {line.split(",")[0]: line for line in body}
    (sub / "manifest.csv").write_text("\n".join([header] + [by_name[r.sequence] for r in rows]))
    sets = [a for k, v in TINY.overrides for a in ("--set", f"{k}={v}")]
    out = tmp_path / "m"
    assert (
        main(["fit", str(sub), "--out", str(out), "--preset", "study", *sets, "--seed", "0"]) == 0
    )
    capsys.readouterr()
    loaded = load_model(out)
    assert loaded.draws.keys() == fitted.draws.keys()
    for name, x in fitted.draws.items():
        np.testing.assert_array_equal(loaded.draws[name], x, err_msg=name)
    assert loaded.config == fitted.config
    assert loaded.origin == {"preset": "study", "overrides": dict(TINY.overrides)}


def test_every_row_of_the_reproduction_is_a_preset():
    rows = {e.name: e.preset for e in EXPERIMENTS + BEYOND}
    assert rows == {"I": "study-visual", "II": "study-visual", "III": "study-visual",
                    "IV": "study", "IV+": "best-pca"}  # fmt: skip
    assert experiment_config(EXPERIMENTS[3], TINY) == configure("study", dict(TINY.overrides))


def test_the_presets_are_complete_and_the_default_reads_any_glove():
    assert DEFAULT == "best" and set(PRESETS) == {"study", "study-visual", "best-pca", "best",
                                                  "peer-landmarks", "mirror-landmarks"}  # fmt: skip
    study, visual = PRESETS["study"].config, PRESETS["study-visual"].config
    # The study's routes: 15 PCA into per-joint 15-5-1 maps; 5 PCA, no map.
    assert (study.features, study.n_pca, study.map_layers, study.n_hidden) == ("motor", 15, (), 5)
    assert (visual.features, visual.n_pca) == ("visual", 5)
    best = PRESETS["best"].config
    assert best.learned_features and best.map_layers == (64, 32) and best.heteroscedastic
    assert best.inclination == "if-present"  # falls back on a glove of 15 flexion columns
    for p in PRESETS.values():
        assert p.summary and "\n" not in p.summary and p.doc.strip()
    # The peer routes read the pretrained estimator: one without a map, one into it.
    peer, mirror = PRESETS["peer-landmarks"].config, PRESETS["mirror-landmarks"].config
    assert (peer.features, peer.landmarks, mirror.features, mirror.landmarks) == (
        "visual", True, "motor", True)  # fmt: skip
    assert mirror.inclination == "off" and not mirror.learned_features


def test_mirror_presets_lists_one_line_each(capsys):
    assert main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(PRESETS)
    default = [line for line in lines if line.endswith("(default)")]
    assert len(default) == 1 and default[0].startswith("best ")
    assert main(["presets", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed["default"] == "best" and set(listed["presets"]) == set(PRESETS)


def test_python_overrides_are_checked_in_pythons_words():
    assert configure("study", {"svi_steps": 9000, "map_layers": [8, 4]}).map_layers == (8, 4)
    assert configure("study", {"lr_decay": 1}).lr_decay == 1.0  # an int where a float goes
    with pytest.raises(PresetError, match=r"unknown preset 'fast'; the presets are study, "):
        configure("fast")
    with pytest.raises(PresetError, match=r"unknown setting\(s\) 'steps'; the settings are "):
        configure("study", {"steps": 9000})
    with pytest.raises(PresetError, match=r"setting 'svi_steps' needs int, not '9000'"):
        configure("study", {"svi_steps": "9000"})
    with pytest.raises(PresetError, match=r"setting 'window' needs int or none, not 2.5"):
        configure("study", {"window": 2.5})
    with pytest.raises(ValueError, match=r"inclination must be one of off, on, if-present"):
        configure("study", {"inclination": "yes"})


def test_every_setting_has_one_flat_name():
    keys = FitConfig.keys()
    config = FitConfig()
    assert keys["svi_steps"] == ("inference", "svi_steps")
    assert keys["encoder.epochs"] == ("vision", "encoder", "epochs")
    for key in keys:  # every name reads back what replace() sets
        assert config.replace(**{key: config.get(key)}) == config
    # and a value other than the current one lands where its name says, and
    # nowhere else
    # (a group of settings, `segmentation`, `encoder`: each of its own has a name)
    leaves = [k for k in keys if not dataclasses.is_dataclass(config.get(k))]
    for key in leaves:
        alternative, changed = _another_value(config, key)
        assert changed.get(key) == alternative != config.get(key), key
        assert [k for k in leaves if changed.get(k) != config.get(k)] == [key]


def _choices() -> list[str]:
    """Every name the settings' modules declare as a choice (their tuples of strings)."""
    from mirror_neurons.inference import settings
    from mirror_neurons.model import config

    names = [v for m in (settings, config) for v in vars(m).values()
             if isinstance(v, tuple) and v and all(isinstance(x, str) for x in v)]  # fmt: skip
    return sorted({x for t in names for x in t})


def _another_value(config: FitConfig, key: str):
    """A valid value of `key` other than `config`'s, and the config with it."""
    value = config.get(key)
    if isinstance(value, bool):
        candidates = [not value]
    elif isinstance(value, int):
        candidates = [value + 1, value * 2, 1, 2]
    elif isinstance(value, float):
        candidates = [value * 2 or 0.5, value / 2, 0.25, 0.9, 3.0]
    elif isinstance(value, str):
        candidates = _choices()
    elif isinstance(value, tuple):
        candidates = [value[:-1], value + value[-1:], value[::-1], ("v1",), (8,)] if value else [
            (16,), ("v0",)]  # fmt: skip
    else:  # None
        candidates = [4, 2.0, ("v0",), (16,), True, "on"]
    for candidate in candidates:
        if candidate == value:
            continue
        try:
            return candidate, config.replace(**{key: candidate})
        except (ValueError, TypeError):
            continue
    raise AssertionError(f"no other valid value found for {key!r} (now {value!r})")
