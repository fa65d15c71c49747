"""Do two reproductions agree? Every decision and every number.

    python -m mirror_neurons.reports.compare A B

A and B are `results.json` files or reproduction folders (`mirror reproduce
--out`); for folders the per-(seed, experiment) results in `runs/` are
compared too, which hold every test sequence's decision. What describes
how a result was made rather than what it is (configuration fingerprints,
the run's own configuration echo, wall-clock seconds) is left out. Prints
each difference as `path: a != b`, and exits 1 if there is any.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

#: Keys that record how or how long, not what: never compared.
IGNORED = frozenset({"fingerprint", "seconds", "config"})


def differences(a, b, path: str = "", rel: float = 0.0) -> list[str]:
    """Every place where the JSON values `a` and `b` differ (numbers exactly,
    or within a relative `rel`), as `path: a != b` lines."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k in IGNORED:
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'B' if k not in a else 'A'}")
            else:
                out += differences(a[k], b[k], f"{path}/{k}", rel)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} items != {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in differences(
            x, y, f"{path}[{i}]", rel)]  # fmt: skip
    if _number(a) and _number(b):
        same = a == b or (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=rel)
        return [] if same else [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _documents(root: Path) -> dict[str, object]:
    """`results.json`, and for a folder every `runs/**/*.json`, by relative
    path; paths inside the folder are written relative to it (`OUT/...`), so
    that two folders compare by what they hold, not where they are."""
    if root.is_file():
        return {"results.json": json.loads(root.read_text())}
    files = [root / "results.json", *sorted((root / "runs").glob("*/*.json"))]
    prefix = json.dumps(str(root.resolve()))[1:-1]
    return {
        str(p.relative_to(root)): json.loads(p.read_text().replace(prefix, "OUT")) for p in files
    }


def compare(a: str | Path, b: str | Path, rel: float = 0.0) -> list[str]:
    """The differences between two reproductions (see the module docstring)."""
    da, db = _documents(Path(a)), _documents(Path(b))
    out = [f"{name}: only in {'B' if name in da else 'A'}" for name in sorted(set(da) ^ set(db))]
    for name in sorted(set(da) & set(db)):
        out += [f"{name}{d}" for d in differences(da[name], db[name], rel=rel)]
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m mirror_neurons.reports.compare A B", file=sys.stderr)
        return 2
    diffs = compare(*args)
    for d in diffs:
        print(d)
    print(f"{len(diffs)} differences" if diffs else "identical: every decision and number")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
