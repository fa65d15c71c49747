"""`mirror study conditions`: where the study's claim holds, as a map over
the world's conditions.

Exp II (appearance only), Exp IV (the study's motor route) and our `best`
preset, each on the box design of Table 2 (trained on v0's
demonstrations, tested on v1-v4's), in worlds whose reach anticipates
its grasp by `ANTICIPATIONS` of the human curve (1 is the default world,
`data/reach.py`), with the object drawn as rendered or always behind the
hand (`OCCLUSIONS`: a diagnostic, so that it never hides the fingers),
over several seeds. Each (condition, seed) is a recording and each
(condition, seed, experiment) a fit: tasks of `reports.sweep.engine`, kept in
OUT under their keys like `mirror reproduce`'s, so a run resumes.

OUT/results.json holds `grid` (one entry per condition, experiment and
seed: `anticipation`, `occlusion`, `experiment`, `seed`, `test_accuracy`,
`ece`, `map_error_last4_deg`, `n_test`); OUT/figures/ the accuracy and
the map's error against anticipation, one line per experiment with its
band over seeds, one panel per occlusion setting; OUT/report.md the
reading of both.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mirror_neurons.data.simulate import SimulationConfig
from mirror_neurons.data.support import atomic
from mirror_neurons.data.support.console import log
from mirror_neurons.reports.render.headline import accuracy_cell
from mirror_neurons.reports.studies.experiments import (
    BEST,
    EXPERIMENTS,
    TINY,
    Experiment,
    ReproduceConfig,
)
from mirror_neurons.reports.studies.reproduce import plan, run_sweep
from mirror_neurons.reports.studies.study import Study
from mirror_neurons.reports.sweep.engine import Engine, EngineSettings
from mirror_neurons.reports.sweep.layout import OutLayout
from mirror_neurons.reports.sweep.tasks import experiment_key, kept_result, read_result

ANTICIPATIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Occlusion settings: the world as rendered, and the object drawn behind the hand.
OCCLUSIONS = ("rendered", "behind")
#: The experiments of the map: the study's Exp II and Exp IV, and our best
#: preset on Exp IV's design.
STUDY_EXPERIMENTS = (EXPERIMENTS[1], EXPERIMENTS[3], BEST)
#: The study's numbers the report reads the map against.
STUDY_TARGETS = {"IV": 0.97, "II": 0.30}
#: The accuracy our best route is to reach, from anticipation 0.5 up.
BEST_TARGET = 0.99


@dataclass(frozen=True)
class ConditionsConfig:
    """The map's design: `base`'s seeds and fit overrides, its simulation
    with only the box's demonstrations (the experiments use no other), in
    every (anticipation, occlusion)."""

    base: ReproduceConfig = ReproduceConfig(
        simulation=SimulationConfig(trials=(("box", 12),), write_masks=False)
    )
    anticipations: tuple[float, ...] = ANTICIPATIONS
    occlusions: tuple[str, ...] = OCCLUSIONS
    experiments: tuple[Experiment, ...] = STUDY_EXPERIMENTS

    def conditions(self):
        """-> [(anticipation, occlusion, folder name, its ReproduceConfig)]."""
        out = []
        for occlusion in self.occlusions:
            for a in self.anticipations:
                sim = replace(
                    self.base.simulation, anticipation=a, object_occludes=occlusion == "rendered"
                )
                config = replace(self.base, simulation=sim)
                out.append((a, occlusion, f"anticipation{a:.2f}-{occlusion}", config))
        return out


def _log(msg: str) -> None:
    log(f"study conditions: {msg}")


def tiny(seeds: tuple[int, ...] = (0,)) -> ConditionsConfig:
    """The map at the tiny reproduce's scale (`experiments.TINY`), on two
    anticipations, without the learned features' preset: for tests."""
    sim = replace(TINY.simulation, trials=(("box", 6),))
    return ConditionsConfig(
        base=replace(TINY, seeds=seeds, simulation=sim),
        anticipations=(0.0, 1.0),
        experiments=STUDY_EXPERIMENTS[:2],
    )


