"""`mirror study levers`: each lever of the mirror route measured on more
than one world, kept only where it helps on all.

A lever is a named variant of a row of Table 2: the row's preset with a
few settings changed (`LEVERS`), fitted on that row's design (Exp IV's:
trained on v0's demonstrations and all self-observation, tested on the box
from v1-v4) with the row's split, so that each seed's lever and baseline
see the same sequences. Each world (`data.world.WORLDS`) gets its
recordings once, in OUT/<world>/recordings (or those of a `mirror
reproduce` run of that world, `--recordings`, whose Exp IV is then the
baseline's fits), and each lever its own folder beside them,
OUT/<world>/<lever>/, whose tasks (`reports.sweep.engine`) are kept under their
keys, so a run resumes.

OUT/results.json holds `grid` (one entry per world, lever and seed:
`world`, `lever`, `seed`, `test_accuracy`, `ece`, `plain_rule_accuracy`,
`plain_rule_with_own_accuracy` (the rule's class means also from the learner's
own grasps' readings, where the lever's likelihoods learn from them),
`map_error_last4_deg`, `bias_mean_length_deg`, `n_test`) and per (world,
lever) the mean over seeds and its paired difference from the baseline;
OUT/report.md the table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mirror_neurons.data.support import atomic
from mirror_neurons.data.support.console import log
from mirror_neurons.data.world import WORLDS
from mirror_neurons.reports.studies.conditions import map_error_last4
from mirror_neurons.reports.studies.experiments import (
    BEST,
    TINY,
    ReproduceConfig,
)
from mirror_neurons.reports.studies.lever_table import BASELINE, EXP_IV, LEVERS, RULES
from mirror_neurons.reports.studies.levers_report import levers_summary, report
from mirror_neurons.reports.studies.reproduce import plan, run_sweep
from mirror_neurons.reports.studies.study import Study
from mirror_neurons.reports.sweep.engine import Engine, EngineSettings, Task
from mirror_neurons.reports.sweep.layout import OutLayout
from mirror_neurons.reports.sweep.tasks import (
    experiment_key,
    read_result,
    recording_id,
    recording_state,
    recording_tasks,
)


@dataclass(frozen=True)
class LeversConfig:
    """The design: `base`'s seeds, overrides and simulation (a world's
    settings go on top of it), the worlds and the levers."""

    base: ReproduceConfig = ReproduceConfig()
    worlds: tuple[str, ...] = ("default", "shifted")
    levers: tuple[str, ...] = tuple(
        n for n, lever in LEVERS.items() if lever.row != BEST and not lever.needs_estimator
    )

    def world_config(self, world: str) -> ReproduceConfig:
        return replace(self.base, simulation=replace(self.base.simulation, **WORLDS[world]))


#: A world given as recordings (`study_levers`' `recorded`): per seed, the
#: folders read as one recording (a learner's, and the test recording of
#: the people it watches).
Recorded = dict[str, list[tuple[str, ...]]]


def tiny(seeds: tuple[int, ...] = (0,)) -> LeversConfig:
    """At the tiny reproduce's scale, two levers: for tests."""
    return LeversConfig(base=replace(TINY, seeds=seeds), levers=("study", "own-only"))


def _log(msg: str) -> None:
    log(f"study levers: {msg}")


def box_scores(rows: list[dict], obj: str = "box") -> dict:
    """The accuracy on `obj` of a result's `test_sequences`, over all its
    viewpoints and on the worst one ({} when `obj` is not among them)."""
    here = [r for r in rows if r.get("object", obj) == obj]
    if not here:
        return {}
    views: dict[str, list[bool]] = {}
    for r in here:
        views.setdefault(r["viewpoint"], []).append(r["decision"] == r["truth"])
    worst = min(views, key=lambda v: (np.mean(views[v]), v))
    return {
        "box_accuracy": float(np.mean([r["decision"] == r["truth"] for r in here])),
        "worst_box_viewpoint": worst,
        "worst_box_viewpoint_accuracy": float(np.mean(views[worst])),
    }


def bias_diagnosis(box_bias: dict | None) -> dict:
    """The map's readings of the box, others' against the learner's own:
    the mean length of each one's bias (over viewpoint and grasp cells), the
    mean distance between the two at the same cell (what classes learned
    from one are off by on the other), and the true and read distances
    between the grasps of others ({} without both)."""
    others, own = (box_bias or {}).get("others"), (box_bias or {}).get("own")
    if not others:
        return {}
    out = {
        "bias_others_deg": others.get("mean_length_deg"),
        "between_grasps_true_deg": others.get("between_grasps_true_deg"),
        "between_grasps_read_deg": others.get("between_grasps_read_deg"),
    }
    if own:
        cells = [(o["mean_error_deg"], own["per_viewpoint_grasp"][c]["mean_error_deg"])
                 for c, o in others["per_viewpoint_grasp"].items()
                 if c in own["per_viewpoint_grasp"]]  # fmt: skip
        gaps = [np.linalg.norm(np.subtract(a, b)) for a, b in cells if a and b]
        out["bias_own_deg"] = own.get("mean_length_deg")
        out["bias_others_vs_own_deg"] = float(np.mean(gaps)) if gaps else None
    return out


