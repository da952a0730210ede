"""The scene: the Kaleido stand-in with its e-skin, a floor, a table and a box, built with MjSpec.

Sizes and masses are named constants; the docstring of each says why it was chosen.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import math

import mujoco
import numpy as np

from lerobot_tact.envs import names
from lerobot_tact.envs.skin import add_skin_to_spec
from lerobot_tact.envs.skin_layout import SkinLayout, default_skin_layout
from lerobot_tact.envs.soft_bag import BAG_MASS, BAG_SIZE, BagParams, add_bag_to_spec
from lerobot_tact.errors import TactError

TABLE_HEIGHT = 0.76
"""Table top height [m]: about the robot's hip height, so the hands and forearms reach the box's top edge."""

TABLE_SIZE = (0.70, 1.20)
"""Table top depth (x) and width (y) [m]; wide enough for the lateral box positions p in [-0.25, 0.25] m."""

TABLE_NEAR_EDGE_X = 0.24
"""x of the table's near edge [m]: 13 cm clear of the standing robot's thighs."""

BOX_X = {"reorient": 0.34, "lift": 0.35, "bag": 0.45}
"""x of the object's centre per task object [m]: the reorientation box's upper side faces and the lift box's
side faces are within the arms' reach (0.55 m from a shoulder 1.43 m above the floor) of the standing robot;
the bag's near side is 4 cm in from the table's near edge, its sides within the forearms' reach."""

REORIENT_BOX_SIZE = (0.14, 0.12, 0.40)
"""Reorientation box (depth x, width y, height z) [m]: upright, tall and narrow across the robot, so a push
on the upper part of a side face tips it sideways over its other bottom edge (past 17 degrees) onto that
side face; deeper than wide, so it does not tip forward under a sideways push. Its top is at the robot's
chest height. The narrow width makes the task position-sensitive: an arm placed for a box a few
centimetres off meets its near face or top instead of its side and tips it forward (a failure)."""

REORIENT_BOX_MASS = 1.0
"""Reorientation box mass [kg] (a light cardboard box)."""

LIFT_BOX_WIDTHS = {"small": 0.44, "medium": 0.27, "large": 0.21}
"""The paper's fragile boxes, by the paper's names [m] (its "small" is the widest, 440 mm)."""

LIFT_BOX_DEPTH_HEIGHT = (0.22, 0.20)
"""Lift box depth (x) and height (z) [m]."""

LIFT_BOX_MASS = 0.4
"""Lift box mass [kg]: thin paper walls."""

BOX_MASS_RANGE = (0.05, 3.0)
"""Allowed box masses [kg] (``SceneOptions.box_mass``; the defaults are the task boxes' own)."""


BOX_MASS_DRAW = {"reorient": (0.8, 1.2), "lift": (0.3, 0.5), "bag": (0.7, 1.3)}
"""Object masses drawn per episode when ``box_mass`` is unset [kg]: the task box's own +-20 % (reorientation,
a light cardboard box), +-25 % (the paper's box, "thin paper folded and glued with sponge on both sides":
the glue and sponge vary from box to box) and the bag's +-30 % (how full it is). The camera cannot see an
object's mass."""

BOX_FRICTION = 1.0
"""Sliding friction coefficient of the box's sponge faces (with ``BOX_PRIORITY`` it governs every contact of
the box, against the robot's shells and the table alike)."""

BOX_FRICTION_RANGE = (0.3, 1.5)
"""Allowed ``box_friction`` values."""

BOX_FRICTION_DRAW = {"reorient": (0.8, 1.2), "lift": (0.8, 1.2), "bag": (0.45, 0.75)}
"""Friction coefficients drawn per episode when ``box_friction`` is unset, per task object: the boxes'
polyurethane foam against hard plastic or lacquered wood, dry, spans about 0.6-1.2 (foam density and surface
skin), around the 1.0 that held up to v4 (MuJoCo took the larger of the box's 0.9 and the robot's and
table's 1.0); the bag's polyethylene film against the same, 0.4-0.7, around ``soft_bag.BAG_FRICTION``."""

