"""TACTPolicy / TACT: shapes, checkpoints, factory, modality sensitivity, ACT equivalence, GCN properties."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

from lerobot_tact.errors import TactError
from lerobot_tact.policies.tact import TACTConfig
from lerobot_tact.policies.tact.attention import plot_attention
from lerobot_tact.policies.tact.modeling_tact import SkinGCN, TACTPolicy
from lerobot_tact.policies.tact.skin_graph import SkinLayout, permute_neighbors
from tests.policies.conftest import make_batch, make_config, obs_only, ring_neighbors

VARIANT_KW = {
    "tact": {},
    "tact_wo_vision": {"variant": "tact_wo_vision"},
    "tact_wo_tactile": {"variant": "tact_wo_tactile"},
    "tact_gcn2": {"variant": "tact_gcn2", "skin_adjacency": ring_neighbors(12)},
}


def build(seed: int = 0, **kw) -> TACTPolicy:
    torch.manual_seed(seed)
    return TACTPolicy(make_config(**kw))


@pytest.mark.parametrize("variant", list(VARIANT_KW))
def test_forward_backward_and_inference_shapes(variant):
    policy = build(**VARIANT_KW[variant])
    batch = make_batch(policy.config, batch_size=3)
    policy.train()
    loss, info = policy.forward(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert set(info) == {"l1_loss", "kld_loss"}
    loss.backward()
    grads = [p.grad for n, p in policy.named_parameters() if "tactile" in n]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    if policy.config.use_tactile:
        assert grads and any(g.abs().sum() > 0 for g in grads)
    obs = obs_only(batch)
    chunk = policy.predict_action_chunk(obs)
    assert chunk.shape == (3, policy.config.chunk_size, 26)
    policy.reset()
    action = policy.select_action(obs)
    assert action.shape == (3, 26)


def test_action_queue_mode():
    policy = build(n_action_steps=3, temporal_ensemble_coeff=None)
    obs = obs_only(make_batch(policy.config, batch_size=2))
    actions = [policy.select_action(obs) for _ in range(4)]
    assert all(a.shape == (2, 26) for a in actions)


def test_tactile_token_parameters():
    policy = build()
    sd = policy.state_dict()
    assert sd["model.vae_encoder_pos_enc"].shape == (1, 1 + 1 + 1 + 5, 32)  # cls, state, tactile, 5 actions
    assert sd["model.encoder_1d_feature_pos_embed.weight"].shape == (3, 32)  # latent, state, tactile
    assert sd["model.encoder_tactile_input_proj.weight"].shape == (32, 24)
    assert sd["model.vae_encoder_tactile_input_proj.weight"].shape == (32, 24)
    gcn = build(**VARIANT_KW["tact_gcn2"]).state_dict()
    assert gcn["model.encoder_tactile_input_proj.weight"].shape == (32, 12 * 32)
    assert "model.tactile_gcn.adj" not in gcn  # the graph travels in the config, not in the weights


@pytest.mark.parametrize("variant", ["tact", "tact_gcn2", "tact_wo_vision"])
def test_save_load_round_trip(tmp_path, variant):
    policy = build(**VARIANT_KW[variant])
    policy.eval()
    obs = obs_only(make_batch(policy.config))
    expected = policy.predict_action_chunk(obs)
    policy.save_pretrained(tmp_path)
    loaded = TACTPolicy.from_pretrained(tmp_path)
    assert loaded.config.skin_adjacency == policy.config.skin_adjacency
    assert loaded.config.tactile_gcn_dims == policy.config.tactile_gcn_dims
    torch.testing.assert_close(loaded.predict_action_chunk(obs), expected, rtol=0, atol=0)


def test_lerobot_factory_resolves_tact(tmp_path):
    assert get_policy_class("tact") is TACTPolicy
    cfg = make_config()
    stats = {
        "observation.state": {"mean": torch.zeros(16), "std": torch.ones(16)},
        "observation.tactile": {"mean": torch.zeros(24), "std": torch.zeros(24)},
        "action": {"mean": torch.zeros(26), "std": 2 * torch.ones(26)},
    }
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    raw = {k: v[0] for k, v in obs_only(make_batch(cfg)).items()}
    out = pre(raw)
    assert out["observation.tactile"].shape == (1, 24)
    assert torch.isfinite(out["observation.tactile"]).all()
    assert out["observation.tactile"].abs().max() <= 1.0  # std 0 everywhere -> scale 1, not 1e-8
    policy = TACTPolicy(cfg)
    action = post(policy.select_action(out))
    assert action.shape == (1, 26)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    pre2, _ = make_pre_post_processors(cfg, pretrained_path=str(tmp_path))
    torch.testing.assert_close(pre2(raw)["observation.tactile"], out["observation.tactile"])


def _perturb(obs: dict, key: str, seed: int = 1) -> dict:
    obs = dict(obs)
    g = torch.Generator().manual_seed(seed)
    obs[key] = torch.rand(obs[key].shape, generator=g)
    return obs


@pytest.mark.parametrize("variant", ["tact", "tact_gcn2", "tact_wo_vision", "tact_wo_tactile"])
def test_modality_sensitivity(variant):
    policy = build(**VARIANT_KW[variant])
    policy.eval()
    obs = obs_only(make_batch(policy.config))
    base = policy.predict_action_chunk(obs)
    tac = policy.predict_action_chunk(_perturb(obs, "observation.tactile"))
    img = policy.predict_action_chunk(_perturb(obs, "observation.images.head"))
    if policy.config.use_tactile:
        assert (tac - base).abs().max() > 1e-4
    else:
        torch.testing.assert_close(tac, base, rtol=0, atol=0)
    if policy.config.use_vision:
        assert (img - base).abs().max() > 1e-4
    else:
        torch.testing.assert_close(img, base, rtol=0, atol=0)


def test_without_vision_needs_no_camera():
    policy = build(variant="tact_wo_vision", cameras=())
    assert not hasattr(policy.model, "backbone")
    obs = obs_only(make_batch(policy.config))
    assert policy.select_action(obs).shape == (3, 26)
    assert "image" not in policy.get_attention_weights()


def _act_config(cfg: TACTConfig) -> ACTConfig:
    return ACTConfig(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(ACTConfig) if f.init})


def test_without_tactile_is_exactly_act():
    tact_cfg = make_config(variant="tact_wo_tactile")
    act_cfg = _act_config(tact_cfg)
    torch.manual_seed(7)
    act = ACTPolicy(act_cfg)
    torch.manual_seed(7)
    tact = TACTPolicy(tact_cfg)
    sd_a, sd_t = act.state_dict(), tact.state_dict()
    assert list(sd_a) == list(sd_t)
    for k in sd_a:
        assert torch.equal(sd_a[k], sd_t[k]), k
    batch = make_batch(tact_cfg, batch_size=4)
    for policy in (act, tact):
        policy.train()
    torch.manual_seed(3)
    loss_a, info_a = act.forward(batch)
    torch.manual_seed(3)
    loss_t, info_t = tact.forward(batch)
    assert loss_a.item() == loss_t.item() and info_a == info_t
    obs = obs_only(batch)
    torch.testing.assert_close(tact.predict_action_chunk(obs), act.predict_action_chunk(obs), rtol=0, atol=0)


def test_with_tactile_keeps_acts_initialisation():
    tact_cfg = make_config()
    torch.manual_seed(7)
    act = ACTPolicy(_act_config(tact_cfg))
    torch.manual_seed(7)
    tact = TACTPolicy(tact_cfg)
    sd_t = tact.state_dict()
    for k, v in act.state_dict().items():
        if k in ("model.vae_encoder_pos_enc", "model.encoder_1d_feature_pos_embed.weight"):
            assert torch.equal(sd_t[k][..., : v.shape[-2], :], v), k  # ACT's rows kept, one appended
        else:
            assert torch.equal(sd_t[k], v), k


def test_attention_weights_of_the_state_token(tmp_path):
    policy = build()
    with pytest.raises(TactError, match="no attention weights recorded"):
        policy.get_attention_weights()
    obs = obs_only(make_batch(policy.config, batch_size=2))
    history = []
    for _ in range(3):
        policy.select_action(obs)
        history.append(policy.get_attention_weights())
    w = history[-1]
    assert set(w) == {"latent", "state", "tactile", "image"}
    groups = policy.model.token_groups
    n_img = groups["image"].stop - groups["image"].start
    assert n_img == 2 and groups["tactile"] == slice(2, 3)  # 32x40 image -> 1x2 ResNet18 cells
    # A probability row: groups (image summed) add up to 1.
    assert sum(w[g] for g in ("latent", "state", "tactile")) + n_img * w["image"] == pytest.approx(
        1, abs=1e-5
    )
    batched = policy.get_attention_weights(batch_index=None)
    assert batched["tactile"].shape == (2,)
    out = plot_attention(history, tmp_path / "attn.png")
    assert out.exists() and out.stat().st_size > 1000


def test_gcn_layers_are_permutation_equivariant():
    torch.manual_seed(0)
    neighbors = [[1, 2], [0, 3], [0, 3, 4], [1, 2], [2], []]
    gcn = SkinGCN(neighbors, in_channels=2, dims=(4, 3))
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    gcn_p = SkinGCN(permute_neighbors(neighbors, perm.tolist()), in_channels=2, dims=(4, 3))
    gcn_p.load_state_dict(gcn.state_dict())
    x = torch.randn(5, 6, 2)
    torch.testing.assert_close(gcn_p(x[:, perm]), gcn(x)[:, perm])


def test_full_gcn_model_is_invariant_to_relabelling_the_cells():
    n = 12
    neighbors = [sorted({(i + 1) % n, (i - 1) % n, (i + 5) % n, (i - 5) % n}) for i in range(n)]
    policy = build(variant="tact_gcn2", skin_adjacency=neighbors)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(2))
    relabelled = build(variant="tact_gcn2", skin_adjacency=permute_neighbors(neighbors, perm.tolist()))
    sd = policy.state_dict()
    d_last = policy.config.tactile_gcn_dims[-1]
    for name in ("model.encoder_tactile_input_proj.weight", "model.vae_encoder_tactile_input_proj.weight"):
        w = sd[name].reshape(-1, n, d_last)  # columns are cell-major (cell, feature)
        sd[name] = w[:, perm].reshape(-1, n * d_last)
    relabelled.load_state_dict(sd)
    for p in (policy, relabelled):
        p.eval()
    obs = obs_only(make_batch(policy.config))
    obs_p = dict(obs)
    obs_p["observation.tactile"] = obs["observation.tactile"].reshape(-1, 2, n)[:, :, perm].reshape(-1, 2 * n)
    torch.testing.assert_close(
        relabelled.predict_action_chunk(obs_p), policy.predict_action_chunk(obs), rtol=1e-5, atol=1e-5
    )


def test_isolated_cell_only_affects_itself_in_the_first_layer():
    torch.manual_seed(0)
    neighbors = [[1], [0, 2], [1], []]  # cell 3 is isolated
    gcn = SkinGCN(neighbors, in_channels=2, dims=(5,))
    x = torch.randn(2, 4, 2)
    x2 = x.clone()
    x2[:, 3] += 3.0
    y, y2 = gcn(x, n_layers=1), gcn(x2, n_layers=1)
    torch.testing.assert_close(y[:, :3], y2[:, :3], rtol=0, atol=0)
    assert (y[:, 3] - y2[:, 3]).abs().max() > 0
    # And nothing else reaches it.
    x3 = x.clone()
    x3[:, :3] += 3.0
    torch.testing.assert_close(gcn(x3, n_layers=1)[:, 3], y[:, 3], rtol=0, atol=0)
    # Whereas a connected cell spreads to its neighbour.
    x4 = x.clone()
    x4[:, 0] += 3.0
    assert (gcn(x4, n_layers=1)[:, 1] - y[:, 1]).abs().max() > 0


def test_gcn_adjacency_from_dataset_meta(tmp_path):
    n = 12
    layout = SkinLayout(
        n_cells=n,
        neighbors=ring_neighbors(n),
        positions=[[0.0, 0.0, 0.01 * i] for i in range(n)],
        normals=[[1.0, 0.0, 0.0]] * n,
        patch_ids=[0] * n,
        patch_names=["chest"],
    )
    layout.save(tmp_path)
    meta = type("Meta", (), {"root": tmp_path})()
    cfg = make_config(variant="tact_gcn1")
    assert cfg.skin_adjacency is None
    policy = TACTPolicy(cfg, dataset_meta=meta)
    assert policy.config.skin_adjacency == ring_neighbors(n)
    with pytest.raises(TactError, match="needs the skin graph"):
        TACTPolicy(make_config(variant="tact_gcn1"))
    with pytest.raises(TactError, match="no skin layout at"):
        TACTPolicy(
            make_config(variant="tact_gcn1"), dataset_meta=type("Meta", (), {"root": tmp_path / "x"})()
        )
