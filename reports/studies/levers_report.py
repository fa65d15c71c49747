"""The levers study's summary over seeds (`levers_summary`) and its report
(`report`: the levers on each world against their baselines and the plain
rule, and the map's readings of the box)."""

from __future__ import annotations

import numpy as np

from mirror_neurons.reports.studies.experiments import (
    ALL_OBJECTS,
)
from mirror_neurons.reports.studies.lever_table import BASELINE, LEVERS, RULES, baseline_of

KEYS = ("test_accuracy", "box_accuracy", "worst_box_viewpoint_accuracy", "ece",
        "ece_calibrated_p95", *RULES, *(f"{k}_box" for k in RULES), "map_error_last4_deg",
        "bias_mean_length_deg",
        "bias_others_deg", "bias_own_deg", "bias_others_vs_own_deg", "between_grasps_true_deg",
        "between_grasps_read_deg", "temper", "tempered_accuracy", "tempered_box_accuracy",
        "tempered_ece")  # fmt: skip


def levers_summary(grid: list[dict]) -> list[dict]:
    """Per (world, lever): the mean, min and max over seeds of each score,
    and the mean paired difference of test accuracy from the baseline."""
    cells: dict[tuple, list[dict]] = {}
    for e in grid:
        cells.setdefault((e["world"], e["lever"]), []).append(e)
    out = []
    for (world, lever), es in cells.items():
        row: dict = {"world": world, "lever": lever, "seeds": len(es)}
        for key in KEYS:
            values = [e[key] for e in es if e.get(key) is not None]
            if values:
                row[key] = float(np.mean(values))
                row[f"{key}_range"] = [float(min(values)), float(max(values))]
        # Recognition against the plain rule on its own readings, seed by seed.
        against = [e["test_accuracy"] - e["plain_rule_accuracy"] for e in es
                   if e.get("plain_rule_accuracy") is not None]  # fmt: skip
        if against:
            row["vs_rule"] = float(np.mean(against))
            row["vs_rule_range"] = [float(min(against)), float(max(against))]
            row["rule_wins"] = sum(d < 0 for d in against)
        baseline = baseline_of(lever) if lever in LEVERS else BASELINE
        base = {e["seed"]: e["test_accuracy"] for e in cells.get((world, baseline), [])}
        paired = [e["test_accuracy"] - base[e["seed"]] for e in es if e["seed"] in base]
        if paired and lever != baseline:
            row["baseline"] = baseline
            row["vs_baseline"] = float(np.mean(paired))
            row["vs_baseline_range"] = [float(min(paired)), float(max(paired))]
        out.append(row)
    return out


def report(results: dict) -> str:
    rows = results["summary"]
    worlds = results["worlds"]
    obj = results.get("object", "box")
    obj = "every object" if obj == ALL_OBJECTS else f"the {obj}"

    def cell(world, lever):
        return next((r for r in rows if (r["world"], r["lever"]) == (world, lever)), None)

    def fmt(r, key):
        if not r or key not in r:
            return "–"
        lo, hi = r[f"{key}_range"]
        return f"{r[key]:.3f} [{lo:.3f}, {hi:.3f}]"

    lines = [
        "# The levers, measured on each world",
        "",
        f"Seeds {results['seeds']}; test accuracy on {obj} from v1-v4, trained on v0 (mean over "
        "seeds [min, max]); beside it the plain rule (nearest class mean, pooled spread) on the "
        "same map readings, and the paired difference, seed by seed, from the lever's baseline "
        f"(the first of its row: `{BASELINE}` for Exp IV's levers, `best-pca` for Exp IV+'s, "
        "`best` for the best preset's), where it was measured.",
        "",
        "| lever | what | "
        + " | ".join(
            f"{w}: accuracy | {w}: plain rule | {w}: seeds the rule wins | {w}: vs baseline"
            for w in worlds
        )  # fmt: skip
        + " |",
        "|---|---|" + "---|---|---|---|" * len(worlds),
    ]
    for name, doc in results["levers"].items():
        cells = []
        for w in worlds:
            c = cell(w, name)
            wins = f"{c['rule_wins']} of {c['seeds']}" if c and "rule_wins" in c else "–"
            cells += [fmt(c, "test_accuracy"), fmt(c, "plain_rule_accuracy"), wins,
                      fmt(c, "vs_baseline")]  # fmt: skip
        lines.append(f"| `{name}` | {doc} | " + " | ".join(cells) + " |")
    lines += ["", *worlds_table(results), "", *diagnosis_table(results)]
    helps = [n for n in results["levers"] if n != baseline_of(n) and all(
        (c := cell(w, n)) and c.get("vs_baseline", 0) > 0 for w in worlds)]  # fmt: skip
    lines += ["", "Levers that help on every world (mean paired gain > 0): "
              + (", ".join(f"`{n}`" for n in helps) if helps else "none")]  # fmt: skip
    return "\n".join(lines) + "\n"


