"""The levers of `mirror study levers`: each a named variant of a row of
Table 2 (its preset with a few settings changed) and what it tests, the
baseline each is paired with seed by seed, and the plain rules scored
beside every fit. A new lever is one entry of `LEVERS`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from mirror_neurons.reports.studies.experiments import (
    BEST,
    BEYOND,
    EXPERIMENTS,
    Experiment,
)

EXP_IV = EXPERIMENTS[3]


EXP_IV_PLUS = BEYOND[0]


@dataclass(frozen=True)
class Lever:
    """A variant of `row` (`overrides` on its preset) and what it tests."""

    name: str
    row: Experiment
    overrides: tuple[tuple[str, object], ...]
    doc: str

    @property
    def needs_estimator(self) -> bool:
        """Whether it reads the pretrained hand-pose estimator (`make peers`)."""
        return ("landmarks", True) in self.overrides

    @property
    def experiment(self) -> Experiment:
        return replace(self.row, overrides=self.row.overrides + self.overrides)


#: The levers, the first of each row its baseline. Append; a name is a folder.
LEVERS = {
    lever.name: lever
    for lever in (
        Lever("study", EXP_IV, (), "Exp IV as the study built it: the baseline"),
        Lever(
            "own-likelihood",
            EXP_IV,
            (("own_grasps", "likelihood"),),
            "the grasp likelihoods also learn from the learner's own grasps' glove",
        ),
        Lever(
            "own-only",
            EXP_IV,
            (("own_grasps", "only"),),
            "the purest mirror model: likelihoods from the learner's own grasps alone",
        ),
        Lever(
            "learned",
            EXP_IV,
            (("learned_features", True),),
            "features learned from self-observation in place of the PCA",
        ),
        Lever(
            "learned-own-only",
            EXP_IV,
            (("learned_features", True), ("own_grasps", "only")),
            "learned features and likelihoods from the learner's own grasps",
        ),
        Lever("best", BEST, (), "the best preset as it stands"),
        Lever(
            "demo-noise",
            EXP_IV,
            (("demo_noise", "learned"),),
            "the map's readings of others' demonstrations with a noise of their own, learned "
            "from them",
        ),
        Lever(
            "demo-noise-cut",
            EXP_IV,
            (("demo_noise", "learned"), ("cut_feedback", True)),
            "that noise, and a map trained on self-observation alone (a cut model)",
        ),
        Lever(
            "demo-noise-cut-one-mode",
            EXP_IV,
            (("demo_noise", "learned"), ("cut_feedback", True), ("n_components", 1)),
            "both, with one Gaussian per grasp and object in place of learned modes",
        ),
        Lever(
            "error-rank-2",
            EXP_IV,
            (("map_error_rank", 2),),
            "a map error shared across joints (rank 2) on top of each joint's noise",
        ),
        Lever(
            "error-rank-1",
            EXP_IV,
            (("map_error_rank", 1),),
            "a map error shared across joints in one direction",
        ),
        Lever(
            "error-rank-2-cut",
            EXP_IV,
            (("map_error_rank", 2), ("cut_feedback", True)),
            "that error, and a map trained on self-observation alone (a cut model)",
        ),
        Lever("best-pca", EXP_IV_PLUS, (), "Exp IV+ (the best-pca preset) as it stands"),
        Lever(
            "best-pca-own",
            EXP_IV_PLUS,
            (("own_grasps", "likelihood"),),
            "Exp IV+ whose likelihoods also learn from the learner's own grasps' glove",
        ),
        Lever(
            "best-own",
            BEST,
            (("own_grasps", "likelihood"),),
            "the best preset whose likelihoods also learn from the learner's own grasps' glove",
        ),
        Lever(
            "best-map",
            BEST,
            (("own_grasps", "map"),),
            "the best preset whose likelihoods learn from others' demonstrations alone (own "
            "grasps teach the map only)",
        ),
        Lever(
            "best-own-only",
            BEST,
            (("own_grasps", "only"),),
            "the best preset whose likelihoods learn from the learner's own grasps' glove alone",
        ),
        Lever(
            "best-map-temper",
            BEST,
            (("own_grasps", "map"), ("temper", "own")),
            "best-map whose evidence weight is tempered by a factor learned from the learner's "
            "own grasps, recognised through the map",
        ),
        Lever(
            "best-own-temper",
            BEST,
            (("own_grasps", "likelihood"), ("temper", "own")),
            "best-own with that tempering",
        ),
        Lever(
            "best-own-only-temper",
            BEST,
            (("own_grasps", "only"), ("temper", "own")),
            "best-own-only with that tempering",
        ),
        Lever(
            "binocular",
            EXP_IV,
            (("binocular", True),),
            "both eyes of a trial read together, weighed by the trials' own correlation",
        ),
        Lever(
            "best-pca-binocular",
            EXP_IV_PLUS,
            (("binocular", True),),
            "Exp IV+ with both eyes of a trial read together",
        ),
        Lever(
            "best-pca-rank-1",
            EXP_IV_PLUS,
            (("map_error_rank", 1),),
            "Exp IV+ with a map error shared across joints in one direction",
        ),
        Lever(
            "smooth",
            EXP_IV,
            (("trajectory", "smooth"),),
            "each sequence read as one latent motor trajectory, smooth over its frames",
        ),
        Lever(
            "best-pca-smooth",
            EXP_IV_PLUS,
            (("trajectory", "smooth"),),
            "Exp IV+ with each sequence read as one smooth latent trajectory",
        ),
        Lever(
            "best-rank-1",
            BEST,
            (("map_error_rank", 1),),
            "the best preset with a map error shared across joints in one direction",
        ),
        Lever(
            "best-augment",
            BEST,
            (("encoder.rotation", 15.0), ("encoder.zoom", 0.1)),
            "the best preset whose encoder also learns from crops turned (+-15 degrees) and "
            "scaled (+-10 %)",
        ),
        Lever(
            "peer-landmarks",
            EXP_IV,
            (("features", "visual"), ("landmarks", True)),
            "the peer-landmarks preset on Exp IV's split: a pretrained hand-pose estimator's "
            "angles classified, no map (needs make peers)",
        ),
        Lever(
            "mirror-landmarks",
            BEST,
            (("learned_features", False), ("landmarks", True), ("inclination", "off")),
            "the mirror-landmarks preset on best's split: the estimator's angles as the input "
            "of best's map, learned by self-observation (needs make peers)",
        ),
    )  # fmt: skip
}


#: The lever Exp IV's levers are compared with, seed by seed.
BASELINE = "study"


def baseline_of(name: str) -> str:
    """The lever `name` is compared with, seed by seed: the first of its row."""
    row = LEVERS[name].row
    return next(n for n, lever in LEVERS.items() if lever.row == row)


#: The plain rules of a result, by the name of their accuracy in an entry.
RULES = {
    "plain_rule_accuracy": "plain_rule",
    "plain_rule_with_own_accuracy": "plain_rule_with_own",
    "plain_rule_own_readings_accuracy": "plain_rule_own_readings",
    "plain_rule_own_glove_accuracy": "plain_rule_own_glove",
}
