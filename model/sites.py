"""The joint model's latent sites, listed once: name, shape and support of
each (`latent_sites`). The mean-field guide (`inference.guide`) and the
starting point of a fit (`inference.init.initial_values`) are built from
this table; a test traces `model.joint.grasp_model` and checks the table
against the sites it samples. The order is the guide's layout of its flat
vector, and so part of every fit's random stream.
"""

from __future__ import annotations

import numpyro.distributions as dist

from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import map_shapes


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
    # One simplex per object; one event of all objects when they share an
    # unknown concentration (`model.joint.HierarchicalDirichlet`).
    pi_support = dist.constraints.simplex
    if config.affordance_concentration is None:
        pi_support = dist.constraints.independent(pi_support, 1)
    sites = {
        "pi": ((o, g), pi_support),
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
    if config.features == "motor" and config.heteroscedastic:
        sites["noise_w"] = ((config.n_inputs, n_joints), dist.constraints.real)
    if config.features == "motor" and config.map_error_rank:
        sites["error_factor"] = ((n_joints, config.map_error_rank), dist.constraints.real)
    if config.features == "motor" and config.demo_noise == "learned":
        sites["demo_noise"] = ((n_joints,), dist.constraints.positive)
    return sites