SPONGE_STIFFNESS_RANGE = (0.5, 2.0)
"""Allowed ``sponge_stiffness`` values: the scale of the sponge's contact stiffness (1: ``SPONGE_SOLREF``)."""

SPONGE_STIFFNESS_DRAW = (0.7, 1.4)
"""Sponge stiffness scales drawn per episode (log-uniform) when ``sponge_stiffness`` is unset: open-cell
polyurethane foams of one kind vary by about a factor of two in compressive modulus with density. For the
bag, the scale of its lobes' springs (``soft_bag.LOBE_STIFFNESS``): how tightly it is packed."""

BOX_PRIORITY = 1
"""Contact priority of the box geom: its sponge's friction, ``solref`` and ``solimp`` define its contacts
instead of being mixed with the other geom's (MuJoCo's ``priority``), so ``box_friction`` and
``sponge_stiffness`` are what they say. The sponge is the compliant, high-friction surface of every contact
the box makes."""


def check_box_mass(mass: float | None) -> None:
    """Raise ``TactError`` unless ``mass`` is None (the task box's own) or a number in ``BOX_MASS_RANGE``."""
    if mass is not None and not (math.isfinite(mass) and BOX_MASS_RANGE[0] <= mass <= BOX_MASS_RANGE[1]):
        raise TactError(f"box_mass {mass} [kg] outside {list(BOX_MASS_RANGE)}")


LIFT_BOX_CONDIM = 4
"""Lift box contact dimensionality: 4 adds torsional friction about the normal (coefficient 0.02 m).

A forearm pressed into a sponge face touches it along a line of ~10 cm, not at a point, and that patch resists
twisting about the face normal (a uniform line of length L: mu L / 4 ~ 0.02 m). With point contacts only
(condim 3) nothing resisted it: the squeezed box pivoted 30-46 deg about the forearm contacts as it was
lifted, until its centre hung below them, and then slipped out (the scripted lift failed 7 of 16 times at
p = 0); with 4, 10-16 deg.
"""

LIFT_NOSLIP_ITERATIONS = 10
"""Iterations of MuJoCo's noslip solver in the lift scenes (``mjOption.noslip_iterations``; 0 elsewhere).

MuJoCo's friction is a soft constraint: under a sustained tangential load a contact creeps at a small steady
velocity instead of sticking. A box squeezed between two forearms is held by nothing but that friction, so
it crept down and twisted out of the grip. A 1 kg box in the carry env with the scripted grip was held
through the walk in 0 of 3 carries; with noslip in 5 of 9, and in 6 of 6 with a 1.4x deeper press. The
noslip post-pass removes the creep in the friction dimensions (MuJoCo documentation, ``noslip_iterations``:
"useful for grasping"). It costs ~25 us per ``mj_step`` in a lift scene (55 -> 80 us), so it is on only
where a grasp carries a load: the reorientation box is pushed and tipped, never held.
"""

SIZE_SCALE_RANGE = (0.92, 1.08)
"""Allowed box size scales (the paper's -8 % .. +8 %)."""

SPONGE_SOLREF = (0.035, 1.0)
SPONGE_SOLIMP = (0.45, 0.95, 0.0105, 0.5, 2.0)
"""Sponge-like soft contact of the box (``solref``, ``solimp``): the contact the sponge-covered box made with
the robot and the table up to v4, where MuJoCo averaged the box's own (0.05, 1) / (0, 0.95, 0.02) with the
other geom's defaults (0.02, 1) / (0.9, 0.95, 0.001); since v5 the box's own (``BOX_PRIORITY``), so that
``sponge_stiffness`` scales it."""

TEXTURES = ("sponge", "checker_yellow", "checker_red")
"""Box textures of the paper's texture study; ``sponge`` is the training texture."""

FLOOR_RENDER_GRID = 0.1
"""Spacing of the floor plane's rendering grid [m] (MuJoCo lights a plane per grid vertex; render only, the
collision plane is infinite). 0.05 m (up to v1 / v3) drew 4x the quads: 1.5-3 ms more per 96x128 head frame on
llvmpipe, for pixels within 3/255 of these."""

