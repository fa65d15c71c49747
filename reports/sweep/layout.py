"""The layout of an output folder (`mirror reproduce --out`, a study's
`--out`): the only place that spells its paths.

    OUT/
      recordings/seed<S>/                  a recording (data/FORMAT.md)
      recordings/.seed<S>.part<k>of<n>/    a part of it, while it is made
      recordings/<i>-<key>.json            the map study's result of its i-th recording
      runs/seed<S>/<name>.json             an experiment's result under its key
      runs/seed<S>/<name>.npz              its log scores and predictive draws
      features/<key>.npz                   a sequence's raw features, kept by the
                                           first task that computes them
      results.json, report.md, figures/    the summary, its report and figures
      sweep.json                           what the sweep cost
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class OutLayout:
    """The paths of the output folder `root`."""

    root: Path

    def __init__(self, root: str | Path):
        object.__setattr__(self, "root", Path(root))

    @property
    def recordings(self) -> Path:
        return self.root / "recordings"

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    @property
    def features(self) -> Path:
        """Raw features of the recordings' frames (`inference.dataset.keeping_raw_features`)."""
        return self.root / "features"

    def recording(self, seed: int) -> Path:
        """Seed `seed`'s recording."""
        return self.recordings / f"seed{seed}"

    def part(self, seed: int, part: int, parts: int) -> Path:
        """Part `part` of `parts` of seed `seed`'s recording, while it is made."""
        return self.recordings / f".seed{seed}.part{part}of{parts}"

    def studied(self, i: int, key: str) -> Path:
        """The map study's result of its `i`-th recording, under `key`."""
        return self.recordings / f"{i}-{key}.json"

    def run(self, seed: int, name: str) -> Path:
        """The result of experiment (or study) `name` on seed `seed`."""
        return self.runs / f"seed{seed}" / f"{name}.json"

    def draws(self, seed: int, name: str) -> Path:
        """Its log scores and predictive draws."""
        return self.run(seed, name).with_suffix(".npz")

    @property
    def results(self) -> Path:
        return self.root / "results.json"

    @property
    def report(self) -> Path:
        return self.root / "report.md"

    @property
    def figures(self) -> Path:
        return self.root / "figures"

    @property
    def sweep(self) -> Path:
        return self.root / "sweep.json"
