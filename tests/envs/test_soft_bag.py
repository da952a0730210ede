"""The soft bag: its build parameters, its shape, how it rests, what the skin feels of it, its task."""

import mujoco
import numpy as np
import pytest

from lerobot_tact.envs import names
from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
from lerobot_tact.envs.scene import TABLE_HEIGHT, SceneOptions, compile_scene
from lerobot_tact.envs.skin import TOUCH_CONTACT_THRESHOLD, Skin
from lerobot_tact.envs.skin_layout import default_skin_layout
from lerobot_tact.envs.soft_bag import (
    BAG_SHAPE_EXPONENT,
    LOBE_STIFFNESS,
    LOBE_TRAVEL,
    BagParams,
    lobe_directions,
)
from lerobot_tact.envs.tasks import (
    BAG_CRUSH_TIME,
    BAG_HOLD_TIME,
    BAG_SQUEEZED_OUT_HEIGHT,
    BagHugTask,
    bag_lobes,
    bag_state,
)
from lerobot_tact.errors import TactError


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"size": (0.1, 0.4, 0.5)}, r"bag size \(0.1, 0.4, 0.5\) \[m\]: expected three extents in \[0.15"),
        ({"mass": float("nan")}, r"bag mass nan \[kg\] outside \[0.1, 5.0\]"),
        ({"n_lobes": 4}, r"n_lobes 4 outside \[8, 400\]"),
        ({"lobe_radius": 0.2}, r"lobe_radius 0.2 \[m\] outside"),
        ({"stiffness": -1.0}, r"lobe stiffness -1.0 \[N/m\] must be > 0"),
        ({"friction": 3.0}, r"bag friction 3.0 outside \[0.1, 2.0\]"),
    ],
)
def test_bad_bag_parameters_are_refused_with_the_allowed_values(kwargs, match):
    with pytest.raises(TactError, match=match):
        BagParams(**kwargs)


def test_lobes_cover_the_sphere_evenly_and_lie_on_the_rounded_box():
    d = lobe_directions(64)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    gaps = np.linalg.norm(d[:, None] - d[None], axis=2) + 4 * np.eye(64)
    nearest = gaps.min(axis=1)
    assert nearest.max() / nearest.min() < 1.6  # no clumps, no holes
    p = BagParams()
    half = np.asarray(p.size) / 2 - p.lobe_radius
    c = p.lobe_centres()
    np.testing.assert_allclose(np.sum(np.abs(c / half) ** BAG_SHAPE_EXPONENT, axis=1), 1.0, rtol=1e-9)
    # The outer surface spans the bag's size, and neighbouring lobes overlap (a closed surface).
    np.testing.assert_allclose(np.ptp(c, axis=0) + 2 * p.lobe_radius, p.size, atol=0.03)
    for a, b in p.neighbours():
        assert np.linalg.norm(c[a] - c[b]) < 2 * p.lobe_radius
    with pytest.raises(TactError, match="n_lobes must be >= 8, got 3"):
        lobe_directions(3)


@pytest.fixture(scope="module")
def bag_env():
    e = KaleidoBoxEnv(task="bag_hug", render_mode=None)
    yield e
    e.close()


def test_the_bag_rests_still_on_the_table_with_the_episode_physics(bag_env):
    e = bag_env
    _, info = e.reset(seed=4, options={"box_position": 0.05, "box_mass": 1.2, "sponge_stiffness": 1.5})
    for _ in range(10):
        _, _, term, _, info = e.step(e.rest_action)
        assert not term
    m, d = e.model, e.data
    lobes = bag_lobes(m)
    s = bag_state(m, d, lobes)
    assert abs(s["lowest"] - TABLE_HEIGHT) < 0.01 and s["lin_speed"] < 0.02
    assert s["centre"][1] == pytest.approx(0.05, abs=0.01)
    assert info["squeeze_force"] == 0.0 and not info["is_success"] and info["failure_reason"] == ""
    bag = m.body(names.BAG_BODY).id
    bodies = np.r_[bag, m.geom_bodyid[lobes.geoms]]
    assert m.body_mass[bodies].sum() == pytest.approx(1.2)
    np.testing.assert_allclose(m.jnt_stiffness[lobes.joints], 1.5 * LOBE_STIFFNESS)
    # Friction drawn in the film's range when not given.
    assert 0.45 <= e.episode_options["box_friction"] <= 0.75
    np.testing.assert_allclose(m.geom_friction[lobes.geoms, 0], e.episode_options["box_friction"])


