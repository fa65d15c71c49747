"""The map study's summary over recordings (`map_study_summary`), its
report (`report`) and its figures (`write_figures`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mirror_neurons.inference.map_diagnostics import BIAS_LAST

#: A curve's point: what it varies (labels) and what it scores.
CURVE_LABELS = ("fraction", "sequences", "channels", "hidden")
CURVE_SCORES = ("rmse_new_deg", "bias_new_mean_length_deg", "cross_view_readings")


def _stats(values) -> dict | None:
    x = np.array([v for v in values if v is not None], float)
    if not len(x):
        return None
    return {"mean": float(x.mean()), "sd": float(x.std(ddof=1)) if len(x) > 1 else 0.0,
            "values": x.tolist()}  # fmt: skip


def _get(d, *path):
    for k in path:
        if d is None:
            return None
        d = d[k] if isinstance(k, int) else d.get(k)
    return d


#: The summary's rows: a name and where each recording's value lives.
SUMMARY = {
    "rmse_training_view_deg": ("rmse_deg", "training_view"),
    "rmse_new_views_deg": ("rmse_deg", "new_views"),
    "bias_new_mean_length_deg": ("bias_new_mean_length_deg",),
    "between_grasps_true_deg": ("bias", "between_grasps_true_deg"),
    "cross_view_readings": ("cross_view", "readings", "accuracy"),
    "cross_view_glove": ("cross_view", "glove", "accuracy"),
    "training_view_readings": ("cross_view", "training_view_readings", "accuracy"),
    "own_glove_classes": ("cross_view", "own_glove", "accuracy"),
    "own_reading_classes": ("cross_view", "own_readings", "accuracy"),
}


def map_study_summary(per: list[dict]) -> dict:
    """Mean and spread over recordings of each route's headline numbers,
    the separations, the oracle's and the curves'."""
    out: dict = {"n_recordings": len(per)}
    for route in [r for r in ("pca", "learned") if all(r in p["routes"] for p in per)]:
        rs = [p["routes"][route] for p in per]
        s = {name: _stats(_get(r, *path) for r in rs) for name, path in SUMMARY.items()}
        views = sorted({w for r in rs for w in r["separation"]})
        s["separation"] = {w: {k: _stats(_get(r, "separation", w, k) for r in rs)
                               for k in ("readings", "glove")} for w in views}  # fmt: skip
        if "oracle" in rs[0]:
            s["oracle"] = {which: {name: _stats(_get(r, "oracle", which, *path) for r in rs)
                                   for name in ("rmse_new_views_deg", "bias_new_mean_length_deg",
                                                "cross_view_readings")
                                   for path in [SUMMARY[name]]}
                           for which in ("plain", "oracle")}  # fmt: skip
        out[route] = s
    for curve in ("curve", "encoders"):
        out[curve] = []
        for pts in zip(*[p[curve] for p in per], strict=True):
            point = {k: v for k, v in pts[0].items() if k in CURVE_LABELS}
            point |= {k: _stats(q[k] for q in pts) for k in CURVE_SCORES}
            out[curve].append(point)
    return out


def _fmt(s: dict | None, digits: int = 2) -> str:
    if not s:
        return "–"
    return f"{s['mean']:.{digits}f} ± {s['sd']:.{digits}f}"


def report(results: dict) -> str:
    """The map study's report section (markdown)."""
    s = results["summary"]
    n = s["n_recordings"]
    tv = results["config"]["training_view"]
    lines = [
        "## The map study",
        "",
        f"The study's map (15-5-1 tanh per joint, the study's backprop) trained on Exp IV's data "
        f"(all self-observation and viewpoint {tv}'s demonstrations with their glove), read on "
        f"every demonstration; the new viewpoints are all but {tv}; mean ± sd over {n} "
        "recordings. Bias: the mean signed error of a "
        f"(viewpoint, grasp) over the last {BIAS_LAST} frames, its length averaged over the new "
        "viewpoints' cells, beside the true angles' between-grasp distance. Classifier: the plain "
        "rule (nearest class mean, pooled spread) on sequence readings of the object with both "
        "grasps. (`reports/studies/map_study.py`)",
        "",
        f"| | study's {results['config']['n_pca']} PCA | learned features |",
        "|---|---|---|",
    ]
    names = {
        "rmse_training_view_deg": f"map RMSE on {tv} (deg)",
        "rmse_new_views_deg": "map RMSE on new viewpoints (deg)",
        "bias_new_mean_length_deg": "bias on new viewpoints, length (deg)",
        "between_grasps_true_deg": "between-grasp distance of the true angles (deg)",
        "training_view_readings": f"classes from {tv}'s readings, scored on {tv}'s",
        "cross_view_readings": f"classes from {tv}'s readings, scored on new viewpoints' readings",
        "cross_view_glove": f"the same on the true angles ({tv}'s glove -> new viewpoints' glove)",
        "own_glove_classes": "classes from the learner's own grasps' glove "
        "-> new viewpoints' readings",
        "own_reading_classes": "classes from the map's readings of the learner's own grasps "
        "(new viewpoints)",
    }
    learned = s.get("learned", {})
    for key, label in names.items():
        digits = 1 if key.endswith("_deg") else 2
        lines.append(
            f"| {label} | {_fmt(s['pca'][key], digits)} | {_fmt(learned.get(key), digits)} |"
        )
    lines += [
        "",
        "Separation (d' of the two grasps' mean readings, pooled within-grasp sd), by viewpoint:",
        "",
        "| viewpoint | readings, 15 PCA | true angles | readings, learned |",
        "|---|---|---|---|",
    ]
    for w, d in s["pca"]["separation"].items():
        other = learned.get("separation", {}).get(w, {}).get("readings")
        lines.append(
            f"| {w} | {_fmt(d['readings'], 1)} | {_fmt(d['glove'], 1)} | {_fmt(other, 1)} |"
        )
    o = s["pca"].get("oracle")
    if o:
        lines += [
            "",
            "The oracle (15 PCA): the map trained also on the glove of the even trials of "
            "the new viewpoints, scored on their odd trials beside the plain map on the same "
            "trials:",
            "",
            "| map | RMSE (deg) | bias length (deg) | cross-view classifier |",
            "|---|---|---|---|",
        ]
        for which in ("plain", "oracle"):
            lines.append(
                f"| {which} | {_fmt(o[which]['rmse_new_views_deg'], 1)} | "
                f"{_fmt(o[which]['bias_new_mean_length_deg'], 1)} | "
                f"{_fmt(o[which]['cross_view_readings'])} |"
            )
    lines += [
        "",
        "Learning curves (figures/map_curves.png):",
        "",
        "| self-observation (share, sequences) | RMSE new (deg) | bias length (deg) "
        "| cross-view classifier |",
        "|---|---|---|---|",
    ]
    for p in s["curve"]:
        lines.append(
            f"| {p['fraction']:g} ({p['sequences']}) | {_fmt(p['rmse_new_deg'], 1)} | "
            f"{_fmt(p['bias_new_mean_length_deg'], 1)} | {_fmt(p['cross_view_readings'])} |"
        )
    if not s["encoders"]:
        lines += ["", "No encoder was trained (`--pca-only`): no learned features."]
        return "\n".join(lines) + "\n"
    lines += [
        "",
        "Against the encoder's size (learned features; the last is the default encoder):",
        "",
        "| encoder (channels / hidden) | RMSE new (deg) | bias length (deg) "
        "| cross-view classifier |",
        "|---|---|---|---|",
    ]
    for p in s["encoders"]:
        lines.append(
            f"| {'-'.join(map(str, p['channels']))} / {p['hidden']} | "
            f"{_fmt(p['rmse_new_deg'], 1)} | "
            f"{_fmt(p['bias_new_mean_length_deg'], 1)} | {_fmt(p['cross_view_readings'])} |"
        )
    return "\n".join(lines) + "\n"


