"""Shared fixtures: a tiny simulated recording, made once per session."""

import os
import warnings

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mirror_neurons.data.simulate import SimulationConfig, simulate  # noqa: E402

#: A tiny design that still covers every object, grasp and viewpoint.
TINY = SimulationConfig.tiny()


@pytest.fixture(scope="session")
def tiny_recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "tiny"
    simulate(out, seed=3, config=TINY, workers=1, progress=False)
    return out


@pytest.fixture(autouse=True)
def _strict_warnings():
    with warnings.catch_warnings():
        warnings.filterwarnings("error", module=r"mirror_neurons\..*")
        np.seterr(all="warn", under="ignore")  # underflow to 0 in exp() is harmless
        yield
