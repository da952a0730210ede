"""The skin-statistics tool: per-patch usage of a touch array, link forces, the CLI entry."""

import numpy as np
import pytest

from lerobot_tact.cli import build_parser
from lerobot_tact.envs.skin_layout import default_skin_layout
from lerobot_tact.errors import TactError
from lerobot_tact.skin_stats import link_box_forces, touch_stats

from .conftest import press, pressing_model

LAYOUT = default_skin_layout()


def test_touch_stats_counts_frames_cells_and_constant_dims():
    touch = np.zeros((4, LAYOUT.n_cells))
    chest = LAYOUT.patch_cells("chest")
    wrist = LAYOUT.patch_cells("l_wrist")
    touch[0, chest[:3]] = 1.0  # 3 chest cells
    touch[1, chest[2:4]] = 0.5  # 2 chest cells, one new
    touch[2, wrist[0]] = 0.01  # below the threshold
    stats = touch_stats(touch, list(LAYOUT.patch_names), LAYOUT.patch_ids, threshold=0.05)
    assert stats["chest"] == {
        "cells": 45,
        "touch_frames": 0.5,
        "active_mean": pytest.approx(5 / 4),
        "active_max": 3,
        "distinct_cells": 4,
    }
    assert stats["l_wrist"]["touch_frames"] == 0.0 and stats["l_wrist"]["distinct_cells"] == 0
    assert stats["all"]["constant_dims"] == LAYOUT.n_cells - 5
    with pytest.raises(TactError, match="threshold"):
        touch_stats(touch, list(LAYOUT.patch_names), LAYOUT.patch_ids, threshold=0.0)
    with pytest.raises(TactError, match="163"):
        touch_stats(touch[:, :10], list(LAYOUT.patch_names), LAYOUT.patch_ids, threshold=0.05)


def test_link_box_forces_sum_the_normal_forces_on_each_link():
    model = pressing_model((0.12 + 0.05 + 0.003, 0.0, 0.92 + 0.08 + 0.33))
    data = press(model, [-20.0, 0, 0])
    forces = link_box_forces(model, data, model.geom("probe").id, {"torso": model.body("torso").id})
    assert forces["torso"] == pytest.approx(20.0, rel=0.05)
    # An object of several geoms (the bag's lobes): the probe among them counts, the others alone do not.
    other = model.geom("head").id
    both = link_box_forces(model, data, [other, model.geom("probe").id], {"torso": model.body("torso").id})
    assert both["torso"] == pytest.approx(forces["torso"])
    assert link_box_forces(model, data, [other], {"torso": model.body("torso").id})["torso"] == 0.0


def test_cli_has_the_command():
    args = build_parser().parse_args(["skin-stats", "--repo-id", "local/x", "--root", "/tmp/none"])
    assert args.repo_id == "local/x" and args.rollout is None
    args = build_parser().parse_args(["skin-stats", "--rollout", "lift", "--positions", "0,0.04"])
    assert args.rollout == "lift" and args.max_steps == 150
    args = build_parser().parse_args(["skin-stats", "--rollout", "bag_hug", "--max-steps", "300"])
    assert args.rollout == "bag_hug" and args.max_steps == 300
