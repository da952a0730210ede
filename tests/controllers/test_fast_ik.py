"""FastWholeBodyIK solves the same QP as the mink WholeBodyIK (same velocities and configurations)."""

import dataclasses

import mujoco
import numpy as np
import pytest

from lerobot_tact.controllers import fast_ik
from lerobot_tact.controllers.fast_ik import FastWholeBodyIK
from lerobot_tact.controllers.whole_body_ik import (
    JOINT_VELOCITY_LIMITS,
    SIDES,
    IKParams,
    IKTargets,
    WholeBodyIK,
    limited_ranges,
    velocity_limits,
)
from lerobot_tact.envs.scene import robot_only_model
from lerobot_tact.errors import TactError

GRIPPERS = {"l": "l_gripper", "r": "r_gripper"}
DT = 0.002
RTOL = 1e-7  # observed ~1e-14: the two differ only in the order of floating-point operations
# daqp's default primal feasibility tolerance (mink passes no settings): a bound may be overshot by this much
# in one tick, and the next tick's bound pushes the joint back inside.
LIMIT_TOL = 1.5e-6


@pytest.fixture(scope="module")
def model():
    return robot_only_model()


def _random_rotation(rng, scale):
    w = rng.normal(0.0, scale, 3)
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, w / max(np.linalg.norm(w), 1e-12), np.linalg.norm(w))
    r = np.empty(9)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3)


def _random_case(model, rng):
    """A configuration near the stand pose; targets from another one, randomly offset (often unreachable)."""
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    q0 = model.key_qpos[0]
    q = q0.copy()
    q[7:] = np.clip(q0[7:] + rng.normal(0.0, 0.15, model.nq - 7), lo, hi)
    q[:3] += rng.normal(0.0, 0.02, 3)
    quat = np.r_[1.0, rng.normal(0.0, 0.05, 3)]
    q[3:7] = quat / np.linalg.norm(quat)
    qt = q.copy()
    qt[7:] = np.clip(q[7:] + rng.normal(0.0, 0.3, model.nq - 7), lo, hi)
    tg = IKTargets.reached_at(model, qt, grippers=rng.uniform(-0.2, 1.2, 2))
    tg.com = tg.com + rng.normal(0.0, 0.03, 3)
    tg.pelvis_yaw = float(rng.normal(0.0, 0.3))
    for s in SIDES:
        tg.feet[s][:3, 3] += rng.normal(0.0, 0.02, 3)
        tg.feet[s][:3, :3] = _random_rotation(rng, 0.1) @ tg.feet[s][:3, :3]
        tg.elbows[s] = tg.elbows[s] + rng.normal(0.0, 0.05, 3)
        tg.wrists[s] = tg.wrists[s] + rng.normal(0.0, 0.1, 3)
        tg.wrist_rotations[s] = _random_rotation(rng, 0.5) @ tg.wrist_rotations[s]
    return q, tg


def _assert_same(mink_ik, fast_ik, where):
    va, vb = mink_ik._last_v, fast_ik._last_v
    scale = max(np.abs(va).max(), 1e-9)
    assert np.abs(va - vb).max() <= RTOL * scale, (
        f"{where}: v differs by {np.abs(va - vb).max():.3e} / {scale:.3e}"
    )
    np.testing.assert_allclose(fast_ik.q, mink_ik.q, rtol=0.0, atol=RTOL * scale * DT + 1e-12, err_msg=where)


@pytest.mark.parametrize(
    "params",
    [
        IKParams(),
        IKParams(com_cost=30.0, wrist_orientation_cost=3.0, posture_cost=0.5, damping=1e-2, elbow_cost=0.0),
    ],
    ids=["default", "custom"],
)
def test_matches_mink_on_random_configurations(model, params):
    rng = np.random.default_rng(1234)
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    ik_lo, ik_hi = limited_ranges(model, params)[1:].T  # the waist narrowed to its lean range
    vmax = np.array([JOINT_VELOCITY_LIMITS.get(model.joint(j).name, np.inf) for j in range(1, model.njnt)])
    n_bound_active = n_velocity_active = 0
    for case in range(20):
        q, tg = _random_case(model, rng)
        mink_ik = WholeBodyIK(model, q, params, gripper_joints=GRIPPERS)
        fast_ik = FastWholeBodyIK(model, q, params, gripper_joints=GRIPPERS)
        # The joint state is integrated: later ticks start from the solved configuration.
        for tick in range(3):
            q_before = fast_ik.q
            cmd_a = mink_ik.solve(q[:7], tg, DT)
            cmd_b = fast_ik.solve(q[:7], tg, DT)
            _assert_same(mink_ik, fast_ik, f"case {case} tick {tick}")
            np.testing.assert_allclose(cmd_b, cmd_a, rtol=0.0, atol=1e-9)
            assert np.all(cmd_b >= lo - LIMIT_TOL) and np.all(cmd_b <= hi + LIMIT_TOL)
            assert np.all(cmd_b >= ik_lo - LIMIT_TOL) and np.all(cmd_b <= ik_hi + LIMIT_TOL)
            # Limit rows active: a joint moved exactly by gain * (distance to its limit), or at its speed.
            start = np.clip(q_before[7:], ik_lo, ik_hi)  # a start outside the IK's ranges is clipped first
            step = fast_ik.q[7:] - start
            gap = np.minimum(np.abs(step - 0.95 * (ik_hi - start)), np.abs(step - 0.95 * (ik_lo - start)))
            n_bound_active += int(np.any(gap < 1e-9))
            assert np.all(np.abs(step) <= vmax * DT + LIMIT_TOL)
            n_velocity_active += int(np.any(np.abs(np.abs(step) - vmax * DT) < 1e-9))
        ra, rb = mink_ik.residuals(), fast_ik.residuals()
        assert ra.keys() == rb.keys()
        for k in ra:
            assert rb[k] == pytest.approx(ra[k], rel=1e-9, abs=1e-12), k
    assert n_bound_active > 0, "no case exercised the joint limits"
    assert n_velocity_active > 0, "no case exercised the velocity limits"


