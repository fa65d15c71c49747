"""The `mirror` command line (see `shared/spec/cli.md`).

Human-readable output by default; `--json` prints one JSON object on stdout.
Progress goes to stderr. Exit 0 on success, 2 on bad input (one line naming
the file and the rule broken), 1 on anything else.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

from mirror_neurons.data.recording import RecordingError


class UsageError(ValueError):
    """Bad input from the user (exit 2)."""


def _emit(args, payload: dict, human: Callable[[dict], str]) -> None:
    if getattr(args, "json", False):
        json.dump(payload, sys.stdout, indent=1, sort_keys=True)
        sys.stdout.write("\n")
    else:
        print(human(payload))


def _table(counts: dict, title: str) -> str:
    lines = [f"  {title}:"]
    for k, v in counts.items():
        lines.append(f"    {k or '(none)':<28} {v:>6}")
    return "\n".join(lines)


def cmd_simulate(args) -> None:
    from mirror_neurons.data.recording import load_recording, summarize
    from mirror_neurons.data.simulate import SimulationConfig, simulate

    if args.trials < 1 or args.babble < 0 or args.frames < 2:
        raise UsageError("--trials must be >= 1, --babble >= 0 and --frames >= 2")
    sphere = max(args.trials // 2, 1)
    config = SimulationConfig(
        trials=(("small_sphere", sphere), ("large_sphere", sphere), ("box", args.trials)),
        n_babble=args.babble,
        demo_frames=args.frames,
        babble_frames=max(args.frames + 5, 2),
        write_masks=not args.no_masks,
    )
    t0 = time.perf_counter()
    try:
        out = simulate(args.out, seed=args.seed, config=config, workers=args.workers,
                       force=args.force)  # fmt: skip
    except FileExistsError as err:
        raise UsageError(str(err)) from None
    elapsed = time.perf_counter() - t0
    summary = summarize(load_recording(out, check_frames=True))
    summary.update(seconds=round(elapsed, 2), seed=args.seed, truth=str(out / "truth"))
    _emit(args, summary, _human_summary(f"simulated {out} in {elapsed:.1f} s (seed {args.seed})"))


def _human_summary(title: str) -> Callable[[dict], str]:
    def fmt(s: dict) -> str:
        parts = [title, f"  sequences {s['n_sequences']}, frames {s['n_frames']}, "
                 f"with glove {s['with_motor']}, without {s['without_motor']}"]  # fmt: skip
        sections = (("by_role", "by role"), ("by_grasp_object", "demonstrations"),
                    ("by_viewpoint", "by viewpoint"), ("by_camera", "by camera"))  # fmt: skip
        for key, name in sections:
            counts = s[key]
            if key == "by_viewpoint" and len(counts) > 12:
                # Self-observation comes from many one-off viewpoints: fold them.
                common = {k: v for k, v in counts.items() if v > 2}
                rest = [v for v in counts.values() if v <= 2]
                counts = common | {f"{len(rest)} other viewpoints": sum(rest)}
            parts.append(_table(counts, name))
        return "\n".join(parts)

    return fmt


def cmd_inspect(args) -> None:
    from mirror_neurons.data.recording import load_recording, summarize

    summary = summarize(load_recording(args.recording))
    summary["valid"] = True
    _emit(args, summary, _human_summary(f"{args.recording}: valid recording (format version 1)"))


def cmd_contact_sheet(args) -> None:
    from mirror_neurons.reports.contact_sheet import write_contact_sheet

    path = write_contact_sheet(args.out, seed=args.seed)
    _emit(args, {"contact_sheet": str(path)}, lambda p: f"wrote {p['contact_sheet']}")


def cmd_bench(args) -> None:
    from mirror_neurons.reports.bench import run_benchmarks

    results, text = run_benchmarks(args)
    _emit(args, results, lambda _: text)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mirror", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="write a synthetic recording with known ground truth")
    s.add_argument("out")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--trials", type=int, default=12,
                   help="box trials per viewpoint (spheres get half); default 12")  # fmt: skip
    s.add_argument("--babble", type=int, default=160, help="self-observation sequences")
    s.add_argument("--frames", type=int, default=15, help="frames per demonstration")
    s.add_argument("--workers", type=int, default=None)
    s.add_argument("--no-masks", action="store_true", help="skip the ground-truth hand masks")
    s.add_argument("--force", action="store_true", help="replace OUT if it exists")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("inspect", help="validate a recording and show what it holds")
    s.add_argument("recording")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_inspect)

    s = sub.add_parser("contact-sheet", help="PNG of final grasp frames across viewpoints")
    s.add_argument("out")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_contact_sheet)

    s = sub.add_parser("bench", help="speed benchmarks, printed as ratios against peers")
    s.add_argument("--frames", type=int, default=3000, help="frames for the feature benchmark")
    s.add_argument("--skip-simulate", action="store_true")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (RecordingError, UsageError) as err:
        print(f"mirror {args.command}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mirror {args.command}: interrupted", file=sys.stderr)
        return 1
    except Exception as err:  # noqa: BLE001 - the last line of defence prints, then exits 1
        print(f"mirror {args.command}: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
