"""The scripted lift operator: seeded lift and carry episodes per box width, a lift recording round trip."""

import json

import numpy as np
import pytest

from lerobot_tact.envs.scene import LIFT_BOX_WIDTHS
from lerobot_tact.features import OBS_TACTILE
from lerobot_tact.recording import EPISODES_META, record

SEEDS = (0, 1, 2)


@pytest.mark.slow
@pytest.mark.parametrize("width", sorted(LIFT_BOX_WIDTHS.values()))
def test_lift_operator_succeeds_at_each_width(width):
    """At p = 0 the operator holds each paper box up on >= 2 of 3 seeds, uncrushed, seen by the skin.

    The skin sees the held box by proximity (cells at contact range) in every success, and touch cells
    register it in at least one (in the v6 hold about one cell per forearm plus the wrist patches touch).
    """
    import gymnasium as gym

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.tasks import CRUSH_FORCE
    from lerobot_tact.teleop.scripted import LiftOperator

    env = gym.make("lerobot_tact/KaleidoBoxLift-v8", max_episode_steps=150)
    base = env.unwrapped
    wins = 0
    touch_seen = False
    for seed in SEEDS:
        op = LiftOperator(base, np.random.default_rng(seed))
        obs, info = env.reset(seed=seed, options={"box_width": width, "box_position": 0.0})
        op.reset()
        touched, near = [0], [0.0]
        for k in range(150):
            obs, _, term, trunc, info = env.step(op.act(k * 0.1, obs))
            if info["box_height"] > 0.10:
                touched.append(int(np.sum(obs["tactile"][:163] > 0)))
                near.append(float(np.max(obs["tactile"][163:])))
            if term or trunc:
                break
        if info["is_success"]:
            wins += 1
            assert not info["crushed"] and info["squeeze_force"] < CRUSH_FORCE
            assert max(near) > 0.9, f"seed {seed}: no skin cell saw the held box within 1 cm"
            touch_seen |= max(touched) > 0
    env.close()
    assert wins >= 2, f"width {width}: {wins}/3 seeded lift episodes succeeded"
    assert touch_seen, f"width {width}: no touch cell registered the held box in any success"


@pytest.mark.parametrize("task", ["KaleidoBoxLift-v8", "KaleidoBoxCarry-v8"])
def test_lift_recording_reads_back(tmp_path, task):
    """One short lift (or carry) episode recorded with keep_failures (width a parameter) reads back."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "lift"
    s = record(
        task,
        [0.0],
        1,
        "local/test_lift_rec",
        str(root),
        keep_failures=True,
        max_steps=8,
        video=False,
        progress=False,
        box_widths=[0.21],
    )
    assert s.kept == 1
    ds = LeRobotDataset("local/test_lift_rec", root=root)
    assert ds.meta.total_episodes == 1 and len(ds) == 8
    assert ds[0][OBS_TACTILE].shape == (326,)
    meta = [json.loads(line) for line in (root / "meta" / EPISODES_META).read_text().splitlines()]
    assert len(meta) == 1 and meta[0]["box_width"] == pytest.approx(0.21) and meta[0]["steps"] == 8


def test_box_widths_are_refused_for_reorient(tmp_path):
    from lerobot_tact.errors import TactError

    with pytest.raises(TactError, match="box_widths"):
        record("KaleidoBoxReorient-v8", [0.0], 1, "local/x", str(tmp_path / "x"), box_widths=[0.27])


@pytest.mark.slow
@pytest.mark.parametrize("width", sorted(LIFT_BOX_WIDTHS.values()))
def test_carry_operator_holds_the_box_while_the_env_walks_1m(width):
    """Carry: the operator lifts, the env walks the robot 1 m back (walking mode), the box is still held."""
    import gymnasium as gym

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.kaleido_box_env import CARRY_WALK
    from lerobot_tact.teleop.scripted import LiftOperator

    env = gym.make("lerobot_tact/KaleidoBoxCarry-v8", max_episode_steps=300)
    base = env.unwrapped
    for seed, p in ((0, -0.04), (2, 0.04)):
        op = LiftOperator(base, np.random.default_rng(seed))
        obs, _ = env.reset(seed=seed, options={"box_width": width, "box_position": p})
        op.reset()
        pelvis0 = base.data.body("pelvis").xpos.copy()
        walked = False
        for k in range(300):
            obs, _, term, trunc, info = env.step(op.act(k * 0.1, obs))
            walked |= info["walking"]
            if term or trunc:
                break
        assert walked and info["is_success"], (
            f"width {width} seed {seed}: {info['failure_reason'] or 'timeout'}"
        )
        assert info["box_height"] > 0.10 and not info["fall"]
        moved = base.data.body("pelvis").xpos - pelvis0
        assert abs(moved[0] - CARRY_WALK[0]) < 0.05 and abs(moved[1]) < 0.05, moved
    env.close()


def test_squeeze_scales_the_touch_target_and_is_checked():
    """``squeeze`` scales the grip's touch target and nothing else of the seeded plan; bad ones are named."""
    import dataclasses

    from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
    from lerobot_tact.errors import TactError
    from lerobot_tact.teleop.scripted import LiftOperator

    env = KaleidoBoxEnv(task="lift", box_width=0.27, box_position=0.0)
    env.reset(seed=0)
    plans = {}
    for squeeze in (1.0, 1.4):
        op = LiftOperator(env, np.random.default_rng(3), squeeze=squeeze)
        op.reset()
        plans[squeeze] = op.plan
    assert plans[1.4].grip_touch == pytest.approx(1.4 * plans[1.0].grip_touch)
    for f in dataclasses.fields(plans[1.0]):
        if f.name != "grip_touch":
            np.testing.assert_array_equal(getattr(plans[1.4], f.name), getattr(plans[1.0], f.name))
    for bad in (0.0, -1.0, float("nan"), "1"):
        with pytest.raises(TactError, match="squeeze"):
            LiftOperator(env, np.random.default_rng(0), squeeze=bad)
    env.close()


