"""The scripted lift operator: seeded lift episodes per box width, and a lift recording round trip."""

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
    """At p = 0 the operator holds each paper box up on >= 2 of 3 seeds, with skin contact, uncrushed."""
    import gymnasium as gym

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.tasks import CRUSH_FORCE
    from lerobot_tact.teleop.scripted import LiftOperator

    env = gym.make("lerobot_tact/KaleidoBoxLift-v1", max_episode_steps=150)
    base = env.unwrapped
    wins = 0
    for seed in SEEDS:
        op = LiftOperator(base, np.random.default_rng(seed))
        obs, info = env.reset(seed=seed, options={"box_width": width, "box_position": 0.0})
        op.reset()
        touched = []
        for k in range(150):
            obs, _, term, trunc, info = env.step(op.act(k * 0.1))
            if info["box_height"] > 0.10:
                touched.append(int(np.sum(obs["tactile"][:163] > 0)))
            if term or trunc:
                break
        if info["is_success"]:
            wins += 1
            assert not info["crushed"] and info["squeeze_force"] < CRUSH_FORCE
            assert touched and max(touched) > 0, "no skin cell registered the held box"
    env.close()
    assert wins >= 2, f"width {width}: {wins}/3 seeded lift episodes succeeded"


def test_lift_recording_reads_back(tmp_path):
    """One short lift episode recorded with keep_failures (width a recording parameter) reads back."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "lift"
    s = record(
        "KaleidoBoxLift-v1",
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
