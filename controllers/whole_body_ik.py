"""Whole-body inverse kinematics with mink (a QP per control tick, solver daqp).

Tasks (paper §III, HRC/BWC structure): the CoM, both soles (position + orientation), the pelvis orientation,
the elbows and wrists *relative to the pelvis* (the humanoid's waist link, where the retargeted targets live:
elbow positions, wrist positions and a low-weight wrist orientation so forearm roll is defined), and a posture
task that keeps the redundant joints (waist, neck, grippers) near the rest posture.

Limits (hard constraints of the QP, whatever the targets ask): the joint ranges of the model, with the waist
held to a tighter lean range (``IKParams.waist_pitch_range`` / ``waist_yaw_range``: an arm target out of
reach is not reached for by bending over), and the joint velocity limits of a real humanoid
(``JOINT_VELOCITY_LIMITS``). The CoM is a task of the highest weight among the body tasks; its target comes
from the walking layer, which keeps it over the support (LIPM preview control and DCM feedback).

The IK runs on a robot-only model whose first body is the robot (mink's ``ComTask`` uses the subtree of body
1). Its floating base is re-seeded from the simulated base every tick; its joint state is the integrated
command (the usual scheme for position-controlled humanoids), and only joint angles go to the PD actuators.
"""

from __future__ import annotations

import copy
import dataclasses

import mink
import mujoco
import numpy as np

from lerobot_tact.controllers.ik_tasks import BASE_MODES, FRAME_TASKS, check_ik_model
from lerobot_tact.envs import names
from lerobot_tact.envs.names import SIDES
from lerobot_tact.errors import TactError

__all__ = [
    "BASE_MODES",
    "JOINT_VELOCITY_LIMITS",
    "SIDES",
    "WAIST_JOINTS",
    "IKParams",
    "IKTargets",
    "WholeBodyIK",
    "limited_ranges",
    "posture_costs",
    "velocity_limits",
]

WAIST_JOINTS = names.WAIST_JOINTS
"""Joints held by ``IKParams.waist_posture_cost`` (waist yaw and pitch)."""

JOINT_VELOCITY_LIMITS = {
    **{
        names.sided(s, j): v
        for s in SIDES
        for j, v in (
            ("hip_yaw", 3.87),
            ("hip_roll", 5.8),
            ("hip_pitch", 5.8),
            ("knee", 7.0),
            ("ankle_pitch", 5.8),
            ("ankle_roll", 4.8),
            ("shoulder_pitch", 2.7),
            ("shoulder_roll", 3.66),
            ("shoulder_yaw", 4.58),
            ("elbow", 4.58),
            ("wrist_yaw", 1.95),
            ("wrist_pitch", 1.76),
            ("wrist_roll", 1.76),
        )
    },
    names.WAIST_YAW_JOINT: 5.4,
    names.WAIST_PITCH_JOINT: 5.4,
    **dict.fromkeys(names.NECK_JOINTS, 1.0),
}
"""Joint velocity limits of the IK [rad/s]: PAL's TALOS (``talos_description``, the URDF ``velocity`` of
each joint), mapped joint by joint as its torque limits in ``kaleido.xml`` (hip yaw / roll / pitch = leg_1 / 2
/ 3, knee = leg_4, ankle pitch / roll = leg_5 / 6, waist yaw / pitch = torso_1 / 2, neck yaw / pitch = head_2
/ 1, shoulder pitch / roll / yaw = arm_1 / 2 / 3, elbow = arm_4, wrist yaw / pitch / roll = arm_5 / 6 / 7).
The grippers are not in it: their opening is set directly, not solved for."""


