"""The reproduction report: `results.json`, `report.md` and figures (PNG).

Every number and figure comes from the run's own results; the study's
numbers are the only ones typed in, and are labelled as the study's.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from mirror_neurons.data import atomic
from mirror_neurons.inference.dependence import Dependence

REQUIRED_KEYS = ("train_accuracy", "test_accuracy", "n_train", "n_test", "modes")


def validate_results(results: dict) -> None:
    """Checks `results.json` against the schema of `shared/spec/cli.md`."""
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


def _figure_table2(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary["experiments"])
    ours = [summary["experiments"][n]["test_accuracy"] for n in names]
    sd = [summary["experiments"][n]["test_accuracy_sd"] for n in names]
    study = [summary["experiments"][n]["study"]["test_accuracy"] for n in names]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.bar(x - 0.2, study, 0.4, label="study (its Table 2)", color="#bbbbbb")
    ax.bar(
        x + 0.2,
        ours,
        0.4,
        yerr=sd,
        capsize=4,
        label="this run (mean ± sd over seeds)",
        color="#3b75af",
    )
    for xi, e in zip(x, names, strict=True):
        for acc in summary["experiments"][e]["test_accuracy_by_seed"]:
            ax.plot(xi + 0.2, acc, "k.", ms=3)
    ax.set_xticks(x, [f"Exp {n}\n{summary['experiments'][n]['features']}" for n in names])
    ax.set_ylim(0, 1.05)
    ax.axhline(0.5, color="k", lw=0.5, ls=":")
    ax.set_ylabel("test accuracy (box)")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def _figure_map_error(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    iv = [r for r in results if r["experiment"] == "IV" and r.get("map_error")]
    if not iv:
        return
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2), dpi=110)
    views = sorted(iv[0]["map_error"]["per_viewpoint"])
    vals = np.array([[r["map_error"]["per_viewpoint"][v] for v in views] for r in iv])
    axes[0].bar(views, vals.mean(0), yerr=vals.std(0), capsize=4, color="#3b75af")
    axes[0].set_ylabel("map RMSE (deg)")
    axes[0].set_title("by test viewpoint", fontsize=9)
    frames = sorted(iv[0]["map_error"]["per_frame_from_end"], key=int)
    vals = np.array([[r["map_error"]["per_frame_from_end"][f] for f in frames] for r in iv])
    axes[1].plot([-int(f) for f in frames], vals.mean(0), "o-", color="#3b75af")
    axes[1].set_xlabel("frame, counted back from the completed grasp (0)")
    axes[1].set_title("by frame (closed, occluded hand at 0)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def _figure_calibration(results: list[dict], path: Path) -> None:
    """Reliability diagram (10 equal-width bins of the decision's probability,
    pooled over seeds) and the histogram of decision probabilities."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.4), dpi=110)
    edges = np.linspace(0.5, 1.0, 6)
    for name in ("I", "II", "III", "IV"):
        seqs = [q for r in results if r["experiment"] == name for q in r.get("test_sequences", [])]
        if not seqs:
            continue
        conf = np.array([q["p_decision"] for q in seqs])
        correct = np.array([q["decision"] == q["truth"] for q in seqs])
        b = np.clip(np.digitize(conf, edges[1:-1]), 0, len(edges) - 2)
        xs = [conf[b == k].mean() for k in range(len(edges) - 1) if (b == k).any()]
        ys = [correct[b == k].mean() for k in range(len(edges) - 1) if (b == k).any()]
        axes[0].plot(xs, ys, "o-", label=f"Exp {name}")
        axes[1].hist(
            conf,
            bins=np.linspace(0.5, 1.0, 11),
            histtype="step",
            lw=1.5,
            label=f"Exp {name} ({sum(q['uncertain'] for q in seqs)} uncertain)",
        )
    axes[0].plot([0.5, 1], [0.5, 1], "k:", lw=0.8)
    axes[0].set_xlabel("probability of the decision")
    axes[0].set_ylabel("share correct")
    axes[0].set_title("reliability (test sequences, all seeds)", fontsize=9)
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("probability of the decision")
    axes[1].set_ylabel("sequences")
    axes[1].set_title("decision uncertainty", fontsize=9)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def _figure_temporal(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=110)
    for name, e in summary["experiments"].items():
        ws = sorted(e["temporal"], key=int)
        ax.plot([int(w) for w in ws], [e["temporal"][w] for w in ws], "o-", label=f"Exp {name}")
    ax.set_xlabel("last N frames integrated (naive Bayes)")
    ax.set_ylabel("test accuracy (mean over seeds)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


FIGURE2_JOINT = "index_pip"


def _figure_reconstruction(results: list[dict], path: Path) -> bool:
    """The study's Figure 2: one joint over several test trials, the glove
    against the map's estimate with its 90 % band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mirror_neurons.data.hand import FLEXION_JOINTS

    recs = next((r["reconstruction"] for r in results if r.get("reconstruction")), [])
    recs = [r for r in recs if r["mean"]]
    if not recs:
        return False
    j = FLEXION_JOINTS.index(FIGURE2_JOINT)
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=110)
    t0 = 0
    for k, r in enumerate(recs):
        glove = np.array(r["glove"])[:, j]
        mean, lo, hi = (np.array(r[key], float)[:, j] for key in ("mean", "lower", "upper"))
        t = np.arange(t0, t0 + len(glove))
        ax.fill_between(
            t, lo, hi, color="#3b75af", alpha=0.25, lw=0, label="map, 90 % band" if k == 0 else None
        )
        ax.plot(t, mean, color="#3b75af", label="map, posterior mean" if k == 0 else None)
        ax.plot(t, glove, "k", lw=1.5, label="glove (truth)" if k == 0 else None)
        top = max(np.nanmax(hi), glove.max()) + 3
        ax.text(t0 + 1, top, f"{r['grasp']}, {r['viewpoint']}", fontsize=7)
        t0 += len(glove) + 2
    ax.set_xlabel("frames of successive test trials")
    ax.set_ylabel(f"{FIGURE2_JOINT} (deg)")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    _save(fig, path)
    return True


def _figure_imitation(results: list[dict], path: Path) -> bool:
    """The study's Figure 5: the observed final frame beside the hand rendered
    from the glove and from the map's estimate (same canonical view)."""
    import cv2

    from mirror_neurons.data import world
    from mirror_neurons.data.hand import FLEXION_JOINTS, GLOVE_CHANNELS, clip_to_range
    from mirror_neurons.data.recording import frame_files
    from mirror_neurons.data.render import render, table_background

    recs = next((r["reconstruction"] for r in results if r.get("reconstruction")), [])
    recs = [r for r in recs if r["mean"] and r["found"][-1]]
    if not recs:
        return False
    rng = np.random.default_rng(0)
    subject = world.make_subject(rng, "view")
    cam = world.look_at(np.array([0.0, 0.0, 0.06]), 20.0, 35.0, 0.5, 175.0, 128)
    bg = table_background(cam, (128, 130, 126), (168, 178, 196))
    rot = world.grasp_orientation("power", 270.0, np.random.default_rng(1))
    base = world._posture(thumb_abduction=45, thumb_rotation=55)

    def draw(flex):
        angles = base.copy()
        angles[[GLOVE_CHANNELS.index(n) for n in FLEXION_JOINTS]] = flex
        traj = world.Trajectory(
            clip_to_range(angles)[None],
            rot[None],
            (np.array([0.0, 0.05, 0.06]) - rot @ np.array([0.06, 0, 0]))[None],
        )
        img, _ = render(world.hand_scene(traj, 0, subject, None), cam, bg)
        return np.ascontiguousarray(np.clip(img, 0, 255).astype(np.uint8)[..., ::-1])

    rows = []
    for r in recs:
        observed = cv2.imread(str(frame_files(Path(r["frames"]))[-1]))
        observed = cv2.resize(observed, (128, 128))
        tiles = [observed, draw(np.array(r["glove"])[-1]), draw(np.array(r["mean"])[-1])]
        for tile, label in zip(tiles, ("observed", "glove", "map"), strict=True):
            cv2.putText(
                tile, label, (3, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (20, 20, 20), 1, cv2.LINE_AA
            )
        rows.append(np.concatenate(tiles, axis=1))
    sheet = cv2.resize(
        np.concatenate(rows, axis=0), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST
    )
    ok, png = cv2.imencode(".png", sheet)
    atomic.write_bytes(path, png.tobytes())
    return ok


def _figure_ppc(out: Path, seed: int, experiment: str, path: Path) -> bool:
    """Posterior predictive check (arviz-plots `plot_ppc_dist`) of the
    experiment's training features, one panel per (grasp, object) cell."""
    import arviz as az
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = out / "runs" / f"seed{seed}" / f"{experiment}.npz"
    if not f.exists():
        return False
    with np.load(f, allow_pickle=False) as z:
        cells = [k[4:] for k in z.files if k.startswith("obs_")]
        if not cells:
            return False
        obs = {c.replace("__", " on "): z[f"obs_{c}"] for c in cells}
        rep = {c.replace("__", " on "): z[f"rep_{c}"][None] for c in cells}
    tree = az.from_dict({"posterior_predictive": rep, "observed_data": obs})
    pc = az.plot_ppc_dist(tree, num_samples=min(50, next(iter(rep.values())).shape[1]))
    # PlotCollection saves to a path only: write beside the target, then rename.
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    try:
        pc.savefig(tmp, dpi=100)
        os.replace(tmp, path)
    finally:
        plt.close("all")
        tmp.unlink(missing_ok=True)
    return True


def _figure_uncertain(out: Path, results: list[dict], path: Path, most: int = 12) -> int:
    """The final frames of the test sequences whose decision is uncertain
    (first seed, Exp IV then Exp II), labelled with truth and probability."""
    import cv2

    from mirror_neurons.data.recording import frame_files, load_recording

    first = min(r["seed"] for r in results)
    picks = []
    for e in ("IV", "II"):
        r = next((r for r in results if r["seed"] == first and r["experiment"] == e), None)
        for q in (r or {}).get("test_sequences", []):
            if q["uncertain"] and len(picks) < most:
                picks.append((e, q))
    root = out / "recordings" / f"seed{first}"
    if not picks or not (root / "manifest.csv").exists():
        return 0
    rec = load_recording(root, check_frames=False)
    tiles = []
    for e, q in picks:
        img = cv2.resize(cv2.imread(str(frame_files(rec[q["sequence"]].frames)[-1])), (128, 128))
        cv2.putText(
            img,
            f"Exp {e}: {q['truth']}",
            (3, 11),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.33,
            (20, 20, 20),
            1,
            cv2.LINE_AA,
        )
        cv2.putText(
            img,
            f"p(truth) {q['p_truth']:.2f}",
            (3, 123),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.33,
            (20, 20, 20),
            1,
            cv2.LINE_AA,
        )
        tiles.append(img)
    while len(tiles) % 6:
        tiles.append(np.full_like(tiles[0], 255))
    sheet = np.concatenate(
        [np.concatenate(tiles[i : i + 6], axis=1) for i in range(0, len(tiles), 6)], axis=0
    )
    ok, png = cv2.imencode(
        ".png", cv2.resize(sheet, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    )
    atomic.write_bytes(path, png.tobytes())
    return len(picks)


def _save(fig, path: Path) -> None:
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic.write_bytes(path, buf.getvalue())


def _fmt(x: float) -> str:
    return f"{x:.3f}"


def _ours(e: dict) -> str:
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


def _table2_row(label: str, e: dict, study: str) -> str:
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
        lines.append(_table2_row(f"Exp {name}", e, f"{e['study']['test_accuracy']:.2f}"))
    for name, e in summary.get("beyond", {}).items():
        lines.append(_table2_row(f"Exp {name} (ours: {_ours(e)})", e, "–"))
    lines += ["", "![Table 2](figures/table2.png)", ""]
    lines += [
        "Scores of the test decisions (mean over seeds) and confusion matrices summed over "
        "seeds (rows: truth, columns: decision; " + " / ".join(_grasps(results)) + "):",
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
    lines += _evidence(
        exps | summary.get("beyond", {}),
        summary.get("affordance"),
        summary["config"]["fit"]["window"] or 8,
    )
    lines += _reading(exps, summary.get("beyond", {}))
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
        others = "".join(f"; Exp {n}, {_ours(summary['beyond'][n])}: {rmse(n)}" for n in plus)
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
        ]
    lines += [
        "## Calibration and decision uncertainty",
        "",
        "![calibration](figures/calibration.png)",
        "",
        "Final frames of test sequences (first seed) whose decision is uncertain — more than "
        "3 % of posterior draws would decide otherwise:",
        "",
        "![uncertain sequences](figures/uncertain.png)",
        "",
        *_sure(results),
        *_ece_noise(results),
        "## Temporal integration",
        "",
        "Accuracy against the number of final frames integrated (the fit used the last "
        f"{summary['config']['fit']['window']}):",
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
    lines += _ppc(summary, results)
    lines += _comparison(summary.get("comparison", {}))
    lines += _affordance(summary.get("affordance"))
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


def _comparison(comp: dict) -> list[str]:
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


def _ppc(summary: dict, results: list[dict]) -> list[str]:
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
        out.append(f"- Exp {e}: " + _ppc_reading(r["ppc_pvalues"], r["features"]))
    out += ["", "![PPC, Exp IV](figures/ppc_IV.png)", "", "![PPC, Exp II](figures/ppc_II.png)", ""]
    return out


def _ppc_reading(pvalues: dict, features: str, tail: float = 0.05) -> str:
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


def _affordance(a: dict | None) -> list[str]:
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
        # 1 / (n + 2) <= 0.05, the issue's tolerance: derived here, not typed in.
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


def _evidence(exps: dict, a: dict | None, n: int) -> list[str]:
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


def _sure(results: list[dict]) -> list[str]:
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


def _ece_noise(results: list[dict]) -> list[str]:
    """Each experiment's ECE (mean over seeds) beside the ECE a perfectly
    calibrated model would score with the same decisions' probabilities on
    as many test sequences: what sampling alone puts into the measurement."""
    from mirror_neurons.inference.evaluate import calibrated_ece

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


def _grasps(results: list[dict]) -> list[str]:
    return next((r["test"]["grasps"] for r in results if r.get("test")), [])


def _reading(exps: dict, beyond: dict) -> list[str]:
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
            f"- Exp {name}, the same design with {_ours(e)}: {e['test_accuracy']:.2f} ± "
            f"{e['test_accuracy_sd']:.2f}, ECE {e['ece']:.3f}{against}."
        )
    out.append("")
    return out


def write_report(out: Path, summary: dict, results: list[dict]) -> None:
    """Writes `results.json`, `report.md` and `figures/` under `out`."""
    validate_results(summary)
    figures = out / "figures"
    _figure_table2(summary, figures / "table2.png")
    _figure_map_error(results, figures / "map_error.png")
    _figure_calibration(results, figures / "calibration.png")
    _figure_temporal(summary, figures / "temporal.png")
    _figure_reconstruction(results, figures / "reconstruction.png")
    _figure_imitation(results, figures / "imitation.png")
    for e in ("II", "IV"):
        _figure_ppc(out, summary["seeds"][0], e, figures / f"ppc_{e}.png")
    _figure_uncertain(out, results, figures / "uncertain.png")
    atomic.write_text(out / "results.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    atomic.write_text(out / "report.md", markdown(summary, results))
