"""What the operator display draws: the box semi-transparent, contacts marked, the skin cells coloured.

The paper's operator watched "the MuJoCo interface" with "the manipulated object rendered semi-transparently,
and contact points visualized with markers" (TACT, Murooka et al., RA-L 2025, Sec. IV-A). Every option of the
display comes from this module, so the live window (:mod:`lerobot_tact.teleop.display`) and an offscreen
``mujoco.Renderer`` (its tests, screenshots) draw the same scene:

* :func:`configure_scene` returns a *display copy* of the env's model (the box's alpha ``BOX_ALPHA``, contact
  marker colours and sizes) and sets the ``MjvOption`` flags (contact points and forces on, the model's skin
  discs hidden). The env's own model is never touched: its head camera sees the box, and its observations
  must not change.
* :func:`add_skin_geoms` appends one disc per skin cell to an ``MjvScene`` (the viewer's ``user_scn``, or a
  renderer's scene after ``update_scene``), coloured by :func:`skin_colors` from the env's tactile vector.

Copy the env's state into the display copy with ``mujoco.mj_copyData(display_data, display_model, env.data)``:
both models have the same sizes, so contacts and constraint forces come across exactly as simulated.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from lerobot_tact.envs import names
from lerobot_tact.envs.skin import TOUCH_CONTACT_THRESHOLD
from lerobot_tact.errors import TactError

BOX_ALPHA = 0.35
"""Opacity of the box in the display (0 invisible .. 1 opaque): the arm and skin behind it stay visible."""

CONTACT_POINT_RGBA = (1.0, 0.0, 1.0, 1.0)
"""Contact point markers: magenta, a colour nothing else in the scene has (a test looks for it)."""

CONTACT_FORCE_RGBA = (0.1, 0.9, 1.0, 1.0)
"""Contact force arrows: cyan."""

FORCE_SCALE = 0.004
"""Length of a contact force arrow per newton [m/N]: the reorientation box's 10 N weight draws 4 cm."""

CELL_IDLE_RGBA = (0.35, 0.75, 0.55, 1.0)
"""A cell with neither touch nor proximity: the skin sites' own green (``envs.skin.add_skin_to_spec``)."""

CELL_NEAR_RGBA = (0.15, 0.35, 1.0, 1.0)
"""A cell at proximity 1 (something at its surface) and no touch: blue; in between, blended from green."""

CELL_TOUCH_LOW_RGBA = (1.0, 0.85, 0.0, 1.0)
CELL_TOUCH_HIGH_RGBA = (1.0, 0.0, 0.0, 1.0)
"""A touched cell (>= ``TOUCH_CONTACT_THRESHOLD``): yellow at the threshold, red at ``DISPLAY_TOUCH_MAX``."""

DISPLAY_TOUCH_MAX = 10.0
"""Touch drawn at full red [kPa]: a firm press (a forearm cell reads ~2-4 kPa at 10 N, ~5-9 kPa at 30 N)."""

CELL_RADIUS_FRACTION = 0.42
"""Disc radius as a fraction of the cell pitch (the skin sites' size)."""

CELL_LIFT = 0.002
"""Discs sit this far out along the cell normal [m], just above the model's own skin sites."""

CELL_THICKNESS = 0.001
"""Half thickness of a disc [m]."""


def configure_scene(model: mujoco.MjModel, option: mujoco.MjvOption, contacts: bool = True) -> mujoco.MjModel:
    """The display copy of ``model`` and the display's flags in ``option`` (the one place they are set).

    Args:
        model: the env's compiled model (``env.unwrapped.model``); left unchanged.
        option: visualisation options to set (the viewer's ``opt``, or one passed to
            ``Renderer.update_scene``).
        contacts: draw contact points and forces.

    Returns:
        A deep copy of ``model`` with the box at ``BOX_ALPHA`` and the contact marker colours and scale set.

    Raises:
        TactError: the model has no box geom ``names.BOX_GEOM``.
    """
    try:
        box = model.geom(names.BOX_GEOM).id
    except KeyError:
        raise TactError(f"the model has no geom {names.BOX_GEOM!r} to draw semi-transparent") from None
    shown = copy.deepcopy(model)
    shown.geom_rgba[box, 3] = BOX_ALPHA
    mat = shown.geom_matid[box]
    if mat >= 0:  # a geom with a material is drawn in the material's colour
        shown.mat_rgba[mat, 3] = BOX_ALPHA
    shown.vis.rgba.contactpoint[:] = CONTACT_POINT_RGBA
    shown.vis.rgba.contactforce[:] = CONTACT_FORCE_RGBA
    shown.vis.map.force = FORCE_SCALE
    option.flags[mujoco.mjtVisFlag.mjVIS_CONTACTPOINT] = contacts
    option.flags[mujoco.mjtVisFlag.mjVIS_CONTACTFORCE] = contacts
    option.flags[mujoco.mjtVisFlag.mjVIS_TRANSPARENT] = False  # only the box is see-through
    option.sitegroup[2] = 0  # the model's skin discs: add_skin_geoms draws them coloured
    return shown


