"""Success rate of a scripted operator over object positions (and, for lift and carry, box widths).

    python examples/operator_sweep.py                    # reorient: p = -0.2..0.2 step 0.02, seeds 0 and 1
    python examples/operator_sweep.py --seeds 0,1,2 --out outputs/operator_sweep.json
    python examples/operator_sweep.py --task lift        # p = -0.04..0.04 step 0.02 x the paper's 3 widths
    python examples/operator_sweep.py --task carry --seeds 0
    python examples/operator_sweep.py --task carry --seeds 0 --control-hz 100   # controller at 100 Hz
    python examples/operator_sweep.py --task bag_hug --seeds 0,1,2,3   # the soft bag: p = -0.1..0.1 step 0.05
    python examples/operator_sweep.py --task bag_hug --seeds 0 --view  # and how much of it the camera sees

Prints one line per position (and width) and the totals at the study's training positions and over all; with
``--out`` also writes every episode's outcome as JSON. ``--view`` adds what the head camera sees
(``KaleidoBoxEnv.head_view``): the share of the frame the object fills at the start (the env reset again
with the episode's seed and options) and at the end, and the share the arms fill at the end.
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import lerobot_tact  # noqa: F401  (gym ids)
from lerobot_tact.envs.registration import TASK_GYM_IDS
from lerobot_tact.envs.scene import LIFT_BOX_WIDTHS
from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ
from lerobot_tact.study import (
    BAG_EVAL_POSITIONS,
    BAG_TRAIN_POSITIONS,
    EVAL_POSITIONS,
    LIFT_EVAL_POSITIONS,
    LIFT_TRAIN_POSITIONS,
    TRAIN_POSITIONS,
)
from lerobot_tact.teleop.scripted import BagHugOperator, LiftOperator, ReorientOperator, run_episode

TASKS = {
    # task: (gym id, operator, positions, training positions, widths, episode cap [steps])
    "reorient": (TASK_GYM_IDS["reorient"], ReorientOperator, EVAL_POSITIONS, TRAIN_POSITIONS, (None,), 150),
    "lift": (TASK_GYM_IDS["lift"], LiftOperator, LIFT_EVAL_POSITIONS, LIFT_TRAIN_POSITIONS, None, 150),
    "carry": (TASK_GYM_IDS["carry"], LiftOperator, LIFT_EVAL_POSITIONS, LIFT_TRAIN_POSITIONS, None, 300),
    "bag_hug": (
        TASK_GYM_IDS["bag_hug"],
        BagHugOperator,
        BAG_EVAL_POSITIONS,
        BAG_TRAIN_POSITIONS,
        (None,),
        300,
    ),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="reorient", choices=sorted(TASKS))
    ap.add_argument("--seeds", default="0,1", help="operator seeds per position")
    ap.add_argument("--out", default=None, help="JSON file for the per-episode outcomes")
    ap.add_argument("--control-hz", type=int, default=DEFAULT_CONTROL_HZ, help="controller rate [Hz]")
    ap.add_argument("--view", action="store_true", help="also what the head camera sees of object and arms")
    args = ap.parse_args()
    gym_id, operator_cls, positions, train_positions, widths, steps = TASKS[args.task]
    widths = widths or tuple(sorted(LIFT_BOX_WIDTHS.values()))
    seeds = [int(s) for s in args.seeds.split(",")]
    env = gym.make(f"lerobot_tact/{gym_id}", max_episode_steps=steps, control_hz=args.control_hz)
    rows = []
    for w in widths:
        for p in positions:
            options = {"box_position": p} | ({"box_width": w} if w else {})
            for s in seeds:
                op = operator_cls(env.unwrapped, np.random.default_rng(10_000 + s))
                frames, info = run_episode(env, op, seed=10_000 + s, options=options, max_steps=steps)
                rows.append(
                    {
                        "p": p,
                        "width": w,
                        "seed": s,
                        "success": bool(info["is_success"]),
                        "steps": len(frames),
                        "failure_reason": info.get("failure_reason", ""),
                        "episode_options": dict(env.unwrapped.episode_options),
                        "perception_error": op.box.error.round(4).tolist(),
                        "events": op.events,
                    }
                )
                if args.view:
                    end = env.unwrapped.head_view()
                    env.reset(seed=10_000 + s, options=options)
                    rows[-1]["head_view"] = {"start": env.unwrapped.head_view(), "end": end}
            mine = [r for r in rows if r["p"] == p and r["width"] == w]
            reasons = sorted({r["failure_reason"] or "timeout" for r in mine if not r["success"]})
            label = f"p = {p:+.2f} m" + (f", width {w:.2f} m" if w else "")
            view = ""
            if args.view:
                view = "  object / arms in the frame, start -> end: " + ", ".join(
                    f"{_share(r, 'start', 'object'):.0%} / {_share(r, 'start', 'arms'):.0%} -> "
                    f"{_share(r, 'end', 'object'):.0%} / {_share(r, 'end', 'arms'):.0%}"
                    for r in mine
                )
            print(
                f"{label}: {sum(r['success'] for r in mine)}/{len(mine)}"
                + (f"  ({', '.join(reasons)})" if reasons else "")
                + view,
                flush=True,
            )
    train = [r["success"] for r in rows if any(np.isclose(r["p"], q) for q in train_positions)]
    recovered = sum(any(k in e for _, e in r["events"] for k in ("missed", "re-grip")) for r in rows)
    print(
        f"training positions: {sum(train)}/{len(train)};"
        f" all {len(positions)} positions: {sum(r['success'] for r in rows)}/{len(rows)};"
        f" episodes with a recovery (missed search, re-grip): {recovered}"
    )
    if args.view:
        parts = []
        for when in ("start", "end"):
            for what in ("object", "arms"):
                v = np.array([_share(r, when, what) for r in rows])
                parts.append(f"{what} at the {when} {np.median(v):.0%} ({v.min():.0%}-{v.max():.0%})")
        print("share of the head frame, median (range): " + "; ".join(parts))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


def _share(row: dict, when: str, what: str) -> float:
    view = row["head_view"][when]
    return view[what] / view["frame"]


if __name__ == "__main__":
    main()
