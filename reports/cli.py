"""The `mirror` command line (see `shared/spec/cli.md`).

Human-readable output by default; `--json` prints one JSON object on stdout.
Progress goes to stderr. Exit 0 on success, 2 on bad input (one line naming
the file and the rule broken), 1 on anything else.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Callable

from mirror_neurons.data.recording import RecordingError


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


def cmd_simulate(args) -> None:
    from mirror_neurons.data.recording import load_recording, summarize
    from mirror_neurons.data.simulate import SimulationConfig, simulate

    if args.babble is None:
        args.babble = SimulationConfig.n_babble
    if args.trials < 1 or args.babble < 0 or args.frames < 2:
        raise UsageError("--trials must be >= 1, --babble >= 0 and --frames >= 2")
    if not 0.0 <= args.preshape_molding <= 1.0:
        raise UsageError(f"--preshape-molding must be in [0, 1], not {args.preshape_molding}")
    sphere = max(args.trials // 2, 1)
    config = SimulationConfig(
        trials=(("small_sphere", sphere), ("large_sphere", sphere), ("box", args.trials)),
        n_babble=args.babble,
        demo_frames=args.frames,
        babble_frames=max(args.frames + 5, 2),
        write_masks=not args.no_masks,
        self_both_grips=args.self_both_grips,
        preshape_molding=args.preshape_molding,
    )
    t0 = time.perf_counter()
    try:
        out = simulate(
            args.out, seed=args.seed, config=config, workers=args.workers, force=args.force
        )
    except FileExistsError as err:
        raise UsageError(str(err)) from None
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
            ("by_viewpoint", "by viewpoint"),
            ("by_camera", "by camera"),
        )
        for key, name in sections:
            counts = s[key]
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


def _widths(text: str) -> tuple[int, ...]:
    try:
        widths = tuple(int(w) for w in text.split(",") if w.strip())
    except ValueError:
        raise UsageError(f"--map-layers: {text!r} is not a list of widths like 64,32") from None
    if any(w < 1 for w in widths):
        raise UsageError(f"--map-layers: every width must be >= 1, not {text!r}")
    return widths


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
        raise UsageError(f"{path}: {err}") from None


def _load_model(path):
    from mirror_neurons.inference.store import ModelFileError, load_model

    try:
        return load_model(path)
    except ModelFileError as err:
        raise UsageError(str(err)) from None


def cmd_fit(args) -> None:
    import jax

    from mirror_neurons.data.features import SegmentationConfig
    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.inference.fit import FitConfig, fit
    from mirror_neurons.inference.store import save_model

    rec = load_recording(args.recording)
    n_pca = args.pca if args.pca is not None else 15
    with _bad_input(args.recording):
        config = FitConfig(
            features=args.features,
            n_pca=n_pca,
            viewpoints=_viewpoints(args.viewpoints),
            inference=args.inference,
            window=args.window or None,
            n_components=args.components,
            svi_steps=args.steps,
            n_draws=args.draws,
            nuts_warmup=args.warmup,
            nuts_chains=args.chains,
            shared_offset=args.shared_offset,
            map_layers=_widths(args.map_layers),
            heldout_components=not args.all_components,
            self_batch=args.self_batch or None,
            evidence="naive" if args.naive_bayes else "dependent",
            use_demo_glove=args.demo_glove,
            segmentation=SegmentationConfig(upright=args.upright, descriptors=args.descriptors),
            inclination=args.inclination,
            heteroscedastic=args.heteroscedastic,
            svi_starts=args.starts,
            lr_decay=args.lr_decay,
            affordance_concentration=args.affordance_concentration,
            learned_features=args.learned_features,
        )
        fitted = fit(rec, config, key=jax.random.PRNGKey(args.seed))
    try:
        save_model(fitted, args.out, force=args.force)
    except FileExistsError as err:
        raise UsageError(str(err)) from None
    payload = {
        "model": args.out,
        "labels": {"grasps": list(fitted.labels.grasps), "objects": list(fitted.labels.objects)},
        "diagnostics": fitted.diagnostics,
    }
    _emit(args, payload, _human_fit)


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
    if "map_train" in d:
        m = d["map_train"]
        lines.append(
            f"  visuo-motor map, training frames: RMSE {m['rmse_deg']:.1f} deg "
            f"(angle spread {m['angle_sd_deg']:.1f} deg)"
        )
        if "inclination_rmse_deg" in m:
            lines.append(
                f"    inclination: RMSE {m['inclination_rmse_deg']:.1f} deg "
                f"(spread {m['inclination_sd_deg']:.1f} deg)"
            )
    if "evidence" in d:
        e = d["evidence"]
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


def cmd_recognize(args) -> None:
    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.inference.evaluate import recognize_sequences

    fitted = _load_model(args.model)
    rec = load_recording(args.recording)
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
    from mirror_neurons.data.recording import load_recording
    from mirror_neurons.inference.evaluate import evaluate

    fitted = _load_model(args.model)
    rec = load_recording(args.recording)
    with _bad_input(args.recording):
        result = evaluate(fitted, rec, viewpoints=_viewpoints(args.viewpoints), progress=True)
    _emit(args, result, _human_evaluate)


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

    from mirror_neurons.reports.reproduce import TINY, ReproduceConfig, reproduce

    if args.repeats < 1:
        raise UsageError("--repeats must be >= 1")
    base = TINY if args.tiny else ReproduceConfig()
    config = replace(base, seeds=tuple(args.seed + k for k in range(args.repeats)))
    summary = reproduce(args.out, config)
    _emit(args, summary, lambda s: _human_reproduce(s, args.out))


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
    from mirror_neurons.reports.bench import run_benchmarks

    results, text = run_benchmarks(args)
    _emit(args, results, lambda _: text)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mirror", description=__doc__.splitlines()[0])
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
    s.add_argument("--no-masks", action="store_true", help="skip the ground-truth hand masks")
    s.add_argument(
        "--self-both-grips",
        action="store_true",
        help="the learner grips both ways people do: half its sequences tuck ring and little "
        "fingers away in a precision grip, half do not",
    )
    s.add_argument(
        "--preshape-molding",
        type=float,
        default=0.0,
        metavar="W",
        help="how far each reach's preshape moves toward its grasp's final posture, in [0, 1] "
        "(default 0: one preshape for both grasps)",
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
    s.add_argument("--features", choices=("motor", "visual"), default="motor")
    s.add_argument("--viewpoints", help="demonstration viewpoints to train on, e.g. v0,v1")
    s.add_argument("--inference", choices=("svi", "nuts", "classical"), default="svi")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--pca", type=int, default=None, help="PCA components (default 15)")
    s.add_argument("--window", type=int, default=8, help="last N frames per sequence (0: all)")
    s.add_argument("--components", type=int, default=5, help="most mixture components per cell")
    s.add_argument(
        "--all-components",
        action="store_true",
        help="keep --components as K (default: the K in 1..--components that best "
        "predicts held-out trials)",
    )
    s.add_argument(
        "--shared-offset",
        action="store_true",
        help="model a per-sequence offset of the map's error (experimental)",
    )
    s.add_argument(
        "--map-layers",
        default="",
        help="hidden widths of one shared map over all joints, e.g. 64,32 "
        "(default: the study's 15-5-1 network per joint)",
    )
    s.add_argument(
        "--starts",
        type=int,
        default=1,
        help="SVI from this many random starts at once, one chain each, their draws pooled "
        "(must divide --draws; default 1)",
    )
    s.add_argument(
        "--affordance-concentration",
        type=float,
        default=None,
        help="fix the Dirichlet concentration of each object's p(grasp | object) (default: "
        "learned from all objects at once under an Exponential(1) prior)",
    )
    s.add_argument(
        "--learned-features",
        action="store_true",
        help="the map reads features a convolutional network learned from self-observation "
        "(default: the study's PCA of the crop)",
    )
    s.add_argument(
        "--heteroscedastic",
        action="store_true",
        help="the map's noise depends on the frame, so that it says where it reads the hand "
        "badly (default: one noise per joint, the study's)",
    )
    s.add_argument(
        "--self-batch",
        type=int,
        default=2048,
        help="self-observation frames per SVI step, a random subsample (default 2048; 0: all)",
    )
    s.add_argument(
        "--demo-glove",
        action="store_true",
        help="condition on the demonstrators' glove where worn (default: their motor states "
        "are latent and reached through the map only, as recognition reaches them)",
    )
    s.add_argument(
        "--naive-bayes",
        action="store_true",
        help="count every frame and dimension as independent evidence (default: weigh "
        "a sequence's evidence by the dependence its training frames show)",
    )
    s.add_argument(
        "--upright",
        action="store_true",
        help="turn each hand crop so its long axis points up (default: the study's crop)",
    )
    s.add_argument(
        "--descriptors",
        action="store_true",
        help="append 17 shape descriptors of the skin mask to the crop before PCA",
    )
    s.add_argument(
        "--inclination",
        action="store_true",
        help="the motor state also holds the hand's inclination (motor-file columns "
        "distal_elevation, radial_elevation, palmar_elevation); default: the 15 flexion angles",
    )
    s.add_argument("--steps", type=int, default=3000, help="SVI steps")
    s.add_argument(
        "--lr-decay",
        type=float,
        default=1.0,
        help="SVI's step size decays exponentially to this fraction of itself by the last "
        "step (default 1: constant)",
    )
    s.add_argument(
        "--draws",
        type=int,
        default=200,
        help="posterior draws (in all for SVI, per chain for NUTS)",
    )
    s.add_argument("--warmup", type=int, default=500, help="NUTS warm-up steps")
    s.add_argument("--chains", type=int, default=4, help="NUTS chains")
    s.add_argument("--force", action="store_true", help="replace the model folder if it exists")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_fit)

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
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("contact-sheet", help="PNG of final grasp frames across viewpoints")
    s.add_argument("out")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_contact_sheet)

    s = sub.add_parser("bench", help="speed benchmarks, printed as ratios against peers")
    s.add_argument("--frames", type=int, default=3000, help="frames for the feature benchmark")
    s.add_argument("--skip-simulate", action="store_true", help="a small recording instead")
    s.add_argument("--skip-model", action="store_true", help="only the data benchmarks")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (RecordingError, UsageError) as err:
        print(f"mirror {args.command}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mirror {args.command}: interrupted", file=sys.stderr)
        return 1
    except Exception as err:  # noqa: BLE001 - the last line of defence prints, then exits 1
        print(f"mirror {args.command}: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