def _cells(results: dict) -> dict[tuple[str, str], dict]:
    return {(r["world"], r["lever"]): r for r in results["summary"]}


def _mean_range(r: dict | None, key: str) -> str:
    if not r or r.get(key) is None:
        return "–"
    lo, hi = r[f"{key}_range"]
    return f"{r[key]:.3f} [{lo:.3f}, {hi:.3f}]" if r["seeds"] > 1 else f"{r[key]:.3f}"


def worlds_table(results: dict) -> list[str]:
    """Markdown lines: per lever and world, the box, every object tested,
    ECE (and the p95 a calibrated model would reach on as many decisions),
    the worst viewpoint's box, and the plain rules beside them."""
    cells = _cells(results)
    lines = [
        "## Every world: the box, every object, calibration, the plain rules",
        "",
        "Mean over seeds [min, max]. *all*: every object tested (the box alone where the run "
        "tests only the box); *worst view*: the box on the viewpoint where it is decided worst, "
        "mean over seeds; *ECE (calibrated p95)*: the decisions' ECE, and the 95th percentile a "
        "calibrated model would score on as many decisions. The plain rule (nearest class mean, "
        "pooled spread) decides the same readings with its classes from (a) the training "
        "demonstrations' readings, (a+own) those and the learner's own grasps' readings, (b) "
        "the own grasps' readings alone, (c) the glove the learner felt in its own grasps: "
        "each on the box / on every object tested. *tempered*: the same fit recognising with "
        "`recognition.temper=own` (the evidence weight times the factor its own grasps give, "
        "mean over seeds).",
        "",
        "| world | lever | seeds | box | all | ECE (calibrated p95) | worst view | "
        "rule (a) | rule (a+own) | rule (b) | rule (c) | tempered: box, ECE (factor) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for world in results["worlds"]:
        for lever in results["levers"]:
            r = cells.get((world, lever))
            if not r:
                continue
            ece = _mean_range(r, "ece")
            if r.get("ece_calibrated_p95") is not None:
                ece += f" ({r['ece_calibrated_p95']:.3f})"
            lines.append(
                f"| {world} | `{lever}` | {r['seeds']} | {_mean_range(r, 'box_accuracy')} | "
                f"{_mean_range(r, 'test_accuracy')} | {ece} | "
                f"{_mean_range(r, 'worst_box_viewpoint_accuracy')} | "
                + " | ".join(f"{_mean_range(r, k + '_box')} / {_mean_range(r, k)}" for k in RULES)
                + f" | {_tempered_cell(r)} |"
            )
    return lines


def _tempered_cell(r: dict) -> str:
    if r.get("tempered_ece") is None:
        return "–"
    return (f"{_mean_range(r, 'tempered_box_accuracy')}, {r['tempered_ece']:.3f} "
            f"({r['temper']:.2f})")  # fmt: skip


def diagnosis_table(results: dict) -> list[str]:
    """Markdown lines: per lever and world, the map's readings of the box
    (`bias_diagnosis`), means over seeds, in degrees."""
    cells = _cells(results)
    lines = [
        "## The map's readings of the box",
        "",
        "Degrees, means over seeds, over the last frames of each sequence "
        "(`inference.map_diagnostics`' bias): the length of the map's mean error on others' "
        "test demonstrations and on the "
        "learner's own grasps (per viewpoint and grasp, then averaged), the distance between "
        "the two at the same viewpoint and grasp (what classes learned from the one are off by "
        "on the other; – where the own grasps were seen from other viewpoints), and the "
        "distance between the two grasps of others, true and as the map reads it.",
        "",
        "| world | lever | bias, others | bias, own | others against own | "
        "between grasps, true | between grasps, read |",
        "|---|---|---|---|---|---|---|",
    ]
    keys = ("bias_others_deg", "bias_own_deg", "bias_others_vs_own_deg",
            "between_grasps_true_deg", "between_grasps_read_deg")  # fmt: skip
    for world in results["worlds"]:
        for lever in results["levers"]:
            r = cells.get((world, lever))
            if not r or r.get("bias_others_deg") is None:
                continue
            values = [f"{r[k]:.1f}" if r.get(k) is not None else "–" for k in keys]
            lines.append(f"| {world} | `{lever}` | " + " | ".join(values) + " |")
    return lines
