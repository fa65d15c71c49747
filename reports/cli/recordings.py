"""`mirror simulate` and `mirror inspect`: making and reading recordings."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from mirror_neurons.data.reach import REACHES
from mirror_neurons.data.sensor import SENSORS
from mirror_neurons.data.simulate import FRAME_FORMATS
from mirror_neurons.data.world import WORLDS
from mirror_neurons.reports.cli.common import (
    UsageError,
    add_json,
    emit,
    refuse_existing,
    spelled_as_flags,
    table,
)


def cmd_simulate(args) -> None:
    from mirror_neurons.data.recording import load_recording, summarize
    from mirror_neurons.data.simulate import SimulationConfig, simulate

    if args.babble is None:
        args.babble = SimulationConfig.n_babble
    for flag, value, least in (("--trials", args.trials, 1), ("--babble", args.babble, 0),
                               ("--frames", args.frames, 2)):  # fmt: skip
        if value < least:
            raise UsageError(f"{flag} must be >= {least}, not {value}")
    sphere = max(args.trials // 2, 1)
    config = spelled_as_flags(
        SimulationConfig.world,
        args.world,
        trials=(("small_sphere", sphere), ("large_sphere", sphere), ("box", args.trials)),
        n_babble=args.babble,
        demo_frames=args.frames,
        babble_frames=max(args.frames + 5, 2),
        write_masks=args.masks,
        frame_format=args.frame_format,
        sensor=args.sensor,
        self_both_grips=args.self_both_grips,
        reach=args.reach,
        anticipation=args.anticipation,
        preshape_molding=args.preshape_molding,
        object_occludes=not args.object_behind,
    )
    refuse_existing(args.out, args.force)
    t0 = time.perf_counter()
    out = simulate(args.out, seed=args.seed, config=config, workers=args.workers, force=args.force)
    elapsed = time.perf_counter() - t0
    summary = summarize(load_recording(out, check_frames=True))
    summary.update(seconds=round(elapsed, 2), seed=args.seed, truth=str(out / "truth"))
    emit(args, summary, human_summary(f"simulated {out} in {elapsed:.1f} s (seed {args.seed})"))


def human_summary(title: str) -> Callable[[dict], str]:
    def fmt(s: dict) -> str:
        parts = [
            title,
            f"  sequences {s['n_sequences']}, frames {s['n_frames']}, "
            f"with glove {s['with_motor']}, without {s['without_motor']}",
        ]
        sections = (
            ("by_role", "by role"),
            ("by_grasp_object", "demonstrations"),
            ("own_by_grasp_object", "the learner's own grasps"),
            ("by_viewpoint", "by viewpoint"),
            ("by_camera", "by camera"),
        )
        for key, name in sections:
            counts = s[key]
            if not counts and key == "own_by_grasp_object":
                continue  # a recording of format 1, or without them
            if key == "by_viewpoint" and len(counts) > 12:
                # Self-observation comes from many one-off viewpoints: fold them.
                common = {k: v for k, v in counts.items() if v > 2}
                rest = [v for v in counts.values() if v <= 2]
                counts = common | {f"{len(rest)} other viewpoints": sum(rest)}
            parts.append(table(counts, name))
        return "\n".join(parts)

    return fmt


def cmd_inspect(args) -> None:
    from mirror_neurons.data.recording import load_recording, summarize

    summary = summarize(load_recording(args.recording))
    summary["valid"] = True
    emit(args, summary, human_summary(f"{args.recording}: valid recording (format version 1)"))


def add_sensor_argument(parser) -> None:
    """`--sensor`: how the camera's read noise is drawn (`data/sensor.py`)."""
    parser.add_argument(
        "--sensor",
        choices=SENSORS,
        default=SENSORS[0],
        help=f"how the camera's Gaussian read noise is drawn: {SENSORS[0]} (default), from 16 "
        f"random bits by a table of quantiles, or {SENSORS[1]}, NumPy's float64 Gaussian (the "
        "draws of simulator versions before 7, slower)",
    )


def register(sub) -> None:
    s = sub.add_parser("simulate", help="write a synthetic recording with known ground truth")
    s.add_argument("out")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument(
        "--trials",
        type=int,
        default=12,
        help="box trials per viewpoint (spheres get half); default 12",
    )
    s.add_argument(
        "--babble", type=int, default=None, help="self-observation sequences (default 480)"
    )
    s.add_argument("--frames", type=int, default=15, help="frames per demonstration")
    s.add_argument("--workers", type=int, default=None)
    s.add_argument(
        "--masks",
        action="store_true",
        help="also write the renderer's hand mask of every frame (truth/masks/)",
    )
    s.add_argument(
        "--frame-format",
        choices=FRAME_FORMATS,
        default=FRAME_FORMATS[0],
        help="each sequence's frames as one lossless video (default) or a folder of PNG images",
    )
    add_sensor_argument(s)
    # The default since masks are written only when asked; kept for scripts.
    s.add_argument("--no-masks", action="store_true", help=argparse.SUPPRESS)
    s.add_argument(
        "--self-both-grips",
        action="store_true",
        help="the learner grips both ways people do: half its sequences tuck ring and little "
        "fingers away in a precision grip, half do not",
    )
    s.add_argument(
        "--world",
        choices=tuple(WORLDS),
        default="default",
        help="the world's cameras, people and room: default, or shifted (another lab's: a "
        "training viewpoint behind the shoulder, cameras at several heights, farther, another "
        "lens and image size, another population and light; data/world.py WORLDS)",
    )
    s.add_argument(
        "--reach",
        choices=REACHES,
        default="human",
        help="how hands reach and close: human (default), calibrated on measurements of "
        "people's reaches, or late-closure (simulator versions before 4: one preshape, the "
        "grasp formed in the closing frames)",
    )
    s.add_argument(
        "--anticipation",
        type=float,
        default=1.0,
        metavar="A",
        help="how early a human reach shows its grasp: 1 (default) the measured curve, 0 none "
        "before contact, up to 3 (earlier than people)",
    )
    s.add_argument(
        "--preshape-molding",
        type=float,
        default=0.0,
        metavar="W",
        help="late-closure only: how far each reach's preshape moves toward its grasp's final "
        "posture, in [0, 1] (default 0: one preshape for both grasps)",
    )
    s.add_argument(
        "--object-behind",
        action="store_true",
        help="diagnostic: draw the object behind the hand, so it never hides the fingers",
    )
    s.add_argument("--force", action="store_true", help="replace OUT if it exists")
    add_json(s)
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("inspect", help="validate a recording and show what it holds")
    s.add_argument("recording")
    add_json(s)
    s.set_defaults(func=cmd_inspect)