def map_error_last4(result: dict) -> float | None:
    """An experiment result's map RMSE over its last four frames (None
    without a map)."""
    late = (result.get("map_error") or {}).get("per_frame_from_end", {})
    return float(np.mean([late[str(t)] for t in range(4)])) if late else None


def _entry(a, occlusion, exp, seed, result) -> dict:
    return {
        "anticipation": a,
        "occlusion": occlusion,
        "experiment": exp.name,
        "seed": seed,
        "test_accuracy": result["test_accuracy"],
        "ece": result["test"]["ece"],
        "map_error_last4_deg": map_error_last4(result),
        "n_test": result["n_test"],
    }


def study_conditions(
    out: str | Path,
    config: ConditionsConfig = ConditionsConfig(),
    engine=EngineSettings(),
    kept_only: bool = False,
) -> dict:
    """Runs the map (resuming) -> results.json's content; writes it, the
    figures and the report into OUT. With `kept_only` it runs nothing and
    reads the map as far as OUT holds it (a run partway done): a cell then
    has the seeds that were kept, which its summary counts."""
    out = Path(out).resolve()
    conditions = config.conditions()
    cells = [(a, occlusion, name, cond, seed, exp) for a, occlusion, name, cond in conditions
             for seed in cond.seeds for exp in config.experiments]  # fmt: skip
    if kept_only:
        if not out.is_dir():
            raise FileNotFoundError(f"{out}: no such folder, so nothing is kept there")
        cost = None
    else:
        with Engine(engine) as running:
            out.mkdir(parents=True, exist_ok=True)
            tasks = []
            for _, _, name, cond in conditions:
                tasks += plan(out / name, cond, config.experiments, affordance=False,
                              label=f"{name} ", say=_log)  # fmt: skip
            cost = run_sweep(out, config.base, running, tasks)
    # What OUT holds of each cell: with `kept_only` what is there, else what
    # this run made (`read_result` refuses a result of another run).
    read = kept_result if kept_only else read_result
    grid = []
    for a, occlusion, name, cond, seed, exp in cells:
        result = read(
            OutLayout(out / name).run(seed, exp.name), experiment_key(exp, cond, seed), True
        )
        if result is not None:
            grid.append(_entry(a, occlusion, exp, seed, result))
    if kept_only and not grid:
        raise FileNotFoundError(f"{out}: holds no result of this map")
    results = {
        "grid": grid,
        "anticipations": list(config.anticipations),
        "occlusions": list(config.occlusions),
        "experiments": [e.name for e in config.experiments],
        "seeds": list(config.base.seeds),
        "summary": conditions_summary(grid),
        "effects": effects(grid),
    }
    if cost is not None:
        atomic.write_text(OutLayout(out).sweep, json.dumps(cost, indent=1) + "\n")
    atomic.write_text(OutLayout(out).results, json.dumps(results, indent=1) + "\n")
    write_figures(results, OutLayout(out).figures)
    atomic.write_text(OutLayout(out).report, report(results))
    return results


def conditions_summary(grid: list[dict]) -> list[dict]:
    """Mean, min and max over seeds per (occlusion, anticipation, experiment)."""
    cells: dict[tuple, list[dict]] = {}
    for e in grid:
        cells.setdefault((e["occlusion"], e["anticipation"], e["experiment"]), []).append(e)
    out = []
    for (occlusion, a, name), es in cells.items():
        row = {"occlusion": occlusion, "anticipation": a, "experiment": name, "seeds": len(es)}
        for key in ("test_accuracy", "ece", "map_error_last4_deg"):
            values = [e[key] for e in es if e[key] is not None]
            if values:
                row[key] = float(np.mean(values))
                row[f"{key}_range"] = [float(min(values)), float(max(values))]
        out.append(row)
    return out


