"""The arm contact guard: the contact-force ZMP, its checks, and what it does to the arm targets."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from lerobot_tact.controllers.contact_guard import ArmContactGuard, ContactGuardParams, contact_zmp
from lerobot_tact.envs.scene import SceneOptions, compile_scene
from lerobot_tact.errors import TactError

MASS, G = 80.0, 9.81
MG = MASS * G


def test_contact_zmp_without_forces_is_the_com():
    zmp, load = contact_zmp(MASS, G, np.array([0.03, -0.02, 0.9]), np.zeros((0, 3)), np.zeros((0, 3)), 0.0)
    np.testing.assert_allclose(zmp, [0.03, -0.02])
    assert load == pytest.approx(MG)


def test_contact_zmp_of_a_push_down_in_front_moves_back():
    """The table pushes the hand up with 100 N, 0.5 m in front: the ZMP moves back 50 N m / (mg - 100 N)."""
    zmp, load = contact_zmp(
        MASS, G, np.zeros(3), np.array([[0.0, 0.0, 100.0]]), np.array([[0.5, 0.0, 1.0]]), 0.0
    )
    assert load == pytest.approx(MG - 100.0)
    np.testing.assert_allclose(zmp, [-50.0 / (MG - 100.0), 0.0])


def test_contact_zmp_of_a_horizontal_push_is_its_moment_over_the_weight():
    """100 N pushing the robot back at z = 1.1 m over a ground at 0.1 m: the ZMP back by 100 N m / mg."""
    zmp, load = contact_zmp(
        MASS, G, np.zeros(3), np.array([[-100.0, 0.0, 0.0]]), np.array([[0.4, 0.0, 1.1]]), 0.1
    )
    assert load == pytest.approx(MG)
    np.testing.assert_allclose(zmp, [-100.0 / MG, 0.0])


def test_contact_zmp_of_an_opposed_squeeze_is_unchanged():
    """Both arms squeeze a box with equal and opposite forces: the ZMP stays under the CoM."""
    forces = np.array([[0.0, -60.0, 0.0], [0.0, 60.0, 0.0]])
    points = np.array([[0.4, 0.15, 1.0], [0.4, -0.15, 1.0]])
    zmp, load = contact_zmp(MASS, G, np.array([0.01, 0.0, 0.9]), forces, points, 0.0)
    np.testing.assert_allclose(zmp, [0.01, 0.0], atol=1e-12)
    assert load == pytest.approx(MG)


def test_contact_zmp_of_a_lifted_robot_is_infinite():
    zmp, load = contact_zmp(MASS, G, np.zeros(3), np.array([[0.0, 0.0, MG + 1.0]]), np.zeros((1, 3)), 0.0)
    assert load < 0 and not np.all(np.isfinite(zmp))


@pytest.mark.parametrize(
    "field, value",
    [
        ("zmp_margin", -0.01),
        ("contact_force", math.nan),
        ("retreat_speed", math.inf),
        ("period", 0.0),
        ("release_tau", -1.0),
        ("min_foot_load", 1.0),
        ("enabled", "yes"),
        ("hold_time", True),
    ],
)
def test_params_refuse_bad_values_by_name(field, value):
    with pytest.raises(TactError, match=f"ContactGuardParams.{field}"):
        ContactGuardParams(**{field: value})


@pytest.fixture(scope="module")
def scene_model():
    return compile_scene(SceneOptions())


def _guard(model, **kw):
    return ArmContactGuard(model, ContactGuardParams(enabled=True, **kw), MASS)


def test_guard_maps_arm_geoms_to_their_side(scene_model):
    guard = _guard(scene_model)
    for s, i in (("l", 0), ("r", 1)):
        for body in (f"{s}_upper_arm", f"{s}_forearm", f"{s}_hand", f"{s}_finger"):
            geoms = [
                g for g in range(scene_model.ngeom) if scene_model.geom_bodyid[g] == scene_model.body(body).id
            ]
            assert geoms and all(guard._geom_side[g] == i for g in geoms), body
    torso = scene_model.geom("torso").id
    assert guard._geom_side[torso] == -1 and guard._geom_robot[torso]
    assert not guard._geom_robot[scene_model.geom("table_top").id]


def _unsafe_guard(model, direction):
    """A guard whose right arm was just found pushing unsafely, the environment pushing along ``direction``.

    (Set directly: the state an unsafe :meth:`ArmContactGuard.update` leaves.)
    """
    guard = _guard(model)
    guard._dir[1] = np.asarray(direction, float) / np.linalg.norm(direction)
    guard._hold_until[1] = 1.0
    guard._active[1] = True
    return guard


def test_inactive_guard_returns_the_target_itself(scene_model):
    guard = _guard(scene_model)
    target = np.array([0.3, -0.2, -0.1])
    assert guard.apply(0, target, np.zeros(3), 0.0) is target
    assert not guard.active


def test_held_target_goes_no_deeper_than_the_arm_is(scene_model):
    """While held, no target ends deeper into the contact (along -u) than the arm's current point."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        u = rng.normal(size=3)
        guard = _unsafe_guard(scene_model, u)
        u = guard._dir[1]
        current = rng.uniform(-0.5, 0.5, 3)
        target = rng.uniform(-0.5, 0.5, 3)
        out = guard.apply(1, target, current, 0.5)
        assert np.dot(out - current, u) >= -1e-12
        # the part of the target along the contact plane is kept
        np.testing.assert_allclose(out - np.dot(out, u) * u, target - np.dot(target, u) * u, atol=1e-12)
        # a target already out of the contact is left as it is
        if np.dot(target - current, u) >= 0:
            np.testing.assert_allclose(out, target)


