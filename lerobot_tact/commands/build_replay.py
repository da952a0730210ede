"""``lerobot-tact build-replay``: the paper's Replay baseline as a checkpoint, built from a dataset."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``build-replay`` subcommand."""
    p = subparsers.add_parser(
        "build-replay",
        help="save the Replay baseline (open-loop demonstrations) as a policy checkpoint for lerobot-eval",
    )
    p.add_argument("--repo-id", required=True, help="dataset repo id, e.g. local/kaleido_box_reorient")
    p.add_argument("--root", default=None, help="dataset folder (default: $HF_LEROBOT_HOME/<repo-id>)")
    p.add_argument("--episodes", default=None, help="comma-separated episode indices (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random episode choice")
    p.add_argument("--output-dir", required=True, help="checkpoint folder (use it as --policy.path)")
    return p


def run(args) -> int:
    """Build and save policy, preprocessor and postprocessor."""
    from lerobot.configs.policies import PreTrainedConfig

    from lerobot_tact.training import build_replay

    episodes = None if args.episodes is None else [int(e) for e in args.episodes.split(",") if e.strip()]
    out = build_replay(args.output_dir, args.repo_id, args.root, episodes, seed=args.seed)
    n = PreTrainedConfig.from_pretrained(out).num_episodes
    print(f"replay policy with {n} demonstrations saved to {out}")
    return 0
