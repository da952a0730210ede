"""``lerobot-tact record``: scripted teleoperation recorded as a LeRobotDataset (v3)."""

from __future__ import annotations

import argparse
import sys

from lerobot_tact.commands.arg_types import float_list
from lerobot_tact.envs.registration import TASK_GYM_IDS
from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``record`` subcommand."""
    p = subparsers.add_parser("record", help="record scripted demonstrations into a LeRobotDataset")
    p.add_argument(
        "--task", default=TASK_GYM_IDS["reorient"], help="gym task id, or reorient / lift / carry / bag_hug"
    )
    p.add_argument(
        "--positions", type=float_list, default=[-0.1, 0.0, 0.1], help="box positions p [m], e.g. -0.1,0,0.1"
    )
    p.add_argument("--episodes-per-position", type=int, default=10, help="demonstrations kept per position")
    p.add_argument("--repo-id", required=True, help="dataset repo id, e.g. local/kaleido_box_reorient")
    p.add_argument("--root", default=None, help="dataset folder (default: $HF_LEROBOT_HOME/<repo-id>)")
    p.add_argument("--keep-failures", action="store_true", help="also keep failed demonstrations")
    p.add_argument("--seed", type=int, default=0, help="base operator seed")
    p.add_argument("--max-steps", type=int, default=150, help="episode length cap [env steps at 10 Hz]")
    p.add_argument("--tactile-mode", default="touch_proximity", choices=["touch_proximity", "touch"])
    p.add_argument(
        "--box-widths",
        type=float_list,
        default=None,
        help="lift/carry only: box widths [m] cycled over the episodes, e.g. 0.21,0.27,0.44 (else random)",
    )
    p.add_argument(
        "--position-jitter",
        type=float,
        default=0.0,
        help="place each box up to this far [m] from its position, uniformly (a human placing it); default 0",
    )
    p.add_argument(
        "--control-hz",
        type=int,
        default=DEFAULT_CONTROL_HZ,
        help="whole-body controller rate [Hz]: 500 (the paper's), 250, 100 or 50 (faster to record)",
    )
    p.add_argument("--no-video", action="store_true", help="store the head camera as images, not video")
    p.add_argument("--push-to-hub", action="store_true", help="push with LeRobot's push_to_hub when done")
    p.add_argument(
        "--tracker-log",
        default=None,
        help="also write the kept episodes' human poses as a tracker log (JSON lines) for tracker-replay",
    )
    return p


def run(args) -> int:
    """Record, print a summary, optionally push.

    Ctrl-C, SIGTERM and SIGHUP finish the save in progress (the episode being simulated is dropped), print
    one line with the episodes kept and exit with ``128 + signal number``; rerunning the command resumes.
    """
    from lerobot_tact.crash_safe import Interrupted
    from lerobot_tact.recording import record

    try:
        s = record(
            args.task,
            args.positions,
            args.episodes_per_position,
            args.repo_id,
            args.root,
            keep_failures=args.keep_failures,
            seed=args.seed,
            max_steps=args.max_steps,
            video=not args.no_video,
            tactile_mode=args.tactile_mode,
            box_widths=args.box_widths,
            position_jitter=args.position_jitter,
            env_kwargs={"control_hz": args.control_hz},
            tracker_log=args.tracker_log,
        )
    except Interrupted as e:
        print(
            f"lerobot-tact record: stopped by {e.name}: {e.total_episodes} episodes kept in {e.root} "
            f"({e.summary.kept} saved by this run); rerun the same command to resume",
            file=sys.stderr,
        )
        return 128 + e.signum
    print(
        f"kept {s.kept}, rejected {s.rejected}, operator success {100 * s.success_rate:.0f}% "
        f"of {s.attempts} attempts, {s.seconds:.0f} s; per position: {s.per_position}"
    )
    if args.tracker_log:
        print(
            f"tracker log of the kept episodes: {args.tracker_log} (stream it: lerobot-tact tracker-replay)"
        )
    if args.push_to_hub:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        LeRobotDataset(args.repo_id, root=args.root).push_to_hub()
    return 0