def test_hold_expires(scene_model):
    guard = _unsafe_guard(scene_model, [0.0, 0.0, 1.0])
    target = np.array([0.3, -0.2, -0.4])
    out = guard.apply(1, target, np.array([0.3, -0.2, -0.1]), 2.0)  # after hold_until, no retreat left
    np.testing.assert_allclose(out, target)


def test_update_flags_a_push_that_unloads_the_feet_and_retreats(scene_model):
    """The table pushes the right hand up with 70 % of the weight: unsafe, the arm's targets retreat up."""
    model = scene_model
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    guard = _guard(model)
    forces = np.zeros((2, 3))
    forces[1] = [0.0, 0.0, 0.7 * MG]
    points = np.array([[0.4, 0.2, 0.8], [0.4, -0.2, 0.8]])
    guard.arm_contacts = lambda m, d: (forces, points)
    support = (np.eye(2), np.array([-0.12, -0.16]), np.array([0.12, 0.16]))
    for k in range(5):
        guard.update(model, data, 0.02 * k, np.array([0.0, 0.0, 0.9]), support, 0.0, np.eye(3))
    assert guard.unsafe and guard.active
    assert guard.foot_load == pytest.approx(0.3 * MG)
    shift = guard.apply(1, np.zeros(3), np.zeros(3), 0.1)
    np.testing.assert_allclose(shift, [0.0, 0.0, 5 * 0.3 * 0.02], atol=1e-12)  # retreat_speed x 5 samples
    assert guard.apply(0, np.zeros(3), np.zeros(3), 0.1) is not None and not guard._active[0]


def test_update_leaves_a_balanced_push_alone(scene_model):
    """20 N pushing the robot back at 1 m: the ZMP moves 2.5 cm, inside the support; nothing is changed."""
    model = scene_model
    data = mujoco.MjData(model)
    guard = _guard(model)
    forces = np.array([[0.0, 0.0, 0.0], [-20.0, 0.0, 0.0]])
    points = np.array([[0.0, 0.0, 0.0], [0.4, -0.2, 1.0]])
    guard.arm_contacts = lambda m, d: (forces, points)
    support = (np.eye(2), np.array([-0.12, -0.16]), np.array([0.12, 0.16]))
    guard.update(model, data, 0.0, np.array([0.0, 0.0, 0.9]), support, 0.0, np.eye(3))
    assert not guard.unsafe and not guard.active
    target = np.ones(3)
    assert guard.apply(1, target, np.zeros(3), 0.0) is target


def _bang_bang_lift(seed: int, steps: int) -> tuple[bool, bool]:
    """Steps of bang-bang actions (``benchmarks/bench_safety.py``'s ``bangbang``) on the lift env: whether
    the robot fell, and whether the guard acted in any step."""
    from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
    from lerobot_tact.envs.tasks import robot_fallen

    env = KaleidoBoxEnv(task="lift", render_mode=None)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    lo, hi = env.action_space.low, env.action_space.high
    corner = rng.integers(0, 2, lo.shape).astype(bool)
    guarded = fell = False
    for _ in range(steps):
        corner ^= rng.random(lo.shape) < 0.2
        _, _, _, _, info = env.step(np.where(corner, hi, lo).astype(np.float32))
        guarded |= info["arm_guarded"]
        if robot_fallen(env.model, env.data):
            fell = True
            break
    env.close()
    return fell, guarded


def test_guard_and_hip_strategy_keep_the_robot_up_where_v6_fell(monkeypatch):
    """Lift, bang-bang seed 2: the right hand pressed the box into the table with ~960 N and the robot fell
    backwards at 2.0 s without the guard and the hip strategy (v6's controller); with them it stands 3 s."""
    import dataclasses

    import lerobot_tact.envs.kaleido_box_env as kbe

    current = kbe.WholeBodyControllerParams
    off = ContactGuardParams(enabled=False)
    monkeypatch.setattr(
        kbe,
        "WholeBodyControllerParams",
        lambda **kw: dataclasses.replace(current(**kw), contact_guard=off, com_dcm_gain=0.0),
    )
    fell, guarded = _bang_bang_lift(2, 30)
    assert fell and not guarded, "v6's controller no longer falls here: the test's scenario needs renewing"
    monkeypatch.undo()
    fell, guarded = _bang_bang_lift(2, 30)
    assert not fell and guarded


@pytest.mark.parametrize(
    "field, value", [("com_dcm_gain", -0.1), ("com_dcm_deadband", math.inf), ("contact_guard", True)]
)
def test_controller_params_refuse_bad_balance_values_by_name(field, value):
    from lerobot_tact.controllers.whole_body_controller import WholeBodyControllerParams

    with pytest.raises(TactError, match=field):
        WholeBodyControllerParams(**{field: value})
