"""Task logic of the box envs: success, failure and reward terms, evaluated once per env step.

Each task reads the simulation (box pose and velocity, robot pose, skin contact forces) and returns a
``TaskStatus``. Thresholds are named constants.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from lerobot_tact.envs import names
from lerobot_tact.envs.scene import TABLE_HEIGHT, TABLE_NEAR_EDGE_X, TABLE_SIZE
from lerobot_tact.errors import TactError

FALL_PELVIS_HEIGHT = 0.60
"""The robot has fallen when its pelvis is below this height [m] (standing: 0.92 m) ..."""

FALL_PELVIS_TILT = np.deg2rad(40.0)
"""... or its pelvis tilts more than this from upright [rad], or a robot body other than the feet touches the
floor. The torso's tilt is not a fall: a robot bent at the waist over the table still stands."""

DEEP_BEND_TILT = np.deg2rad(40.0)
"""A torso tilted more than this from upright is a deep bend at the waist [rad] (``info["deep_bend"]``, not a
failure: the pelvis and the legs still carry the robot)."""

REORIENT_SUCCESS_TILT = np.deg2rad(80.0)
"""Box tilt that counts as laid down [rad] (the task asks for 90 degrees)."""

SIDE_FACE_TOLERANCE = np.deg2rad(15.0)
"""The box lies on a side face (one of its two +-y faces, the faces the robot sees from the sides) when its
own y axis is within this of vertical [rad]; tipped forward or back, it lies on a +-x face instead."""

STILL_LINEAR_SPEED = 0.05
STILL_ANGULAR_SPEED = 0.5
"""A box below these speeds [m/s], [rad/s] is nearly still."""

ON_TABLE_TOLERANCE = 0.015
"""The box rests on the table when its lowest corner is within this of the table top [m]."""

LIFTED_CLEAR_HEIGHT = 0.02
LIFTED_CLEAR_TIME = 0.5
"""Reorientation fails when the box's lowest corner is this far above the table [m] for this long [s]."""

LIFT_HEIGHT = 0.10
LIFT_HOLD_TIME = 3.0
"""Lift succeeds when the box bottom is this far above the table [m] for this long [s]."""

CRUSH_FORCE = 80.0
CRUSH_TIME = 0.3
"""A fragile box is crushed when the robot squeezes it with more than this total normal force [N] for longer
than this [s] (holding 0.4 kg with friction 0.9 needs about 5 N)."""


BAG_HOLD_HEIGHT = 0.10
BAG_HOLD_TIME = 3.0
"""The bag hug succeeds when the bag's lowest point is this far above the table [m] for this long [s] (the
lift's thresholds)."""

BAG_SQUEEZED_OUT_HEIGHT = 0.0
"""The bag is squeezed out when its centre rises this far above the shoulders [m]: pressed from both sides and
not from below, a soft bag escapes upwards, out of the hug (held against the chest, its centre is about
0.2 m below the shoulders)."""

BAG_CRUSH_TIME = 0.3
"""The bag's contents are crushed when a lobe is pressed to the end of its travel (``soft_bag.LOBE_TRAVEL``:
the contents squeezed flat, the arm against the hard core) for longer than this [s]."""


@dataclasses.dataclass
class TaskStatus:
    """Outcome of one env step.

    Attributes:
        success: the task is accomplished.
        failed: the episode cannot succeed any more (a reason is given).
        reason: failure reason (``fall``, ``box_off_table``, ``lifted_clear``, ``wrong_face``, ``dropped``,
            ``crushed``) or "".
        flags: task flags for ``info`` (``box_tilt`` [deg], ``dropped``, ``crushed``, ...).
        rewards: reward terms; the env reward is their sum.
    """

    success: bool
    failed: bool
    reason: str
    flags: dict
    rewards: dict


def _tilt(data: mujoco.MjData, body: str) -> float:
    """Angle of a body's z axis from the world's vertical [rad]."""
    return float(np.arccos(np.clip(data.body(body).xmat[8], -1.0, 1.0)))


