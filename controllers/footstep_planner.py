"""Footstep queue, ZMP reference, swing trajectories and support phases (after BWC's ``FootManager``).

Conventions: the world is flat (ground at z = 0); a foot pose is the pose of its sole frame (sole centre on
the ground, x forward) as ``(pos (2,) [m], yaw [rad])``; a mid-pose is the pose halfway between the feet, and
the feet stand at ``mid + R(yaw) (0, +-stance_width / 2)``.

A :class:`Footstep` lasts ``duration`` and carries four times (BWC): ``transit_start`` (double support
begins), ``swing_start = transit_start + ratio * duration / 2``,
``swing_end = transit_start + (1 - ratio / 2) * duration`` and ``transit_end = transit_start + duration``. The
ZMP reference knots per step are: feet midpoint at ``transit_start``, support-foot ZMP (the foot centre
shifted ``zmp_inward_offset`` towards the other foot) at ``swing_start`` and ``swing_end``, and the midpoint
of the new stance at ``transit_end``; consecutive knots are joined by zero-velocity cubics (smoothstep
``3 s^2 - 2 s^3``), as TrajColl's ``CubicInterpolator`` does in BWC. Before the first step and after the last
one the reference holds the feet midpoint.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from lerobot_tact.envs.names import SIDE_KEYS
from lerobot_tact.errors import TactError

__all__ = ["SIDES", "Footstep", "FootstepParams", "FootstepPlanner", "PHASES"]

SIDES = SIDE_KEYS
"""Foot names ``('left', 'right')`` (``lerobot_tact.envs.names.SIDE_KEYS``)."""

PHASES = ("double", "left_support", "right_support")
"""Support phases returned by :meth:`FootstepPlanner.phase`."""

_MAX_STEPS = 2000
_GRID_EXTRA = 500  # samples of ZMP reference evaluated beyond the requested window


def _wrap(angle: float) -> float:
    """Wrap an angle to [-pi, pi) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _other(side: str) -> str:
    return "right" if side == "left" else "left"


def _side_sign(side: str) -> float:
    return 1.0 if side == "left" else -1.0


def _check_side(side: str) -> None:
    if side not in SIDES:
        raise TactError(f"foot={side!r} is not allowed: expected one of {SIDES}")


def _check_finite(name: str, value: float) -> float:
    if not (isinstance(value, int | float | np.floating | np.integer) and math.isfinite(value)):
        raise TactError(f"{name}={value!r} is not allowed: it must be a finite number")
    return float(value)


def _as_pose(name: str, pose) -> tuple[np.ndarray, float]:
    """Validate a ``(pos (2,) or (3,), yaw)`` pose and return ``(pos (2,) copy, yaw)``."""
    try:
        pos, yaw = pose
    except (TypeError, ValueError):
        raise TactError(
            f"{name}={pose!r} is not allowed: expected a (pos (2,) or (3,) [m], yaw [rad]) pair"
        ) from None
    arr = np.asarray(pos, dtype=float)
    if arr.shape not in ((2,), (3,)) or not np.all(np.isfinite(arr)):
        raise TactError(f"{name} position {pos!r} is not allowed: expected a finite (2,) or (3,) array [m]")
    return arr[:2].copy(), _check_finite(f"{name} yaw", yaw)


