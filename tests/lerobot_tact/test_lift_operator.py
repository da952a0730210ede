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

    The skin sees the held box by proximity (cells at contact range) in every success; touch cells register
    it in some: the forearm contacts can fall between the taxels (README: 0-4 cells touch during the hold).
    """
    import gymnasium as gym

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.tasks import CRUSH_FORCE
    from lerobot_tact.teleop.scripted import LiftOperator

    env = gym.make("lerobot_tact/KaleidoBoxLift-v2", max_episode_steps=150)
    base = env.unwrapped
    wins = 0
    touch_seen = False
    for seed in SEEDS:
        op = LiftOperator(base, np.random.default_rng(seed))
        obs, info = env.reset(seed=seed, options={"box_width": width, "box_position": 0.0})
        op.reset()
        touched, near = [0], [0.0]
        for k in range(150):
            obs, _, term, trunc, info = env.step(op.act(k * 0.1))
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


@pytest.mark.parametrize("task", ["KaleidoBoxLift-v2", "KaleidoBoxCarry-v2"])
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
        record("KaleidoBoxReorient-v1", [0.0], 1, "local/x", str(tmp_path / "x"), box_widths=[0.27])


@pytest.mark.slow
@pytest.mark.parametrize("width", sorted(LIFT_BOX_WIDTHS.values()))
def test_carry_operator_holds_the_box_while_the_env_walks_1m(width):
    """Carry: the operator lifts, the env walks the robot 1 m back (walking mode), the box is still held."""
    import gymnasium as gym

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.kaleido_box_env import CARRY_WALK
    from lerobot_tact.teleop.scripted import LiftOperator

    env = gym.make("lerobot_tact/KaleidoBoxCarry-v2", max_episode_steps=300)
    base = env.unwrapped
    for seed, p in ((0, -0.04), (2, 0.04)):
        op = LiftOperator(base, np.random.default_rng(seed))
        env.reset(seed=seed, options={"box_width": width, "box_position": p})
        op.reset()
        pelvis0 = base.data.body("pelvis").xpos.copy()
        walked = False
        for k in range(300):
            _, _, term, trunc, info = env.step(op.act(k * 0.1))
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
