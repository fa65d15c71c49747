"""The quick fit settings of the tiny recording (`QUICK`; the fit itself is the session fixture
`fitted_motor` in conftest.py), and a recount of an evaluation from its own rows, shared by
the inference and command-line tests (importable: `tests/` is on the path)."""

import numpy as np
import pytest

QUICK = dict(svi_steps=300, n_draws=20, n_pca=5, n_components=2, window=4)


def recount_evaluation(ev, objects: dict[str, str]) -> None:
    """Checks an evaluation's every table against its own per-sequence rows
    (`objects`: each sequence's object), recomputed here independently."""
    rows = ev["sequences"]
    grasps = ev["grasps"]
    right = np.array([r["decision"] == r["truth"] for r in rows])
    p_truth = np.array([r["p_truth"] for r in rows])
    p_decision = np.array([r["p_decision"] for r in rows])
    assert ev["n_sequences"] == len(rows)
    assert ev["accuracy"] == pytest.approx(right.mean(), abs=1e-12)
    confusion = np.zeros((len(grasps), len(grasps)), int)
    for r in rows:
        confusion[grasps.index(r["truth"]), grasps.index(r["decision"])] += 1
    assert ev["confusion"] == confusion.tolist()
    assert ev["log_loss"] == pytest.approx(-np.log(p_truth).mean(), rel=1e-6)
    if len(grasps) == 2:  # the other grasp's probability is the rest
        assert ev["brier"] == pytest.approx((2 * (1 - p_truth) ** 2).mean(), rel=1e-6)
    gaps = {}
    for conf, ok in zip(p_decision, right, strict=True):
        gaps.setdefault(min(int(conf * 10), 9), []).append((conf, ok))
    ece = sum(len(g) / len(rows) * abs(np.mean([o for _, o in g]) - np.mean([c for c, _ in g]))
              for g in gaps.values())  # fmt: skip
    assert ev["ece"] == pytest.approx(ece, abs=1e-9)
    assert ev["uncertain"] == sum(r["uncertain"] for r in rows)
    sure = right[[not r["uncertain"] for r in rows]]
    assert ev["sure"]["n_sequences"] == len(sure)
    for key, group in (("per_viewpoint", lambda r: r["viewpoint"]),
                       ("per_object", lambda r: objects[r["sequence"]])):  # fmt: skip
        table: dict[str, list[bool]] = {}
        for r, ok in zip(rows, right, strict=True):
            table.setdefault(group(r) or "", []).append(bool(ok))
        assert ev[key] == {
            k: {"accuracy": pytest.approx(np.mean(v), abs=1e-12), "n_sequences": len(v)}
            for k, v in sorted(table.items())
        }
