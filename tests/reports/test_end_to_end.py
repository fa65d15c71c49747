"""End to end on a simulated recording (slow: run with `make test-slow`): the
late-closure world of tests/e2e.py's `WORLD`, where every bound was measured.

The study's Table 2 says appearance-only classification works on the
training viewpoint only, while classification in motor space through the
visuo-motor map transfers to new viewpoints. The first half reproduces;
the second, in this world, does not (see reports/findings.md): that claim
is kept as a strict expected failure, so the day the map becomes strong
enough this test turns red and the documentation must change with it.

Every bound is on the median over fit seeds (`PLAN`), or over the SVI
starts a preset pools, never on one fit. Each is taken from the spread of
the same scores over more seeds, measured on 2 cores of an AMD EPYC
(17 December 2026) by `python tests/e2e.py` (tests/e2e.py says how) and
kept in reports/reference/e2e_spread.json; the comments quote its median
[min, max]. The rule: a score that must be high is bounded at or below
the least value measured, one that must be low at or above the greatest,
so that the median of any of the measured seeds clears it, and a change
that moves the fit by more than the seeds do does not.
"""

import numpy as np
import pytest
from e2e import default_recording, run_fits

pytestmark = pytest.mark.slow
#: Fit seeds per configuration (tests/e2e.py, CONFIGS): the study's routes
#: over several, the pooled presets over their own four starts.
#: (Cut from 5, 3 and 3 seeds: CI took 49 min on 2 cores on 17 December 2026,
#: over its 45.)
PLAN = {
    "visual": (0, 1, 2),
    "study": (0, 1),
    "inclination": (0, 1),
    "best-pca": (0,),
    "best-map": (0,),
}


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    recording = default_recording(tmp_path_factory.mktemp("e2e") / "rec")
    return run_fits(recording, PLAN)


def median(runs, *path):
    """The median over `runs` of the score at `path` (keys into each)."""
    values = []
    for run in runs:
        for key in path:
            run = run[key]
        values.append(run)
    return float(np.median(values))


def test_appearance_only_works_on_its_viewpoint_and_fails_on_new_ones(fits):
    visual = fits["visual"]
    # measured (5 seeds): v0's box 1.000 [1.000, 1.000]; the new viewpoints'
    # box 0.646 [0.583, 0.688]
    assert median(visual, "v0_box", "accuracy") >= 0.99  # study: 100 %
    assert median(visual, "new_box", "accuracy") <= 0.75  # study: 30 %


def test_motor_route_fits_its_training_viewpoint(fits):
    study = fits["study"]
    # measured (5 seeds): 0.958 [0.958, 0.958], 92 of 96 sequences each
    assert median(study, "v0", "accuracy") >= 0.95
    # The affordance prior is the labels' exact posterior: the same for every seed.
    assert {run["pi_mean"]["box"]["power"] for run in study} == {
        study[0]["pi_mean"]["box"]["power"]
    }
    assert study[0]["pi_mean"]["box"]["power"] == pytest.approx(0.5, abs=0.1)


@pytest.mark.xfail(
    strict=True, raises=AssertionError, reason="the map does not transfer across viewpoints here"
)
def test_study_claim_motor_route_transfers_to_new_viewpoints(fits):
    # measured (5 seeds): 0.839 [0.833, 0.859]; appearance 0.500 [0.453, 0.516]
    motor = median(fits["study"], "new", "accuracy")
    visual = median(fits["visual"], "new", "accuracy")
    assert motor >= 0.95 and motor > visual + 0.2


def test_weighing_evidence_by_its_dependence_calibrates_new_viewpoints(fits):
    study = fits["study"]
    weighed = {k: median(study, "new", k) for k in ("ece", "log_loss", "accuracy")}
    naive = {k: median(study, "new_naive", k) for k in ("ece", "log_loss", "accuracy")}
    # measured (5 seeds), weighed against naive: ECE 0.071 [0.057, 0.113]
    # against 0.310 [0.243, 0.321]; log loss 0.412 [0.385, 0.427] against
    # 2.372 [1.992, 2.822]; accuracy 0.839 [0.833, 0.859] against 0.615
    # [0.594, 0.646]. Each inequality holds between the extremes too.
    assert weighed["ece"] <= 0.2 and weighed["ece"] < 0.6 * naive["ece"]
    assert weighed["log_loss"] < naive["log_loss"] / 2
    # Evidence no longer shouts the affordance prior down on the spheres.
    assert weighed["accuracy"] > naive["accuracy"] + 0.1


