"""Tracker validity gates and the engage ramp (HRC ``RosPoseManager::isValid`` and its 2 s enable ramp).

The gate watches a stream of human postures (the (26,) action layout: elbow/wrist positions and wrist rot6d
relative to the human waist, then the grip triggers) and decides how much of the live posture to pass on:

- A sample is invalid when it contains NaN/inf, when its time stamp goes backwards, when it is older than
  ``stale_after`` on arrival, when any elbow/wrist moved faster than ``max_speed`` since the previous finite
  sample, or when any elbow/wrist is farther than ``max_distance`` from the waist (the origin of the action's
  frame).
- The stream is stale when no valid sample arrived for more than ``stale_after``.

On an invalid sample or a stale stream the gate disengages at once: the weight drops to 0 and the gate holds
the posture it was commanding at that moment (``blend(held, last valid, weight)``, so nothing jumps). On the
next valid sample it re-engages by itself and ramps the weight from 0 to 1 over ``engage_ramp`` along a
smoothstep ``3 u^2 - 2 u^3`` (HRC ramps its task stiffness along a cubic), moving the command from the held
posture to the live one. Unlike HRC, which waits for the operator's enable button after a fault, re-engagement
is automatic.

The commanded posture is ``posture = blend(held, live)``: positions and triggers are interpolated linearly,
wrist rotations along the geodesic (slerp), re-encoded as rot6d.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACT_L_ELBOW,
    ACT_L_WRIST,
    ACT_L_WRIST_ROT6D,
    ACT_R_ELBOW,
    ACT_R_WRIST,
    ACT_R_WRIST_ROT6D,
    ACTION_DIM,
)

from .rotations import matrix_from_rot6d, rot6d_from_matrix, slerp

_POSITIONS = (ACT_L_ELBOW, ACT_L_WRIST, ACT_R_ELBOW, ACT_R_WRIST)
_ROT6D = (ACT_L_WRIST_ROT6D, ACT_R_WRIST_ROT6D)

REASONS = ("non_finite", "non_monotonic", "stale", "too_fast", "too_far")
"""Values of ``TrackerGate.reason`` after a disengagement."""


@dataclass(frozen=True)
class TrackerGateParams:
    """Validity thresholds (HRC defaults) and the engage ramp.

    Attributes:
        stale_after: data older than this disengage [s].
        max_speed: an elbow/wrist moving faster than this between samples disengages [m/s].
        max_distance: an elbow/wrist farther than this from the waist disengages [m].
        engage_ramp: duration of the smooth ramp from the held to the live posture on (re)engage [s].
    """

    stale_after: float = 3.0
    max_speed: float = 15.0
    max_distance: float = 2.0
    engage_ramp: float = 2.0

    def __post_init__(self) -> None:
        for name in ("stale_after", "max_speed", "max_distance"):
            v = getattr(self, name)
            if not (_is_number(v) and np.isfinite(v) and v > 0):
                raise TactError(f"TrackerGateParams.{name} = {v!r}; valid: a finite number > 0")
        v = self.engage_ramp
        if not (_is_number(v) and np.isfinite(v) and v >= 0):
            raise TactError(
                f"TrackerGateParams.engage_ramp = {v!r} [s]; valid: a finite number >= 0 (0: no ramp)"
            )


def _is_number(v: object) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def smoothstep(u: ArrayLike) -> np.ndarray:
    """``3 u^2 - 2 u^3`` on ``u`` clipped to [0, 1]: monotone, zero slope at both ends."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


