"""The slow suite's end-to-end claims as data: each a score of the fits of
tests/e2e.py (a median over fit seeds, or over the SVI starts a preset
pools, never one fit), a direction and a bound.

Every bound is taken from reports/reference/e2e_spread.json (the shipped
default world, measured by `python tests/e2e.py`; its file holds the
command, the machine and the versions). The rule: the bound sits half a
`unit` outside the measured extreme of the claim's value over the
reference's seeds, `unit` being the smallest change the claim is about (one
sequence of the scored set, 1/n, for accuracies and calibration errors;
0.1 for a ratio of log losses; 0.1 degrees for a map's error). The extreme
passes and one unit beyond it fails: a slow-suite median at the extreme
fails when it moves by one sequence, and one inside the spread fails when
it moves past the spread. tests/reports/test_e2e_bounds.py holds every
bound to that rule on the reference, so that a bound loosened, or a
reference measured again without its bounds, fails the fast suite.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

#: Fit seeds per configuration that the slow suite runs (tests/e2e.py's
#: CONFIGS): the study's routes over three or two, the pooled presets over
#: their own four starts.
PLAN = {
    "visual": (0, 1, 2),
    "study": (0, 1, 2),
    "inclination": (0, 1),
    "best-pca": (0,),
    "best": (0,),
}

#: Sequences of each scored set of the default recording's design: v0's
#: (its 24 training trials' two cameras), v0's box, the four new viewpoints',
#: their box, one object of theirs.
N_V0, N_V0_BOX, N_NEW, N_NEW_BOX, N_NEW_OBJECT = 48, 24, 192, 96, 48


def median(runs: list[dict], *path) -> float:
    """The median over `runs` of the score at `path` (keys into each)."""
    values = []
    for run in runs:
        for key in path:
            run = run[key]
        values.append(run)
    return float(np.median(values))


def starts(runs: list[dict]) -> float:
    """The median over every SVI start of `runs` of its accuracy on the new viewpoints."""
    return float(np.median([s["accuracy"] for run in runs for s in run["starts"]]))


def worst_object(runs: list[dict]) -> float:
    """The median over `runs` of the least accuracy of one object on the new viewpoints."""
    return float(np.median([min(o["accuracy"] for o in r["new"]["per_object"].values())
                            for r in runs]))  # fmt: skip


@dataclass(frozen=True)
class Claim:
    """`value(fits) op bound`, `fits` being {configuration: [scores by seed]}."""

    value: Callable[[dict], float]
    op: str  # ">=" or "<="
    unit: float  # the smallest change the claim is about (see the module's rule)
    configs: tuple[str, ...]
    bound: float = float("nan")  # BOUNDS'

    def holds(self, fits: dict) -> tuple[bool, float]:
        v = self.value(fits)
        return (v >= self.bound if self.op == ">=" else v <= self.bound), v


def _claim(configs: str, value, op: str, unit: float) -> Claim:
    return Claim(value, op, unit, tuple(configs.split()))


def at(config: str, *path) -> Callable[[dict], float]:
    """The median over `config`'s seeds of the score at `path`."""
    return lambda f: median(f[config], *path)


def minus(a: Callable, b: Callable) -> Callable[[dict], float]:
    return lambda f: a(f) - b(f)


NEW_ACC, NEW_ECE, BOX_ACC = ("new", "accuracy"), ("new", "ece"), ("new_box", "accuracy")
FINGERS, INCLINATION = (
    ("new", "map_error", "rmse_deg"),
    ("new", "map_error", "inclination_rmse_deg"),
)