def skin_colors(touch: ArrayLike, proximity: ArrayLike | None = None) -> np.ndarray:
    """RGBA (N, 4) of the cells from touch [kPa] (N,) and proximity [0..1] (N,) (None: touch only).

    A touched cell (touch >= ``TOUCH_CONTACT_THRESHOLD``) goes from yellow to red as its touch goes up to
    ``DISPLAY_TOUCH_MAX``; an untouched one from green to blue as its proximity goes from 0 to 1.
    """
    t = np.asarray(touch, dtype=np.float64).reshape(-1)
    p = np.zeros_like(t) if proximity is None else np.asarray(proximity, dtype=np.float64).reshape(-1)
    if p.shape != t.shape:
        raise TactError(f"proximity has {p.size} values for {t.size} touch values; valid: one per cell")
    idle, near = np.array(CELL_IDLE_RGBA), np.array(CELL_NEAR_RGBA)
    low, high = np.array(CELL_TOUCH_LOW_RGBA), np.array(CELL_TOUCH_HIGH_RGBA)
    pc = np.clip(np.nan_to_num(p), 0.0, 1.0)[:, None]
    out = idle + pc * (near - idle)
    touched = t >= TOUCH_CONTACT_THRESHOLD
    u = np.clip((t - TOUCH_CONTACT_THRESHOLD) / (DISPLAY_TOUCH_MAX - TOUCH_CONTACT_THRESHOLD), 0.0, 1.0)
    out[touched] = low + u[touched, None] * (high - low)
    return out


def add_skin_geoms(
    scene: mujoco.MjvScene,
    positions: ArrayLike,
    normals: ArrayLike,
    pitches: ArrayLike,
    tactile: ArrayLike,
    reset: bool = True,
) -> int:
    """Append one disc per cell to ``scene``, coloured by :func:`skin_colors`.

    Args:
        scene: the scene to draw into (a viewer's ``user_scn``, or ``Renderer.scene`` after ``update_scene``).
        positions: (N, 3) world positions of the cells [m] (``Skin.cell_frames``).
        normals: (N, 3) outward unit normals.
        pitches: (N,) cell pitches [m] (``SkinLayout.pitches``).
        tactile: the env's tactile observation: (N,) touch [kPa], or (2N,) touch then proximity.
        reset: with ``scene`` a viewer's ``user_scn``, drop what the previous call added first (set
            ``scene.ngeom = 0``); pass False to append to a renderer's scene.

    Returns:
        The number of discs added (less than N when the scene's ``maxgeom`` is reached).
    """
    pos = np.asarray(positions, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    pitch = np.asarray(pitches, dtype=np.float64).reshape(-1)
    n = len(pitch)
    if pos.shape != (n, 3) or nrm.shape != (n, 3):
        raise TactError(f"positions {pos.shape} and normals {nrm.shape}; valid: ({n}, 3) each, one per cell")
    tac = np.asarray(tactile, dtype=np.float64).reshape(-1)
    if tac.size not in (n, 2 * n):
        raise TactError(f"tactile has {tac.size} values for {n} cells; valid: {n} (touch) or {2 * n}")
    rgba = skin_colors(tac[:n], tac[n:] if tac.size == 2 * n else None).astype(np.float32)
    if reset:
        scene.ngeom = 0
    quat, mat = np.zeros(4), np.zeros(9)
    added = 0
    for i in range(n):
        if scene.ngeom >= scene.maxgeom:
            break
        mujoco.mju_quatZ2Vec(quat, nrm[i])
        mujoco.mju_quat2Mat(mat, quat)
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            np.array([CELL_RADIUS_FRACTION * pitch[i], CELL_THICKNESS, 0.0]),
            pos[i] + CELL_LIFT * nrm[i],
            mat,
            rgba[i],
        )
        scene.ngeom += 1
        added += 1
    return added
