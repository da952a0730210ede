"""The IK task table both backends are built from, and the backend interface."""

import numpy as np
import pytest

from lerobot_tact.controllers import fast_ik
from lerobot_tact.controllers.fast_ik import FastWholeBodyIK
from lerobot_tact.controllers.ik_tasks import FRAME_TASKS, IKBackend, IKFrameTask, ik_task
from lerobot_tact.controllers.whole_body_controller import IK_BACKENDS
from lerobot_tact.controllers.whole_body_ik import IKParams, WholeBodyIK
from lerobot_tact.envs import names
from lerobot_tact.envs.scene import robot_only_model
from lerobot_tact.errors import TactError

PARAMS = IKParams(foot_position_cost=150.0, elbow_cost=7.0, wrist_orientation_cost=0.25)


@pytest.fixture(scope="module")
def model():
    return robot_only_model()


def test_table_names_every_frame_of_both_sides():
    assert [t.name for t in FRAME_TASKS] == [
        "l_foot", "r_foot", "pelvis", "l_elbow", "r_elbow", "l_wrist", "r_wrist"
    ]  # fmt: skip
    for t in FRAME_TASKS:
        if t.side is None:
            assert t.frame == names.BASE_BODY and t.frame_type == "body"
        else:
            sites = {"foot": names.SOLE_SITES, "elbow": names.ELBOW_SITES, "wrist": names.WRIST_SITES}
            assert t.frame == sites[t.role][t.side] and t.frame_type == "site"
        assert ik_task(t.name) is t
    with pytest.raises(TactError, match="'nope'"):
        ik_task("nope")
    with pytest.raises(TactError, match="kind"):
        IKFrameTask("x", "foot", "l", "world", "l_sole", "site", None, None, 0.0)
    with pytest.raises(TactError, match="side"):
        IKFrameTask("x", "foot", "left", "frame", "l_sole", "site", None, None, 0.0)


def test_mink_tasks_are_the_table(model):
    ik = WholeBodyIK(model, model.key_qpos[0].copy(), PARAMS)
    assert ik.tasks[1:-1] == list(ik.frame_tasks.values())
    for t, task in zip(FRAME_TASKS, ik.tasks[1:-1], strict=True):
        pos, ori = t.costs(PARAMS)
        np.testing.assert_array_equal(task.cost, [pos] * 3 + [ori] * 3)
        assert task.lm_damping == t.lm_damping
        assert task.frame_name == t.frame and task.frame_type == t.frame_type
        if t.kind == "relative":
            assert task.root_name == names.BASE_BODY


def test_fast_rows_are_the_table(model):
    ik = FastWholeBodyIK(model, model.key_qpos[0].copy(), PARAMS)
    slots = [ik_task(name) for name in fast_ik._SLOTS]
    assert sorted(t.name for t in slots) == sorted(t.name for t in FRAME_TASKS)
    for i, t in enumerate(slots):
        pos, ori = t.costs(PARAMS)
        np.testing.assert_array_equal(ik._cost_col[i, :, 0], [pos] * 3 + [ori] * 3)
        np.testing.assert_array_equal(ik._lm_rows[3 + 6 * i : 9 + 6 * i], t.lm_damping)


def test_both_backends_are_ik_backends(model):
    for cls in IK_BACKENDS.values():
        assert isinstance(cls(model, model.key_qpos[0].copy()), IKBackend)
    with pytest.raises(TactError, match="base_mode"):
        FastWholeBodyIK(model, model.key_qpos[0].copy(), base_mode="floating")
    with pytest.raises(TactError, match="base_mode"):
        WholeBodyIK(model, model.key_qpos[0].copy(), base_mode="floating")