_CLAIMS: dict[str, Claim] = {
    # Appearance only works on its viewpoint (the study: 100 %) ...
    "appearance-v0-box": _claim("visual", at("visual", "v0_box", "accuracy"), ">=", 1 / N_V0_BOX),
    # ... and loses on new ones (the study: 30 %).
    "appearance-new-box": _claim("visual", at("visual", *BOX_ACC), "<=", 1 / N_NEW_BOX),
    "appearance-new": _claim("visual", at("visual", *NEW_ACC), "<=", 1 / N_NEW),
    # The motor route fits its training viewpoint.
    "motor-v0": _claim("study", at("study", "v0", "accuracy"), ">=", 1 / N_V0),
    # Weighing evidence by its dependence calibrates the new viewpoints; evidence
    # no longer shouts the affordance prior down on the spheres.
    "weighed-ece": _claim("study", at("study", *NEW_ECE), "<=", 1 / N_NEW),
    "weighed-ece-against-naive": _claim(
        "study", minus(at("study", "new_naive", "ece"), at("study", *NEW_ECE)), ">=", 1 / N_NEW
    ),
    "weighed-log-loss-ratio": _claim(
        "study",
        lambda f: at("study", "new_naive", "log_loss")(f) / at("study", "new", "log_loss")(f),
        ">=",
        0.1,
    ),
    "weighed-accuracy-gain": _claim(
        "study", minus(at("study", *NEW_ACC), at("study", "new_naive", "accuracy")), ">=", 1 / N_NEW
    ),
    # The hand's inclination decides the box from new viewpoints ...
    "inclination-box": _claim("inclination", at("inclination", *BOX_ACC), ">=", 1 / N_NEW_BOX),
    "inclination-box-gain": _claim(
        "inclination study",
        minus(at("inclination", *BOX_ACC), at("study", *BOX_ACC)),
        ">=",
        1 / N_NEW_BOX,
    ),
    "inclination-new": _claim("inclination", at("inclination", *NEW_ACC), ">=", 1 / N_NEW),
    "inclination-ece": _claim("inclination", at("inclination", *NEW_ECE), "<=", 1 / N_NEW),
    # ... and the fingers are read no better: the gain is the inclination's.
    "inclination-reads-fingers-alike": _claim(
        "inclination study", minus(at("study", *FINGERS), at("inclination", *FINGERS)), "<=", 0.1
    ),
    # Our motor model (best-pca, Exp IV+) transfers; appearance falls far lower.
    "best-pca-starts": _claim("best-pca", lambda f: starts(f["best-pca"]), ">=", 1 / N_NEW),
    "best-pca-new": _claim("best-pca", at("best-pca", *NEW_ACC), ">=", 1 / N_NEW),
    "best-pca-ece": _claim("best-pca", at("best-pca", *NEW_ECE), "<=", 1 / N_NEW),
    "best-pca-worst-object": _claim(
        "best-pca", lambda f: worst_object(f["best-pca"]), ">=", 1 / N_NEW_OBJECT
    ),
    "best-pca-over-appearance": _claim(
        "best-pca visual", minus(at("best-pca", *NEW_ACC), at("visual", *NEW_ACC)), ">=", 1 / N_NEW
    ),
    # The default preset (learned features, own grasps' likelihoods).
    "best-starts": _claim("best", lambda f: starts(f["best"]), ">=", 1 / N_NEW),
    "best-new": _claim("best", at("best", *NEW_ACC), ">=", 1 / N_NEW),
    "best-ece": _claim("best", at("best", *NEW_ECE), "<=", 1 / N_NEW),
    "best-worst-object": _claim("best", lambda f: worst_object(f["best"]), ">=", 1 / N_NEW_OBJECT),
    # Its learned features read the hand's inclination better than best-pca's components.
    "best-reads-inclination-better": _claim(
        "best best-pca", minus(at("best-pca", *INCLINATION), at("best", *INCLINATION)), ">=", 0.1
    ),
    "best-inclination-rmse": _claim("best", at("best", *INCLINATION), "<=", 0.1),
}