def robot_fallen(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """Pelvis low (``FALL_PELVIS_HEIGHT``) or tilted (``FALL_PELVIS_TILT``), or a non-foot body down."""
    if (
        data.body(names.BASE_BODY).xpos[2] < FALL_PELVIS_HEIGHT
        or _tilt(data, names.BASE_BODY) > FALL_PELVIS_TILT
    ):
        return True
    floor = model.geom(names.FLOOR_GEOM).id
    feet = {model.body(b).id for b in names.FOOT_BODIES.values()}
    for i in range(data.ncon):
        g1, g2 = data.contact.geom1[i], data.contact.geom2[i]
        if floor not in (g1, g2):
            continue
        other = g2 if g1 == floor else g1
        if model.geom_group[other] == names.ROBOT_GEOM_GROUP and model.geom_bodyid[other] not in feet:
            return True
    return False


def deep_bend(data: mujoco.MjData) -> bool:
    """The torso tilted past ``DEEP_BEND_TILT`` (bent at the waist)."""
    return _tilt(data, names.TORSO_BODY) > DEEP_BEND_TILT


def box_state(model: mujoco.MjModel, data: mujoco.MjData) -> dict:
    """Box pose quantities: tilt [rad], side-face angle [rad], lowest corner height [m], speeds, centre."""
    b = data.body(names.BOX_BODY)
    R = b.xmat.reshape(3, 3)
    half = model.geom_size[model.geom(names.BOX_GEOM).id]
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    world = b.xpos + corners @ R.T
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b.id, vel, 0)
    return {
        "tilt": float(np.arccos(np.clip(R[2, 2], -1.0, 1.0))),
        "side_face_angle": float(np.arccos(np.clip(abs(R[2, 1]), 0.0, 1.0))),
        "lowest": float(world[:, 2].min()),
        "centre": b.xpos.copy(),
        "lin_speed": float(np.linalg.norm(vel[3:])),
        "ang_speed": float(np.linalg.norm(vel[:3])),
    }


def over_table(p: np.ndarray) -> bool:
    """Whether a point's (x, y) lies over the table top."""
    depth, width = TABLE_SIZE
    return bool(TABLE_NEAR_EDGE_X <= p[0] <= TABLE_NEAR_EDGE_X + depth and abs(p[1]) <= width / 2)


def robot_normal_force(model: mujoco.MjModel, data: mujoco.MjData, is_object: np.ndarray) -> float:
    """Total normal force between robot geoms and the object's geoms [N] (how hard the robot squeezes it).

    Args:
        model: compiled model.
        data: its data after ``mj_forward`` / ``mj_step`` (the contacts and their forces).
        is_object: (ngeom,) bool, which geoms are the object's.
    """
    g = data.contact.geom[: data.ncon]
    obj = is_object[g]
    robot = model.geom_group[g] == names.ROBOT_GEOM_GROUP
    total = 0.0
    f = np.zeros(6)
    for i in np.flatnonzero((obj[:, 0] & robot[:, 1]) | (obj[:, 1] & robot[:, 0])):
        mujoco.mj_contactForce(model, data, int(i), f)
        total += abs(f[0])
    return total


def robot_box_normal_force(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Total normal force between robot geoms and the box [N] (the squeeze on a fragile box)."""
    is_box = np.zeros(model.ngeom, dtype=bool)
    is_box[model.geom(names.BOX_GEOM).id] = True
    return robot_normal_force(model, data, is_box)


@dataclasses.dataclass(frozen=True)
class BagLobes:
    """Where the bag's lobes are in a compiled model (``bag_lobes``).

    Attributes:
        geoms: (n,) the lobes' sphere geom ids.
        joints: (n,) their slide joint ids.
        qadr: (n,) the slide joints' qpos addresses (the lobe's press is ``-qpos``, >= 0).
        is_lobe: (ngeom,) whether each geom of the model is a lobe.
    """

    geoms: np.ndarray
    joints: np.ndarray
    qadr: np.ndarray
    is_lobe: np.ndarray


def bag_lobes(model: mujoco.MjModel) -> BagLobes:
    """The bag's lobes (``bag_lobe0``, ``bag_lobe1``, ...) in ``model``; ``TactError`` if it has none."""
    geoms, joints = [], []
    while (g := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{names.BAG_LOBE}{len(geoms)}")) >= 0:
        joints.append(model.joint(f"{names.BAG_LOBE}{len(geoms)}").id)
        geoms.append(g)
    if not geoms:
        raise TactError(f"the model has no bag lobes ({names.BAG_LOBE}0, ...)")
    j = np.array(joints)
    is_lobe = np.zeros(model.ngeom, dtype=bool)
    is_lobe[geoms] = True
    return BagLobes(np.array(geoms), j, model.jnt_qposadr[j].copy(), is_lobe)


def object_geoms(model: mujoco.MjModel) -> np.ndarray:
    """The task object's geom ids: the bag's lobes in a bag scene, else the box's one geom."""
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, names.BAG_BODY) >= 0:
        return bag_lobes(model).geoms
    return np.array([model.geom(names.BOX_GEOM).id])


