"""How far does a map from appearance features to joint angles transfer?

A diagnostic table, independent of the Bayesian model: maps fitted with
scikit-learn (a test-only dependency) on the study's features, scored in
degrees of RMSE on the last `window` frames of demonstrations, against the
spread of those angles (the error of always predicting their mean).

    python -m mirror_neurons.reports.map_transfer RECORDING [--window 8]

Rows: trained on self-observation; trained on demonstrations of three
viewpoints and tested on the other three (the best any map of these
features could hope for across viewpoints); trained and tested within one
viewpoint (on alternate trials).
"""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np

from mirror_neurons.data.features import SegmentationConfig, fit_pca
from mirror_neurons.data.recording import load_recording, read_motor
from mirror_neurons.inference import dataset as ds


def _stack(seqs, raws, window=None):
    x, m, meta = [], [], []
    for s, (v, found) in zip(seqs, raws, strict=True):
        sl = ds.window(len(v), window)
        keep = found[sl]
        x.append(v[sl][keep])
        m.append(read_motor(s)[sl][keep])
        meta += [(s.viewpoint, s.sequence)] * int(keep.sum())
    return np.concatenate(x), np.concatenate(m), meta


def _rmse(pred, truth):
    return float(np.sqrt(((pred - truth) ** 2).mean()))


def transfer_table(recording, window: int = 8, n_pca: int = 15, seed: int = 0) -> list[dict]:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import Ridge
    from sklearn.neural_network import MLPRegressor

    cfg = SegmentationConfig()
    selfs = recording.select(role="self")
    demos = [s for s in recording.select(role="demonstration") if s.motor is not None]
    xs, ms, _ = _stack(selfs, ds.raw_features(selfs, cfg, progress=False))
    xd, md, meta = _stack(demos, ds.raw_features(demos, cfg, progress=False), window)
    views = np.array([v for v, _ in meta])
    trials = np.array([int(n.rsplit("-t", 1)[-1].split("-")[0]) if "-t" in n else 0
                       for _, n in meta])  # fmt: skip

    def models():
        yield "linear (ridge)", Ridge(1.0)
        yield "MLP 128-64", MLPRegressor(hidden_layer_sizes=(128, 64), max_iter=300, alpha=1e-2,
                                         early_stopping=True, random_state=seed)  # fmt: skip

    def score(x_tr, m_tr, x_te, m_te):
        pca = fit_pca(x_tr, n_pca)
        w = np.sqrt(pca.explained_variance)
        mu, sd = m_tr.mean(0), m_tr.std(0) + 1e-9
        out = {}
        for name, model in models():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                model.fit(pca.transform(x_tr) / w, (m_tr - mu) / sd)
            out[name] = _rmse(model.predict(pca.transform(x_te) / w) * sd + mu, m_te)
        out["spread (predict the mean)"] = _rmse(m_te.mean(0), m_te)
        return out

    rows = [{"train": "self-observation (all viewpoints)", "test": "all demonstrations",
             **score(xs, ms, xd, md)}]  # fmt: skip
    uniq = sorted(set(views))
    half = set(uniq[::2])
    tr = np.isin(views, list(half))
    rows.append({"train": f"demonstrations {','.join(sorted(half))}",
                 "test": f"demonstrations {','.join(sorted(set(uniq) - half))}",
                 **score(xd[tr], md[tr], xd[~tr], md[~tr])})  # fmt: skip
    for v in uniq[:2]:
        sel = views == v
        a, b = sel & (trials % 2 == 0), sel & (trials % 2 == 1)
        rows.append({"train": f"{v}, even trials", "test": f"{v}, odd trials",
                     **score(xd[a], md[a], xd[b], md[b])})  # fmt: skip
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("recording")
    p.add_argument("--window", type=int, default=8)
    args = p.parse_args(argv)
    try:
        rows = transfer_table(load_recording(args.recording), args.window)
    except ImportError:
        print("map_transfer needs scikit-learn (pip install -e '.[test]')", file=sys.stderr)
        return 1
    cols = [k for k in rows[0] if k not in ("train", "test")]
    print("| train | test | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for r in rows:
        print(f"| {r['train']} | {r['test']} | " + " | ".join(f"{r[c]:.1f}" for c in cols) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
