"""TACTConfig: registration, paper defaults, presets, validation, CLI and JSON round trip."""

from __future__ import annotations

import dataclasses
import json

import draccus
import pytest
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig

from lerobot_tact.errors import TactError
from lerobot_tact.policies.tact.configuration_tact import SIZES, VARIANTS, TACTConfig
from tests.policies.conftest import make_config, ring_neighbors


def test_registered_with_paper_defaults():
    cfg = TACTConfig(pretrained_backbone_weights=None)
    assert cfg.type == "tact"
    assert PreTrainedConfig.get_choice_class("tact") is TACTConfig
    assert (cfg.chunk_size, cfg.n_action_steps, cfg.temporal_ensemble_coeff) == (20, 1, 0.01)
    assert cfg.use_tactile and cfg.use_vision and cfg.tactile_gcn_dims == ()
    assert cfg.tactile_key == "observation.tactile" and cfg.tactile_channels == 2
    assert cfg.action_delta_indices == list(range(20))


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_variants_set_their_fields(variant):
    cfg = TACTConfig(variant=variant)
    for name, value in VARIANTS[variant].items():
        assert getattr(cfg, name) == value


def test_gcn_variant_dims():
    assert TACTConfig(variant="tact_gcn1").tactile_gcn_dims == (16,)
    assert TACTConfig(variant="tact_gcn2").tactile_gcn_dims == (16, 32)
    assert TACTConfig(variant="tact_gcn3").tactile_gcn_dims == (16, 32, 64)


def test_variant_and_size_combine_and_explicit_fields_win_over_size():
    cfg = TACTConfig(variant="tact_wo_vision", size="cpu_small", n_encoder_layers=3)
    assert not cfg.use_vision
    assert (cfg.dim_model, cfg.dim_feedforward, cfg.n_heads) == (256, 1024, 4)
    assert cfg.n_encoder_layers == 3  # set explicitly: the size preset leaves it alone
    for name, value in SIZES["tiny"].items():
        assert getattr(TACTConfig(size="tiny"), name) == value


def test_variant_refuses_contradicting_fields():
    with pytest.raises(TactError, match="use_tactile"):
        TACTConfig(variant="tact", use_tactile=False)
    with pytest.raises(TactError, match="tactile_gcn_dims"):
        TACTConfig(variant="tact_gcn1", tactile_gcn_dims=(8,))
    # Agreeing explicit values are fine.
    assert TACTConfig(variant="tact_gcn1", tactile_gcn_dims=(16,)).tactile_gcn_dims == (16,)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"variant": "tact_gcn9"}, "unknown variant 'tact_gcn9'; valid: tact, tact_wo_vision"),
        ({"size": "huge"}, "unknown size 'huge'; valid: paper, cpu_small, tiny"),
        ({"tactile_gcn_dims": (16, 0)}, r"positive integers.*\(bad: 0\)"),
        ({"tactile_gcn_dims": (-4,)}, "positive integers"),
        ({"use_tactile": False, "tactile_gcn_dims": (16,)}, "needs use_tactile=True"),
        ({"tactile_channels": 3}, "tactile_channels must be 1"),
        ({"tactile_key": "tactile"}, "must start with 'observation.'"),
        ({"skin_adjacency": [[1], [5]]}, r"skin_adjacency\[1\] holds 5"),
        ({"skin_adjacency": []}, "non-empty"),
        ({"n_action_steps": 5}, "temporal_ensemble_coeff=None"),
        ({"tactile_std_floor": 2.0}, "tactile_std_floor"),
    ],
)
def test_validation_errors_name_the_bad_value(kwargs, match):
    with pytest.raises(TactError, match=match):
        TACTConfig(**kwargs)


def test_validate_features():
    make_config().validate_features()
    # Tactile missing while used.
    with pytest.raises(TactError, match="needs the tactile input 'observation.tactile'"):
        make_config(tactile=False).validate_features()
    make_config(tactile=False, variant="tact_wo_tactile").validate_features()
    # Images required only with vision; w/o vision works with and without cameras.
    with pytest.raises(TactError, match="at least one camera"):
        make_config(cameras=()).validate_features()
    make_config(cameras=(), variant="tact_wo_vision").validate_features()
    cfg = make_config(variant="tact_wo_vision")
    cfg.validate_features()
    assert cfg.image_features == {}
    # Tactile size against the channels and the graph.
    with pytest.raises(TactError, match="not a multiple of tactile_channels=2"):
        make_config(
            input_features={
                "observation.state": PolicyFeature(FeatureType.STATE, (16,)),
                "observation.tactile": PolicyFeature(FeatureType.STATE, (163,)),
                "observation.images.head": PolicyFeature(FeatureType.VISUAL, (3, 32, 40)),
            }
        ).validate_features()
    with pytest.raises(TactError, match="skin graph has 10 cells"):
        make_config(n_cells=12, skin_adjacency=ring_neighbors(10), variant="tact_gcn1").validate_features()
    make_config(n_cells=12, tactile_channels=1, skin_adjacency=ring_neighbors(12)).validate_features()
    # State is required (ACT reads it at runtime).
    cfg = make_config()
    del cfg.input_features["observation.state"]
    with pytest.raises(TactError, match="observation.state"):
        cfg.validate_features()


@dataclasses.dataclass
class _Pipeline:
    policy: PreTrainedConfig | None = None


def test_cli_parsing_of_tact_fields():
    cfg = draccus.parse(
        _Pipeline,
        args=[
            "--policy.type=tact",
            "--policy.variant=tact_gcn2",
            "--policy.size=cpu_small",
            "--policy.skin_adjacency=[[1], [0, 2], [1]]",
            "--policy.tactile_channels=1",
            "--policy.pretrained_backbone_weights=null",
        ],
    ).policy
    assert isinstance(cfg, TACTConfig)
    assert cfg.tactile_gcn_dims == (16, 32) and cfg.dim_model == 256
    assert cfg.skin_adjacency == [[1], [0, 2], [1]]
    cfg = draccus.parse(TACTConfig, args=["--tactile_gcn_dims=[8, 4]", "--use_vision=false"])
    assert cfg.tactile_gcn_dims == (8, 4) and not cfg.use_vision


def test_json_round_trip(tmp_path):
    cfg = make_config(variant="tact_gcn3", size="tiny", skin_adjacency=ring_neighbors(12))
    cfg._save_pretrained(tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["type"] == "tact"
    loaded = PreTrainedConfig.from_pretrained(tmp_path)
    assert isinstance(loaded, TACTConfig)
    for name in ("variant", "size", "tactile_gcn_dims", "skin_adjacency", "dim_model", "chunk_size"):
        assert getattr(loaded, name) == getattr(cfg, name), name
    assert loaded.input_features == cfg.input_features
