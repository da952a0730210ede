"""End to end through LeRobot's own trainer: a tiny on-disk dataset, `lerobot-train --policy.type=tact`."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_tact import features as ft
from lerobot_tact.policies.tact.skin_graph import SkinLayout
from lerobot_tact.training import lerobot_eval_command

IMAGE_HW = (32, 40)
LEROBOT_TRAIN = shutil.which("lerobot-train", path=str(Path(sys.executable).parent)) or shutil.which(
    "lerobot-train"
)


def _make_dataset(
    root: Path, *, seed: int = 0, state_scale: float = 1.0, image_hw: tuple[int, int] = IMAGE_HW
) -> None:
    """Two episodes of 8 frames; touch cells 80.. and every proximity value are never active (std 0)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_tact.recording import dataset_features

    features = dataset_features("touch_proximity", (*image_hw, 3), video=False)
    ds = LeRobotDataset.create("local/tact_tiny", fps=10, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for _ in range(2):
        for _ in range(8):
            touch = (rng.random(ft.N_CELLS) > 0.9).astype(np.float32)  # most cells never touched
            touch[80:] = 0.0
            ds.add_frame(
                {
                    ft.OBS_STATE: (state_scale * rng.standard_normal(ft.STATE_DIM)).astype(np.float32),
                    ft.OBS_TACTILE: np.concatenate([touch, np.zeros(ft.N_CELLS, np.float32)]),
                    ft.OBS_IMAGE_HEAD: rng.integers(0, 255, (*image_hw, 3), dtype=np.uint8),
                    ft.ACTION: rng.standard_normal(ft.ACTION_DIM).astype(np.float32),
                    "task": "tilt the box",
                }
            )
        ds.save_episode()
    ds.finalize()
    n = ft.N_CELLS
    SkinLayout(
        n_cells=n,
        neighbors=[[(i - 1) % n, (i + 1) % n] for i in range(n)],
        positions=[[0.0, 0.0, 0.01 * i] for i in range(n)],
        normals=[[1.0, 0.0, 0.0]] * n,
        patch_ids=[i * 11 // n for i in range(n)],
        patch_names=[f"patch_{k}" for k in range(11)],
    ).save(root)


def _run(args: list[str], cwd: Path, *, check: bool = True) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "HF_HUB_OFFLINE": "1",
        "WANDB_MODE": "disabled",
        "HF_LEROBOT_HOME": str(cwd / "home"),
    }
    # Independent of how the package registers itself: load the policy package explicitly.
    cmd = [LEROBOT_TRAIN, "--discover_packages_path=lerobot_tact.policies.tact", *args]
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    if check:
        assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    return proc


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("tact_ds") / "dataset"
    _make_dataset(root)
    return root


COMMON = [
    "--dataset.repo_id=local/tact_tiny",
    "--policy.type=tact",
    "--policy.size=tiny",
    "--policy.chunk_size=4",
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--policy.pretrained_backbone_weights=null",
    "--batch_size=2",
    "--num_workers=0",
    "--log_freq=1",
    "--wandb.enable=false",
]

pytestmark = pytest.mark.skipif(LEROBOT_TRAIN is None, reason="lerobot-train not installed")


def test_lerobot_train_without_vision_ignores_the_camera(dataset_root, tmp_path):
    out = tmp_path / "out"
    _run(
        [*COMMON, f"--dataset.root={dataset_root}", "--policy.variant=tact_wo_vision", "--steps=1"]
        + ["--save_freq=1", f"--output_dir={out}"],
        tmp_path,
    )
    model_dir = out / "checkpoints" / "000001" / "pretrained_model"
    cfg = json.loads((model_dir / "config.json").read_text())
    assert cfg["use_vision"] is False
    from safetensors import safe_open

    with safe_open(model_dir / "model.safetensors", "pt") as f:
        assert not any(k.startswith("model.backbone") for k in f.keys())  # noqa: SIM118


def test_lerobot_train_and_resume(dataset_root, tmp_path):
    root, out = dataset_root, tmp_path / "out"
    _run(
        [
            *COMMON,
            f"--dataset.root={root}",
            "--policy.variant=tact_gcn1",
            "--steps=2",
            "--save_freq=2",
            f"--output_dir={out}",
        ],
        tmp_path,
    )
    model_dir = out / "checkpoints" / "000002" / "pretrained_model"
    cfg = json.loads((model_dir / "config.json").read_text())
    assert cfg["type"] == "tact" and cfg["variant"] == "tact_gcn1" and cfg["tactile_gcn_dims"] == [16]
    assert cfg["skin_adjacency"] is not None and len(cfg["skin_adjacency"]) == ft.N_CELLS  # from the dataset
    assert cfg["dim_model"] == 32 and cfg["chunk_size"] == 4
    assert set(cfg["input_features"]) == {ft.OBS_STATE, ft.OBS_TACTILE, ft.OBS_IMAGE_HEAD}

    _run(
        [f"--config_path={model_dir / 'train_config.json'}", "--resume=true", "--steps=3", "--save_freq=1"],
        tmp_path,
    )
    assert (out / "checkpoints" / "000003" / "pretrained_model" / "model.safetensors").exists()

    # The checkpoint loads back into a working policy with its processors (as lerobot-eval does).
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_tact.policies.tact.modeling_tact import TACTPolicy

    policy = TACTPolicy.from_pretrained(out / "checkpoints" / "000003" / "pretrained_model")
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(model_dir))
    import torch

    obs = {
        ft.OBS_STATE: torch.zeros(ft.STATE_DIM),
        ft.OBS_TACTILE: torch.ones(2 * ft.N_CELLS),  # every cell touched, most never were in the data
        ft.OBS_IMAGE_HEAD: torch.rand(3, *IMAGE_HW),
    }
    batch = pre(obs)
    assert torch.isfinite(batch[ft.OBS_TACTILE]).all() and batch[ft.OBS_TACTILE].abs().max() < 100
    action = post(policy.select_action(batch))
    assert action.shape == (1, ft.ACTION_DIM) and torch.isfinite(action).all()


