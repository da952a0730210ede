"""``lerobot-tact reproduce``: the paper's simulation study, end to end and resumable."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``reproduce`` subcommand."""
    from lerobot_tact.study import PRESETS, STAGES

    p = subparsers.add_parser(
        "reproduce",
        help=(
            "record, train every policy with lerobot-train, evaluate at the 21 positions,"
            " write tables and plots"
        ),
    )
    p.add_argument("--preset", default="quick", choices=sorted(PRESETS), help="study size (see README)")
    p.add_argument("--out", default=None, help="output folder (default: outputs/reproduce/<preset>)")
    p.add_argument("--jobs", type=int, default=1, help="parallel evaluation processes")
    p.add_argument("--stages", default=",".join(STAGES), help=f"comma-separated subset of {','.join(STAGES)}")
    p.add_argument(
        "--policies", default=None, help="comma-separated subset of the preset's policies (default: all)"
    )
    p.add_argument(
        "--control-hz",
        type=int,
        default=None,
        help="whole-body controller rate [Hz] for recording and evaluation: 500 (default, the paper's), 250,"
        " 100 or 50; a run's output folder keeps one rate",
    )
    return p


def run(args) -> int:
    """Run the stages; a rerun skips finished work."""
    import dataclasses

    from lerobot_tact.errors import TactError
    from lerobot_tact.study import PRESETS, Study

    preset = PRESETS[args.preset]
    if args.policies is not None:
        chosen = [p.strip() for p in args.policies.split(",") if p.strip()]
        bad = [p for p in chosen if p not in preset.policies]
        if bad or not chosen:
            raise TactError(
                f"--policies {args.policies!r}: valid are the {args.preset!r} preset's"
                f" {', '.join(preset.policies)}"
            )
        preset = dataclasses.replace(preset, policies=tuple(chosen))
    if args.control_hz is not None:
        preset = dataclasses.replace(preset, control_hz=args.control_hz)
    out = args.out or f"outputs/reproduce/{args.preset}"
    study = Study(preset, out, jobs=args.jobs, log=lambda m: print(m, flush=True))
    study.run([s.strip() for s in args.stages.split(",") if s.strip()])
    if (study.out / "results.md").is_file():
        print(f"results: {study.out / 'results.md'}")
    return 0
