"""The `mirror` command line (reference: `reports/CLI.md`, generated from
this parser). Longer than 400 lines: one parser and one thin handler per
command, whose options are documented where they are declared.

Human-readable output by default; `--json` prints one JSON object on stdout.
Progress goes to stderr. Exit 0 on success, 2 on bad input (one line naming
the file and the rule broken), 1 on anything else.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from mirror_neurons.data.reach import REACHES
from mirror_neurons.data.recording import RecordingError
from mirror_neurons.data.validate import SettingError
from mirror_neurons.data.world import WORLDS


class UsageError(ValueError):
    """Bad input from the user (exit 2)."""


def _emit(args, payload: dict, human: Callable[[dict], str]) -> None:
    if getattr(args, "json", False):
        json.dump(payload, sys.stdout, indent=1, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print(human(payload))


def _table(counts: dict, title: str) -> str:
    lines = [f"  {title}:"]
    for k, v in counts.items():
        lines.append(f"    {k or '(none)':<28} {v:>6}")
    return "\n".join(lines)


def _spelled_as_flags(make, *args, **settings):
    """`make(*args, **settings)`, a refused setting (`SettingError`) named as
    its flag (`anticipation` -> `--anticipation`)."""
    try:
        return make(*args, **settings)
    except SettingError as err:
        raise UsageError(err.spelled(lambda name: "--" + name.replace("_", "-"))) from None


def cmd_simulate(args) -> None:
    from mirror_neurons.data.recording import load_recording, summarize
    from mirror_neurons.data.simulate import SimulationConfig, simulate

    if args.babble is None:
        args.babble = SimulationConfig.n_babble
    for flag, value, least in (("--trials", args.trials, 1), ("--babble", args.babble, 0),
                               ("--frames", args.frames, 2)):  # fmt: skip
        if value < least:
            raise UsageError(f"{flag} must be >= {least}, not {value}")
    sphere = max(args.trials // 2, 1)
    config = _spelled_as_flags(
        SimulationConfig.world,
        args.world,
        trials=(("small_sphere", sphere), ("large_sphere", sphere), ("box", args.trials)),
        n_babble=args.babble,
        demo_frames=args.frames,
        babble_frames=max(args.frames + 5, 2),
        write_masks=args.masks,
        self_both_grips=args.self_both_grips,
        reach=args.reach,
        anticipation=args.anticipation,
        preshape_molding=args.preshape_molding,
        object_occludes=not args.object_behind,
    )
    _refuse_existing(args.out, args.force)
    t0 = time.perf_counter()
    out = simulate(args.out, seed=args.seed, config=config, workers=args.workers, force=args.force)
    elapsed = time.perf_counter() - t0
    summary = summarize(load_recording(out, check_frames=True))
    summary.update(seconds=round(elapsed, 2), seed=args.seed, truth=str(out / "truth"))
    _emit(args, summary, _human_summary(f"simulated {out} in {elapsed:.1f} s (seed {args.seed})"))


def _human_summary(title: str) -> Callable[[dict], str]:
    def fmt(s: dict) -> str:
        parts = [
            title,
            f"  sequences {s['n_sequences']}, frames {s['n_frames']}, "
            f"with glove {s['with_motor']}, without {s['without_motor']}",
        ]
        sections = (
            ("by_role", "by role"),
            ("by_grasp_object", "demonstrations"),
            ("own_by_grasp_object", "the learner's own grasps"),
            ("by_viewpoint", "by viewpoint"),
            ("by_camera", "by camera"),
        )
        for key, name in sections:
            counts = s[key]
            if not counts and key == "own_by_grasp_object":
                continue  # a recording of format 1, or without them
            if key == "by_viewpoint" and len(counts) > 12:
                # Self-observation comes from many one-off viewpoints: fold them.
                common = {k: v for k, v in counts.items() if v > 2}
                rest = [v for v in counts.values() if v <= 2]
                counts = common | {f"{len(rest)} other viewpoints": sum(rest)}
            parts.append(_table(counts, name))
        return "\n".join(parts)

    return fmt


def cmd_inspect(args) -> None:
    from mirror_neurons.data.recording import load_recording, summarize

    summary = summarize(load_recording(args.recording))
    summary["valid"] = True
    _emit(args, summary, _human_summary(f"{args.recording}: valid recording (format version 1)"))


def _viewpoints(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    vps = tuple(v.strip() for v in text.split(",") if v.strip())
    if not vps:
        raise UsageError("--viewpoints needs at least one viewpoint id, e.g. v0,v1")
    return vps


@contextlib.contextmanager
def _bad_input(path: str):
    """A ValueError raised about a recording's content is bad input (exit 2)."""
    try:
        yield
    except ValueError as err:
        if isinstance(err, (RecordingError, UsageError)):
            raise
        msg = str(err)
        raise UsageError(msg if msg.startswith(f"{path}:") else f"{path}: {msg}") from None


