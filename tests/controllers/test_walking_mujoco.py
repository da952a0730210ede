"""Walking in MuJoCo with the opt-in walking mode of the whole-body controller.

The walking mode is ``WholeBodyControllerParams(base_mode="integrated", leg_feedforward=True)``: the IK
integrates its own floating base (BWC's control robot), the measured CoM is anchored to the support feet, and
the leg position targets carry the quasi-static joint torques. The default mode (``"measured"``) is not
touched here (``test_whole_body_mujoco.py`` covers it).

The walks take 10-15 s of simulated time each and are marked slow.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import lerobot_tact  # noqa: F401  (gym ids)
from lerobot_tact.controllers.fast_ik import FastWholeBodyIK
from lerobot_tact.controllers.whole_body_controller import WholeBodyController, WholeBodyControllerParams
from lerobot_tact.controllers.whole_body_ik import WholeBodyIK
from lerobot_tact.envs import kaleido_box_env as kbe
from lerobot_tact.envs import names
from lerobot_tact.envs.scene import robot_only_model
from lerobot_tact.envs.tasks import robot_fallen
from lerobot_tact.errors import TactError
from tests.controllers.arm_paths import figure_eight_action, track_wrist_residuals


@pytest.fixture(scope="module")
def env():
    e = gym.make("lerobot_tact/KaleidoBoxReorient-v8", max_episode_steps=100_000)
    yield e.unwrapped
    e.close()


def _reset_walking(env, facing_away: bool = False, **params):
    """``env.reset``, then the controller replaced by one in the walking mode and settled as the env does.

    ``facing_away``: the robot turned 180 deg about its pelvis, its back to the table (room to walk forward).
    """
    env.reset(seed=0, options={"box_position": 0.2})
    m, d = env.model, env.data
    env.controller = WholeBodyController(
        m, robot_only_model(), WholeBodyControllerParams(**{**kbe.WALKING_MODE, **params}), skin=env.skin
    )
    mujoco.mj_resetDataKeyframe(m, d, m.key(names.KEYFRAME_STAND).id)
    if facing_away:  # the stand orientation turned 180 deg about the world z axis
        quat = d.qpos[3:7].copy()
        mujoco.mju_mulQuat(d.qpos[3:7], np.array([0.0, 0.0, 0.0, 1.0]), quat)
    d.qpos[m.jnt_qposadr[m.joint(names.BOX_JOINT).id] + 1] = 0.2
    mujoco.mj_forward(m, d)
    env.controller.reset(d)
    for _ in range(round(kbe.SETTLE_TIME / kbe.CONTROL_DT)):
        d.ctrl[:] = env.controller.tick(d)
        mujoco.mj_step(m, d)
    return env.controller


def _pelvis_pose(env):
    pel = env.data.body("pelvis")
    R = pel.xmat.reshape(3, 3)
    return pel.xpos.copy(), R.copy(), math.atan2(R[1, 0], R[0, 0])


# ---------------------------------------------------------------------------------------------------- params


def test_base_mode_is_validated():
    with pytest.raises(TactError, match="base_mode"):
        WholeBodyControllerParams(base_mode="own")
    assert WholeBodyControllerParams().base_mode == "measured"
    assert WholeBodyControllerParams().leg_feedforward is False
    for cls in (FastWholeBodyIK, WholeBodyIK):
        model = robot_only_model()
        with pytest.raises(TactError, match="base_mode"):
            cls(model, model.key_qpos[0].copy(), base_mode="fixed")


def test_integrated_ik_needs_no_base_and_moves_its_own():
    model = robot_only_model()
    q0 = model.key_qpos[0].copy()
    iks = [cls(model, q0, base_mode="integrated") for cls in (FastWholeBodyIK, WholeBodyIK)]
    fast, mink_ik = iks
    with pytest.raises(TactError, match="integrated"):
        fast.solve(q0[:7], None, 0.002)
    # Targets: the stand pose with the CoM 2 cm forward: the integrated base moves (a measured one would not).
    from lerobot_tact.controllers.whole_body_ik import SIDES, IKTargets

    tg = IKTargets.reached_at(model, q0)
    tg.com = tg.com + np.array([0.02, 0.0, 0.0])
    for _ in range(20):
        out = [ik.solve(None, tg, 0.002) for ik in iks]
        np.testing.assert_allclose(out[0], out[1], rtol=1e-7, atol=1e-9)  # the same QP in both backends
    np.testing.assert_allclose(fast.q, mink_ik.q, rtol=1e-7, atol=1e-9)
    assert fast.q[0] - q0[0] > 0.005  # the base went forward with the CoM
    feet = fast.sole_poses()
    for s in SIDES:
        np.testing.assert_allclose(feet[s][0], tg.feet[s][:3, 3], atol=2e-3)  # the feet stayed put
        np.testing.assert_allclose(feet[s][0], mink_ik.sole_poses()[s][0], atol=1e-9)


def test_default_mode_is_unchanged_by_the_new_options(env):
    """The default controller's first ticks equal a controller built with the options spelled out."""
    env.reset(seed=0, options={"box_position": 0.2})
    m = env.model
    ctrls = []
    for params in (WholeBodyControllerParams(), WholeBodyControllerParams(base_mode="measured")):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key(names.KEYFRAME_STAND).id)
        mujoco.mj_forward(m, d)
        c = WholeBodyController(m, robot_only_model(), params)
        c.reset(d)
        seq = []
        for _ in range(50):
            d.ctrl[:] = c.tick(d)
            seq.append(d.ctrl.copy())
            mujoco.mj_step(m, d)
        ctrls.append(np.array(seq))
    np.testing.assert_array_equal(ctrls[0], ctrls[1])


