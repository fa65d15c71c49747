"""Rules that many inputs share: a count of at least so many, a folder that
holds its index file, and a refused setting that its caller can name in
its own words."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


class SettingError(ValueError):
    """A setting breaks its rule. `rule` holds the settings' names as `{0}`,
    `{1}`, ..., so that a caller can spell them in its own words (`spelled`:
    the command line's flags); the message spells them as Python names."""

    def __init__(self, rule: str, *settings: str):
        self.rule, self.settings = rule, settings
        super().__init__(self.spelled(str))

    def spelled(self, spell: Callable[[str], str]) -> str:
        return self.rule.format(*map(spell, self.settings)) if self.settings else self.rule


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
