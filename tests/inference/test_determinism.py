"""The same key gives the same fit to the bit on one machine: in another
process, with one feature-extraction thread or one per core, with XLA on
one thread or on all cores, and compiled at the package's LLVM level
(`data.support.xla`) or at XLA's own default."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mirror_neurons.data.support.xla import COMPILE_LEVEL, LEVEL_FLAG

#: Fits the tiny recording (argv[1]) and writes its draws, diagnostics and
#: evaluation to argv[2]; argv[3] is the number of feature threads (0: one
#: per core). XLA's threads are set by the environment it starts in.
SCRIPT = """
import json, os, sys
import numpy as np
import jax
from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference import dataset
from mirror_neurons.inference.evaluate import evaluate
from mirror_neurons.inference.fit import fit

threads = int(sys.argv[3]) or None
extract = dataset.raw_features
dataset.raw_features = lambda *a, **k: extract(*a, **(k | {"workers": threads}))
rec = load_recording(sys.argv[1])
overrides = {"svi_steps": 250, "n_draws": 20, "window": 4, "n_components": 2,
             "viewpoints": ("v0", "v1"), "self_batch": 16}
model = fit(rec, key=jax.random.PRNGKey(7), preset="study", overrides=overrides, progress=False)
scores = dict(evaluate(model, rec, viewpoints=("v2", "v3")))
np.savez(sys.argv[2] + ".npz", **model.flat_draws())
with open(sys.argv[2] + ".json", "w") as f:
    json.dump({"diagnostics": model.diagnostics, "evaluation": scores,
               "xla_flags": os.environ["XLA_FLAGS"]}, f, sort_keys=True, default=float)
"""

#: XLA confined to one thread (what a Dask worker of one thread runs).
ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
#: XLA's own default level for its LLVM backend, in place of the package's.
XLA_DEFAULT_LEVEL = f"{LEVEL_FLAG}=3"


def _start_fit(recording, out, feature_threads, xla_flags, hash_seed):
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONHASHSEED=str(hash_seed))
    env.pop("XLA_FLAGS", None)
    if xla_flags:
        env["XLA_FLAGS"] = xla_flags
    argv = [sys.executable, "-c", SCRIPT, str(recording), str(out), str(feature_threads)]
    return subprocess.Popen(argv, env=env)


def _read_fit(out):
    with np.load(f"{out}.npz") as z:
        draws = {k: z[k] for k in z.files}
    with open(f"{out}.json") as f:
        rest = json.load(f)
    rest["diagnostics"].pop("seconds")  # wall-clock time
    return draws, rest


#: The loss's own trace, which does not steer the fit: measured on 2 cores of
#: an AMD EPYC (17 December 2026), its float32 value differs between processes
#: in the 7th digit (3008.8640 against 3008.8643; the tail's relative change
#: 0.0385233 against 0.0385232, 2.8e-6 apart) while every draw, and so every
#: decision, is the same to the bit. The cause: numpyro's Trace_ELBO sums its
#: sites' terms in the order of a set of their names, which follows the
#: process's string hash seed (the two processes here have different ones);
#: the gradient does not depend on that order. It is compared to 1e-5.
LOSS_TRACE = ("final_loss", "loss_per_frame", "tail_relative_change")


@pytest.mark.slow
def test_a_fit_is_the_same_to_the_bit_in_another_process_on_other_threads(tiny_recording, tmp_path):
    """Two processes, the second with one feature thread (the first: one
    per core), XLA on one thread (the first: on all cores) and at XLA's
    default level (the first: the package's) and another string hash seed."""
    assert COMPILE_LEVEL != 3  # the two levels differ
    # (side by side: what they share is the cores, which decide no bit)
    runs = (("a", 0, None, 1), ("b", 1, f"{ONE_THREAD} {XLA_DEFAULT_LEVEL}", 2))
    procs = [_start_fit(tiny_recording, tmp_path / out, *rest) for out, *rest in runs]
    try:
        assert [p.wait(timeout=600) for p in procs] == [0, 0]
    finally:
        for p in procs:
            p.kill()
    base, other = _read_fit(tmp_path / "a"), _read_fit(tmp_path / "b")
    flags = base[1].pop("xla_flags"), other[1].pop("xla_flags")
    assert flags == (f"{LEVEL_FLAG}={COMPILE_LEVEL}", f"{ONE_THREAD} {XLA_DEFAULT_LEVEL}")
    assert base[0].keys() == other[0].keys()
    for name in base[0]:
        np.testing.assert_array_equal(base[0][name], other[0][name], err_msg=name)
    loss = {k: (base[1]["diagnostics"].pop(k), other[1]["diagnostics"].pop(k)) for k in LOSS_TRACE}
    assert base[1] == other[1]  # the evaluation and every other diagnostic, exactly
    for name, (a, b) in loss.items():
        assert a == pytest.approx(b, rel=1e-5), name
