# Longer than 400 lines: one function per section of the report, in the order the report reads.
"""The reproduction report's sections in Markdown, one function per section
(and the small formatters they share), each from the run's own results."""

from __future__ import annotations

import math

import numpy as np

from mirror_neurons.inference.dependence import Dependence


def _fmt(x: float) -> str:
    return f"{x:.3f}"


def ours(e: dict) -> str:
    """What an experiment beyond the study changes: its features and its map."""
    options = {
        "upright": "the crop turned upright",
        "descriptors": "shape descriptors",
        "learned_features": "features learned from self-observation",
        "inclination": "the hand's inclination in the motor state",
    }
    parts = [options[o] for o in e.get("feature_options", [])]
    if e["map_layers"]:
        parts.append(f"one {'-'.join(map(str, e['map_layers']))} map for all joints")
    if e.get("heteroscedastic"):
        parts.append("a map noise that depends on the frame")
    if e.get("svi_starts", 1) > 1:
        parts.append(f"{e['svi_starts']} SVI starts pooled")
    return " + ".join(parts) or "the study's features and map"


def _motor_state(e: dict) -> str:
    if "inclination" in e.get("feature_options", []):
        return "15 flexion angles + 3 of the hand's inclination"
    return "15 flexion angles"


def table2_row(label: str, e: dict, study: str) -> str:
    lo, hi = e["test_rate_interval_94_by_seed"][0]
    modes = ", ".join(f"{c} {m:.1f}" for c, m in e["modes"].items())
    read = (
        "features learned from self-observation"
        if "learned_features" in e.get("feature_options", [])
        else f"{e['n_pca']} PCA"
    )
    features = (
        f"visual ({e['n_pca']} PCA)"
        if e["features"] == "visual"
        else f"motor ({_motor_state(e)}, the map's reading of {read})"
    )
    return (
        f"| {label} | {features} | {', '.join(e['train_viewpoints'])} "
        f"| {e['n_train']} | {e['n_test']} | {_fmt(e['train_accuracy'])} ± "
        f"{e['train_accuracy_sd']:.3f} | {_fmt(e['test_accuracy'])} ± "
        f"{e['test_accuracy_sd']:.3f} | {study} | [{lo:.2f}, {hi:.2f}] | {e['ece']:.3f} "
        f"| {modes} |"
    )


