"""Names of the model elements the code uses, in one place.

A test checks they all exist in the compiled scene.
"""

from __future__ import annotations

from lerobot_tact.errors import TactError
from lerobot_tact.features import ARM_JOINT_NAMES

SIDES = ("l", "r")
"""Side prefixes of the robot's element names (``l_sole``, ``r_knee``); the side keys of the IK's targets."""

SIDE_NAMES = {"l": "left", "r": "right"}
"""Side prefix -> side name, the key of the walking layer's and the retargeting's per-side dicts."""

SIDE_KEYS = tuple(SIDE_NAMES[s] for s in SIDES)
"""The side names ``('left', 'right')``, in the order of :data:`SIDES`."""

SIDE_PREFIXES = {name: s for s, name in SIDE_NAMES.items()}
"""Side name -> side prefix (``'left'`` -> ``'l'``)."""


def sided(side: str, stem: str) -> str:
    """Name of a side's element: ``sided('l', 'knee')`` is ``'l_knee'`` (joints, bodies, sites, sensors).

    Args:
        side: A side prefix of :data:`SIDES`.
        stem: The element's name without the side prefix.
    """
    if side not in SIDES:
        raise TactError(f"side={side!r} is not allowed: expected one of {SIDES}")
    return f"{side}_{stem}"


BASE_BODY = "pelvis"
BASE_JOINT = "root"
TORSO_BODY = "torso"
TORSO_GEOM = "torso"
"""The box geom of the torso (the arm targets' clearance volume)."""
HEAD_BODY = "head"
WAIST_SITE = "waist"
IMU_SITE = "imu"
HEAD_CAMERA = "head_cam"
VIEWER_CAMERA = "overview"

LEG_JOINT_NAMES = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
"""Leg joint stems (the joints are ``sided(side, stem)``), hip to ankle."""
LEG_JOINTS = tuple(sided(s, j) for s in SIDES for j in LEG_JOINT_NAMES)
WAIST_YAW_JOINT = "waist_yaw"
WAIST_PITCH_JOINT = "waist_pitch"
WAIST_JOINTS = (WAIST_YAW_JOINT, WAIST_PITCH_JOINT)
NECK_JOINTS = ("neck_yaw", "neck_pitch")
ARM_JOINTS = tuple(sided(s, j) for s in SIDES for j in ARM_JOINT_NAMES)
GRIPPER_JOINT = {s: sided(s, "gripper") for s in SIDES}
GRIPPER_JOINTS = tuple(GRIPPER_JOINT.values())
ROBOT_JOINTS = LEG_JOINTS + WAIST_JOINTS + NECK_JOINTS + ARM_JOINTS + GRIPPER_JOINTS
"""All actuated joints; each has a position actuator and a jointpos sensor of the same name."""

FOOT_BODIES = {"l": "l_foot", "r": "r_foot"}
SOLE_SITES = {"l": "l_sole", "r": "r_sole"}
SOLE_GEOMS = {"l": "l_sole", "r": "r_sole"}
ANKLE_FT_SITES = {"l": "l_ankle_ft", "r": "r_ankle_ft"}
ANKLE_FORCE_SENSORS = {"l": "l_ankle_force", "r": "r_ankle_force"}
ANKLE_TORQUE_SENSORS = {"l": "l_ankle_torque", "r": "r_ankle_torque"}
ELBOW_SITES = {"l": "l_elbow", "r": "r_elbow"}
WRIST_SITES = {"l": "l_wrist", "r": "r_wrist"}
HAND_SITES = {"l": "l_hand", "r": "r_hand"}
ARM_TARGET_SITES = (ELBOW_SITES["l"], WRIST_SITES["l"], ELBOW_SITES["r"], WRIST_SITES["r"])
"""The sites of the four arm position targets, in the order of the retargeting's and the limiter's rows."""
SHOULDER_BODIES = {"l": "l_shoulder_pitch_link", "r": "r_shoulder_pitch_link"}
IMU_SENSORS = ("imu_quat", "imu_gyro", "imu_acc")

KEYFRAME_STAND = "stand"

TABLE_BODY = "table"
TABLE_GEOM = "table_top"
BOX_BODY = "box"
BOX_JOINT = "box_root"
BOX_GEOM = "box"
FLOOR_GEOM = "floor"

BAG_BODY = "bag"
BAG_JOINT = "bag_root"
BAG_CORE_GEOM = "bag_core"
BAG_LOBE = "bag_lobe"
"""The soft bag (``envs/soft_bag.py``): its core body and free joint, and the stem of its lobes' bodies,
slide joints and sphere geoms (``bag_lobe0``, ``bag_lobe1``, ...)."""

ROBOT_GEOM_GROUP = 1
SKIN_MESH_GEOM_GROUP = 4
WORLD_GEOM_GROUP = 0
