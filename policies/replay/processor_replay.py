"""Pre- and post-processing of the Replay baseline: LeRobot's default pipeline with identity normalisation."""

from __future__ import annotations

from typing import Any

from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_replay import ReplayConfig


def make_replay_pre_post_processors(
    config: ReplayConfig, dataset_stats: dict[str, dict[str, Any]] | None = None
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> device (identity normalisation), back to the CPU; resolved by LeRobot's factory."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