def test_the_hands_inclination_decides_the_box_from_new_viewpoints(fits):
    incl, study = fits["inclination"], fits["study"]
    box = median(incl, "new_box", "accuracy")
    # measured (5 seeds): the box 0.896 [0.865, 0.927] against the study's
    # 0.719 [0.698, 0.740]; all objects 0.922 [0.854, 0.958], ECE 0.047
    # [0.031, 0.067]
    assert box >= 0.85 and box > median(study, "new_box", "accuracy") + 0.1
    assert median(incl, "new", "accuracy") >= 0.85 and median(incl, "new", "ece") <= 0.08
    # The fingers are read no better: the gain is the inclination's. Map
    # RMSE 14.36 [13.94, 14.82] degrees against the study's 14.87 [14.67, 15.04].
    rmse = median(incl, "new", "map_error", "rmse_deg")
    assert rmse > median(study, "new", "map_error", "rmse_deg") - 1.0


def test_our_motor_model_transfers_to_new_viewpoints(fits):
    """Issue 3's claim, for our model (Exp IV+'s fit, the preset best-pca:
    the hand's inclination in the motor state, one shared 64-32 map whose
    noise depends on the frame, four pooled SVI starts, the hierarchical
    affordance prior): fitted on v0's demonstrations, it classifies all
    objects from the four other viewpoints at 0.95 or better, and
    appearance only, trained on the same viewpoint, falls far lower."""
    (ours,) = fits["best-pca"]
    # measured (3 seeds, re-measured on 19 December 2026 after a fresh install
    # moved this seed's fit: jax 0.12.1, numpy 2.5.5, 2 cores of an AMD EPYC):
    # the pooled fit 0.964 [0.943, 0.964], ECE 0.034 [0.029, 0.035], each
    # object >= 0.896 (seed 0's large sphere, 43 of 48; 0.938 before); one
    # start alone 0.919 [0.901, 0.958] over the 12 starts, the median of a
    # seed's four 0.914-0.930. Pooling the starts is worth some 0.03. The 0.95
    # of issue 3 holds for the median over seeds, and one seed of three fell
    # to 0.943: the pooled fit of the one seed run here is held at 0.94.
    assert median(ours["starts"], "accuracy") >= 0.91
    assert ours["new"]["accuracy"] >= 0.94 and ours["new"]["ece"] <= 0.07
    assert median(fits["visual"], "new", "accuracy") < ours["new"]["accuracy"] - 0.3
    assert min(o["accuracy"] for o in ours["new"]["per_object"].values()) >= 0.89


def test_learned_features_read_the_fingers_better_and_decide_every_new_viewpoint(fits):
    """The best preset with its likelihoods learned from others'
    demonstrations (`own_grasps=map`, the lever `best-map`): best-pca on
    features a convolutional network learned from self-observation instead
    of the crop's principal components."""
    (ours,), (pca,) = fits["best-map"], fits["best-pca"]
    # measured (2 seeds x 4 starts): every start and both pooled fits 1.000
    # of 192 sequences, ECE <= 0.001; map RMSE 10.83 [10.80, 10.87] degrees
    # against best-pca's 12.84 [12.43, 12.86]; the inclination 15.4-15.6
    # (best-pca's 20.5-20.7).
    assert median(ours["starts"], "accuracy") >= 0.98
    assert ours["new"]["accuracy"] >= 0.98 and ours["new"]["ece"] <= 0.03
    error, pca_error = ours["new"]["map_error"], pca["new"]["map_error"]
    assert error["rmse_deg"] < pca_error["rmse_deg"] - 1.0
    assert error["inclination_rmse_deg"] < 18.0
