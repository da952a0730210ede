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
    return p


def run(args) -> int:
    """Run the stages; a rerun skips finished work."""
    from lerobot_tact.study import PRESETS, Study

    out = args.out or f"outputs/reproduce/{args.preset}"
    study = Study(PRESETS[args.preset], out, jobs=args.jobs, log=lambda m: print(m, flush=True))
    study.run([s.strip() for s in args.stages.split(",") if s.strip()])
    if (study.out / "results.md").is_file():
        print(f"results: {study.out / 'results.md'}")
    return 0