def test_joint_limits_hold_for_unreachable_targets(model):
    q0 = model.key_qpos[0].copy()
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    tg = IKTargets.reached_at(model, q0)
    for s in SIDES:  # far out of reach: the arms saturate at their limits
        tg.wrists[s] = tg.wrists[s] + np.array([1.0, 0.0, 1.5])
        tg.elbows[s] = tg.elbows[s] + np.array([0.0, 0.0, 1.5])
    ik = FastWholeBodyIK(model, q0, gripper_joints=GRIPPERS)
    for _ in range(300):
        cmd = ik.solve(q0[:7], tg, DT)
        assert np.all(cmd >= lo - LIMIT_TOL) and np.all(cmd <= hi + LIMIT_TOL)
    at_limit = np.minimum(cmd - lo, hi - cmd) < 1e-3
    assert at_limit.any(), "expected some joint at its limit"


def test_closed_loop_converges_to_reachable_targets(model):
    rng = np.random.default_rng(7)
    q0 = model.key_qpos[0].copy()
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    legs = slice(7, 19)
    arms = slice(22, model.nq)
    for case in range(2):
        qt = q0.copy()
        qt[legs] = np.clip(q0[legs] + rng.normal(0.0, 0.03, 12), lo[:12], hi[:12])
        qt[arms] = np.clip(q0[arms] + rng.normal(0.0, 0.3, model.nq - 22), lo[15:], hi[15:])
        qt[legs][::6] = q0[legs][::6]  # keep the hip yaws: the pelvis heading target stays 0
        tg = IKTargets.reached_at(model, qt)
        ik = FastWholeBodyIK(model, q0, gripper_joints=GRIPPERS)
        mink_ik = WholeBodyIK(model, q0, gripper_joints=GRIPPERS) if case == 0 else None
        for _ in range(300):
            ik.solve(q0[:7], tg, DT)
            if mink_ik is not None:
                mink_ik.solve(q0[:7], tg, DT)
        res = ik.residuals()
        assert max(res.values()) < 1e-3, res
        if mink_ik is not None:  # 300 closed-loop ticks later, still the same trajectory as mink
            np.testing.assert_allclose(ik.q, mink_ik.q, rtol=0.0, atol=1e-9)


def test_reset_and_q(model):
    q0 = model.key_qpos[0].copy()
    ik = FastWholeBodyIK(model, q0)
    q = ik.q
    q[0] += 1.0
    assert ik.q[0] == q0[0]  # q is a copy
    q1 = q0.copy()
    q1[10] += 0.1
    ik.reset(q1)
    np.testing.assert_array_equal(ik.q, q1)
    with pytest.raises(TactError, match="shape"):
        ik.reset(q1[:-1])


