"""Rules that many inputs share: a count of at least so many, a folder that
holds its index file."""

from __future__ import annotations

from pathlib import Path


def at_least(minimum: int, prefix: str = "", unit: str = "", **values) -> None:
    """Refuses (ValueError) the first of `values` below `minimum`, by name:
    `{prefix}{name} must be >= {minimum}{unit}, not {value}`. None passes
    (a setting left unset)."""
    for name, value in values.items():
        if value is not None and value < minimum:
            raise ValueError(f"{prefix}{name} must be >= {minimum}{unit}, not {value}")


def folder_with(folder, name: str, error: type[Exception], not_folder: str, missing: str):
    """`folder / name` of a folder that must hold the file `name`: refused with
    `error` as `{folder}: {not_folder}` if `folder` is no folder, and as
    `{folder / name}: {missing}` if it lacks the file."""
    folder = Path(folder)
    if not folder.is_dir():
        raise error(f"{folder}: {not_folder}")
    if not (folder / name).is_file():
        raise error(f"{folder / name}: {missing}")
    return folder / name
