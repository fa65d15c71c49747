"""How often the pretrained hand-pose estimator (`data.landmarks`) finds
the hand: per recording, the share of frames with a hand found, by role
(self-observation, the learner's own grasps, others' demonstrations) and
by viewpoint, over every frame and over the last frames of each sequence
(where recognition reads).

    python -m mirror_neurons.reports.studies.estimator OUT.json NAME=REC[+REC] ...

Each NAME=REC is one recording (REC+REC read as one: a learner's and its
test recording); the readings come from the estimator's cache when the
routes that read it have run (`mirror study levers --levers
peer-landmarks,...`), and are made otherwise. OUT.json holds every rate.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from mirror_neurons.data.landmarks import LandmarkConfig
from mirror_neurons.data.recording import join_recordings, load_recording
from mirror_neurons.data.support import atomic
from mirror_neurons.inference import dataset as ds

#: The last frames of a sequence, as the fits' window reads them.
LAST = 8


def detection(recording, config: LandmarkConfig = LandmarkConfig()) -> dict:
    """The estimator's detection rates of one recording (see the module docstring)."""
    seqs = list(recording.sequences)
    raws = ds.raw_features(seqs, config, progress=False)
    cells: dict[str, dict[str, list]] = {}
    for seq, (_, found) in zip(seqs, raws, strict=True):
        for key in (f"{seq.role}/all", f"{seq.role}/{seq.viewpoint}"):
            cell = cells.setdefault(key, {"all": [], "last": []})
            cell["all"].append(found)
            cell["last"].append(found[-LAST:])
    out = {}
    for key, cell in sorted(cells.items()):
        every, last = np.concatenate(cell["all"]), np.concatenate(cell["last"])
        out[key] = {"frames": int(len(every)), "found": float(every.mean()),
                    f"found_last_{LAST}": float(last.mean())}  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2 or any("=" not in a for a in args[1:]):
        print(__doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 2
    results = {}
    for item in args[1:]:
        name, _, paths = item.partition("=")
        rec = join_recordings([load_recording(p) for p in paths.split("+")])
        results[name] = detection(rec)
    atomic.write_text(Path(args[0]), json.dumps(results, indent=1, sort_keys=True) + "\n")
    for name, rates in results.items():
        last = f"found_last_{LAST}"
        demos = {k: v[last] for k, v in rates.items() if k.startswith("demonstration/v")}
        print(name, "demonstrations, last frames:",
              ", ".join(f"{k.split('/')[1]} {v:.2f}" for k, v in demos.items()))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
