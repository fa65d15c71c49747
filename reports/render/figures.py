"""The reproduction report's figures (PNG, matplotlib and arviz-plots), each
drawn from the run's own results: one function per figure and one entry in
`FIGURES`, which the report draws them from."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mirror_neurons.data.support import atomic
from mirror_neurons.reports.sweep.layout import OutLayout

FIGURE2_JOINT = "index_pip"
#: The experiments whose decisions get a PAV calibration diagram.
PAVA_EXPERIMENTS = ("II", "IV", "IV+")


class Inputs(NamedTuple):
    """What a figure is drawn from: the run's folder, its summary
    (`results.json`) and its per-(seed, experiment) results."""

    out: Path
    summary: dict
    results: list[dict]


def table2(summary: dict, path: Path) -> None:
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
    save_png(fig, path)


def map_error(results: list[dict], path: Path) -> None:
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
    save_png(fig, path)


def calibration(results: list[dict], path: Path) -> None:
    """The histogram of decision probabilities, pooled over seeds (the
    calibration itself is arviz-plots' PAV diagram, `pava`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 3.4), dpi=110)
    for name in ("I", "II", "III", "IV", "IV+"):
        seqs = [q for r in results if r["experiment"] == name for q in r.get("test_sequences", [])]
        if not seqs:
            continue
        conf = np.array([q["p_decision"] for q in seqs])
        ax.hist(
            conf,
            bins=np.linspace(0.5, 1.0, 11),
            histtype="step",
            lw=1.5,
            label=f"Exp {name} ({sum(q['uncertain'] for q in seqs)} uncertain)",
        )
    ax.set_xlabel("probability of the decision")
    ax.set_ylabel("sequences")
    ax.set_title("decision uncertainty (test sequences, all seeds)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path)


def temporal(summary: dict, path: Path) -> None:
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
    save_png(fig, path)


def reconstruction(results: list[dict], path: Path) -> bool:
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
    save_png(fig, path)
    return True


def imitation(results: list[dict], path: Path) -> bool:
    """The study's Figure 5: the observed final frame beside the hand rendered
    from the glove and from the map's estimate (same canonical view)."""
    import cv2

    from mirror_neurons.data import world
    from mirror_neurons.data.hand import FLEXION_JOINTS, GLOVE_CHANNELS, clip_to_range
    from mirror_neurons.data.recording import frames_at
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
    base = world.posture_of(thumb_abduction=45, thumb_rotation=55)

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
        observed = frames_at(Path(r["frames"]))[-1]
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


def ppc(out: Path, seed: int, experiment: str, path: Path) -> bool:
    """Posterior predictive check (arviz-plots `plot_ppc_dist`) of the
    experiment's training features, one panel per (grasp, object) cell."""
    import arviz as az
    import matplotlib

    matplotlib.use("Agg")

    f = OutLayout(out).draws(seed, experiment)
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
    _save_collection(pc, path)
    return True


def pava(results: list[dict], experiment: str, path: Path, draws: int = 200) -> bool:
    """PAV-adjusted calibration diagram (arviz-plots `plot_ppc_pava`) of the
    experiment's test decisions pooled over seeds: the observed event is the
    second grasp, its predictive draws Bernoulli with each sequence's
    posterior probability of it (seeded, so the figure is reproducible)."""
    import arviz as az
    import matplotlib

    matplotlib.use("Agg")

    rs = [r for r in results if r["experiment"] == experiment and r.get("test_sequences")]
    if not rs or len(rs[0]["test"]["grasps"]) != 2:
        return False
    second = rs[0]["test"]["grasps"][1]
    seqs = [q for r in rs for q in r["test_sequences"]]
    y = np.array([q["truth"] == second for q in seqs], dtype=int)
    p = np.array([q["p_truth"] if q["truth"] == second else 1.0 - q["p_truth"] for q in seqs])
    rng = np.random.default_rng(0)
    rep = (rng.random((1, draws, len(p))) < p).astype(int)
    name = f"{second} (Exp {experiment})"
    tree = az.from_dict({"posterior_predictive": {name: rep}, "observed_data": {name: y}})
    _save_collection(az.plot_ppc_pava(tree), path)
    return True


def _save_collection(pc, path: Path) -> None:
    """An arviz-plots PlotCollection to `path`, atomically (it saves to a
    path only: write beside the target, then rename)."""
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    try:
        pc.savefig(tmp, dpi=100)
        os.replace(tmp, path)
    finally:
        plt.close("all")
        tmp.unlink(missing_ok=True)


def uncertain(out: Path, results: list[dict], path: Path, most: int = 12) -> int:
    """The final frames of the test sequences whose decision is uncertain
    (first seed, Exp IV then Exp II), labelled with truth and probability."""
    import cv2

    from mirror_neurons.data.recording import load_recording, read_frames

    first = min(r["seed"] for r in results)
    picks = []
    for e in ("IV", "II"):
        r = next((r for r in results if r["seed"] == first and r["experiment"] == e), None)
        for q in (r or {}).get("test_sequences", []):
            if q["uncertain"] and len(picks) < most:
                picks.append((e, q))
    root = OutLayout(out).recording(first)
    if not picks or not (root / "manifest.csv").exists():
        return 0
    rec = load_recording(root, check_frames=False)
    tiles = []
    for e, q in picks:
        img = cv2.resize(read_frames(rec[q["sequence"]])[-1], (128, 128))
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


def save_png(fig, path: Path) -> None:
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic.write_bytes(path, buf.getvalue())


#: The report's figures, by file name under `figures/`, each drawn from the
#: run's `Inputs`: a new figure is its function and one entry here.
FIGURES: dict[str, Callable[[Inputs, Path], object]] = {
    "table2.png": lambda run, path: table2(run.summary, path),
    "map_error.png": lambda run, path: map_error(run.results, path),
    "calibration.png": lambda run, path: calibration(run.results, path),
    "temporal.png": lambda run, path: temporal(run.summary, path),
    "reconstruction.png": lambda run, path: reconstruction(run.results, path),
    "imitation.png": lambda run, path: imitation(run.results, path),
    **{
        f"ppc_{e}.png": lambda run, path, e=e: ppc(run.out, run.summary["seeds"][0], e, path)
        for e in ("II", "IV")
    },
    **{
        f"pava_{e}.png": lambda run, path, e=e: pava(run.results, e, path) for e in PAVA_EXPERIMENTS
    },
    "uncertain.png": lambda run, path: uncertain(run.out, run.results, path),
}