TASK_BOXES = ("reorient", "lift", "bag")
"""The task objects: the two boxes and the soft bag (``envs/soft_bag.py``)."""

_TEXTURE_RGB = {
    "sponge": ((0.85, 0.72, 0.35), (0.65, 0.50, 0.20)),
    "checker_yellow": ((0.95, 0.85, 0.10), (0.15, 0.15, 0.15)),
    "checker_red": ((0.85, 0.10, 0.10), (0.95, 0.95, 0.95)),
}


@dataclasses.dataclass(frozen=True)
class SceneOptions:
    """What varies between scenes (each field is validated).

    Attributes:
        box: the task object: ``reorient`` (upright box to tip over), ``lift`` (fragile box to hold up) or
            ``bag`` (the soft bag of ``envs/soft_bag.py``).
        box_width: lift box width [m] (``reorient`` ignores it: set to the default there, so that two
            reorientation scenes are equal, and one compiled model, whatever width was asked for).
        size_scale: scale of all box dimensions (0.92..1.08).
        texture: one of ``TEXTURES``.
        box_mass: box mass [kg] in ``BOX_MASS_RANGE``; None: the task box's own (``REORIENT_BOX_MASS``,
            ``LIFT_BOX_MASS``). The inertia is the solid box's of that mass.
    """

    box: str = "reorient"
    box_width: float = LIFT_BOX_WIDTHS["medium"]
    size_scale: float = 1.0
    texture: str = "sponge"
    box_mass: float | None = None

    def __post_init__(self):
        if self.box not in TASK_BOXES:
            raise TactError(f"unknown box {self.box!r}; valid: {', '.join(TASK_BOXES)}")
        if self.texture not in TEXTURES:
            raise TactError(f"unknown texture {self.texture!r}; valid: {', '.join(TEXTURES)}")
        lo, hi = SIZE_SCALE_RANGE
        if not lo - 1e-9 <= self.size_scale <= hi + 1e-9:
            raise TactError(f"size_scale {self.size_scale} outside the allowed range [{lo}, {hi}]")
        if not 0.15 <= self.box_width <= 0.50:
            raise TactError(f"box_width {self.box_width} [m] outside [0.15, 0.50]")
        check_box_mass(self.box_mass)
        if self.box in ("reorient", "bag"):
            object.__setattr__(self, "box_width", SceneOptions.box_width)  # frozen dataclass

    @property
    def box_size(self) -> tuple[float, float, float]:
        """Full box dimensions (x, y, z) [m]."""
        if self.box == "reorient":
            base = REORIENT_BOX_SIZE
        elif self.box == "bag":
            base = BAG_SIZE
        else:
            base = (LIFT_BOX_DEPTH_HEIGHT[0], self.box_width, LIFT_BOX_DEPTH_HEIGHT[1])
        return tuple(self.size_scale * s for s in base)

    @property
    def mass(self) -> float:
        """Box mass [kg]: ``box_mass``, or the task box's own."""
        if self.box_mass is not None:
            return float(self.box_mass)
        return {"reorient": REORIENT_BOX_MASS, "lift": LIFT_BOX_MASS, "bag": BAG_MASS}[self.box]


STAND_JOINTS = {
    "hip_pitch": -0.30,
    "knee": 0.60,
    "ankle_pitch": -0.30,
}
"""Leg angles of the ``stand`` keyframe [rad]: knees bent so the IK has room to move the CoM."""

REST_ARM_JOINTS = {
    "shoulder_pitch": 0.15,
    "shoulder_roll": 0.20,
    "shoulder_yaw": 0.0,
    "elbow": -0.50,
    "wrist_yaw": 0.0,
    "wrist_pitch": 0.0,
    "wrist_roll": 0.0,
}
"""Left-arm rest posture [rad] (the right arm is its mirror):
arms down and slightly out, clear of the torso."""

_MIRRORED_ARM = ("shoulder_roll", "shoulder_yaw", "wrist_yaw", "wrist_roll")


def robot_asset_path() -> str:
    """Path of the hand-written robot MJCF."""
    return str(importlib.resources.files("lerobot_tact.envs") / "assets" / "kaleido.xml")


