"""The operator display's scene rendered offscreen: contact markers, skin colours, the box see-through."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import lerobot_tact  # noqa: F401
from lerobot_tact.envs import names
from lerobot_tact.envs.registration import TASK_GYM_IDS, gym_id
from lerobot_tact.errors import TactError
from lerobot_tact.teleop.display_scene import (
    BOX_ALPHA,
    add_skin_geoms,
    configure_scene,
    skin_colors,
)

H, W = 240, 320


@pytest.fixture(scope="module")
def pressed():
    """The env with its box floating against the left wrist, 4 mm into its skin (one ``mj_forward``)."""
    env = gym.make(gym_id(TASK_GYM_IDS["reorient"]))
    env.reset(seed=0, options={"box_position": 0.0})
    base = env.unwrapped
    m, d = base.model, base.data
    adr = m.jnt_qposadr[m.joint(names.BOX_JOINT).id]
    arm = (d.site("l_wrist").xpos + 2 * d.site("l_elbow").xpos) / 3
    d.qpos[adr : adr + 3] = arm + [0.3, 0.0, 0.0]
    mujoco.mj_forward(m, d)
    ft = np.zeros(6)
    gap = mujoco.mj_geomDistance(m, d, m.geom("l_forearm").id, m.geom(names.BOX_GEOM).id, 1.0, ft)
    away = (ft[3:] - ft[:3]) / np.linalg.norm(ft[3:] - ft[:3])
    d.qpos[adr : adr + 3] -= (gap + 0.004) * away
    mujoco.mj_forward(m, d)
    yield base
    env.close()


def _render(model, data, option, base, camera, skin=True, tactile=None):
    shown = mujoco.MjData(model)
    mujoco.mj_copyData(shown, model, data)
    with mujoco.Renderer(model, H, W) as r:
        r.update_scene(shown, camera, option)
        if skin:
            pos, nrm = base.skin.cell_frames(data)
            tac = base.skin.read(data) if tactile is None else tactile
            add_skin_geoms(r.scene, pos, nrm, base.layout.pitches, tac, reset=False)
        return r.render().astype(int)


def _magenta(img):
    """Pixels of the contact markers' hue (``CONTACT_POINT_RGBA``), lit or seen through the box."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r - g > 80) & (b - g > 80)


def _red_or_yellow(img):
    """Pixels of a touched cell's colours (yellow .. red); the table's brown has r - b ~ 60."""
    r, b = img[..., 0], img[..., 2]
    return (r > 150) & (b < 70) & (r - b > 120)


def _camera(lookat, distance=0.7):
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, 160.0, -15.0
    return cam


def test_display_copy_is_translucent_and_leaves_the_env_model_alone(pressed):
    m = pressed.model
    box = m.geom(names.BOX_GEOM).id
    before = (m.geom_rgba.copy(), m.mat_rgba.copy(), m.vis.rgba.contactpoint.copy())
    opt = mujoco.MjvOption()
    shown = configure_scene(m, opt)
    assert shown is not m
    assert shown.geom_rgba[box, 3] == pytest.approx(BOX_ALPHA) and BOX_ALPHA < 1
    assert shown.mat_rgba[shown.geom_matid[box], 3] == pytest.approx(BOX_ALPHA)
    np.testing.assert_array_equal(m.geom_rgba, before[0])
    np.testing.assert_array_equal(m.mat_rgba, before[1])
    np.testing.assert_array_equal(m.vis.rgba.contactpoint, before[2])
    assert opt.flags[mujoco.mjtVisFlag.mjVIS_CONTACTPOINT] and opt.flags[mujoco.mjtVisFlag.mjVIS_CONTACTFORCE]
    assert opt.sitegroup[2] == 0  # the model's uncoloured skin discs are hidden under the coloured ones


