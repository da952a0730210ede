"""Success rate of the scripted reorientation operator at the paper's 21 evaluation positions.

    python examples/operator_sweep.py                    # p = -0.2..0.2 step 0.02, seeds 0 and 1
    python examples/operator_sweep.py --seeds 0,1,2 --out outputs/operator_sweep.json

Prints one line per position and the totals at the training positions (-0.1, 0, 0.1) and over all 21; with
``--out`` also writes every episode's outcome as JSON.
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import lerobot_tact  # noqa: F401  (gym ids)
from lerobot_tact.study import EVAL_POSITIONS, TRAIN_POSITIONS
from lerobot_tact.teleop.scripted import ReorientOperator, run_episode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0,1", help="operator seeds per position")
    ap.add_argument("--out", default=None, help="JSON file for the per-episode outcomes")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    env = gym.make("lerobot_tact/KaleidoBoxReorient-v1", max_episode_steps=150)
    rows = []
    for p in EVAL_POSITIONS:
        for s in seeds:
            op = ReorientOperator(env.unwrapped, np.random.default_rng(10_000 + s))
            frames, info = run_episode(env, op, seed=10_000 + s, options={"box_position": p})
            rows.append(
                {
                    "p": p,
                    "seed": s,
                    "success": bool(info["is_success"]),
                    "steps": len(frames),
                    "failure_reason": info.get("failure_reason", ""),
                }
            )
        ok = [r["success"] for r in rows if r["p"] == p]
        reasons = sorted({r["failure_reason"] or "timeout" for r in rows if r["p"] == p and not r["success"]})
        print(
            f"p = {p:+.2f} m: {sum(ok)}/{len(ok)}" + (f"  ({', '.join(reasons)})" if reasons else ""),
            flush=True,
        )
    train = [r["success"] for r in rows if any(np.isclose(r["p"], q) for q in TRAIN_POSITIONS)]
    print(
        f"training positions: {sum(train)}/{len(train)};"
        f" all 21 positions: {sum(r['success'] for r in rows)}/{len(rows)}"
    )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
