"""A mean-field Gaussian guide over the unconstrained latent sites.

It does what numpyro's `AutoDiagonalNormal` does, but is a plain function of
its parameters with no hidden state, so `SVI.init` can be jit-compiled:
numpyro's autoguides set themselves up by running the model op by op, which
costs seconds of XLA compilation per fit on a CPU.

All sites' unconstrained values live in one flat vector and their noise is
drawn in one call: sixteen separate `jax.random.normal` calls (one per site)
took 5 s of XLA compilation on a CPU, one call of the same total size 1 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpyro
import numpyro.distributions as dist
from jaxtyping import Array
from numpyro.distributions.transforms import biject_to

from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.sites import latent_sites


class _Block(NamedTuple):
    """Where a site's unconstrained values sit in the guide's flat vector."""

    start: int
    shape: tuple  # unconstrained shape
    transform: object  # unconstrained -> the site's support
    event_dim: int  # the model's: one for simplex sites, none otherwise


def _layout(config: ModelConfig) -> tuple[dict[str, _Block], int]:
    """Every latent site's block in the flat vector, in `latent_sites`
    order, and the vector's length."""
    blocks, start = {}, 0
    for name, (shape, support) in latent_sites(config).items():
        t = biject_to(support)
        u_shape = tuple(t.inverse_shape(shape))
        blocks[name] = _Block(start, u_shape, t, t.domain.event_dim)
        start += math.prod(u_shape)
    return blocks, start


def _unpack(blocks: dict[str, _Block], u: Array) -> dict[str, Array]:
    """The flat unconstrained vector(s) `(..., size)` as each site's
    unconstrained array `(..., *shape)`."""
    lead = u.shape[:-1]
    return {
        name: u[..., b.start : b.start + math.prod(b.shape)].reshape(lead + b.shape)
        for name, b in blocks.items()
    }


def mean_field_guide(config: ModelConfig, init_scale: float = 0.05) -> Callable:
    """A guide `q(z) = Normal(loc, diag(scale))` on the flat unconstrained
    vector, pushed through each site's bijection to its support. It takes the
    model's arguments plus `init`, the constrained starting values of every
    site, so that one compiled fit serves any data and starting point of the
    same shapes. Parameters: `latent_loc`, `latent_scale`."""
    blocks, _ = _layout(config)

    def guide(model_config, data, init):
        u0 = jnp.concatenate(
            [b.transform.inv(jnp.asarray(init[name])).reshape(-1) for name, b in blocks.items()]
        )
        loc = numpyro.param("latent_loc", u0)
        scale = numpyro.param(
            "latent_scale", jnp.full(u0.shape, init_scale), constraint=dist.constraints.positive
        )
        u = numpyro.sample(
            "_latent", dist.Normal(loc, scale).to_event(1), infer={"is_auxiliary": True}
        )
        # Computed once, here: left to itself XLA fuses the Gaussian draw (an
        # inverse error function per value) into each broadcast that reads a
        # site, and so draws it again for every frame of the batch.
        u = jax.lax.optimization_barrier(u)
        for name, x in _unpack(blocks, u).items():
            b = blocks[name]
            value = b.transform(x)
            # q(value) = q(x) / |det J|: q(x) is counted once, at `_latent`.
            log_density = -b.transform.log_abs_det_jacobian(x, value)
            numpyro.sample(name, dist.Delta(value, log_density=log_density, event_dim=b.event_dim))

    return guide


def sample_guide(config: ModelConfig, params: dict, key, n: int) -> dict:
    """`n` draws of every site from the fitted guide, `(n, ...)` each."""
    blocks, size = _layout(config)
    loc, scale = params["latent_loc"], params["latent_scale"]
    u = loc + scale * jax.random.normal(key, (n, size))
    return {name: blocks[name].transform(x) for name, x in _unpack(blocks, u).items()}
