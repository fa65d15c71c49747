"""What a configuration's key is made of: the key a kept result is found
by (`reports.sweep.tasks`) is a hash of `keyed(config)`.

A setting declared with `metadata=KEYED_WHEN_SET` is left out of the key
while it holds its default, and enters it once set: so that a setting can
be added without staling the results kept under keys made without it.
"""

from __future__ import annotations

import dataclasses

#: Field metadata: leave the field out of `keyed` while it holds its default.
KEYED_WHEN_SET = {"keyed_when_set": True}


def keyed(obj):
    """`dataclasses.asdict(obj)`, recursively, without the fields declared
    `KEYED_WHEN_SET` that hold their defaults (other values as they are)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if f.metadata.get("keyed_when_set") and value == _default(f):
                continue
            out[f.name] = keyed(value)
        return out
    if isinstance(obj, (list, tuple)):
        return [keyed(x) for x in obj]
    if isinstance(obj, dict):
        return {k: keyed(v) for k, v in obj.items()}
    return obj


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING
