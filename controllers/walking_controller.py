"""Walking layer of the whole-body controller: footsteps -> preview control -> DCM feedback -> foot damping.

One :meth:`WalkingController.update` per control tick ``dt`` at time ``t`` does, in order:

1. ``planner.advance(t)``; the reference ZMP ``z_ref`` on ``t, t + dt, ..., t + N dt`` (a cached slice).
2. The plan at ``t``: the preview controller's cart-table state (open loop, as BWC's
   ``useActualStateForMpc: false``) gives ``c_plan``, ``c_plan'``, ``z_plan = c_plan - (h / g) c_plan''`` and
   ``xi_plan = c_plan + c_plan' / omega``.
3. DCM feedback: ``z_ctrl = z_plan + k_zv (z_ref(t + dt) - z_ref(t)) / dt + k_xi (xi_meas - xi_plan)`` with
   ``xi_meas`` from the measured CoM position and velocity (x, y).
4. The preview controller advances the plan to ``t + dt`` with the window ``z_ref(t + dt .. t + N dt)``.
5. CoM target for the IK: the planned CoM corrected by the DCM feedback. The commanded CoM is the plan plus a
   deviation ``delta = (c_cmd - c_plan, c_cmd' - c_plan')`` that is flowed one tick through the exact LIPM
   with the ZMP deviation ``z_ctrl - z_plan`` held
   (:func:`~lerobot_tact.controllers.preview_control.lipm_step`), so the commanded CoM moves as the LIPM does
   under ``z_ctrl``. The target is ``c_plan(t + dt) + delta`` at height ``com_height``. Undisturbed (measured
   = commanded = plan) the deviation stays zero up to the ``k_zv`` feed-forward. Optionally
   (``measured_com_tau`` finite) the deviation is first pulled towards the measured one,
   ``delta += b (delta_meas - delta)`` with ``b = dt / (measured_com_tau + dt)``.
6. Foot wrenches: ``m g`` and ``m omega^2 (c_meas - z_ctrl)`` split between the planned feet so that
   their ZMP is ``z_ctrl`` (:meth:`~lerobot_tact.controllers.foot_damping.FootDamping.distribute_wrench`, load
   shares from the planner).
7. Foot damping integrates the measured-minus-commanded wrench into sole offsets, and the feet targets are the
   planned poses at ``t + dt`` with the z offset added and ``R = Rz(yaw) exp([droll, dpitch, 0]^)``.

Choosing ``measured_com_tau`` (where the DCM correction lives), measured on pure-LIPM plants (see the tests):

- ``inf`` (default): the target is a smooth LIPM trajectory that sees the measurement only through ``z_ctrl``.
  Right for a stiff position-controlled robot whose CoM follows the target with a lag (our MuJoCo robot while
  its soles stay flat): with a 20 ms first-order lag the realised ZMP tracks the reference to ~1 mm RMS. But
  if the robot's ZMP follows ``z_ctrl`` instead (a force-controlled plant), the target drifts away from the
  real CoM (the commanded-minus-measured difference is the LIPM's unstable mode).
- ``0``: restart from the measured CoM state every tick: the target is exactly the LIPM step of the real CoM
  under ``z_ctrl`` (right for a force-controlled plant), but a lagging position-controlled robot then barely
  moves (the target leads the measurement by only one tick).
- In between, a force-controlled plant stays attached to the target only for ``tau < 1 / omega``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from lerobot_tact.controllers.dcm_feedback import DcmFeedback, DcmFeedbackParams
from lerobot_tact.controllers.foot_damping import FootDamping, FootDampingParams, check_wrenches, zmp_of
from lerobot_tact.controllers.footstep_planner import Footstep, FootstepParams, FootstepPlanner
from lerobot_tact.controllers.preview_control import PreviewController, PreviewControlParams
from lerobot_tact.envs.names import SIDE_KEYS as SIDES
from lerobot_tact.errors import TactError

__all__ = ["WalkingController", "WalkingControllerParams", "WalkingTargets"]


@dataclass(frozen=True)
class WalkingControllerParams:
    """Parameters of the walking layer (BWC defaults in the sub-parameters).

    Attributes:
        mass: Robot mass [kg] (total vertical force ``m g`` for the wrench distribution).
        footstep: Footstep timing, geometry and limits.
        dcm: DCM feedback gains.
        damping: Foot damping gains, limits and sole geometry.
        preview_horizon: Preview horizon [s].
        q_zmp: Preview ZMP error weight [1/m^2].
        r_jerk: Preview CoM jerk weight [s^6/m^2].
        gravity: Gravitational acceleration [m/s^2].
        measured_com_tau: Time constant pulling the commanded CoM state towards the measured one [s] (``inf``:
            never, the default; 0: restart from the measurement every tick; see the module docstring).
    """

    mass: float  # [kg]
    footstep: FootstepParams = field(default_factory=FootstepParams)
    dcm: DcmFeedbackParams = field(default_factory=DcmFeedbackParams)
    damping: FootDampingParams = field(default_factory=FootDampingParams)
    preview_horizon: float = 2.0  # [s]
    q_zmp: float = 1.0  # [1/m^2]
    r_jerk: float = 1e-8  # [s^6/m^2]
    gravity: float = 9.81  # [m/s^2]
    measured_com_tau: float = math.inf  # [s]

    def __post_init__(self) -> None:
        if not (isinstance(self.mass, int | float) and math.isfinite(self.mass) and self.mass > 0):
            raise TactError(f"mass={self.mass!r} is not allowed: it must be a finite number > 0 [kg]")
        for name, cls in (
            ("footstep", FootstepParams),
            ("dcm", DcmFeedbackParams),
            ("damping", FootDampingParams),
        ):
            if not isinstance(getattr(self, name), cls):
                raise TactError(f"{name}={getattr(self, name)!r} is not allowed: expected a {cls.__name__}")
        tau = self.measured_com_tau
        if not (isinstance(tau, int | float) and tau >= 0):
            raise TactError(
                f"measured_com_tau={tau!r} is not allowed: it must be a number >= 0 [s] (inf allowed)"
            )


@dataclass(slots=True)
class _TickRecord:
    """What one tick computed, as the floats and lists of the hot path (``WalkingTargets.diagnostics``)."""

    zmp_ref: tuple[float, float]
    zmp_plan: tuple[float, float]
    zmp_ctrl: tuple[float, float]
    zmp_meas: tuple[float, float] | None
    dcm_plan: tuple[float, float]
    dcm_meas: tuple[float, float]
    com_plan: tuple[float, float, float]
    phase: str
    left_weight: float
    feet_plan: dict[str, tuple[float, float, float, float]]
    damping_offsets: dict[str, list[float]]
    wrench_cmd: dict[str, list[float]]
    wrench_meas: dict[str, list[float]]


class WalkingTargets:
    """Output of one tick of the walking layer (read-only by convention).

    ``diagnostics`` is built on first access (about 8 us of array building per tick): read it only on the
    ticks that log.

    Attributes:
        com: CoM target position (3,) [m] for the IK at ``t + dt`` (z = the LIPM height).
        com_vel: CoM target velocity (3,) [m/s].
        feet: Sole targets ``{side: (pos (3,) [m], rotation (3, 3))}`` at ``t + dt``, damping offsets
            included.
        phase: Support phase at ``t``.
        diagnostics: At ``t``: ``zmp_ref``, ``zmp_plan``, ``zmp_ctrl``, ``zmp_meas`` (NaN when unloaded),
            ``dcm_plan``, ``dcm_meas`` (2,) [m]; ``com_plan`` (3,) [m]; ``phase``; ``support_weights``
            ``{side: share}``; ``feet_plan`` (planned ``{side: (pos (3,), yaw)}`` at ``t + dt``);
            ``damping_offsets`` ``{side: (dz, droll, dpitch)}``; ``wrench_cmd`` and ``wrench_meas``
            ``{side: (6,)}`` in the sole frames [N, N m].
    """

    __slots__ = ("_diagnostics", "_record", "com", "com_vel", "feet", "phase")

    def __init__(
        self, com: np.ndarray, com_vel: np.ndarray, feet: dict, phase: str, record: _TickRecord
    ) -> None:
        self.com = com
        self.com_vel = com_vel
        self.feet = feet
        self.phase = phase
        self._record = record
        self._diagnostics: dict | None = None

    @property
    def wrench_cmd(self) -> dict:
        """The commanded sole wrenches ``{side: (6,)}`` [N, N m] at ``t`` (sole frames), not copied."""
        return self._record.wrench_cmd

    @property
    def diagnostics(self) -> dict:
        """The diagnostics dict (see the class docstring), built once on first access."""
        if self._diagnostics is None:
            r = self._record
            wl, offsets, cmd, meas = r.left_weight, r.damping_offsets, r.wrench_cmd, r.wrench_meas
            self._diagnostics = {
                "zmp_ref": np.array(r.zmp_ref),
                "zmp_plan": np.array(r.zmp_plan),
                "zmp_ctrl": np.array(r.zmp_ctrl),
                "zmp_meas": np.array(r.zmp_meas) if r.zmp_meas is not None else np.full(2, np.nan),
                "dcm_plan": np.array(r.dcm_plan),
                "dcm_meas": np.array(r.dcm_meas),
                "com_plan": np.array(r.com_plan),
                "phase": r.phase,
                "support_weights": {"left": wl, "right": 1.0 - wl},
                "feet_plan": {
                    side: (np.array([x, y, z]), yaw) for side, (x, y, z, yaw) in r.feet_plan.items()
                },
                "damping_offsets": {side: np.array(offsets[side]) for side in SIDES},
                "wrench_cmd": {side: np.array(cmd[side]) for side in SIDES},
                "wrench_meas": {side: np.array(meas[side]) for side in SIDES},
            }
        return self._diagnostics


def _rotation(yaw: float, droll: float, dpitch: float) -> np.ndarray:
    """``Rz(yaw) @ exp([droll, dpitch, 0]^)`` (the damping tilt about the sole x and y axes), (3, 3)."""
    theta = math.hypot(droll, dpitch)
    if theta < 1e-12:
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    else:
        kx, ky = droll / theta, dpitch / theta
        s, c = math.sin(theta), math.cos(theta)
        v = 1.0 - c
        r00, r01, r02 = c + kx * kx * v, kx * ky * v, ky * s
        r10, r11, r12 = kx * ky * v, c + ky * ky * v, -kx * s
        r20, r21, r22 = -ky * s, kx * s, c
    cz, sz = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cz * r00 - sz * r10, cz * r01 - sz * r11, cz * r02 - sz * r12],
            [sz * r00 + cz * r10, sz * r01 + cz * r11, sz * r02 + cz * r12],
            [r20, r21, r22],
        ]
    )


class WalkingController:
    """Footstep planner, preview control, DCM feedback and foot damping composed (see the module docstring).

    Args:
        params: Walking layer parameters.
        com_height: LIPM height [m] (CoM above the ground).
        feet: Initial sole poses ``{'left': (pos, yaw), 'right': (pos, yaw)}``, pos (2,) or (3,) [m].
        dt: Control period [s]; :meth:`update` must be called once per tick with this dt.
        com_pos: Initial CoM (2,) or (3,) [m] (xy used); the feet midpoint by default.
    """

    def __init__(
        self,
        params: WalkingControllerParams,
        com_height: float,
        feet: dict,
        dt: float,
        com_pos: np.ndarray | None = None,
    ) -> None:
        if not isinstance(params, WalkingControllerParams):
            raise TactError(f"params={params!r} is not allowed: expected a WalkingControllerParams")
        self.params = params
        self.preview_params = PreviewControlParams(
            com_height=com_height,
            dt=dt,
            horizon=params.preview_horizon,
            q_zmp=params.q_zmp,
            r_jerk=params.r_jerk,
            gravity=params.gravity,
        )
        self.dt = float(dt)
        self.com_height = float(com_height)
        self.omega = math.sqrt(params.gravity / com_height)
        self.planner = FootstepPlanner(params.footstep, feet)
        self.preview = PreviewController(self.preview_params)
        self.dcm_feedback = DcmFeedback(params.dcm)
        self.damping = FootDamping(params.damping)
        self._n = self.preview.n_preview
        self._ch = math.cosh(self.omega * dt)
        self._sh = math.sinh(self.omega * dt)
        self.reset(feet, com_pos)

    def reset(self, feet: dict, com_pos: np.ndarray | None = None) -> None:
        """Stop everything and restart standing: queue cleared, plan at rest above ``com_pos``, offsets zero.

        Args:
            feet: Sole poses ``{'left': (pos, yaw), 'right': (pos, yaw)}``.
            com_pos: CoM (2,) or (3,) [m] (xy used); the feet midpoint by default.
        """
        self.planner.reset(feet)
        if com_pos is None:
            xy = self.planner.mid_pose()[0]
        else:
            arr = np.asarray(com_pos, dtype=float)
            if arr.shape not in ((2,), (3,)) or not np.all(np.isfinite(arr)):
                raise TactError(
                    f"com_pos={com_pos!r} is not allowed: expected a finite (2,) or (3,) array [m]"
                )
            xy = arr[:2]
        self.preview.reset(xy)
        self.damping.reset()
        self._delta = [[0.0, 0.0], [0.0, 0.0]]  # commanded minus planned CoM: pos [m], vel [m/s]

    # ----------------------------------------------------------------------------------------- commands
    def walk_to(self, x: float, y: float, yaw: float, t_now: float) -> tuple[Footstep, ...]:
        """Walk to a mid-pose relative to the current one (see :meth:`FootstepPlanner.walk_to`)."""
        return self.planner.walk_to(x, y, yaw, t_now)

    def set_velocity(self, vx: float, vy: float, wz: float, t_now: float) -> None:
        """Walk at a mid-pose velocity [m/s, m/s, rad/s] (see :meth:`FootstepPlanner.set_velocity`)."""
        self.planner.set_velocity(vx, vy, wz, t_now)

    def stop(self, t_now: float) -> None:
        """Stop walking with the feet side by side (see :meth:`FootstepPlanner.stop`)."""
        self.planner.stop(t_now)

    @property
    def is_walking(self) -> bool:
        """Whether footsteps are queued or velocity mode is on."""
        return self.planner.is_walking

    def set_dcm_params(self, dcm: DcmFeedbackParams) -> None:
        """Switch the DCM feedback gains from the next tick on (e.g. ``enabled=False``); all state is kept.

        Args:
            dcm: The new gains; :attr:`params` becomes a copy with them.
        """
        if not isinstance(dcm, DcmFeedbackParams):
            raise TactError(f"dcm={dcm!r} is not allowed: expected a DcmFeedbackParams")
        self.params = dataclasses.replace(self.params, dcm=dcm)
        self.dcm_feedback = DcmFeedback(dcm)

    # ------------------------------------------------------------------------------------------- update
    def update(
        self,
        t: float,
        com_meas: np.ndarray,
        com_vel_meas: np.ndarray,
        wrench_meas: dict,
        dt: float,
    ) -> WalkingTargets:
        """Run one control tick.

        Args:
            t: Current time [s] (advancing by ``dt`` per call).
            com_meas: Measured CoM position (3,) [m].
            com_vel_meas: Measured CoM velocity (3,) [m/s].
            wrench_meas: Measured foot wrenches ``{side: (6,)}`` in the sole frames (see
                :mod:`~lerobot_tact.controllers.foot_damping`) [N, N m].
            dt: Control period [s]; must equal the constructor's (the preview gains are built for it).

        Returns:
            The CoM and feet targets for the IK at ``t + dt`` and the diagnostics.
        """
        if not (isinstance(dt, int | float) and abs(dt - self.dt) <= 1e-9 * self.dt):
            raise TactError(f"dt={dt!r} is not allowed: the preview gains were built for dt={self.dt} [s]")
        cm = (
            com_meas.tolist()
            if isinstance(com_meas, np.ndarray)
            else np.asarray(com_meas, dtype=float).tolist()
        )
        cv = (
            com_vel_meas.tolist()
            if isinstance(com_vel_meas, np.ndarray)
            else np.asarray(com_vel_meas).tolist()
        )
        if len(cm) != 3 or len(cv) != 3 or not math.isfinite(float(sum(cm) + sum(cv))):
            raise TactError(
                f"com_meas={com_meas!r}, com_vel_meas={com_vel_meas!r} are not allowed: "
                "expected finite (3,) arrays"
            )
        meas = check_wrenches("wrench_meas", wrench_meas)  # validate everything before changing any state
        w, ch, sh = self.omega, self._ch, self._sh
        planner, preview = self.planner, self.preview

        planner.advance(t)
        ref = planner.zmp_reference(t, self._n + 1, dt)

        # Plan at t: the preview controller's current state (its float form: this is the hot path).
        (cpx, cpy), (vpx, vpy), (apx, apy) = preview.state_floats
        c2 = preview.zmp_acc_factor
        mx, my, _ = cm
        mvx, mvy, _ = cv
        xpx, xpy = cpx + vpx / w, cpy + vpy / w
        xmx, xmy = mx + mvx / w, my + mvy / w
        z_ref = ref[0]
        zrx, zry = z_ref.tolist()
        zrx1, zry1 = ref[1].tolist()
        dcm = self.dcm_feedback
        zpx, zpy = cpx + c2 * apx, cpy + c2 * apy
        zcx = dcm.control_zmp_step(zpx, zrx1 - zrx, dt, xmx, xpx)
        zcy = dcm.control_zmp_step(zpy, zry1 - zry, dt, xmy, xpy)

        # Plan at t + dt; commanded CoM = plan + deviation flowed through the LIPM with z_ctrl - z_plan.
        (px, py), (vx, vy), _ = preview.advance(ref[1:])
        (dpx, dpy), (dvx, dvy) = self._delta
        tau = self.params.measured_com_tau
        if tau != math.inf:
            b = dt / (tau + dt)
            dpx += b * (mx - cpx - dpx)
            dpy += b * (my - cpy - dpy)
            dvx += b * (mvx - vpx - dvx)
            dvy += b * (mvy - vpy - dvy)
        dzx, dzy = zcx - zpx, zcy - zpy
        ex, ey = dpx - dzx, dpy - dzy
        dpx, dpy = dzx + ex * ch + dvx * sh / w, dzy + ey * ch + dvy * sh / w
        dvx, dvy = ex * w * sh + dvx * ch, ey * w * sh + dvy * ch
        self._delta = [[dpx, dpy], [dvx, dvy]]
        com = np.array([px + dpx, py + dpy, self.com_height])
        com_vel = np.array([vx + dvx, vy + dvy, 0.0])

        # Foot wrenches and damping, on the planned feet at t + dt (the support feet do not move within a
        # tick and the swing foot carries no load, so this is the same split as at t).
        phase = planner.phase(t)
        wl = planner.support_weights(t)["left"]
        feet_plan = planner.foot_pose_floats(t + dt)  # {side: (x, y, z, yaw)}
        feet_xy = {side: (x, y, yaw) for side, (x, y, _, yaw) in feet_plan.items()}
        m = self.params.mass
        mw2 = m * w * w
        damping = self.damping
        cmd = damping.distribute(
            zcx, zcy, m * self.params.gravity, (mw2 * (mx - zcx), mw2 * (my - zcy)), feet_xy, wl
        )
        damping.step(phase, meas, cmd, dt)
        offsets = damping.offset_floats

        # Feet targets at t + dt.
        feet = {}
        for side in SIDES:
            x, y, z, yaw = feet_plan[side]
            dz, droll, dpitch = offsets[side]
            feet[side] = (np.array([x, y, z + dz]), _rotation(yaw, droll, dpitch))

        record = _TickRecord(
            (zrx, zry),
            (zpx, zpy),
            (zcx, zcy),
            zmp_of(meas, feet_xy, self.params.damping.min_fz),
            (xpx, xpy),
            (xmx, xmy),
            (cpx, cpy, self.com_height),
            phase,
            wl,
            feet_plan,
            dict(offsets),  # the damping replaces (never mutates) its per-side lists
            cmd,
            meas,
        )
        return WalkingTargets(com, com_vel, feet, phase, record)
