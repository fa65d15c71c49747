"""End to end on the default simulated recording (slow: run with `make test-slow`).

The study's Table 2 says appearance-only classification works on the
training viewpoint only, while classification in motor space through the
visuo-motor map transfers to new viewpoints. The first half reproduces;
the second, in this world, does not (see reports/findings.md): that claim is kept as a
strict expected failure, so the day the map becomes strong enough this
test turns red and the documentation must change with it.
"""

import jax
import pytest

from mirror_neurons.data.features import SegmentationConfig
from mirror_neurons.data.recording import load_recording
from mirror_neurons.data.simulate import simulate
from mirror_neurons.inference.evaluate import evaluate
from mirror_neurons.inference.fit import fit
from mirror_neurons.inference.presets import configure

pytestmark = pytest.mark.slow
NEW = ("v1", "v2", "v3", "v4")
#: Exp IV+'s fit (`reports.reproduce.BEYOND`): the preset best-pca.
EXP_IV_PLUS = dict(preset="best-pca")


@pytest.fixture(scope="module")
def default_recording(tmp_path_factory):
    return load_recording(simulate(tmp_path_factory.mktemp("e2e") / "rec", seed=0, progress=False))


def _fit_v0(recording, preset="study", **overrides):
    """The model of `preset` fitted on viewpoint v0's demonstrations (and all
    self-observation), seed 0."""
    config = configure(preset, {"viewpoints": ("v0",)} | overrides)
    return fit(recording, config, key=jax.random.PRNGKey(0), progress=False)


@pytest.fixture(scope="module")
def fits(default_recording):
    return _fit_v0(default_recording), _fit_v0(default_recording, features="visual", n_pca=5)


@pytest.fixture(scope="module")
def motor_on_new(fits, default_recording):
    """The study's motor route scored on the new viewpoints."""
    return evaluate(fits[0], default_recording, viewpoints=NEW)


def test_appearance_only_works_on_its_viewpoint_and_fails_on_new_ones(fits, default_recording):
    _, visual = fits
    train = evaluate(visual, default_recording, viewpoints=("v0",), objects=("box",))
    test = evaluate(visual, default_recording, viewpoints=NEW, objects=("box",))
    assert train["accuracy"] >= 0.99  # study: 100 %
    assert test["accuracy"] <= 0.75  # study: 30 %


def test_motor_route_fits_its_training_viewpoint(fits, default_recording):
    motor, _ = fits
    train = evaluate(motor, default_recording, viewpoints=("v0",))
    assert train["accuracy"] >= 0.95
    assert motor.diagnostics["pi_mean"]["box"]["power"] == pytest.approx(0.5, abs=0.1)


@pytest.mark.xfail(
    strict=True, raises=AssertionError, reason="the map does not transfer across viewpoints here"
)
def test_study_claim_motor_route_transfers_to_new_viewpoints(fits, motor_on_new, default_recording):
    _, visual = fits
    m = motor_on_new
    v = evaluate(visual, default_recording, viewpoints=NEW)
    assert m["accuracy"] >= 0.95 and m["accuracy"] > v["accuracy"] + 0.2


def test_weighing_evidence_by_its_dependence_calibrates_new_viewpoints(
    fits, motor_on_new, default_recording
):
    naive = evaluate(fits[0], default_recording, viewpoints=NEW, evidence="naive")
    weighed = motor_on_new
    # measured: ECE 0.156 against 0.311, log loss 0.49 against 3.91
    assert weighed["ece"] <= 0.2 and weighed["ece"] < 0.6 * naive["ece"]
    assert weighed["log_loss"] < naive["log_loss"] / 2
    # Evidence no longer shouts the affordance prior down on the spheres.
    assert weighed["accuracy"] > naive["accuracy"] + 0.1


def test_our_features_read_the_hand_better_on_new_viewpoints(motor_on_new, default_recording):
    ours = _fit_v0(
        default_recording, segmentation=SegmentationConfig(upright=True, descriptors=True)
    )
    study = motor_on_new
    better = evaluate(ours, default_recording, viewpoints=NEW)
    # measured: map RMSE 14.8 -> 12.3 degrees, ECE 0.156 -> 0.055
    assert better["map_error"]["rmse_deg"] < study["map_error"]["rmse_deg"] - 1.5
    assert better["ece"] < 0.1 and better["ece"] < study["ece"]
    # ... but the box, which only the closed hand decides, gains nothing.
    assert better["per_object"]["box"]["accuracy"] < 0.8