def _load_model(path):
    from mirror_neurons.inference.store import ModelFileError, load_model

    try:
        return load_model(path)
    except ModelFileError as err:
        raise UsageError(str(err)) from None


def fit_config(args):
    """The preset and overrides `mirror fit`'s options name -> (name, overrides,
    FitConfig), refused (exit 2) before any work when invalid."""
    from mirror_neurons.inference.presets import PresetError, configure, parse_assignment

    name = args.preset
    overrides: dict = {}
    if args.features == "visual" and name is None:
        name = "study-visual"  # the contract's --features visual: the appearance route
    elif args.features is not None:
        overrides["features"] = args.features
    if args.viewpoints is not None:
        overrides["viewpoints"] = _viewpoints(args.viewpoints)
    if args.inference is not None:
        overrides["inference"] = args.inference
    try:
        for text in args.set or ():
            key, value = parse_assignment(text)
            overrides[key] = value
        name = name or "best"
        return name, overrides, configure(name, overrides)
    except PresetError as err:
        raise UsageError(str(err)) from None
    except ValueError as err:
        raise UsageError(f"preset {name!r} with {_spell(overrides)}: {err}") from None


def _spell(overrides: dict) -> str:
    """Overrides as the command line spells them."""
    if not overrides:
        return "no --set"
    return " ".join(f"--set {k}={_value(v)}" for k, v in overrides.items())


def _value(v) -> str:
    if isinstance(v, tuple):
        return ",".join(map(_value, v))
    return str(v).lower() if isinstance(v, bool) or v is None else str(v)


def cmd_fit(args) -> None:
    import jax

    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.inference.fit import fit
    from mirror_neurons.inference.prepare import check_inputs
    from mirror_neurons.inference.store import save_model

    name, overrides, config = fit_config(args)
    _refuse_existing(args.out, args.force)
    rec = load_recording(args.recording)
    with _bad_input(args.recording):
        check_inputs(rec, config, progress=False)  # refused here, before any work
        fitted = fit(rec, key=jax.random.PRNGKey(args.seed), preset=name, overrides=overrides)
    save_model(fitted, args.out, force=args.force)
    payload = {
        "model": args.out,
        "preset": name,
        "overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()},
        "labels": {"grasps": list(fitted.labels.grasps), "objects": list(fitted.labels.objects)},
        "diagnostics": fitted.diagnostics,
    }
    _emit(args, payload, _human_fit)


def cmd_presets(args) -> None:
    from mirror_neurons.inference.presets import DEFAULT, PRESETS

    payload = {
        "default": DEFAULT,
        "presets": {p.name: {"summary": p.summary, "doc": " ".join(p.doc.split())}
                    for p in PRESETS.values()},
    }  # fmt: skip
    width = max(map(len, PRESETS))
    _emit(
        args,
        payload,
        lambda d: "\n".join(
            f"{n:<{width}}  {v['summary']}" + ("  (default)" if n == DEFAULT else "")
            for n, v in d["presets"].items()
        ),
    )


