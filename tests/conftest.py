"""Shared fixtures: a tiny simulated recording, made once per session."""

import os
import tempfile
import warnings

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# JAX's persistent compilation cache for the tests (and the processes they
# start), not the user's (`reports.sweep.engine.default_cache`).
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    os.path.join(tempfile.gettempdir(), f"mirror-neurons-tests-{os.getuid()}", "jax"),
)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mirror_neurons.data.simulate import SimulationConfig, simulate  # noqa: E402

#: A tiny design that still covers every object, grasp and viewpoint, with
#: the hand masks the segmentation is scored against, its frames as images
#: (tests edit single frames).
TINY = SimulationConfig.tiny(write_masks=True, frame_format="png")


@pytest.fixture(scope="session")
def tiny_recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "tiny"
    simulate(out, seed=3, config=TINY, workers=1, progress=False)
    return out


@pytest.fixture(scope="session")
def fitted_motor(tiny_recording):
    """One quick fit of the tiny recording's v0 and v1 (the study's motor
    route, `fits.QUICK`), shared by every test that only reads it."""
    import jax
    from fits import QUICK

    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.inference.fit import fit
    from mirror_neurons.inference.settings import FitConfig

    config = FitConfig().replace(**QUICK, viewpoints=("v0", "v1"))
    return fit(load_recording(tiny_recording), config, key=jax.random.PRNGKey(0), progress=False)


@pytest.fixture
def read_kept_features(monkeypatch):
    """-> read(store, sequences, config, expected, refuse): the sequences' raw
    features read within `keeping_raw_features(store)` from nothing in
    memory, with `inference.dataset`'s `refuse` ("extract_raw" or
    "read_frames") raising "decoded again", each held equal to `expected`'s."""
    from mirror_neurons.inference import dataset

    def refused(*args, **kwargs):
        raise AssertionError("decoded again")

    def read(store, sequences, config, expected, refuse="read_frames"):
        dataset.forget_raw_features()  # as in another process: nothing in memory
        with monkeypatch.context() as patch:
            patch.setattr(dataset, refuse, refused)
            with dataset.keeping_raw_features(store):
                got = dataset.raw_features(sequences, config, progress=False, workers=1)
        for (v, f), (v2, f2) in zip(expected, got, strict=True):
            np.testing.assert_array_equal(v2, v)
            np.testing.assert_array_equal(f2, f)
        dataset.forget_raw_features()

    return read


@pytest.fixture(autouse=True)
def _strict_warnings():
    with warnings.catch_warnings():
        warnings.filterwarnings("error", module=r"mirror_neurons\..*")
        np.seterr(all="warn", under="ignore")  # underflow to 0 in exp() is harmless
        yield