def _tactile_probe(n: int = 2 * ft.N_CELLS) -> dict:
    """One observation touching cell 0 (active in the data) and cell 100 (never touched), 0.5 each."""
    import torch

    tactile = torch.zeros(n)
    tactile[[0, 100]] = 0.5
    return {ft.OBS_STATE: torch.ones(ft.STATE_DIM), ft.OBS_TACTILE: tactile}


def test_fine_tuning_with_policy_path_keeps_the_tactile_floor(dataset_root, tmp_path):
    """`lerobot-train --policy.path` swaps in the new dataset's statistics; the tactile floor must survive."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_tact.policies.tact import TACTConfig

    # The pretrained checkpoint, made as lerobot-train makes one (factory policy, dataset-stat processors).
    meta = LeRobotDatasetMetadata("local/tact_tiny", root=dataset_root)
    cfg = TACTConfig(variant="tact_wo_vision", size="tiny", chunk_size=4, device="cpu", push_to_hub=False)
    cfg.pretrained_backbone_weights = None
    policy = make_policy(cfg, ds_meta=meta)
    base = tmp_path / "base"
    policy.save_pretrained(base)
    for proc in make_pre_post_processors(cfg, dataset_stats=meta.stats):
        proc.save_pretrained(base)
    # Fine-tuning data: another dataset (state spread 3x); touch cells 80.. still never touched.
    new_root = tmp_path / "new_dataset"
    _make_dataset(new_root, seed=1, state_scale=3.0)
    out = tmp_path / "tuned"
    _run(
        [
            "--dataset.repo_id=local/tact_tiny",
            f"--dataset.root={new_root}",
            f"--policy.path={base}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--batch_size=2",
            "--num_workers=0",
            "--wandb.enable=false",
            "--steps=2",
            "--save_freq=2",
            f"--output_dir={out}",
        ],
        tmp_path,
    )
    tuned = out / "checkpoints" / "000002" / "pretrained_model"
    new_stats = LeRobotDatasetMetadata("local/tact_tiny", root=new_root).stats
    assert (np.asarray(new_stats[ft.OBS_TACTILE]["std"]) == 0).sum() >= ft.N_CELLS  # raw: a zero std

    pre_base, _ = make_pre_post_processors(cfg, pretrained_path=str(base))
    pre_tuned, _ = make_pre_post_processors(cfg, pretrained_path=str(tuned))
    x_base = pre_base(_tactile_probe())[ft.OBS_TACTILE][0]
    x_tuned = pre_tuned(_tactile_probe())[ft.OBS_TACTILE][0]
    limit = cfg.tactile_input_clip
    assert torch.isfinite(x_tuned).all() and x_tuned.abs().max() < limit  # no first-touch saturation
    assert 0 < x_tuned[100] < limit and 0 < x_tuned[0] < limit
    torch.testing.assert_close(x_tuned, x_base)  # the tactile statistics the network was trained with
    # LeRobot's rule for the other inputs is kept: the state is normalised with the new dataset's statistics.
    s = pre_tuned(_tactile_probe())[ft.OBS_STATE][0]
    mean, std = (torch.as_tensor(np.asarray(new_stats[ft.OBS_STATE][k])) for k in ("mean", "std"))
    torch.testing.assert_close(s, ((1 - mean) / (std + 1e-8)).float(), rtol=1e-5, atol=1e-5)
    # The saved tactile step holds floored statistics: no zero scale anywhere.
    from safetensors.torch import load_file

    (state_file,) = tuned.glob("policy_preprocessor_step_*_tact_tactile_normalizer.safetensors")
    assert load_file(state_file)[f"{ft.OBS_TACTILE}.std"].min() > 0


@pytest.mark.slow
def test_checkpoint_trained_with_amp_evaluates_in_lerobot_eval(tmp_path):
    """use_amp: the action leaves the model bfloat16 (CPU autocast); lerobot-eval takes it as numpy."""
    root = tmp_path / "dataset"
    _make_dataset(root, image_hw=tuple(ft.IMAGE_SHAPE[:2]))  # the env's camera size
    out = tmp_path / "out"
    _run(
        [*COMMON, f"--dataset.root={root}", "--policy.use_amp=true", "--steps=1", "--save_freq=1"]
        + [f"--output_dir={out}"],
        tmp_path,
    )
    model_dir = out / "checkpoints" / "000001" / "pretrained_model"
    assert json.loads((model_dir / "config.json").read_text())["use_amp"] is True
    eval_out = tmp_path / "eval"
    cmd = lerobot_eval_command(model_dir, eval_out, n_episodes=1, batch_size=1, episode_length=3)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert json.loads((eval_out / "eval_info.json").read_text())["overall"]["n_episodes"] == 1
