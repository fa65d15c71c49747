"""NUTS on the joint model (the reference posterior on small problems), and
the convergence checks (arviz R-hat and ESS of label-invariant quantities)
with loud warnings.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np
from numpyro.infer import MCMC, NUTS, init_to_value

from mirror_neurons.data.support.console import log
from mirror_neurons.inference import prng
from mirror_neurons.inference.init import initial_values, to_arrays
from mirror_neurons.inference.settings import InferenceSettings
from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import ModelData, grasp_model

#: Thresholds that make the fit warn loudly.
RHAT_MAX = 1.01


def fit_nuts(
    key, config: ModelConfig, data: ModelData, run: InferenceSettings, progress: bool = True
):
    """NUTS with several chains; returns (draws (chain, draw, ...), diagnostics)."""

    key_init, key_run = prng.split(key)
    data = to_arrays(data)
    kernel = NUTS(
        grasp_model,
        init_strategy=init_to_value(values=initial_values(key_init, config, data)),
        target_accept_prob=0.85,
    )
    mcmc = MCMC(
        kernel,
        num_warmup=run.nuts_warmup,
        num_samples=run.n_draws,
        num_chains=run.nuts_chains,
        chain_method="sequential",
        progress_bar=progress and sys.stderr.isatty(),
    )
    t0 = time.perf_counter()
    mcmc.run(key_run, config, data, None)
    draws = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    divergences = int(np.asarray(mcmc.get_extra_fields(group_by_chain=True)["diverging"]).sum())
    diag = {
        "inference": "nuts",
        "seconds": time.perf_counter() - t0,
        "chains": run.nuts_chains,
        "divergences": divergences,
    }
    diag |= convergence(draws)
    return draws, diag


def convergence(draws: dict[str, np.ndarray]) -> dict:
    """R-hat and bulk/tail ESS (arviz) of label-invariant summaries: the
    affordance prior, the object prior, the sorted mixture weights and the
    map's noises (hidden units and components are exchangeable, so their raw
    coordinates are not identified)."""
    invariant = {
        "pi": draws["pi"],
        "rho": draws["rho"],
        "weights_sorted": np.sort(draws["weights"], axis=-1)[..., ::-1],
    }
    for name in ("alpha", "noise", "demo_noise", "offset", "noise_w"):
        if name in draws:
            invariant[name] = draws[name]
    import arviz as az  # here, not at import: the other engines' processes need none of it

    tree = az.from_dict({"posterior": invariant})

    def node(result):
        # arviz 1.x returns the posterior group itself (or a tree holding it).
        return result["posterior"] if "posterior" in getattr(result, "children", {}) else result

    # A quantity constant over draws divides 0 by 0 in arviz: its NaN is
    # read as undefined below (`_extreme`), so it is not a warning.
    with np.errstate(invalid="ignore", divide="ignore"):
        rhat = node(az.rhat(tree))
        ess_bulk = node(az.ess(tree, method="bulk"))
        ess_tail = node(az.ess(tree, method="tail"))
    out = {"rhat_max": {}, "ess_bulk_min": {}, "ess_tail_min": {}}
    for name in invariant:
        out["rhat_max"][name] = _extreme(np.nanmax, rhat[name].values)
        out["ess_bulk_min"][name] = _extreme(np.nanmin, ess_bulk[name].values)
        out["ess_tail_min"][name] = _extreme(np.nanmin, ess_tail[name].values)
    return out


def _extreme(reduce, values: np.ndarray) -> float:
    """`reduce` (nanmax, nanmin) of what is defined; NaN where nothing is (a
    quantity constant over draws, such as the weight of a one-component
    mixture, has no R-hat or ESS)."""
    values = np.asarray(values, float)
    return float(reduce(values)) if np.isfinite(values).any() else float("nan")


def warn_on_diagnostics(diag: dict) -> list[str]:
    """Loud warnings for R-hat above 1.01 or any divergence; returns them."""
    msgs = []
    for name, r in diag.get("rhat_max", {}).items():
        if r > RHAT_MAX:
            msgs.append(f"R-hat of {name} is {r:.3f} > {RHAT_MAX}: chains disagree")
    if diag.get("divergences", 0):
        msgs.append(f"{diag['divergences']} divergent transitions: the posterior is not trusted")
    for m in msgs:
        warnings.warn(m, RuntimeWarning, stacklevel=2)
        log(f"WARNING: {m}")
    return msgs
