"""The bag hug operator: it holds the soft bag up against the chest, and the skin feels the hold."""

import numpy as np
import pytest

from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
from lerobot_tact.envs.skin import TOUCH_CONTACT_THRESHOLD
from lerobot_tact.features import N_CELLS
from lerobot_tact.teleop.scripted import BagHugOperator, run_episode


@pytest.fixture(scope="module")
def hug():
    env = KaleidoBoxEnv(task="bag_hug", render_mode=None)
    op = BagHugOperator(env, np.random.default_rng(1002))
    frames, info = run_episode(env, op, seed=2, options={"box_position": 0.0}, max_steps=300)
    yield env, op, frames, info
    env.close()


def test_the_operator_lifts_the_bag_and_draws_it_to_the_chest(hug):
    env, op, frames, info = hug
    assert info["is_success"] and info["failure_reason"] == ""
    events = [what for _, what in op.events]
    assert events[:1] == ["close"] and "lift" in events and "chest contact" in events
    assert info["bag_height"] >= 0.10 and not info["fall"]


def test_the_hold_is_felt_on_both_arms_and_the_chest_as_in_the_paper(hug):
    """The paper's bag figure: touch on the chest and the arms, proximity around the enclosed bag."""
    env, _, frames, _ = hug
    layout = env.layout
    hold = np.array([f[0]["tactile"] for f in frames[-30:]])  # the last 3 s: the bag held up
    touch, prox = hold[:, :N_CELLS], hold[:, N_CELLS:]
    chest = layout.patch_cells("chest")
    assert np.any(touch[:, chest] > TOUCH_CONTACT_THRESHOLD)
    assert (prox[:, chest] > 0).sum(axis=1).mean() >= 10
    for side in ("l", "r"):
        arm = np.concatenate([layout.patch_cells(f"{side}_{p}") for p in ("forearm_a", "forearm_b", "wrist")])
        assert (touch[:, arm] > TOUCH_CONTACT_THRESHOLD).sum(axis=1).mean() >= 4, side
