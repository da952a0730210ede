"""Footstep planner: clamped walk-to, velocity mode, ZMP reference, swing trajectories and phases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lerobot_tact.controllers.footstep_planner import Footstep, FootstepParams, FootstepPlanner
from lerobot_tact.errors import TactError

DT = 0.002
FEET = {"left": ((0.0, 0.105), 0.0), "right": ((0.0, -0.105), 0.0)}
P = FootstepParams()


def make(feet=FEET, params=P) -> FootstepPlanner:
    return FootstepPlanner(params, feet)


def mid_of(poses: dict) -> tuple[np.ndarray, float]:
    (pl, yl), (pr, yr) = poses["left"], poses["right"]
    return 0.5 * (np.asarray(pl)[:2] + np.asarray(pr)[:2]), yr + 0.5 * math.remainder(yl - yr, 2 * math.pi)


def run_out(planner: FootstepPlanner) -> None:
    planner.advance(planner.queue[-1].transit_end + 1e-9)


def test_params_and_inputs_validate():
    with pytest.raises(TactError, match="double_support_ratio"):
        FootstepParams(double_support_ratio=1.0)
    with pytest.raises(TactError, match="zmp_inward_offset"):
        FootstepParams(zmp_inward_offset=0.2)
    with pytest.raises(TactError, match="feet"):
        FootstepPlanner(P, {"left": ((0, 0), 0.0)})
    with pytest.raises(TactError, match="foot"):
        Footstep("middle", np.zeros(2), 0.0, 0.0, 0.1, 0.7, 0.8)
    with pytest.raises(TactError, match="times"):
        Footstep("left", np.zeros(2), 0.0, 0.0, 0.7, 0.1, 0.8)
    with pytest.raises(TactError, match="finite"):
        make().walk_to(float("nan"), 0.0, 0.0, 0.0)


def test_footstep_timing():
    step = make().walk_to(0.1, 0.0, 0.0, t_now=2.0)[0]
    assert step.transit_start == pytest.approx(3.0)  # first_step_delay
    assert step.swing_start - step.transit_start == pytest.approx(0.05)
    assert step.swing_end - step.swing_start == pytest.approx(0.7)
    assert step.transit_end - step.transit_start == pytest.approx(0.8)


def test_walk_2m_forward_reaches_goal():
    planner = make()
    steps = planner.walk_to(2.0, 0.0, 0.0, t_now=0.0)
    assert len(steps) == math.ceil(2.0 / P.max_step_x) + 1  # 14 clamped steps + the aligning step
    assert [s.foot for s in steps[:4]] == ["left", "right", "left", "right"]
    for a, b in zip(steps[:-1], steps[1:], strict=True):
        assert b.transit_start == pytest.approx(a.transit_end)
    run_out(planner)
    mid, yaw = planner.mid_pose()
    np.testing.assert_allclose(mid, [2.0, 0.0], atol=1e-3)
    assert abs(yaw) < 1e-9
    np.testing.assert_allclose(planner.feet["left"][0], [2.0, 0.105], atol=1e-9)
    np.testing.assert_allclose(planner.feet["right"][0], [2.0, -0.105], atol=1e-9)
    assert not planner.is_walking


@pytest.mark.parametrize("goal", [(3.0, 1.0, 1.0), (-1.0, -0.8, -2.0), (0.0, 0.7, 0.0)])
def test_walk_to_far_goals(goal):
    planner = make()
    steps = planner.walk_to(*goal, t_now=0.0)
    poses = planner.feet
    for step in steps:
        poses[step.foot] = (step.pos, step.yaw)
        # The feet never cross: the left foot stays to the left of the right one.
        (pl, _), (pr, yr) = poses["left"], poses["right"]
        c, s = math.cos(yr), math.sin(yr)
        assert -s * (pl[0] - pr[0]) + c * (pl[1] - pr[1]) > 0.15
    run_out(planner)
    mid, yaw = planner.mid_pose()
    c0 = np.array(goal[:2])
    np.testing.assert_allclose(mid, c0, atol=1e-6)
    assert math.remainder(yaw - goal[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


def test_walk_to_clamp_per_step():
    """Each landing displaces the planned mid-pose by the clamped (0.15 m, 0.10 m, 12.5 deg) at most, and
    the lateral displacement only points outward of the swing foot."""
    planner = make()
    planner.walk_to(5.0, 3.0, 2.0, t_now=0.0)
    half = 0.5 * P.stance_width
    mids = [mid_of(planner.feet)]
    for step in planner.queue:
        sign = 1.0 if step.foot == "left" else -1.0
        mids.append((step.pos - sign * half * np.array([-math.sin(step.yaw), math.cos(step.yaw)]), step.yaw))
    for (p0, y0), (p1, y1) in zip(mids[:-1], mids[1:], strict=True):
        c, s = math.cos(y0), math.sin(y0)
        d = np.array([[c, s], [-s, c]]) @ (p1 - p0)
        assert abs(d[0]) <= P.max_step_x + 1e-9
        assert abs(d[1]) <= P.max_step_y + 1e-9
        assert abs(math.remainder(y1 - y0, 2 * math.pi)) <= P.max_step_yaw + 1e-9
    for step, (p0, y0), (p1, _) in zip(planner.queue, mids[:-1], mids[1:], strict=True):
        c, s = math.cos(y0), math.sin(y0)
        dy = -s * (p1[0] - p0[0]) + c * (p1[1] - p0[1])
        assert dy >= -1e-9 if step.foot == "left" else dy <= 1e-9
    assert max(abs(d) for d in np.diff([m[0][0] for m in mids])) == pytest.approx(P.max_step_x, abs=0.03)


def test_turn_90_degrees():
    planner = make()
    steps = planner.walk_to(0.0, 0.0, math.pi / 2, t_now=0.0)
    assert len(steps) == math.ceil(90 / 12.5) + 1
    run_out(planner)
    mid, yaw = planner.mid_pose()
    assert yaw == pytest.approx(math.pi / 2, abs=1e-9)
    np.testing.assert_allclose(mid, [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(planner.feet["left"][0], [-0.105, 0.0], atol=1e-9)  # left foot now at -x
    np.testing.assert_allclose(planner.feet["right"][0], [0.105, 0.0], atol=1e-9)


def test_walk_to_refused_while_queued():
    planner = make()
    planner.walk_to(1.0, 0.0, 0.0, t_now=0.0)
    with pytest.raises(TactError, match="empty footstep queue"):
        planner.walk_to(1.0, 0.0, 0.0, t_now=0.5)
    with pytest.raises(TactError, match="walk_to"):
        planner.set_velocity(0.1, 0.0, 0.0, t_now=0.5)


def test_velocity_mode_keeps_three_steps():
    planner = make()
    planner.set_velocity(0.1, 0.0, 0.0, t_now=0.0)
    assert planner.velocity_mode and len(planner.queue) == 3
    assert planner.queue[0].foot == "left"
    np.testing.assert_allclose(planner.queue[0].pos, [0.0, 0.105])  # the first step is in place
    t = 0.0
    while t < 8.0:
        t += DT
        planner.advance(t)
        assert len(planner.queue) == 3
    # Each step after the first (in place) moves the mid-pose by duration * v = 0.08 m. By t = 8 s, 8 steps
    # have landed: the last two stand at 7 and 6 such displacements.
    np.testing.assert_allclose(planner.mid_pose()[0], [0.08 * 6.5, 0.0], atol=1e-9)
    # A large velocity is clamped per step.
    planner.set_velocity(1.0, 0.0, 0.0, t_now=t)
    q = planner.queue
    assert q[2].pos[0] - q[1].pos[0] == pytest.approx(P.max_step_x)
    planner.stop(t)
    assert not planner.velocity_mode
    run_out(planner)
    (pl, _), (pr, _) = planner.feet["left"], planner.feet["right"]
    np.testing.assert_allclose(pl - pr, [0.0, P.stance_width], atol=1e-9)  # side by side again


def test_stop_during_walk_to():
    planner = make()
    planner.walk_to(2.0, 0.0, 0.0, t_now=0.0)
    t = 1.0 + 0.8 + 0.4  # second step mid-swing
    planner.advance(t)
    planner.stop(t)
    assert len(planner.queue) == 2  # the ongoing step + one aligning step
    run_out(planner)
    (pl, _), (pr, _) = planner.feet["left"], planner.feet["right"]
    np.testing.assert_allclose(pl - pr, [0.0, P.stance_width], atol=1e-9)


def test_zmp_reference_knots_and_shape():
    planner = make()
    steps = planner.walk_to(0.45, 0.0, 0.0, t_now=0.0)
    z = planner.zmp_reference(0.0, 3000, DT)
    assert z.shape == (3000, 2)
    np.testing.assert_allclose(z[0], [0.0, 0.0])  # feet midpoint before walking
    s0 = steps[0]  # left foot swings, right foot supports
    zs = planner.zmp_reference_at(np.array([s0.transit_start, s0.swing_start, s0.swing_end]))
    np.testing.assert_allclose(zs[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(zs[1], [0.0, -0.105 + P.zmp_inward_offset], atol=1e-12)  # 2 cm inward
    np.testing.assert_allclose(zs[2], zs[1], atol=1e-12)
    # Zero-velocity cubic between knots: the midpoint of a segment is the mean of its knots.
    tm = 0.5 * (s0.transit_start + s0.swing_start)
    np.testing.assert_allclose(planner.zmp_reference_at(np.array([tm]))[0], 0.5 * zs[1], atol=1e-12)
    eps = 1e-6
    slope = planner.zmp_reference_at(np.array([s0.swing_start - eps, s0.swing_start]))
    assert np.abs(slope[1] - slope[0]).max() / eps < 1e-3
    # The sliced (cached) reference equals direct evaluation, also off the first grid origin.
    t0 = 1.234
    np.testing.assert_allclose(
        planner.zmp_reference(t0, 1000, DT), planner.zmp_reference_at(t0 + DT * np.arange(1000)), atol=1e-12
    )
    # After the last step the reference holds the midpoint of the final stance.
    tail = planner.zmp_reference(steps[-1].transit_end + 5.0, 10, DT)
    np.testing.assert_allclose(tail, np.tile(0.5 * (steps[-1].pos + steps[-2].pos), (10, 1)), atol=1e-12)


def test_zmp_reference_inside_support_foot_in_single_support():
    planner = make()
    planner.walk_to(1.0, 0.3, 0.5, t_now=0.0)
    t_end = planner.queue[-1].transit_end
    ts = np.arange(0.0, t_end, DT)
    z = planner.zmp_reference(0.0, ts.size, DT)
    half_len, half_width = 0.12, 0.06  # the sim robot's sole
    n_single = 0
    for k in range(0, ts.size, 5):
        phase = planner.phase(ts[k])
        if phase == "double":
            continue
        n_single += 1
        side = phase.split("_")[0]
        pos, yaw = planner.foot_poses(ts[k])[side]
        d = z[k] - pos[:2]
        c, s = math.cos(yaw), math.sin(yaw)
        local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        assert abs(local[0]) <= half_len and abs(local[1]) <= half_width - 0.03
    assert n_single > 0.8 * 0.875 * (ts.size - 1.0 / DT) / 5  # most of the walk is single support


def test_phase_and_support_weights():
    planner = make()
    step = planner.walk_to(0.1, 0.0, 0.0, t_now=0.0)[0]  # left swings
    assert planner.phase(0.5) == "double"
    assert planner.phase(step.swing_start + 0.01) == "right_support"
    assert planner.support_weights(0.5)["left"] == 0.5
    assert planner.support_weights(step.swing_start + 0.1)["left"] == 0.0
    w = [planner.support_weights(t)["left"] for t in np.arange(step.transit_start, step.swing_start, 1e-4)]
    assert np.all(np.diff(w) <= 1e-12) and np.abs(np.diff(w)).max() < 1e-2  # smooth, monotone
    second = planner.queue[1]  # right swings (aligning step)
    assert planner.phase(second.swing_start + 0.01) == "left_support"
    assert planner.support_weights(second.swing_start + 0.01)["left"] == 1.0
    assert sum(planner.support_weights(0.93).values()) == pytest.approx(1.0)


def test_swing_trajectory():
    planner = make()
    step = planner.walk_to(0.3, 0.0, 0.2, t_now=0.0)[0]
    start = planner.feet[step.foot]
    mid_t = 0.5 * (step.swing_start + step.swing_end)
    pos, _ = planner.foot_poses(mid_t)[step.foot]
    assert pos[2] == pytest.approx(P.swing_height)
    p0, _ = planner.foot_poses(step.swing_start)[step.foot]
    p1, y1 = planner.foot_poses(step.swing_end)[step.foot]
    np.testing.assert_allclose(p0, [*start[0], 0.0], atol=1e-12)
    np.testing.assert_allclose(p1, [*step.pos, 0.0], atol=1e-12)
    assert y1 == pytest.approx(step.yaw)
    # Zero velocity at lift-off and touch-down (horizontal and vertical).
    eps = 1e-5
    for t in (step.swing_start, step.swing_end - eps):
        a, _ = planner.foot_poses(t)[step.foot]
        b, _ = planner.foot_poses(t + eps)[step.foot]
        assert np.abs(b - a).max() / eps < 1e-3
    # The support foot does not move.
    other = "right" if step.foot == "left" else "left"
    for t in np.linspace(step.transit_start, step.transit_end, 17):
        np.testing.assert_allclose(planner.foot_poses(t)[other][0][:2], planner.feet[other][0], atol=1e-12)


def test_zmp_reference_cache_matches_direct_evaluation_every_tick():
    """Called every tick (as the walking controller does), across grid refills, a queue change and the end."""
    planner = make()
    planner.walk_to(0.6, 0.0, 0.0, t_now=0.0)
    t_end = planner.queue[-1].transit_end + 2.5
    for k in range(round(t_end / DT)):
        t = k * DT
        if k == 1500:
            planner.advance(t)  # pops a step: the queue changes
        window = planner.zmp_reference(t, 1001, DT)
        if k % 37 == 0 or k in (1499, 1500, 1501):
            np.testing.assert_allclose(window, planner.zmp_reference_at(t + DT * np.arange(1001)), atol=1e-12)
    assert not window.flags.writeable


def test_float_poses_queue_length_and_cache_invalidation():
    planner = make()
    assert planner.queue_length == 0
    steps = planner.walk_to(0.6, 0.0, 0.1, t_now=0.0)
    assert planner.queue_length == len(steps) == len(planner.queue)
    t_end = steps[-1].transit_end
    for t in np.linspace(0.0, t_end + 0.5, 97):
        floats = planner.foot_pose_floats(float(t))
        for side, (pos, yaw) in planner.foot_poses(float(t)).items():
            np.testing.assert_array_equal(pos, floats[side][:3])
            assert yaw == floats[side][3]
    window = planner.zmp_reference(0.5, 1001, DT).copy()
    planner.invalidate_cache()
    np.testing.assert_array_equal(planner.zmp_reference(0.5, 1001, DT), window)  # rebuilt, same values
    planner.advance(steps[0].transit_end)
    assert planner.queue_length == len(steps) - 1
