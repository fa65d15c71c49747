"""The noise of the map's readings of others' demonstrations (`demo_noise`).

The map's noise learned on self-observation need not be the spread of its
readings of someone else's grasps. Where the two differ joint by joint, a
model that measures the readings with the self-observation noise weighs the
joints wrongly, and a nearest class mean on the same readings beats it (what
the reproduction measured on new viewpoints: `reports/findings.md`). Planted
here: a map that is the identity, with a large noise on the joints that
separate the grasps and a small one on the joints that barely do.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from synthetic import two_grasp_fit

from mirror_neurons.inference.plain_rule import nearest_class_mean
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.model.joint import ModelData

WEAK, STRONG = np.arange(8), np.arange(8, 15)
# Per joint: the map's noise on self-observation, the half distance between
# the two grasps' readings, and their spread within a grasp.
SELF_NOISE = np.where(np.isin(np.arange(15), STRONG), 1.0, 0.05)
HALF_GAP = np.where(np.isin(np.arange(15), STRONG), 0.2, 0.15)
SPREAD = np.where(np.isin(np.arange(15), STRONG), 0.05, 0.4)


def _planted(rng, n_self=800, n_demo=60, n_test=200):
    """Self-observation of an identity map with `SELF_NOISE`; demonstrations
    (no glove, one frame each) and test frames of two grasps of one object."""
    m_self = rng.normal(size=(n_self, 15))
    self_m = m_self + SELF_NOISE * rng.standard_normal((n_self, 15))

    def frames(n):
        g = np.arange(n) % 2
        sign = np.where(g == 0, -1.0, 1.0)[:, None]
        return sign * HALF_GAP + SPREAD * rng.standard_normal((n, 15)), g

    demo_v, demo_g = frames(n_demo)
    test_v, test_g = frames(n_test)
    data = ModelData(
        self_v=jnp.asarray(m_self, jnp.float32),
        self_m=jnp.asarray(self_m, jnp.float32),
        seq_grasp=jnp.asarray(demo_g),
        seq_object=jnp.zeros(n_demo, int),
        demo_v=jnp.asarray(demo_v, jnp.float32),
        demo_m=jnp.zeros((n_demo, 15), jnp.float32),
        demo_cell=jnp.asarray(demo_g),
        demo_glove=jnp.zeros(n_demo, bool),
        demo_seen=jnp.ones(n_demo, bool),
    )
    return data, (demo_v, demo_g), (test_v, test_g)


def _accuracy(demo_noise, data, test_v, test_g):
    d, decided = two_grasp_fit(jax.random.PRNGKey(3), data, test_v, demo_noise=demo_noise)
    return float(np.mean(decided == test_g)), d


def test_the_demonstrations_own_noise_weighs_the_joints_as_the_readings_do():
    rng = np.random.default_rng(21)
    data, (demo_v, demo_g), (test_v, test_g) = _planted(rng)
    rule = np.mean(np.array(nearest_class_mean(demo_v, demo_g.tolist(), test_v)) == test_g)
    learned, d = _accuracy("learned", data, test_v, test_g)
    old, _ = _accuracy("map", data, test_v, test_g)
    # The readings separate the grasps on the strong joints by 8 spreads: the
    # rule makes no error; the model with the readings' own noise neither.
    # Measured (2 cores, 19 December 2026): rule 1.000, learned 1.000, map 0.89.
    assert rule == 1.0
    assert learned >= rule
    # Measured with the self-observation noise, the strong joints count a
    # sixteenth of what they should, the weak ones most: about one error in
    # ten (a per-frame d' near 2.6 by the weights it uses).
    assert old < 0.95
    # What the model learned: the self-observation noise (joint by joint), and
    # a readings' total spread (mixture and noise) near the planted one.
    noise = np.asarray(d["noise"]).mean(0)
    np.testing.assert_allclose(noise[STRONG], 1.0, rtol=0.1)
    assert noise[WEAK].max() < 0.15
    total = np.sqrt(
        np.asarray(d["scale"])[:, :, 0] ** 2 + np.asarray(d["demo_noise"])[:, None] ** 2
    )
    total = np.median(total, axis=(0, 1))
    # On the weak joints (map noise 0.05) the readings are the demonstrations:
    # their spread within a grasp is what the model learned.
    within = np.sqrt(np.mean([demo_v[demo_g == g].var(axis=0) for g in (0, 1)], axis=0))
    # Measured 1.02-1.18 times it (19 December 2026): the draws' own spread.
    np.testing.assert_allclose(total[WEAK], within[WEAK], rtol=0.25)
    # The strong joints' readings spread more than the planted 0.05 (the map's
    # own error, fitted under a noise of 1.0, varies with the frame), yet an
    # order of magnitude less than that noise.
    assert total[STRONG].max() < 0.2


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (dict(demo_noise="self"), "demo_noise must be 'learned' or 'map', not 'self'"),
        (dict(own_grasps="only", demo_noise="learned"),
         "own_grasps=only reads no demonstrations of others, so their readings' noise cannot "
         "be learned (demo_noise=learned): set demo_noise=map"),
        (dict(own_grasps="only-if-present", demo_noise="learned"),
         "own_grasps=only-if-present reads no demonstrations of others, so their readings' "
         "noise cannot be learned (demo_noise=learned): set demo_noise=map"),
        (dict(cut_feedback=True, inference="nuts"),
         "cut_feedback stops a gradient in the density, which NUTS would follow as if it were "
         "the density's: it needs svi (the classical route is cut already)"),
    ],
)  # fmt: skip
def test_demo_noise_refusals(settings, message):
    with pytest.raises(ValueError) as err:
        FitConfig().replace(**settings)
    assert str(err.value) == message
