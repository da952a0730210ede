"""Whole-body IK cost per control tick: mink ``WholeBodyIK`` vs ``FastWholeBodyIK`` (same QP), side by side.

Both IKs track the same target sequence on the robot-only model (stand keyframe, base held at the keyframe,
the left wrist target moving on a circle and the CoM target swaying, so the QP and its active set change
every tick). They are timed in interleaved rounds (the order alternates between rounds); each round gives
the median and the mean tick time, and the median over rounds is reported, so machine noise hits both
alike. The commands of the two are compared as a sanity check.

    python benchmarks/bench_ik.py                 # 5 rounds of 500 ticks
    python benchmarks/bench_ik.py --rounds 9 --ticks 2000
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from lerobot_tact.controllers.fast_ik import FastWholeBodyIK
from lerobot_tact.controllers.whole_body_ik import IKTargets, WholeBodyIK
from lerobot_tact.envs import names
from lerobot_tact.envs.scene import robot_only_model

DT = 0.002
GRIPPERS = names.GRIPPER_JOINT


def target_sequence(model: mujoco.MjModel, q0: np.ndarray, n: int) -> list[IKTargets]:
    base = IKTargets.reached_at(model, q0, grippers=(0.5, 0.5))
    out = []
    for k in range(n):
        ph = 2.0 * np.pi * k * DT  # 1 Hz
        wrists = dict(base.wrists)
        wrists["l"] = base.wrists["l"] + 0.15 * np.array([1.0 + np.cos(ph), 0.0, np.sin(ph)])
        out.append(
            IKTargets(
                com=base.com + np.array([0.0, 0.02 * np.sin(ph), 0.0]),
                feet=base.feet,
                pelvis_yaw=0.1 * np.sin(ph),
                elbows=base.elbows,
                wrists=wrists,
                wrist_rotations=base.wrist_rotations,
                grippers={"l": 0.5 + 0.5 * np.sin(ph), "r": 0.2},
            )
        )
    return out


def run(ik, base_qpos: np.ndarray, targets: list[IKTargets]) -> tuple[np.ndarray, np.ndarray]:
    """Seconds of every tick of the sequence, and the commands."""
    cmds = np.empty((len(targets), ik.model.nq - 7))
    ticks = np.empty(len(targets))
    clock = time.perf_counter
    for k, tg in enumerate(targets):
        t0 = clock()
        cmds[k] = ik.solve(base_qpos, tg, DT)
        ticks[k] = clock() - t0
    return ticks, cmds


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--ticks", type=int, default=500, help="IK ticks per round and per IK")
    args = parser.parse_args()

    model = robot_only_model()
    q0 = model.key_qpos[0].copy()
    base = q0[:7].copy()
    targets = target_sequence(model, q0, args.ticks)
    iks = {
        "mink": WholeBodyIK(model, q0, gripper_joints=GRIPPERS),
        "fast": FastWholeBodyIK(model, q0, gripper_joints=GRIPPERS),
    }
    for ik in iks.values():  # warm-up (imports, caches, BLAS)
        run(ik, base, targets[:50])

    # Per round: the mean tick, and the median tick (robust to preemption on a busy machine).
    mean: dict[str, list[float]] = {name: [] for name in iks}
    median: dict[str, list[float]] = {name: [] for name in iks}
    max_diff = 0.0
    for r in range(args.rounds):
        cmds = {}
        for name in list(iks) if r % 2 == 0 else list(iks)[::-1]:
            iks[name].reset(q0)  # same start, same targets: the two must give the same commands
            ticks, cmds[name] = run(iks[name], base, targets)
            mean[name].append(float(ticks.mean()) * 1e6)
            median[name].append(float(np.median(ticks)) * 1e6)
        max_diff = max(max_diff, float(np.abs(cmds["mink"] - cmds["fast"]).max()))

    print(
        f"whole-body IK, {args.ticks} ticks x {args.rounds} interleaved rounds, "
        f"nv={model.nv}, dt={DT * 1e3:g} ms"
    )
    print(
        f"  {'':18s} {'median tick':>12s} {'mean tick':>10s}   [us, median over rounds]"
        "   rounds' median ticks"
    )
    for name, label in (("mink", "mink WholeBodyIK"), ("fast", "FastWholeBodyIK")):
        spread = ", ".join(f"{t:.0f}" for t in median[name])
        print(
            f"  {label:18s} {statistics.median(median[name]):12.1f} {statistics.median(mean[name]):10.1f}"
            f"   {'':26s} {spread}"
        )
    ratio_med = statistics.median(median["mink"]) / statistics.median(median["fast"])
    ratio_mean = statistics.median(mean["mink"]) / statistics.median(mean["fast"])
    print(f"  {'speed-up':18s} {ratio_med:11.2f}x {ratio_mean:9.2f}x")
    print(f"  max |command difference| mink vs fast: {max_diff:.2e} rad")


if __name__ == "__main__":
    main()