# ------------------------------------------------------------------------------------------------ closed loop


def test_walking_mode_stands_still_for_2_s(env):
    c = _reset_walking(env)
    m, d = env.model, env.data
    p0, _, _ = _pelvis_pose(env)
    for i in range(1000):
        d.ctrl[:] = c.tick(d)
        mujoco.mj_step(m, d)
        if i == 499:
            p1, _, _ = _pelvis_pose(env)
    p, _, _ = _pelvis_pose(env)
    assert not robot_fallen(m, d)
    assert np.linalg.norm((p - p0)[:2]) < 0.02  # it settles ~1.2 cm forward in the first second
    assert np.linalg.norm((p - p1)[:2]) < 0.003  # and then stays


@pytest.mark.slow
def test_walking_mode_stands_30_s_with_the_rest_action(env):
    _reset_walking(env)
    p0, _, _ = _pelvis_pose(env)
    worst = 0.0
    for _ in range(300):  # 30 s
        _, _, _, _, info = env.step(env.rest_action)
        assert not info["fall"]
        worst = max(worst, float(np.linalg.norm((env.data.body("pelvis").xpos - p0)[:2])))
    assert worst < 0.02, worst


@pytest.mark.slow
@pytest.mark.parametrize(
    "command",
    [(2.0, 0.0, 0.0), (-2.0, 0.0, 0.0), (0.0, 0.5, 0.0), (0.0, -0.5, 0.0), (0.0, 0.0, math.pi / 2)],
    ids=str,
)
def test_walk_to_ends_standing_at_the_commanded_displacement(env, command):
    """2 m forward (the robot's back to the table in front of it) and back, 0.5 m each side, a 90 deg turn."""
    c = _reset_walking(env, facing_away=command[0] > 0)
    p0, R0, yaw0 = _pelvis_pose(env)
    c.walk_to(*command)
    for _ in range(400):  # at most 40 s
        _, _, _, _, info = env.step(env.rest_action)
        assert not info["fall"]
        if not c.is_walking:
            break
    assert not c.is_walking
    for _ in range(10):  # and it keeps standing
        _, _, _, _, info = env.step(env.rest_action)
        assert not info["fall"]
    p, _, yaw = _pelvis_pose(env)
    moved = R0.T @ (p - p0)  # in the start frame
    assert np.linalg.norm(moved[:2] - np.array(command[:2])) < 0.05, moved  # within 5 cm
    d_yaw = (yaw - yaw0 - command[2] + math.pi) % (2 * math.pi) - math.pi
    assert abs(math.degrees(d_yaw)) < 5.0, math.degrees(d_yaw)  # and 5 deg