class TrackerGate:
    """Validity gate with a hold-and-ramp clutch (module docstring).

    Args:
        params: thresholds (default ``TrackerGateParams()``).
    """

    def __init__(self, params: TrackerGateParams | None = None) -> None:
        self.params = TrackerGateParams() if params is None else params
        if not isinstance(self.params, TrackerGateParams):
            raise TactError(f"params is a {type(self.params).__name__}; valid: TrackerGateParams or None")
        self.reset()

    def reset(self, held: ArrayLike | None = None) -> None:
        """Forget the stream and disengage.

        Args:
            held: (26,) posture to hold until the first valid sample and to ramp from (e.g. the robot's
                current targets through ``Retargeter.inverse_map``). With None, the first valid sample is
                taken as held, so the first engagement has nothing to ramp from.
        """
        self._held = None if held is None else self._check_posture(held, "held")
        self._live: np.ndarray | None = None  # last valid sample
        self._live_stamp = -np.inf
        self._prev: np.ndarray | None = None  # previous finite sample, for the speed gate
        self._prev_stamp = -np.inf
        self._now: float | None = None
        self._engaged = False
        self._elapsed = 0.0
        self._weight = 0.0
        self.reason: str | None = None
        """Why the gate last disengaged (one of ``REASONS``), None if it never did."""

    @property
    def engaged(self) -> bool:
        """Whether live data are being followed (weight may still be ramping)."""
        return self._engaged

    @property
    def weight(self) -> float:
        """Current weight of the live posture in [0, 1]."""
        return self._weight

    @property
    def held(self) -> np.ndarray | None:
        """The held posture (26,), a copy."""
        return None if self._held is None else self._held.copy()

    @property
    def live(self) -> np.ndarray | None:
        """The last valid sample (26,), a copy; None when disengaged or before any valid sample."""
        return None if self._live is None or not self._engaged else self._live.copy()

    @property
    def posture(self) -> np.ndarray | None:
        """The posture to command (26,): ``blend(held, live)`` when engaged, else the held one (or None)."""
        if self._engaged:
            return self.blend(self._held, self._live)
        return self.held

    def blend(self, held: ArrayLike, live: ArrayLike, weight: float | None = None) -> np.ndarray:
        """Interpolate two postures: positions and triggers linearly, wrist rotations by slerp.

        Args:
            held: (..., 26) posture at weight 0.
            live: (..., 26) posture at weight 1.
            weight: blend weight in [0, 1] (default: the gate's current weight).

        Returns:
            (..., 26) blended posture (exactly ``held`` at 0 and ``live`` at 1).
        """
        w = self._weight if weight is None else float(weight)
        if not 0.0 <= w <= 1.0:
            raise TactError(f"blend weight = {weight!r}; valid: a number in [0, 1]")
        h = np.asarray(held, dtype=float)
        v = np.asarray(live, dtype=float)
        if h.shape[-1:] != (ACTION_DIM,) or v.shape[-1:] != (ACTION_DIM,):
            raise TactError(f"blend: held {h.shape}, live {v.shape}; valid: (..., {ACTION_DIM}) each")
        if w == 0.0:
            return np.broadcast_to(h, np.broadcast_shapes(h.shape, v.shape)).copy()
        if w == 1.0:
            return np.broadcast_to(v, np.broadcast_shapes(h.shape, v.shape)).copy()
        out = h + w * (v - h)
        for sl in _ROT6D:
            out[..., sl] = rot6d_from_matrix(
                slerp(matrix_from_rot6d(h[..., sl]), matrix_from_rot6d(v[..., sl]), w)
            )
        return out

    def update(self, t: float, poses: ArrayLike | None, dt: float, stamp: float | None = None) -> float:
        """Process one control tick.

        Args:
            t: current time [s], non-decreasing between calls.
            poses: (26,) sample received since the last call, or None when nothing new arrived.
            dt: control period since the last call [s]; the engage ramp advances by it.
            stamp: measurement time of ``poses`` [s] (default ``t``); a sample with the stamp of the previous
                one is a repeat and is ignored, one with an earlier stamp is invalid.

        Returns:
            The engaged weight in [0, 1].
        """
        t, dt = float(t), float(dt)
        if not (np.isfinite(t) and np.isfinite(dt) and dt >= 0.0):
            raise TactError(f"TrackerGate.update: t = {t!r}, dt = {dt!r} [s]; valid: finite, dt >= 0")
        if self._now is not None and t < self._now:
            raise TactError(
                f"TrackerGate.update: t = {t} < previous t = {self._now}; valid: non-decreasing time"
            )
        self._now = t
        ramp_dt = dt
        if poses is not None:
            sample = np.asarray(poses, dtype=float)
            if sample.shape != (ACTION_DIM,):
                raise TactError(
                    f"TrackerGate.update: poses has shape {sample.shape}; valid: ({ACTION_DIM},) or None"
                )
            s = t if stamp is None else float(stamp)
            if s != self._prev_stamp:
                reason = self._check(sample, s)
                if np.all(np.isfinite(sample)) and s > self._prev_stamp:
                    self._prev, self._prev_stamp = sample.copy(), s
                if reason is None:
                    self._live, self._live_stamp = sample.copy(), s
                    if not self._engaged:
                        self._engage()
                        ramp_dt = 0.0
                else:
                    self._disengage(reason)
        if self._engaged and t - self._live_stamp > self.params.stale_after:
            self._disengage("stale")
        if self._engaged:
            self._elapsed += ramp_dt
            ramp = self.params.engage_ramp
            self._weight = 1.0 if ramp == 0.0 else float(smoothstep(self._elapsed / ramp))
        return self._weight

    def _check(self, sample: np.ndarray, stamp: float) -> str | None:
        p = self.params
        if not (np.all(np.isfinite(sample)) and np.isfinite(stamp)):
            return "non_finite"
        if stamp < self._prev_stamp:
            return "non_monotonic"
        if self._now - stamp > p.stale_after:
            return "stale"
        pts = np.stack([sample[sl] for sl in _POSITIONS])
        if self._prev is not None:
            prev = np.stack([self._prev[sl] for sl in _POSITIONS])
            speed = np.linalg.norm(pts - prev, axis=1).max() / (stamp - self._prev_stamp)
            if speed > p.max_speed:
                return "too_fast"
        if np.linalg.norm(pts, axis=1).max() > p.max_distance:
            return "too_far"
        return None

    def _engage(self) -> None:
        if self._held is None:
            self._held = self._live.copy()
        self._engaged = True
        self._elapsed = 0.0
        self._weight = 0.0 if self.params.engage_ramp > 0 else 1.0

    def _disengage(self, reason: str) -> None:
        self.reason = reason
        if self._engaged:
            self._held = self.blend(self._held, self._live)
        self._engaged = False
        self._elapsed = 0.0
        self._weight = 0.0

    @staticmethod
    def _check_posture(x: ArrayLike, name: str) -> np.ndarray:
        a = np.array(x, dtype=float)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise TactError(f"{name} has shape {a.shape} or non-finite values; valid: finite ({ACTION_DIM},)")
        return a