def bag_state(model: mujoco.MjModel, data: mujoco.MjData, lobes: BagLobes) -> dict:
    """Bag quantities: core centre, lowest lobe point, deepest lobe press [m], a lobe at its travel's end.

    Also the core's speed [m/s].
    """
    core = model.body(names.BAG_BODY).id
    radius = model.geom_size[lobes.geoms, 0]
    press = -data.qpos[lobes.qadr]
    travel = -model.jnt_range[lobes.joints, 0]
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, core, vel, 0)
    return {
        "centre": data.xpos[core].copy(),
        "lowest": float(np.min(data.geom_xpos[lobes.geoms, 2] - radius)),
        "deepest_press": float(press.max()),
        "at_travel_end": bool(np.any(press >= travel - 1e-3)),
        "lin_speed": float(np.linalg.norm(vel[3:])),
    }


class ReorientTask:
    """Tip the upright box 90 degrees sideways onto a side face, keeping it on the table (paper appendix).

    Success: the box lies still on one of its side faces (``SIDE_FACE_TOLERANCE``), tilted at least
    ``REORIENT_SUCCESS_TILT``, on the table, robot standing. Failure: robot fall, box off the table, box
    lifted clear of the table for ``LIFTED_CLEAR_TIME``, or box laid down still on a wrong face
    (``wrong_face``: tipped forward or back instead of sideways).
    """

    name = "reorient"
    description = "Tip the upright box on the table 90 degrees sideways onto its side using both arms."

    def reset(self) -> None:
        """Clear timers."""
        self._clear_time = 0.0

    def evaluate(self, model, data, dt: float) -> TaskStatus:
        """Evaluate after an env step of length ``dt`` [s]."""
        s = box_state(model, data)
        fall = robot_fallen(model, data)
        on_table = over_table(s["centre"]) and s["centre"][2] > TABLE_HEIGHT
        clear = s["lowest"] > TABLE_HEIGHT + LIFTED_CLEAR_HEIGHT
        self._clear_time = self._clear_time + dt if clear else 0.0
        resting = abs(s["lowest"] - TABLE_HEIGHT) < ON_TABLE_TOLERANCE
        still = s["lin_speed"] < STILL_LINEAR_SPEED and s["ang_speed"] < STILL_ANGULAR_SPEED
        laid = s["tilt"] >= REORIENT_SUCCESS_TILT and resting and still and on_table
        on_side = s["side_face_angle"] <= SIDE_FACE_TOLERANCE
        success = (not fall) and laid and on_side
        if fall:
            reason = "fall"
        elif not on_table:
            reason = "box_off_table"
        elif self._clear_time > LIFTED_CLEAR_TIME:
            reason = "lifted_clear"
        elif laid and not on_side:
            reason = "wrong_face"
        else:
            reason = ""
        flags = {
            "box_tilt": float(np.rad2deg(s["tilt"])),
            "box_on_side": bool(on_side),
            "box_on_table": on_table,
            "fall": fall,
            "deep_bend": deep_bend(data),
        }
        rewards = {
            "reward_tilt": 0.1 * min(s["tilt"] / (np.pi / 2), 1.0),
            "reward_success": 1.0 if success else 0.0,
            "reward_fall": -1.0 if fall else 0.0,
        }
        return TaskStatus(success, bool(reason), reason, flags, rewards)