def effects(grid: list[dict]) -> list[dict]:
    """What each property of the world does to each experiment's test
    accuracy, paired seed by seed: drawing the object behind the hand
    (behind minus rendered) at each anticipation, and anticipation (its
    largest minus its smallest on the map) under each occlusion setting ->
    [{experiment, change, where, mean, range, up, seeds}], `up` the seeds
    whose accuracy the change raised."""
    acc = {(e["experiment"], e["occlusion"], e["anticipation"], e["seed"]): e["test_accuracy"]
           for e in grid}  # fmt: skip
    experiments = list(dict.fromkeys(e["experiment"] for e in grid))
    occlusions = list(dict.fromkeys(e["occlusion"] for e in grid))
    anticipations = sorted({e["anticipation"] for e in grid})
    seeds = sorted({e["seed"] for e in grid})

    def paired(exp, change, where, a, b):
        d = [acc[exp, *b, s] - acc[exp, *a, s] for s in seeds
             if (exp, *a, s) in acc and (exp, *b, s) in acc]  # fmt: skip
        if not d:
            return []
        return [{"experiment": exp, "change": change, "where": where, "mean": float(np.mean(d)),
                 "range": [float(min(d)), float(max(d))], "up": sum(x > 0 for x in d),
                 "seeds": len(d)}]  # fmt: skip

    out = []
    for exp in experiments:
        if {"rendered", "behind"} <= set(occlusions):
            for a in anticipations:
                out += paired(exp, "object behind the hand", f"anticipation {a:g}",
                              ("rendered", a), ("behind", a))  # fmt: skip
        if len(anticipations) > 1:
            lo, hi = anticipations[0], anticipations[-1]
            for occ in occlusions:
                out += paired(exp, f"anticipation {lo:g} -> {hi:g}", f"object {occ}",
                              (occ, lo), (occ, hi))  # fmt: skip
    return out