def _box_rule(rule: dict | None, rows: list[dict], obj: str = "box") -> float | None:
    """A plain rule's accuracy on `obj`'s test sequences (`rows`, the
    result's `test_sequences`, in the order of its decisions)."""
    if not rule:
        return None
    right = [d == r["truth"] for d, r in zip(rule["decisions"], rows, strict=True)
             if r.get("object", obj) == obj]  # fmt: skip
    return float(np.mean(right)) if right else None


def _tempered(t: dict | None, rows: list[dict]) -> dict:
    """The scores of recognition with `temper=own` on the same fit
    (`experiments.tempered`): its factor, ECE, and the box's accuracy."""
    if not t:
        return {}
    box = [row["truth"] == seq["decision"] for row, seq in zip(rows, t["sequences"], strict=True)
           if row.get("object", "box") == "box"]  # fmt: skip
    return {
        "temper": t["temper"],
        "tempered_accuracy": t["accuracy"],
        "tempered_box_accuracy": float(np.mean(box)) if box else None,
        "tempered_ece": t["ece"],
    }


def _entry(world: str, lever: str, seed: int, r: dict) -> dict:
    me = r.get("map_error") or {}
    return {
        "world": world,
        "lever": lever,
        "seed": seed,
        "test_accuracy": r["test_accuracy"],
        **box_scores(r["test_sequences"]),
        "ece": r["test"]["ece"],
        "ece_calibrated_p95": (r["test"].get("ece_calibrated") or {}).get("p95"),
        **{name: (r.get(key) or {}).get("accuracy") for name, key in RULES.items()},
        **{
            f"{name}_box": _box_rule(r.get(key), r["test_sequences"]) for name, key in RULES.items()
        },
        "map_error_last4_deg": map_error_last4(r),
        "bias_mean_length_deg": (me.get("bias") or {}).get("mean_length_deg"),
        **bias_diagnosis(r.get("box_bias")),
        **_tempered(r.get("tempered"), r["test_sequences"]),
        "n_test": r["n_test"],
    }


def _link_results(run: OutLayout, base: OutLayout, seeds, exp) -> None:
    """`exp`'s kept results of each seed in the reproduce folder `run`,
    linked file by file into the baseline's folder `base`, so that its plan
    finds them under their keys. A result run again there (another
    configuration's key) is written over the link, never into `run`. A
    baseline folder that links the whole runs folder is relinked so."""
    if base.runs.is_symlink():
        base.runs.unlink()
    for seed in seeds:
        for src, dst in ((run.run(seed, exp.name), base.run(seed, exp.name)),
                         (run.draws(seed, exp.name), base.draws(seed, exp.name))):  # fmt: skip
            if src.exists() and not dst.exists() and not dst.is_symlink():
                dst.parent.mkdir(parents=True, exist_ok=True)
                dst.symlink_to(src.resolve())


def study_levers(
    out: str | Path,
    config: LeversConfig = LeversConfig(),
    engine=EngineSettings(),
    recordings: dict[str, Path] | None = None,
    recorded: Recorded | None = None,
) -> dict:
    """Runs every (world, lever, seed) OUT lacks -> results.json's content;
    writes it and the report into OUT. `recordings` maps a world to a
    `mirror reproduce` folder of it whose recordings to use; `recorded`
    adds worlds made by other code, given as recordings (seed i is the
    i-th entry, read as it is; the fit's seed is i too)."""
    out = Path(out).resolve()
    unknown = [n for n in config.levers if n not in LEVERS]
    if unknown:
        raise ValueError(f"unknown lever {unknown[0]!r}; the levers are {', '.join(LEVERS)}")
    recorded = {w: [tuple(str(Path(p).resolve()) for p in ps) for ps in sets]
                for w, sets in (recorded or {}).items()}  # fmt: skip
    clash = [w for w in recorded if w in config.worlds]
    if clash:
        raise ValueError(f"world {clash[0]!r} is simulated and given as recordings: rename one")
    worlds = config.worlds + tuple(recorded)

    def world_config(world: str) -> ReproduceConfig:
        if world in recorded:
            return replace(config.base, seeds=tuple(range(len(recorded[world]))))
        return config.world_config(world)

    def given(world: str) -> dict[int, tuple[str, ...]] | None:
        return dict(enumerate(recorded[world])) if world in recorded else None

    with Engine(engine) as running:
        sims: list[Task] = []
        for world in config.worlds:
            cfg = config.world_config(world)
            home = out / world
            home.mkdir(parents=True, exist_ok=True)
            if recordings and world in recordings:
                run = Path(recordings[world]).resolve()
                if not OutLayout(home).recordings.exists():
                    OutLayout(home).recordings.symlink_to(OutLayout(run).recordings)
                if LEVERS[BASELINE].experiment == EXP_IV:
                    _link_results(OutLayout(run), OutLayout(home / BASELINE), cfg.seeds, EXP_IV)
            for seed in cfg.seeds:
                if recording_state(home, seed, cfg.simulation) != "ready":
                    sims += recording_tasks(home, seed, cfg.simulation, f"{world} seed {seed}")[0]
        cost = [run_sweep(out, config.base, running, sims)] if sims else []
        tasks = []
        for world in worlds:
            for name in config.levers:
                folder = out / world / name
                folder.mkdir(parents=True, exist_ok=True)
                if world not in recorded and not OutLayout(folder).recordings.exists():
                    OutLayout(folder).recordings.symlink_to(Path("..") / "recordings")
                tasks += plan(folder, world_config(world), (LEVERS[name].experiment,),
                              affordance=False, label=f"{world} {name} ", say=_log,
                              recorded=given(world))  # fmt: skip
        cost.append(run_sweep(out, config.base, running, tasks))
    grid = []
    for world in worlds:
        cfg = world_config(world)
        ids = {seed: recording_id(paths) for seed, paths in (given(world) or {}).items()}
        for name in config.levers:
            exp = LEVERS[name].experiment
            for seed in cfg.seeds:
                r = read_result(OutLayout(out / world / name).run(seed, exp.name),
                               experiment_key(exp, cfg, seed, ids.get(seed)), True)  # fmt: skip
                grid.append(_entry(world, name, seed, r))
    results = {
        "grid": grid,
        "worlds": list(worlds),
        "recorded": recorded,
        "object": config.base.object,
        "levers": {n: LEVERS[n].doc for n in config.levers},
        "seeds": list(config.base.seeds),
        "summary": levers_summary(grid),
    }
    atomic.write_text(OutLayout(out).sweep, json.dumps(cost, indent=1) + "\n")
    atomic.write_text(OutLayout(out).results, json.dumps(results, indent=1) + "\n")
    atomic.write_text(OutLayout(out).report, report(results))
    return results


