"""make_tact_pre_post_processors: safe tactile statistics, tactile batching, save/load."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lerobot.configs import NormalizationMode

from lerobot_tact.policies.tact.processor_tact import (
    AddTactileBatchDimStep,
    floor_tactile_stats,
    make_tact_pre_post_processors,
)
from tests.policies.conftest import make_config


def _stats(tac_std, tac_mean=None):
    tac_std = np.asarray(tac_std, dtype=np.float32)
    return {
        "observation.state": {
            "mean": np.zeros(16, np.float32),
            "std": np.ones(16, np.float32),
            "min": -np.ones(16, np.float32),
            "max": np.ones(16, np.float32),
        },
        "observation.tactile": {
            "mean": np.zeros_like(tac_std) if tac_mean is None else np.asarray(tac_mean, np.float32),
            "std": tac_std,
            "min": np.zeros_like(tac_std),
            "max": 5 * tac_std,
        },
        "action": {"mean": np.zeros(26, np.float32), "std": np.ones(26, np.float32)},
    }


def test_floor_is_relative_to_the_channel():
    # 2 channels x 3 cells; touch channel max std 0.5, proximity channel never active.
    std = np.array([0.5, 0.0, 0.01, 0.0, 0.0, 0.0])
    out = floor_tactile_stats({"mean": np.zeros(6), "std": std}, 2, 0.1, NormalizationMode.MEAN_STD)
    np.testing.assert_allclose(out["std"], [0.5, 0.05, 0.05, 1.0, 1.0, 1.0])
    assert out["std"].dtype == np.float32
    t = floor_tactile_stats({"std": torch.tensor(std)}, 2, 0.1, NormalizationMode.MEAN_STD)["std"]
    assert isinstance(t, torch.Tensor)
    rng = floor_tactile_stats({"min": np.zeros(6), "max": std}, 2, 0.1, NormalizationMode.MIN_MAX)
    np.testing.assert_allclose(rng["max"], [0.5, 0.05, 0.05, 1.0, 1.0, 1.0])


@pytest.mark.parametrize("mode", [NormalizationMode.MEAN_STD, NormalizationMode.MIN_MAX])
def test_never_touched_cells_do_not_blow_up(mode):
    cfg = make_config(n_cells=12)
    cfg.normalization_mapping = {**cfg.normalization_mapping, "STATE": mode}
    std = np.zeros(24, np.float32)
    std[:6] = 0.2  # six touch cells active in the data, the rest never
    pre, _ = make_tact_pre_post_processors(cfg, dataset_stats=_stats(std))
    obs = {
        "observation.state": torch.zeros(16),
        "observation.tactile": torch.ones(24),  # every cell touched at deployment
        "observation.images.head": torch.rand(3, 32, 40),
    }
    out = pre(obs)["observation.tactile"]
    assert out.shape == (1, 24)  # batched by the TACT step
    assert torch.isfinite(out).all() and out.abs().max() < 100


def test_pipeline_save_load_keeps_floored_stats(tmp_path):
    cfg = make_config(n_cells=12)
    pre, post = make_tact_pre_post_processors(cfg, dataset_stats=_stats(np.zeros(24)))
    pre.save_pretrained(tmp_path)
    from lerobot.processor import PolicyProcessorPipeline

    loaded = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    assert any(isinstance(s, AddTactileBatchDimStep) for s in loaded.steps)
    obs = {"observation.state": torch.zeros(16), "observation.tactile": torch.full((24,), 0.3)}
    torch.testing.assert_close(loaded(obs)["observation.tactile"], pre(obs)["observation.tactile"])
    torch.testing.assert_close(pre(obs)["observation.tactile"], torch.full((1, 24), 0.3))


def test_batched_tactile_passes_unchanged():
    step = AddTactileBatchDimStep()
    x = torch.rand(4, 24)
    assert step.observation({"observation.tactile": x})["observation.tactile"] is x
