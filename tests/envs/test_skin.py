"""The e-skin layout and readout: geometry, density, monotonicity, force-true patch wrenches, proximity."""

import mujoco
import numpy as np
import pytest

from lerobot_tact.envs.skin import PROXIMITY_RANGE, TAXEL_OFFSET, Skin
from lerobot_tact.envs.skin_layout import ROW_SPACING, default_skin_layout
from lerobot_tact.errors import TactError

from .conftest import press, pressing_model

LAYOUT = default_skin_layout()
CHEST_FRONT_X = 0.12
CHEST_Z = 0.92 + 0.08 + 0.33  # pelvis + waist + chest lattice centre, qpos0 pose


def test_counts_match_the_real_robot():
    assert LAYOUT.n_cells == 163
    assert len(LAYOUT.patch_names) == 11
    counts = {p: len(LAYOUT.patch_cells(p)) for p in LAYOUT.patch_names}
    assert counts["chest"] == 45
    for s in "lr":
        assert counts[f"{s}_upper_arm_a"] + counts[f"{s}_upper_arm_b"] == 25
        assert counts[f"{s}_forearm_a"] + counts[f"{s}_forearm_b"] == 24
        assert counts[f"{s}_wrist"] == 10
    assert len(set(LAYOUT.cell_names)) == 163


def test_normals_unit_and_outward():
    n = LAYOUT.normals
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    for i, body in enumerate(LAYOUT.bodies):
        p = LAYOUT.positions[i]
        if body == "torso":
            assert n[i] @ np.array([1.0, 0, 0]) > 0.99  # chest faces forward
        else:
            radial = p - np.array([0, 0, p[2]])  # limbs run along the local z axis
            assert n[i] @ radial / np.linalg.norm(radial) > 0.999


def test_nearest_neighbour_spacing_is_the_pitch():
    for i, nb in enumerate(LAYOUT.neighbors):
        d = np.linalg.norm(LAYOUT.positions[list(nb)] - LAYOUT.positions[i], axis=1)
        pitch = LAYOUT.pitches[i]
        # Chord vs arc on a curved limb shortens spacing by at most ~5 %.
        assert np.all(d > 0.93 * pitch) and np.all(d < 1.02 * pitch), (LAYOUT.cell_names[i], d / pitch)


def test_true_hex_lattice_row_spacing():
    chest = LAYOUT.patch_cells("chest")
    z = np.unique(np.round(LAYOUT.positions[chest, 2], 12))
    np.testing.assert_allclose(np.diff(z), ROW_SPACING * LAYOUT.pitches[chest[0]], rtol=1e-6)


def test_adjacency_symmetric_with_two_to_six_neighbours():
    a = LAYOUT.adjacency()
    np.testing.assert_array_equal(a, a.T)
    assert np.all(np.diag(a) == 0)
    deg = a.sum(axis=1)
    assert deg.min() >= 2 and deg.max() <= 6
    assert LAYOUT.edge_index().shape == (2, int(a.sum()))


def test_unknown_patch_names_valid_ones():
    with pytest.raises(TactError, match="chest"):
        LAYOUT.patch_cells("belly")


@pytest.fixture(scope="module")
def chest_press():
    model = pressing_model((CHEST_FRONT_X + 0.05 + 0.003, 0.0, CHEST_Z))
    return model


def _touch_after(model, force):
    data = press(model, force)
    skin = Skin(model, LAYOUT)
    return skin, data, skin.touch(data)


def test_no_contact_no_touch():
    model = pressing_model((0.6, 0.0, 1.3))
    skin, data, touch = _touch_after(model, [0, 0, 0])
    assert data.ncon == 0
    assert np.all(touch == 0.0)


def test_pressed_patch_alone_responds_densely(chest_press):
    skin, data, touch = _touch_after(chest_press, [-30.0, 0, 0])
    active = np.flatnonzero(touch > 0)
    patches = {LAYOUT.patch_ids[i] for i in active}
    assert patches == {LAYOUT.patch_names.index("chest")}
    # A 10 cm x 10 cm face over a 3.8 cm pitch lattice covers about 7-9 cells:
    # far more than MuJoCo's 4 points.
    assert len(active) >= 6, len(active)
    assert touch[active].min() >= 0.5 * TAXEL_OFFSET * 1000


def test_more_force_reads_more(chest_press):
    _, _, t10 = _touch_after(chest_press, [-10.0, 0, 0])
    _, _, t40 = _touch_after(chest_press, [-40.0, 0, 0])
    assert t40.sum() > t10.sum() * 1.05
    assert t40.max() > t10.max()


def test_patch_wrench_is_force_true(chest_press):
    skin, data, _ = _touch_after(chest_press, [-30.0, 0, 0])
    w = skin.patch_wrenches(data)
    np.testing.assert_allclose(w["chest"].force, [-30.0, 0, 0], atol=1.5)
    assert w["chest"].pressure == pytest.approx(30.0, abs=1.5)
    np.testing.assert_allclose(w["chest"].normal, [1, 0, 0], atol=0.01)  # the torso yields a little
    for p in LAYOUT.patch_names:
        if p != "chest":
            assert np.all(w[p].force == 0)


def test_forearm_contact_lands_on_forearm_patch():
    # Arms hang straight at qpos0: the left forearm runs down from the elbow at (0, 0.23, 1.43 - 0.28).
    model = pressing_model((0.0, 0.23 + 0.045 + 0.05 + 0.003, 1.43 - 0.28 - 0.09), box_size=(0.1, 0.1, 0.06))
    skin, data, touch = _touch_after(model, [0, -20.0, 0])
    active = {LAYOUT.patch_names[LAYOUT.patch_ids[i]] for i in np.flatnonzero(touch > 0)}
    assert active and active <= {"l_forearm_a", "l_forearm_b"}
    w = skin.patch_wrenches(data)
    total = sum(w[p].force for p in ("l_forearm_a", "l_forearm_b"))
    np.testing.assert_allclose(total, [0, -20.0, 0], atol=1.0)


def test_proximity_rises_as_object_approaches_and_ignores_robot():
    readings = []
    for gap in (0.15, 0.08, 0.04, 0.01):
        model = pressing_model((CHEST_FRONT_X + 0.05 + gap, 0.0, CHEST_Z))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        skin = Skin(model, LAYOUT)
        prox = skin.proximity(data)
        readings.append(prox[LAYOUT.patch_cells("chest")].max())
        assert np.all((prox >= 0) & (prox <= 1))
    assert readings[0] == 0.0  # beyond range
    assert readings[1] < readings[2] < readings[3]
    assert readings[3] == pytest.approx(1 - 0.01 / PROXIMITY_RANGE, abs=0.02)
    # No object near: the robot's own body (arms beside the torso, the legs) never registers.
    model = pressing_model((3.0, 0.0, 1.3))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert np.all(Skin(model, LAYOUT).proximity(data) == 0.0)


def test_proximity_is_one_under_pressed_cells(chest_press):
    skin, data, touch = _touch_after(chest_press, [-30.0, 0, 0])
    prox = skin.proximity(data)
    pressed = np.flatnonzero(touch > 0)
    assert np.all(prox[pressed] > 0.95), prox[pressed]


def test_read_shapes_and_modes(chest_press):
    skin, data, _ = _touch_after(chest_press, [-20.0, 0, 0])
    full = skin.read(data)
    assert full.shape == (326,) and full.dtype == np.float32
    touch = skin.read(data, "touch")
    np.testing.assert_array_equal(touch, full[:163])
    with pytest.raises(TactError, match="touch_proximity"):
        skin.read(data, "pressure")
