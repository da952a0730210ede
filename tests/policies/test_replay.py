"""Replay baseline: built from a dataset, replays each episode's actions exactly, seeded, batched, saved."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_tact import features as ft
from lerobot_tact.errors import TactError
from lerobot_tact.policies.replay.configuration_replay import ReplayConfig
from lerobot_tact.policies.replay.modeling_replay import ReplayPolicy
from lerobot_tact.training import lerobot_eval_command

LENGTHS = (5, 8, 3)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Three episodes of known actions (episode e, step t: every entry = 100 e + t)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path_factory.mktemp("replay") / "ds"
    features = {
        ft.OBS_STATE: {"dtype": "float32", "shape": (ft.STATE_DIM,), "names": list(ft.STATE_NAMES)},
        ft.ACTION: {"dtype": "float32", "shape": (ft.ACTION_DIM,), "names": list(ft.ACTION_NAMES)},
    }
    ds = LeRobotDataset.create("local/replay", fps=10, features=features, root=root, use_videos=False)
    for e, n in enumerate(LENGTHS):
        for t in range(n):
            ds.add_frame(
                {
                    ft.OBS_STATE: np.zeros(ft.STATE_DIM, np.float32),
                    ft.ACTION: np.full(ft.ACTION_DIM, 100 * e + t, np.float32),
                    "task": "tilt the box",
                }
            )
        ds.save_episode()
    ds.finalize()
    return root


def _obs(b: int = 1) -> dict:
    return {ft.OBS_STATE: torch.zeros(b, ft.STATE_DIM)}


def _rollout(policy: ReplayPolicy, steps: int, b: int = 1) -> np.ndarray:
    return np.stack([policy.select_action(_obs(b)).numpy() for _ in range(steps)])  # (T, B, A)


def test_replays_each_episode_exactly_then_holds_the_last_action(dataset):
    policy = ReplayPolicy.from_dataset("local/replay", dataset)
    assert policy.config.num_episodes == 3 and policy.config.max_length == max(LENGTHS)
    seen = set()
    for _ in range(12):
        policy.reset()
        acts = _rollout(policy, 10)[:, 0, 0]
        e = int(policy.current_episodes[0])
        seen.add(e)
        n = LENGTHS[e]
        expected = [100 * e + min(t, n - 1) for t in range(10)]
        np.testing.assert_array_equal(acts, expected)
    assert seen == {0, 1, 2}  # random choice over all demonstrations


def test_episode_subset_and_seeding(dataset):
    policy = ReplayPolicy.from_dataset("local/replay", dataset, episodes=[1])
    assert policy.config.num_episodes == 1
    np.testing.assert_array_equal(_rollout(policy, 2)[:, 0, 0], [100, 101])

    def draws(p, seed):
        p.seed(seed)
        out = []
        for _ in range(6):
            p.reset()
            p.select_action(_obs())
            out.append(int(p.current_episodes[0]))
        return out

    full = ReplayPolicy.from_dataset("local/replay", dataset)
    assert draws(full, 7) == draws(full, 7)
    assert draws(full, 7) != draws(full, 8) or draws(full, 7) != draws(full, 9)


def test_batched_envs_get_independent_episodes(dataset):
    policy = ReplayPolicy.from_dataset("local/replay", dataset)
    policy.seed(0)
    acts = _rollout(policy, 3, b=16)
    eps = policy.current_episodes.numpy()
    assert len(set(eps.tolist())) > 1
    np.testing.assert_array_equal(acts[0, :, 0], 100 * eps)


def test_save_load_round_trip(dataset, tmp_path):
    policy = ReplayPolicy.from_dataset("local/replay", dataset)
    policy.save_pretrained(tmp_path)
    loaded = ReplayPolicy.from_pretrained(tmp_path)
    torch.testing.assert_close(loaded.actions, policy.actions)
    torch.testing.assert_close(loaded.lengths, policy.lengths)


def test_errors():
    with pytest.raises(TactError, match="num_episodes"):
        ReplayConfig(num_episodes=0)
    with pytest.raises(TactError, match="action"):
        ReplayPolicy(ReplayConfig(output_features={}))
    cfg = ReplayConfig(output_features={ft.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(26,))})
    with pytest.raises(TactError, match="not trained"):
        ReplayPolicy(cfg).forward({})


@pytest.mark.timeout(300)
@pytest.mark.parametrize(
    ("task", "batch_size"),
    [
        ("KaleidoBoxReorient-v8", 1),
        ("KaleidoBoxLift-v8", 1),
        ("KaleidoBoxCarry-v8", 1),
        # Passes on its own (27 s); inside the full suite both forkserver workers spun at 95 % CPU for minutes
        # (not understood yet), so the async batch runs with the slow tests.
        pytest.param("KaleidoBoxReorient-v8", 2, marks=pytest.mark.slow),
    ],
)
def test_lerobot_eval_runs_replay_in_kaleido_box(tmp_path, task, batch_size):
    """lerobot-eval --env.type=kaleido_box, each task (1 env, or 2 async envs): episodes, rewards, videos."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv

    rest = KaleidoBoxEnv().rest_action
    root = tmp_path / "ds"
    features = {ft.ACTION: {"dtype": "float32", "shape": (ft.ACTION_DIM,), "names": list(ft.ACTION_NAMES)}}
    ds = LeRobotDataset.create("local/replay_rest", fps=10, features=features, root=root, use_videos=False)
    for _ in range(2):
        for _ in range(3):
            ds.add_frame({ft.ACTION: rest, "task": "tilt the box"})
        ds.save_episode()
    ds.finalize()
    ckpt = tmp_path / "replay"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    build = [sys.executable, "-m", "lerobot_tact.cli", "build-replay", "--repo-id=local/replay_rest"]
    subprocess.run([*build, f"--root={root}", f"--output-dir={ckpt}"], check=True, env=env, timeout=120)
    out = tmp_path / "eval"
    cmd = lerobot_eval_command(ckpt, out, n_episodes=2, batch_size=batch_size, episode_length=3, task=task)
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-4000:]
    info = json.loads((out / "eval_info.json").read_text())["overall"]
    assert info["n_episodes"] == 2
    assert len(info["video_paths"]) == 2 and all(os.path.getsize(v) > 1000 for v in info["video_paths"])
    # Holding the rest pose for 0.3 s moves no box: no success, no fall or drop penalty, no height reward.
    assert info["pc_success"] == 0.0 and info["avg_sum_reward"] == 0.0
