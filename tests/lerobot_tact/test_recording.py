"""Recording to a LeRobotDataset: round trip, features, skin layout, resume without duplicates."""

import json

import numpy as np
import pytest

from lerobot_tact.errors import TactError
from lerobot_tact.features import ACTION_NAMES, OBS_IMAGE_HEAD, OBS_TACTILE, STATE_NAMES
from lerobot_tact.recording import EPISODES_META, SKIN_LAYOUT_FILE, read_episode_meta, record


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "demo"
    s = record(
        "KaleidoBoxReorient-v8",
        [0.0],
        2,
        "local/test_rec",
        str(root),
        keep_failures=True,
        max_steps=12,
        video=False,
        progress=False,
    )
    return root, s


def test_dataset_reads_back_with_features_and_layout(recorded):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, s = recorded
    assert s.kept == 2
    ds = LeRobotDataset("local/test_rec", root=root)
    assert ds.meta.total_episodes == 2 and ds.fps == 10
    assert ds.meta.features["action"]["names"] == list(ACTION_NAMES)
    assert ds.meta.features["observation.state"]["names"] == list(STATE_NAMES)
    assert ds[0][OBS_TACTILE].shape == (326,)
    layout = json.loads((root / "meta" / SKIN_LAYOUT_FILE).read_text())
    assert layout["n_cells"] == 163 and len(layout["neighbors"]) == 163
    meta = [json.loads(line) for line in (root / "meta" / EPISODES_META).read_text().splitlines()]
    assert [m["episode_index"] for m in meta] == [0, 1]
    assert meta[0]["operator_seed"] != meta[1]["operator_seed"]


def test_recorded_actions_replay_identically(recorded):
    """The recorded actions and tactile values are exactly what the env saw: replaying reproduces them."""
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, _ = recorded
    ds = LeRobotDataset("local/test_rec", root=root)
    meta = json.loads((root / "meta" / EPISODES_META).read_text().splitlines()[0])
    frames = [ds[i] for i in range(meta["steps"])]  # episode 0 comes first
    assert len(frames) == meta["steps"] > 0 and all(int(f["episode_index"]) == 0 for f in frames)
    env = gym.make("lerobot_tact/KaleidoBoxReorient-v8", max_episode_steps=12)
    obs, _ = env.reset(seed=meta["operator_seed"], options={"box_position": meta["box_position"]})
    for fr in frames:
        np.testing.assert_allclose(obs["tactile"], fr[OBS_TACTILE].numpy(), atol=1e-6)
        obs, *_ = env.step(fr["action"].numpy())


def test_resume_fills_up_without_duplicates(recorded):
    root, _ = recorded
    s = record(
        "KaleidoBoxReorient-v8",
        [0.0],
        3,
        "local/test_rec",
        str(root),
        keep_failures=True,
        max_steps=12,
        video=False,
        progress=False,
    )
    assert s.kept == 1
    meta = [json.loads(line) for line in (root / "meta" / EPISODES_META).read_text().splitlines()]
    assert [m["episode_index"] for m in meta] == [0, 1, 2]
    assert len({m["operator_seed"] for m in meta}) == 3


def test_plain_act_trains_on_the_recording_unchanged(recorded, tmp_path):
    """LeRobot's own ACT (not our policy) trains 2 steps on the recorded dataset and saves a checkpoint."""
    import os
    import subprocess
    import sys

    root, _ = recorded
    out = tmp_path / "act"
    cmd = [
        sys.executable,
        "-m",
        "lerobot.scripts.lerobot_train",
        "--policy.type=act",
        "--policy.dim_model=32",
        "--policy.dim_feedforward=64",
        "--policy.n_heads=2",
        "--policy.chunk_size=5",
        "--policy.n_action_steps=5",
        "--policy.pretrained_backbone_weights=null",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        "--dataset.repo_id=local/test_rec",
        f"--dataset.root={root}",
        "--batch_size=2",
        "--steps=2",
        "--save_freq=2",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={out}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "home")}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    cfg = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert cfg["type"] == "act"
    assert cfg["input_features"]["observation.tactile"]["shape"] == [326]  # seen (and ignored) by plain ACT


