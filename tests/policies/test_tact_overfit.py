"""Overfit check: when the action depends only on touch, TACT learns it and TACT w/o tactile cannot."""

from __future__ import annotations

import torch

from lerobot_tact.policies.tact.modeling_tact import TACTPolicy
from tests.policies.conftest import make_config

N_CELLS, N_SAMPLES, STEPS = 8, 64, 150


def _dataset(chunk: int):
    g = torch.Generator().manual_seed(0)
    touch = (torch.rand(N_SAMPLES, N_CELLS, generator=g) > 0.5).float()
    prox = torch.rand(N_SAMPLES, N_CELLS, generator=g)
    tactile = torch.cat([touch, prox], dim=1)
    w = torch.randn(N_CELLS, 26, generator=g) / N_CELLS**0.5
    target = ((touch - 0.5) @ w).unsqueeze(1).expand(-1, chunk, -1).contiguous()  # depends on touch only
    return {
        "observation.state": torch.zeros(N_SAMPLES, 16),  # the same for every sample: no shortcut
        "observation.tactile": tactile,
        "action": target,
        "action_is_pad": torch.zeros(N_SAMPLES, chunk, dtype=torch.bool),
    }


def _train_and_eval(use_tactile: bool) -> tuple[float, float]:
    torch.manual_seed(0)
    cfg = make_config(
        n_cells=N_CELLS,
        cameras=(),
        variant="tact_wo_vision" if use_tactile else None,
        use_vision=False,
        use_tactile=use_tactile,
        dim_model=64,
        dim_feedforward=128,
        dropout=0.0,
    )
    policy = TACTPolicy(cfg)
    data = _dataset(cfg.chunk_size)
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    policy.train()
    for _ in range(STEPS):
        loss, _ = policy.forward(data)
        opt.zero_grad()
        loss.backward()
        opt.step()
    pred = policy.predict_action_chunk({k: v for k, v in data.items() if k.startswith("observation.")})
    eval_l1 = (pred - data["action"]).abs().mean().item()
    baseline = (data["action"] - data["action"].mean(0)).abs().mean().item()  # best constant prediction
    return eval_l1, baseline


def test_tactile_makes_the_difference():
    tact_l1, baseline = _train_and_eval(use_tactile=True)
    blind_l1, _ = _train_and_eval(use_tactile=False)
    print(f"inference L1: TACT {tact_l1:.4f}, w/o tactile {blind_l1:.4f}, best constant {baseline:.4f}")
    assert tact_l1 < 0.25 * baseline
    assert blind_l1 > 0.8 * baseline
    assert tact_l1 < 0.3 * blind_l1
