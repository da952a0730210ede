"""The whole-body controller: the lower layer of the paper (Fig. 3), one object run every 2 ms tick.

Per tick, in order: (1) retargeted arm targets (the latest action, mapped once when it arrives) pass through
the first-order lag (tau 0.16 s); (2) the tactile admittance shifts the wrist/forearm targets along the skin
normal; (3) the walking controller (footsteps -> ZMP reference -> preview control -> DCM feedback -> foot
damping) gives the CoM and sole targets from the measured CoM and ankle wrenches; (4) mink IK turns all
targets into joint angles, which go to the PD position actuators.

The controller knows nothing of the env: it reads an ``MjData`` of a model that contains the robot (with the
names in ``lerobot_tact.envs.names``) and returns the actuator targets.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from lerobot_tact.errors import TactError

from .admittance import AdmittanceParams, TactileAdmittance
from .fast_ik import FastWholeBodyIK
from .lag_filter import FirstOrderLag, RotationLag
from .retargeting import ArmModel, ArmTarget, ArmTargets, Calibration, Retargeter
from .walking_controller import WalkingController, WalkingControllerParams
from .whole_body_ik import IKParams, IKTargets, WholeBodyIK

SIDES = ("l", "r")
_SIDE_NAME = {"l": "left", "r": "right"}

IK_BACKENDS = {"fast": FastWholeBodyIK, "mink": WholeBodyIK}

WRIST_FRAME_OFFSET = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
"""Rotation from the human wrist-tracker convention (x along the forearm, pointing away from the elbow) to the
robot's wrist site frame (its -z runs along the forearm, away from the elbow):
``R_site = R_wrist @ offset``."""


@dataclasses.dataclass(frozen=True)
class WholeBodyControllerParams:
    """Parameters of the whole-body controller.

    Attributes:
        dt: control period [s] (500 Hz in the paper).
        lag_tau: time constant of the first-order lag on the arm targets [s].
        admittance: tactile admittance parameters (``enabled=False`` switches it off).
        admittance_period: how often the admittance reads the skin wrenches [s] (the e-skin samples at
            ~50 Hz).
        ik: IK task weights.
        walking: walking controller parameters (default: BWC's, robot mass from the model,
            measured_com_tau 0).
        mirror: left-right inversion in the retargeting (the paper used it).
        ik_backend: ``"fast"`` (:class:`~lerobot_tact.controllers.fast_ik.FastWholeBodyIK`, the same QP as
            mink's, assembled from MuJoCo Jacobians, ~3x faster; tested equal to mink to 1e-12) or ``"mink"``
            (:class:`~lerobot_tact.controllers.whole_body_ik.WholeBodyIK`, mink's tasks and limits).
    """

    dt: float = 0.002
    lag_tau: float = 0.16
    admittance: AdmittanceParams = dataclasses.field(default_factory=AdmittanceParams)
    admittance_period: float = 0.02
    ik: IKParams = dataclasses.field(default_factory=IKParams)
    walking: WalkingControllerParams | None = None
    mirror: bool = True
    ik_backend: str = "fast"

    def __post_init__(self):
        if self.ik_backend not in IK_BACKENDS:
            raise TactError(f"ik_backend must be one of {sorted(IK_BACKENDS)}, got {self.ik_backend!r}")
        if self.dt <= 0:
            raise TactError(f"dt must be > 0 [s], got {self.dt}")
        if self.admittance_period < self.dt:
            raise TactError(f"admittance_period {self.admittance_period} [s] must be >= dt {self.dt}")


def robot_arm_models(model: mujoco.MjModel, q_stand: np.ndarray) -> dict[str, ArmModel]:
    """Robot shoulder centres (pelvis frame) and segment lengths, read off the model at ``q_stand``."""
    data = mujoco.MjData(model)
    data.qpos[:] = q_stand
    mujoco.mj_kinematics(model, data)
    pel = data.body("pelvis")
    R = pel.xmat.reshape(3, 3)
    arms = {}
    for s in SIDES:
        shoulder = R.T @ (data.body(f"{s}_shoulder_pitch_link").xpos - pel.xpos)
        elbow = data.site(f"{s}_elbow").xpos
        wrist = data.site(f"{s}_wrist").xpos
        upper = float(np.linalg.norm(elbow - data.body(f"{s}_shoulder_pitch_link").xpos))
        fore = float(np.linalg.norm(wrist - elbow))
        arms[_SIDE_NAME[s]] = ArmModel(shoulder=tuple(shoulder), upper_arm_length=upper, forearm_length=fore)
    return arms


def stand_arm_targets(model: mujoco.MjModel, q_stand: np.ndarray) -> ArmTargets:
    """The arm targets (pelvis frame) of the ``stand`` keyframe: the pose the rest action holds."""
    data = mujoco.MjData(model)
    data.qpos[:] = q_stand
    mujoco.mj_kinematics(model, data)
    pel = data.body("pelvis")
    R = pel.xmat.reshape(3, 3)
    sides = {}
    for s in SIDES:
        sides[_SIDE_NAME[s]] = ArmTarget(
            elbow=R.T @ (data.site(f"{s}_elbow").xpos - pel.xpos),
            wrist=R.T @ (data.site(f"{s}_wrist").xpos - pel.xpos),
            wrist_rot=R.T @ data.site(f"{s}_wrist").xmat.reshape(3, 3) @ WRIST_FRAME_OFFSET.T,
            gripper_opening=np.array(1.0),
        )
    return ArmTargets(**sides)


class WholeBodyController:
    """Retargeting + admittance + walking + IK, run every tick.

    Args:
        sim_model: the simulation model (robot plus world); read-only here.
        ik_model: robot-only model for the IK (robot as body 1, keyframe 0 = ``stand``).
        params: controller parameters.
        calibration: operator calibration for the retargeting (default: HRC's defaults).
        skin: optional ``lerobot_tact.envs.skin.Skin`` giving the patch wrenches for the admittance.
    """

    def __init__(
        self,
        sim_model: mujoco.MjModel,
        ik_model: mujoco.MjModel,
        params: WholeBodyControllerParams | None = None,
        calibration: Calibration | None = None,
        skin=None,
    ):
        self.params = WholeBodyControllerParams() if params is None else params
        self.sim_model = sim_model
        self.ik_model = ik_model
        self.skin = skin
        self.q_stand = ik_model.key_qpos[0].copy()
        self.robot_arms = robot_arm_models(ik_model, self.q_stand)
        self.retargeter = Retargeter(self.robot_arms, calibration, mirror=self.params.mirror)
        self.rest_action = self.retargeter.inverse_map(stand_arm_targets(ik_model, self.q_stand))
        self.ik = IK_BACKENDS[self.params.ik_backend](
            ik_model, self.q_stand, self.params.ik, gripper_joints={s: f"{s}_gripper" for s in SIDES}
        )
        self.admittance = TactileAdmittance(self.params.admittance)
        self._pos_lag = FirstOrderLag(self.params.lag_tau)
        self._rot_lag = RotationLag(self.params.lag_tau)
        # Actuator i drives sim joint j; map it to the IK model's qpos address of the same joint.
        self._act_ik_qadr = np.array(
            [
                ik_model.jnt_qposadr[ik_model.joint(sim_model.joint(sim_model.actuator_trnid[a, 0]).name).id]
                for a in range(sim_model.nu)
            ]
        )
        self._base_qadr = sim_model.jnt_qposadr[sim_model.joint("root").id]
        self._pelvis = sim_model.body("pelvis").id
        self._ft = {
            s: (
                sim_model.sensor(f"{s}_ankle_force").adr[0],
                sim_model.sensor(f"{s}_ankle_torque").adr[0],
                sim_model.site(f"{s}_ankle_ft").id,
                sim_model.site(f"{s}_sole").id,
            )
            for s in SIDES
        }
        self.walking: WalkingController | None = None
        self._shifts = {name: np.zeros(3) for name in ("l_elbow", "l_wrist", "r_elbow", "r_wrist")}
        self._targets: ArmTargets | None = None
        self._t = 0.0
        self._next_admittance = 0.0
        self.diagnostics: dict = {}

    # ------------------------------------------------------------------ setup
    def reset(self, data: mujoco.MjData, action: np.ndarray | None = None) -> None:
        """Start balancing from the current simulated state (robot standing) with arms at ``action``."""
        self._t = 0.0
        self._next_admittance = 0.0
        q = self.q_stand.copy()
        q[:7] = data.qpos[self._base_qadr : self._base_qadr + 7]
        self.ik.reset(q)
        ik_data = mujoco.MjData(self.ik_model)
        ik_data.qpos[:] = q
        mujoco.mj_kinematics(self.ik_model, ik_data)
        mujoco.mj_comPos(self.ik_model, ik_data)
        feet = {}
        for s in SIDES:
            R = ik_data.site(f"{s}_sole").xmat.reshape(3, 3)
            feet[_SIDE_NAME[s]] = (ik_data.site(f"{s}_sole").xpos.copy(), float(np.arctan2(R[1, 0], R[0, 0])))
        com = ik_data.subtree_com[1].copy()
        wp = self.params.walking
        if wp is None:
            # measured_com_tau = 0: the CoM target restarts from the measured state every tick. With a lag on
            # the measurement the DCM correction and the stiff position-controlled CoM fought each other and
            # the robot fell backwards as soon as the arms reached forward (measured: fall at 1.5 s vs.
            # stable).
            wp = WalkingControllerParams(mass=float(self.ik_model.body_subtreemass[1]), measured_com_tau=0.0)
        self.walking = WalkingController(
            wp, com[2] - min(f[0][2] for f in feet.values()), feet, self.params.dt, com_pos=com
        )
        self.admittance.reset()
        self._shifts = {k: np.zeros(3) for k in self._shifts}
        self.set_action(self.rest_action if action is None else action)
        self._pos_lag.reset(self._stack_positions(self._targets))
        self._rot_lag.reset(np.stack([self._targets.side(_SIDE_NAME[s]).wrist_rot for s in SIDES]))

    def set_action(self, action: np.ndarray) -> None:
        """Set the human arm poses (26,) that the arms follow from now on (retargeted once, here)."""
        self._targets = self.retargeter.map(action)

    # ------------------------------------------------------------------ walking commands
    def walk_to(self, x: float, y: float, yaw: float) -> None:
        """Walk to a pose relative to the current mid-foot pose [m, m, rad]."""
        self._require_reset().walk_to(x, y, yaw, self._t)

    def set_velocity(self, vx: float, vy: float, wz: float) -> None:
        """Velocity walking mode [m/s, m/s, rad/s]."""
        self._require_reset().set_velocity(vx, vy, wz, self._t)

    def stop(self) -> None:
        """Stop walking after the queued steps."""
        self._require_reset().stop(self._t)

    @property
    def is_walking(self) -> bool:
        """Whether footsteps are queued or in progress."""
        return self.walking is not None and self.walking.is_walking

    # ------------------------------------------------------------------ the tick
    def tick(self, data: mujoco.MjData) -> np.ndarray:
        """One control tick: returns the (nu,) actuator position targets."""
        walking = self._require_reset()
        dt = self.params.dt
        m = self.sim_model
        base = data.qpos[self._base_qadr : self._base_qadr + 7].copy()
        R_pel = data.xmat[self._pelvis].reshape(3, 3)

        # Arm targets: lag, then admittance (in the pelvis frame, like the targets).
        tg = self._targets
        pos = self._pos_lag.update(self._stack_positions(tg), dt)
        rots = self._rot_lag.update(np.stack([tg.side(_SIDE_NAME[s]).wrist_rot for s in SIDES]), dt)
        if self.skin is not None and self.params.admittance.enabled and self._t >= self._next_admittance:
            self._next_admittance = self._t + self.params.admittance_period
            wrenches = {
                p: (w.force, w.normal, w.point)
                for p, w in self.skin.patch_wrenches(data).items()
                if w.pressure > 0
            }
            points = {f"{s}_{k}": data.site(f"{s}_{k}").xpos for s in SIDES for k in ("elbow", "wrist")}
            self._shifts = self.admittance.update(wrenches, self.params.admittance_period, points, R_pel.T)
        elbows = {s: pos[2 * i] + self._shifts[f"{s}_elbow"] for i, s in enumerate(SIDES)}
        wrists = {s: pos[2 * i + 1] + self._shifts[f"{s}_wrist"] for i, s in enumerate(SIDES)}

        # Walking: measured CoM state and ankle wrenches -> CoM and sole targets.
        mujoco.mj_subtreeVel(m, data)
        com = data.subtree_com[self._pelvis].copy()
        com_vel = data.subtree_linvel[self._pelvis].copy()
        wrench = {_SIDE_NAME[s]: self._foot_wrench(data, s) for s in SIDES}
        wt = walking.update(self._t, com, com_vel, wrench, dt)
        feet = {}
        for s in SIDES:
            pos, R = wt.feet[_SIDE_NAME[s]]
            feet[s] = np.eye(4)
            feet[s][:3, :3], feet[s][:3, 3] = R, pos
        heading = feet["l"][:2, 0] + feet["r"][:2, 0]

        targets = IKTargets(
            com=wt.com,
            feet=feet,
            pelvis_yaw=float(np.arctan2(heading[1], heading[0])),
            elbows=elbows,
            wrists=wrists,
            wrist_rotations={s: rots[i] @ WRIST_FRAME_OFFSET for i, s in enumerate(SIDES)},
            grippers={s: float(tg.side(_SIDE_NAME[s]).gripper_opening) for s in SIDES},
        )
        self.ik.solve(base, targets, dt)
        self._t += dt
        self.diagnostics = {"t": self._t, **wt.diagnostics, "com_meas": com, "com_target": wt.com}
        self.diagnostics["phase"] = wt.phase
        return self.ik.q[self._act_ik_qadr]

    def arm_targets(self) -> ArmTargets:
        """The current (lagged, admittance-shifted) arm targets, pelvis frame."""
        pos = self._pos_lag.value
        rots = self._rot_lag.value
        sides = {}
        for i, s in enumerate(SIDES):
            src = self._targets.side(_SIDE_NAME[s])
            sides[_SIDE_NAME[s]] = ArmTarget(
                elbow=pos[2 * i] + self._shifts[f"{s}_elbow"],
                wrist=pos[2 * i + 1] + self._shifts[f"{s}_wrist"],
                wrist_rot=rots[i],
                gripper_opening=src.gripper_opening,
            )
        return ArmTargets(**sides)

    # ------------------------------------------------------------------ helpers
    def _require_reset(self) -> WalkingController:
        if self.walking is None:
            raise TactError("WholeBodyController.reset(data) must be called before ticking or walking")
        return self.walking

    @staticmethod
    def _stack_positions(tg: ArmTargets) -> np.ndarray:
        return np.stack([tg.left.elbow, tg.left.wrist, tg.right.elbow, tg.right.wrist]).astype(float)

    def _foot_wrench(self, data: mujoco.MjData, s: str) -> np.ndarray:
        """Ground reaction wrench on the foot at the sole, sole frame (6,) [N, N m].

        MuJoCo's force/torque sensors give the interaction between the foot and its parent (site frame); the
        ground reaction is its opposite (foot mass neglected), moved from the ankle to the sole.
        """
        fadr, tadr, ft_site, sole_site = self._ft[s]
        f = -data.sensordata[fadr : fadr + 3]
        tau = -data.sensordata[tadr : tadr + 3]
        R_ft = data.site_xmat[ft_site].reshape(3, 3)
        R_sole = data.site_xmat[sole_site].reshape(3, 3)
        f_w, tau_w = R_ft @ f, R_ft @ tau
        r = data.site_xpos[ft_site] - data.site_xpos[sole_site]
        tau_sole_w = tau_w + np.array(
            [r[1] * f_w[2] - r[2] * f_w[1], r[2] * f_w[0] - r[0] * f_w[2], r[0] * f_w[1] - r[1] * f_w[0]]
        )
        return np.concatenate([R_sole.T @ f_w, R_sole.T @ tau_sole_w])
