"""Helpers for the TACT policy tests: tiny configs with features given directly (no dataset)."""

from __future__ import annotations

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_tact.policies.tact import TACTConfig

STATE_DIM = 16
ACTION_DIM = 26
IMAGE_SHAPE = (3, 32, 40)
CHUNK = 5


def ring_neighbors(n: int) -> list[list[int]]:
    """A ring graph of n cells."""
    return [[(i - 1) % n, (i + 1) % n] for i in range(n)]


def make_config(
    *,
    n_cells: int = 12,
    tactile_channels: int = 2,
    cameras: tuple[str, ...] = ("observation.images.head",),
    tactile: bool = True,
    state_dim: int = STATE_DIM,
    action_dim: int = ACTION_DIM,
    image_shape: tuple[int, int, int] = IMAGE_SHAPE,
    **overrides,
) -> TACTConfig:
    """A tiny TACT config (dim 32, 1 layer each, chunk 5, no pretrained weights) with its features set."""
    inputs = {"observation.state": PolicyFeature(FeatureType.STATE, (state_dim,))}
    if tactile:
        inputs["observation.tactile"] = PolicyFeature(FeatureType.STATE, (n_cells * tactile_channels,))
    for cam in cameras:
        inputs[cam] = PolicyFeature(FeatureType.VISUAL, image_shape)
    kwargs = {
        "dim_model": 32,
        "n_heads": 2,
        "dim_feedforward": 64,
        "n_encoder_layers": 1,
        "n_decoder_layers": 1,
        "n_vae_encoder_layers": 1,
        "latent_dim": 8,
        "chunk_size": CHUNK,
        "n_action_steps": 1,
        "temporal_ensemble_coeff": 0.01,
        "pretrained_backbone_weights": None,
        "device": "cpu",
        "push_to_hub": False,
        "tactile_channels": tactile_channels,
        "input_features": inputs,
        "output_features": {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))},
    }
    kwargs.update(overrides)
    return TACTConfig(**kwargs)


def make_batch(cfg, batch_size: int = 3, *, seed: int = 0, with_action: bool = True) -> dict:
    """A random batch matching the config's input (and, for training, output) features."""
    g = torch.Generator().manual_seed(seed)
    batch = {}
    for key, ft in cfg.input_features.items():
        batch[key] = torch.rand((batch_size, *ft.shape), generator=g)
    if with_action:
        batch["action"] = torch.randn((batch_size, cfg.chunk_size, cfg.action_feature.shape[0]), generator=g)
        batch["action_is_pad"] = torch.zeros((batch_size, cfg.chunk_size), dtype=torch.bool)
        batch["action_is_pad"][0, -2:] = True
    return batch


def obs_only(batch: dict) -> dict:
    return {k: v for k, v in batch.items() if k.startswith("observation.")}


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny models run as fast on one thread, which does not spin against other processes."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