def test_position_jitter_places_each_box_near_its_nominal_position(tmp_path):
    """Jittered demos keep their nominal position (for subsets); the box was where the metadata says."""
    import gymnasium as gym

    kw = dict(keep_failures=True, max_steps=2, video=False, progress=False, position_jitter=0.03)
    record("KaleidoBoxReorient-v8", [0.1], 3, "local/test_jit", str(tmp_path / "a"), **kw)
    record("KaleidoBoxReorient-v8", [0.1], 3, "local/test_jit", str(tmp_path / "b"), **kw)
    meta = [
        [json.loads(line) for line in (tmp_path / r / "meta" / EPISODES_META).read_text().splitlines()]
        for r in ("a", "b")
    ]
    placed = [m["placed_position"] for m in meta[0]]
    assert [m["box_position"] for m in meta[0]] == [0.1] * 3
    assert all(abs(x - 0.1) <= 0.03 for x in placed) and len(set(placed)) == 3
    assert placed == [m["placed_position"] for m in meta[1]]  # deterministic given the seeds
    # The first recorded head image is the env's at the placed position, not at the nominal one.
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    first = LeRobotDataset("local/test_jit", root=tmp_path / "a")[0][OBS_IMAGE_HEAD].numpy()
    env = gym.make("lerobot_tact/KaleidoBoxReorient-v8")
    views = {}
    for p in (placed[0], 0.1):
        obs, _ = env.reset(seed=meta[0][0]["operator_seed"], options={"box_position": p})
        views[p] = obs["pixels"]["head"].transpose(2, 0, 1) / 255.0
    np.testing.assert_allclose(first, views[placed[0]], atol=1e-6)
    assert np.abs(first - views[0.1]).max() > 0.1


@pytest.mark.parametrize("jitter", [-0.01, float("nan")])
def test_bad_position_jitter_is_refused(tmp_path, jitter):
    with pytest.raises(TactError, match="position_jitter"):
        record("KaleidoBoxReorient-v8", [0.0], 1, "local/x", str(tmp_path), position_jitter=jitter)


@pytest.mark.parametrize("task", ["lift", "lerobot_tact/KaleidoBoxLift-v8", "KaleidoBoxLift-v8"])
def test_a_task_is_named_by_its_gym_id_or_its_task_name(tmp_path, task):
    # The task resolves (the box widths are accepted as a lift's), so the next check is the one that fails.
    with pytest.raises(TactError, match="episodes_per_position"):
        record(task, [0.0], 0, "local/x", str(tmp_path), box_widths=[0.27])


def test_a_task_named_by_its_task_name_records_that_task(tmp_path):
    from lerobot_tact.envs.scene import BOX_MASS_DRAW

    root = tmp_path / "ds"
    summary = record(
        "lift", [0.0], 1, "local/by_name", str(root), max_steps=2, keep_failures=True, progress=False
    )
    assert summary.kept == 1
    (meta,) = read_episode_meta(root)
    lo, hi = BOX_MASS_DRAW["lift"]  # the lift's fragile box, not the reorientation's
    assert lo <= meta["box_mass"] <= hi


def test_an_unknown_task_is_refused_with_the_tasks_that_record(tmp_path):
    with pytest.raises(
        TactError,
        match=r"supports KaleidoBoxReorient-v8, .* \(or reorient, lift, carry, bag_hug\), got 'push'",
    ):
        record("push", [0.0], 1, "local/x", str(tmp_path))


def test_each_episode_records_its_control_rate_and_a_dataset_keeps_one(recorded, tmp_path):
    """The metadata says at which controller rate a demonstration ran; resuming at another rate is refused."""
    root, _ = recorded
    meta = [json.loads(line) for line in (root / "meta" / EPISODES_META).read_text().splitlines()]
    assert {m["control_hz"] for m in meta} == {500}
    kw = dict(keep_failures=True, max_steps=2, video=False, progress=False)
    record(
        "KaleidoBoxReorient-v8",
        [0.0],
        1,
        "local/test_hz",
        str(tmp_path / "a"),
        **kw,
        env_kwargs={"control_hz": 100},
    )
    line = (tmp_path / "a" / "meta" / EPISODES_META).read_text().splitlines()[0]
    assert json.loads(line)["control_hz"] == 100
    with pytest.raises(
        TactError, match=r"recorded with control_hz \[100\] \[Hz\]; this recording runs at 500 Hz"
    ):
        record("KaleidoBoxReorient-v8", [0.0], 2, "local/test_hz", str(tmp_path / "a"), **kw)
    assert len((tmp_path / "a" / "meta" / EPISODES_META).read_text().splitlines()) == 1  # nothing lost