#: Each claim's bound, by the module's rule from the reference (its seeds'
#: [min, max] beside it): `python tests/e2e_claims.py` prints the table.
BOUNDS = {
    "appearance-v0-box": 0.9791,  # [1.0000, 1.0000] over 5 seeds
    "appearance-new-box": 0.7657,  # [0.7083, 0.7604] over 5 seeds
    "appearance-new": 0.5704,  # [0.5312, 0.5677] over 5 seeds
    "motor-v0": 0.9687,  # [0.9792, 1.0000] over 5 seeds
    "weighed-ece": 0.0708,  # [0.0311, 0.0681] over 5 seeds
    "weighed-ece-against-naive": 0.0609,  # [0.0636, 0.1109] over 5 seeds
    "weighed-log-loss-ratio": 5.1603,  # [5.2104, 6.5384] over 5 seeds
    "weighed-accuracy-gain": 0.0442,  # [0.0469, 0.0729] over 5 seeds
    "inclination-box": 0.901,  # [0.9062, 0.9375] over 5 seeds
    "inclination-box-gain": 0.0989,  # [0.1042, 0.1771] over 5 seeds
    "inclination-new": 0.914,  # [0.9167, 0.9583] over 5 seeds
    "inclination-ece": 0.0435,  # [0.0258, 0.0409] over 5 seeds
    "inclination-reads-fingers-alike": -0.2701,  # [-1.1825, -0.3202] over 5 seeds
    "best-pca-starts": 0.9401,  # [0.9427, 0.9583] over 3 seeds
    "best-pca-new": 0.9505,  # [0.9531, 0.9688] over 3 seeds
    "best-pca-ece": 0.0357,  # [0.0077, 0.0331] over 3 seeds
    "best-pca-worst-object": 0.927,  # [0.9375, 0.9479] over 3 seeds
    "best-pca-over-appearance": 0.3828,  # [0.3854, 0.4323] over 3 seeds
    "best-starts": 0.9973,  # [1.0000, 1.0000] over 3 seeds
    "best-new": 0.9973,  # [1.0000, 1.0000] over 3 seeds
    "best-ece": 0.0068,  # [0.0008, 0.0042] over 3 seeds
    "best-worst-object": 0.9895,  # [1.0000, 1.0000] over 3 seeds
    "best-reads-inclination-better": 2.9269,  # [2.9769, 3.4740] over 3 seeds
    "best-inclination-rmse": 18.5662,  # [17.8700, 18.5161] over 3 seeds
}

CLAIMS = {name: replace(c, bound=BOUNDS.get(name, float("nan"))) for name, c in _CLAIMS.items()}


def check(fits: dict, *names: str) -> None:
    """Asserts the claims `names` on `fits`, naming each that fails."""
    failed = []
    for name in names:
        ok, v = CLAIMS[name].holds(fits)
        if not ok:
            c = CLAIMS[name]
            failed.append(f"{name}: {v:.4f} is not {c.op} {c.bound:.4f}")
    assert not failed, "; ".join(failed)


def reference(path) -> dict:
    """The spread file tests/e2e.py writes (reports/reference/e2e_spread.json)."""
    return json.loads(Path(path).read_text())


def runs_of(ref: dict, plan: dict[str, tuple[int, ...]]) -> dict:
    """The reference's scores of `plan`'s seeds: {configuration: [scores by seed]}."""
    return {
        name: [ref["scores"][name][ref["seeds"][name].index(s)] for s in seeds]
        for name, seeds in plan.items()
    }


def per_seed(claim: Claim, ref: dict) -> list[float]:
    """The claim's value on each seed of the reference alone (the i-th seed
    of each of its configurations, for as many seeds as they all have)."""
    n = min(len(ref["seeds"][c]) for c in claim.configs)
    return [claim.value({c: [ref["scores"][c][i]] for c in claim.configs}) for i in range(n)]


def derived_bound(claim: Claim, ref: dict) -> float:
    """The module's rule: half a unit outside the extreme over the
    reference's seeds, rounded outward to four decimals."""
    values = per_seed(claim, ref)
    if claim.op == ">=":
        return float(np.floor((min(values) - claim.unit / 2) * 1e4) / 1e4)
    return float(np.ceil((max(values) + claim.unit / 2) * 1e4) / 1e4)


def table(ref: dict) -> str:
    """Markdown: each claim's median over the slow suite's seeds, its seeds'
    [min, max], its bound, and the bound the rule derives."""
    fits = runs_of(ref, {c: s for c, s in PLAN.items() if c in ref["scores"]})
    lines = ["| claim | slow suite's median | reference seeds [min, max] | bound | derived |",
             "|---|---|---|---|---|"]  # fmt: skip
    for name, c in CLAIMS.items():
        v, seeds = c.value(fits), per_seed(c, ref)
        lines.append(f"| {name} | {v:.4f} | [{min(seeds):.4f}, {max(seeds):.4f}] (n={len(seeds)}) "
                     f"| {c.op} {c.bound:.4f} | {derived_bound(c, ref):.4f} |")  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(
        table(reference(sys.argv[1] if len(sys.argv) > 1 else "reports/reference/e2e_spread.json"))
    )