def _human_fit(p: dict) -> str:
    d = p["diagnostics"]
    lines = [f"wrote {p['model']} ({d['inference']}, {d['seconds']:.1f} s)"]
    conc = d.get("affordance_concentration")
    how = ""
    if conc and conc["learned"]:
        lo, hi = conc["interval_94"]
        how = f"; concentration learned: {conc['mean']:.2f} ({lo:.2f}-{hi:.2f})"
    lines.append(f"  affordance prior p(grasp | object), posterior mean{how}:")
    for obj, row in d["pi_mean"].items():
        lines.append(f"    {obj:<14} " + "  ".join(f"{g} {v:.3f}" for g, v in row.items()))
    lines.append("  modes per mixture (median over draws, weight >= 0.05):")
    for cell, n in d["modes"].items():
        lines.append(f"    {cell:<24} {n:g}")
    m = d.get("map_train", {})
    readings = (
        ("visuo-motor map, training frames:", "rmse_deg", "angle_sd_deg"),
        ("  inclination:", "inclination_rmse_deg", "inclination_sd_deg"),
    )
    for label, rmse, spread in readings:
        if rmse in m:
            lines.append(f"  {label} RMSE {m[rmse]:.1f} deg (spread {m[spread]:.1f} deg)")
    if e := d.get("evidence"):
        lines.append(
            f"  frame evidence: within-sequence correlation {e['frame_correlation']:.2f}, "
            f"{e['effective_dims']:.1f} of {e['dims']} effective dimensions"
        )
    if "rhat_max" in d:
        worst = max(d["rhat_max"].values())
        lines.append(
            f"  R-hat max {worst:.3f}, divergences {d.get('divergences', 0)}, "
            f"min bulk ESS {min(d['ess_bulk_min'].values()):.0f}"
        )
    if "loss_per_frame_by_start" in d:
        each = ", ".join(f"{x:.3f}" for x in d["loss_per_frame_by_start"])
        lines.append(f"  final loss per frame {d['loss_per_frame']:.3f} (by start: {each})")
    elif "loss_per_frame" in d:
        lines.append(f"  final loss per frame {d['loss_per_frame']:.3f}")
    return "\n".join(lines)


def _refuse_existing(out: str, force: bool) -> None:
    """An output folder that exists is refused before any work, unless --force."""
    if Path(out).exists() and not force:
        raise UsageError(f"{out}: already exists (give --force to replace it)")


def _model_and_recording(args):
    """The model folder and the recording a command reads, both checked
    (exit 2 naming the file) before any work."""
    from mirror_neurons.data.recording import load_recording

    return _load_model(args.model), load_recording(args.recording)


def cmd_recognize(args) -> None:
    from mirror_neurons.inference.evaluate import recognize_sequences

    fitted, rec = _model_and_recording(args)
    with _bad_input(args.recording):
        result = recognize_sequences(fitted, list(rec.sequences), progress=True)
    grasps = fitted.labels.grasps
    rows = []
    for i, s in enumerate(rec.sequences):
        rows.append(
            {
                "sequence": s.sequence,
                "decision": grasps[result.decision[i]],
                "uncertain": bool(result.uncertain[i]),
                "probability": {
                    g: {
                        "mean": float(result.mean[i, k]),
                        "lower": float(result.lower[i, k]),
                        "upper": float(result.upper[i, k]),
                    }
                    for k, g in enumerate(grasps)
                },
            }
        )
    payload = {
        "model": args.model,
        "recording": args.recording,
        "interval": 0.94,
        "grasps": list(grasps),
        "sequences": rows,
    }
    _emit(args, payload, _human_recognize)


def _human_recognize(p: dict) -> str:
    lines = [
        f"{'sequence':<40} {'decision':<10} "
        + " ".join(f"p({g}) [94% interval]".ljust(28) for g in p["grasps"])
    ]
    for r in p["sequences"]:
        cells = " ".join(
            f"{r['probability'][g]['mean']:.3f} [{r['probability'][g]['lower']:.3f},"
            f" {r['probability'][g]['upper']:.3f}]".ljust(28)
            for g in p["grasps"]
        )
        flag = " (uncertain)" if r["uncertain"] else ""
        lines.append(f"{r['sequence']:<40} {r['decision']:<10} {cells}{flag}")
    return "\n".join(lines)


def cmd_evaluate(args) -> None:
    from mirror_neurons.inference.evaluate import evaluate

    fitted, rec = _model_and_recording(args)
    with _bad_input(args.recording):
        result = evaluate(fitted, rec, viewpoints=_viewpoints(args.viewpoints), progress=True)
    _emit(args, dict(result), _human_evaluate)


