"""Why the learner's own grasps belong in the likelihoods: a map whose
readings carry a bias that depends on the viewpoint, the same for the
learner's own grasps and for others'.

Planted: an identity map learned from self-observation; two grasps of one
object whose true motor states sit at -A and +A along one direction of the
15 joints; others' demonstrations seen from v0 only, whose readings the
viewpoint shifts by `B0` along that direction; the learner's own grasps,
whose glove it felt, and the test demonstrations, both from v1, where the
readings carry no shift. Likelihoods learned from v0's readings (own grasps
teaching the map only, `own_grasps=map`) sit at the shifted classes and put
one grasp's test readings on the wrong side; learned from the own grasps'
glove alone (`own_grasps=only`) they sit at the planted classes; from both
(`likelihood`), halfway.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from synthetic import two_grasp_fit

from mirror_neurons.model.joint import ModelData

J = 15
DIRECTION = np.ones(J) / np.sqrt(J)
A = 1.0  # each grasp's distance from the middle, along DIRECTION (standard units)
SPREAD = 0.15  # within a grasp, per joint
B0 = 2.0 * A  # v0's shift of the readings: power then reads where precision is


def _planted(rng, sign: float, mode: str, n_self=800, n_demo=40, n_own=40, n_test=200):
    """ModelData of `mode` (map, likelihood, only) with v0's shift `sign *
    B0`, and the test frames from v1 with their grasps."""
    m_self = rng.normal(size=(n_self, J))

    def grasps(n):
        g = np.arange(n) % 2
        centre = np.where(g == 0, -A, A)[:, None] * DIRECTION
        return centre + SPREAD * rng.standard_normal((n, J)), g

    others_m, others_g = grasps(n_demo)
    others_v = others_m + sign * B0 * DIRECTION  # seen from v0
    own_m, own_g = grasps(n_own)  # seen from v1: the readings are the glove
    test_m, test_g = grasps(n_test)
    own = mode != "map"
    n_own = n_own if own else 0
    v = np.concatenate([others_v, own_m[:n_own]])
    m = np.concatenate([np.zeros_like(others_m), own_m[:n_own]])
    g = np.concatenate([others_g, own_g[:n_own]])
    is_own = np.arange(len(g)) >= n_demo
    data = ModelData(
        self_v=jnp.asarray(m_self, jnp.float32),
        self_m=jnp.asarray(m_self + 0.05 * rng.standard_normal((n_self, J)), jnp.float32),
        seq_grasp=jnp.asarray(g),
        seq_object=jnp.zeros(len(g), int),
        demo_v=jnp.asarray(v, jnp.float32),
        demo_m=jnp.asarray(m, jnp.float32),
        demo_cell=jnp.asarray(g),
        demo_glove=jnp.asarray(is_own),
        # `only`: others' frames are read nowhere; their labels stay in the prior.
        demo_seen=jnp.asarray(is_own | (mode != "only")),
        demo_seq=jnp.arange(len(g)),
        # The learner's choice of grasp is its own, not the object's affordance.
        seq_weight=jnp.asarray(np.where(is_own, 0.0, 1.0), jnp.float32),
        demo_own=jnp.asarray(is_own) if own else None,
    )
    return data, test_m, test_g


def _fit(data, test_v):
    d, decided = two_grasp_fit(jax.random.PRNGKey(5), data, test_v, n_dims=J)
    loc = np.asarray(d["loc"]).mean(0)[:, 0]  # (cells, J): each grasp's class mean
    return loc, decided


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_own_grasps_recover_the_planted_classes_where_v0_readings_do_not(sign):
    planted = np.stack([-A * DIRECTION, A * DIRECTION])
    results = {}
    for mode in ("map", "only", "likelihood"):
        data, test_v, test_g = _planted(np.random.default_rng(11), sign, mode)
        results[mode] = (*_fit(data, test_v), test_g)
    # Measured (2 cores of an AMD EPYC, 21 December 2026), along DIRECTION:
    # map 1.058 / 3.007 (sign +) and -3.056 / -1.122 (sign -); only -1.005 /
    # 0.989 both ways; likelihood -0.028 / 1.911 and -1.957 / -0.026. The
    # bounds are about twice the largest deviation from the planted value.
    along = {mode: r[0] @ DIRECTION for mode, r in results.items()}
    # v0's readings alone: the classes sit at the shifted means, B0 from the
    # planted ones, and the grasp the shift moves the boundary past is lost
    # on v1 (sign +: precision, read as power; sign -: power).
    loc, decided, truth = results["map"]
    np.testing.assert_allclose(along["map"], planted @ DIRECTION + sign * B0, atol=0.25)
    assert np.linalg.norm(loc - planted, axis=1).min() > 1.5  # measured 2.02
    lost = 1 if sign > 0 else 0
    assert np.mean(decided[truth == lost] == lost) == 0.0
    assert np.mean(decided[truth != lost] == truth[truth != lost]) == 1.0
    # The glove of the learner's own grasps alone: the planted classes, and
    # every test reading decided.
    loc, decided, truth = results["only"]
    np.testing.assert_allclose(along["only"], planted @ DIRECTION, atol=0.05)
    assert np.linalg.norm(loc - planted, axis=1).max() < 0.3  # measured 0.16
    assert np.mean(decided == truth) == 1.0
    # Both sources, as many sequences each: the class means halfway between
    # the shifted and the planted ones, and the grasp the shift pushes
    # across partly lost (measured 0.85 and 0.835).
    loc, decided, truth = results["likelihood"]
    np.testing.assert_allclose(along["likelihood"], planted @ DIRECTION + sign * B0 / 2, atol=0.2)
    assert 0.7 < np.mean(decided == truth) < 0.95
