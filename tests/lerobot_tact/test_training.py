"""The command lines of LeRobot's own trainer and evaluator."""

from __future__ import annotations

import sys

import pytest

from lerobot_tact.errors import TactError
from lerobot_tact.training import lerobot_eval_command


def test_the_eval_command_runs_lerobot_eval_on_the_plugin_env_with_the_given_settings(tmp_path):
    cmd = lerobot_eval_command(
        tmp_path / "ckpt", tmp_path / "out", n_episodes=4, batch_size=2, episode_length=30, box_position=0.1
    )
    assert cmd[:3] == [sys.executable, "-m", "lerobot.scripts.lerobot_eval"]
    args = dict(a.removeprefix("--").split("=", 1) for a in cmd[3:])
    assert args == {
        "policy.path": str(tmp_path / "ckpt"),
        "policy.device": "cpu",
        "env.type": "kaleido_box",
        "env.box_position": "0.1",
        "env.episode_length": "30",
        "eval.n_episodes": "4",
        "eval.batch_size": "2",
        "output_dir": str(tmp_path / "out"),
    }


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_episodes": 0}, "n_episodes = 0"),
        ({"batch_size": 1.5}, "batch_size = 1.5"),
        ({"episode_length": True}, "episode_length = True"),
        ({"box_postion": 0.1}, "unknown kaleido_box env fields ['box_postion']"),
    ],
)
def test_the_eval_command_refuses_bad_counts_and_unknown_env_fields(tmp_path, kwargs, message):
    settings = {"n_episodes": 1, "batch_size": 1, "episode_length": 10} | kwargs
    with pytest.raises(TactError, match=message.replace("[", r"\[").replace("]", r"\]")):
        lerobot_eval_command(tmp_path / "ckpt", tmp_path / "out", **settings)
