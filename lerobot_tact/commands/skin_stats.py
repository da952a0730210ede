"""``lerobot-tact skin-stats``: how much of the e-skin a recording (or a scripted rollout) uses."""

from __future__ import annotations

import argparse
import json


def _numbers(kind: type, what: str):
    """An argparse type: comma-separated ``kind`` values (at least one)."""

    def parse(text: str) -> tuple:
        try:
            values = tuple(kind(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated {what}, got {text!r}") from None
        if not values:
            raise argparse.ArgumentTypeError(f"expected at least one of {what}, got {text!r}")
        return values

    return parse


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``skin-stats`` subcommand."""
    p = subparsers.add_parser(
        "skin-stats",
        help="per-patch touch statistics of a dataset, or the skin's missed contacts in scripted rollouts",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--repo-id", help="dataset repo id, e.g. local/kaleido_box_lift")
    src.add_argument(
        "--rollout", choices=["reorient", "lift", "bag_hug"], help="run the task's scripted operator instead"
    )
    p.add_argument("--root", default=None, help="dataset folder (default: $HF_LEROBOT_HOME/<repo-id>)")
    p.add_argument("--threshold", type=float, default=None, help="active-cell touch level (default 0.05 kPa)")
    p.add_argument(
        "--positions",
        type=_numbers(float, "box positions [m]"),
        default=(0.0,),
        help="rollout: box positions p [m], comma-separated (a negative first one: --positions=-0.1,0)",
    )
    p.add_argument(
        "--seeds",
        type=_numbers(int, "integer seeds"),
        default=(0,),
        help="rollout: operator seeds, comma-separated",
    )
    p.add_argument(
        "--box-widths",
        type=_numbers(float, "box widths [m]"),
        default=(None,),
        help="rollout (lift): box widths [m], comma-separated (default: the env's)",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=150,
        help="rollout: episode cap [env steps of 0.1 s] (the bag hug's scripted episodes end at 130-150)",
    )
    p.add_argument(
        "--log-missed",
        action="store_true",
        help="rollout: list each missed frame's contact points in the link frame",
    )
    p.add_argument("--json", action="store_true", help="print the full report as JSON")
    return p


def run(args) -> int:
    """Print the report."""
    from lerobot_tact import skin_stats

    if args.repo_id is not None:
        stats = skin_stats.dataset_skin_stats(args.repo_id, args.root, args.threshold)
        if args.json:
            print(json.dumps(stats, indent=1))
        else:
            print(f"{stats['frames']} frames, {stats['episodes']} episodes")
            print(skin_stats.format_patch_table(stats))
        return 0
    report = skin_stats.rollout_skin_stats(
        args.rollout,
        args.positions,
        args.seeds,
        args.box_widths,
        max_steps=args.max_steps,
        threshold=args.threshold,
        log_missed=args.log_missed,
    )
    print(json.dumps(report, indent=1))
    return 0