def limited_ranges(model: mujoco.MjModel, params: IKParams) -> np.ndarray:
    """Joint ranges the IK keeps (njnt, 2): the model's, the waist's narrowed to ``params``' lean ranges."""
    rng = model.jnt_range.copy()
    for name, (lo, hi) in (
        (names.WAIST_PITCH_JOINT, params.waist_pitch_range),
        (names.WAIST_YAW_JOINT, params.waist_yaw_range),
    ):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise TactError(f"IK model has no joint {name!r} (needed by the IK's waist lean range)")
        rng[jid] = max(rng[jid, 0], lo), min(rng[jid, 1], hi)
    return rng


def velocity_limits(model: mujoco.MjModel, params: IKParams) -> dict[str, float]:
    """Joint velocity limits of the IK [rad/s], empty when ``params.velocity_limits`` is off.

    ``JOINT_VELOCITY_LIMITS`` of the joints the model has, the ``WAIST_JOINTS`` held to
    ``params.waist_speed`` at most.
    """
    if not params.velocity_limits:
        return {}
    return {
        j: min(v, params.waist_speed) if j in WAIST_JOINTS else v
        for j, v in JOINT_VELOCITY_LIMITS.items()
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0
    }


def posture_costs(model: mujoco.MjModel, params: IKParams) -> np.ndarray:
    """Per-dof posture cost (nv,): ``posture_cost``, and ``waist_posture_cost`` on the ``WAIST_JOINTS``."""
    cost = np.full(model.nv, params.posture_cost)
    for name in WAIST_JOINTS:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise TactError(f"IK model has no joint {name!r} (needed by IKParams.waist_posture_cost)")
        cost[model.jnt_dofadr[jid]] = params.waist_posture_cost
    return cost


@dataclasses.dataclass(frozen=True)
class IKParams:
    """Task weights of the whole-body IK (dimensionless QP costs unless noted).

    Attributes:
        com_cost: CoM position task.
        foot_position_cost: sole position tasks.
        foot_orientation_cost: sole orientation tasks.
        pelvis_orientation_cost: pelvis orientation task (upright, heading of the feet).
        elbow_cost: elbow position tasks (relative to the pelvis).
        wrist_position_cost: wrist position tasks (relative to the pelvis).
        wrist_orientation_cost: wrist orientation tasks (low: defines forearm roll only).
        posture_cost: posture task on all joints.
        waist_posture_cost: posture task on the waist joints (``WAIST_JOINTS``), replacing ``posture_cost``
            there: the arm targets are relative to the pelvis, so the waist is redundant for them, and held
            only by ``posture_cost`` it drifts through the measured-base loop into a deep torso lean while
            both arms reach forward (41 deg seen). The authors' mc_rtc controller likewise weights the waist
            posture 100x.
        damping: Levenberg-Marquardt damping on all dofs.
        solver: QP solver name for qpsolvers (``daqp`` is the fast one).
        waist_pitch_range: the waist pitch the IK keeps to [rad] (forward positive; joint range -0.3..0.8).
            The scripted lift leans over the table on purpose, with targets beyond the arms' reach: its
            waist pitch spans -0.146..0.655 rad (9 episodes, 3 widths x 3 positions); the bound leaves it
            that and stops a target out of reach from bending the robot further (leaning back with the arms
            flung back carried the CoM off the heels).
        waist_yaw_range: the waist yaw the IK keeps to [rad] (joint range -0.8..0.8; the scripted
            operators turn it by 0.18 rad at most).
        velocity_limits: hold the joints to ``JOINT_VELOCITY_LIMITS``.
        waist_speed: the waist joints' velocity limit [rad/s] (TALOS's torso joints can turn at 5.4). The
            waist carries the upper body, 42 kg of the robot's 80, so its speed is the robot's balance:
            pitching it at w moves the whole-body CoM at about 0.53 x 0.25 m x w (the upper body's CoM
            sits ~0.25 m above the waist), and the LIPM's capture point (omega = sqrt(g / z_c) = 3.3 /s)
            stays over the 0.24 m sole only while that speed is below about 0.12 m x 3.3 /s = 0.4 m/s,
            i.e. w < 3 rad/s, before the arms' own motion; turning it at w gives the upper body
            (1.4 kg m^2 about the waist axis, arms down) a yaw momentum the soles must stop by
            friction (MuJoCo's torsional friction 0.02 m x ~800 N, ~16 N m: 0.1 s for 1 rad/s, 0.5 s for
            5.4). 1.0 rad/s keeps a 3x margin on both, and 3x the scripted demonstrations' peak (0.30 rad/s
            yaw, 0.34 pitch: 3 reorient and 4 lift episodes, v5). Measured (``benchmarks/bench_safety.py
            --quick``, 3 seeds x 10 s per task and action kind, v5): 14 of 27 episodes fell with the waist
            at TALOS's 5.4 rad/s (the feet slid under the upper body's yaw swings, or the CoM was thrown
            behind the heels as the waist rose), 1 of 27 at 1.0 rad/s (a hand slammed onto the box and
            table with 350 N, lifting the robot off its feet).
    """

    com_cost: float = 100.0
    foot_position_cost: float = 200.0
    foot_orientation_cost: float = 50.0
    pelvis_orientation_cost: float = 20.0
    elbow_cost: float = 10.0
    wrist_position_cost: float = 30.0
    wrist_orientation_cost: float = 0.5
    posture_cost: float = 0.05
    waist_posture_cost: float = 2.0
    damping: float = 1e-3
    solver: str = "daqp"
    waist_pitch_range: tuple[float, float] = (-0.15, 0.7)
    waist_yaw_range: tuple[float, float] = (-0.3, 0.3)
    velocity_limits: bool = True
    waist_speed: float = 1.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and v < 0:
                raise TactError(f"IKParams.{f.name} must be >= 0, got {v}")
        if not (np.isfinite(self.waist_speed) and self.waist_speed > 0):
            raise TactError(
                f"IKParams.waist_speed = {self.waist_speed!r} [rad/s]; valid: a finite number > 0"
            )
        for name in ("waist_pitch_range", "waist_yaw_range"):
            r = getattr(self, name)
            if not (len(r) == 2 and all(np.isfinite(r)) and r[0] <= 0.0 <= r[1]):
                raise TactError(
                    f"IKParams.{name} = {r!r} [rad]; valid: (low, high), finite, low <= 0 <= high"
                )