def stand_joint_targets() -> dict[str, float]:
    """Joint angles of the ``stand`` keyframe, by joint name [rad]."""
    q = {j: 0.0 for j in names.ROBOT_JOINTS}
    for s in names.SIDES:
        for j, v in STAND_JOINTS.items():
            q[f"{s}_{j}"] = v
        for j, v in REST_ARM_JOINTS.items():
            q[f"{s}_{j}"] = -v if (s == "r" and j in _MIRRORED_ARM) else v
    q["neck_pitch"] = 0.45
    q["l_gripper"] = q["r_gripper"] = 0.0
    return q


def _add_joint_sensors(spec: mujoco.MjSpec) -> None:
    for j in names.ROBOT_JOINTS:
        s = spec.add_sensor()
        s.type = mujoco.mjtSensor.mjSENS_JOINTPOS
        s.name = f"jointpos_{j}"
        s.objtype = mujoco.mjtObj.mjOBJ_JOINT
        s.objname = j


def _add_world(spec: mujoco.MjSpec, opts: SceneOptions) -> None:
    spec.worldbody.add_light(
        name="sun", pos=[0.5, 0, 3.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8], castshadow=False
    )
    spec.worldbody.add_light(
        name="fill", pos=[2.0, 1.5, 2.5], dir=[-0.6, -0.4, -0.7], diffuse=[0.35, 0.35, 0.35], castshadow=False
    )
    grid = spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=256,
        height=256,
        rgb1=[0.32, 0.34, 0.38],
        rgb2=[0.26, 0.28, 0.31],
    )
    del grid
    spec.add_material(name="floor", textures=["", "grid"], texrepeat=[8, 8], reflectance=0.0)
    floor = spec.worldbody.add_geom(
        name=names.FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[6, 6, FLOOR_RENDER_GRID],
        material="floor",
    )
    floor.contype, floor.conaffinity, floor.group = 1, 3, names.WORLD_GEOM_GROUP

    depth, width = TABLE_SIZE
    table = spec.worldbody.add_body(name=names.TABLE_BODY, pos=[TABLE_NEAR_EDGE_X + depth / 2, 0, 0])
    top = table.add_geom(
        name=names.TABLE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[depth / 2, width / 2, 0.02],
        pos=[0, 0, TABLE_HEIGHT - 0.02],
        rgba=[0.55, 0.42, 0.30, 1],
    )
    top.contype, top.conaffinity, top.group = 1, 3, names.WORLD_GEOM_GROUP
    for k, (dx, dy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)]):
        leg = table.add_geom(
            name=f"table_leg{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.025, 0.025, (TABLE_HEIGHT - 0.04) / 2],
            pos=[dx * (depth / 2 - 0.05), dy * (width / 2 - 0.05), (TABLE_HEIGHT - 0.04) / 2],
            rgba=[0.45, 0.34, 0.24, 1],
        )
        leg.contype, leg.conaffinity, leg.group = 1, 3, names.WORLD_GEOM_GROUP

    rgb1, rgb2 = _TEXTURE_RGB[opts.texture]
    builtin = (
        mujoco.mjtBuiltin.mjBUILTIN_FLAT if opts.texture == "sponge" else mujoco.mjtBuiltin.mjBUILTIN_CHECKER
    )
    tex = spec.add_texture(
        name="box_tex",
        type=mujoco.mjtTexture.mjTEXTURE_CUBE,
        builtin=builtin,
        width=64,
        height=64,
        rgb1=list(rgb1),
        rgb2=list(rgb2),
    )
    if opts.texture == "sponge":
        tex.mark = mujoco.mjtMark.mjMARK_RANDOM
        tex.random = 0.35
        tex.markrgb = list(rgb2)
    spec.add_material(
        name="box", textures=["", "box_tex"], texrepeat=[1, 1] if opts.texture == "sponge" else [3, 3]
    )

    if opts.box == "bag":
        _add_bag(spec, opts)
    else:
        _add_box(spec, opts)

    cam = spec.worldbody.add_camera(name=names.VIEWER_CAMERA, pos=[2.3, -1.6, 1.8])
    cam.mode = mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY
    cam.targetbody = names.TORSO_BODY
    cam.fovy = 45


