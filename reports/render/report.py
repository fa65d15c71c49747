"""The reproduction report: `results.json`, `report.md` and figures (PNG).

Every number and figure comes from the run's own results; the study's
numbers are the only ones typed in, and are labelled as the study's.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mirror_neurons.data.support import atomic
from mirror_neurons.reports.render import sections
from mirror_neurons.reports.render.figures import (
    FIGURE2_JOINT,
    FIGURES,
    PAVA_EXPERIMENTS,
    Inputs,
)
from mirror_neurons.reports.sweep.layout import OutLayout

REQUIRED_KEYS = ("train_accuracy", "test_accuracy", "n_train", "n_test", "modes")


def validate_results(results: dict) -> None:
    """Checks `results.json` against the schema of `reports/CLI.md`."""
    exps = results.get("experiments")
    if not isinstance(exps, dict) or set(exps) != {"I", "II", "III", "IV"}:
        raise ValueError("results.json: 'experiments' must hold exactly I, II, III and IV")
    for name, e in exps.items():
        for key in REQUIRED_KEYS:
            if key not in e:
                raise ValueError(f"results.json: experiment {name} lacks '{key}'")
        for key in ("train_accuracy", "test_accuracy"):
            if not 0.0 <= e[key] <= 1.0:
                raise ValueError(f"results.json: experiment {name} {key} {e[key]} not in [0, 1]")
        if not (isinstance(e["n_train"], int) and isinstance(e["n_test"], int)):
            raise ValueError(f"results.json: experiment {name} n_train / n_test must be integers")
        if not isinstance(e["modes"], dict):
            raise ValueError(f"results.json: experiment {name} 'modes' must map cells to counts")


def markdown(summary: dict, results: list[dict]) -> str:
    """The report's text."""
    exps = summary["experiments"]
    k = len(summary["seeds"])
    windows = sorted(next(iter(exps.values()))["temporal"], key=int)
    lines = [
        "# Reproduction of the study's Table 2",
        "",
        f"Simulated recordings, {k} seed(s) ({', '.join(map(str, summary['seeds']))}); object: "
        f"{summary['object']} (the ambiguous one, as in the study). Each cell: mean ± sd over "
        "seeds. `study` columns are the study's own numbers; everything else was measured in "
        "this run.",
        "",
        "| | features | train views | n train | n test | train acc. | test acc. | study test "
        f"| 94 % interval of the test rate (seed {summary['seeds'][0]}) | ECE "
        "| modes per mixture |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, e in exps.items():
        lines.append(sections.table2_row(f"Exp {name}", e, f"{e['study']['test_accuracy']:.2f}"))
    for name, e in summary.get("beyond", {}).items():
        lines.append(sections.table2_row(f"Exp {name} (ours: {sections.ours(e)})", e, "–"))
    lines += ["", "![Table 2](figures/table2.png)", ""]
    lines += [
        "Scores of the test decisions (mean over seeds) and confusion matrices summed over "
        "seeds (rows: truth, columns: decision; " + " / ".join(sections.grasps(results)) + "):",
        "",
        "| | Brier | log loss | ECE | confusion |",
        "|---|---|---|---|---|",
    ]
    for name, e in (exps | summary.get("beyond", {})).items():
        conf = np.sum([r["test"]["confusion"] for r in results if r["experiment"] == name], 0)
        rows = "; ".join(" ".join(str(int(x)) for x in row) for row in conf)
        lines.append(
            f"| Exp {name} | {e['brier']:.3f} | {e['log_loss']:.3f} | {e['ece']:.3f} | {rows} |"
        )
    lines.append("")
    lines += sections.evidence(
        exps | summary.get("beyond", {}),
        summary.get("affordance"),
        summary["config"]["window"] or 8,
    )
    lines += sections.plain(exps | summary.get("beyond", {}))
    lines += sections.reading(exps, summary.get("beyond", {}))
    if any(r["experiment"] == "IV" and r.get("map_error") for r in results):

        def rmse(name: str) -> str:
            rs = [r["map_error"] for r in results if r["experiment"] == name and r.get("map_error")]
            late = [np.mean([m["per_frame_from_end"][str(t)] for t in range(4)]) for m in rs]
            incline = [m["inclination_rmse_deg"] for m in rs if "inclination_rmse_deg" in m]
            return (
                f"{np.mean([m['rmse_deg'] for m in rs]):.1f}° (last four frames "
                f"{np.mean(late):.1f}°"
                + (f"; the inclination {np.mean(incline):.1f}°" if incline else "")
                + ")"
            )

        plus = [n for n in summary.get("beyond", {}) if any(r["experiment"] == n for r in results)]
        others = "".join(
            f"; Exp {n}, {sections.ours(summary['beyond'][n])}: {rmse(n)}" for n in plus
        )
        lines += [
            "## The visuo-motor map",
            "",
            f"Map error on the test sequences, RMSE of the posterior-mean prediction against "
            f"the glove, mean over seeds: Exp IV {rmse('IV')}{others}. Exp IV by viewpoint and "
            "by frame:",
            "",
            "![map error](figures/map_error.png)",
            "",
            f"The study's Figure 2: {FIGURE2_JOINT} over test trials of Exp IV (first seed), the "
            "glove against the map's posterior mean and 90 % band:",
            "",
            "![reconstruction](figures/reconstruction.png)",
            "",
            "The study's Figure 5 (imitation): each test trial's final frame, then the hand "
            "rendered in one canonical view from the glove's and from the map's 15 flexion "
            "angles (the other glove channels fixed):",
            "",
            "![imitation](figures/imitation.png)",
            "",
            *sections.map_bias(results, ["IV", *plus]),
        ]
    lines += [
        "## Calibration and decision uncertainty",
        "",
        "PAV-adjusted calibration diagrams (arviz-plots `plot_ppc_pava`) of the test decisions, "
        "pooled over seeds: the observed frequency of the second grasp against the predicted "
        "probability, with the band of a calibrated model's; then how sure the decisions are:",
        "",
        *[
            f"![calibration, Exp {e}](figures/pava_{e}.png)"
            for e in PAVA_EXPERIMENTS
            if any(r["experiment"] == e for r in results)
        ],  # fmt: skip
        "",
        "![decision uncertainty](figures/calibration.png)",
        "",
        "Final frames of test sequences (first seed) whose decision is uncertain — more than "
        "3 % of posterior draws would decide otherwise:",
        "",
        "![uncertain sequences](figures/uncertain.png)",
        "",
        *sections.sure(results),
        *sections.ece_noise(results),
        "## Temporal integration",
        "",
        "Accuracy against the number of final frames integrated (the fit used the last "
        f"{summary['config']['window']}):",
        "",
        "| | " + " | ".join(f"N={w}" for w in windows) + " |",
        "|---|" + "---|" * len(windows),
        *[
            f"| Exp {n} | " + " | ".join(f"{e['temporal'][w]:.3f}" for w in windows) + " |"
            for n, e in exps.items()
        ],
        "",
        "![temporal integration](figures/temporal.png)",
        "",
    ]
    lines += sections.ppc(summary, results)
    lines += sections.comparison(summary.get("comparison", {}))
    lines += sections.affordance(summary.get("affordance"))
    lines += [
        "## How to read this report",
        "",
        "- *test acc.*: share of test sequences whose MAP grasp is right; the 94 % interval is "
        "the posterior of the rate given that seed's decisions (uniform prior).",
        "- *ECE*: expected calibration error, 10 equal-width bins of the decision's probability.",
        "- *modes*: median over posterior draws of the number of modes of each (grasp, object) "
        "mixture (components with >= 5 % weight, overlapping ones merged).",
        "",
        "Every figure and number here comes from this run; the study's numbers are typed in "
        "and labelled as the study's.",
    ]
    return "\n".join(lines) + "\n"


def write_report(out: Path, summary: dict, results: list[dict]) -> None:
    """Writes `results.json`, `report.md` and `figures/` under `out`."""
    validate_results(summary)
    run = Inputs(out, summary, results)
    for name, draw in FIGURES.items():
        draw(run, OutLayout(out).figures / name)
    atomic.write_text(OutLayout(out).results, json.dumps(summary, indent=1, sort_keys=True) + "\n")
    atomic.write_text(OutLayout(out).report, markdown(summary, results))