@dataclasses.dataclass
class IKTargets:
    """Targets of one IK tick (world frame unless noted).

    Attributes:
        com: (3,) CoM position [m].
        feet: side -> (4, 4) homogeneous sole pose in the world.
        pelvis_yaw: heading of the pelvis [rad].
        elbows: side -> (3,) elbow position relative to the pelvis frame [m].
        wrists: side -> (3,) wrist position relative to the pelvis frame [m].
        wrist_rotations: side -> (3, 3) wrist orientation relative to the pelvis frame.
        grippers: side -> opening in [0, 1].
    """

    com: np.ndarray
    feet: dict[str, np.ndarray]
    pelvis_yaw: float
    elbows: dict[str, np.ndarray]
    wrists: dict[str, np.ndarray]
    wrist_rotations: dict[str, np.ndarray]
    grippers: dict[str, float]

    @classmethod
    def reached_at(
        cls, model: mujoco.MjModel, q: np.ndarray, grippers: tuple[float, float] = (0.0, 0.0)
    ) -> IKTargets:
        """Targets that configuration ``q`` (nq,) reaches exactly; ``grippers``: the (l, r) openings."""
        d = mujoco.MjData(model)
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        pelvis = d.body(names.BASE_BODY)
        rp = pelvis.xmat.reshape(3, 3)

        def pose(site: str) -> np.ndarray:
            t = np.eye(4)
            t[:3, :3] = d.site(site).xmat.reshape(3, 3)
            t[:3, 3] = d.site(site).xpos
            return t

        return cls(
            com=d.subtree_com[1].copy(),
            feet={s: pose(names.SOLE_SITES[s]) for s in SIDES},
            pelvis_yaw=0.0,
            elbows={s: rp.T @ (d.site(names.ELBOW_SITES[s]).xpos - pelvis.xpos) for s in SIDES},
            wrists={s: rp.T @ (d.site(names.WRIST_SITES[s]).xpos - pelvis.xpos) for s in SIDES},
            wrist_rotations={s: rp.T @ d.site(names.WRIST_SITES[s]).xmat.reshape(3, 3) for s in SIDES},
            grippers={s: float(g) for s, g in zip(SIDES, grippers, strict=True)},
        )