def _add_bag(spec: mujoco.MjSpec, opts: SceneOptions) -> None:
    """The soft bag standing on the table; noslip on, as in the lift scenes (a squeeze carries its load)."""
    size = opts.box_size
    params = BagParams(size=size, mass=opts.mass)
    add_bag_to_spec(spec, [BOX_X["bag"], 0.0, TABLE_HEIGHT + size[2] / 2 + 0.002], params)
    spec.option.noslip_iterations = LIFT_NOSLIP_ITERATIONS


def _add_box(spec: mujoco.MjSpec, opts: SceneOptions) -> None:
    sx, sy, sz = opts.box_size
    box = spec.worldbody.add_body(name=names.BOX_BODY, pos=[BOX_X[opts.box], 0.0, TABLE_HEIGHT + sz / 2])
    box.add_freejoint(name=names.BOX_JOINT)
    g = box.add_geom(
        name=names.BOX_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[sx / 2, sy / 2, sz / 2],
        mass=opts.mass,
        material="box",
        friction=[BOX_FRICTION, 0.02, 0.001],
        priority=BOX_PRIORITY,
        solref=list(SPONGE_SOLREF),
        solimp=list(SPONGE_SOLIMP),
    )
    g.contype, g.conaffinity, g.group = 1, 3, names.WORLD_GEOM_GROUP
    if opts.box == "lift":
        g.condim = LIFT_BOX_CONDIM
        spec.option.noslip_iterations = LIFT_NOSLIP_ITERATIONS


def build_spec(
    opts: SceneOptions | None = None, layout: SkinLayout | None = None, skin: bool = True, world: bool = True
) -> mujoco.MjSpec:
    """The scene as an MjSpec (robot, skin, joint sensors, and optionally floor/table/box).

    Args:
        opts: scene options (default: the reorientation box).
        layout: skin layout (default: the 163-cell Kaleido layout).
        skin: add the e-skin.
        world: add the floor, lights, table and box (``False`` gives the robot-only model used by the IK).
    """
    opts = SceneOptions() if opts is None else opts
    spec = mujoco.MjSpec.from_file(robot_asset_path())
    if skin:
        add_skin_to_spec(spec, default_skin_layout() if layout is None else layout)
    _add_joint_sensors(spec)
    if world:
        _add_world(spec, opts)
    return spec


def stand_qpos(model: mujoco.MjModel) -> np.ndarray:
    """Qpos of the ``stand`` posture with the soles flat on the floor (box and base placed from qpos0)."""
    data = mujoco.MjData(model)
    q = model.qpos0.copy()
    for j, v in stand_joint_targets().items():
        q[model.joint(j).qposadr[0]] = v
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    sole_z = min(data.site(names.SOLE_SITES[s]).xpos[2] for s in names.SIDES)
    foot_x = np.mean([data.site(names.SOLE_SITES[s]).xpos[0] for s in names.SIDES])
    q[2] -= sole_z
    # Put the ankles under the base so the CoM lies above the middle of the feet.
    q[0] -= foot_x - 0.0
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    q[0] -= data.subtree_com[model.body(names.BASE_BODY).id][0] - np.mean(
        [data.site(names.SOLE_SITES[s]).xpos[0] for s in names.SIDES]
    )
    return q


def compile_scene(opts: SceneOptions | None = None, **kwargs) -> mujoco.MjModel:
    """Compile the scene and add the ``stand`` keyframe (qpos and matching actuator targets)."""
    spec = build_spec(opts, **kwargs)
    model = spec.compile()
    q = stand_qpos(model)
    ctrl = np.array([q[model.joint(model.actuator(a).trnid[0]).qposadr[0]] for a in range(model.nu)])
    key = spec.add_key(name=names.KEYFRAME_STAND, qpos=q.tolist(), ctrl=ctrl.tolist())
    del key
    return spec.compile()


@functools.cache
def robot_only_model() -> mujoco.MjModel:
    """The robot alone (no skin, no world): the model the IK uses (the robot is body 1)."""
    return compile_scene(world=False, skin=False)