def _add_arguments(s) -> None:
    from mirror_neurons.reports.cli.common import add_sweep_arguments

    add_sweep_arguments(s, "seeds per world")
    s.add_argument(
        "--levers",
        default=None,
        metavar="L,...",
        help="only these levers (default: all but those on the best preset and those that "
        "read the hand-pose estimator; see reports/studies/lever_table.py)",
    )
    s.add_argument(
        "--worlds",
        default=None,
        metavar="W,...",
        help="only these simulated worlds (default: default,shifted; data/world.py), or none",
    )
    s.add_argument(
        "--object",
        default=None,
        metavar="OBJECT",
        help="the object trained and tested on (default: box), or all (scored on each)",
    )
    s.add_argument(
        "--recorded",
        action="append",
        metavar="NAME=REC[+REC...]",
        help="a world made by other code, one seed per use: the recordings read as one (a "
        "learner's and its test recording), trained on v0 and tested on v1-v4 as the others",
    )
    s.add_argument(
        "--recordings",
        action="append",
        metavar="WORLD=DIR",
        help="use the recordings of a mirror reproduce output of that world",
    )


def _run(args) -> dict:
    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.reports.cli.common import UsageError, names, on_engine, sweep_study_config

    config = sweep_study_config(args, tiny, LeversConfig)
    if args.object is not None:
        config = replace(config, base=replace(config.base, object=args.object))
    if args.worlds == "none":
        config = replace(config, worlds=())
    for flag, known, value in (
        ("--levers", LEVERS, args.levers),
        ("--worlds", WORLDS, None if args.worlds == "none" else args.worlds),
    ):
        if value is not None:
            config = replace(config, **{flag[2:]: names(flag, value, known)})
    recorded: dict[str, list[tuple[str, ...]]] = {}
    for item in args.recorded or []:
        world, _, paths = item.partition("=")
        folders = tuple(p for p in paths.split("+") if p)
        if not world or not folders or world in WORLDS:
            raise UsageError(f"--recorded takes NAME=REC[+REC...] with NAME not one of the "
                             f"simulated worlds ({', '.join(WORLDS)}), not {item!r}")  # fmt: skip
        for folder in folders:
            load_recording(folder, check_frames=False)  # refused here, before any work
        recorded.setdefault(world, []).append(folders)
    if not config.worlds and not recorded:
        raise UsageError("--worlds none leaves no world: give one with --recorded")
    recordings = {}
    for item in args.recordings or []:
        world, _, folder = item.partition("=")
        if world not in config.worlds or not folder:
            raise UsageError(f"--recordings takes WORLD=DIR with WORLD one of "
                             f"{', '.join(config.worlds)}, not {item!r}")  # fmt: skip
        if not OutLayout(folder).recordings.is_dir():
            raise UsageError(f"--recordings {item}: {folder} holds no recordings/ folder "
                             "(a mirror reproduce output)")  # fmt: skip
        recordings[world] = Path(folder)
    return on_engine(
        args, lambda engine: study_levers(args.out, config, engine, recordings, recorded)
    )


STUDY = Study(
    name="levers",
    help="levers of the mirror route on Exp IV's design, on each world, paired with "
    "the study's route (reports/studies/levers.py)",
    add_arguments=_add_arguments,
    run=_run,
    summary=lambda args, r: f"wrote {args.out}/report.md and results.json ({len(r['grid'])} fits)",
)
