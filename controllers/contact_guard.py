r"""Arm contact guard: the arms never push the environment harder than the feet can balance.

Why. Under actions from the whole action space (``benchmarks/bench_safety.py``), most falls of the standing
robot came after an arm pressed the box into the table or the table itself: sustained arm contact forces of
340-880 N (20 ms means, lift task, v6) took the robot's weight off its feet and pushed it over backwards.
The arm servos are stiff position servos and the IK follows a target wherever it is, so nothing limited the
push.

The law is the quasi-static balance of a robot pushing with its arms, as in humanoid pushing manipulation
(Harada et al., "Pushing manipulation by humanoid considering two-kinds of ZMPs", ICRA 2003; Murooka et
al., "Humanoid whole-body pushing manipulation with contact posture planning", IROS 2015, by an author of
the TACT paper): with the robot's weight :math:`mg` at the CoM :math:`c` and the forces :math:`F_i` that the
environment exerts on the arms at points :math:`p_i` (world frame, ground at height :math:`z_g`), the feet
carry

.. math::

    R_z = mg - \sum_i F_{i,z}, \qquad
    z_x = \frac{mg\,c_x + \sum_i \left((p_{i,z} - z_g) F_{i,x} - p_{i,x} F_{i,z}\right)}{R_z}

(:math:`z_y` alike with :math:`y` for :math:`x`), :math:`z` the ZMP the contact forces leave. The push is
*unsafe* when :math:`R_z` falls below ``min_foot_load`` of the weight or when :math:`z` leaves the support
region (the controller's heading-aligned box around both soles) shrunk by ``zmp_margin``.

Reaction, per arm in contact (net arm force above ``contact_force``) while unsafe, with :math:`u` the unit
direction in which the environment pushes that arm:

- its elbow and wrist targets go no deeper into the contact than the arm is now: a target :math:`x` with
  :math:`(x_\mathrm{now} - x) \cdot u > 0` is moved by that amount along :math:`u`;
- both targets retreat along :math:`u` at ``retreat_speed``, up to ``max_retreat``.

The projection holds for ``hold_time`` after the last unsafe sample (so the arm does not press, release and
press again at the sampling rate); the retreat then decays to zero with ``release_tau``. An arm that pushes
within the balance is never touched: the guard changes no target while every sample is safe.

Sensing: the net force on each arm (shoulder to fingers) from MuJoCo's contacts with anything but the robot,
and its force-weighted point, sampled every ``period`` (the e-skin's 50 Hz); on a real robot the forearm and
wrist skin patches' wrenches and a wrist force/torque sensor give it. Quasi-static: the CoM acceleration is
left out (the walking layer's DCM feedback handles the dynamics; the guard bounds the push).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from lerobot_tact.envs import names
from lerobot_tact.errors import TactError

SIDES = names.SIDES


@dataclasses.dataclass(frozen=True)
class ContactGuardParams:
    """Parameters of the arm contact guard (module docstring for the law).

    Attributes:
        enabled: False: the guard measures nothing and changes no target.
        zmp_margin: the contact-force ZMP must stay this far inside the support box [m].
        min_foot_load: the feet must carry at least this share of the robot's weight [-], in [0, 1).
        contact_force: an arm's net contact force from which it counts as pushing [N].
        retreat_speed: speed of the targets' retreat while unsafe [m/s].
        max_retreat: largest retreat of a target [m].
        hold_time: how long the projection holds after the last unsafe sample [s].
        release_tau: time constant of the retreat's decay once safe [s].
        period: sampling period of the arm contact forces [s].
    """

    enabled: bool = True
    zmp_margin: float = 0.02
    min_foot_load: float = 0.5
    contact_force: float = 5.0
    retreat_speed: float = 0.3
    max_retreat: float = 0.15
    hold_time: float = 0.5
    release_tau: float = 0.3
    period: float = 0.02

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool | np.bool_):
            raise TactError(f"ContactGuardParams.enabled = {self.enabled!r}; valid: True or False")
        for name in ("zmp_margin", "contact_force", "retreat_speed", "max_retreat", "hold_time"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise TactError(f"ContactGuardParams.{name} = {v!r}; valid: a finite number >= 0")
        for name in ("release_tau", "period"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise TactError(f"ContactGuardParams.{name} = {v!r}; valid: a finite number > 0")
        if not (isinstance(self.min_foot_load, int | float) and 0.0 <= self.min_foot_load < 1.0):
            raise TactError(
                f"ContactGuardParams.min_foot_load = {self.min_foot_load!r}; valid: a number in [0, 1)"
            )


def arm_sides(model: mujoco.MjModel) -> np.ndarray:
    """(nbody,) the arm each body belongs to: the index of its side in ``SIDES``, or -1 off the arms.

    An arm is a shoulder body's subtree; MuJoCo numbers every body after its parent, so one pass over the
    bodies hands each its parent's side.
    """
    shoulders = {model.body(names.SHOULDER_BODIES[s]).id: i for i, s in enumerate(SIDES)}
    side_of_body = np.full(model.nbody, -1, dtype=int)
    for b in range(1, model.nbody):
        side_of_body[b] = shoulders.get(b, side_of_body[model.body_parentid[b]])
    return side_of_body


def contact_zmp(
    mass: float, gravity: float, com: np.ndarray, forces: np.ndarray, points: np.ndarray, ground_z: float
) -> tuple[np.ndarray, float]:
    """The quasi-static ZMP (2,) [m] and the feet's vertical load [N] with the arm contact forces.

    Args:
        mass: robot mass [kg].
        gravity: gravity's magnitude [m/s^2].
        com: robot CoM (3,) [m] (world).
        forces: (K, 3) forces the environment exerts on the robot [N] (world).
        points: (K, 3) their application points [m] (world).
        ground_z: height of the ground under the feet [m].
    """
    mg = mass * gravity
    f = np.asarray(forces, dtype=float).reshape(-1, 3)
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    load = mg - float(f[:, 2].sum())
    h = p[:, 2] - ground_z
    num_x = mg * com[0] + float(np.sum(h * f[:, 0] - p[:, 0] * f[:, 2]))
    num_y = mg * com[1] + float(np.sum(h * f[:, 1] - p[:, 1] * f[:, 2]))
    if load <= 1e-9:
        return np.array([math.inf, math.inf]), load
    return np.array([num_x / load, num_y / load]), load


class ArmContactGuard:
    """Bounds the arms' push on the environment by the feet's balance (module docstring for the law).

    Args:
        model: the simulated model (robot and scene); the arms are the subtrees of
            ``names.SHOULDER_BODIES``.
        params: guard parameters.
        mass: robot mass [kg].
    """

    def __init__(self, model: mujoco.MjModel, params: ContactGuardParams, mass: float):
        if not isinstance(params, ContactGuardParams):
            raise TactError(f"params={params!r} is not allowed: expected a ContactGuardParams")
        if not (math.isfinite(mass) and mass > 0):
            raise TactError(f"mass={mass!r} [kg] is not allowed: expected a finite number > 0")
        self.params = params
        self.mass = float(mass)
        self.gravity = float(np.linalg.norm(model.opt.gravity))
        self._geom_side = arm_sides(model)[model.geom_bodyid]
        self._geom_robot = model.geom_group == names.ROBOT_GEOM_GROUP  # the skin's convention, too
        self._f6 = np.zeros(6)
        self.reset()

    def reset(self) -> None:
        """No contact, no retreat, nothing held."""
        self._dir = [np.zeros(3), np.zeros(3)]  # direction the environment pushes each arm (pelvis frame)
        self._shift = [np.zeros(3), np.zeros(3)]  # retreat of each arm's targets (pelvis frame) [m]
        self._hold_until = [-math.inf, -math.inf]
        self._active = [False, False]
        self.unsafe = False
        self.zmp = np.zeros(2)
        self.foot_load = math.nan
        self.arm_forces = np.zeros((2, 3))

    @property
    def active(self) -> bool:
        """Whether any arm's targets are being changed."""
        return self._active[0] or self._active[1]

    def update(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        t: float,
        com: np.ndarray,
        support: tuple[np.ndarray, np.ndarray, np.ndarray],
        ground_z: float,
        R_pelvis: np.ndarray,
    ) -> None:
        """Sample the arm contacts at time ``t`` [s] and update the reaction.

        Args:
            model: the simulated model.
            data: the simulated state.
            t: controller time [s].
            com: measured CoM (3,) [m].
            support: ``(R, lo, hi)``: the heading frame's rotation (2, 2) to world and the support box's
                corners (2,) in it [m].
            ground_z: height of the soles [m].
            R_pelvis: pelvis rotation (3, 3), world from pelvis.
        """
        p = self.params
        forces, points = self.arm_contacts(model, data)
        self.arm_forces = forces
        pushing = [float(np.linalg.norm(forces[s])) > p.contact_force for s in range(2)]
        if pushing[0] or pushing[1]:
            k = [s for s in range(2) if pushing[s]]
            self.zmp, self.foot_load = contact_zmp(
                self.mass, self.gravity, com, forces[k], points[k], ground_z
            )
            R, lo, hi = support
            local = R.T @ self.zmp if np.all(np.isfinite(self.zmp)) else np.array([math.inf, math.inf])
            inside = bool(np.all(local >= lo + p.zmp_margin) and np.all(local <= hi - p.zmp_margin))
            self.unsafe = self.foot_load < p.min_foot_load * self.mass * self.gravity or not inside
        else:
            self.zmp, self.foot_load, self.unsafe = np.zeros(2), self.mass * self.gravity, False
        decay = math.exp(-p.period / p.release_tau)
        for s in range(2):
            if pushing[s]:
                self._dir[s] = R_pelvis.T @ (forces[s] / np.linalg.norm(forces[s]))
            if self.unsafe and pushing[s]:
                self._hold_until[s] = t + p.hold_time
                shift = self._shift[s] + p.retreat_speed * p.period * self._dir[s]
                norm = float(np.linalg.norm(shift))
                self._shift[s] = shift * (p.max_retreat / norm) if norm > p.max_retreat else shift
            elif t >= self._hold_until[s]:
                self._shift[s] = self._shift[s] * decay
                if float(np.linalg.norm(self._shift[s])) < 1e-6:
                    self._shift[s] = np.zeros(3)
            self._active[s] = t < self._hold_until[s] or bool(np.any(self._shift[s]))

    def arm_contacts(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Net force of the environment on each arm (2, 3) [N] and its force-weighted point (2, 3) [m]."""
        forces, points, weights = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2)
        n = data.ncon
        if n == 0:
            return forces, points
        g1 = data.contact.geom1[:n]
        g2 = data.contact.geom2[:n]
        s1, s2 = self._geom_side[g1], self._geom_side[g2]
        r1, r2 = self._geom_robot[g1], self._geom_robot[g2]
        first = (s1 >= 0) & ~r2  # geom1 on an arm, geom2 not on the robot
        second = (s2 >= 0) & ~r1
        for i in np.flatnonzero(first | second):
            mujoco.mj_contactForce(model, data, int(i), self._f6)
            c = data.contact[int(i)]
            fw = c.frame.reshape(3, 3).T @ self._f6[:3]  # force of geom1 on geom2 (world)
            side = int(s2[i]) if second[i] else int(s1[i])
            f = fw if second[i] else -fw
            w = float(np.linalg.norm(f))
            forces[side] += f
            points[side] += w * c.pos
            weights[side] += w
        for s in range(2):
            if weights[s] > 0:
                points[s] /= weights[s]
        return forces, points

    def apply(self, side: int, target: np.ndarray, current: np.ndarray, t: float) -> np.ndarray:
        """The guarded target (3,) of one arm point (pelvis frame) given where it is now (pelvis frame)."""
        if not self._active[side]:
            return target
        u = self._dir[side]
        out = target
        if t < self._hold_until[side]:
            depth = float(np.dot(current - target, u))
            if depth > 0:
                out = target + depth * u
        return out + self._shift[side]