def _touch_both(env, left: float, right: float) -> np.ndarray:
    touch = np.zeros(env.layout.n_cells)
    for side, value in (("l", left), ("r", right)):
        touch[env.layout.patch_cells(f"{side}_forearm_b")[:4]] = value / 4
    return touch


@pytest.fixture
def lift_op():
    """A lift operator just reset on a 0.27 m box at p = 0 (no step taken)."""
    from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
    from lerobot_tact.teleop.scripted import LiftOperator

    env = KaleidoBoxEnv(task="lift", box_width=0.27, box_position=0.0)
    env.reset(seed=0)
    op = LiftOperator(env, np.random.default_rng(0))
    op.reset()
    yield env, op
    env.close()


def test_the_arms_close_until_each_feels_the_box_then_squeeze_to_the_touch_target(lift_op):
    env, op = lift_op
    pl = op.plan
    t = 0.0
    while t < pl.t_reach + 0.5:
        op.sense.update(_touch_both(env, 0.0, 0.0))
        op.robot_targets(t)
        t += 0.1
    assert op.phase == "close"
    op.sense.update(_touch_both(env, 0.5 * pl.grip_touch, 0.0))  # the left arm feels the box
    op.robot_targets(t)
    left, right = op._press["l"], op._press["r"]
    op.sense.update(_touch_both(env, 0.5 * pl.grip_touch, 0.0))
    op.robot_targets(t + 0.1)
    assert op._press["r"] > right  # the right arm keeps closing ...
    assert op._press["l"] == left  # ... the left one, in contact, waits for it
    assert op.phase == "close"
    op.sense.update(_touch_both(env, 0.5 * pl.grip_touch, 0.5 * pl.grip_touch))
    op.robot_targets(t + 0.2)
    assert op.phase == "squeeze"
    before = dict(op._press)
    op.sense.update(_touch_both(env, 0.5 * pl.grip_touch, 2.0 * pl.grip_touch))
    op.robot_targets(t + 0.3)
    assert op._press["l"] > before["l"] and op._press["r"] < before["r"]  # light: in; strong: out
    t += 0.4
    while op.phase == "squeeze" and t < 30:
        op.sense.update(_touch_both(env, pl.grip_touch, pl.grip_touch))
        op.robot_targets(t)
        t += 0.1
    assert op.phase == "lift"


def test_a_slipping_grip_squeezes_harder_and_a_dropped_box_is_gripped_again(lift_op):
    from lerobot_tact.teleop.scripted import LiftOperator

    env, op = lift_op
    pl = op.plan
    t = 0.0
    while op.phase != "lift" and t < 30:
        level = pl.grip_touch if t > pl.t_reach else 0.0
        op.sense.update(_touch_both(env, level, level))
        op.robot_targets(t)
        t += 0.1
    target = op._target["l"]
    op.sense.update(_touch_both(env, 0.2 * pl.grip_touch, pl.grip_touch))  # the left grip fades
    op.robot_targets(t)
    assert op._target["l"] == pytest.approx(target * LiftOperator.REGRIP_GAIN)
    assert op._target["r"] == pytest.approx(target)
    for k in range(3):  # nothing felt on either arm: the box is gone
        op.sense.update(_touch_both(env, 0.0, 0.0))
        op.robot_targets(t + 0.1 * (k + 1))
    assert op.phase == "close" and any("re-grip" in e for _, e in op.events)


@pytest.mark.slow
def test_a_1kg_box_is_carried_1m_and_held_30s_standing():
    """A 1 kg box between the forearms, walked 1 m and held 30 s standing.

    The carry env with ``box_mass=1.0`` (2.5x the fragile box) and the operator's grip 1.4x firmer: lift,
    the env's 1 m walk back, then 30 s more standing with the box held, without a fall, drop or crush.
    """
    import gymnasium as gym

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.kaleido_box_env import CARRY_WALK
    from lerobot_tact.teleop.scripted import LiftOperator

    env = gym.make("lerobot_tact/KaleidoBoxCarry-v8", box_mass=1.0).unwrapped
    for seed, p in ((0, -0.04), (1, 0.0)):
        op = LiftOperator(env, np.random.default_rng(seed), squeeze=1.4)
        obs, _ = env.reset(seed=seed, options={"box_width": 0.27, "box_position": p})
        assert env.model.body_mass[env.model.body("box").id] == pytest.approx(1.0)
        op.reset()
        pelvis0 = env.data.body("pelvis").xpos.copy()
        for k in range(300):
            obs, _, term, _, info = env.step(op.act(k * 0.1, obs))
            if term:
                break
        assert info["is_success"], f"seed {seed}: carry {info['failure_reason'] or 'timeout'}"
        moved = env.data.body("pelvis").xpos - pelvis0
        assert abs(moved[0] - CARRY_WALK[0]) < 0.05 and abs(moved[1]) < 0.05, moved
        lowest = np.inf
        for j in range(k + 1, k + 1 + 300):  # 30 s more, standing
            obs, _, _, _, info = env.step(op.act(j * 0.1, obs))
            failed = info["fall"] or info["crushed"] or info["dropped"]
            assert not failed, f"seed {seed}: {info['failure_reason']} at {j * 0.1:.1f} s"
            lowest = min(lowest, info["box_height"])
        assert lowest > 0.10, f"seed {seed}: the box sank to {lowest:.3f} m above the table while standing"
    env.close()