class LiftTask:
    """Hold a fragile box up with the forearms and wrists for ``LIFT_HOLD_TIME`` without crushing it."""

    name = "lift"
    description = "Hold up the fragile box with both forearms and wrists without crushing it."

    def reset(self) -> None:
        """Clear timers."""
        self._held_time = 0.0
        self._crush_time = 0.0
        self.max_held_time = 0.0

    @property
    def held_time(self) -> float:
        """How long the box has now been held up without a break [s]."""
        return self._held_time

    def evaluate(self, model, data, dt: float) -> TaskStatus:
        """Evaluate after an env step of length ``dt`` [s]."""
        s = box_state(model, data)
        fall = robot_fallen(model, data)
        squeeze = robot_box_normal_force(model, data)
        self._crush_time = self._crush_time + dt if squeeze > CRUSH_FORCE else 0.0
        crushed = self._crush_time > CRUSH_TIME
        lifted = s["lowest"] > TABLE_HEIGHT + LIFT_HEIGHT
        self._held_time = self._held_time + dt if lifted else 0.0
        self.max_held_time = max(self.max_held_time, self._held_time)
        dropped = s["centre"][2] < TABLE_HEIGHT - 0.05 or (not over_table(s["centre"]) and s["lowest"] < 0.5)
        success = self._held_time >= LIFT_HOLD_TIME and not crushed and not fall
        reason = "fall" if fall else "crushed" if crushed else "dropped" if dropped else ""
        flags = {
            "box_height": float(s["lowest"] - TABLE_HEIGHT),
            "squeeze_force": squeeze,
            "dropped": dropped,
            "crushed": crushed,
            "fall": fall,
            "deep_bend": deep_bend(data),
            "box_tilt": float(np.rad2deg(s["tilt"])),
        }
        rewards = {
            "reward_height": 0.1 * float(np.clip((s["lowest"] - TABLE_HEIGHT) / LIFT_HEIGHT, 0.0, 1.0)),
            "reward_success": 1.0 if success else 0.0,
            "reward_failure": -1.0 if reason else 0.0,
        }
        return TaskStatus(success, bool(reason), reason, flags, rewards)


class BagHugTask:
    """Hold the soft bag up with both arms and the chest for ``BAG_HOLD_TIME`` (the paper's plastic bag).

    Success: the bag's lowest point ``BAG_HOLD_HEIGHT`` above the table for ``BAG_HOLD_TIME``, robot standing.
    Failure: ``dropped`` (fell off the table's height), ``squeezed_out`` (popped up out of the hold: its
    centre above the shoulders, ``BAG_SQUEEZED_OUT_HEIGHT``), ``crushed`` (a lobe pressed flat for
    ``BAG_CRUSH_TIME``), ``fall``.
    """

    name = "bag_hug"
    description = "Hold up the soft bag with both arms from both sides, pressed against the chest."

    def reset(self) -> None:
        """Clear timers."""
        self._held_time = 0.0
        self._crush_time = 0.0
        self.max_held_time = 0.0
        self._lobes: tuple[mujoco.MjModel, BagLobes] | None = None

    @property
    def held_time(self) -> float:
        """How long the bag has now been held up without a break [s]."""
        return self._held_time

    def evaluate(self, model, data, dt: float) -> TaskStatus:
        """Evaluate after an env step of length ``dt`` [s]."""
        if self._lobes is None or self._lobes[0] is not model:
            self._lobes = (model, bag_lobes(model))
        lobes = self._lobes[1]
        s = bag_state(model, data, lobes)
        fall = robot_fallen(model, data)
        squeeze = robot_normal_force(model, data, lobes.is_lobe)
        self._crush_time = self._crush_time + dt if s["at_travel_end"] else 0.0
        crushed = self._crush_time > BAG_CRUSH_TIME
        lifted = s["lowest"] > TABLE_HEIGHT + BAG_HOLD_HEIGHT
        self._held_time = self._held_time + dt if lifted else 0.0
        self.max_held_time = max(self.max_held_time, self._held_time)
        shoulders = max(data.body(b).xpos[2] for b in names.SHOULDER_BODIES.values())
        squeezed_out = s["centre"][2] > shoulders + BAG_SQUEEZED_OUT_HEIGHT
        dropped = s["centre"][2] < TABLE_HEIGHT - 0.05 or (not over_table(s["centre"]) and s["lowest"] < 0.5)
        success = self._held_time >= BAG_HOLD_TIME and not crushed and not fall
        failures = {"fall": fall, "crushed": crushed, "squeezed_out": squeezed_out, "dropped": dropped}
        reason = next((name for name, failed in failures.items() if failed), "")
        flags = {
            "bag_height": float(s["lowest"] - TABLE_HEIGHT),
            "squeeze_force": squeeze,
            "bag_press": s["deepest_press"],
            "dropped": dropped,
            "crushed": crushed,
            "squeezed_out": squeezed_out,
            "fall": fall,
            "deep_bend": deep_bend(data),
        }
        rewards = {
            "reward_height": 0.1 * float(np.clip((s["lowest"] - TABLE_HEIGHT) / BAG_HOLD_HEIGHT, 0.0, 1.0)),
            "reward_success": 1.0 if success else 0.0,
            "reward_failure": -1.0 if reason else 0.0,
        }
        return TaskStatus(success, bool(reason), reason, flags, rewards)


TASKS = {"reorient": ReorientTask, "lift": LiftTask, "bag_hug": BagHugTask}
