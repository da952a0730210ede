"""Names of the model elements the code uses, in one place.

A test checks they all exist in the compiled scene.
"""

from __future__ import annotations

from lerobot_tact.features import ARM_JOINT_NAMES

SIDES = ("l", "r")

BASE_BODY = "pelvis"
BASE_JOINT = "root"
TORSO_BODY = "torso"
HEAD_BODY = "head"
WAIST_SITE = "waist"
IMU_SITE = "imu"
HEAD_CAMERA = "head_cam"
VIEWER_CAMERA = "overview"

LEG_JOINTS = tuple(
    f"{s}_{j}"
    for s in SIDES
    for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
)
WAIST_JOINTS = ("waist_yaw", "waist_pitch")
NECK_JOINTS = ("neck_yaw", "neck_pitch")
ARM_JOINTS = tuple(f"{s}_{j}" for s in SIDES for j in ARM_JOINT_NAMES)
GRIPPER_JOINTS = ("l_gripper", "r_gripper")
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
SHOULDER_BODIES = {"l": "l_shoulder_pitch_link", "r": "r_shoulder_pitch_link"}
IMU_SENSORS = ("imu_quat", "imu_gyro", "imu_acc")

KEYFRAME_STAND = "stand"

TABLE_BODY = "table"
TABLE_GEOM = "table_top"
BOX_BODY = "box"
BOX_JOINT = "box_root"
BOX_GEOM = "box"
FLOOR_GEOM = "floor"

ROBOT_GEOM_GROUP = 1
SKIN_MESH_GEOM_GROUP = 4
WORLD_GEOM_GROUP = 0
