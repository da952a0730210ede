"""Largest push on the pelvis the standing robot survives, with and without DCM feedback, side by side.

The reorientation env with the arms at rest, its table made non-colliding and its box moved to the floor 3 m
away (so that a forward push is not caught by the table, and no task outcome ends the trial); a horizontal
force on the pelvis for 0.2 s (two env steps, as in the test suite's 10 N s push), then 4 s at rest.
Survived = no fall in those 4.2 s (``info["fall"]``: pelvis low or tilted past 40 deg, or a body other than
the feet on the floor). For each direction and each DCM setting, the largest survived impulse is found by
bisection to ``--resolution`` N s (the outcome is taken as monotone in the impulse; a robot that falls within
the 4.2 s unpushed is reported as such). "Without DCM feedback" is ``DcmFeedbackParams(enabled=False)``: the
control ZMP is the planned one plus the feed-forward, with no term in the measured DCM; everything else
(preview control, foot damping, IK) is the same.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_push.py
    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_push.py --max 60 --resolution 0.5
    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_push.py --control-hz 100   # the controller at 100 Hz
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from lerobot_tact.controllers.dcm_feedback import DcmFeedbackParams
from lerobot_tact.envs import names
from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ

PUSH_S = 0.2  # push duration [s] (two env steps)
AFTER_STEPS = 40  # 4 s at rest after the push
DIRECTIONS = {"forward": (1.0, 0.0), "backward": (-1.0, 0.0), "sideways": (0.0, 1.0)}


def survives(env: KaleidoBoxEnv, impulse: float, direction: tuple[float, float], dcm: bool) -> bool:
    """One push of ``impulse`` N s along ``direction`` from standing; True if the robot does not fall."""
    env.reset(seed=0, options={"box_position": 0.2})
    m, d = env.model, env.data
    box = m.jnt_qposadr[m.joint(names.BOX_JOINT).id]
    d.qpos[box : box + 3] = (3.0, 3.0, 0.5)  # on the floor, far away
    mujoco.mj_forward(m, d)
    env.controller.walking.set_dcm_params(DcmFeedbackParams(enabled=dcm))
    pelvis = m.body(names.BASE_BODY).id
    force = impulse / PUSH_S * np.array([*direction, 0.0])
    push_steps = round(PUSH_S / 0.1)
    try:
        for k in range(push_steps + AFTER_STEPS):
            d.xfrc_applied[pelvis, :3] = force if k < push_steps else 0.0
            _, _, _, _, info = env.step(env.rest_action)  # the bare env: stepping on after a task outcome
            if info["fall"] or info.get("sim_unstable"):
                return False
    finally:
        d.xfrc_applied[pelvis, :3] = 0.0
    return True


def largest_survived(env, direction, dcm: bool, hi: float, resolution: float) -> float | None:
    """Bisection on the impulse: the largest survived [N s], or None if the robot falls unpushed."""
    if not survives(env, 0.0, direction, dcm):
        return None
    if survives(env, hi, direction, dcm):
        return hi
    lo = 0.0
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if survives(env, mid, direction, dcm):
            lo = mid
        else:
            hi = mid
    return lo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max", type=float, default=60.0, help="largest impulse tried [N s]")
    ap.add_argument("--resolution", type=float, default=1.0, help="bisection resolution [N s]")
    ap.add_argument("--directions", default="forward,backward,sideways")
    ap.add_argument("--control-hz", type=int, default=DEFAULT_CONTROL_HZ, help="controller rate [Hz]")
    args = ap.parse_args()
    if not (args.max > 0 and args.resolution > 0):
        ap.error(f"--max {args.max} and --resolution {args.resolution} must be > 0 [N s]")
    chosen = args.directions.split(",")
    unknown = set(chosen) - set(DIRECTIONS)
    if unknown:
        ap.error(f"unknown directions {sorted(unknown)}; valid: {', '.join(DIRECTIONS)}")
    env = KaleidoBoxEnv(task="reorient", control_hz=args.control_hz)
    env.reset(seed=0)
    table = env.model.body(names.TABLE_BODY).id
    geoms = env.model.geom_bodyid == table
    env.model.geom_contype[geoms] = env.model.geom_conaffinity[geoms] = 0  # this process's model only
    t0 = time.perf_counter()
    print(
        f"largest survived 0.2 s push on the pelvis [N s], bisection to {args.resolution} N s,"
        f" controller at {env.control_hz} Hz:"
    )
    print(f"{'direction':10} {'with DCM':>9} {'without':>16}")

    def fmt(x: float | None) -> str:
        return "falls unpushed" if x is None else f"{x:.1f}"

    for name in chosen:
        got = {
            dcm: largest_survived(env, DIRECTIONS[name], dcm, args.max, args.resolution)
            for dcm in (True, False)
        }
        print(f"{name:10} {fmt(got[True]):>9} {fmt(got[False]):>16}", flush=True)
    env.close()
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
