"""Arm target paths shared by the MuJoCo controller tests."""

from __future__ import annotations

import numpy as np

from lerobot_tact.controllers.retargeting import ArmTarget, ArmTargets
from lerobot_tact.teleop.scripted import elbow_position

EIGHT_CENTRE = np.array([0.36, 0.24, 0.22])
"""Left wrist centre of the figure-eight (pelvis frame) [m]; the right one is mirrored."""


def figure_eight_action(ctrl, t: float) -> np.ndarray:
    """The (26,) human action whose retargeted wrists trace a figure-eight at the workspace edge at t [s].

    A 2 s ramp from the rest pose to the path's centre, then a 0.16 m x 0.12 m figure-eight (lateral x
    vertical, 4 s period) 0.42-0.50 m from the shoulders; elbows from the arm geometry, wrists level.
    """
    rest = ctrl.retargeter.map(ctrl.rest_action)
    w = 2 * np.pi * max(t - 2.0, 0.0) / 4.0
    ramp = min(t / 2.0, 1.0)
    sides = {}
    for side, ys in (("left", 1.0), ("right", -1.0)):
        centre = EIGHT_CENTRE * np.array([1.0, ys, 1.0])
        eight = np.array([0.0, ys * 0.08 * np.sin(w), 0.06 * np.sin(2 * w)])
        r, arm = rest.side(side), ctrl.robot_arms[side]
        wrist = r.wrist + ramp * (centre + eight - r.wrist)
        shoulder = np.asarray(arm.shoulder)
        elbow = elbow_position(shoulder, wrist, arm.upper_arm_length, arm.forearm_length, side[0])
        sides[side] = ArmTarget(elbow=elbow, wrist=wrist, wrist_rot=np.eye(3), gripper_opening=np.array(1.0))
    return ctrl.retargeter.inverse_map(ArmTargets(**sides)).astype(np.float32)


def track_wrist_residuals(ctrl, worst: dict[str, float]) -> None:
    """Update ``worst`` (name -> largest so far [m]) with the IK's current wrist position residuals."""
    for name, err in ctrl.ik.residuals().items():
        if name.endswith("wrist"):
            worst[name] = max(worst.get(name, 0.0), err)
