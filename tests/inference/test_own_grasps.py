"""The learner's own grasps (format 1.1, `actor=self`) in the likelihoods:
`own_grasps` = map (default), likelihood (beside the others' demonstrations
read through the map) or only (the purest mirror model)."""

import csv
import shutil

import jax
import numpy as np
import pytest
from fits import QUICK

from mirror_neurons.data.recording import load_recording, read_motor
from mirror_neurons.inference.dataset import window
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.prepare import check_inputs, prepare
from mirror_neurons.inference.presets import configure
from mirror_neurons.inference.settings import OWN_GRASPS_IF_PRESENT, FitConfig

CONFIG = FitConfig().replace(**QUICK | {"n_components": 1}, viewpoints=("v0",))  # no held-out K


@pytest.fixture(scope="module")
def prepared(tiny_recording):
    rec = load_recording(tiny_recording)
    key = jax.random.PRNGKey(0)
    return rec, {
        mode: prepare(rec, CONFIG.replace(own_grasps=mode), key=key, progress=False)
        for mode in ("map", "likelihood", "only")
    }


def _rows(data):
    """Each demonstration frame's row (sequence index) -> a boolean mask per row."""
    seq = np.asarray(data.demo_seq)
    return [seq == i for i in range(int(seq.max()) + 1)]


def test_own_grasps_enter_the_likelihood_by_their_glove_only(prepared):
    rec, runs = prepared
    own = [s for s in rec.sequences if s.role == "own"]
    others = rec.select(role="demonstration", viewpoints=("v0",))
    assert own and others
    base, with_own = runs["map"].data, runs["likelihood"].data
    n = len(others)
    assert len(base.seq_grasp) == n and len(with_own.seq_grasp) == n + len(own)
    # The others' rows are today's, to the bit, but for the motor scale,
    # which counts each own grasp's glove once either way.
    rows = _rows(with_own)
    before = np.concatenate([np.flatnonzero(r) for r in rows[:n]])
    np.testing.assert_array_equal(np.asarray(with_own.demo_v)[before], np.asarray(base.demo_v))
    np.testing.assert_array_equal(np.asarray(with_own.demo_seen)[before], base.demo_seen)
    # (the learner grasps every object both ways: more cells, the same labels)
    named = [runs[m].labels.cells for m in ("likelihood", "map")]
    assert [named[0][c] for c in np.asarray(with_own.demo_cell)[before]] == [
        named[1][c] for c in np.asarray(base.demo_cell)
    ]
    np.testing.assert_array_equal(runs["likelihood"].motor.mean, runs["map"].motor.mean)
    # An own grasp: its last frames' glove under its cell's mixture, the
    # map's error on them measured among self-observation (`demo_own`), its
    # label out of the affordance prior.
    assert base.demo_own is None  # the default's data, as before
    motor = runs["likelihood"].motor
    labels = runs["likelihood"].labels
    for i, seq in enumerate(own):
        r = rows[n + i]
        glove = read_motor(seq)
        np.testing.assert_allclose(
            np.asarray(with_own.demo_m)[r], motor(glove[window(len(glove), CONFIG.data.window)])
        )
        assert np.asarray(with_own.demo_glove)[r].all() and np.asarray(with_own.demo_own)[r].all()
        assert with_own.seq_weight[n + i] == 0.0
        cell = labels.cells[int(np.asarray(with_own.demo_cell)[r][0])]
        assert (labels.grasps[cell[0]], labels.objects[cell[1]]) == (seq.grasp, seq.object)
    np.testing.assert_array_equal(with_own.seq_weight[:n], base.seq_weight)
    # Only: the others' frames are read nowhere; their labels remain.
    only = runs["only"].data
    np.testing.assert_array_equal(only.seq_grasp, with_own.seq_grasp)
    assert not np.asarray(only.demo_seen)[before].any()
    others = np.zeros(len(only.demo_seen), bool)
    others[before] = True
    np.testing.assert_array_equal(only.demo_seen[~others], with_own.demo_seen[~others])
    np.testing.assert_array_equal(only.demo_glove, with_own.demo_glove)
    assert not np.asarray(with_own.demo_own)[before].any()
    assert only.demo_guess is None  # nothing lacks a glove, nothing to guess


