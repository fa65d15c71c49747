"""What every command of the `mirror` command line shares: the refusal of
bad input (`UsageError`, exit 2), the output (`emit`: human text, or one
JSON object with `--json`), and one helper each for the options several
commands take (seeds, the sweep's engine, viewpoints, lists of names)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable
from pathlib import Path

from mirror_neurons.data.recording import RecordingError
from mirror_neurons.data.support.validate import SettingError


class UsageError(ValueError):
    """Bad input from the user (exit 2)."""


def emit(args, payload: dict, human: Callable[[dict], str]) -> None:
    """`payload` as one JSON object on stdout with `--json`, else as `human` says."""
    if getattr(args, "json", False):
        json.dump(payload, sys.stdout, indent=1, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print(human(payload))


def add_json(parser) -> None:
    parser.add_argument("--json", action="store_true")


def table(counts: dict, title: str) -> str:
    """Counts as an indented two-column table under `title`."""
    lines = [f"  {title}:"]
    for k, v in counts.items():
        lines.append(f"    {k or '(none)':<28} {v:>6}")
    return "\n".join(lines)


def spelled_as_flags(make, *args, **settings):
    """`make(*args, **settings)`, a refused setting (`SettingError`) named as
    its flag (`anticipation` -> `--anticipation`)."""
    try:
        return make(*args, **settings)
    except SettingError as err:
        raise UsageError(err.spelled(lambda name: "--" + name.replace("_", "-"))) from None


def refuse_existing(out: str, force: bool) -> None:
    """An output folder that exists is refused before any work, unless --force."""
    if Path(out).exists() and not force:
        raise UsageError(f"{out}: already exists (give --force to replace it)")


@contextlib.contextmanager
def bad_input(path: str):
    """A ValueError raised about a recording's content is bad input (exit 2)."""
    try:
        yield
    except ValueError as err:
        if isinstance(err, (RecordingError, UsageError)):
            raise
        msg = str(err)
        raise UsageError(msg if msg.startswith(f"{path}:") else f"{path}: {msg}") from None


def viewpoints(text: str | None) -> tuple[str, ...] | None:
    """`--viewpoints v0,v1` -> `("v0", "v1")`; None when not given."""
    if text is None:
        return None
    vps = tuple(v.strip() for v in text.split(",") if v.strip())
    if not vps:
        raise UsageError("--viewpoints needs at least one viewpoint id, e.g. v0,v1")
    return vps


def names(flag: str, value: str, known) -> tuple[str, ...]:
    """The comma-separated names of `flag`, each one of `known`."""
    names = tuple(n.strip() for n in value.split(","))
    if not names or any(n not in known for n in names):
        raise UsageError(f"{flag} must name some of {', '.join(known)}, not {value!r}")
    return names


class _Deprecated(argparse.Action):
    """An old spelling of an option: it still works, and says what replaces it."""

    def __init__(self, *args, instead: str, **kwargs):
        super().__init__(*args, **kwargs)
        self.instead = instead

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: {option_string} is deprecated: use {self.instead}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_seed_arguments(parser, seeds_help: str, default: int = 5) -> None:
    """`--seeds K` seeds from `--seed S` (`--repeats K`: the old spelling of
    `--seeds`, kept working for one release)."""
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--seeds", type=int, default=default, metavar="K", help=seeds_help)
    parser.add_argument(
        "--repeats", type=int, dest="seeds", action=_Deprecated, instead="--seeds",
        help=argparse.SUPPRESS,
    )  # fmt: skip


def seeds(args) -> tuple[int, ...]:
    """The seeds `--seed S --seeds K` name: S, S+1, ..., S+K-1."""
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, not {args.seeds}")
    return tuple(range(args.seed, args.seed + args.seeds))


def sweep_study_config(args, tiny, full):
    """A sweep study's configuration: `tiny(seeds)` with `--tiny`, else
    `full()`, its `base` run on the seeds the flags name."""
    from dataclasses import replace

    chosen = seeds(args)
    config = tiny(chosen) if args.tiny else full()
    return replace(config, base=replace(config.base, seeds=chosen))


def add_engine_arguments(parser) -> None:
    """A sweep's engine (`reports.sweep.engine`): where its tasks run."""
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes of the embedded Dask cluster (default: one per "
                             "core; 0: in this process)")  # fmt: skip
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="an existing Dask scheduler, tcp://HOST:PORT (default: "
                             "$MIRROR_SCHEDULER; without it the cluster is embedded)")  # fmt: skip
    parser.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="JAX's compilation cache (default: ~/.cache/mirror-neurons/jax)",
    )


def on_engine(args, run):
    """`run(engine)` on the engine the flags name; its rules spelled as the flags."""
    from mirror_neurons.reports.sweep.engine import EngineError, EngineSettings

    try:
        engine = EngineSettings(workers=args.workers, scheduler=args.scheduler, cache=args.cache)
        return run(engine)
    except EngineError as err:
        raise UsageError(err.spelled(lambda name: f"--{name}")) from None


def add_sweep_arguments(parser, seeds_help: str) -> None:
    """What every study run on the sweep's engine takes: its folder, seeds,
    the tiny configuration, the engine and --json."""
    parser.add_argument("--out", required=True, help="folder to write (a run there is resumed)")
    add_seed_arguments(parser, seeds_help)
    parser.add_argument("--tiny", action="store_true", help="a tiny configuration (for tests)")
    add_engine_arguments(parser)
    add_json(parser)