def _human_evaluate(r: dict) -> str:
    lines = [
        f"accuracy {r['accuracy']:.3f} on {r['n_sequences']} sequences "
        f"({r['uncertain']} uncertain); Brier {r['brier']:.3f}, log loss {r['log_loss']:.3f}, "
        f"ECE {r['ece']:.3f}"
    ]
    calibrated = r["ece_calibrated"]
    lines.append(
        f"  a calibrated model's ECE on as many sequences: {calibrated['mean']:.3f} "
        f"(95 % of the time up to {calibrated['p95']:.3f})"
    )
    sure = r["sure"]
    if sure["n_sequences"]:
        lines.append(
            f"  sure of {sure['n_sequences']} decisions, right on {sure['accuracy']:.3f} of them"
        )
    lines.append("  confusion (rows truth, columns decision): " + ", ".join(r["grasps"]))
    for g, row in zip(r["grasps"], r["confusion"], strict=True):
        lines.append(f"    {g:<12} " + " ".join(f"{x:5d}" for x in row))
    if r.get("map_error"):
        me = r["map_error"]
        lines.append(
            f"  visuo-motor map RMSE {me['rmse_deg']:.1f} deg; by viewpoint: "
            + ", ".join(f"{k} {v:.1f}" for k, v in me["per_viewpoint"].items())
        )
        if "inclination_rmse_deg" in me:
            lines.append(f"  inclination RMSE {me['inclination_rmse_deg']:.1f} deg")
        bias = me.get("bias", {})
        if bias.get("mean_length_deg") is not None:
            apart = bias.get("between_grasps_true_deg")
            lines.append(
                f"  map bias over the last {bias['last_frames']} frames: "
                f"{bias['mean_length_deg']:.1f} deg long on average by viewpoint and grasp"
                + (f" (the grasps' true angles {apart:.1f} deg apart)" if apart else "")
            )
    for key in ("per_viewpoint", "per_object"):
        lines.append(
            f"  {key.replace('_', ' ')}: "
            + ", ".join(
                f"{k} {v['accuracy']:.3f} (n={v['n_sequences']})" for k, v in r[key].items()
            )
        )
    return "\n".join(lines)


def cmd_reproduce(args) -> None:
    from dataclasses import replace

    from mirror_neurons.reports.engine import EngineError, EngineSettings
    from mirror_neurons.reports.experiments import TINY, ReproduceConfig
    from mirror_neurons.reports.reproduce import reproduce

    if args.repeats < 1:
        raise UsageError("--repeats must be >= 1")
    base = TINY if args.tiny else ReproduceConfig()
    config = replace(
        base,
        seeds=tuple(args.seed + k for k in range(args.repeats)),
        simulation=replace(base.simulation, reach=args.reach, **WORLDS[args.world]),
    )
    try:  # the engine's rules, its settings spelled as this command's flags
        engine = EngineSettings(workers=args.workers, scheduler=args.scheduler, cache=args.cache)
        summary = reproduce(args.out, config, engine)
    except EngineError as err:
        raise UsageError(err.spelled(lambda name: f"--{name}")) from None
    _emit(args, summary, lambda s: _human_reproduce(s, args.out))


def _study_seeds(args) -> tuple[int, ...]:
    """A study's seeds, `--seeds K` from `--seed S`."""
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, not {args.seeds}")
    return tuple(range(args.seed, args.seed + args.seeds))


def _names(flag: str, value: str, known) -> tuple[str, ...]:
    """The comma-separated names of `flag`, each one of `known`."""
    names = tuple(n.strip() for n in value.split(","))
    if not names or any(n not in known for n in names):
        raise UsageError(f"{flag} must name some of {', '.join(known)}, not {value!r}")
    return names


def _on_engine(args, run):
    """`run(engine)` on the engine the flags name; its rules spelled as the flags."""
    from mirror_neurons.reports.engine import EngineError, EngineSettings

    try:
        engine = EngineSettings(workers=args.workers, scheduler=args.scheduler, cache=args.cache)
        return run(engine)
    except EngineError as err:
        raise UsageError(err.spelled(lambda name: f"--{name}")) from None