def test_the_purest_mirror_model_learns_its_likelihoods_from_what_it_felt(prepared, tiny_recording):
    # own_grasps=only: each cell's mixture mean is the mean of the glove the
    # learner felt in its own grasps of that cell (standardised), as a
    # Gaussian fit of those frames gives it.
    rec, runs = prepared
    fitted = fit(rec, CONFIG.replace(own_grasps="only"),
                 key=jax.random.PRNGKey(0), progress=False)  # fmt: skip
    data = runs["only"].data
    glove = np.asarray(data.demo_glove)
    loc = fitted.draws["loc"].reshape(-1, *fitted.draws["loc"].shape[-3:]).mean(0)[:, 0]
    checked = 0
    for c in range(fitted.model_config.n_cells):
        frames = np.asarray(data.demo_m)[glove & (np.asarray(data.demo_cell) == c)]
        if len(frames):
            # One own grasp's last 4 frames a cell, 300 SVI steps (tests/fits.py):
            # measured 0.08-0.21 standard units at most over cells and fit keys
            # 0-2, 2 cores of an AMD EPYC; the frames' mean is 0.9-1.4 units
            # from the prior's mean 0 (key 0), so a fit that ignored them fails.
            np.testing.assert_allclose(loc[c], frames.mean(0), atol=0.3)
            checked += 1
    assert checked >= 3


def test_own_grasps_if_present_are_used_where_present_and_else_not(
    tiny_recording, tmp_path, prepared, capsys
):
    rec, runs = prepared
    key = jax.random.PRNGKey(0)
    here = prepare(rec, CONFIG.replace(own_grasps="if-present"), key=key, progress=False)
    assert here.config.data.own_grasps == "likelihood"
    for a, b in zip(here.data, runs["likelihood"].data, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    bare = _without_own_grasps(tiny_recording, tmp_path)
    none = prepare(load_recording(bare), CONFIG.replace(own_grasps="if-present"), key=key)
    assert none.config.data.own_grasps == "map"
    assert (
        f"fit: {bare} has none of the learner's own grasps (actor=self, a motor file and a "
        "grasp): the likelihoods learn from others' demonstrations" in capsys.readouterr().err
    )


def _without_own_grasps(tiny_recording, tmp_path):
    """A copy of the tiny recording as format 1.0 wrote it: no actor column,
    the learner's own grasps unlabelled."""
    bare = shutil.copytree(tiny_recording, tmp_path / "v1")
    with open(tiny_recording / "manifest.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(bare / "manifest.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[c for c in rows[0] if c != "actor"],
                           extrasaction="ignore")  # fmt: skip
        w.writeheader()
        w.writerows(dict(r, grasp="" if r["actor"] == "self" else r["grasp"]) for r in rows)
    return bare


def test_own_grasps_refused_where_there_are_none(tiny_recording, tmp_path):
    bare = _without_own_grasps(tiny_recording, tmp_path)
    with pytest.raises(ValueError) as err:
        prepare(load_recording(bare), CONFIG.replace(own_grasps="only"), key=jax.random.PRNGKey(0),
                progress=False)  # fmt: skip
    assert str(err.value) == (
        f"{bare}: own_grasps=only needs the learner's own grasps (rows with actor=self, a motor "
        "file and a grasp; format 1.1), and the recording has none"
    )


@pytest.mark.parametrize(
    "settings, message",
    [
        (dict(own_grasps="both"),
         "own_grasps must be one of map, likelihood, only, if-present, only-if-present, not "
         "'both'"),
        (dict(own_grasps="only", features="visual"),
         "own_grasps=only learns the likelihoods in motor space from the learner's glove: it "
         "needs the motor route's Bayesian fit, not appearance only"),
        (dict(own_grasps="likelihood", inference="classical"),
         "own_grasps=likelihood learns the likelihoods in motor space from the learner's glove: "
         "it needs the motor route's Bayesian fit, not the classical route"),
    ],
)  # fmt: skip
def test_own_grasps_settings_refused(settings, message):
    with pytest.raises(ValueError) as err:
        FitConfig().replace(**settings)
    assert str(err.value) == message


def test_the_default_preset_learns_from_own_grasps_where_they_are_labelled(
    tiny_recording, tmp_path, capsys
):
    # What the learner knows of its own grasps is in the model by default.
    config = configure()
    assert config.data.own_grasps in OWN_GRASPS_IF_PRESENT
    rec = load_recording(tiny_recording)
    resolved, _, demos = check_inputs(rec, config, progress=False)
    assert resolved.data.own_grasps == OWN_GRASPS_IF_PRESENT[config.data.own_grasps] != "map"
    own = rec.select(role="own")
    assert own and [s for s in demos if s.role == "own"] == own
    # A recording without them: others' demonstrations alone, said in one line.
    bare = _without_own_grasps(tiny_recording, tmp_path)
    capsys.readouterr()
    resolved, _, demos = check_inputs(load_recording(bare), config)
    assert resolved.data.own_grasps == "map" and not [s for s in demos if s.role == "own"]
    notice = (
        f"fit: {bare} has none of the learner's own grasps (actor=self, a motor file and a "
        "grasp): the likelihoods learn from others' demonstrations"
    )
    assert capsys.readouterr().err.splitlines().count(notice) == 1