def _mink_task(task, params: IKParams) -> mink.FrameTask | mink.RelativeFrameTask:
    """The mink task of an :class:`~lerobot_tact.controllers.ik_tasks.IKFrameTask`."""
    position_cost, orientation_cost = task.costs(params)
    if task.kind == "relative":
        return mink.RelativeFrameTask(
            task.frame,
            task.frame_type,
            names.BASE_BODY,
            "body",
            position_cost=position_cost,
            orientation_cost=orientation_cost,
            lm_damping=task.lm_damping,
        )
    return mink.FrameTask(
        task.frame,
        task.frame_type,
        position_cost=position_cost,
        orientation_cost=orientation_cost,
        lm_damping=task.lm_damping,
    )


def _se3(t: np.ndarray) -> mink.SE3:
    return mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(t[:3, :3]), t[:3, 3])


class WholeBodyIK:
    """mink whole-body IK over a robot-only model.

    Args:
        model: robot-only model, robot as body 1, with sites ``<side>_sole``, ``<side>_elbow``,
            ``<side>_wrist`` and body ``pelvis``.
        q_init: (nq,) initial configuration (e.g. the ``stand`` keyframe).
        params: task weights.
        gripper_joints: side -> gripper joint name (set directly from the opening command).
        base_mode: one of :data:`BASE_MODES`; ``"integrated"``: call ``solve(None, ...)``.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        q_init: np.ndarray,
        params: IKParams | None = None,
        gripper_joints: dict[str, str] | None = None,
        base_mode: str = "measured",
    ):
        self.params = IKParams() if params is None else params
        check_ik_model(model, q_init, base_mode)
        self.base_mode = base_mode
        self.model = model
        self.configuration = mink.Configuration(model, q_init.copy())
        p = self.params
        self.com_task = mink.ComTask(cost=p.com_cost)
        self.frame_tasks = {t.name: _mink_task(t, p) for t in FRAME_TASKS}
        """The frame tasks of :data:`~lerobot_tact.controllers.ik_tasks.FRAME_TASKS`, by task name."""
        self.foot_tasks = {s: self.frame_tasks[f"{s}_foot"] for s in SIDES}
        self.pelvis_task = self.frame_tasks["pelvis"]
        self.elbow_tasks = {s: self.frame_tasks[f"{s}_elbow"] for s in SIDES}
        self.wrist_tasks = {s: self.frame_tasks[f"{s}_wrist"] for s in SIDES}
        self.posture_task = mink.PostureTask(model, cost=posture_costs(model, p))
        self.posture_task.set_target(q_init)
        self.tasks = [self.com_task, *self.frame_tasks.values(), self.posture_task]
        limit_model = copy.copy(model)  # the ConfigurationLimit reads its ranges off the model
        limit_model.jnt_range[:] = limited_ranges(model, p)
        self.limits = [mink.ConfigurationLimit(limit_model)]
        vmax = velocity_limits(model, p)
        if vmax:
            self.limits.append(mink.VelocityLimit(model, vmax))
        # A joint state outside the ranges (a start there) is clipped into them before each solve: the
        # position limit's push back inside could otherwise exceed the velocity limit (no solution).
        limited = [j for j in range(model.njnt) if model.jnt_limited[j] and model.jnt_type[j] != 0]
        self._clip_qadr = model.jnt_qposadr[limited]
        self._clip_range = limit_model.jnt_range[limited].T.copy()
        self._joint_qadr = np.arange(7, model.nq)
        self._gripper = {}
        for s, j in (gripper_joints or {}).items():
            jid = model.joint(j).id
            self._gripper[s] = (model.jnt_qposadr[jid], model.jnt_range[jid].copy())
        self._last_v = np.zeros(model.nv)

    @property
    def q(self) -> np.ndarray:
        """Current IK configuration (nq,)."""
        return self.configuration.q

    def reset(self, q: np.ndarray) -> None:
        """Reset the IK state to a full configuration (nq,)."""
        self.configuration.update(q.copy())
        self.posture_task.set_target(q)

    def solve(self, base_qpos: np.ndarray | None, targets: IKTargets, dt: float) -> np.ndarray:
        """One IK tick.

        Args:
            base_qpos: (7,) simulated floating base (position, quaternion w x y z) to re-seed the IK with
                (``"measured"`` base mode); None in the ``"integrated"`` one.
            targets: this tick's targets.
            dt: control period [s].

        Returns:
            (nq - 7,) joint position commands in the model's joint order.
        """
        if dt <= 0:
            raise TactError(f"dt must be > 0 [s], got {dt}")
        integrated = self.base_mode == "integrated"
        if integrated and base_qpos is not None:
            raise TactError("base_mode 'integrated': the IK integrates its own base, call solve(None, ...)")
        q = self.configuration.q
        if not integrated:
            q[:7] = base_qpos
        for s, (adr, rng) in self._gripper.items():
            q[adr] = rng[0] + float(np.clip(targets.grippers[s], 0.0, 1.0)) * (rng[1] - rng[0])
        q[self._clip_qadr] = np.clip(q[self._clip_qadr], *self._clip_range)
        self.configuration.update(q)
        self.com_task.set_target(targets.com)
        for s in SIDES:
            self.foot_tasks[s].set_target(_se3(targets.feet[s]))
            self.elbow_tasks[s].set_target(mink.SE3.from_translation(targets.elbows[s]))
            self.wrist_tasks[s].set_target(
                mink.SE3.from_rotation_and_translation(
                    mink.SO3.from_matrix(targets.wrist_rotations[s]), targets.wrists[s]
                )
            )
        c, s_ = np.cos(targets.pelvis_yaw / 2), np.sin(targets.pelvis_yaw / 2)
        self.pelvis_task.set_target(mink.SE3.from_rotation(mink.SO3(np.array([c, 0.0, 0.0, s_]))))
        v = mink.solve_ik(
            self.configuration,
            self.tasks,
            dt,
            self.params.solver,
            damping=self.params.damping,
            limits=self.limits,
        )
        if not integrated:
            v[:6] = 0.0  # the base is not actuated: its motion comes from the simulation
        self._last_v = v
        self.configuration.integrate_inplace(v, dt)
        return self.configuration.q[7:].copy()

    def sole_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Sole site poses ``{side: (pos (3,), R (3, 3))}`` of the current IK configuration (copies)."""
        d = self.configuration.data
        out = {}
        for s in SIDES:
            site = d.site(names.SOLE_SITES[s])
            out[s] = (site.xpos.copy(), site.xmat.reshape(3, 3).copy())
        return out

    def residuals(self) -> dict[str, float]:
        """Position errors of the arm and foot tasks at the current IK state [m], and the CoM error."""
        cfg = self.configuration
        out = {"com": float(np.linalg.norm(self.com_task.compute_error(cfg)))}
        for s in SIDES:
            out[f"{s}_foot"] = float(np.linalg.norm(self.foot_tasks[s].compute_error(cfg)[:3]))
            out[f"{s}_elbow"] = float(np.linalg.norm(self.elbow_tasks[s].compute_error(cfg)[:3]))
            out[f"{s}_wrist"] = float(np.linalg.norm(self.wrist_tasks[s].compute_error(cfg)[:3]))
        return out
