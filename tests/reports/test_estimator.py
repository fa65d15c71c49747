"""The estimator's detection rates (`reports.studies.estimator`), on
planted readings: shares of frames by role and viewpoint, over every frame
and over the last ones."""

from types import SimpleNamespace

import numpy as np

from mirror_neurons.inference import dataset as ds
from mirror_neurons.reports.studies import estimator


def test_detection_rates_by_role_and_viewpoint(monkeypatch):
    seqs = [SimpleNamespace(role="demonstration", viewpoint="v1"),
            SimpleNamespace(role="demonstration", viewpoint="v2"),
            SimpleNamespace(role="self", viewpoint="v1")]  # fmt: skip
    # v1: found in the first 12 of 20 frames (so in none of the last 8).
    founds = [np.arange(20) < 12, np.zeros(20, bool), np.ones(10, bool)]
    monkeypatch.setattr(ds, "raw_features", lambda s, c, progress: [(None, f) for f in founds])
    rates = estimator.detection(SimpleNamespace(sequences=seqs))
    assert rates["demonstration/v1"] == {"frames": 20, "found": 0.6, "found_last_8": 0.0}
    assert rates["demonstration/v2"] == {"frames": 20, "found": 0.0, "found_last_8": 0.0}
    assert rates["demonstration/all"] == {"frames": 40, "found": 0.3, "found_last_8": 0.0}
    assert rates["self/all"] == rates["self/v1"] == {"frames": 10, "found": 1.0,
                                                      "found_last_8": 1.0}  # fmt: skip
    assert set(rates) == {"demonstration/all", "demonstration/v1", "demonstration/v2",
                          "self/all", "self/v1"}  # fmt: skip
