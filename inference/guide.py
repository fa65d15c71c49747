"""A mean-field Gaussian guide over the unconstrained latent sites.

It does what numpyro's `AutoNormal` does, but is a plain function of its
parameters with no hidden state, so `SVI.init` can be jit-compiled:
`AutoNormal` sets itself up by running the model op by op, which costs
seconds of XLA compilation per fit on a CPU.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpyro
import numpyro.distributions as dist
from numpyro.distributions.transforms import biject_to

from mirror_neurons.model.joint import ModelConfig, map_shapes


def latent_sites(config: ModelConfig) -> dict[str, tuple[tuple, object]]:
    """Shape and support of every latent site of `grasp_model` (in motor
    space the map has one output per motor dimension)."""
    n_joints = config.n_dims
    o, g, c, k, d = (
        config.n_objects,
        config.n_grasps,
        config.n_cells,
        config.n_components,
        config.n_dims,
    )
    sites = {
        "pi": ((o, g), dist.constraints.simplex),
        "rho": ((o,), dist.constraints.simplex),
        "weights": ((c, k), dist.constraints.simplex),
        "loc": ((c, k, d), dist.constraints.real),
        "scale": ((c, k, d), dist.constraints.positive),
    }
    if config.features == "motor":
        sites["noise"] = ((n_joints,), dist.constraints.positive)
    if config.features == "motor" and config.map_layers:
        for i, (fan_in, fan_out) in enumerate(map_shapes(config, n_joints)):
            sites[f"map{i}_b"] = ((fan_out,), dist.constraints.real)
            sites[f"map{i}_w"] = ((fan_in, fan_out), dist.constraints.real)
    elif config.features == "motor":
        h, din, j = config.n_hidden, config.n_inputs, n_joints
        sites |= {
            "b2": ((j,), dist.constraints.real),
            "b1": ((h, j), dist.constraints.real),
            "w2": ((h, j), dist.constraints.real),
            "w1": ((din, h, j), dist.constraints.real),
        }
    if config.features == "motor" and config.shared_offset:
        # Last, so that the other sites' draws do not depend on it.
        sites["offset"] = ((n_joints,), dist.constraints.positive)
    return sites


def mean_field_guide(config: ModelConfig, init_scale: float = 0.05) -> Callable:
    """A guide `q(z) = prod_sites Normal(loc, scale)` pushed through each
    site's bijection to its support. It takes the model's arguments plus
    `init`, the constrained starting values of every site, so that one
    compiled fit serves any data and starting point of the same shapes."""
    transforms = {name: biject_to(support) for name, (_, support) in latent_sites(config).items()}

    def guide(model_config, data, init):
        for name, t in transforms.items():
            u0 = t.inv(jnp.asarray(init[name]))
            loc = numpyro.param(f"{name}_loc", u0)
            scale = numpyro.param(
                f"{name}_scale",
                jnp.full(u0.shape, init_scale),
                constraint=dist.constraints.positive,
            )
            # Event dims match the model's: one for simplex sites, none otherwise
            # (the model's plates are batch dims here).
            base = dist.Normal(loc, scale).to_event(1 if t.domain.event_dim else 0)
            numpyro.sample(name, dist.TransformedDistribution(base, t))

    return guide


def sample_guide(config: ModelConfig, params: dict, key, n: int) -> dict:
    """`n` draws of every site from the fitted guide, `(n, ...)` each."""
    out = {}
    sites = latent_sites(config)
    for k, name in zip(jax.random.split(key, len(sites)), sites, strict=True):
        t = biject_to(sites[name][1])
        loc, scale = params[f"{name}_loc"], params[f"{name}_scale"]
        u = loc + scale * jax.random.normal(k, (n,) + loc.shape)
        out[name] = t(u)
    return out