def _bag_against_chest(push: float):
    """A bag scene with the bag's core placed so its near lobes reach ``push`` [m] into the chest's plane."""
    model = compile_scene(SceneOptions(box="bag"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    mujoco.mj_forward(model, data)
    skin = Skin(model, default_skin_layout())
    pos, _ = skin.cell_frames(data)
    chest = skin.layout.patch_cells("chest")
    lobes = bag_lobes(model)
    near = float(np.min(data.geom_xpos[lobes.geoms, 0] - model.geom_size[lobes.geoms, 0]))
    adr = model.jnt_qposadr[model.joint(names.BAG_JOINT).id]
    data.qpos[adr] += pos[chest, 0].mean() - near - push
    data.qpos[adr + 2] = pos[chest, 2].mean()
    # Hold the lobes where they are (a static press, springs at rest): mj_forward's contacts and forces.
    mujoco.mj_forward(model, data)
    return model, data, skin, chest


def test_the_bag_pressed_on_the_chest_lights_chest_cells_more_as_it_presses():
    counts, levels = [], []
    for push in (0.004, 0.012):
        model, data, skin, chest = _bag_against_chest(push)
        touch = skin.touch(data)
        prox = skin.proximity(data)
        on = touch[chest] > TOUCH_CONTACT_THRESHOLD
        counts.append(int(on.sum()))
        levels.append(float(touch[chest].sum()))
        assert np.all(touch[np.setdiff1d(np.arange(skin.n_cells), chest)] == 0.0)
        assert np.max(prox[chest]) == pytest.approx(1.0, abs=0.05)
    assert counts[0] >= 3
    assert counts[1] >= counts[0] and levels[1] > levels[0]


def test_bag_hug_task_succeeds_after_the_hold_and_names_its_failures():
    model = compile_scene(SceneOptions(box="bag"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    adr = model.jnt_qposadr[model.joint(names.BAG_JOINT).id]
    lobes = bag_lobes(model)

    def run(seconds, dt=0.1):
        status = None
        for _ in range(round(seconds / dt)):
            mujoco.mj_kinematics(model, data)
            status = task.evaluate(model, data, dt)
            if status.success or status.failed:
                break
        return status

    task = BagHugTask()
    task.reset()
    data.qpos[adr + 2] += 0.2  # lifted 0.2 m
    status = run(BAG_HOLD_TIME - 0.2)
    assert not status.success and status.flags["bag_height"] == pytest.approx(0.2, abs=0.01)
    assert run(0.4).success

    task.reset()
    mujoco.mj_kinematics(model, data)
    shoulder = data.body(names.SHOULDER_BODIES["l"]).xpos[2]
    data.qpos[adr + 2] = shoulder + BAG_SQUEEZED_OUT_HEIGHT - 0.01  # held high, still below the shoulders
    assert not run(0.1).failed
    data.qpos[adr + 2] = shoulder + BAG_SQUEEZED_OUT_HEIGHT + 0.01  # popped up out of the hug
    assert run(0.1).reason == "squeezed_out"

    task.reset()
    data.qpos[adr + 2] = TABLE_HEIGHT - 0.2  # under the table's top: fell off
    assert run(0.1).reason == "dropped"

    task.reset()
    data.qpos[adr + 2] = TABLE_HEIGHT + 0.3
    data.qpos[lobes.qadr[5]] = -LOBE_TRAVEL  # a lobe pressed flat
    assert not run(BAG_CRUSH_TIME - 0.05).failed
    assert run(0.2).reason == "crushed"


def test_head_view_counts_what_the_head_camera_sees_of_the_bag_and_the_arms(bag_env):
    e = bag_env
    e.reset(seed=4, options={"box_position": 0.0})
    m, d = e.model, e.data
    mujoco.mj_forward(m, d)  # the bodies where qpos puts them (a step leaves them one integration behind)
    h, w = e.image_size
    view = e.head_view()
    standing = view["object"]
    assert view["frame"] == h * w
    assert 0.02 * h * w < standing < h * w  # in view, not the whole frame
    assert view["arms"] == 0  # at rest the arms hang beside the body, out of the camera's view
    assert e.head_view() == view  # a render, not a change of state
    # Behind the robot, out of the camera's view: nothing.
    adr = m.jnt_qposadr[m.joint(names.BAG_JOINT).id]
    x = d.qpos[adr]
    d.qpos[adr] = x - 2.0
    mujoco.mj_forward(m, d)
    assert e.head_view()["object"] == 0
    d.qpos[adr] = x
    mujoco.mj_forward(m, d)
    assert e.head_view() == view
    # The left forearm turned in, in front of the bag: the arms' pixels, taken from the bag's.
    for joint, angle in (("l_shoulder_pitch", -0.6), ("l_shoulder_yaw", -0.8), ("l_elbow", -1.2)):
        d.qpos[m.jnt_qposadr[m.joint(joint).id]] = angle
    mujoco.mj_forward(m, d)
    raised = e.head_view()
    assert raised["arms"] > 0.01 * h * w and raised["object"] < standing
