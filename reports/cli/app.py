"""The `mirror` parser, assembled from its command groups, and `main`, which
runs a command and turns its failure into an exit status: 0 done, 2 bad
input (one line naming the file and the rule broken, or the optional
package a route needs and lacks), 1 anything else (one
line; the traceback with `--traceback` or `MIRROR_TRACEBACK=1`)."""

from __future__ import annotations

import argparse
import os
import sys
import traceback

from mirror_neurons.data.landmarks import EstimatorMissing
from mirror_neurons.data.recording import RecordingError
from mirror_neurons.reports.cli import models, recordings, reproduce, study, tools
from mirror_neurons.reports.cli.common import UsageError

#: The command groups, in the order `mirror --help` lists their commands;
#: each module declares its commands' options beside their handlers.
GROUPS = (recordings, models, reproduce, study, tools)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mirror", description="The mirror command line.")
    p.add_argument(
        "--traceback",
        action="store_true",
        help="on an internal error (exit 1), print its traceback too (default: one line; "
        "also MIRROR_TRACEBACK=1)",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    command = " ".join(filter(None, (args.command, getattr(args, "study", None))))
    try:
        args.func(args)
    except (RecordingError, UsageError, EstimatorMissing) as err:
        print(f"mirror {command}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mirror {command}: interrupted", file=sys.stderr)
        return 1
    except Exception as err:  # noqa: BLE001 - the last line of defence prints, then exits 1
        if args.traceback or os.environ.get("MIRROR_TRACEBACK") == "1":
            traceback.print_exc(file=sys.stderr)
        print(f"mirror {command}: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0
