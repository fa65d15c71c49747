"""The headline table: Table 2 of a reference run beside the study's numbers.

`table2_markdown` renders it from a `results.json` of `mirror reproduce`;
`update_readme` writes it between the markers `<!-- NAME:begin -->` and
`<!-- NAME:end -->` of a Markdown file, so the table is generated, never
typed in: `table2` from the reference run (`RESULTS`, the default world),
and each of `BLOCKS` from its own (the conditions map by
`conditions_markdown`). `python -m mirror_neurons.reports.render.headline`
rewrites every block of README.md and reports/findings.md.
"""

from __future__ import annotations

import json
from pathlib import Path

BEGIN = "<!-- table2:begin -->"
END = "<!-- table2:end -->"
STUDY_ROWS = ("I", "II", "III", "IV")
ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = ("README.md", "reports/findings.md")
RESULTS = "reports/reference/results.json"
#: Each generated block: its marker's name -> the results.json it shows.
BLOCKS = {
    "table2": RESULTS,
    "table2-late-closure": "reports/reference/late-closure/results.json",
    "table2-shifted": "reports/reference/shifted/results.json",
    "conditions": "reports/reference/conditions/results.json",
}


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin -->", f"<!-- {name}:end -->"


_OPTIONS = {
    "upright": "the crop turned upright",
    "descriptors": "shape descriptors",
    "inclination": "the hand's inclination",
}


def _features(e: dict, n_hidden: int) -> str:
    """What an experiment classifies on, in a few words."""
    if e["features"] == "visual":
        return f"appearance: {e['n_pca']} PCA"
    options = e.get("feature_options", [])
    read = "learned features" if "learned_features" in options else f"{e['n_pca']} PCA"
    state = ["15 flexion angles"] + [_OPTIONS[o] for o in options if o == "inclination"]
    how = [_OPTIONS[o] for o in options if o in ("upright", "descriptors")]
    layers = e.get("map_layers") or []
    how.append(
        f"one {'-'.join(map(str, layers))} map"
        if layers
        else f"per-joint {e['n_pca']}-{n_hidden}-1 maps"
    )
    if e.get("heteroscedastic"):
        how.append("frame-dependent map noise")
    if e.get("svi_starts", 1) > 1:
        how.append(f"{e['svi_starts']} SVI starts pooled")
    return f"motor: {' + '.join(state)}, read from {read} ({', '.join(how)})"


def _row(label: str, e: dict, study: str, n_hidden: int) -> str:
    cells = [
        label,
        _features(e, n_hidden),
        ", ".join(e["train_viewpoints"]),
        f"{e['n_train']} / {e['n_test']}",
        f"{e['train_accuracy']:.3f}",
        f"{e['test_accuracy']:.3f} ± {e['test_accuracy_sd']:.3f}",
        f"{e['ece']:.3f}",
        study,
    ]
    return "| " + " | ".join(cells) + " |"


def table2_markdown(results: dict) -> str:
    """Table 2 of a reference `results.json` as a Markdown table (no trailing newline).

    **Arguments:**

    - `results`: the parsed `results.json`; `results["experiments"]` holds
      the study's rows I-IV (each with the study's own number under
      `study`), `results["beyond"]` our rows, shown without a study number.
    """
    n_seeds = len(results.get("seeds", [])) or "?"
    n_hidden = results.get("config", {}).get("fit", {}).get("n_hidden", 5)
    lines = [
        "| experiment | features | train views | n train / test | train acc. "
        f"| test acc. (mean ± sd over {n_seeds} seeds) | ECE | the study's test acc. |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in STUDY_ROWS:
        e = results["experiments"][name]
        study = f"{e['study']['test_accuracy']:.2f}"
        lines.append(_row(f"Exp {name}", e, study, n_hidden))
    for name, e in results.get("beyond", {}).items():
        lines.append(_row(f"Exp {name} (ours)", e, "–", n_hidden))
    return "\n".join(lines)


_OCCLUSION = {"rendered": "as rendered", "behind": "behind the hand"}


def accuracy_cell(row: dict | None, n: int) -> str:
    """A conditions map's cell (a row of its summary, or None: "–"): the
    test accuracy's mean [min, max] over seeds, and its number of seeds
    where it has fewer than the map's `n`."""
    if row is None:
        return "–"
    lo, hi = row["test_accuracy_range"]
    few = f" ({row['seeds']} seeds)" if row["seeds"] < n else ""
    return f"{row['test_accuracy']:.3f} [{lo:.3f}, {hi:.3f}]{few}"


def conditions_markdown(results: dict) -> str:
    """The conditions map of a `mirror study conditions` results.json as a
    Markdown table (no trailing newline): a row per occlusion setting and
    experiment, a column per anticipation, each cell the test accuracy's
    mean over seeds and its range (and its number of seeds, where it has
    fewer than the map)."""
    rows = {(r["occlusion"], r["experiment"], r["anticipation"]): r for r in results["summary"]}
    ants = results["anticipations"]
    head = [f"{a:g}" + (" (people)" if a == 1.0 else "") for a in ants]
    n = len(results["seeds"])
    lines = [
        f"| object: experiment (test accuracy, mean [min, max] over {n} seeds) | anticipation "
        + " | ".join(head) + " |",
        "|---|" + "---|" * len(ants),
    ]  # fmt: skip
    for occlusion in results["occlusions"]:
        for exp in results["experiments"]:
            cells = [accuracy_cell(rows.get((occlusion, exp, a)), n) for a in ants]
            lines.append(f"| {_OCCLUSION.get(occlusion, occlusion)}: Exp {exp} | "
                         + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


#: How each block is drawn from its results (Table 2 unless named here).
RENDER = {"conditions": conditions_markdown}


def replace_block(text: str, table: str, where: str = "the document", name: str = "table2") -> str:
    """`text` with everything between the markers of `name` replaced by `table`."""
    begin, end_marker = markers(name)
    start, end = text.find(begin), text.find(end_marker)
    if start < 0 or end < start:
        raise ValueError(f"{where}: lacks the markers {begin} ... {end_marker}")
    return text[: start + len(begin)] + "\n" + table + "\n" + text[end:]


def update_readme(readme_path: str | Path, results_path: str | Path, name: str = "table2") -> bool:
    """Rewrites the table between the markers `name` of `readme_path` from
    `results_path`; returns whether the file changed (it is written only then)."""
    readme_path = Path(readme_path)
    results = json.loads(Path(results_path).read_text(encoding="utf-8"))
    old = readme_path.read_text(encoding="utf-8")
    new = replace_block(old, RENDER.get(name, table2_markdown)(results), str(readme_path), name)
    if new != old:
        readme_path.write_text(new, encoding="utf-8")
    return new != old


def main() -> None:
    """Rewrites every block (`BLOCKS`) each document in `DOCUMENTS` holds."""
    for doc in DOCUMENTS:
        text = (ROOT / doc).read_text(encoding="utf-8")
        for name, results in BLOCKS.items():
            if markers(name)[0] in text:
                changed = update_readme(ROOT / doc, ROOT / results, name)
                print(f"{doc} {name}: {'rewritten' if changed else 'already up to date'}")


if __name__ == "__main__":
    main()
