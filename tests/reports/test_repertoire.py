"""What the learner has not done itself, it reads badly (slow: `make test-slow`).

Seed 1's four demonstrators all fold ring and little fingers away in a
precision grip; its learner does not. On features learned from its own
frames, the study's map and motor state then decide the box from new
viewpoints near chance (Exp IV's design of Table 2). The same world, with
a learner whose own precision grips go both ways
(`SimulationConfig.self_both_grips`; the people, their frames and the
learner's power grasps are the same bytes), decides them. See README,
"What the learner has not done itself, it does not read".
"""

import dataclasses
import json

import pytest

from mirror_neurons.data.recording import load_recording
from mirror_neurons.data.simulate import SimulationConfig, simulate
from mirror_neurons.reports.reproduce import EXPERIMENTS, ReproduceConfig, run_experiment

pytestmark = pytest.mark.slow
EXP_IV_LEARNED = dataclasses.replace(EXPERIMENTS[3], overrides=(("learned_features", True),))


def _exp_iv(tmp_path_factory, both: bool) -> dict:
    config = SimulationConfig(write_masks=False, self_both_grips=both)
    rec = simulate(tmp_path_factory.mktemp("rep") / "rec", seed=1, config=config, progress=False)
    subjects = json.loads((rec / "truth" / "truth.json").read_text())["subjects"]
    assert [subjects[f"s{i}"]["tuck"] for i in range(1, 5)] == [True] * 4
    assert subjects["self"]["tuck"] is False
    return run_experiment(load_recording(rec), EXP_IV_LEARNED, ReproduceConfig(), 1)[0]


def test_a_learner_reads_the_grips_it_makes_itself(tmp_path_factory):
    own = _exp_iv(tmp_path_factory, both=False)
    both = _exp_iv(tmp_path_factory, both=True)
    # Measured on two CPUs (the same code and package versions; one fit
    # rounds differently on each, see reports/findings.md): 0.531 (ECE 0.178; v2 0.25,
    # v3 0.33) -> 0.896 (ECE 0.032) on one, 0.698 (ECE 0.082; v3 0.50) ->
    # 0.938 (ECE 0.029) on an AMD EPYC without AVX-512.
    assert own["test_accuracy"] <= 0.75
    assert both["test_accuracy"] >= max(0.85, own["test_accuracy"] + 0.2)
    assert both["test"]["ece"] <= 0.06 < own["test"]["ece"]
    assert min(v["accuracy"] for v in both["test"]["per_viewpoint"].values()) >= 0.7
