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
    from lerobot_tact.policies.replay.modeling_replay import ReplayPolicy
    from lerobot_tact.policies.replay.processor_replay import make_replay_pre_post_processors

    episodes = None if args.episodes is None else [int(e) for e in args.episodes.split(",") if e.strip()]
    policy = ReplayPolicy.from_dataset(args.repo_id, args.root, episodes, seed=args.seed)
    policy.save_pretrained(args.output_dir)
    pre, post = make_replay_pre_post_processors(policy.config)
    pre.save_pretrained(args.output_dir)
    post.save_pretrained(args.output_dir)
    print(f"replay policy with {policy.config.num_episodes} demonstrations saved to {args.output_dir}")
    return 0
