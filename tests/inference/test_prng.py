"""Host-side random draws in few programs, the same numbers as JAX's own calls."""

import jax
import numpy as np
import pytest

from mirror_neurons.inference import prng

SHAPES = [(1,), (3,), (15, 5, 15), (5, 15), (64, 32), (32, 18), (7, 3, 2), (4097,)]


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_normal_is_jax_normal_to_the_bit(seed):
    key = jax.random.PRNGKey(seed)
    for shape in SHAPES:
        out = prng.normal(key, shape)
        assert out.shape == shape and out.dtype == np.float32
        np.testing.assert_array_equal(out, np.asarray(jax.random.normal(key, shape)))


@pytest.mark.parametrize("seed", [0, 7])
def test_split_is_jax_split_to_the_bit(seed):
    key = jax.random.PRNGKey(seed)
    for n in (1, 2, 3, 4, 5, 16, 17, 40):
        keys = prng.split(key, n)
        assert isinstance(keys, np.ndarray) and keys.shape == (n, 2) and keys.dtype == np.uint32
        np.testing.assert_array_equal(keys, np.asarray(jax.random.split(key, n)))
    a, b = prng.split(key)  # the default count, unpacked
    np.testing.assert_array_equal(np.stack([a, b]), np.asarray(jax.random.split(key)))


def test_one_program_serves_every_small_shape_and_count():
    key = jax.random.PRNGKey(3)
    prng.normal(key, (2,))
    prng.split(key, 2)
    normals, splits = prng._normal._cache_size(), prng._split._cache_size()
    for shape in SHAPES[:-1]:  # all within the smallest draw
        prng.normal(key, shape)
    for n in range(1, prng.SMALLEST_SPLIT + 1):
        prng.split(key, n)
    assert prng._normal._cache_size() == normals
    assert prng._split._cache_size() == splits


def test_without_partitionable_threefry_the_calls_are_direct(monkeypatch):
    key = jax.random.PRNGKey(5)
    monkeypatch.setattr(prng, "_shared", lambda key: False)
    np.testing.assert_array_equal(prng.normal(key, (5, 3)), jax.random.normal(key, (5, 3)))
    np.testing.assert_array_equal(prng.split(key, 3), jax.random.split(key, 3))


def test_typed_keys_draw_and_split_as_jax_does():
    key = jax.random.key(11)
    np.testing.assert_array_equal(prng.normal(key, (4, 3)), jax.random.normal(key, (4, 3)))
    keys = prng.split(key, 3)
    assert jax.dtypes.issubdtype(keys.dtype, jax.dtypes.prng_key) and keys.shape == (3,)
    np.testing.assert_array_equal(
        jax.random.key_data(keys), jax.random.key_data(jax.random.split(key, 3))
    )


def test_host_gives_raw_keys_as_numpy_and_typed_keys_as_they_are():
    raw = jax.random.split(jax.random.PRNGKey(2), 3)
    assert isinstance(prng.host(raw), np.ndarray)
    np.testing.assert_array_equal(prng.host(raw), np.asarray(raw))
    typed = jax.random.split(jax.random.key(2), 3)
    assert prng.host(typed) is typed
