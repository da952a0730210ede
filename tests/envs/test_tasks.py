"""Task outcome rules, on boxes posed directly in the scene (no controller run needed)."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import lerobot_tact  # noqa: F401  (registers the gym ids)
from lerobot_tact.envs import names
from lerobot_tact.envs.scene import TABLE_HEIGHT


@pytest.fixture(scope="module")
def env():
    e = gym.make("lerobot_tact/KaleidoBoxReorient-v8", max_episode_steps=20)
    e.reset(seed=0, options={"box_position": 0.1})
    yield e.unwrapped
    e.close()


def _pose_box(env, axis: str, angle_deg: float, rest_on_half: int | None):
    """Rotate the box about a world axis through its centre and set it down resting on the table."""
    m, d = env.model, env.data
    adr = m.jnt_qposadr[m.joint(names.BOX_JOINT).id]
    half = m.geom_size[m.geom(names.BOX_GEOM).id]
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, {"x": [1, 0, 0], "y": [0, 1, 0]}[axis], np.deg2rad(angle_deg))
    d.qpos[adr + 3 : adr + 7] = q
    d.qpos[adr + 2] = TABLE_HEIGHT + half[2 if rest_on_half is None else rest_on_half]
    d.qvel[m.jnt_dofadr[m.joint(names.BOX_JOINT).id] :][:6] = 0.0
    mujoco.mj_forward(m, d)
    env.task.reset()
    return env.task.evaluate(m, d, 0.1)


def test_upright_box_is_neither_success_nor_failure(env):
    status = _pose_box(env, "x", 0.0, None)
    assert not status.success and not status.failed
    assert status.flags["box_tilt"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("angle", [90.0, -90.0])
def test_box_on_a_side_face_is_a_success(env, angle):
    status = _pose_box(env, "x", angle, 1)  # tipped sideways: its y half-size is now vertical
    assert status.success and not status.failed
    assert status.flags["box_on_side"] and status.flags["box_tilt"] == pytest.approx(90.0, abs=1e-3)
    assert status.rewards["reward_success"] == 1.0


@pytest.mark.parametrize("angle", [90.0, -90.0])
def test_box_tipped_forward_or_back_is_the_wrong_face(env, angle):
    status = _pose_box(env, "y", angle, 0)  # tipped about y: lies on a +-x face
    assert not status.success and status.failed and status.reason == "wrong_face"
    assert not status.flags["box_on_side"]


def test_box_below_the_table_top_is_off_the_table(env):
    m, d = env.model, env.data
    _pose_box(env, "x", 90.0, 1)
    d.qpos[m.jnt_qposadr[m.joint(names.BOX_JOINT).id] + 2] = TABLE_HEIGHT - 0.05  # fell past the edge
    mujoco.mj_forward(m, d)
    status = env.task.evaluate(m, d, 0.1)
    assert status.failed and status.reason == "box_off_table" and not status.success


def _posed(env, qpos_edit, base_drop: float = 0.0):
    """The stand keyframe with joint edits and the base lowered; forward kinematics and contacts only."""
    m, d = env.model, env.data
    mujoco.mj_resetDataKeyframe(m, d, m.key(names.KEYFRAME_STAND).id)
    for joint, value in qpos_edit.items():
        d.qpos[m.jnt_qposadr[m.joint(joint).id]] = value
    d.qpos[m.jnt_qposadr[m.joint(names.BASE_JOINT).id] + 2] -= base_drop
    mujoco.mj_forward(m, d)
    return m, d


def test_a_deep_bend_at_the_waist_is_flagged_but_is_not_a_fall(env):
    from lerobot_tact.envs.tasks import DEEP_BEND_TILT, deep_bend, robot_fallen

    lo, hi = env.model.jnt_range[env.model.joint("waist_pitch").id]
    bend = hi if abs(hi) > abs(lo) else lo
    assert abs(bend) > DEEP_BEND_TILT  # the waist can bend past the flag
    m, d = _posed(env, {"waist_pitch": bend})
    assert deep_bend(d) and not robot_fallen(m, d)
    m, d = _posed(env, {})
    assert not deep_bend(d) and not robot_fallen(m, d)  # standing
    env.task.reset()
    assert "deep_bend" in env.task.evaluate(m, d, 0.1).flags


def test_a_knee_on_the_floor_or_a_low_pelvis_is_a_fall(env):
    from lerobot_tact.envs.tasks import FALL_PELVIS_HEIGHT, robot_fallen

    m, d = _posed(env, {})
    pelvis_z = d.body(names.BASE_BODY).xpos[2]
    # Kneeling: knees bent and the base lowered until a shin touches the floor, pelvis still above the limit.
    m, d = _posed(env, {"l_knee": 1.6, "r_knee": 1.6, "l_hip_pitch": -0.8, "r_hip_pitch": -0.8}, 0.30)
    assert d.body(names.BASE_BODY).xpos[2] > FALL_PELVIS_HEIGHT
    assert robot_fallen(m, d)
    m, d = _posed(env, {}, pelvis_z - FALL_PELVIS_HEIGHT + 0.01)
    assert robot_fallen(m, d)
