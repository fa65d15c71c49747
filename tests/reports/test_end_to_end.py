"""End to end on the shipped default world (slow: run with `make test-slow`):
the recording of seed 0, each configuration of tests/e2e.py fitted on v0's
demonstrations and all self-observation, scored on v0 and on the four new
viewpoints.

The study's Table 2 says appearance-only classification works on the
training viewpoint only, while classification in motor space through the
visuo-motor map transfers to new viewpoints. The first half reproduces;
the second, for the study's own route, does not (reports/findings.md):
that claim is kept as a strict expected failure, so the day the map becomes
strong enough this test turns red and the documentation must change with it.

The claims and their bounds are data (tests/e2e_claims.py: each a median
over fit seeds or over the SVI starts a preset pools, never one fit, its
bound derived from reports/reference/e2e_spread.json by the rule written
there; tests/reports/test_e2e_bounds.py holds the bounds to that rule).
"""

import csv
from pathlib import Path

import numpy as np
import pytest
from e2e import default_recording, run_fits
from e2e_claims import PLAN, check, median
from scipy import integrate, special

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return default_recording(tmp_path_factory.mktemp("e2e") / "rec")


@pytest.fixture(scope="module")
def fits(recording):
    return run_fits(recording, PLAN)


def test_appearance_only_works_on_its_viewpoint_and_fails_on_new_ones(fits):
    check(fits, "appearance-v0-box", "appearance-new-box", "appearance-new")


def exact_pi_mean(counts: np.ndarray, rate: float = 1.0) -> np.ndarray:
    """E[pi | counts] `(O, G)` under pi[o] ~ Dirichlet(alpha), alpha ~
    Exponential(rate) (model.joint), by quadrature over alpha: the
    reference the fit's own grid is held to."""
    g, n = counts.shape[1], counts.sum(1)

    def log_post(a):
        per_object = special.gammaln(g * a) - special.gammaln(n + g * a)
        return -rate * a + np.sum(
            per_object + np.sum(special.gammaln(counts + a) - special.gammaln(a), 1)
        )

    peak = max(log_post(a) for a in np.geomspace(1e-3, 1e3, 61))
    weight = lambda a: np.exp(log_post(a) - peak)  # noqa: E731
    z = integrate.quad(weight, 0, np.inf, epsabs=0, epsrel=1e-10, limit=200)[0]
    out = np.empty(counts.shape)
    for o, row in enumerate(counts):
        for j, c in enumerate(row):
            mean = lambda a: weight(a) * (c + a) / (n[o] + g * a)  # noqa: E731, B023
            out[o, j] = integrate.quad(mean, 0, np.inf, epsabs=0, epsrel=1e-10, limit=200)[0] / z
    return out


def v0_trial_counts(recording: Path) -> tuple[list[str], list[str], np.ndarray]:
    """Trials per (object, grasp) among v0's demonstrations, read from the
    manifest itself (a trial's two cameras are one trial)."""
    rows = list(csv.DictReader((recording / "manifest.csv").open()))
    demos = [r for r in rows if r["sequence"].startswith("demo-") and r["viewpoint"] == "v0"]
    trials = {(r["sequence"].rsplit("-", 1)[0], r["object"], r["grasp"]) for r in demos}
    objects = sorted({o for _, o, _ in trials})
    grasps = sorted({g for _, _, g in trials} | {"power", "precision"})
    counts = np.zeros((len(objects), len(grasps)))
    for _, o, g in trials:
        counts[objects.index(o), grasps.index(g)] += 1
    return objects, grasps, counts


def test_motor_route_fits_its_training_viewpoint(fits, recording):
    check(fits, "motor-v0")
    # The affordance prior is the labels' exact posterior: the same for every
    # seed, and the quadrature's to within the fit's grid over the
    # concentration (they agree to 1e-8 on the counts of this design).
    study = fits["study"]
    assert all(run["pi_mean"] == study[0]["pi_mean"] for run in study)
    objects, grasps, counts = v0_trial_counts(recording)
    exact = exact_pi_mean(counts)
    got = np.array([[study[0]["pi_mean"][o][g] for g in grasps] for o in objects])
    np.testing.assert_allclose(got, exact, atol=1e-6, rtol=0)


@pytest.mark.xfail(
    strict=True, raises=AssertionError, reason="the study's map does not transfer across viewpoints"
)
def test_study_claim_motor_route_transfers_to_new_viewpoints(fits):
    motor = median(fits["study"], "new", "accuracy")
    visual = median(fits["visual"], "new", "accuracy")
    assert motor >= 0.95 and motor > visual + 0.2


def test_weighing_evidence_by_its_dependence_calibrates_new_viewpoints(fits):
    # Evidence no longer shouts the affordance prior down on the spheres.
    check(fits, "weighed-ece", "weighed-ece-against-naive", "weighed-log-loss-ratio",
          "weighed-accuracy-gain")  # fmt: skip


def test_the_hands_inclination_decides_the_box_from_new_viewpoints(fits):
    check(fits, "inclination-box", "inclination-box-gain", "inclination-new", "inclination-ece",
          "inclination-reads-fingers-alike")  # fmt: skip


def test_our_motor_model_transfers_to_new_viewpoints(fits):
    """Exp IV+'s fit (the preset best-pca: the hand's inclination in the
    motor state, one shared 64-32 map whose noise depends on the frame,
    four pooled SVI starts, the hierarchical affordance prior), fitted on
    v0's demonstrations, classifies all objects from the four other
    viewpoints, and appearance only, trained on the same viewpoint, falls
    far lower."""
    check(fits, "best-pca-starts", "best-pca-new", "best-pca-ece", "best-pca-worst-object",
          "best-pca-over-appearance")  # fmt: skip


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="in the shipped world the learned features read the fingers as the components do",
)
def test_learned_features_read_the_fingers_better_than_principal_components(fits):
    # The late-closure world's finding (reports/reference/late-closure/
    # e2e_spread.json: 10.83 degrees against best-pca's 12.51). In the shipped
    # world (reports/reference/e2e_spread.json) 13.46 [13.01, 13.49] against
    # 13.66 [13.40, 13.69]: what they add is the hand's inclination.
    gap = median(fits["best-pca"], "new", "map_error", "rmse_deg") - median(
        fits["best"], "new", "map_error", "rmse_deg"
    )
    assert gap >= 1.0


def test_the_default_preset_decides_every_object_from_new_viewpoints(fits):
    """The default preset (`best`): best-pca on features a convolutional
    network learned from self-observation, its grasp likelihoods learned
    from the glove of the learner's own grasps; its map reads the hand's
    inclination better than best-pca's principal components."""
    check(fits, "best-starts", "best-new", "best-ece", "best-worst-object",
          "best-reads-inclination-better", "best-inclination-rmse")  # fmt: skip