@pytest.mark.slow
def test_wrists_follow_a_figure_eight_while_walking_1m(env):
    """The standing figure-eight test's arm path, while the robot walks 1 m (back: the table is in front)."""
    c = _reset_walking(env)
    p0, R0, _ = _pelvis_pose(env)
    worst = {}
    walking = False
    for k in range(200):  # at most 20 s
        t = 0.1 * k
        if k == 20:  # the arms are at the path's centre: walk
            c.walk_to(-1.0, 0.0, 0.0)
        _, _, _, _, info = env.step(figure_eight_action(c, t))
        assert not info["fall"]
        walking |= c.is_walking
        if t >= 2.0:
            track_wrist_residuals(c, worst)
        if k > 20 and not c.is_walking:
            break
    assert walking and not c.is_walking
    moved = R0.T @ (_pelvis_pose(env)[0] - p0)
    assert abs(moved[0] + 1.0) < 0.10 and abs(moved[1]) < 0.10, moved
    assert max(worst.values()) < 0.01, worst


@pytest.mark.parametrize(
    "velocity", [(-0.1, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, 0.0, 0.2)], ids=["back", "left", "turn"]
)
def test_velocity_mode_walks_at_the_command_and_stops_standing(env, velocity):
    """Velocity mode (the teleoperator's joystick): 5 s at a velocity, then stop; the robot stands where its
    footsteps put it."""
    c = _reset_walking(env)
    planner = c.walking.planner
    (mid0, yaw0_plan), (p0, R0, yaw0) = planner.mid_pose(), _pelvis_pose(env)
    c.set_velocity(*velocity)
    for k in range(300):  # 5 s of command, then at most 25 s to stop
        if k == 50:
            c.stop()
        _, _, _, _, info = env.step(env.rest_action)
        assert not info["fall"], k
        if k > 50 and not c.is_walking:
            break
    assert not c.is_walking
    (mid, yaw_plan), (p, _, yaw) = planner.mid_pose(), _pelvis_pose(env)
    # The plan went the commanded way, by more than a step of duration * |v| (sideways only every other step
    # moves: the swing foot never steps inward) and less than 10 (5 s of command, the queue and the stop),
    # about straight (the stop's re-aimed step and the first step in place leave up to ~2 cm off the axis),
    # and stopped with the feet side by side.
    step = np.array(velocity) * planner.params.duration
    plan_move = R0[:2, :2].T @ (mid - mid0)
    plan_turn = (yaw_plan - yaw0_plan + math.pi) % (2 * math.pi) - math.pi
    plan = np.r_[plan_move, plan_turn]
    axis = int(np.argmax(np.abs(step)))
    assert 1.5 * abs(step[axis]) <= plan[axis] * np.sign(step[axis]) <= 10 * abs(step[axis]), plan
    off_axis_tolerance = np.array([0.025, 0.025, math.radians(2.0)])  # [m, m, rad]
    assert np.all(np.abs(np.delete(plan, axis)) < np.delete(off_axis_tolerance, axis)), plan
    (pl, yl), (pr, yr) = planner.feet["left"], planner.feet["right"]
    assert abs(yl - yr) < 1e-9
    side_by_side = planner.params.stance_width * np.array([-math.sin(yl), math.cos(yl)])
    np.testing.assert_allclose(pl - pr, side_by_side, atol=0.02)
    # The robot: it stands where the plan put it (pelvis over the mid-foot pose), within 5 cm and 5 deg.
    moved = R0.T @ (p - p0)
    np.testing.assert_allclose(moved[:2], plan_move, atol=0.05)
    d_yaw = (yaw - yaw0 - plan_turn + math.pi) % (2 * math.pi) - math.pi
    assert abs(math.degrees(d_yaw)) < 5.0, math.degrees(d_yaw)