def write_figures(results: dict, folder: Path) -> None:
    """map_curves.png: RMSE, bias and the cross-view classifier against the
    share of self-observation and the encoder's size (mean ± sd);
    map_bias.png: the bias's length by frame from the end, per new viewpoint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mirror_neurons.reports.render.figures import save_png

    s = results["summary"]
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), dpi=110)
    keys = (("rmse_new_deg", "map RMSE, new viewpoints (deg)"),
            ("bias_new_mean_length_deg", "bias length, new viewpoints (deg)"),
            ("cross_view_readings", "cross-view classifier"))  # fmt: skip
    for row, (curve, x_of, xlabel) in enumerate((
        ("curve", lambda p: p["sequences"], "self-observation sequences"),
        ("encoders", lambda p: p["channels"][-1], "encoder size (last conv channels)"),
    )):  # fmt: skip
        pts = s[curve]
        if not pts:
            for ax in axes[row]:
                ax.set_axis_off()
            continue
        xs = [x_of(p) for p in pts]
        for ax, (k, label) in zip(axes[row], keys, strict=True):
            m = np.array([p[k]["mean"] if p[k] else np.nan for p in pts])
            sd = np.array([p[k]["sd"] if p[k] else np.nan for p in pts])
            ax.plot(xs, m, "o-")
            ax.fill_between(xs, m - sd, m + sd, alpha=0.25)
            ax.set_xscale("log", base=2)
            ax.set_xlabel(xlabel, fontsize=8)
            ax.set_ylabel(label, fontsize=8)
    fig.tight_layout()
    save_png(fig, folder / "map_curves.png")

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    tv = results["config"]["training_view"]
    for rec in results["recordings"][:1]:
        cells = rec["routes"]["pca"]["bias"]["per_viewpoint_grasp"]
        for name, c in cells.items():
            by = c["length_by_frame_from_end_deg"]
            ks = sorted(by, key=int)
            ax.plot(
                [int(k) for k in ks],
                [by[k] for k in ks],
                "-" if not name.startswith(tv) else "k-",
                lw=1.2,
                label=name,
            )
        true = rec["routes"]["pca"]["bias"].get("between_grasps_true_deg")
        if true:
            ax.axhline(
                true / 3, color="grey", ls=":", label="a third of the between-grasp distance"
            )
    ax.invert_xaxis()
    ax.set_xlabel("frame counted from the end")
    ax.set_ylabel("bias length (deg)")
    ax.set_title("the map's bias per viewpoint/grasp (first recording, 15 PCA)", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    save_png(fig, folder / "map_bias.png")