def _rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _smoothstep(s):
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True)
class FootstepParams:
    """Footstep timing, geometry and limits (BWC defaults).

    Attributes:
        duration: Duration of one footstep, double support included [s].
        double_support_ratio: Share of ``duration`` in double support, half at each end [-], in (0, 1).
        stance_width: Lateral distance between the foot centres in the mid-pose frame [m].
        max_step_x: Per-step limit of the mid-pose forward displacement [m].
        max_step_y: Per-step limit of the mid-pose lateral displacement [m] (only outward of the swing foot).
        max_step_yaw: Per-step limit of the mid-pose rotation [rad] (12.5 deg).
        swing_height: Apex height of the swing foot [m].
        zmp_inward_offset: Shift of the support-foot ZMP towards the other foot [m].
        first_step_delay: Delay between a walking command and the first step's transit start [s].
        velocity_queue_size: Number of footsteps kept queued in velocity mode [-] (>= 2).
    """

    duration: float = 0.8  # [s]
    double_support_ratio: float = 0.125  # [-]
    stance_width: float = 0.21  # [m]
    max_step_x: float = 0.15  # [m]
    max_step_y: float = 0.10  # [m]
    max_step_yaw: float = math.radians(12.5)  # [rad]
    swing_height: float = 0.05  # [m]
    zmp_inward_offset: float = 0.02  # [m]
    first_step_delay: float = 1.0  # [s]
    velocity_queue_size: int = 3  # [-]

    def __post_init__(self) -> None:
        for name in ("duration", "stance_width", "max_step_x", "max_step_y", "max_step_yaw"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise TactError(f"{name}={value!r} is not allowed: it must be a finite number > 0")
        if not 0.0 < self.double_support_ratio < 1.0:
            raise TactError(
                f"double_support_ratio={self.double_support_ratio!r} is not allowed: it must be in (0, 1)"
            )
        for name in ("swing_height", "first_step_delay"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise TactError(f"{name}={value!r} is not allowed: it must be a finite number >= 0")
        if not 0.0 <= self.zmp_inward_offset < 0.5 * self.stance_width:
            raise TactError(
                f"zmp_inward_offset={self.zmp_inward_offset!r} [m] is not allowed: it must be in "
                f"[0, stance_width / 2 = {0.5 * self.stance_width})"
            )
        if not (isinstance(self.velocity_queue_size, int) and self.velocity_queue_size >= 2):
            raise TactError(
                f"velocity_queue_size={self.velocity_queue_size!r} is not allowed: it must be an int >= 2"
            )


@dataclass(frozen=True, eq=False)
class Footstep:
    """One footstep: where a foot lands and when.

    Attributes:
        foot: The swing foot, ``'left'`` or ``'right'``.
        pos: Landing position of the sole centre (2,) [m].
        yaw: Landing yaw [rad].
        transit_start: Start of the double support before the swing [s].
        swing_start: Lift-off [s].
        swing_end: Touch-down [s].
        transit_end: End of the double support after the swing [s].
    """

    foot: str
    pos: np.ndarray
    yaw: float
    transit_start: float  # [s]
    swing_start: float  # [s]
    swing_end: float  # [s]
    transit_end: float  # [s]

    def __post_init__(self) -> None:
        _check_side(self.foot)
        pos = np.array(self.pos, dtype=float)
        if pos.shape != (2,) or not np.all(np.isfinite(pos)):
            raise TactError(f"pos={self.pos!r} is not allowed: expected a finite (2,) array [m]")
        pos.setflags(write=False)
        object.__setattr__(self, "pos", pos)
        object.__setattr__(self, "yaw", _check_finite("yaw", self.yaw))
        times = (self.transit_start, self.swing_start, self.swing_end, self.transit_end)
        if not all(math.isfinite(t) for t in times) or not (times[0] < times[1] < times[2] < times[3]):
            raise TactError(
                f"footstep times {times} are not allowed: need "
                "transit_start < swing_start < swing_end < transit_end"
            )


@dataclass(frozen=True)
class _Plan:
    """Precomputed view of the queue (rebuilt when the queue changes)."""

    starts: list  # transit_start per step
    pre: list  # per step: {side: (x, y, yaw)} before the step, then the poses after the last one
    knot_t: np.ndarray  # (K,)
    knot_z: np.ndarray  # (K, 2)
    knot_dz: np.ndarray  # (K-1, 2) = knot_z[1:] - knot_z[:-1]
    knot_inv_dt: np.ndarray  # (K-1,) = 1 / (knot_t[1:] - knot_t[:-1])


class FootstepPlanner:
    """Footstep queue with walk-to and velocity commands, the ZMP reference and the foot trajectories.

    The queue holds future and ongoing footsteps in time order (each starting when the previous one ends).
    Call :meth:`advance` once per tick to pop finished steps; the query methods (:meth:`zmp_reference`,
    :meth:`foot_poses`, :meth:`phase`, :meth:`support_weights`) are pure functions of time and the queue.

    Args:
        params: Footstep parameters.
        feet: Initial foot poses ``{'left': (pos, yaw), 'right': (pos, yaw)}``, pos (2,) or (3,) [m] (z
            ignored), yaw [rad].
    """

    def __init__(self, params: FootstepParams, feet: dict) -> None:
        if not isinstance(params, FootstepParams):
            raise TactError(f"params={params!r} is not allowed: expected a FootstepParams")
        self.params = params
        self._feet = self._check_feet(feet)
        self._queue: list[Footstep] = []
        self._velocity: tuple[float, float, float] | None = None
        self._plan_cache: _Plan | None = None
        self._grid: np.ndarray | None = None  # (M, 2) cached ZMP reference
        self._grid_t0 = 0.0
        self._grid_dt = 0.0
        self._grid_pad = 0
        self._grid_tail = False

    # ----------------------------------------------------------------------------------------------- state
    @staticmethod
    def _check_feet(feet) -> dict:
        if not isinstance(feet, dict) or set(feet) != set(SIDES):
            raise TactError(f"feet={feet!r} is not allowed: expected a dict with exactly the keys {SIDES}")
        return {side: _as_pose(f"feet[{side!r}]", feet[side]) for side in SIDES}

    def reset(self, feet: dict) -> None:
        """Clear the queue, leave velocity mode and set the current foot poses.

        Args:
            feet: ``{'left': (pos, yaw), 'right': (pos, yaw)}`` as in the constructor.
        """
        self._feet = self._check_feet(feet)
        self._queue = []
        self._velocity = None
        self.invalidate_cache()

    @property
    def feet(self) -> dict:
        """Current (last landed) foot poses ``{side: (pos (2,) [m], yaw [rad])}`` (copies)."""
        return {side: (p.copy(), y) for side, (p, y) in self._feet.items()}

    @property
    def queue(self) -> tuple[Footstep, ...]:
        """The queued footsteps, ongoing one first."""
        return tuple(self._queue)

    @property
    def queue_length(self) -> int:
        """Number of queued footsteps, ongoing one included (``len(queue)`` without building the tuple)."""
        return len(self._queue)

    @property
    def velocity_mode(self) -> bool:
        """Whether velocity mode is on."""
        return self._velocity is not None

    @property
    def is_walking(self) -> bool:
        """Whether footsteps are queued or velocity mode is on."""
        return bool(self._queue) or self._velocity is not None

    def mid_pose(self) -> tuple[np.ndarray, float]:
        """Mid-pose between the current feet ``(pos (2,) [m], yaw [rad])``."""
        return self._mid_of(self._feet)

    @staticmethod
    def _mid_of(feet: dict) -> tuple[np.ndarray, float]:
        (pl, yl), (pr, yr) = feet["left"], feet["right"]
        return 0.5 * (pl + pr), _wrap(yr + 0.5 * _wrap(yl - yr))

    @staticmethod
    def _flat(feet: dict) -> dict[str, tuple[float, float, float]]:
        return {side: (float(p[0]), float(p[1]), float(y)) for side, (p, y) in feet.items()}

    def invalidate_cache(self) -> None:
        """Drop the cached plan and ZMP reference grid; the next query rebuilds them.

        Every queue change calls it; calling it otherwise changes no result, only the cost of the next
        query (``benchmarks/bench_preview.py`` times the rebuild this way).
        """
        self._plan_cache = None
        self._grid = None

    # -------------------------------------------------------------------------------------------- commands
    def _foot_from_mid(self, side: str, mid: tuple[np.ndarray, float]) -> tuple[np.ndarray, float]:
        pos, yaw = mid
        half = 0.5 * self.params.stance_width * _side_sign(side)
        return pos + half * np.array([-math.sin(yaw), math.cos(yaw)]), yaw

    def _mid_from_foot(self, side: str, pose: tuple[np.ndarray, float]) -> tuple[np.ndarray, float]:
        pos, yaw = pose
        half = 0.5 * self.params.stance_width * _side_sign(side)
        return pos - half * np.array([-math.sin(yaw), math.cos(yaw)]), yaw

    def _make_step(self, side: str, mid: tuple[np.ndarray, float], start: float) -> Footstep:
        p = self.params
        pos, yaw = self._foot_from_mid(side, mid)
        half_ds = 0.5 * p.double_support_ratio * p.duration
        return Footstep(
            side, pos, yaw, start, start + half_ds, start + p.duration - half_ds, start + p.duration
        )

    def clamp_delta(self, delta: tuple[float, float, float], swing_foot: str) -> tuple[float, float, float]:
        """Clamp a mid-pose displacement to the per-step limits (BWC ``clampDeltaTrans``).

        The lateral displacement may only point outward of the swing foot (>= 0 for the left foot, <= 0 for
        the right one), so the feet never cross.

        Args:
            delta: Displacement (dx [m], dy [m], dyaw [rad]) in the current mid-pose frame.
            swing_foot: ``'left'`` or ``'right'``.

        Returns:
            The clamped displacement.
        """
        p = self.params
        dx, dy, dyaw = delta
        y_lo, y_hi = (0.0, p.max_step_y) if swing_foot == "left" else (-p.max_step_y, 0.0)
        return (
            min(max(dx, -p.max_step_x), p.max_step_x),
            min(max(dy, y_lo), y_hi),
            min(max(dyaw, -p.max_step_yaw), p.max_step_yaw),
        )

    @staticmethod
    def _compose(
        mid: tuple[np.ndarray, float], delta: tuple[float, float, float]
    ) -> tuple[np.ndarray, float]:
        pos, yaw = mid
        return pos + _rot(yaw) @ np.array(delta[:2]), _wrap(yaw + delta[2])

    @staticmethod
    def _relative(
        goal: tuple[np.ndarray, float], mid: tuple[np.ndarray, float]
    ) -> tuple[float, float, float]:
        d = _rot(mid[1]).T @ (goal[0] - mid[0])
        return float(d[0]), float(d[1]), _wrap(goal[1] - mid[1])

    def walk_to(self, x: float, y: float, yaw: float, t_now: float) -> tuple[Footstep, ...]:
        """Queue clamped alternating footsteps to a goal mid-pose, plus one final aligning step.

        As BWC's ``walkToRelativePose`` with ``lastFootstepNum = 0``: the first swing foot is the left one
        when ``y >= 0``; each step moves the mid-pose by the clamped remaining displacement (expressed in the
        current mid-pose frame) until it is within 1e-6 of the goal.

        Args:
            x: Goal forward displacement in the current mid-pose frame [m].
            y: Goal lateral displacement in the current mid-pose frame [m].
            yaw: Goal rotation [rad].
            t_now: Current time [s]; the first step starts at ``t_now + first_step_delay``.

        Returns:
            The queued footsteps.

        Raises:
            TactError: If footsteps are already queued or velocity mode is on (call :meth:`stop` and wait),
                or a value is not finite.
        """
        x, y, yaw, t_now = (
            _check_finite(n, v) for n, v in (("x", x), ("y", y), ("yaw", yaw), ("t_now", t_now))
        )
        if self._queue or self._velocity is not None:
            raise TactError(
                "walk_to is only allowed with an empty footstep queue and velocity mode off: "
                f"{len(self._queue)} "
                f"footsteps queued, velocity mode {'on' if self._velocity is not None else 'off'}"
            )
        start_mid = self.mid_pose()
        goal = self._compose(start_mid, (x, y, yaw))
        mid = start_mid
        side = "left" if y >= 0 else "right"
        start = t_now + self.params.first_step_delay
        steps: list[Footstep] = []
        while math.hypot(*self._relative(goal, mid)) > 1e-6:
            if len(steps) >= _MAX_STEPS:
                raise TactError(f"walk_to({x}, {y}, {yaw}) needs more than {_MAX_STEPS} footsteps")
            mid = self._compose(mid, self.clamp_delta(self._relative(goal, mid), side))
            steps.append(self._make_step(side, mid, start))
            side, start = _other(side), start + self.params.duration
        steps.append(self._make_step(side, mid, start))
        self._queue = steps
        self.invalidate_cache()
        return tuple(steps)

    def set_velocity(self, vx: float, vy: float, wz: float, t_now: float) -> None:
        """Walk at a velocity of the mid-pose (BWC velocity mode / ``Teleop``).

        Starting velocity mode (queue empty) queues ``velocity_queue_size`` steps from
        ``t_now + first_step_delay``, the first one a left step in place. The front (next or ongoing) step is
        never changed; the steps after it are regenerated now and whenever a step is popped, each displacing
        the mid-pose by ``duration * v`` (in the mid-pose frame) clamped to the per-step limits. The queue
        thus always holds exactly ``velocity_queue_size`` steps.

        Args:
            vx: Forward velocity [m/s].
            vy: Lateral velocity [m/s].
            wz: Yaw rate [rad/s].
            t_now: Current time [s].

        Raises:
            TactError: If a walk_to is in progress (queue not empty and velocity mode off) or a value is
                not finite.
        """
        v = tuple(_check_finite(n, val) for n, val in (("vx", vx), ("vy", vy), ("wz", wz)))
        t_now = _check_finite("t_now", t_now)
        if self._velocity is None:
            if self._queue:
                raise TactError(
                    f"set_velocity cannot start velocity mode while {len(self._queue)} footsteps of a "
                    "walk_to are queued: call stop() and wait for the queue to empty"
                )
            mid = self.mid_pose()
            start = t_now + self.params.first_step_delay
            self._queue = [self._make_step("left", mid, start)]
            self._velocity = v
            self._fill_velocity_queue()
        elif v != self._velocity:
            self._velocity = v
            self._fill_velocity_queue()

    def _fill_velocity_queue(self) -> None:
        p = self.params
        front = self._queue[0]
        del self._queue[1:]
        mid = self._mid_from_foot(front.foot, (front.pos, front.yaw))
        side, start = _other(front.foot), front.transit_end
        delta = tuple(p.duration * c for c in self._velocity)
        for _ in range(p.velocity_queue_size - 1):
            mid = self._compose(mid, self.clamp_delta(delta, side))
            self._queue.append(self._make_step(side, mid, start))
            side, start = _other(side), start + p.duration
        self.invalidate_cache()

    def stop(self, t_now: float) -> None:
        """Stop walking with the feet side by side.

        In velocity mode, leave it and re-aim the last queued step so that it lands beside the one before it
        (BWC ``endVelMode``). Otherwise drop every step that has not started by ``t_now`` and, if one is
        ongoing, queue one aligning step for the other foot (unless it already stands aligned).

        Args:
            t_now: Current time [s].
        """
        t_now = _check_finite("t_now", t_now)
        if not self._queue:
            self._velocity = None
            return
        if self._velocity is not None:
            self._velocity = None
            last1, last2 = self._queue[-2], self._queue[-1]
            mid = self._mid_from_foot(last1.foot, (last1.pos, last1.yaw))
            self._queue[-1] = self._make_step(last2.foot, mid, last2.transit_start)
            self.invalidate_cache()
            return
        ongoing = self._queue[0] if self._queue[0].transit_start <= t_now else None
        self._queue = [ongoing] if ongoing is not None else []
        if ongoing is not None:
            mid = self._mid_from_foot(ongoing.foot, (ongoing.pos, ongoing.yaw))
            side = _other(ongoing.foot)
            target = self._foot_from_mid(side, mid)
            cur = self._feet[side]
            if np.linalg.norm(cur[0] - target[0]) > 1e-6 or abs(_wrap(cur[1] - target[1])) > 1e-6:
                self._queue.append(self._make_step(side, mid, ongoing.transit_end))
        self.invalidate_cache()

    def shift_pending(self, delta: np.ndarray, t_now: float) -> int:
        """Translate the queued footsteps that have not lifted off by ``t_now`` by ``delta`` (2,) [m].

        Used by the walking mode of the whole-body controller to re-aim the remaining steps when the real feet
        landed away from the plan (the ongoing swing is left alone). Returns how many steps moved.
        """
        delta = np.asarray(delta, dtype=float)
        if delta.shape != (2,) or not np.all(np.isfinite(delta)):
            raise TactError(f"delta={delta!r} is not allowed: expected a finite (2,) array [m]")
        t_now = _check_finite("t_now", t_now)
        moved = 0
        for i, step in enumerate(self._queue):
            if step.swing_start > t_now:
                self._queue[i] = Footstep(
                    step.foot,
                    step.pos + delta,
                    step.yaw,
                    step.transit_start,
                    step.swing_start,
                    step.swing_end,
                    step.transit_end,
                )
                moved += 1
        if moved:
            self.invalidate_cache()
        return moved

    def advance(self, t: float) -> list[Footstep]:
        """Pop the footsteps finished by ``t`` (``transit_end <= t``) and make their landing poses current.

        In velocity mode, the queue is then topped up again.

        Args:
            t: Current time [s].

        Returns:
            The popped footsteps (usually none).
        """
        popped: list[Footstep] = []
        while self._queue and self._queue[0].transit_end <= t:
            step = self._queue.pop(0)
            self._feet[step.foot] = (step.pos.copy(), step.yaw)
            popped.append(step)
        if popped:
            if self._velocity is not None:
                if not self._queue:  # called too rarely to keep up: restart in place from now
                    last = popped[-1]
                    mid = self._mid_from_foot(last.foot, (last.pos, last.yaw))
                    self._queue = [self._make_step(_other(last.foot), mid, t)]
                self._fill_velocity_queue()
            self.invalidate_cache()
        return popped

    # -------------------------------------------------------------------------------------------- queries
    def _plan(self) -> _Plan:
        if self._plan_cache is not None:
            return self._plan_cache
        poses = self._flat(self._feet)  # {side: (x, y, yaw)} floats: this runs at every queue change
        inward = self.params.zmp_inward_offset
        kt: list[float] = []
        kz: list[tuple[float, float]] = []
        pre = []
        starts = []
        for step in self._queue:
            pre.append(dict(poses))
            starts.append(step.transit_start)
            support = _other(step.foot)
            sx, sy, syaw = poses[support]
            off = -inward * _side_sign(support)
            zs = (sx - off * math.sin(syaw), sy + off * math.cos(syaw))
            (lx, ly, _), (rx, ry, _) = poses["left"], poses["right"]
            kt += [step.transit_start, step.swing_start, step.swing_end]
            kz += [(0.5 * (lx + rx), 0.5 * (ly + ry)), zs, zs]
            x, y = step.pos.tolist()
            poses[step.foot] = (x, y, step.yaw)
            (lx, ly, _), (rx, ry, _) = poses["left"], poses["right"]
            kt.append(step.transit_end)
            kz.append((0.5 * (lx + rx), 0.5 * (ly + ry)))
        if not kt:
            (lx, ly, _), (rx, ry, _) = poses["left"], poses["right"]
            kt, kz = [0.0, 1.0], [(0.5 * (lx + rx), 0.5 * (ly + ry))] * 2
        # Drop knots at the time of the previous one (a step's transit_end is the next one's transit_start).
        keep = [0] + [i for i in range(1, len(kt)) if kt[i] > kt[i - 1] + 1e-12]
        if len(keep) == 1:
            kt, kz, keep = [kt[0], kt[0] + 1.0], [kz[0], kz[0]], [0, 1]
        knot_t = np.array([kt[i] for i in keep])
        knot_z = np.array([kz[i] for i in keep])
        pre.append(dict(poses))  # poses after the last step
        self._plan_cache = _Plan(
            starts=starts,
            pre=pre,
            knot_t=knot_t,
            knot_z=knot_z,
            knot_dz=np.diff(knot_z, axis=0),
            knot_inv_dt=1.0 / np.diff(knot_t),
        )
        return self._plan_cache

    def zmp_reference_at(self, t: np.ndarray) -> np.ndarray:
        """Evaluate the reference ZMP at arbitrary times (vectorised, no cache).

        Args:
            t: Times (n,) [s].

        Returns:
            Reference ZMP (n, 2) [m].
        """
        plan = self._plan()
        t = np.atleast_1d(np.asarray(t, dtype=float))
        idx = np.searchsorted(plan.knot_t, t, side="right")
        idx -= 1
        np.clip(idx, 0, plan.knot_t.shape[0] - 2, out=idx)
        s = t - plan.knot_t.take(idx)
        s *= plan.knot_inv_dt.take(idx)
        np.clip(s, 0.0, 1.0, out=s)
        # take() is ~2x faster than fancy indexing here (this runs at every queue change).
        return plan.knot_z.take(idx, axis=0) + plan.knot_dz.take(idx, axis=0) * _smoothstep(s)[..., None]

    def zmp_reference(self, t_start: float, n: int, dt: float) -> np.ndarray:
        """Reference ZMP at ``t_start + i * dt`` for i < n, as a read-only (n, 2) [m] array.

        The reference is evaluated on a grid (origin ``t_start``, spacing ``dt``, ``n + 500`` samples, or up
        to ``n`` samples past the last knot) when the queue has changed or the window runs off the grid; other
        calls (``t_start`` a multiple of ``dt`` from the origin, within 1e-3 dt) return a slice of it. Called
        once per tick with n = 1000 this costs about a microsecond, plus one ~1500-sample evaluation per 500
        ticks or queue change.

        Args:
            t_start: Time of the first sample [s].
            n: Number of samples (>= 1).
            dt: Sample spacing [s] (> 0).
        """
        if not (isinstance(n, int | np.integer) and n >= 1):
            raise TactError(f"n={n!r} is not allowed: it must be an int >= 1")
        if not dt > 0:
            raise TactError(f"dt={dt!r} is not allowed: it must be > 0 [s]")
        grid = self._grid
        if grid is not None and dt == self._grid_dt and n <= self._grid_pad:
            k_float = (t_start - self._grid_t0) / dt
            k = round(k_float)
            if k >= 0 and abs(k_float - k) < 1e-3:
                m = grid.shape[0]
                if k + n <= m:
                    return grid[k : k + n]
                if self._grid_tail:  # the grid ends n samples into the constant part after the last knot
                    return grid[m - n :]
        plan = self._plan()
        n_knots = max(0, math.ceil((plan.knot_t[-1] - t_start) / dt)) + 1  # samples up to the last knot
        m = min(n + _GRID_EXTRA, n_knots + n)
        grid = self.zmp_reference_at(t_start + dt * np.arange(m))
        grid.setflags(write=False)
        self._grid, self._grid_t0, self._grid_dt, self._grid_pad = grid, float(t_start), float(dt), int(n)
        self._grid_tail = m == n_knots + n
        return grid[:n]

    def _locate(self, t: float) -> int:
        """Index of the queued step whose transit interval contains t, or -1 before the first, len after."""
        plan = self._plan()
        i = bisect.bisect_right(plan.starts, t) - 1
        if i < 0:
            return -1
        if t < self._queue[i].transit_end:
            return i
        return len(self._queue)

    def phase(self, t: float) -> str:
        """Support phase at ``t``: ``'double'``, ``'left_support'`` or ``'right_support'``."""
        i = self._locate(t)
        if 0 <= i < len(self._queue):
            step = self._queue[i]
            if step.swing_start <= t < step.swing_end:
                return "right_support" if step.foot == "left" else "left_support"
        return "double"

    def support_weights(self, t: float) -> dict[str, float]:
        """Shares of the vertical load ``{'left': w, 'right': 1 - w}`` at ``t``, for the wrench distribution.

        ``w`` is 0.5 in double support at rest and follows the ZMP reference's timing: smoothstep from 0.5 to
        1 (0 when the left foot swings) between ``transit_start`` and ``swing_start``, held during the swing,
        and back to 0.5 between ``swing_end`` and ``transit_end`` (BWC ``leftFootSupportRatio`` ramps linearly
        instead).
        """
        i = self._locate(t)
        w = 0.5
        if 0 <= i < len(self._queue):
            step = self._queue[i]
            target = 0.0 if step.foot == "left" else 1.0
            if t < step.swing_start:
                s = (t - step.transit_start) / (step.swing_start - step.transit_start)
            elif t < step.swing_end:
                s = 1.0
            else:
                s = (step.transit_end - t) / (step.transit_end - step.swing_end)
            s = min(max(s, 0.0), 1.0)
            w = 0.5 + (target - 0.5) * _smoothstep(s)
        return {"left": w, "right": 1.0 - w}

    def foot_poses(self, t: float) -> dict[str, tuple[np.ndarray, float]]:
        """Planned foot poses at ``t`` ``{side: (pos (3,) [m], yaw [rad])}``.

        During a swing the horizontal pose follows a quintic (zero velocity and acceleration at both ends)
        from the lift-off to the landing pose, and the height is ``64 swing_height s^3 (1 - s)^3`` (apex
        ``swing_height`` at mid-swing, zero velocity and acceleration at lift-off and touch-down), ``s`` the
        swing progress.
        """
        return {side: (np.array([x, y, z]), yaw) for side, (x, y, z, yaw) in self.foot_pose_floats(t).items()}

    def foot_pose_floats(self, t: float) -> dict[str, tuple[float, float, float, float]]:
        """:meth:`foot_poses` as ``{side: (x [m], y [m], z [m], yaw [rad])}`` floats (the hot path).

        Args:
            t: Time [s].
        """
        plan = self._plan()
        i = self._locate(t)
        if i < 0:
            poses, swing = plan.pre[0] if plan.pre else self._flat(self._feet), None
        elif i >= len(self._queue):
            poses, swing = plan.pre[-1], None
        else:
            step = self._queue[i]
            if t < step.swing_start:
                poses, swing = plan.pre[i], None
            elif t >= step.swing_end:
                poses, swing = plan.pre[i + 1], None
            else:
                poses, swing = plan.pre[i], step
        out = {side: (x, y, 0.0, yaw) for side, (x, y, yaw) in poses.items()}
        if swing is not None:
            s = (t - swing.swing_start) / (swing.swing_end - swing.swing_start)
            h = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
            x0, y0, yaw0 = poses[swing.foot]
            x1, y1 = swing.pos.tolist()
            z = 64.0 * self.params.swing_height * (s * (1.0 - s)) ** 3
            out[swing.foot] = (
                x0 + (x1 - x0) * h,
                y0 + (y1 - y0) * h,
                z,
                _wrap(yaw0 + _wrap(swing.yaw - yaw0) * h),
            )
        return out
