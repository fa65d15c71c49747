"""Arrays computed from a recording's files, kept on disk under a key that
names the files (their path and stamp) and the settings that computed
them, and read back while the key is the same. Plain `.npz` files, read
without pickles."""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from mirror_neurons.data.support import atomic


def kept_path(folder: Path, *key) -> Path:
    """The file of `key` (parts that JSON writes) in `folder`."""
    text = json.dumps(list(key))
    return Path(folder) / f"{hashlib.sha256(text.encode()).hexdigest()[:24]}.npz"


def read_kept(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The arrays `names` kept at `path`, or None where it is missing, unreadable
    or holds other arrays (then they are computed again)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if set(z.files) != set(names):
                return None
            return {name: z[name] for name in names}
    except (OSError, ValueError, EOFError):
        return None


def keep(path: Path, **arrays: np.ndarray) -> None:
    """Writes `arrays` to `path` atomically."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic.write_bytes(path, buf.getvalue())