def cmd_study_conditions(args) -> None:
    from dataclasses import replace

    from mirror_neurons.reports.conditions import ConditionsConfig, study_conditions, tiny

    seeds = _study_seeds(args)
    config = tiny(seeds) if args.tiny else ConditionsConfig()
    config = replace(config, base=replace(config.base, seeds=seeds))
    if args.experiments is not None:
        known = {e.name: e for e in config.experiments}
        names = _names("--experiments", args.experiments, known)
        config = replace(config, experiments=tuple(known[n] for n in names))

    def run(engine):
        try:
            return study_conditions(args.out, config, engine, kept_only=args.kept)
        except FileNotFoundError as err:  # --kept on a folder that holds nothing of the map
            raise UsageError(f"--kept: {err}") from None

    results = _on_engine(args, run)
    _emit(args, results, lambda r: f"wrote {args.out}/report.md, results.json and figures/ "
                                   f"({len(r['grid'])} fits)")  # fmt: skip


def cmd_study_levers(args) -> None:
    from dataclasses import replace

    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.reports.levers import LEVERS, LeversConfig, study_levers, tiny

    seeds = _study_seeds(args)
    config = tiny(seeds) if args.tiny else LeversConfig()
    config = replace(config, base=replace(config.base, seeds=seeds))
    if args.object is not None:
        config = replace(config, base=replace(config.base, object=args.object))
    if args.worlds == "none":
        config = replace(config, worlds=())
    for flag, known, value in (
        ("--levers", LEVERS, args.levers),
        ("--worlds", WORLDS, None if args.worlds == "none" else args.worlds),
    ):
        if value is not None:
            config = replace(config, **{flag[2:]: _names(flag, value, known)})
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
        if not (Path(folder) / "recordings").is_dir():
            raise UsageError(f"--recordings {item}: {folder} holds no recordings/ folder "
                             "(a mirror reproduce output)")  # fmt: skip
        recordings[world] = Path(folder)
    results = _on_engine(
        args, lambda engine: study_levers(args.out, config, engine, recordings, recorded)
    )
    _emit(args, results, lambda r: f"wrote {args.out}/report.md and results.json "
                                   f"({len(r['grid'])} fits)")  # fmt: skip


def cmd_study_map(args) -> None:
    from mirror_neurons.reports.map_study import MapStudyConfig, pca_only, study_map, tiny

    config = tiny() if args.tiny else MapStudyConfig()
    config = pca_only(config) if args.pca_only else config
    recordings = [tuple(r.split("+")) if "+" in r else r for r in args.recordings]
    results = study_map(args.out, recordings, config, seed=args.seed)
    s = results["summary"]["pca"]

    def line(r: dict) -> str:
        return (f"wrote {args.out}/report.md, results.json and figures/ ({len(args.recordings)} "
                f"recordings); cross-view classifier on the map's readings "
                f"{s['cross_view_readings']['mean']:.3f}, on the true angles "
                f"{s['cross_view_glove']['mean']:.3f}")  # fmt: skip

    _emit(args, results, line)


def _human_reproduce(s: dict, out: str) -> str:
    lines = [
        f"wrote {out}/report.md, {out}/results.json and {out}/figures/",
        f"{'':6} {'train':>7} {'test':>13} {'study':>6}",
    ]
    for name, e in s["experiments"].items():
        lines.append(
            f"Exp {name:<3} {e['train_accuracy']:7.3f} {e['test_accuracy']:7.3f} ± "
            f"{e['test_accuracy_sd']:.3f} {e['study']['test_accuracy']:6.2f}"
        )
    return "\n".join(lines)


def cmd_contact_sheet(args) -> None:
    from mirror_neurons.reports.contact_sheet import write_contact_sheet

    path = write_contact_sheet(args.out, seed=args.seed)
    _emit(args, {"contact_sheet": str(path)}, lambda p: f"wrote {p['contact_sheet']}")


def cmd_bench(args) -> None:
    from mirror_neurons.reports.bench import MissingPeer, run_benchmarks

    try:
        results, text = run_benchmarks(args)
    except MissingPeer as err:
        raise UsageError(str(err)) from None
    _emit(args, results, lambda _: text)


def _sweep_study_arguments(s, seeds_help: str) -> None:
    """What every study run on the engine takes: its folder, seeds, the tiny
    configuration, the engine and --json."""
    s.add_argument("--out", required=True, help="folder to write (a run there is resumed)")
    s.add_argument("--seeds", type=int, default=5, metavar="K", help=seeds_help)
    s.add_argument("--seed", type=int, default=0, help="first seed")
    s.add_argument("--tiny", action="store_true", help="a tiny configuration (for tests)")
    add_engine_arguments(s)
    s.add_argument("--json", action="store_true")