def test_pressed_box_shows_contact_markers_and_touched_cells(pressed):
    m, d = pressed.model, pressed.data
    touch = pressed.skin.touch(d)
    assert touch.max() > 1.0  # the setup does press the skin
    robot_box = [
        i for i in range(d.ncon) if names.BOX_GEOM in (m.geom(int(g)).name for g in d.contact.geom[i])
    ]
    assert robot_box
    cam = _camera(d.body(names.BOX_BODY).xpos, distance=1.0)
    opt = mujoco.MjvOption()
    shown = configure_scene(m, opt)
    img = _render(shown, d, opt, pressed, cam)
    assert _magenta(img).sum() > 100
    untouched = _render(shown, d, opt, pressed, cam, tactile=np.zeros(2 * pressed.skin.n_cells))
    assert _red_or_yellow(img).sum() > _red_or_yellow(untouched).sum() + 10  # the touched cells

    no_contacts = mujoco.MjvOption()
    configure_scene(m, no_contacts, contacts=False)
    assert _magenta(_render(shown, d, no_contacts, pressed, cam)).sum() == 0


def test_box_is_drawn_semi_transparent(pressed):
    m, d = pressed.model, pressed.data
    box_pos = d.body(names.BOX_BODY).xpos.copy()
    cam = _camera(box_pos, distance=1.2)
    opt = mujoco.MjvOption()
    shown = configure_scene(m, opt, contacts=False)
    translucent = _render(shown, d, opt, pressed, cam, skin=False)
    opaque = _render(m, d, opt, pressed, cam, skin=False)
    gone = mujoco.MjData(m)
    mujoco.mj_copyData(gone, m, d)
    adr = m.jnt_qposadr[m.joint(names.BOX_JOINT).id]
    gone.qpos[adr : adr + 3] = [10.0, 10.0, -5.0]  # out of view
    mujoco.mj_forward(m, gone)
    behind = _render(m, gone, opt, pressed, cam, skin=False)
    c = (H // 2, W // 2)  # the box's centre
    assert np.abs(opaque[c] - behind[c]).sum() > 60  # the box hides what is behind it ...
    # ... and the display blends it in: the pixel moves from the box's colour most of the way to what is
    # behind (alpha blending: 1 - BOX_ALPHA of the way; the box's back faces and its shadow darken it a bit).
    moved = np.dot(translucent[c] - opaque[c], behind[c] - opaque[c]) / np.sum((behind[c] - opaque[c]) ** 2)
    assert 0.4 < moved < 1.0, moved


def test_skin_colors_follow_touch_then_proximity():
    rgba = skin_colors([0.0, 0.0, 0.06, 10.0, 50.0], [0.0, 1.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(rgba[0], [0.35, 0.75, 0.55, 1.0])  # idle green
    assert rgba[1, 2] > 0.9 and rgba[1, 0] < 0.2  # proximity 1: blue
    assert rgba[2, 0] == 1.0 and rgba[2, 1] > 0.8  # just touched: yellow, whatever the proximity
    np.testing.assert_allclose(rgba[3], [1.0, 0.0, 0.0, 1.0])  # firm touch: red
    np.testing.assert_allclose(rgba[4], rgba[3])  # saturates
    with pytest.raises(TactError, match="one per cell"):
        skin_colors([0.0, 1.0], [0.0])


def test_add_skin_geoms_replaces_the_user_scene_and_checks_shapes(pressed):
    scene = mujoco.MjvScene(pressed.model, 400)
    pos, nrm = pressed.skin.cell_frames(pressed.data)
    tac = pressed.skin.read(pressed.data)
    n = pressed.skin.n_cells
    assert add_skin_geoms(scene, pos, nrm, pressed.layout.pitches, tac) == n
    assert add_skin_geoms(scene, pos, nrm, pressed.layout.pitches, tac) == n and scene.ngeom == n
    with pytest.raises(TactError, match="tactile has 3 values"):
        add_skin_geoms(scene, pos, nrm, pressed.layout.pitches, [0.0, 0.0, 0.0])
