"""NUTS on the joint model against an exact posterior: with every training
sequence's grasp and object observed, the affordance prior pi shares no
factor with the rest of the model, so under a fixed concentration its
posterior is Dirichlet(1 + counts) exactly, whatever NUTS does with the
mixtures; NUTS's draws of pi must follow it."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from mirror_neurons.inference.nuts import RHAT_MAX, fit_nuts
from mirror_neurons.inference.settings import InferenceSettings
from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import ModelData

#: Training trials per (object, grasp): object 0 mostly power, object 1 mostly precision.
COUNTS = np.array([[7, 2], [1, 5]])


def _conjugate_case(rng):
    """One frame per sequence, on the visual route, two objects x two grasps."""
    cells = ((0, 0), (0, 1), (1, 0), (1, 1))  # (grasp, object)
    grasp, obj = [], []
    for o in range(2):
        for g in range(2):
            grasp += [g] * COUNTS[o, g]
            obj += [o] * COUNTS[o, g]
    cell = np.array([cells.index((g, o)) for g, o in zip(grasp, obj, strict=True)])
    centres = np.array([[-2.0, 0.0], [2.0, 0.0], [0.0, -2.0], [0.0, 2.0]])
    v = centres[cell] + 0.3 * rng.normal(size=(len(cell), 2))
    n = len(cell)
    config = ModelConfig(
        n_grasps=2, n_objects=2, cells=cells, n_dims=2, n_inputs=2,
        features="visual", n_components=1, affordance_concentration=1.0,
    )  # fmt: skip
    data = ModelData(
        self_v=jnp.zeros((0, 2)),
        self_m=jnp.zeros((0, 15)),
        seq_grasp=jnp.asarray(grasp),
        seq_object=jnp.asarray(obj),
        demo_v=jnp.asarray(v, jnp.float32),
        demo_m=jnp.zeros((n, 15)),
        demo_cell=jnp.asarray(cell),
        demo_glove=jnp.zeros(n, bool),
        demo_seen=jnp.ones(n, bool),
        demo_seq=jnp.arange(n),
    )
    return config, data


def test_nuts_draws_the_exact_posterior_of_a_conjugate_site():
    config, data = _conjugate_case(np.random.default_rng(0))
    run = InferenceSettings(inference="nuts", n_draws=500, nuts_warmup=300, nuts_chains=2)
    draws, diag = fit_nuts(jax.random.PRNGKey(0), config, data, run, progress=False)
    assert draws["pi"].shape == (2, 500, 2, 2)
    assert diag["rhat_max"]["pi"] < RHAT_MAX
    for o in range(2):
        a, b = 1 + COUNTS[o, 0], 1 + COUNTS[o, 1]
        p = draws["pi"][:, :, o, 0].ravel()  # p(power | object o)
        # The mean within 4 Monte Carlo standard errors (from arviz's bulk ESS,
        # at least 300 here), the sd within 15 %, and the quartiles within
        # 0.05 of Beta(a, b)'s.
        ess = diag["ess_bulk_min"]["pi"]
        sd = stats.beta(a, b).std()
        assert abs(p.mean() - stats.beta(a, b).mean()) < 4 * sd / np.sqrt(ess)
        assert abs(p.std() / sd - 1.0) < 0.15
        np.testing.assert_allclose(
            np.quantile(p, [0.25, 0.5, 0.75]), stats.beta(a, b).ppf([0.25, 0.5, 0.75]), atol=0.05
        )
