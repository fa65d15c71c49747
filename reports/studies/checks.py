"""What the reproduction checks of each fit beyond its accuracy: posterior
predictive checks of the mixtures, the map's reconstruction of test trials
(the study's Figures 2 and 5), and the motor route against appearance only
by held-out log score (arviz-stats `compare`)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.data.recording import SequenceInfo, read_motor
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.dataset import trial_of
from mirror_neurons.inference.fitted import noise_draws, predict_motor
from mirror_neurons.inference.sequences import project_sequences
from mirror_neurons.model.likelihood import replicate_frames
from mirror_neurons.reports.sweep.layout import OutLayout

PPC_DRAWS = 100


def predictive_check(fitted, train: list[SequenceInfo], seed: int) -> dict[str, np.ndarray]:
    """Replicated training features from the fitted mixtures against the data
    the model explains, per (grasp, object) cell: the statistic is each
    frame's mean standardised flexion (motor; the hand's closure) or its
    first PCA component (visual). In motor space that data is the map's
    reading of the frames (posterior mean), and a replicate is a mixture
    draw plus the map's noise; with the demonstrators' glove in the fit
    (`use_demo_glove`) it is the glove, and a replicate is a mixture draw.
    Returns `obs_<cell> (n,)` and `rep_<cell> (draws, n)`."""
    w = fitted.config.data.window
    glove = fitted.config.features == "motor" and fitted.config.data.use_demo_glove
    through_map = fitted.config.features == "motor" and not glove
    if glove:
        gloves = [read_motor(s, fitted.config.motor_channels) for s in train]
        feats = [fitted.motor(m[ds.window(len(m), w)]) for m in gloves]
    else:
        feats = [
            v[ds.window(len(v), w)][f[ds.window(len(v), w)]]
            for v, f in project_sequences(fitted, train)
        ]
        vis = feats  # the frames' visual features (the map's noise may depend on them)
        if through_map:  # the map's readings of those frames
            y = predict_motor(fitted, np.concatenate(feats), PPC_DRAWS).mean(axis=0)
            feats = np.split(fitted.motor(y), np.cumsum([len(v) for v in feats])[:-1])
    flex = len(FLEXION_JOINTS)  # the closure: the flexion angles, not the inclination
    stat = (
        (lambda x: x[:, :flex].mean(axis=1))
        if fitted.config.features == "motor"
        else (lambda x: x[:, 0])
    )
    d = {k: np.asarray(v) for k, v in fitted.flat_draws().items()}
    n_draws = min(PPC_DRAWS, d["weights"].shape[0])
    rng = np.random.default_rng([seed, 7])
    out = {}
    for c, (g, o) in enumerate(fitted.labels.cells):
        name = f"{fitted.labels.grasps[g]}/{fitted.labels.objects[o]}".replace("/", "__")
        rows = [
            i
            for i, s in enumerate(train)
            if (s.grasp, s.object) == (fitted.labels.grasps[g], fitted.labels.objects[o])
        ]
        if not rows:
            continue
        x = np.concatenate([feats[i] for i in rows])
        if through_map:  # the noise of the map's readings of these frames, every draw at once
            noise = noise_draws(d, np.concatenate([vis[i] for i in rows]), n_draws, demos=True)
        rep = np.empty((n_draws, len(x)))
        for s_i in range(n_draws):
            # A mixture draw, and on the mirror route what the map reports of it.
            sample = replicate_frames(
                rng,
                d["weights"][s_i, c],
                d["loc"][s_i, c],
                d["scale"][s_i, c],
                len(x),
                noise[s_i] if through_map else None,
                d["error_factor"][s_i] if "error_factor" in d else None,
            )
            rep[s_i] = stat(sample)
        out[f"obs_{name}"], out[f"rep_{name}"] = stat(x), rep
    return out


def ppc_pvalues(ppc: dict) -> dict:
    """Posterior predictive p-values of the mean and the sd of the statistic."""
    out = {}
    for key in ppc:
        if key.startswith("obs_"):
            obs, rep = ppc[key], ppc["rep_" + key[4:]]
            out[key] = {
                "mean": float((rep.mean(1) >= obs.mean()).mean()),
                "sd": float((rep.std(1) >= obs.std()).mean()),
            }
    return out


def reconstruction(fitted, test: list[SequenceInfo], per_grasp: int = 2) -> list[dict]:
    """The map's estimate of every joint over a few test trials, with its 90 %
    band over posterior draws, beside the glove (the study's Figures 2 and 5)."""
    chosen = []
    for grasp in fitted.labels.grasps:
        # One eye per trial, from as many viewpoints as there are.
        pool = [s for s in test if s.grasp == grasp and s.motor is not None]
        picks: list[SequenceInfo] = []
        for new_view_only in (True, False):
            for s in pool:
                fresh = s.viewpoint not in {p.viewpoint for p in picks}
                if (
                    len(picks) < per_grasp
                    and trial_of(s) not in {trial_of(p) for p in picks}
                    and (fresh or not new_view_only)
                ):
                    picks.append(s)
        chosen += picks
    out = []
    for seq, (v, found) in zip(chosen, project_sequences(fitted, chosen), strict=True):
        pred = np.full(
            (fitted.flat_draws()["pi"].shape[0], len(v), fitted.model_config.n_dims), np.nan
        )
        if found.any():
            pred[:, found] = predict_motor(fitted, v[found])
        out.append(
            {
                "sequence": seq.sequence,
                "grasp": seq.grasp,
                "viewpoint": seq.viewpoint,
                "frames": str(seq.frames),
                "glove": read_motor(seq, fitted.config.motor_channels).tolist(),
                "mean": np.nanmean(pred, axis=0).tolist() if found.any() else [],
                "lower": np.nanquantile(pred, 0.05, axis=0).tolist() if found.any() else [],
                "upper": np.nanquantile(pred, 0.95, axis=0).tolist() if found.any() else [],
                "found": found.tolist(),
            }
        )
    return out


def compare_models(out: Path, seeds) -> dict:
    """Motor (Exp IV) against appearance only (Exp II) on the same held-out
    sequences, by the grasp label's predictive log score log p(grasp |
    frames, object): the held-out ELPD directly, and arviz-stats `compare`
    on it as a log-likelihood (an ELPD of the features themselves would not
    compare the models, which explain different data)."""
    per_seed = []
    for seed in seeds:
        files = {e: OutLayout(out).draws(seed, e) for e in ("II", "IV")}
        if not all(f.exists() for f in files.values()):
            continue
        data = {}
        for e, f in files.items():
            with np.load(f, allow_pickle=False) as z:
                data[e] = (z["log_score"], z["sequences"])
        if list(data["II"][1]) != list(data["IV"][1]):
            continue  # not the same test sequences
        import arviz as az  # here, not at import: the sweep's workers need none of it

        trees = {
            name: az.from_dict(
                {
                    "posterior": {"draw_index": np.arange(ls.shape[0])[None] * 1.0},
                    "log_likelihood": {"grasp": ls[None]},
                }
            )
            for name, (ls, _) in (("motor (Exp IV)", data["IV"]), ("visual (Exp II)", data["II"]))
        }
        constant = {
            name: int((ls.std(axis=0) == 0).sum())
            for name, (ls, _) in (("motor (Exp IV)", data["IV"]), ("visual (Exp II)", data["II"]))
        }
        try:
            if any(constant.values()):
                raise ValueError(
                    "PSIS-LOO needs log scores that vary over draws; they are constant (certain "
                    "to float64 precision) for "
                    + ", ".join(f"{n} sequences of {k}" for k, n in constant.items() if n)
                )
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                table = az.compare(trees)
            khat_warning = any("Pareto" in str(w.message) for w in caught)
            arviz = {
                name: {
                    k: float(table.loc[name, k])
                    for k in ("elpd", "se", "elpd_diff", "dse", "weight")
                }
                for name in table.index
            }
            arviz["pareto_k_above_0.5"] = khat_warning  # PSIS unreliable for some sequences
        except ValueError as err:  # e.g. too few draws for PSIS tails
            arviz = {"error": str(err)}
        direct = {
            name: float(np.sum(np.log(np.mean(np.exp(ls), axis=0))))
            for name, (ls, _) in (("motor (Exp IV)", data["IV"]), ("visual (Exp II)", data["II"]))
        }
        per_seed.append(
            {
                "seed": seed,
                "n_sequences": int(data["IV"][0].shape[1]),
                "heldout_log_score": direct,
                "arviz_compare": arviz,
            }
        )
    return {"per_seed": per_seed}