def test_the_hands_inclination_decides_the_box_from_new_viewpoints(motor_on_new, default_recording):
    incl = _fit_v0(
        default_recording,
        inclination="on",
        map_layers=(64, 32),
        segmentation=SegmentationConfig(descriptors=True),
    )
    fingers = motor_on_new
    both = evaluate(incl, default_recording, viewpoints=NEW)
    # measured: box 0.708 -> 0.906, all objects 0.823 -> 0.906, ECE 0.156 -> 0.029
    # with the per-site guide; with the flat guide's random stream all objects
    # 0.859, ECE 0.070 (one fit's start moves these: reports/findings.md, "The spread over
    # seeds understates how much one fit can move").
    box = both["per_object"]["box"]["accuracy"]
    assert box >= 0.85 and box > fingers["per_object"]["box"]["accuracy"] + 0.1
    assert both["accuracy"] >= 0.85 and both["ece"] <= 0.09
    # The fingers are read no better: the gain is the inclination's.
    assert both["map_error"]["rmse_deg"] > 12.0


def test_our_motor_model_transfers_to_new_viewpoints(fits, default_recording):
    """Issue 3's claim, for our model (Exp IV+'s fit: the hand's
    inclination in the motor state, one shared 64-32 map whose noise depends
    on the frame, four pooled SVI starts, the hierarchical affordance
    prior): fitted on v0's demonstrations, it classifies all objects from
    the four other viewpoints at 0.95 or better, and appearance only,
    trained on the same viewpoint, falls far lower."""
    ours = _fit_v0(default_recording, **EXP_IV_PLUS)
    on_new = evaluate(ours, default_recording, viewpoints=NEW)
    visual = evaluate(fits[1], default_recording, viewpoints=NEW)
    # measured: 0.964 (box 0.948, spheres 0.96-1.00), ECE 0.045; five seeds
    # 0.961 +- 0.023; appearance only 0.427
    assert on_new["accuracy"] >= 0.95 and on_new["ece"] <= 0.08
    assert visual["accuracy"] < on_new["accuracy"] - 0.3
    assert min(o["accuracy"] for o in on_new["per_object"].values()) >= 0.9


def test_learned_features_read_the_fingers_better_on_new_viewpoints(
    motor_on_new, default_recording
):
    """The study's map and motor state (the 15 flexion angles), reading
    features a convolutional network learned from self-observation instead
    of the crop's principal components."""
    learned = _fit_v0(default_recording, learned_features=True)
    study = motor_on_new
    better = evaluate(learned, default_recording, viewpoints=NEW)
    # measured: map RMSE 15.0 -> 11.2 degrees, box 0.708 -> 0.885, all
    # objects 0.839 -> 0.906, ECE 0.084 -> 0.062
    assert better["map_error"]["rmse_deg"] < study["map_error"]["rmse_deg"] - 3.0
    box = better["per_object"]["box"]["accuracy"]
    assert box >= 0.85 and box > study["per_object"]["box"]["accuracy"] + 0.1
    assert better["accuracy"] >= 0.88 and better["ece"] <= 0.1
    # The closed hand is still read worst: the last four frames, against the
    # three before them (measured: 16.7-17.0 against 5.3-5.7 degrees).
    per_frame = better["map_error"]["per_frame_from_end"]
    assert min(per_frame[k] for k in range(4)) > 2 * max(per_frame[k] for k in (5, 6, 7))


def test_learned_features_with_the_inclination_decide_every_new_viewpoint(default_recording):
    """Exp IV+'s fit on features learned from self-observation."""
    ours = _fit_v0(default_recording, learned_features=True, **EXP_IV_PLUS)
    on_new = evaluate(ours, default_recording, viewpoints=NEW)
    # measured: 1.000 on all 192 sequences, ECE 0.001, none flagged
    # uncertain; map 10.8 degrees (PCA: 12.6), inclination 15.6 (20.6)
    assert on_new["accuracy"] >= 0.98 and on_new["ece"] <= 0.03
    assert on_new["map_error"]["inclination_rmse_deg"] < 18.0