def comparison(comp: dict) -> list[str]:
    rows = comp.get("per_seed", [])
    if not rows:
        return []
    out = [
        "## Model comparison: motor against appearance only",
        "",
        "On the same held-out sequences (Exp IV against Exp II), by the grasp label's "
        "predictive log score, log p(grasp | frames, object): the held-out sum directly, and "
        "arviz-stats `compare` on it as a log-likelihood (an ELPD of the features themselves "
        "would not compare the models, which explain different data). The direct sum, "
        "sum_i log mean_s p_s(grasp_i), is the held-out ELPD itself; `compare` applies PSIS-LOO, "
        "which treats these scores as in-sample and so estimates sum_i -log mean_s 1/p_s, "
        "dominated by the draws that give the true grasp the least probability. Where the two "
        "disagree, the direct column is the one to trust.",
        "",
        "| seed | n | held-out log score, motor | visual | arviz elpd_diff (dse) of the worse |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        cmp = r["arviz_compare"]
        if "error" in cmp:
            verdict = f"not computed ({cmp['error']})"
        else:
            models = {k: v for k, v in cmp.items() if isinstance(v, dict)}
            worse = min(models, key=lambda k: models[k]["elpd"])
            verdict = f"{worse}: {cmp[worse]['elpd_diff']:.1f} ({cmp[worse]['dse']:.1f})"
            if cmp.get("pareto_k_above_0.5"):
                verdict += "; Pareto k > 0.5 for some sequences"
        out.append(
            f"| {r['seed']} | {r['n_sequences']} | "
            f"{r['heldout_log_score']['motor (Exp IV)']:.1f} | "
            f"{r['heldout_log_score']['visual (Exp II)']:.1f} | {verdict} |"
        )
    return out + [""]


def ppc(summary: dict, results: list[dict]) -> list[str]:
    first = summary["seeds"][0]
    rows = {r["experiment"]: r for r in results if r["seed"] == first and r.get("ppc_pvalues")}
    if not rows:
        return []
    out = [
        "## Posterior predictive checks",
        "",
        f"Replicated training features (seed {first}) from the fitted mixtures against the data "
        "the model explains, per (grasp, object): the statistic is each frame's mean "
        "standardised flexion (motor, the hand's closure) or its first PCA component (visual). "
        "In motor space the data are the map's readings of the training frames (the "
        "demonstrators wore no glove for the model), and a replicate is a mixture draw plus "
        "the map's noise. Posterior predictive p-values of the statistic's mean and sd; near "
        "0 or 1 the mixture misses that feature of the data.",
        "",
        "| experiment | cell | p(mean) | p(sd) |",
        "|---|---|---|---|",
    ]
    for e, r in rows.items():
        for cell, p in r["ppc_pvalues"].items():
            out.append(f"| {e} | {cell.replace('__', '/')} | {p['mean']:.2f} | {p['sd']:.2f} |")
    out += ["", "Reading:", ""]
    for e, r in rows.items():
        out.append(f"- Exp {e}: " + ppc_reading(r["ppc_pvalues"], r["features"]))
    out += ["", "![PPC, Exp IV](figures/ppc_IV.png)", "", "![PPC, Exp II](figures/ppc_II.png)", ""]
    return out


def ppc_reading(pvalues: dict, features: str, tail: float = 0.05) -> str:
    """Which features of the data the mixtures reproduce, from the p-values
    (p = share of replicates at or above the data's value)."""
    parts = []
    for stat, what, low, high in (
        ("mean", "the mean", "lower", "higher"),
        ("sd", "the spread", "narrower", "wider"),
    ):
        bad = {
            c.replace("__", "/"): p[stat]
            for c, p in pvalues.items()
            if min(p[stat], 1 - p[stat]) < tail
        }
        if not bad:
            parts.append(f"{what} fits in every cell")
            continue
        sides = "/".join(sorted({low if q < tail else high for q in bad.values()}))
        parts.append(f"{what} misses in {', '.join(bad)} (replicates {sides} than the data)")
    text = "; ".join(parts) + "."
    if features == "motor" and any(p["sd"] < tail for p in pvalues.values()):
        text += (
            " The mixtures and the map's noise are diagonal, while the map errs on many joints "
            "at once (the effective dimensions above), so the closure, an average over joints, "
            "varies more than the model's replicates."
        )
    return text


def _interval(a: dict, obj: str, grasp: str = "power") -> str:
    lo, hi = a.get("pi_interval_94", {}).get(obj, {}).get(grasp, (float("nan"),) * 2)
    return f"{lo:.3f}–{hi:.3f}"


def _covered(a: dict, truth: dict | None = None) -> list[str]:
    """How many of the true p(grasp | object) lie in their 94 % posterior
    intervals (the shortest of each exact marginal); nothing where there are
    none."""
    truth = truth or a["pi_true"]
    cells = [
        (truth[o][g], lo, hi)
        for o, row in a.get("pi_interval_94", {}).items()
        for g, (lo, hi) in row.items()
        if o in truth and g in truth[o]
    ]
    if not cells:
        return []
    inside = sum(lo <= t <= hi for t, lo, hi in cells)
    return [
        "",
        f"The truth lies in {inside} of the {len(cells)} 94 % posterior intervals "
        "(each the shortest interval of its exact marginal).",
    ]


def _concentration(a: dict, short: bool = False) -> str:
    """How sharply objects afford one grasp, as the fit learned it."""
    c = a.get("affordance_concentration")
    if not c:
        return ""
    if not c["learned"]:
        return f"The Dirichlet concentration was fixed at {c['mean']:g}."
    lo, hi = c["interval_94"]
    if short:
        return f"alpha's posterior mean {c['mean']:.2f}, 94 % interval {lo:.2f}–{hi:.2f}"
    return (
        "The prior is hierarchical: each object's p(grasp | object) is Dirichlet(alpha), and "
        "alpha, shared by the objects (how sharply an object affords one grasp), is learned "
        f"from all of them under an Exponential(1) prior: posterior mean {c['mean']:.2f}, "
        f"94 % interval {lo:.2f}–{hi:.2f}."
    )


def affordance(a: dict | None) -> list[str]:
    if not a:
        return []
    out = [
        "## The affordance prior (canonical neurons)",
        "",
        f"Exp IV's design on all three objects (seed {a['seed']}: {a['n_train']} demonstrations "
        f"from v0, {a['n_test']} test sequences from v1–v4). The learned p(grasp | object), "
        "posterior mean, against the simulator's truth (largest error "
        f"{a['pi_max_abs_error']:.3f}). " + _concentration(a) + " With every training grasp "
        "observed, this posterior is exact (one dimension on a grid, Dirichlet given it), and "
        "the fit draws the prior from it, so what separates it from the truth is the number "
        "of trials, not the inference. For comparison, under a flat Dirichlet(1, 1) the other "
        "grasp of an object that affords one would keep 1/(n + 2) after n trials (the two eyes "
        "of a trial saw one grasp and count once): "
        + ", ".join(f"{o} n={n}: {1 / (n + 2):.3f}" for o, n in a["n_train_by_object"].items())
        # 1 / (n + 2) <= 0.05, the tolerance asked for: derived here, not typed in.
        + f" (within 0.05 would take n ≥ {math.ceil(1 / 0.05 - 2)}).",
        "",
        "| object | p(power) learned | 94 % interval | true | p(precision) learned | true |",
        "|---|---|---|---|---|---|",
    ]
    for o, row in a["pi_learned"].items():
        t = a["pi_true"].get(o, {})
        out.append(
            f"| {o} | {row.get('power', float('nan')):.3f} | {_interval(a, o)} | "
            f"{t.get('power', float('nan'))} | {row.get('precision', float('nan')):.3f} | "
            f"{t.get('precision', float('nan'))} |"
        )
    out += _covered(a)
    every = a.get("all_viewpoints")
    if every:
        out += [
            "",
            f"The prior does not depend on the viewpoint. Learned from the {every['n_train']} "
            "demonstrations of every viewpoint (a recovery test only; the scores below use "
            f"the prior from v0), its largest error is {every['pi_max_abs_error']:.3f} "
            f"({', '.join(f'{o} n={n}' for o, n in every['n_train_by_object'].items())}; "
            + _concentration(every, short=True)
            + "):",
            "",
            "| object | p(power) learned, every viewpoint | 94 % interval | true |",
            "|---|---|---|---|",
        ]
        for o, row in every["pi_learned"].items():
            out.append(
                f"| {o} | {row.get('power', float('nan')):.3f} | {_interval(every, o)} | "
                f"{a['pi_true'].get(o, {}).get('power', float('nan'))} |"
            )
        out += _covered(every, a["pi_true"])
    out += [
        "",
        "Test accuracy with the learned prior and with a flat one (0.5 / 0.5):",
        "",
        "| | all | " + " | ".join(a["with_prior"]["per_object"]) + " |",
        "|---|---|" + "---|" * len(a["with_prior"]["per_object"]),
    ]
    for key, label in (("with_prior", "learned prior"), ("flat_prior", "flat prior")):
        r = a[key]
        out.append(
            f"| {label} | {r['accuracy']:.3f} | "
            + " | ".join(f"{v['accuracy']:.3f}" for v in r["per_object"].values())
            + " |"
        )
    return out + [""]


def evidence(exps: dict, a: dict | None, n: int) -> list[str]:
    """Naive-Bayes evidence against evidence weighed by its dependence."""
    rows = [(f"Exp {n}", e["evidence"], e["naive_evidence"], e) for n, e in exps.items()
            if "naive_evidence" in e]  # fmt: skip
    if a and "with_prior_naive_evidence" in a:
        rows.append(("Exp IV's design, all objects (seed " + str(a["seed"]) + ")",
                     a["evidence"], a["with_prior_naive_evidence"], a["with_prior"]))  # fmt: skip
    if not rows:
        return []
    out = [
        "## Counting the evidence of a sequence",
        "",
        "Naive Bayes counts every frame and every feature dimension as independent "
        "evidence. On the training demonstrations the learner measures how far they are "
        "from it: rho, the correlation of a frame's residual (from its cell's nearest "
        "component, in predictive standard deviations) with the other frames of its sequence, "
        "and the effective number of dimensions (participation ratio of the residuals' "
        "correlation matrix). A sequence of n frames then weighs "
        "(d_eff / D) / (1 + (n - 1) rho) (`inference.dependence`); the decision on the box, "
        "whose prior is flat, cannot change, but its confidence can. Naive → weighted, test "
        "sequences, mean over seeds:",
        "",
        f"| | rho | d_eff / D | weight of {n} frames | accuracy | ECE | log loss | Brier |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, dep, naive, e in rows:
        w = float(Dependence(**dep).weight(n))
        acc = e.get("test_accuracy", e.get("accuracy"))
        out.append(
            f"| {label} | {dep['frame_correlation']:.2f} | {dep['effective_dims']:.1f} / "
            f"{dep['dims']:.0f} | {w:.3f} | {naive['accuracy']:.3f} → {acc:.3f} | "
            f"{naive['ece']:.3f} → {e['ece']:.3f} | {naive['log_loss']:.2f} → "
            f"{e['log_loss']:.2f} | {naive['brier']:.3f} → {e['brier']:.3f} |"
        )
    return out + [""]


def plain(exps: dict) -> list[str]:
    """The joint model's decisions against a plain rule on its own readings."""
    rows = [(n, e) for n, e in exps.items() if "plain_rule_accuracy" in e]
    if not rows:
        return []
    out = [
        "## Recognition against a plain rule on the same readings",
        "",
        "Each motor-route fit's map readings of the test sequences (the posterior-mean "
        "estimate, averaged over the window's frames with a hand), decided by a nearest class "
        "mean with a pooled spread, the class means from the same training demonstrations' "
        "readings (`inference.plain_rule.plain_rule`): no prior, no mixture, no evidence "
        "weighting. Recognition that loses to it throws away what its own readings carry.",
        "",
        "| | joint model, by seed | mean | plain rule, by seed | mean | seeds the rule wins |",
        "|---|---|---|---|---|---|",
    ]
    for name, e in rows:
        ours, plain = e["test_accuracy_by_seed"], e["plain_rule_accuracy_by_seed"]
        wins = sum(p > o for p, o in zip(plain, ours, strict=True))
        out.append(
            f"| Exp {name} | {', '.join(f'{x:.3f}' for x in ours)} | {e['test_accuracy']:.3f} | "
            f"{', '.join(f'{x:.3f}' for x in plain)} | {e['plain_rule_accuracy']:.3f} | "
            f"{wins} of {len(ours)} |"
        )
    return out + [""]


def map_bias(results: list[dict], names: list[str]) -> list[str]:
    """The map's bias on the test viewpoints against the distance it must
    stay inside: per experiment, by seed, the mean length of the (viewpoint,
    grasp) cells' mean signed error over the last frames, and the true
    angles' between-grasp distance on the same frames (`inference.map_diagnostics.map_bias`)."""
    rows = []
    for name in names:
        bs = [r["map_error"]["bias"] for r in results
              if r["experiment"] == name and (r.get("map_error") or {}).get("bias")]  # fmt: skip
        if not bs or any(b.get("between_grasps_true_deg") is None for b in bs):
            continue
        ratio = [b["mean_length_deg"] / b["between_grasps_true_deg"] for b in bs]
        lengths = ", ".join(f"{b['mean_length_deg']:.1f}" for b in bs)
        apart = ", ".join(f"{b['between_grasps_true_deg']:.1f}" for b in bs)
        rows.append(f"| Exp {name} | {lengths} | {apart} | "
                    f"{np.mean(ratio):.2f} [{min(ratio):.2f}, {max(ratio):.2f}] |")  # fmt: skip
    if not rows:
        return []
    last = next(r["map_error"]["bias"]["last_frames"] for r in results
                if (r.get("map_error") or {}).get("bias"))  # fmt: skip
    return [
        f"The map's bias on the test viewpoints: the mean signed error per joint of each "
        f"(viewpoint, grasp) over the last {last} frames, its length averaged over the cells, "
        "beside the true angles' between-grasp distance on the same frames (degrees, by seed); "
        "the issue's goal is a ratio of at most 1/3:",
        "",
        "| | bias length | between-grasp distance | ratio, mean [min, max] |",
        "|---|---|---|---|",
        *rows,
        "",
    ]


def sure(results: list[dict]) -> list[str]:
    """How often each experiment's decisions are flagged uncertain, and how
    right the others are: test sequences pooled over seeds."""
    pooled: dict[str, list[tuple[bool, bool]]] = {}
    for r in results:
        pooled.setdefault(r["experiment"], []).extend(
            (q["uncertain"], q["decision"] == q["truth"]) for q in r["test_sequences"]
        )

    def rate(flags: list[tuple[bool, bool]], uncertain: bool) -> str:
        right = [ok for u, ok in flags if u == uncertain]
        return f"{len(right)} | " + (f"{np.mean(right):.3f}" if right else "–")

    lines = [
        "A decision the model is sure of (not flagged uncertain) against one it is not: test "
        "sequences pooled over seeds.",
        "",
        "| | sure | accuracy when sure | uncertain | accuracy when uncertain |",
        "|---|---|---|---|---|",
    ]
    for name, flags in pooled.items():
        lines.append(f"| Exp {name} | {rate(flags, False)} | {rate(flags, True)} |")
    return [*lines, ""]


#: Replicates of a calibrated model's ECE (`_ece_noise`), from a fixed seed.
ECE_REPLICATES = 1000


def ece_noise(results: list[dict]) -> list[str]:
    """Each experiment's ECE (mean over seeds) beside the ECE a perfectly
    calibrated model would score with the same decisions' probabilities on
    as many test sequences: what sampling alone puts into the measurement."""
    from mirror_neurons.inference.metrics import calibrated_ece

    rng = np.random.default_rng(0)
    per_exp: dict[str, list[tuple[float, np.ndarray]]] = {}
    for r in results:
        conf = [q["p_decision"] for q in r["test_sequences"]]
        if conf:
            per_exp.setdefault(r["experiment"], []).append(
                (r["test"]["ece"], calibrated_ece(conf, rng, ECE_REPLICATES))
            )
    if not per_exp:
        return []
    lines = [
        "ECE against its sampling noise: the ECE a perfectly calibrated model would score "
        "with the same probabilities on as many test sequences (each decision right with the "
        f"probability it states; {ECE_REPLICATES} replicates; means over seeds, as in the "
        "tables above). A measured ECE inside the calibrated model's range is what "
        "calibration looks like on so few sequences.",
        "",
        "| | ECE | calibrated: mean | calibrated: 95th percentile | the measured ECE is |",
        "|---|---|---|---|---|",
    ]
    for name, runs in per_exp.items():
        measured = float(np.mean([e for e, _ in runs]))
        calibrated = np.mean([c for _, c in runs], axis=0)  # (replicates,)
        top = float(np.quantile(calibrated, 0.95))
        verdict = "above that range" if measured > top else "within that range"
        lines.append(
            f"| Exp {name} | {measured:.3f} | {calibrated.mean():.3f} | {top:.3f} | {verdict} |"
        )
    return [*lines, ""]


def grasps(results: list[dict]) -> list[str]:
    return next((r["test"]["grasps"] for r in results if r.get("test")), [])


def reading(exps: dict, beyond: dict) -> list[str]:
    """A few sentences computed from the numbers (no verdict typed in)."""
    out = ["## What the numbers say", ""]
    if "I" in exps and "II" in exps:
        out.append(
            f"- Appearance only: {exps['I']['test_accuracy']:.2f} on the training viewpoint "
            f"(Exp I) against {exps['II']['test_accuracy']:.2f} on new ones (Exp II); the study "
            "saw 1.00 and 0.30."
        )
    if "III" in exps:
        out.append(
            f"- Training on four viewpoints (Exp III): {exps['III']['test_accuracy']:.2f} "
            "(study 0.80)."
        )
    if "IV" in exps and "II" in exps:
        gain = exps["IV"]["test_accuracy"] - exps["II"]["test_accuracy"]
        verdict = "holds" if exps["IV"]["test_accuracy"] >= 0.9 and gain > 0.2 else "does not hold"
        out.append(
            f"- Motor space through the map (Exp IV): {exps['IV']['test_accuracy']:.2f} on new "
            f"viewpoints, {gain:+.2f} against appearance only; the study's claim (0.97) "
            f"{verdict} in this run."
        )
    for name, e in beyond.items():
        iv = exps.get("IV")
        against = (
            f" (Exp IV: {iv['test_accuracy']:.2f} ± {iv['test_accuracy_sd']:.2f}, "
            f"ECE {iv['ece']:.3f})"
            if iv
            else ""
        )
        out.append(
            f"- Exp {name}, the same design with {ours(e)}: {e['test_accuracy']:.2f} ± "
            f"{e['test_accuracy_sd']:.2f}, ECE {e['ece']:.3f}{against}."
        )
    out.append("")
    return out