def write_figures(results: dict, folder: Path) -> None:
    """Accuracy and the map's error against anticipation (PNG, atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    rows = results["summary"]
    for key, label, name in (
        ("test_accuracy", "test accuracy, new viewpoints (box)", "accuracy"),
        ("map_error_last4_deg", "map RMSE, last four frames (degrees)", "map_error"),
    ):
        occlusions = results["occlusions"]
        fig, axes = plt.subplots(1, len(occlusions), figsize=(5 * len(occlusions), 3.6),
                                 sharey=True, squeeze=False)  # fmt: skip
        for ax, occlusion in zip(axes[0], occlusions, strict=True):
            for exp in results["experiments"]:
                rs = sorted((r for r in rows if r["occlusion"] == occlusion
                             and r["experiment"] == exp and key in r),
                            key=lambda r: r["anticipation"])  # fmt: skip
                if not rs:
                    continue
                x = [r["anticipation"] for r in rs]
                (line,) = ax.plot(x, [r[key] for r in rs], marker="o", label=f"Exp {exp}")
                lo, hi = zip(*(r[f"{key}_range"] for r in rs), strict=True)
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2)
            if key == "test_accuracy":
                for exp, target in STUDY_TARGETS.items():
                    ax.axhline(target, color="grey", lw=0.8, ls=":")
                    ax.annotate(f"study, Exp {exp}", (0.0, target), fontsize=7, va="bottom")
            ax.axvline(1.0, color="black", lw=0.8, ls="--")
            ax.set_title(
                f"object {'as rendered' if occlusion == 'rendered' else 'behind the hand'}"
            )
            ax.set_xlabel("anticipation (1 = people, the default world)")
        axes[0][0].set_ylabel(label)
        if axes[0][-1].get_legend_handles_labels()[0]:  # no line: no motor route was run
            axes[0][-1].legend(fontsize=8)
        fig.tight_layout()
        tmp = folder / f".{name}.png.tmp"
        fig.savefig(tmp, format="png", dpi=110)
        plt.close(fig)
        tmp.replace(folder / f"{name}.png")


def report(results: dict) -> str:
    """The map's reading, from `results` alone."""
    rows = results["summary"]

    def cell(occlusion, a, exp):
        return next((r for r in rows if (r["occlusion"], r["anticipation"], r["experiment"])
                     == (occlusion, a, exp)), None)  # fmt: skip

    def where(exp: str, met_by) -> str:
        met = [f"{r['occlusion']} at {r['anticipation']:g}" for r in rows
               if r["experiment"] == exp and met_by(r["test_accuracy"])]  # fmt: skip
        return ", ".join(met) if met else "nowhere on this map"

    lines = [
        "# Where the study's claim holds: the conditions map",
        "",
        f"Seeds {results['seeds']}; test accuracy on the box from v1-v4, trained on v0 (mean "
        "over seeds [min, max]); the map's RMSE over the last four frames in degrees.",
        "",
        "![accuracy](figures/accuracy.png)",
        "",
        "![map error](figures/map_error.png)",
        "",
        "| object | anticipation | "
        + " | ".join(f"Exp {e}" for e in results["experiments"])
        + " | Exp IV's map, last 4 frames |",
        "|---|---|" + "---|" * len(results["experiments"]) + "---|",
    ]
    n = len(results["seeds"])
    for occlusion in results["occlusions"]:
        for a in results["anticipations"]:
            cells = [cell(occlusion, a, e) for e in results["experiments"]]
            acc = [accuracy_cell(c, n) for c in cells]
            iv = cell(occlusion, a, "IV")
            err = f"{iv['map_error_last4_deg']:.1f}" if iv and "map_error_last4_deg" in iv else "–"
            lines.append(f"| {occlusion} | {a:g} | " + " | ".join(acc) + f" | {err} |")
    iv, ii = STUDY_TARGETS["IV"], STUDY_TARGETS["II"]
    lines += [
        "",
        "Where the study's numbers are met (means over seeds):",
        "",
        f"- Exp IV reaches the study's {iv:.2f}: {where('IV', lambda v: v >= iv)}",
        f"- Exp II falls to the study's {ii:.2f}: {where('II', lambda v: v <= ii)}",
    ]
    if any(r["experiment"] == "best" for r in rows):
        lines.append(f"- `best` at or above {BEST_TARGET:.2f} (the goal from anticipation "
                     f"0.5 up): {where('best', lambda v: v >= BEST_TARGET)}")  # fmt: skip
    if results.get("effects"):
        lines += [
            "",
            "What each property of the world does to the test accuracy, paired seed by seed "
            "(mean [min, max] over seeds; the seeds it raised):",
            "",
            "| experiment | change | where | effect | raised |",
            "|---|---|---|---|---|",
        ]
        for e in results["effects"]:
            lines.append(
                f"| Exp {e['experiment']} | {e['change']} | {e['where']} | {e['mean']:+.3f} "
                f"[{e['range'][0]:+.3f}, {e['range'][1]:+.3f}] | {e['up']} of {e['seeds']} |"
            )
    return "\n".join(lines) + "\n"


def _add_arguments(s) -> None:
    from mirror_neurons.reports.cli.common import add_sweep_arguments

    add_sweep_arguments(s, "seeds per condition")
    s.add_argument(
        "--experiments",
        default=None,
        metavar="E,...",
        help="only these of the map's experiments (default all: II,IV,best; --tiny: II,IV)",
    )
    s.add_argument(
        "--kept",
        action="store_true",
        help="run nothing: report the map as far as OUT holds it (each cell's seeds counted)",
    )


def _run(args) -> dict:
    from mirror_neurons.reports.cli.common import UsageError, names, on_engine, sweep_study_config

    config = sweep_study_config(args, tiny, ConditionsConfig)
    if args.experiments is not None:
        known = {e.name: e for e in config.experiments}
        picked = names("--experiments", args.experiments, known)
        config = replace(config, experiments=tuple(known[n] for n in picked))

    def run(engine):
        try:
            return study_conditions(args.out, config, engine, kept_only=args.kept)
        except FileNotFoundError as err:  # --kept on a folder that holds nothing of the map
            raise UsageError(f"--kept: {err}") from None

    return on_engine(args, run)


STUDY = Study(
    name="conditions",
    help="Exp II, Exp IV and best across the reach's anticipation and occlusion "
    "(reports/studies/conditions.py)",
    add_arguments=_add_arguments,
    run=_run,
    summary=lambda args, r: (
        f"wrote {args.out}/report.md, results.json and figures/ ({len(r['grid'])} fits)"
    ),
)
