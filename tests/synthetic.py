"""Synthetic model data with known truth, shared by the model and inference tests
(importable from any test: `tests/` is on the path through its conftest)."""

import jax
import jax.numpy as jnp
import numpy as np
from numpyro import handlers

from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import ModelData, grasp_model
from mirror_neurons.model.vmm import VMMWeights

CELLS = ((0, 0), (0, 2), (1, 1), (1, 2))  # power: large, box; precision: small, box


def tiny_config(features="motor", k=3, d=4, din=3, h=2):
    return ModelConfig(
        n_grasps=2,
        n_objects=3,
        cells=CELLS,
        n_dims=d if features == "visual" else 15,
        n_inputs=din,
        features=features,
        n_components=k,
        n_hidden=h,
    )


def tiny_data(rng, config, nb=7, s=5, t=3, glove=True):
    f = s * t
    din = config.n_inputs
    d = config.n_dims
    cell = np.repeat(rng.integers(0, config.n_cells, s), t)
    g = np.array([config.cells[c][0] for c in cell[::t]])
    o = np.array([config.cells[c][1] for c in cell[::t]])
    return ModelData(
        self_v=jnp.asarray(rng.normal(size=(nb, din)), jnp.float32),
        self_m=jnp.asarray(rng.normal(size=(nb, 15)), jnp.float32),
        seq_grasp=jnp.asarray(g),
        seq_object=jnp.asarray(o),
        demo_v=jnp.asarray(
            rng.normal(size=(f, din if config.features == "motor" else d)), jnp.float32
        ),
        demo_m=jnp.asarray(rng.normal(size=(f, 15)), jnp.float32),
        demo_cell=jnp.asarray(cell),
        demo_glove=jnp.full(f, glove),
        demo_seen=jnp.ones(f, bool),
    )


def visual_data(rng, cells_modes, n_seq=60, t=4, d=2, pi=None):
    """Sequences whose frames come from planted mixtures with known modes."""
    # Planted modes at least 4 units apart (noise 0.3): unambiguously distinct.
    ring = 4.0 * np.stack([np.cos(np.arange(6)), np.sin(np.arange(6))], 1)[:, :d]
    centres = {c: ring[rng.permutation(6)[:m]] for c, m in cells_modes.items()}
    cfg_cells = tuple(sorted(cells_modes))
    seqs = []
    for o in range(3):
        p = pi[o] if pi is not None else None
        for _ in range(n_seq):
            options = [c for c in cfg_cells if c[1] == o]
            if p is not None:
                g = rng.choice(2, p=p)
                c = (g, o) if (g, o) in cells_modes else options[0]
            else:
                c = options[rng.integers(len(options))]
            seqs.append(c)
    v, cell = [], []
    for c in seqs:
        k = rng.integers(len(centres[c]), size=t)
        v.append(centres[c][k] + 0.3 * rng.normal(size=(t, d)))
        cell += [cfg_cells.index(c)] * t
    f = len(cell)
    data = ModelData(
        self_v=jnp.zeros((0, d)),
        self_m=jnp.zeros((0, 15)),
        seq_grasp=jnp.asarray([c[0] for c in seqs]),
        seq_object=jnp.asarray([c[1] for c in seqs]),
        demo_v=jnp.asarray(np.concatenate(v), jnp.float32),
        demo_m=jnp.zeros((f, 15)),
        demo_cell=jnp.asarray(cell),
        demo_glove=jnp.zeros(f, bool),
        demo_seen=jnp.ones(f, bool),
    )
    cfg = ModelConfig(
        n_grasps=2,
        n_objects=3,
        cells=cfg_cells,
        n_dims=d,
        n_inputs=d,
        features="visual",
        n_components=5,
        mode_concentration=0.5,
    )
    return cfg, data


def map_data(v, m, n_train=1200):
    """Frames of a planted map: the first `n_train` as self-observation, four
    gloved demonstration frames (one per cell) to complete the model."""
    return ModelData(
        self_v=jnp.asarray(v[:n_train], jnp.float32),
        self_m=jnp.asarray(m[:n_train], jnp.float32),
        seq_grasp=jnp.asarray([0, 0, 1, 1]),
        seq_object=jnp.asarray([0, 2, 1, 2]),
        demo_v=jnp.asarray(v[n_train : n_train + 4], jnp.float32),
        demo_m=jnp.asarray(m[n_train : n_train + 4], jnp.float32),
        demo_cell=jnp.asarray([0, 1, 2, 3]),
        demo_glove=jnp.ones(4, bool),
        demo_seen=jnp.ones(4, bool),
    )


def random_vmm(rng) -> VMMWeights:
    """A random 15-5-1 network per joint, 15 joints, to plant as ground truth."""
    return VMMWeights(
        jnp.asarray(rng.normal(size=(15, 5, 15)) / np.sqrt(15)),
        jnp.asarray(rng.normal(size=(15, 5)) * 0.3),
        jnp.asarray(rng.normal(size=(15, 5))),
        jnp.asarray(rng.normal(size=15) * 0.3),
    )


def numpy_map(p: dict, v: np.ndarray) -> np.ndarray:
    """The map of one draw, in numpy: per-joint networks or the shared one."""
    if "map0_w" in p:
        n = sum(1 for k in p if k.startswith("map") and k.endswith("_w"))
        h = v
        for i in range(n):
            h = h @ p[f"map{i}_w"] + p[f"map{i}_b"]
            h = np.tanh(h) if i < n - 1 else h
        return h
    hidden = np.tanh(np.einsum("nd,dhj->nhj", v, p["w1"]) + p["b1"])  # w1 (Din, H, J)
    return np.sum(hidden * p["w2"], axis=1) + p["b2"]


def trace_model(cfg, data):
    """The model's trace, taken abstractly (no op-by-op compilation)."""
    out = {}

    def run():
        tr = handlers.trace(handlers.seed(grasp_model, 0)).get_trace(cfg, data)
        out.update(tr)
        return 0

    jax.eval_shape(run)
    return out


def two_grasp_fit(key, data, test_v, n_dims=15, **config):
    """SVI (2,000 steps, 20 draws) of a planted model of two grasps of one
    object, one Gaussian each, on `data`; and each row of `test_v (N, D)`
    decided as a one-frame sequence -> (draws flattened over starts, decisions)."""
    from mirror_neurons.inference.recognize import grasp_log_posterior
    from mirror_neurons.inference.settings import InferenceSettings
    from mirror_neurons.inference.svi import fit_svi

    cfg = ModelConfig(n_grasps=2, n_objects=1, cells=((0, 0), (1, 0)), n_dims=n_dims,
                      n_inputs=n_dims, n_components=1, **config)  # fmt: skip
    settings = InferenceSettings(svi_steps=2000, n_draws=20, learning_rate=0.01)
    draws, _ = fit_svi(key, cfg, data, settings, progress=False)
    d = {k: jnp.asarray(x.reshape(-1, *x.shape[2:])) for k, x in draws.items()}
    n = len(test_v)
    v = jnp.asarray(np.asarray(test_v)[:, None, :], jnp.float32)
    lp = grasp_log_posterior(cfg, d, v, jnp.ones((n, 1), bool), jnp.zeros(n, int))
    return d, np.argmax(np.asarray(jax.nn.logsumexp(lp, axis=0)), axis=-1)
