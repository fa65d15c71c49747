"""What the learner has not done itself, it reads badly (`make test-study`).

Seed 1's four demonstrators all fold ring and little fingers away in a
precision grip; its learner does not. On features learned from its own
frames, the study's map and motor state then decide the box from new
viewpoints near chance (Exp IV's design of Table 2). The same world, with
a learner whose own precision grips go both ways
(`SimulationConfig.self_both_grips`; the people, their frames and the
learner's power grasps are the same bytes), decides them. See
reports/findings.md, "What the learner has not done itself, it does not read".
The two worlds (the late-closure reach of tests/e2e.py's `REPERTOIRE_WORLD`, where it
was measured) are simulated and fitted side by side, on the sweep engine.
"""

import pytest
from e2e import repertoire_task, run_tasks

from mirror_neurons.reports.sweep.engine import Task

#: Not in CI: about 20 minutes on 2 cores (1,201 s in the slow suite of 18
#: December 2026, which then took 50 min, over CI's 45 with the rest).
pytestmark = pytest.mark.study


def test_a_learner_reads_the_grips_it_makes_itself(tmp_path):
    runs = run_tasks([Task(name, repertoire_task, (str(tmp_path / name), name == "both"))
                      for name in ("own", "both")])  # fmt: skip
    for run in runs.values():
        assert [run["tuck"][f"s{i}"] for i in range(1, 5)] == [True] * 4
        assert run["tuck"]["self"] is False
    own, both = runs["own"]["result"], runs["both"]["result"]
    # One fit per world (each some 8 minutes of a core, mostly the encoder:
    # five seeds of both would add over an hour, more than CI has): measured
    # on two CPUs (the same code and package versions; one fit rounds
    # differently on each, see
    # reports/findings.md): 0.531 (ECE 0.178; v2 0.25, v3 0.33) -> 0.896
    # (ECE 0.032) on one, 0.698 (ECE 0.082; v3 0.50) -> 0.938 (ECE 0.029) on
    # an AMD EPYC without AVX-512. The bounds sit between the two CPUs'
    # readings of each side, not at either.
    assert own["test_accuracy"] <= 0.75
    assert both["test_accuracy"] >= max(0.85, own["test_accuracy"] + 0.2)
    assert both["test"]["ece"] <= 0.06 < own["test"]["ece"]
    assert min(v["accuracy"] for v in both["test"]["per_viewpoint"].values()) >= 0.7
