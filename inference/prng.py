"""Random draws made outside compiled programs, in few programs.

An eager `jax.random.normal(key, shape)` compiles one program per shape,
and `jax.random.split(key, n)` one per count `n` (and iterating over its
keys one more per count). With JAX's partitionable Threefry (the
`jax_threefry_partitionable` setting, on by default) a draw of `shape` is
the first `prod(shape)` values of a longer flat draw in row-major order,
and `split(key, n)` the first `n` keys of `split(key, N)`: so one program
per power of two serves every shape and count, with the same numbers to the
bit. Without that setting, or given a typed key (`jax.random.key`), these
functions make the direct calls.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import numpy as np

#: The fewest values (keys) a program draws: every smaller shape shares it.
SMALLEST_DRAW = 4096
SMALLEST_SPLIT = 16


def _padded(n: int, smallest: int) -> int:
    return max(smallest, 1 << max(n - 1, 0).bit_length())


def _shared(key) -> bool:
    """Whether `key` draws as the module says: a raw key (`PRNGKey`'s
    uint32 pair, not a typed `jax.random.key`) under partitionable Threefry."""
    typed = jax.dtypes.issubdtype(getattr(key, "dtype", np.uint32), jax.dtypes.prng_key)
    return bool(jax.config.jax_threefry_partitionable) and not typed


@partial(jax.jit, static_argnums=(1,))
def _normal(key, n: int):
    return jax.random.normal(key, (n,))


@partial(jax.jit, static_argnums=(1,))
def _split(key, n: int):
    return jax.random.split(key, n)


def normal(key, shape: tuple) -> np.ndarray:
    """`jax.random.normal(key, shape)` (float32) as numpy: the same values."""
    shape = tuple(int(s) for s in shape)
    if not _shared(key):
        return np.asarray(jax.random.normal(key, shape))
    n = math.prod(shape)
    return np.asarray(_normal(key, _padded(n, SMALLEST_DRAW)))[:n].reshape(shape)


def split(key, n: int = 2):
    """`jax.random.split(key, n)`: of a raw key, as numpy `(n, 2)` uint32
    keys (the same keys; its rows are keys too); of a typed key, JAX's own
    call."""
    if not _shared(key):
        return jax.random.split(key, n)
    return np.asarray(_split(key, _padded(n, SMALLEST_SPLIT)))[:n]


def host(keys):
    """Raw keys as numpy (iterating over them then compiles nothing); typed
    keys as they are."""
    return np.asarray(keys) if _shared(keys) else keys
