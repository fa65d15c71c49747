"""A plate's subsample without numpyro's loop: the same integers."""

import jax
import numpy as np
import numpyro
import pytest
from numpyro.primitives import _subsample_fn

from mirror_neurons.model.subsample import fisher_yates_subsample, numpyro_subsample


@pytest.mark.parametrize(
    "size, k",
    [(2, 1), (5, 5), (7, 3), (20, 19), (64, 64), (100, 1), (1000, 300), (10240, 2048)],
)
def test_the_subsample_is_numpyros_to_the_integer(size, k):
    keys = jax.vmap(jax.random.PRNGKey)(np.arange(20))  # twenty keys at once
    np.testing.assert_array_equal(
        _batched(fisher_yates_subsample, size, k)(keys), _batched(_subsample_fn, size, k)(keys)
    )


def test_the_subsample_is_numpyros_where_size_times_k_needs_more_than_32_bits():
    size, k = 2**17, 2**15  # size * k = 2**32: sorted by two keys
    key = jax.random.PRNGKey(3)
    got = np.asarray(jax.jit(fisher_yates_subsample, static_argnums=(0, 1))(size, k, key))
    np.testing.assert_array_equal(got, jax.jit(_subsample_fn, static_argnums=(0, 1))(size, k, key))
    assert len(np.unique(got)) == k


def _batched(draw, size, k):
    """`draw` for `(n, 2)` keys at once, compiled (vectorised over the keys)."""
    return jax.jit(jax.vmap(lambda key: draw(size, k, key)))


def test_a_plate_inside_the_handler_draws_numpyros_indices():
    def model(handled):
        if handled:
            with numpyro_subsample(), numpyro.plate("frames", 500, subsample_size=64) as idx:
                return idx
        with numpyro.plate("frames", 500, subsample_size=64) as idx:
            return idx

    key = jax.random.PRNGKey(11)
    got = numpyro.handlers.seed(model, key)(True)
    np.testing.assert_array_equal(got, numpyro.handlers.seed(model, key)(False))
    assert len(np.unique(np.asarray(got))) == 64
    with pytest.raises(ValueError, match="Missing random key to generate subsample indices"):
        model(True)  # no seed: refused as numpyro refuses it
