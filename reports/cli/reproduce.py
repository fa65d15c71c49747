"""`mirror reproduce`: the study's Table 2 end to end, with a report."""

from __future__ import annotations

from mirror_neurons.data.reach import REACHES
from mirror_neurons.data.world import WORLDS
from mirror_neurons.reports.cli.common import (
    add_engine_arguments,
    add_json,
    add_seed_arguments,
    emit,
    on_engine,
    seeds,
)
from mirror_neurons.reports.cli.recordings import add_sensor_argument


def cmd_reproduce(args) -> None:
    from dataclasses import replace

    from mirror_neurons.reports.studies.experiments import TINY, ReproduceConfig
    from mirror_neurons.reports.studies.reproduce import reproduce

    base = TINY if args.tiny else ReproduceConfig()
    config = replace(
        base,
        seeds=seeds(args),
        simulation=replace(
            base.simulation, reach=args.reach, sensor=args.sensor, **WORLDS[args.world]
        ),
    )
    summary = on_engine(args, lambda engine: reproduce(args.out, config, engine))
    emit(args, summary, lambda s: _human_reproduce(s, args.out))


def _human_reproduce(s: dict, out: str) -> str:
    lines = [
        f"wrote {out}/report.md, {out}/results.json and {out}/figures/",
        f"{'':6} {'train':>7} {'test':>13} {'study':>6}",
    ]
    for name, e in s["experiments"].items():
        lines.append(
            f"Exp {name:<3} {e['train_accuracy']:7.3f} {e['test_accuracy']:7.3f} ± "
            f"{e['test_accuracy_sd']:.3f} {e['study']['test_accuracy']:6.2f}"
        )
    return "\n".join(lines)


def register(sub) -> None:
    s = sub.add_parser("reproduce", help="the study's four experiments end to end, with a report")
    s.add_argument("--out", default="out/reproduce")
    add_seed_arguments(s, "seeds to repeat over")
    s.add_argument("--tiny", action="store_true", help="a tiny configuration (for tests)")
    s.add_argument(
        "--reach",
        choices=REACHES,
        default="human",
        help="the world's reach (see mirror simulate --reach); default human",
    )
    s.add_argument(
        "--world",
        choices=tuple(WORLDS),
        default="default",
        help="the world's cameras, people and room (see mirror simulate --world); default default",
    )
    add_sensor_argument(s)
    add_engine_arguments(s)
    add_json(s)
    s.set_defaults(func=cmd_reproduce)