def add_engine_arguments(s) -> None:
    """A sweep's engine (reports.engine): where its tasks run."""
    s.add_argument("--workers", type=int, default=None,
                   help="worker processes of the embedded Dask cluster (default: one per core; "
                        "0: in this process)")  # fmt: skip
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, tcp://HOST:PORT (default: $MIRROR_SCHEDULER; "
                        "without it the cluster is embedded)")  # fmt: skip
    s.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="JAX's compilation cache (default: ~/.cache/mirror-neurons/jax)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mirror", description="The mirror command line.")
    p.add_argument(
        "--traceback",
        action="store_true",
        help="on an internal error (exit 1), print its traceback too (default: one line; "
        "also MIRROR_TRACEBACK=1)",
    )
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="write a synthetic recording with known ground truth")
    s.add_argument("out")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument(
        "--trials",
        type=int,
        default=12,
        help="box trials per viewpoint (spheres get half); default 12",
    )
    s.add_argument(
        "--babble", type=int, default=None, help="self-observation sequences (default 480)"
    )
    s.add_argument("--frames", type=int, default=15, help="frames per demonstration")
    s.add_argument("--workers", type=int, default=None)
    s.add_argument(
        "--masks",
        action="store_true",
        help="also write the renderer's hand mask of every frame (truth/masks/)",
    )
    # The default since masks are written only when asked; kept for scripts.
    s.add_argument("--no-masks", action="store_true", help=argparse.SUPPRESS)
    s.add_argument(
        "--self-both-grips",
        action="store_true",
        help="the learner grips both ways people do: half its sequences tuck ring and little "
        "fingers away in a precision grip, half do not",
    )
    s.add_argument(
        "--world",
        choices=tuple(WORLDS),
        default="default",
        help="the world's cameras, people and room: default, or shifted (another lab's: a "
        "training viewpoint behind the shoulder, cameras at several heights, farther, another "
        "lens and image size, another population and light; data/world.py WORLDS)",
    )
    s.add_argument(
        "--reach",
        choices=REACHES,
        default="human",
        help="how hands reach and close: human (default), calibrated on measurements of "
        "people's reaches, or late-closure (simulator versions before 4: one preshape, the "
        "grasp formed in the closing frames)",
    )
    s.add_argument(
        "--anticipation",
        type=float,
        default=1.0,
        metavar="A",
        help="how early a human reach shows its grasp: 1 (default) the measured curve, 0 none "
        "before contact, up to 3 (earlier than people)",
    )
    s.add_argument(
        "--preshape-molding",
        type=float,
        default=0.0,
        metavar="W",
        help="late-closure only: how far each reach's preshape moves toward its grasp's final "
        "posture, in [0, 1] (default 0: one preshape for both grasps)",
    )
    s.add_argument(
        "--object-behind",
        action="store_true",
        help="diagnostic: draw the object behind the hand, so it never hides the fingers",
    )
    s.add_argument("--force", action="store_true", help="replace OUT if it exists")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("inspect", help="validate a recording and show what it holds")
    s.add_argument("recording")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_inspect)

    s = sub.add_parser("fit", help="fit the joint model to a recording")
    s.add_argument("recording")
    s.add_argument("--out", required=True, help="model folder to write")
    s.add_argument(
        "--preset",
        default=None,
        help="a named configuration (mirror presets lists them; default: best)",
    )
    s.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override one setting of the preset, e.g. --set svi_steps=9000 "
        "--set map_layers=64,32 (repeatable)",
    )
    s.add_argument(
        "--features",
        choices=("motor", "visual"),
        default=None,
        help="the route; visual without --preset is the preset study-visual",
    )
    s.add_argument("--viewpoints", help="demonstration viewpoints to train on, e.g. v0,v1")
    s.add_argument("--inference", choices=("svi", "nuts", "classical"), default=None)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--force", action="store_true", help="replace the model folder if it exists")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_fit)

    s = sub.add_parser("presets", help="list the named fit configurations")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_presets)

    s = sub.add_parser("recognize", help="posterior grasp probabilities of each sequence")
    s.add_argument("model")
    s.add_argument("recording")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_recognize)

    s = sub.add_parser("evaluate", help="score the model on labelled sequences")
    s.add_argument("model")
    s.add_argument("recording")
    s.add_argument("--viewpoints", help="only these viewpoints, e.g. v1,v2")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_evaluate)

    s = sub.add_parser("reproduce", help="the study's four experiments end to end, with a report")
    s.add_argument("--out", default="out/reproduce")
    s.add_argument("--seed", type=int, default=0, help="first seed")
    s.add_argument("--repeats", type=int, default=5, help="seeds to repeat over (K)")
    s.add_argument("--tiny", action="store_true", help="a tiny configuration (for tests)")
    s.add_argument(
        "--reach",
        choices=REACHES,
        default="human",
        help="the world's reach (see mirror simulate --reach); default human",
    )
    s.add_argument(
        "--world",
        choices=tuple(WORLDS),
        default="default",
        help="the world's cameras, people and room (see mirror simulate --world); default default",
    )
    add_engine_arguments(s)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("study", help="the studies beyond Table 2")
    studies = s.add_subparsers(dest="study", required=True, metavar="STUDY")
    s = studies.add_parser(
        "conditions",
        help="Exp II, Exp IV and best across the reach's anticipation and occlusion "
        "(reports/conditions.py)",
    )
    _sweep_study_arguments(s, "seeds per condition")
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
    s.set_defaults(func=cmd_study_conditions)

    s = studies.add_parser(
        "levers",
        help="levers of the mirror route on Exp IV's design, on each world, paired with "
        "the study's route (reports/levers.py)",
    )
    _sweep_study_arguments(s, "seeds per world")
    s.add_argument(
        "--levers",
        default=None,
        metavar="L,...",
        help="only these levers (default: all but those on the best preset; see reports/levers.py)",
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
    s.set_defaults(func=cmd_study_levers)

    s = studies.add_parser(
        "map",
        help="what the visuo-motor map carries to new viewpoints: bias, separation, "
        "the cross-view classifier, an oracle, learning curves (reports/map_study.py)",
    )
    s.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING",
        help="one per seed or world; REC+REC reads recordings as one (a learner's and its test)",
    )
    s.add_argument(
        "--out", required=True, help="folder to write (a recording studied there is read back)"
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the maps' and encoders' keys")
    s.add_argument(
        "--pca-only",
        action="store_true",
        help="the study's features alone: no encoder trained, no learned route",
    )
    s.add_argument("--tiny", action="store_true", help="a tiny configuration (for tests)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_study_map)

    s = sub.add_parser("contact-sheet", help="PNG of final grasp frames across viewpoints")
    s.add_argument("out")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_contact_sheet)

    s = sub.add_parser("bench", help="speed benchmarks, printed as ratios against peers")
    s.add_argument("--frames", type=int, default=3000, help="frames for the feature benchmark")
    s.add_argument("--skip-simulate", action="store_true", help="a small recording instead")
    s.add_argument(
        "--recording",
        default=None,
        metavar="DIR",
        help="benchmark on this recording (no simulation timed)",
    )
    s.add_argument("--skip-model", action="store_true", help="only the data benchmarks")
    s.add_argument(
        "--sweep",
        action="store_true",
        help="only the sweep: reproduce from nothing in-process against the cluster",
    )
    s.add_argument("--tiny", action="store_true", help="with --sweep: the tiny reproduce")
    s.add_argument(
        "--unpinned",
        action="store_true",
        help="with --sweep: also the cluster with its workers not pinned to cores",
    )
    s.add_argument(
        "--warm",
        action="store_true",
        help="with --sweep: also a second run on the cluster, its compilation cache kept",
    )
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    command = " ".join(filter(None, (args.command, getattr(args, "study", None))))
    try:
        args.func(args)
    except (RecordingError, UsageError) as err:
        print(f"mirror {command}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mirror {command}: interrupted", file=sys.stderr)
        return 1
    except Exception as err:  # noqa: BLE001 - the last line of defence prints, then exits 1
        if args.traceback or os.environ.get("MIRROR_TRACEBACK") == "1":
            traceback.print_exc(file=sys.stderr)
        print(f"mirror {command}: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
