"""The slow suite's bounds (tests/e2e_claims.py) held to their rule on the
reference they were derived from (reports/reference/e2e_spread.json): each
at the measured extreme moved outward by one unit, and the slow suite's own
seeds clearing it on the reference. A bound loosened, or a reference
measured again without the bounds following it, fails here in seconds."""

import re
from pathlib import Path

import pytest
from e2e_claims import CLAIMS, PLAN, derived_bound, per_seed, reference, runs_of

ROOT = Path(__file__).resolve().parents[2]
REF = reference(ROOT / "reports" / "reference" / "e2e_spread.json")


def test_the_reference_is_the_shipped_world_measured_at_the_slow_suites_seeds():
    assert REF["world"] == "default"
    assert REF["command"].startswith("python tests/e2e.py")
    for name, seeds in PLAN.items():
        assert set(seeds) <= set(REF["seeds"][name]), name
    # "at least 5 seeds or starts" of every configuration
    for name in PLAN:
        runs = REF["scores"][name]
        assert len(runs) * len(runs[0].get("starts", [None])) >= 5, name


@pytest.mark.parametrize("name", list(CLAIMS))
def test_each_bound_sits_half_a_unit_outside_the_measured_extreme(name):
    claim = CLAIMS[name]
    assert claim.bound == pytest.approx(derived_bound(claim, REF), abs=1e-12)


@pytest.mark.parametrize("name", list(CLAIMS))
def test_the_slow_suites_seeds_clear_each_bound_on_the_reference_by_no_more_than_the_spread(name):
    claim = CLAIMS[name]
    ok, value = claim.holds(runs_of(REF, {c: PLAN[c] for c in claim.configs}))
    assert ok, (value, claim.bound)
    seeds = per_seed(claim, REF)
    assert abs(value - claim.bound) <= max(seeds) - min(seeds) + claim.unit / 2 + 1e-4


def test_the_slow_suite_checks_every_claim_and_only_claims_there_are():
    text = (ROOT / "tests" / "reports" / "test_end_to_end.py").read_text()
    named = re.findall(r'"([a-z0-9-]+)"', " ".join(re.findall(r"check\(fits, ([^)]*)\)", text)))
    assert sorted(named) == sorted(CLAIMS)
