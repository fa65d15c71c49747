"""`mirror contact-sheet` and `mirror bench`: a look at the world, and its speed."""

from __future__ import annotations

from mirror_neurons.reports.cli.common import UsageError, add_json, emit


def cmd_contact_sheet(args) -> None:
    from mirror_neurons.reports.render.contact_sheet import write_contact_sheet

    path = write_contact_sheet(args.out, seed=args.seed)
    emit(args, {"contact_sheet": str(path)}, lambda p: f"wrote {p['contact_sheet']}")


def cmd_bench(args) -> None:
    from dataclasses import fields

    from mirror_neurons.reports.bench import BenchOptions, MissingPeer, run_benchmarks
    from mirror_neurons.reports.bench.against import PeerError

    options = BenchOptions(**{f.name: getattr(args, f.name) for f in fields(BenchOptions)})
    if options.against is not None and options.sweep:
        raise UsageError("--against and --sweep are two benchmarks: give one of them")
    try:
        results, text = run_benchmarks(options)
    except (MissingPeer, PeerError) as err:
        raise UsageError(str(err)) from None
    emit(args, results, lambda _: text)


def register(sub) -> None:
    s = sub.add_parser("contact-sheet", help="PNG of final grasp frames across viewpoints")
    s.add_argument("out")
    s.add_argument("--seed", type=int, default=0)
    add_json(s)
    s.set_defaults(func=cmd_contact_sheet)

    s = sub.add_parser("bench", help="speed benchmarks, printed as ratios against peers")
    s.add_argument("--frames", type=int, default=3000, help="frames for the feature benchmark")
    s.add_argument("--skip-simulate", action="store_true", help="a small recording instead")
    s.add_argument(
        "--recording",
        default=None,
        metavar="DIR",
        help="benchmark on this recording (no simulation timed)",
    )
    s.add_argument("--skip-model", action="store_true", help="only the data benchmarks")
    s.add_argument(
        "--sweep",
        action="store_true",
        help="only the sweep: reproduce from nothing in-process against the cluster",
    )
    s.add_argument(
        "--against",
        default=None,
        metavar="REV",
        help="only the reproduce from nothing, this package beside commit REV of its git history",
    )
    s.add_argument(
        "--tiny", action="store_true", help="with --sweep or --against: the tiny reproduce"
    )
    s.add_argument(
        "--unpinned",
        action="store_true",
        help="with --sweep: also the cluster with its workers not pinned to cores",
    )
    s.add_argument(
        "--warm",
        action="store_true",
        help="with --sweep: also a second run on the cluster, its compilation cache kept",
    )
    add_json(s)
    s.set_defaults(func=cmd_bench)