def test_bad_inputs(model):
    q0 = model.key_qpos[0].copy()
    good = IKTargets.reached_at(model, q0)
    ik = FastWholeBodyIK(model, q0, gripper_joints=GRIPPERS)
    with pytest.raises(TactError, match="call solve"):
        ik.residuals()
    with pytest.raises(TactError, match="q_init has shape"):
        FastWholeBodyIK(model, q0[:-1])
    with pytest.raises(TactError, match="finite"):
        FastWholeBodyIK(model, np.full_like(q0, np.nan))
    with pytest.raises(TactError, match="daqp only"):
        FastWholeBodyIK(model, q0, IKParams(solver="quadprog"))
    with pytest.raises(TactError, match="no gripper joint"):
        FastWholeBodyIK(model, q0, gripper_joints={"l": "nope"})
    with pytest.raises(TactError, match="body 1 must be"):
        other = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><body name='torso'><freejoint/><geom size='0.1'/></body></worldbody></mujoco>"
        )
        FastWholeBodyIK(other, np.r_[0.0, 0, 0, 1, 0, 0, 0])

    for dt in (0.0, -0.002, float("nan"), float("inf")):
        with pytest.raises(TactError, match="dt must be"):
            ik.solve(q0[:7], good, dt)
    with pytest.raises(TactError, match="base_qpos"):
        ik.solve(q0[:6], good, DT)

    def bad(**changes):
        return dataclasses.replace(good, **changes)

    cases = [
        ("com has shape", bad(com=np.zeros(2))),
        (r"feet\['l'\] has shape", bad(feet={"l": np.eye(3), "r": good.feet["r"]})),
        (r"wrist_rotations\['r'\]", bad(wrist_rotations={"l": np.eye(3), "r": np.eye(4)})),
        ("every side", bad(elbows={"l": good.elbows["l"]})),
        ("every side", bad(grippers={"l": 0.0})),
        ("bad IK targets", bad(wrists={"l": [0.1, 0.2, 0.3], "r": good.wrists["r"]})),
        ("bad IK targets", bad(pelvis_yaw="north")),
    ]
    nan_tg = IKTargets.reached_at(model, q0)
    nan_tg.wrists["l"] = np.full(3, np.nan)
    q_before = ik.q
    for match, tg in cases:
        with pytest.raises(TactError, match=match):
            ik.solve(q0[:7], tg, DT)
    with pytest.raises(TactError, match="non-finite"):
        ik.solve(q0[:7], nan_tg, DT)
    with pytest.raises(TactError, match="non-finite"):
        ik.solve(np.full(7, np.nan), good, DT)
    np.testing.assert_array_equal(ik.q, q_before)  # a rejected tick leaves the IK state untouched
    ik.solve(q0[:7], good, DT)  # and the IK still works
    assert max(ik.residuals().values()) < 1e-5


def test_matches_mink_without_native_lie_kernels(model, monkeypatch):
    """Without mink's C kernels (as with MINK_DISABLE_NATIVE) both use mink's pure-Python SE3: the same QP."""
    import mink.configuration
    import mink.tasks.frame_task
    import mink.tasks.relative_frame_task

    for module in (mink.configuration, mink.tasks.frame_task, mink.tasks.relative_frame_task):
        monkeypatch.setattr(module, "_native", None)
    for name in ("pose", "inverse_multiply", "rminus", "jlog"):
        monkeypatch.setattr(fast_ik, f"_{name}", getattr(fast_ik, f"_{name}_py"))
    rng = np.random.default_rng(5)
    for case in range(3):
        q, tg = _random_case(model, rng)
        mink_ik = WholeBodyIK(model, q, gripper_joints=GRIPPERS)
        fast = FastWholeBodyIK(model, q, gripper_joints=GRIPPERS)
        for tick in range(2):
            mink_ik.solve(q[:7], tg, DT)
            fast.solve(q[:7], tg, DT)
            _assert_same(mink_ik, fast, f"python kernels, case {case} tick {tick}")


def test_posture_costs_weight_the_waist_joints_only(model):
    from lerobot_tact.controllers.whole_body_ik import WAIST_JOINTS, posture_costs

    cost = posture_costs(model, IKParams(posture_cost=0.05, waist_posture_cost=3.0))
    waist = [model.jnt_dofadr[model.joint(j).id] for j in WAIST_JOINTS]
    assert np.all(cost[waist] == 3.0)
    assert np.all(np.delete(cost, waist) == 0.05)


@pytest.mark.parametrize("backend", [FastWholeBodyIK, WholeBodyIK])
def test_waist_turns_no_faster_than_waist_speed(model, backend):
    """Targets that swing the arms around (and the waist with them) move the waist at <= waist_speed."""
    q0 = model.key_qpos[0].copy()
    params = IKParams(waist_speed=0.5, waist_posture_cost=0.0)  # a free waist: the arms' targets turn it
    ik = backend(model, q0, params, gripper_joints=GRIPPERS)
    tg = IKTargets.reached_at(model, q0)
    for s in SIDES:  # both hands far to the left: the waist yaws towards them
        tg.wrists[s] = tg.wrists[s] + np.array([0.3, 0.6, 0.3])
        tg.elbows[s] = tg.elbows[s] + np.array([0.1, 0.4, 0.2])
    dofs = [model.joint(j).dofadr[0] for j in ("waist_yaw", "waist_pitch")]
    peak = 0.0
    for _ in range(200):
        ik.solve(q0[:7], tg, DT)
        peak = max(peak, float(np.abs(ik._last_v[dofs]).max()))
    assert peak <= 0.5 * (1 + 1e-6) + LIMIT_TOL / DT
    assert peak > 0.45, f"the waist should run at its limit, peaked at {peak:.3f} rad/s"
    free = IKParams(waist_speed=100.0, waist_posture_cost=0.0)
    assert velocity_limits(model, free)["waist_yaw"] == JOINT_VELOCITY_LIMITS["waist_yaw"]
    assert velocity_limits(model, params)["waist_yaw"] == 0.5
    assert velocity_limits(model, params)["l_elbow"] == JOINT_VELOCITY_LIMITS["l_elbow"]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_waist_speed_must_be_positive_and_finite(bad):
    with pytest.raises(TactError, match="waist_speed"):
        IKParams(waist_speed=bad)
