"""`mirror fit`, `mirror presets`, `mirror recognize` and `mirror evaluate`:
a model fitted, listed, and used on recordings."""

from __future__ import annotations

from mirror_neurons.reports.cli.common import (
    UsageError,
    add_json,
    bad_input,
    emit,
    refuse_existing,
    viewpoints,
)


def _load_model(path):
    from mirror_neurons.inference.store import ModelFileError, load_model

    try:
        return load_model(path)
    except ModelFileError as err:
        raise UsageError(str(err)) from None


def fit_config(args):
    """The configuration `mirror fit`'s options name -> (FitConfig, origin),
    refused (exit 2) before any work when invalid."""
    from mirror_neurons.inference.presets import PresetError, parse_assignment, resolve

    name = args.preset
    overrides: dict = {}
    if args.features == "visual" and name is None:
        name = "study-visual"  # the contract's --features visual: the appearance route
    elif args.features is not None:
        overrides["features"] = args.features
    if args.viewpoints is not None:
        overrides["viewpoints"] = viewpoints(args.viewpoints)
    if args.inference is not None:
        overrides["inference"] = args.inference
    try:
        for text in args.set or ():
            key, value = parse_assignment(text)
            overrides[key] = value
        name = name or "best"
        return resolve(name, overrides)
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
    from mirror_neurons.inference.store import save_model

    config, origin = fit_config(args)
    refuse_existing(args.out, args.force)
    rec = load_recording(args.recording)
    with bad_input(args.recording):  # (the fit refuses what it cannot use before any work)
        fitted = fit(rec, config, key=jax.random.PRNGKey(args.seed), origin=origin)
    save_model(fitted, args.out, force=args.force)
    overrides = origin["overrides"]
    payload = {
        "model": args.out,
        "preset": origin["preset"],
        "overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()},
        "labels": {"grasps": list(fitted.labels.grasps), "objects": list(fitted.labels.objects)},
        "diagnostics": fitted.diagnostics,
    }
    emit(args, payload, _human_fit)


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


def cmd_presets(args) -> None:
    from mirror_neurons.inference.presets import DEFAULT, PRESETS

    payload = {
        "default": DEFAULT,
        "presets": {p.name: {"summary": p.summary, "doc": " ".join(p.doc.split())}
                    for p in PRESETS.values()},
    }  # fmt: skip
    width = max(map(len, PRESETS))
    emit(
        args,
        payload,
        lambda d: "\n".join(
            f"{n:<{width}}  {v['summary']}" + ("  (default)" if n == DEFAULT else "")
            for n, v in d["presets"].items()
        ),
    )


def _model_and_recording(args):
    """The model folder and the recording a command reads, both checked
    (exit 2 naming the file) before any work."""
    from mirror_neurons.data.recording import load_recording

    return _load_model(args.model), load_recording(args.recording)


def cmd_recognize(args) -> None:
    from mirror_neurons.inference.sequences import recognize_sequences

    fitted, rec = _model_and_recording(args)
    with bad_input(args.recording):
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
    emit(args, payload, _human_recognize)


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
    with bad_input(args.recording):
        result = evaluate(fitted, rec, viewpoints=viewpoints(args.viewpoints), progress=True)
    emit(args, dict(result), _human_evaluate)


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


def register(sub) -> None:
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
    add_json(s)
    s.set_defaults(func=cmd_fit)

    s = sub.add_parser("presets", help="list the named fit configurations")
    add_json(s)
    s.set_defaults(func=cmd_presets)

    s = sub.add_parser("recognize", help="posterior grasp probabilities of each sequence")
    s.add_argument("model")
    s.add_argument("recording")
    add_json(s)
    s.set_defaults(func=cmd_recognize)

    s = sub.add_parser("evaluate", help="score the model on labelled sequences")
    s.add_argument("model")
    s.add_argument("recording")
    s.add_argument("--viewpoints", help="only these viewpoints, e.g. v1,v2")
    add_json(s)
    s.set_defaults(func=cmd_evaluate)
