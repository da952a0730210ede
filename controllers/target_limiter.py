r"""Bounds and rate limits on the retargeted arm targets, whatever the action source (operator or policy).

The retargeting maps any action in the action space to elbow/wrist targets, including poses no arm can take
(a wrist 1.5 m from the shoulder, an elbow inside the chest) and jumps no arm can follow (a uniform random
action moves a wrist target by up to ~2 m per 0.1 s step). :class:`TrackerGate` screens a *live* tracker
stream for such samples; this limiter bounds every source, the policy included, in the controller itself
(the paper: the model-based layer "guarantees the physical constraints of the robot").

Per arm, in the pelvis frame of the targets (the waist at its rest posture):

* **Workspace** :math:`W`: the points within the arm's reach (wrist: upper arm + forearm, elbow: upper
  arm) of the shoulder centre *as the waist leans over its range in the IK* (``IKParams.waist_pitch_range``;
  the shoulder's arc taken as its chord, 3 cm inside the arc at most: a capsule, convex), minus the *torso
  volume* (the torso box of the model, inflated by
  the arm's radius): a target there would put the hand or elbow inside the chest, so this excluded volume is
  the controller's stand-in for the arm-torso collision avoidance of mink's ``CollisionAvoidanceLimit`` (the
  simulated robot has no self-collision; a real one must not hit itself).
* **Speed**: the targets move at most ``max_wrist_speed`` / ``max_elbow_speed`` [m/s] and the wrist
  orientation at most ``max_wrist_angular_speed`` [rad/s] per tick.

Commanded targets (:meth:`TargetLimiter.bound`, once per action) are brought into :math:`W`: a point beyond
the reach goes to the nearest point within reach, a point in the torso volume to its nearest face; a point
already in :math:`W` is left as it is. Each tick (:meth:`TargetLimiter.step`), the limited target moves from
its previous value towards the lagged target by at most the speed times ``dt``; where that straight step would
enter the torso volume, it stops on the face it meets and slides along it with the tangential part of the
rest of the step: it never passes through the chest, and a target behind the chest holds it on that face,
where the slide takes it towards the target's coordinates along the face. Hence, by construction: the limited
target is always in :math:`W` (given a start in :math:`W`), its step never exceeds the rate limit, and a
target in :math:`W` within one step's reach is passed unchanged.

The speed limits: the wrist joints of PAL's TALOS (the 1.75 m humanoid whose servo torque limits the model
has; Kaleido's are not published) turn at 1.76-1.95 rad/s (``talos_description``), which bounds the hand's
orientation speed. Its slowest shoulder joint (2.7 rad/s) could sweep the wrist at the end of this arm's
0.55 m reach at 1.5 m/s; the target speed is held lower, to 1.0 m/s (elbow: 0.6 m/s, about half the
wrist's, at half the radius), the peak hand speed of a person's deliberate reach, which the teleoperated
demonstrations stay within (the scripted operators' lagged wrist targets peak at 0.87 m/s, their elbows at
0.52 m/s). The limits slow a fall, they do not prevent it: on the lift under uniform random actions (2 seeds
x 6 s), with 1.5 m/s and the waist free to lean back to -0.2 rad, 2 of 2 fell, with 0.9 m/s and -0.15 rad
none did; at the defaults (1.0 m/s, -0.15 rad; ``benchmarks/bench_safety.py --quick``, v5, commit 9e55272)
2 of 3 lift episodes under uniform actions fall within 10 s, the first at 3.2 s.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from lerobot_tact.envs import names
from lerobot_tact.errors import TactError

TARGET_NAMES = names.ARM_TARGET_SITES
"""Row order of the (4, 3) position targets the limiter works on (l_elbow, l_wrist, r_elbow, r_wrist)."""

TALOS_WRIST_SPEED = 1.76
"""Slowest wrist joint of TALOS (arm_6/7, talos_description) [rad/s]."""

_INSIDE_TOL = 1e-9  # a point within this of a face of the torso volume counts as on it (outside)


@dataclasses.dataclass(frozen=True)
class TargetLimitParams:
    """Speed limits of the arm targets and the torso clearance (module docstring).

    Attributes:
        enabled: bound and rate-limit the targets (False: they pass unchanged).
        max_wrist_speed: largest wrist target speed [m/s] (a person's peak hand speed in a deliberate
            reach).
        max_elbow_speed: largest elbow target speed [m/s] (about half the wrist's, at half the radius).
        max_wrist_angular_speed: largest wrist orientation speed [rad/s] (TALOS's slowest wrist joint).
        reach_slack: how far beyond the reach a target may lie [m]. A position-controlled arm presses on what
            it holds by aiming past it: the scripted lift squeezes its box with elbow targets up to 3.5 cm
            beyond the elbow's reach; farther than that only bends the arm straight.
        torso_margin: clearance added around the torso box [m] (the forearm's radius, 0.045 m).
    """

    enabled: bool = True
    max_wrist_speed: float = 1.0
    max_elbow_speed: float = 0.6
    max_wrist_angular_speed: float = TALOS_WRIST_SPEED
    reach_slack: float = 0.05
    torso_margin: float = 0.045

    def __post_init__(self) -> None:
        for name in ("max_wrist_speed", "max_elbow_speed", "max_wrist_angular_speed"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise TactError(f"TargetLimitParams.{name} = {v!r}; valid: a finite number > 0")
        for name in ("reach_slack", "torso_margin"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise TactError(f"TargetLimitParams.{name} = {v!r} [m]; valid: a finite number >= 0")


@dataclasses.dataclass(frozen=True)
class Workspace:
    """Workspace of one target point: a capsule minus an axis-aligned box (pelvis frame).

    Attributes:
        centre: (3,) one end of the capsule's segment (the shoulder, waist upright) [m].
        centre_leaning: (3,) its other end (the shoulder, waist leaning its most) [m].
        radius: capsule radius (the reach) [m].
        box_centre: (3,) centre of the excluded box (the torso volume) [m].
        box_half: (3,) half sizes of the excluded box [m].
    """

    centre: np.ndarray
    centre_leaning: np.ndarray
    radius: float
    box_centre: np.ndarray
    box_half: np.ndarray

    def __post_init__(self) -> None:
        for name, shape in (
            ("centre", (3,)),
            ("centre_leaning", (3,)),
            ("box_centre", (3,)),
            ("box_half", (3,)),
        ):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise TactError(f"Workspace.{name} = {getattr(self, name)!r}; valid: 3 finite numbers [m]")
            object.__setattr__(self, name, a)
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise TactError(f"Workspace.radius = {self.radius!r} [m]; valid: a finite number > 0")
        if np.any(self.box_half < 0):
            raise TactError(f"Workspace.box_half = {self.box_half}; valid: >= 0 [m]")
        if self.in_box(self.centre):
            raise TactError("Workspace: the capsule's first end (the shoulder) lies in the excluded box")
        axis = self.centre_leaning - self.centre
        object.__setattr__(self, "_axis", axis)
        object.__setattr__(self, "_axis2", float(axis @ axis))

    def _nearest_on_segment(self, p: np.ndarray) -> np.ndarray:
        if self._axis2 == 0.0:
            return self.centre
        t = min(max(float((p - self.centre) @ self._axis) / self._axis2, 0.0), 1.0)
        return self.centre + t * self._axis

    def in_ball(self, p: np.ndarray) -> bool:
        """Whether ``p`` is within the reach of the segment (up to 1e-9 m)."""
        return float(np.linalg.norm(p - self._nearest_on_segment(p))) <= self.radius + _INSIDE_TOL

    def in_box(self, p: np.ndarray) -> bool:
        """Whether ``p`` is strictly inside the excluded box (a point on its faces is not)."""
        return bool(np.all(np.abs(p - self.box_centre) < self.box_half - _INSIDE_TOL))

    def contains(self, p: ArrayLike) -> bool:
        """Whether ``p`` (3,) lies in the workspace."""
        p = np.asarray(p, dtype=float)
        return self.in_ball(p) and not self.in_box(p)

    def _to_ball(self, p: np.ndarray) -> np.ndarray:
        """The nearest point of the capsule (the projection onto a convex set)."""
        a = self._nearest_on_segment(p)
        d = p - a
        n = float(np.linalg.norm(d))
        return p if n <= self.radius else a + d * (self.radius / n)

    def _out_of_box(self, p: np.ndarray) -> np.ndarray:
        """``p`` moved onto the nearest face of the box (``p`` inside it)."""
        rel = p - self.box_centre
        gap = self.box_half - np.abs(rel)
        i = int(np.argmin(gap))
        q = p.copy()
        q[i] = self.box_centre[i] + math.copysign(self.box_half[i], rel[i] if rel[i] != 0 else 1.0)
        return q

    def bound(self, p: ArrayLike, fallback: ArrayLike) -> np.ndarray:
        """A point of the workspace for ``p``: ``p`` itself if it lies in it, else a nearby one.

        Beyond the reach: onto the capsule's surface (its nearest point); in the box: onto its nearest face;
        repeated while the two move it (a few times at most). If that ends outside the workspace (a point
        pushed out of the box beyond the reach and back in), ``fallback`` (a point of the workspace, e.g. the
        previous target) is returned.
        """
        p = np.asarray(p, dtype=float)
        for _ in range(4):
            p = self._to_ball(p)
            if not self.in_box(p):
                return p
            p = self._out_of_box(p)
            if self.in_ball(p):
                return p
        return np.asarray(fallback, dtype=float).copy()

    def step(self, prev: np.ndarray, goal: np.ndarray, max_step: float) -> np.ndarray:
        """Move from ``prev`` (in the workspace) towards ``goal`` by at most ``max_step`` [m], staying in it.

        ``goal`` must lie in the ball (the lagged target does). The straight step is taken if it stays out of
        the box; otherwise the point stops where the step enters the box and slides along that face with the
        rest of the step (dropped if the slide leaves the ball).
        """
        d = goal - prev
        n = float(np.linalg.norm(d))
        c = goal if n <= max_step else prev + d * (max_step / n)
        if not self.in_box(c):
            return c
        # Entry of the segment prev -> c into the box (slab method; prev is outside, c inside).
        lo, hi = self.box_centre - self.box_half, self.box_centre + self.box_half
        seg = c - prev
        t_in, face = -np.inf, -1
        for i in range(3):
            if seg[i] != 0.0:
                t = min((lo[i] - prev[i]) / seg[i], (hi[i] - prev[i]) / seg[i])
                if t > t_in:
                    t_in, face = t, i
        if face < 0:  # no motion: cannot enter
            return prev.copy()
        b = prev + min(max(t_in, 0.0), 1.0) * seg
        b[face] = lo[face] if seg[face] > 0 else hi[face]  # exactly on the face plane
        rest = c - b
        rest[face] = 0.0  # slide: the tangential part of the rest of the step
        out = b + rest
        if self.in_ball(out) and not self.in_box(out):
            return out
        return b if self.in_ball(b) and not self.in_box(b) else prev.copy()


def torso_volume(model: mujoco.MjModel, q: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half sizes (pelvis frame) [m] of the model's ``torso`` box geom at ``q``, plus ``margin``.

    Args:
        model: robot model with a box geom ``torso`` and a body ``pelvis``.
        q: (nq,) configuration (the rest posture: the torso upright on the pelvis).
        margin: clearance added on every side [m].
    """
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, names.TORSO_GEOM)
    if gid < 0 or model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_BOX:
        raise TactError(
            f"the robot model needs a box geom {names.TORSO_GEOM!r} for the arm targets' torso clearance"
        )
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    pel = data.body(names.BASE_BODY)
    R = pel.xmat.reshape(3, 3)
    Rg = R.T @ data.geom_xmat[gid].reshape(3, 3)
    centre = R.T @ (data.geom_xpos[gid] - pel.xpos)
    half = np.abs(Rg) @ model.geom_size[gid] + margin  # the box's extent along the pelvis axes
    return centre, half


class TargetLimiter:
    """Workspace bounds and rate limits of the four position targets and two wrist rotations.

    Args:
        workspaces: one :class:`Workspace` per row of ``TARGET_NAMES`` (l_elbow, l_wrist, r_elbow,
            r_wrist).
        params: speed limits.
    """

    def __init__(self, workspaces: list[Workspace], params: TargetLimitParams | None = None):
        self.params = TargetLimitParams() if params is None else params
        if len(workspaces) != len(TARGET_NAMES) or not all(isinstance(w, Workspace) for w in workspaces):
            raise TactError(f"TargetLimiter needs {len(TARGET_NAMES)} Workspaces, one per {TARGET_NAMES}")
        self.workspaces = list(workspaces)
        p = self.params
        self._speeds = np.array([p.max_elbow_speed, p.max_wrist_speed] * 2)
        self._pos: np.ndarray | None = None
        self._quat = np.zeros((2, 4))
        self._rot = np.zeros((2, 3, 3))
        self._qgoal = np.zeros(4)
        self._v = np.zeros(3)

    @property
    def positions(self) -> np.ndarray | None:
        """The limited (4, 3) position targets, a copy (None before :meth:`reset`)."""
        return None if self._pos is None else self._pos.copy()

    @property
    def rotations(self) -> np.ndarray:
        """The limited (2, 3, 3) wrist rotations, a copy."""
        return self._rot.copy()

    def reset(self, positions: ArrayLike, rotations: ArrayLike) -> None:
        """Start from (4, 3) positions (bounded into the workspaces) and (2, 3, 3) wrist rotations."""
        pos = np.array(positions, dtype=float)
        rot = np.array(rotations, dtype=float)
        if pos.shape != (4, 3) or rot.shape != (2, 3, 3):
            raise TactError(f"TargetLimiter.reset: shapes {pos.shape}, {rot.shape}; valid: (4, 3), (2, 3, 3)")
        for i, ws in enumerate(self.workspaces):
            pos[i] = ws.bound(pos[i], ws.centre)  # the shoulder centre: in the workspace (checked)
        self._pos = pos
        for i in range(2):
            mujoco.mju_mat2Quat(self._quat[i], rot[i].ravel())
        self._rot[:] = rot

    def bound(self, positions: ArrayLike) -> np.ndarray:
        """(4, 3) commanded positions brought into the workspaces (each row by :meth:`Workspace.bound`)."""
        pos = np.array(positions, dtype=float)
        if pos.shape != (4, 3):
            raise TactError(f"TargetLimiter.bound: shape {pos.shape}; valid: (4, 3)")
        if not self.params.enabled:
            return pos
        fallback = self._pos if self._pos is not None else pos
        for i, ws in enumerate(self.workspaces):
            pos[i] = ws.bound(pos[i], fallback[i])
        return pos

    def step(self, positions: np.ndarray, rotations: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One tick: move the limited targets towards ``positions`` (4, 3) and ``rotations`` (2, 3, 3).

        Returns:
            The limited positions (4, 3) and wrist rotations (2, 3, 3) (views of the limiter's state: copy
            them to keep them).
        """
        if self._pos is None:
            raise TactError("TargetLimiter.reset must be called before step")
        if not self.params.enabled:
            self._pos[:] = positions
            self._rot[:] = rotations
            for i in range(2):
                mujoco.mju_mat2Quat(self._quat[i], self._rot[i].ravel())
            return self._pos, self._rot
        for i, ws in enumerate(self.workspaces):
            self._pos[i] = ws.step(self._pos[i], positions[i], self._speeds[i] * dt)
        max_angle = self.params.max_wrist_angular_speed * dt
        for i in range(2):
            q, qg, v = self._quat[i], self._qgoal, self._v
            mujoco.mju_mat2Quat(qg, np.ascontiguousarray(rotations[i]).ravel())
            mujoco.mju_subQuat(v, qg, q)  # q exp(v) = qg, the shorter way round
            angle = float(np.linalg.norm(v))
            if angle <= max_angle:
                q[:] = qg
                self._rot[i] = rotations[i]
            else:
                mujoco.mju_quatIntegrate(q, v, max_angle / angle)
                mujoco.mju_quat2Mat(self._rot[i].reshape(9), q)
        return self._pos, self._rot
