"""The whole-body controller: the lower layer of the paper (Fig. 3), one object run every 2 ms tick.

Per tick, in order: (1) retargeted arm targets (the latest action, mapped once when it arrives and bounded
into each arm's workspace) pass through the first-order lag (tau 0.16 s) and the rate limiter
(:mod:`~lerobot_tact.controllers.target_limiter`: a real arm's speeds, never through the torso); (2) the
tactile admittance shifts the wrist/forearm targets along the skin normal; (3) the walking controller
(footsteps -> ZMP reference -> preview control -> DCM feedback -> foot damping) gives the CoM and sole targets
from the measured CoM and ankle wrenches, the CoM target held inside the support; (4) the whole-body IK (the
fast IK by default, or mink's, ``ik_backend``) turns all targets into joint angles, which go to the PD
position actuators.

The controller knows nothing of the env: it reads an ``MjData`` of a model that contains the robot (with the
names in ``lerobot_tact.envs.names``) and returns the actuator targets.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from lerobot_tact.envs import names
from lerobot_tact.envs.names import SIDE_NAMES as _SIDE_NAME
from lerobot_tact.envs.names import SIDES
from lerobot_tact.errors import TactError

from .admittance import AdmittanceParams, TactileAdmittance
from .contact_guard import ArmContactGuard, ContactGuardParams
from .fast_ik import FastWholeBodyIK
from .ik_tasks import IKBackend
from .lag_filter import FirstOrderLag, RotationLag
from .retargeting import ArmModel, ArmTarget, ArmTargets, Calibration, Retargeter
from .target_limiter import TargetLimiter, TargetLimitParams, Workspace, torso_volume
from .walking_controller import WalkingController, WalkingControllerParams
from .whole_body_ik import BASE_MODES, IKParams, IKTargets, WholeBodyIK

IK_BACKENDS: dict[str, type[IKBackend]] = {"fast": FastWholeBodyIK, "mink": WholeBodyIK}
"""``WholeBodyControllerParams.ik_backend`` -> IK class (both solve the QP of ``ik_tasks.FRAME_TASKS``)."""

WALKING_MEASURED_COM_TAU = 0.2
"""``measured_com_tau`` [s] of the default walking parameters in the walking mode (``"integrated"`` base)."""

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
        limits: workspace bounds and speed limits of the arm targets, for every action source
            (``enabled=False`` passes the retargeted targets unchanged).
        com_support_margin: the IK's CoM target is kept this far inside the support region [m]: the box,
            in the heading of the feet, around both soles' rectangles (the sole geoms), shrunk by this margin.
            The walking layer plans the CoM over the feet, but with the CoM target restarted from the measured
            CoM every tick (``measured_com_tau`` 0), a disturbance it cannot undo with the ankles (both arms
            flung back at full speed) carried the target, and the robot, off its heels. With the target held
            inside, the IK moves the CoM back over the feet with the hips and waist.
        admittance_period: how often the admittance reads the skin wrenches [s] (the e-skin samples at
            ~50 Hz).
        ik: IK task weights.
        walking: walking controller parameters (default: BWC's, robot mass from the model,
            measured_com_tau 0).
        mirror: left-right inversion in the retargeting (the paper used it).
        ik_backend: ``"fast"`` (:class:`~lerobot_tact.controllers.fast_ik.FastWholeBodyIK`, the same QP as
            mink's, assembled from MuJoCo Jacobians, ~3x faster; tested equal to mink to 1e-12) or ``"mink"``
            (:class:`~lerobot_tact.controllers.whole_body_ik.WholeBodyIK`, mink's tasks and limits).
        base_mode: ``"measured"`` (default, what standing, reaching and the recorded data use): the IK is
            re-seeded with the simulated pelvis every tick. ``"integrated"`` (the walking mode, opt-in): the
            IK integrates its own floating base (BWC's control robot), and the measured CoM state is expressed
            in the IK's frame through the support feet (the real support-weighted mid-sole pose is mapped
            onto the IK's, as mc_rtc's kinematic anchor frame), so that foot slip and leg compliance do not
            accumulate into a drift between the plan and the measurement. See
            :data:`~lerobot_tact.controllers.whole_body_ik.BASE_MODES`.
        leg_feedforward: add the quasi-static leg joint torques to the leg position targets (opt-in, for
            walking): ``ctrl = q_ik + tau / kp`` on the hip, knee and ankle actuators with
            ``tau = qfrc_bias - J_sole^T w_cmd`` (gravity/Coriolis of the measured state minus the walking
            layer's commanded sole wrenches through the sole Jacobians), so that the PD actuators do not sag
            under load (without it the support leg sagged, the swing foot landed ~6 cm short and early, and
            the support foot slid 3-4 cm per step).
        contact_guard: the arm contact guard (:mod:`~lerobot_tact.controllers.contact_guard`): an arm
            whose push on the environment would take the feet's balance (the contact-force ZMP out of the
            support, or the feet unloaded) stops pressing and retreats.
        com_dcm_gain: the CoM (hip) strategy of the measured-base mode [-]: the IK's CoM target is moved
            against the DCM error (measured minus planned DCM) beyond ``com_dcm_deadband``, by this share
            of it. Why: with the CoM target restarted from the measured CoM every tick
            (``measured_com_tau`` 0), only the ankles (foot damping) act on a DCM error, and in double
            support they moved the measured ZMP only about 5 cm from the feet's centre line (on v7; that
            was the wrench distribution's limit, lifted in v8: ``FootDamping.distribute``). A disturbance
            that carried the DCM further (an arm's impact on the box, a flung arm) then carried the robot
            off its feet at 0.1-0.3 m/s with the DCM feedback asking for a ZMP far outside the soles: the
            position-controlled joints produce a ground reaction only when the IK's target asks them to
            move. Moving the CoM target back over the feet is the hip strategy of push recovery, which
            comes after the ankle strategy for larger disturbances (Stephens, "Humanoid push recovery",
            Humanoids 2007). 0 switches it off. Measured on ``benchmarks/bench_safety.py``'s lift task
            (5 seeds x 20 s of uniform, bang-bang and random-walk actions, with the contact guard): 0: 3
            falls of 15 (6 on v6, without the guard); 0.3: 2 with the 2 cm dead band, 1 without; 1.0
            without: 1 in the first 5.
        com_dcm_deadband: the DCM error the ankles alone hold [m], above normal operation: in 11 scripted
            episodes of the reorientation and the lift the DCM error stayed below 1.2 cm; in the lift
            study's 27 demonstrations it passed 2 cm in 4, by up to 0.7 cm while lifting (v6).
    """

    dt: float = 0.002
    lag_tau: float = 0.16
    admittance: AdmittanceParams = dataclasses.field(default_factory=AdmittanceParams)
    limits: TargetLimitParams = dataclasses.field(default_factory=TargetLimitParams)
    com_support_margin: float = 0.04
    admittance_period: float = 0.02
    ik: IKParams = dataclasses.field(default_factory=IKParams)
    walking: WalkingControllerParams | None = None
    mirror: bool = True
    ik_backend: str = "fast"
    base_mode: str = "measured"
    leg_feedforward: bool = False
    contact_guard: ContactGuardParams = dataclasses.field(default_factory=ContactGuardParams)
    com_dcm_gain: float = 0.3
    com_dcm_deadband: float = 0.02

    def __post_init__(self):
        if self.ik_backend not in IK_BACKENDS:
            raise TactError(f"ik_backend must be one of {sorted(IK_BACKENDS)}, got {self.ik_backend!r}")
        if self.base_mode not in BASE_MODES:
            raise TactError(
                f"base_mode must be one of {BASE_MODES} ('integrated' is the walking mode), "
                f"got {self.base_mode!r}"
            )
        if self.dt <= 0:
            raise TactError(f"dt must be > 0 [s], got {self.dt}")
        if not (np.isfinite(self.com_support_margin) and self.com_support_margin >= 0):
            raise TactError(
                f"com_support_margin = {self.com_support_margin!r} [m]; valid: a finite number >= 0"
            )
        if self.admittance_period < self.dt:
            raise TactError(f"admittance_period {self.admittance_period} [s] must be >= dt {self.dt}")
        for name in ("com_dcm_gain", "com_dcm_deadband"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise TactError(f"{name} = {v!r}; valid: a finite number >= 0")
        if not isinstance(self.contact_guard, ContactGuardParams):
            raise TactError(f"contact_guard = {self.contact_guard!r}; valid: a ContactGuardParams")


def _posed(model: mujoco.MjModel, q: np.ndarray):
    """Model data at configuration ``q`` (kinematics only), its pelvis and the pelvis rotation matrix."""
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    pel = data.body(names.BASE_BODY)
    return data, pel, pel.xmat.reshape(3, 3)


def robot_arm_models(model: mujoco.MjModel, q_stand: np.ndarray) -> dict[str, ArmModel]:
    """Robot shoulder centres (pelvis frame) and segment lengths, read off the model at ``q_stand``."""
    data, pel, R = _posed(model, q_stand)
    arms = {}
    for s in SIDES:
        shoulder = R.T @ (data.body(names.SHOULDER_BODIES[s]).xpos - pel.xpos)
        elbow = data.site(names.ELBOW_SITES[s]).xpos
        wrist = data.site(names.WRIST_SITES[s]).xpos
        upper = float(np.linalg.norm(elbow - data.body(names.SHOULDER_BODIES[s]).xpos))
        fore = float(np.linalg.norm(wrist - elbow))
        arms[_SIDE_NAME[s]] = ArmModel(shoulder=tuple(shoulder), upper_arm_length=upper, forearm_length=fore)
    return arms


def arm_workspaces(
    model: mujoco.MjModel,
    q_stand: np.ndarray,
    arms: dict[str, ArmModel],
    margin: float,
    waist_pitch_range: tuple[float, float],
    slack: float = 0.0,
) -> list[Workspace]:
    """The workspaces of the l_elbow, l_wrist, r_elbow, r_wrist targets (pelvis frame).

    Each is the set of points within its reach plus ``slack`` (elbow: the upper arm; wrist: upper arm plus
    forearm) of the shoulder centre as the waist pitches over ``waist_pitch_range`` [rad] (the segment
    between the shoulder at the two ends), minus the torso box of the model at ``q_stand`` inflated by
    ``margin``.
    """
    box_centre, box_half = torso_volume(model, q_stand, margin)
    shoulders = []
    for pitch in waist_pitch_range:
        q = q_stand.copy()
        q[model.jnt_qposadr[model.joint(names.WAIST_PITCH_JOINT).id]] = pitch
        data, pel, R = _posed(model, q)
        shoulders.append({s: R.T @ (data.body(names.SHOULDER_BODIES[s]).xpos - pel.xpos) for s in SIDES})
    out = []
    for s in SIDES:
        arm = arms[_SIDE_NAME[s]]
        for reach in (arm.upper_arm_length, arm.upper_arm_length + arm.forearm_length):
            out.append(Workspace(shoulders[0][s], shoulders[1][s], reach + slack, box_centre, box_half))
    return out


def stand_arm_targets(model: mujoco.MjModel, q_stand: np.ndarray) -> ArmTargets:
    """The arm targets (pelvis frame) of the ``stand`` keyframe: the pose the rest action holds."""
    data, pel, R = _posed(model, q_stand)
    sides = {}
    for s in SIDES:
        sides[_SIDE_NAME[s]] = ArmTarget(
            elbow=R.T @ (data.site(names.ELBOW_SITES[s]).xpos - pel.xpos),
            wrist=R.T @ (data.site(names.WRIST_SITES[s]).xpos - pel.xpos),
            wrist_rot=R.T @ data.site(names.WRIST_SITES[s]).xmat.reshape(3, 3) @ WRIST_FRAME_OFFSET.T,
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
        ik_kwargs = {} if self.params.base_mode == "measured" else {"base_mode": self.params.base_mode}
        self.ik: IKBackend = IK_BACKENDS[self.params.ik_backend](
            ik_model,
            self.q_stand,
            self.params.ik,
            gripper_joints=dict(names.GRIPPER_JOINT),
            **ik_kwargs,
        )
        self.admittance = TactileAdmittance(self.params.admittance)
        self.guard = (
            ArmContactGuard(sim_model, self.params.contact_guard, float(ik_model.body_subtreemass[1]))
            if self.params.contact_guard.enabled
            else None
        )
        self._guard_sites = [
            (sim_model.site(names.ELBOW_SITES[s]).id, sim_model.site(names.WRIST_SITES[s]).id) for s in SIDES
        ]
        self._sole_sites = [sim_model.site(names.SOLE_SITES[s]).id for s in SIDES]
        self.limiter = TargetLimiter(
            arm_workspaces(
                ik_model,
                self.q_stand,
                self.robot_arms,
                self.params.limits.torso_margin,
                self.params.ik.waist_pitch_range,
                self.params.limits.reach_slack,
            ),
            self.params.limits,
        )
        self._pos_lag = FirstOrderLag(self.params.lag_tau)
        self._rot_lag = RotationLag(self.params.lag_tau)
        # Actuator i drives sim joint j; map it to the IK model's qpos address of the same joint.
        self._act_ik_qadr = np.array(
            [
                ik_model.jnt_qposadr[ik_model.joint(sim_model.joint(sim_model.actuator_trnid[a, 0]).name).id]
                for a in range(sim_model.nu)
            ]
        )
        self._base_qadr = sim_model.jnt_qposadr[sim_model.joint(names.BASE_JOINT).id]
        if self.params.leg_feedforward:
            legs = [a for a in range(sim_model.nu) if sim_model.actuator(a).name in names.LEG_JOINTS]
            for a in legs:
                if (
                    sim_model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT
                    or sim_model.actuator_gainprm[a, 0] <= 0
                ):
                    raise TactError(
                        f"leg_feedforward needs joint position actuators, {sim_model.actuator(a).name}"
                    )
            self._ff_act = np.array(legs, dtype=int)
            self._ff_dof = sim_model.jnt_dofadr[sim_model.actuator_trnid[legs, 0]]
            self._ff_inv_kp = 1.0 / (sim_model.actuator_gainprm[legs, 0] * sim_model.actuator_gear[legs, 0])
            self._ff_jac = np.zeros((3, sim_model.nv)), np.zeros((3, sim_model.nv))
            self._ff_bias = np.zeros(sim_model.nv)
        self._pelvis = sim_model.body(names.BASE_BODY).id
        sole_geom = ik_model.geom(names.SOLE_GEOMS[SIDES[0]])
        h = ik_model.geom_size[sole_geom.id][:2]  # sole rectangle half sizes [m]
        self._sole_corners = np.array([[sx * h[0], sy * h[1]] for sx in (-1, 1) for sy in (-1, 1)])
        self._ft = {
            s: (
                sim_model.sensor(names.ANKLE_FORCE_SENSORS[s]).adr[0],
                sim_model.sensor(names.ANKLE_TORQUE_SENSORS[s]).adr[0],
                sim_model.site(names.ANKLE_FT_SITES[s]).id,
                sim_model.site(names.SOLE_SITES[s]).id,
            )
            for s in SIDES
        }
        self.walking: WalkingController | None = None
        self._anchor_drift = np.zeros(2)
        self._drift_at_walk: np.ndarray | None = None
        self._drift_corrected = np.zeros(2)
        self._shifts = {name: np.zeros(3) for name in names.ARM_TARGET_SITES}
        self._targets: ArmTargets | None = None
        self._t = 0.0
        self._next_admittance = 0.0
        self._next_guard = 0.0
        self._restore = self.params.com_dcm_gain > 0 and self.params.base_mode == "measured"
        self._last_tick: tuple | None = None

    # ------------------------------------------------------------------ setup
    def reset(self, data: mujoco.MjData, action: np.ndarray | None = None) -> None:
        """Start balancing from the current simulated state (robot standing) with arms at ``action``."""
        self._t = 0.0
        self._next_admittance = 0.0
        self._next_guard = 0.0
        if self.guard is not None:
            self.guard.reset()
        q = self.q_stand.copy()
        q[:7] = data.qpos[self._base_qadr : self._base_qadr + 7]
        self.ik.reset(q)
        ik_data = mujoco.MjData(self.ik_model)
        ik_data.qpos[:] = q
        mujoco.mj_kinematics(self.ik_model, ik_data)
        mujoco.mj_comPos(self.ik_model, ik_data)
        feet = {}
        for s in SIDES:
            sole = ik_data.site(names.SOLE_SITES[s])
            R = sole.xmat.reshape(3, 3)
            feet[_SIDE_NAME[s]] = (sole.xpos.copy(), float(np.arctan2(R[1, 0], R[0, 0])))
        com = ik_data.subtree_com[1].copy()
        wp = self.params.walking
        if wp is None:
            # measured_com_tau = 0: the CoM target restarts from the measured state every tick. With a lag on
            # the measurement the DCM correction and the stiff position-controlled CoM fought each other and
            # the robot fell backwards as soon as the arms reached forward (measured: fall at 1.5 s vs.
            # stable).
            # The walking mode (integrated base) pulls the commanded CoM towards the (anchored) measurement
            # with 0.2 s instead: with 0 the position-controlled robot barely followed the steps' CoM motion.
            tau = 0.0 if self.params.base_mode == "measured" else WALKING_MEASURED_COM_TAU
            wp = WalkingControllerParams(mass=float(self.ik_model.body_subtreemass[1]), measured_com_tau=tau)
        self.walking = WalkingController(
            wp, com[2] - min(f[0][2] for f in feet.values()), feet, self.params.dt, com_pos=com
        )
        self.admittance.reset()
        self._shifts = {k: np.zeros(3) for k in self._shifts}
        self.set_action(self.rest_action if action is None else action)
        self._pos_lag.reset(self._target_positions)
        self._rot_lag.reset(self._target_rotations)
        self.limiter.reset(self._target_positions, self._target_rotations)

    def set_action(self, action: np.ndarray) -> None:
        """Set the human arm poses (26,) the arms follow from now on (retargeted and bounded once, here)."""
        tg = self._targets = self.retargeter.map(action)
        # What the lags track, stacked here once rather than on each of the step's 50 ticks.
        arm_points = [tg.left.elbow, tg.left.wrist, tg.right.elbow, tg.right.wrist]
        self._target_positions = self.limiter.bound(np.stack(arm_points, dtype=float))
        self._target_rotations = np.stack([tg.side(_SIDE_NAME[s]).wrist_rot for s in SIDES])
        self._pos_lag.set_target(self._target_positions)
        self._rot_lag.set_target(self._target_rotations)
        self._grippers = {s: float(tg.side(_SIDE_NAME[s]).gripper_opening) for s in SIDES}

    # ------------------------------------------------------------------ walking commands
    def walk_to(self, x: float, y: float, yaw: float) -> None:
        """Walk to a pose relative to the current mid-foot pose [m, m, rad]."""
        self._require_reset().walk_to(x, y, yaw, self._t)
        self._drift_at_walk = None  # integrated base: set on the next tick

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

        # Arm targets: lag, rate limit, then admittance (in the pelvis frame, like the targets).
        pos, rots = self.limiter.step(self._pos_lag.advance(dt), self._rot_lag.advance(dt), dt)
        if self.skin is not None and self.params.admittance.enabled and self._t >= self._next_admittance:
            self._next_admittance = self._t + self.params.admittance_period
            wrenches = {
                p: (w.force, w.normal, w.point)
                for p, w in self.skin.patch_wrenches(data).items()
                if w.pressure > 0
            }
            points = {site: data.site(site).xpos for site in names.ARM_TARGET_SITES}
            self._shifts = self.admittance.update(wrenches, self.params.admittance_period, points, R_pel.T)
        elbows = {s: pos[2 * i] + self._shifts[names.ELBOW_SITES[s]] for i, s in enumerate(SIDES)}
        wrists = {s: pos[2 * i + 1] + self._shifts[names.WRIST_SITES[s]] for i, s in enumerate(SIDES)}

        # Walking: measured CoM state and ankle wrenches -> CoM and sole targets.
        mujoco.mj_subtreeVel(m, data)
        com = data.subtree_com[self._pelvis].copy()
        com_vel = data.subtree_linvel[self._pelvis].copy()
        integrated = self.params.base_mode == "integrated"
        if integrated:
            com, com_vel = self._anchor(data, walking, com, com_vel)
        wrench = {_SIDE_NAME[s]: self._foot_wrench(data, s) for s in SIDES}
        n_steps = walking.planner.queue_length
        wt = walking.update(self._t, com, com_vel, wrench, dt)
        if integrated:
            self._reaim(walking, n_steps)
        feet = {}
        for s in SIDES:
            pos, R = wt.feet[_SIDE_NAME[s]]
            feet[s] = np.eye(4)
            feet[s][:3, :3], feet[s][:3, 3] = R, pos
        heading = feet["l"][:2, 0] + feet["r"][:2, 0]
        if self.guard is not None:
            elbows, wrists = self._guard_arms(data, elbows, wrists, R_pel)

        targets = IKTargets(
            com=self._supported(
                self._restored(wt.com, com, com_vel, walking) if self._restore else wt.com, feet, heading
            ),
            feet=feet,
            pelvis_yaw=float(np.arctan2(heading[1], heading[0])),
            elbows=elbows,
            wrists=wrists,
            wrist_rotations={s: rots[i] @ WRIST_FRAME_OFFSET for i, s in enumerate(SIDES)},
            grippers=self._grippers,
        )
        self.ik.solve(None if integrated else base, targets, dt)
        self._t += dt
        self._last_tick = (self._t, wt, com)
        ctrl = self.ik.q[self._act_ik_qadr]
        if self.params.leg_feedforward:
            ctrl[self._ff_act] += self._leg_torques(data, wt.wrench_cmd) * self._ff_inv_kp
        return ctrl

    @property
    def diagnostics(self) -> dict:
        """What the last tick computed, for plots; empty before the first tick.

        Keys: ``t``, the walking layer's diagnostics (ZMP, DCM, CoM, feet, wrenches: ``WalkingTargets``),
        ``com_meas`` and ``com_target``. Built when read: the walking layer's dict costs ~8 us, which a
        500 Hz loop should not pay on every tick.
        """
        if self._last_tick is None:
            return {}
        t, wt, com = self._last_tick
        return {"t": t, **wt.diagnostics, "com_meas": com, "com_target": wt.com, "phase": wt.phase}

    @property
    def arm_guard_active(self) -> bool:
        """Whether the arm contact guard is holding back or retreating an arm target now."""
        return self.guard is not None and self.guard.active

    @property
    def admittance_shifts(self) -> dict[str, np.ndarray]:
        """Current tactile-admittance shifts of the elbow/wrist targets (pelvis frame) [m], copies."""
        return {k: v.copy() for k, v in self._shifts.items()}

    def arm_targets(self) -> ArmTargets:
        """The current (lagged, rate-limited, admittance-shifted) arm targets, pelvis frame."""
        pos = self.limiter.positions
        rots = self.limiter.rotations
        sides = {}
        for i, s in enumerate(SIDES):
            src = self._targets.side(_SIDE_NAME[s])
            sides[_SIDE_NAME[s]] = ArmTarget(
                elbow=pos[2 * i] + self._shifts[names.ELBOW_SITES[s]],
                wrist=pos[2 * i + 1] + self._shifts[names.WRIST_SITES[s]],
                wrist_rot=rots[i],
                gripper_opening=src.gripper_opening,
            )
        return ArmTargets(**sides)

    # ------------------------------------------------------------------ helpers
    def _support_box(self, feet: dict[str, np.ndarray], heading: np.ndarray):
        """The support box: ``(R, lo, hi)``, the heading frame's rotation to world (2, 2) and the corners.

        ``lo`` and ``hi`` (2,) are the corners of the box around both soles' rectangles, heading frame [m].
        """
        n = float(np.hypot(heading[0], heading[1]))
        c, s_ = (heading / n) if n > 0 else (1.0, 0.0)
        R = np.array([[c, -s_], [s_, c]])  # heading frame -> world (horizontal)
        corners = self._sole_corners  # (4, 2) in the sole frame [m]
        pts = np.concatenate([feet[s][:2, 3] + corners @ feet[s][:2, :2].T for s in SIDES]) @ R
        return R, pts.min(axis=0), pts.max(axis=0)

    def _guard_arms(self, data: mujoco.MjData, elbows: dict, wrists: dict, R_pel: np.ndarray):
        """The arm targets after the contact guard (sampled every ``guard.params.period``).

        The guard's support is where the soles are in the simulation, not the walking layer's plan: the
        balance it protects is the real robot's.
        """
        guard = self.guard
        if self._t >= self._next_guard:
            self._next_guard = self._t + guard.params.period
            soles = {}
            for s, sid in zip(SIDES, self._sole_sites, strict=True):
                soles[s] = np.eye(4)
                soles[s][:3, :3] = data.site_xmat[sid].reshape(3, 3)
                soles[s][:3, 3] = data.site_xpos[sid]
            heading = soles["l"][:2, 0] + soles["r"][:2, 0]
            ground_z = 0.5 * float(soles["l"][2, 3] + soles["r"][2, 3])
            com = data.subtree_com[self._pelvis]
            guard.update(
                self.sim_model, data, self._t, com, self._support_box(soles, heading), ground_z, R_pel
            )
        if not guard.active:
            return elbows, wrists
        pelvis = data.xpos[self._pelvis]
        elbows, wrists = dict(elbows), dict(wrists)
        for i, s in enumerate(SIDES):
            e_id, w_id = self._guard_sites[i]
            elbows[s] = guard.apply(i, elbows[s], R_pel.T @ (data.site_xpos[e_id] - pelvis), self._t)
            wrists[s] = guard.apply(i, wrists[s], R_pel.T @ (data.site_xpos[w_id] - pelvis), self._t)
        return elbows, wrists

    def _restored(self, com_cmd, com_meas, com_vel, walking: WalkingController) -> np.ndarray:
        """The CoM command moved against the DCM error beyond ``com_dcm_deadband`` (measured-base mode)."""
        (px, py), (vx, vy), _ = walking.preview.state_floats
        w = walking.omega
        ex = com_meas[0] + com_vel[0] / w - px - vx / w
        ey = com_meas[1] + com_vel[1] / w - py - vy / w
        norm = math.hypot(ex, ey)
        band = self.params.com_dcm_deadband
        if norm <= band:
            return com_cmd
        k = self.params.com_dcm_gain * (1.0 - band / norm)
        out = com_cmd.copy()
        out[0] -= k * ex
        out[1] -= k * ey
        return out

    def _supported(self, com: np.ndarray, feet: dict[str, np.ndarray], heading: np.ndarray) -> np.ndarray:
        """``com`` with its horizontal position clamped into the support box (``com_support_margin``)."""
        R, lo, hi = self._support_box(feet, heading)
        m = self.params.com_support_margin
        lo, hi = lo + m, hi - m
        local = R.T @ com[:2]
        clamped = np.clip(local, np.minimum(lo, (lo + hi) / 2), np.maximum(hi, (lo + hi) / 2))
        if np.array_equal(clamped, local):
            return com
        out = com.copy()
        out[:2] = R @ clamped
        return out

    def _leg_torques(self, data: mujoco.MjData, wrench_cmd: dict) -> np.ndarray:
        """Quasi-static leg joint torques ``qfrc_bias - sum J_sole^T w_cmd`` at the measured state.

        The wrenches are the *commanded* ones (the walking layer's distribution): with the measured ones, a
        foot that happened to carry more got more torque to carry still more (positive feedback in double
        support: the robot rocked from foot to foot and fell after 13.6 s of standing).
        """
        m = self.sim_model
        tau = self._ff_bias
        mujoco.mj_rne(m, data, 0, tau)  # gravity + Coriolis (qacc = 0) of the current state
        jacp, jacr = self._ff_jac
        for s in SIDES:
            _, _, _, sole = self._ft[s]
            w = wrench_cmd[_SIDE_NAME[s]]
            R = data.site_xmat[sole].reshape(3, 3)
            mujoco.mj_jacSite(m, data, jacp, jacr, sole)
            tau -= jacp.T @ (R @ w[:3]) + jacr.T @ (R @ w[3:])
        return tau[self._ff_dof]

    def _reaim(self, walking: WalkingController, n_steps_before: int) -> None:
        """Walking mode: after each footstep, re-aim the steps not yet lifted off.

        They are shifted by minus the drift of the real feet from the IK's since the walk started (walking
        backwards, the real swing foot landed ~2 cm beyond the IK's at every step: 27 cm over 2 m), so that
        the walk ends where commanded in the world.
        """
        if self._drift_at_walk is None:
            self._drift_at_walk = self._anchor_drift.copy()
            self._drift_corrected = np.zeros(2)
        if walking.planner.queue_length < n_steps_before:
            want = -(self._anchor_drift - self._drift_at_walk)
            walking.planner.shift_pending(want - self._drift_corrected, self._t)
            self._drift_corrected = want

    def _anchor(self, data, walking, com, com_vel):
        """Measured CoM state in the IK's frame: the real support-weighted mid-sole pose onto the IK's."""
        wl = walking.planner.support_weights(self._t)["left"]
        ik_soles = self.ik.sole_poses()
        poses = []
        for src in ("real", "ik"):
            p, yaws = np.zeros(3), []
            for s, w in (("l", wl), ("r", 1.0 - wl)):
                if src == "real":
                    sid = self._ft[s][3]
                    pos, R = data.site_xpos[sid], data.site_xmat[sid].reshape(3, 3)
                else:
                    pos, R = ik_soles[s]
                p += w * pos
                yaws.append(float(np.arctan2(R[1, 0], R[0, 0])))
            d_yaw = (yaws[0] - yaws[1] + np.pi) % (2 * np.pi) - np.pi
            poses.append((p, yaws[1] + wl * d_yaw))
        (p_real, yaw_real), (p_ik, yaw_ik) = poses
        a = yaw_ik - yaw_real
        c, s_ = np.cos(a), np.sin(a)
        Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        self._anchor_drift = p_real[:2] - p_ik[:2]  # where the real feet are, relative to the IK's [m]
        return Rz @ (com - p_real) + p_ik, Rz @ com_vel

    def _require_reset(self) -> WalkingController:
        if self.walking is None:
            raise TactError("WholeBodyController.reset(data) must be called before ticking or walking")
        return self.walking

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
