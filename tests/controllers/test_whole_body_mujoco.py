"""The whole-body controller in MuJoCo, closed loop: standing, push recovery and tactile admittance.

(Walking in MuJoCo, in the controller's opt-in walking mode, is in ``test_walking_mujoco.py``.)
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import lerobot_tact  # noqa: F401  (gym ids)
from lerobot_tact.teleop.scripted import LiftOperator
from tests.controllers.arm_paths import figure_eight_action, track_wrist_residuals


@pytest.fixture(scope="module")
def env():
    e = gym.make("lerobot_tact/KaleidoBoxReorient-v8", max_episode_steps=10_000)
    yield e.unwrapped
    e.close()


def _sole_positions(base):
    return np.stack([base.data.site(f"{s}_sole").xpos.copy() for s in ("l", "r")])


def test_standing_30_s_keeps_the_pelvis_and_the_feet_in_place(env):
    env.reset(seed=0, options={"box_position": 0.2})
    pelvis = env.data.body("pelvis")
    p0, feet0 = pelvis.xpos.copy(), _sole_positions(env)
    worst = 0.0
    for _ in range(300):  # 30 s
        _, _, _, _, info = env.step(env.rest_action)
        assert not info["fall"]
        worst = max(worst, float(np.linalg.norm((pelvis.xpos - p0)[:2])))
    assert worst < 0.02, worst  # pelvis within 2 cm horizontally the whole time
    assert np.abs(_sole_positions(env) - feet0).max() < 0.005  # no foot slides


@pytest.mark.parametrize("direction", [(1, 0, 0), (-1, 0, 0), (0, 1, 0)])
def test_recovers_from_a_10_Ns_push_on_the_pelvis(env, direction):
    """A 0.2 s push of 10 N s (``benchmarks/bench_push.py`` finds the largest survived)."""
    env.reset(seed=0, options={"box_position": 0.2})
    pel = env.model.body("pelvis").id
    com0 = env.data.subtree_com[pel].copy()
    env.data.xfrc_applied[pel, :3] = 10.0 / 0.2 * np.asarray(direction, float)  # 50 N for 0.2 s
    for _ in range(2):
        env.step(env.rest_action)
    env.data.xfrc_applied[pel, :3] = 0.0
    moved = 0.0
    for _ in range(40):
        _, _, _, _, info = env.step(env.rest_action)
        assert not info["fall"]
        moved = max(moved, float(np.linalg.norm((env.data.subtree_com[pel] - com0)[:2])))
    assert moved > 0.008  # the push did move the robot
    assert np.linalg.norm((env.data.subtree_com[pel] - com0)[:2]) < 0.03  # back over its feet


def _squeeze_contact(admittance: bool) -> tuple[float, float, bool]:
    """Scripted lift of the medium box (forearms squeeze it): peak admittance shift, arm force, success."""
    e = gym.make("lerobot_tact/KaleidoBoxLift-v8", max_episode_steps=150, admittance=admittance)
    base = e.unwrapped
    e.reset(seed=0, options={"box_position": 0.0, "box_width": 0.27})
    op = LiftOperator(base, np.random.default_rng(0))
    op.reset()
    shift = force = 0.0
    for k in range(150):
        _, _, term, trunc, info = e.step(op.act(0.1 * k))
        shift = max(shift, max(float(np.linalg.norm(v)) for v in base.controller.admittance_shifts.values()))
        w = base.skin.patch_wrenches(base.data)
        force = max(
            force, max((float(np.linalg.norm(x.force)) for n, x in w.items() if "upper" not in n), default=0)
        )
        if term or trunc:
            break
    e.close()
    return shift, force, bool(info["is_success"])


def test_tactile_admittance_yields_to_the_box_and_lowers_the_contact_force():
    shift_on, force_on, ok_on = _squeeze_contact(True)
    shift_off, force_off, ok_off = _squeeze_contact(False)
    assert shift_off == 0.0 and shift_on > 0.005  # targets moved by the sensed pressure only when on
    assert force_off > 10.0  # the arms do press on the box
    assert force_on < 0.8 * force_off, (force_on, force_off)
    assert ok_on  # and the task still succeeds


def test_wrists_follow_a_figure_eight_at_the_workspace_edge_while_balanced(env):
    """Wrist targets trace a figure-eight (0.16 m x 0.12 m, 4 s period) 0.42-0.50 m from the shoulders."""
    env.reset(seed=0, options={"box_position": 0.2})
    ctrl = env.controller
    worst = {}
    for k in range(60):  # 6 s: the 2 s start-up ramp, then one full figure-eight
        t = 0.1 * k
        _, _, _, _, info = env.step(figure_eight_action(ctrl, t))
        assert not info["fall"]
        if t >= 2.0:
            track_wrist_residuals(ctrl, worst)
    shoulder = np.asarray(ctrl.robot_arms["left"].shoulder)
    assert 0.42 < np.linalg.norm(np.array([0.36, 0.32, 0.22]) - shoulder) < 0.55  # near the 0.55 m reach
    assert max(worst.values()) < 0.01, worst


def _torso_tilt_reaching_both_arms(env, waist_posture_cost: float, free: bool = False) -> float:
    """Largest torso tilt [deg] in the first 4.5 s of a scripted reorientation at p = -0.1 m.

    Both arms reach forward to the box's side faces at chest height, the front of their reach. ``free``: the
    waist's whole joint range in the IK and no target bounds (what the posture cost alone does).
    """
    import dataclasses

    from lerobot_tact.controllers.whole_body_controller import WholeBodyController
    from lerobot_tact.controllers.whole_body_ik import IKParams
    from lerobot_tact.envs.scene import robot_only_model
    from lerobot_tact.teleop.scripted import ReorientOperator

    env.reset(seed=0, options={"box_position": -0.1})
    old = env.controller
    from lerobot_tact.controllers.target_limiter import TargetLimitParams

    bounds = {"waist_pitch_range": (-0.3, 0.8), "waist_yaw_range": (-0.8, 0.8)} if free else {}
    params = dataclasses.replace(
        old.params,
        ik=IKParams(waist_posture_cost=waist_posture_cost, **bounds),
        limits=TargetLimitParams(enabled=not free),
    )
    calibration = old.retargeter.calibration
    ctrl = WholeBodyController(env.model, robot_only_model(), params, calibration, skin=env.skin)
    ctrl.reset(env.data)
    env.controller = ctrl
    op = ReorientOperator(env, np.random.default_rng(0))
    op.reset()
    worst = 0.0
    for k in range(45):
        env.step(op.act(0.1 * k))
        up = env.data.body("torso").xmat.reshape(3, 3)[2, 2]
        worst = max(worst, float(np.degrees(np.arccos(np.clip(up, -1.0, 1.0)))))
    return worst


def test_waist_posture_keeps_the_torso_upright_while_both_arms_reach_forward(env):
    """The arm targets are relative to the pelvis, so the waist is redundant for them. Held only by the
    posture cost of every joint, the waist lets the torso lean far over through the measured-base loop
    while both arms reach to the box; the waist posture cost (the authors' controller weights the waist
    posture 100x) keeps it upright."""
    from lerobot_tact.controllers.whole_body_ik import IKParams

    held = _torso_tilt_reaching_both_arms(env, IKParams().waist_posture_cost, free=True)
    weak = _torso_tilt_reaching_both_arms(env, IKParams().posture_cost, free=True)
    assert held < 5.0, (held, weak)
    assert weak > 15.0, (held, weak)
