r"""Kinematic retargeting: human elbow/wrist poses (the (26,) action) -> robot elbow/wrist IK targets.

Frames (docs/architecture.md §4, §6; HRC). Both waist frames are right-handed with x forward, y to the body's
left, z up, each attached to its own body: the *human waist frame* to the operator's waist tracker, the *robot
waist frame* to the robot's waist link. Positions are [m]. The *calibration frame* of a human arm is the human
waist frame in which the calibration postures were recorded; its rotation ``R`` takes vectors to the *aligned
frame*, where that arm's three reference postures point along x (forward), ``+y`` for the left arm / ``-y``
for the right arm (sideways) and z (up).

Mapping of one robot arm ``r`` driven by human arm ``h`` (``h = r``, or the opposite side when mirroring),
with the human shoulder centre ``s_h``, the robot shoulder centre ``S_r`` and ``M = diag(1, -1, 1)``:

.. math::

    u = k_{u,h} R_h (e_h - s_h), \quad f = k_{f,h} R_h (w_h - e_h)

    E_r = S_r + P u, \quad W_r = E_r + P f, \quad Q_r = P R_h Q_h P, \quad P = M \text{ if mirror else } I

where ``e``/``w`` are the elbow/wrist positions, ``Q`` the wrist rotations, ``k_u``/``k_f`` the
upper-arm/forearm scales (robot length / human length). Mirroring (the paper's left-right inversion; operator
facing the robot): the human's right arm drives the robot's left arm and vice versa, positions map (x, y, z)
-> (x, -y, z), rotations ``R -> M R M`` (rpy (r, p, y) -> (-r, p, -y)) and the grip triggers swap. The
mirrored wrist frames are therefore mirror images of each other: the robot's left and right wrist frames are
assumed to be defined mirror-symmetrically.

Grips: the action's ``l_grip``/``r_grip`` are trigger values in [0, 1] (0 released, 1 fully pulled); the
robot's gripper opening command is ``1 - trigger`` (HRC), clipped to [0, 1].

``Retargeter.inverse_map`` applies the same steps backwards, so ``map(inverse_map(t)) == t`` and
``inverse_map(map(a)) == a`` for actions whose rot6d columns are orthonormal and whose grips lie in [0, 1].
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from lerobot_tact.envs import names
from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACT_L_ELBOW,
    ACT_L_GRIP,
    ACT_L_WRIST,
    ACT_L_WRIST_ROT6D,
    ACT_R_ELBOW,
    ACT_R_GRIP,
    ACT_R_WRIST,
    ACT_R_WRIST_ROT6D,
    ACTION_DIM,
)

from .rotations import (
    is_rotation,
    matrix_from_rot6d,
    mirror_point,
    mirror_rotation,
    rot6d_from_matrix,
)

SIDES = names.SIDE_KEYS
"""Arm sides ``('left', 'right')``, the keys of every per-side mapping in this module."""

SIDE_PREFIX = names.SIDE_PREFIXES
"""Prefix of a side in feature, target and patch names (``'left'`` -> ``'l'``)."""

TARGET_NAMES = names.ARM_TARGET_SITES
"""Names of the four position IK targets (keys of ``ArmTargets.positions()`` and of admittance shifts): the
elbow and wrist sites."""

POSTURES = ("forward", "sideways", "up")
"""The three calibration postures (straight arm), in the order of the aligned axes x, +-y, z."""

CALIBRATION_FORMAT = "lerobot_tact.calibration"
CALIBRATION_VERSION = 1

DEFAULT_SCALE = 0.8
"""Upper-arm and forearm scale before calibration (HRC default, docs/architecture.md §6)."""

_OTHER = {"left": "right", "right": "left"}
_ACTION_SLICES = {
    "left": (ACT_L_ELBOW, ACT_L_WRIST, ACT_L_WRIST_ROT6D, ACT_L_GRIP),
    "right": (ACT_R_ELBOW, ACT_R_WRIST, ACT_R_WRIST_ROT6D, ACT_R_GRIP),
}
_SIDEWAYS_SIGN = {"left": 1.0, "right": -1.0}


def _vec3(value: ArrayLike, name: str) -> tuple[float, float, float]:
    a = np.asarray(value, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise TactError(f"{name} = {value!r}; valid: 3 finite numbers [m]")
    return (float(a[0]), float(a[1]), float(a[2]))


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise TactError(f"{name} = {value!r}; valid: a finite number > 0")
    return v


def _check_sides(mapping: Mapping[str, Any], name: str) -> None:
    if not isinstance(mapping, Mapping) or set(mapping) != set(SIDES):
        keys = sorted(mapping) if isinstance(mapping, Mapping) else type(mapping).__name__
        raise TactError(f"{name} has keys {keys}; valid: exactly {list(SIDES)}")


def other_side(side: str) -> str:
    """The opposite side.

    Args:
        side: ``"left"`` or ``"right"``.

    Returns:
        ``"right"`` or ``"left"``.
    """
    if side not in _OTHER:
        raise TactError(f"unknown side {side!r}; valid: {', '.join(SIDES)}")
    return _OTHER[side]


@dataclass(frozen=True)
class ArmModel:
    """Geometry of one arm (robot or human), relative to its own waist frame.

    Attributes:
        shoulder: shoulder centre relative to the waist, (3,) [m] (stored as a tuple).
        upper_arm_length: shoulder centre to elbow [m].
        forearm_length: elbow to wrist [m].
    """

    shoulder: tuple[float, float, float]
    upper_arm_length: float
    forearm_length: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "shoulder", _vec3(self.shoulder, "ArmModel.shoulder"))
        object.__setattr__(
            self, "upper_arm_length", _positive(self.upper_arm_length, "ArmModel.upper_arm_length [m]")
        )
        object.__setattr__(
            self, "forearm_length", _positive(self.forearm_length, "ArmModel.forearm_length [m]")
        )

    def mirrored(self) -> ArmModel:
        """The same arm mirrored across the sagittal plane (the other side of a symmetric body)."""
        return ArmModel(tuple(mirror_point(self.shoulder)), self.upper_arm_length, self.forearm_length)


DEFAULT_HUMAN_ARMS = {
    "left": ArmModel(shoulder=(0.0, 0.18, 0.38), upper_arm_length=0.30, forearm_length=0.27),
    "right": ArmModel(shoulder=(0.0, -0.18, 0.38), upper_arm_length=0.30, forearm_length=0.27),
}
"""Default human profile relative to a waist tracker on the belt (about a 1.75 m adult: glenohumeral centres
0.36 m apart and 0.38 m above the belt; shoulder-elbow 0.30 m, elbow-wrist 0.27 m). Used before
calibration."""


@dataclass(frozen=True)
class ArmCalibration:
    """Calibration of one human arm.

    Attributes:
        shoulder: human shoulder centre relative to the human waist, (3,) [m].
        rotation: (3, 3) rotation [-] from the human calibration frame to the aligned frame (module
            docstring), stored as a tuple of rows.
        upper_arm_scale: robot upper-arm length / human upper-arm length [-].
        forearm_scale: robot forearm length / human forearm length [-].
    """

    shoulder: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    upper_arm_scale: float = DEFAULT_SCALE
    forearm_scale: float = DEFAULT_SCALE

    def __post_init__(self) -> None:
        object.__setattr__(self, "shoulder", _vec3(self.shoulder, "ArmCalibration.shoulder"))
        R = np.asarray(self.rotation, dtype=float)
        if R.shape != (3, 3) or not is_rotation(R, atol=1e-6):
            raise TactError(
                f"ArmCalibration.rotation = {self.rotation!r}; "
                "valid: a (3, 3) proper rotation (R^T R = I, det = +1)"
            )
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in row) for row in R))
        object.__setattr__(
            self, "upper_arm_scale", _positive(self.upper_arm_scale, "ArmCalibration.upper_arm_scale [-]")
        )
        object.__setattr__(
            self, "forearm_scale", _positive(self.forearm_scale, "ArmCalibration.forearm_scale [-]")
        )

    @property
    def rotation_matrix(self) -> np.ndarray:
        """(3, 3) rotation as an array."""
        return np.array(self.rotation)


def fit_arm(
    side_postures: Mapping[str, tuple[ArrayLike, ArrayLike]], side: str, refine: bool = True
) -> tuple[ArmModel, np.ndarray]:
    r"""Measure one human arm from its three straight-arm calibration postures.

    Each posture's samples are averaged (elbow and wrist separately) and define the line through the mean
    elbow along ``d = normalize(mean wrist - mean elbow)``. The shoulder centre is the least-squares
    intersection of the three lines, :math:`[\sum (I - d d^T)] s = \sum (I - d d^T) e` (HRC). The upper-arm
    length is then the mean elbow distance to the shoulder centre, the forearm length the mean elbow-wrist
    distance.

    With ``refine`` (default), that solution seeds a maximum-likelihood fit of the straight-arm model with
    isotropic tracker noise: one shoulder centre ``s``, one pair of lengths ``(L_u, L_f)`` shared by the three
    postures and one direction ``d_i`` per posture, minimising
    :math:`\sum_i n_i (|s + L_u d_i - \bar e_i|^2 + |s + (L_u + L_f) d_i - \bar w_i|^2)`. Using the shared
    lengths cuts the errors of the line intersection (synthetic operators, 1 cm tracker noise, 150 samples a
    posture, 400 arms: worst rotation error 0.30 deg instead of 0.78 deg, median shoulder error 1.2 mm
    instead of 2.1 mm).

    The rotation is the orthogonal Procrustes (Kabsch, determinant forced to +1) solution mapping the three
    directions onto x, ``+-y``, z.

    Args:
        side_postures: ``{"forward" | "sideways" | "up": (elbow, wrist)}``, each (3,) or (N, 3) samples [m]
            relative to the human waist.
        side: ``"left"`` or ``"right"`` (sets the sign of the sideways axis).
        refine: run the shared-length maximum-likelihood refinement.

    Returns:
        The measured human arm and the (3, 3) rotation from the calibration frame to the aligned frame.

    Raises:
        TactError: for missing postures, bad shapes, non-finite samples, a bent/collapsed arm (elbow on the
            wrist) or postures whose directions do not span 3-D.
    """
    other_side(side)
    if not isinstance(side_postures, Mapping) or set(side_postures) != set(POSTURES):
        keys = sorted(side_postures) if isinstance(side_postures, Mapping) else type(side_postures).__name__
        raise TactError(f"postures[{side!r}] has keys {keys}; valid: exactly {list(POSTURES)}")
    elbows, wrists, counts = [], [], []
    for name in POSTURES:
        try:
            e_raw, w_raw = side_postures[name]
        except (TypeError, ValueError) as exc:
            raise TactError(
                f"postures[{side!r}][{name!r}] must be a pair (elbow, wrist); got {exc}"
            ) from None
        e = np.atleast_2d(np.asarray(e_raw, dtype=float))
        w = np.atleast_2d(np.asarray(w_raw, dtype=float))
        if e.ndim != 2 or e.shape[1] != 3 or e.shape != w.shape or len(e) == 0:
            raise TactError(
                f"postures[{side!r}][{name!r}] has elbow shape {e.shape} and wrist shape {w.shape}; "
                "valid: equal shapes (3,) or (N, 3), N >= 1"
            )
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(w))):
            raise TactError(f"postures[{side!r}][{name!r}] contains NaN or inf; valid: finite positions [m]")
        e_mean, w_mean = e.mean(axis=0), w.mean(axis=0)
        length = float(np.linalg.norm(w_mean - e_mean))
        if length < 0.05:
            raise TactError(
                f"postures[{side!r}][{name!r}]: elbow-wrist distance {length:.3f} m; "
                "valid: > 0.05 m (straight arm)"
            )
        elbows.append(e_mean)
        wrists.append(w_mean)
        counts.append(len(e))
    E, W = np.stack(elbows), np.stack(wrists)  # (3, 3) rows: postures
    dirs = (W - E) / np.linalg.norm(W - E, axis=1, keepdims=True)
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for e, d in zip(E, dirs, strict=True):
        P = np.eye(3) - np.outer(d, d)  # projector orthogonal to the line
        A += P
        b += P @ e
    if np.linalg.cond(A) > 1e6:
        raise TactError(
            f"calibration postures of the {side} arm are (nearly) parallel (cond {np.linalg.cond(A):.3g}); "
            f"valid: {', '.join(POSTURES)} postures in three different directions"
        )
    shoulder = np.linalg.solve(A, b)
    upper = float(np.mean(np.linalg.norm(E - shoulder, axis=1)))
    forearm = float(np.mean(np.linalg.norm(W - E, axis=1)))
    if refine:
        shoulder, upper, forearm, dirs = _refine_arm(
            E, W, np.asarray(counts, float), shoulder, upper, forearm, dirs
        )
    T = np.diag([1.0, _SIDEWAYS_SIGN[side], 1.0])  # columns: the posture axes in the aligned frame
    U, _, Vt = np.linalg.svd(T @ dirs)  # T D^T with D = dirs^T, columns forward, sideways, up
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ fix @ Vt
    return ArmModel(tuple(shoulder), upper, forearm), R


def _refine_arm(
    E: np.ndarray,
    W: np.ndarray,
    counts: np.ndarray,
    shoulder: np.ndarray,
    upper: float,
    forearm: float,
    dirs: np.ndarray,
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """Shared-length straight-arm least squares (see ``fit_arm``); returns the seed if it does not improve."""
    weights = np.sqrt(counts)[:, None]

    def unpack(x: np.ndarray) -> tuple[np.ndarray, float, float, np.ndarray]:
        d = x[5:].reshape(3, 3)
        return x[:3], x[3], x[4], d / np.linalg.norm(d, axis=1, keepdims=True)

    def residuals(x: np.ndarray) -> np.ndarray:
        s, lu, lf, d = unpack(x)
        return np.concatenate(
            [(weights * (s + lu * d - E)).ravel(), (weights * (s + (lu + lf) * d - W)).ravel()]
        )

    x0 = np.concatenate([shoulder, [upper, forearm], dirs.ravel()])
    sol = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
    s, lu, lf, d = unpack(sol.x)
    if not (sol.success and np.all(np.isfinite(sol.x)) and lu > 0 and lf > 0) or sol.cost > 0.5 * np.sum(
        residuals(x0) ** 2
    ):
        return shoulder, upper, forearm, dirs
    return s, float(lu), float(lf), d


@dataclass(frozen=True)
class Calibration:
    """Calibration of both human arms (keys: the *human* side).

    Attributes:
        left: calibration of the human's left arm.
        right: calibration of the human's right arm.
        mirror: the mirror mode the scales were computed for (they compare each human arm with the robot arm
            it drives); ``None`` when they do not depend on it (the default calibration, or a symmetric
            robot).
    """

    left: ArmCalibration
    right: ArmCalibration
    mirror: bool | None = None

    def __post_init__(self) -> None:
        for side in SIDES:
            if not isinstance(getattr(self, side), ArmCalibration):
                raise TactError(
                    f"Calibration.{side} is a {type(getattr(self, side)).__name__}; valid: ArmCalibration"
                )
        if self.mirror not in (None, True, False):
            raise TactError(f"Calibration.mirror = {self.mirror!r}; valid: None, True, False")

    def side(self, side: str) -> ArmCalibration:
        """Calibration of the human arm on ``side``."""
        other_side(side)
        return getattr(self, side)

    @classmethod
    def default(
        cls, human_arms: Mapping[str, ArmModel] | None = None, scale: float = DEFAULT_SCALE
    ) -> Calibration:
        """The calibration used before the operator is measured: identity rotation, scales 0.8.

        Args:
            human_arms: human profile giving the shoulder centres (default ``DEFAULT_HUMAN_ARMS``).
            scale: upper-arm and forearm scale [-].

        Returns:
            A side-agnostic calibration (``mirror=None``).
        """
        arms = DEFAULT_HUMAN_ARMS if human_arms is None else human_arms
        _check_sides(arms, "human_arms")
        return cls(
            **{
                s: ArmCalibration(shoulder=arms[s].shoulder, upper_arm_scale=scale, forearm_scale=scale)
                for s in SIDES
            }
        )

    @classmethod
    def calibrate(
        cls,
        postures: Mapping[str, Mapping[str, tuple[ArrayLike, ArrayLike]]],
        robot_arms: Mapping[str, ArmModel],
        mirror: bool = True,
        refine: bool = True,
    ) -> Calibration:
        """Calibrate both human arms from the three reference postures (see ``fit_arm``).

        Args:
            postures: ``{side: {"forward" | "sideways" | "up": (elbow, wrist)}}`` keyed by the *human* side,
                each (3,) or (N, 3) samples [m] relative to the human waist, arm held straight.
            robot_arms: ``{side: ArmModel}`` of the robot.
            mirror: whether the calibration will drive the robot mirrored (sets which robot arm each human arm
                is compared with for the scales).
            refine: shared-length refinement of each arm's fit (``fit_arm``).

        Returns:
            The calibration, with ``mirror`` recorded.
        """
        _check_sides(postures, "postures")
        _check_sides(robot_arms, "robot_arms")
        arms = {}
        for side in SIDES:
            human, R = fit_arm(postures[side], side, refine=refine)
            robot = robot_arms[other_side(side) if mirror else side]
            arms[side] = ArmCalibration(
                shoulder=human.shoulder,
                rotation=R,
                upper_arm_scale=robot.upper_arm_length / human.upper_arm_length,
                forearm_scale=robot.forearm_length / human.forearm_length,
            )
        return cls(left=arms["left"], right=arms["right"], mirror=bool(mirror))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (``format``, ``version``, ``mirror``, then one entry per side)."""
        out: dict[str, Any] = {
            "format": CALIBRATION_FORMAT,
            "version": CALIBRATION_VERSION,
            "mirror": self.mirror,
        }
        for side in SIDES:
            c = self.side(side)
            out[side] = {
                "shoulder": list(c.shoulder),
                "rotation": [list(row) for row in c.rotation],
                "upper_arm_scale": c.upper_arm_scale,
                "forearm_scale": c.forearm_scale,
            }
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Calibration:
        """Inverse of ``to_dict``."""
        if data.get("format") != CALIBRATION_FORMAT or data.get("version") != CALIBRATION_VERSION:
            raise TactError(
                f"not a calibration: format {data.get('format')!r} version {data.get('version')!r}; "
                f"valid: format {CALIBRATION_FORMAT!r} version {CALIBRATION_VERSION}"
            )
        try:
            arms = {
                side: ArmCalibration(
                    shoulder=data[side]["shoulder"],
                    rotation=data[side]["rotation"],
                    upper_arm_scale=data[side]["upper_arm_scale"],
                    forearm_scale=data[side]["forearm_scale"],
                )
                for side in SIDES
            }
        except KeyError as exc:
            raise TactError(
                f"calibration lacks key {exc}; "
                "valid per side: shoulder, rotation, upper_arm_scale, forearm_scale"
            ) from None
        return cls(left=arms["left"], right=arms["right"], mirror=data.get("mirror"))

    def save(self, path: str | os.PathLike) -> None:
        """Write the calibration as JSON to ``path``."""
        with open(path, "w", encoding="utf-8") as f:
            json.dump(self.to_dict(), f, indent=2)
            f.write("\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Calibration:
        """Read a calibration written by ``save``."""
        with open(path, encoding="utf-8") as f:
            return cls.from_dict(json.load(f))


@dataclass(frozen=True, eq=False)
class ArmTarget:
    """IK targets of one robot arm, relative to the robot waist frame.

    Attributes:
        elbow: elbow position (..., 3) [m].
        wrist: wrist position (..., 3) [m].
        wrist_rot: wrist orientation (..., 3, 3) [-].
        gripper_opening: gripper opening command (...) in [0, 1] (1 = open).
    """

    elbow: np.ndarray
    wrist: np.ndarray
    wrist_rot: np.ndarray
    gripper_opening: np.ndarray


@dataclass(frozen=True, eq=False)
class ArmTargets:
    """IK targets of both robot arms (keys: the *robot* side).

    Attributes:
        left: targets of the robot's left arm.
        right: targets of the robot's right arm.
    """

    left: ArmTarget
    right: ArmTarget

    def side(self, side: str) -> ArmTarget:
        """Targets of the robot arm on ``side``."""
        other_side(side)
        return getattr(self, side)

    def positions(self) -> dict[str, np.ndarray]:
        """Position targets by name (``TARGET_NAMES``), each (..., 3) [m] in the robot waist frame."""
        out = {}
        for s in SIDES:
            p, t = SIDE_PREFIX[s], self.side(s)
            out[names.ELBOW_SITES[p]] = t.elbow
            out[names.WRIST_SITES[p]] = t.wrist
        return out

    def shifted(self, shifts: Mapping[str, ArrayLike]) -> ArmTargets:
        """Copy with position offsets added, e.g. the admittance shifts.

        Args:
            shifts: ``{target name: (..., 3) offset [m]}``, a subset of ``TARGET_NAMES``, in the robot waist
                frame.

        Returns:
            New targets; rotations and gripper commands are unchanged.
        """
        unknown = set(shifts) - set(TARGET_NAMES)
        if unknown:
            raise TactError(f"unknown target names {sorted(unknown)}; valid: {', '.join(TARGET_NAMES)}")
        sides = {}
        for s in SIDES:
            t = self.side(s)
            p = SIDE_PREFIX[s]
            sides[s] = ArmTarget(
                elbow=t.elbow + np.asarray(shifts.get(names.ELBOW_SITES[p], 0.0), dtype=float),
                wrist=t.wrist + np.asarray(shifts.get(names.WRIST_SITES[p], 0.0), dtype=float),
                wrist_rot=t.wrist_rot,
                gripper_opening=t.gripper_opening,
            )
        return ArmTargets(**sides)


def mirror_action(action: ArrayLike) -> np.ndarray:
    """Mirror a human action across the sagittal plane: swap arms, (x, y, z) -> (x, -y, z), ``R -> M R M``.

    An involution: ``mirror_action(mirror_action(a)) == a``.

    Args:
        action: (..., 26) action.

    Returns:
        (..., 26) mirrored action.
    """
    a = _check_action(action)
    out = np.empty_like(a)
    for side in SIDES:
        e, w, r6, g = _ACTION_SLICES[side]
        e2, w2, r62, g2 = _ACTION_SLICES[other_side(side)]
        out[..., e2] = mirror_point(a[..., e])
        out[..., w2] = mirror_point(a[..., w])
        # M [c0, c1, c2] M = [M c0, -M c1, M c2]: the rot6d columns mirror with the second one negated.
        out[..., r62] = np.concatenate(
            [mirror_point(a[..., r6][..., :3]), -mirror_point(a[..., r6][..., 3:])], -1
        )
        out[..., g2] = a[..., g]
    return out


def rest_action(human_arms: Mapping[str, ArmModel] | None = None) -> np.ndarray:
    """A neutral human pose: upper arms hanging straight down, forearms pointing forward, triggers released.

    Args:
        human_arms: human profile (default ``DEFAULT_HUMAN_ARMS``).

    Returns:
        (26,) action with identity wrist rotations.
    """
    arms = DEFAULT_HUMAN_ARMS if human_arms is None else human_arms
    _check_sides(arms, "human_arms")
    a = np.zeros(ACTION_DIM)
    for side in SIDES:
        e, w, r6, g = _ACTION_SLICES[side]
        arm = arms[side]
        elbow = np.asarray(arm.shoulder) + np.array([0.0, 0.0, -arm.upper_arm_length])
        a[e] = elbow
        a[w] = elbow + np.array([arm.forearm_length, 0.0, 0.0])
        a[r6] = rot6d_from_matrix(np.eye(3))
        a[g] = 0.0
    return a


class Retargeter:
    """Maps human elbow/wrist poses (the action) to robot IK targets and back (module docstring for the math).

    Args:
        robot_arms: ``{"left" | "right": ArmModel}`` of the robot (shoulder centres relative to the robot
            waist).
        calibration: human calibration (default ``Calibration.default()``).
        mirror: left-right inversion (the paper's setup: operator facing the robot).

    Raises:
        TactError: for missing sides, or a calibration whose scales were computed for the other mirror mode.
    """

    def __init__(
        self, robot_arms: Mapping[str, ArmModel], calibration: Calibration | None = None, mirror: bool = True
    ) -> None:
        _check_sides(robot_arms, "robot_arms")
        for side in SIDES:
            if not isinstance(robot_arms[side], ArmModel):
                raise TactError(
                    f"robot_arms[{side!r}] is a {type(robot_arms[side]).__name__}; valid: ArmModel"
                )
        calibration = Calibration.default() if calibration is None else calibration
        if not isinstance(calibration, Calibration):
            raise TactError(f"calibration is a {type(calibration).__name__}; valid: Calibration or None")
        if calibration.mirror is not None and calibration.mirror != bool(mirror):
            raise TactError(
                f"calibration was computed for mirror={calibration.mirror} "
                f"but the retargeter has mirror={mirror}; "
                f"valid: recalibrate with mirror={mirror}, or use mirror={calibration.mirror}"
            )
        self.robot_arms = dict(robot_arms)
        self.calibration = calibration
        self.mirror = bool(mirror)

    def source_side(self, robot_side: str) -> str:
        """The human side that drives ``robot_side``."""
        opposite = other_side(robot_side)
        return opposite if self.mirror else robot_side

    def map(self, action: ArrayLike) -> ArmTargets:
        """Human poses -> robot IK targets.

        Args:
            action: (..., 26) human elbow/wrist positions [m] and wrist rot6d relative to the human waist,
                then the grip triggers in [0, 1] (``lerobot_tact.features`` layout). The rot6d need not be
                orthonormal.

        Returns:
            Targets relative to the robot waist, with leading dimensions of ``action``.
        """
        a = _check_action(action)
        sides = {}
        for robot_side in SIDES:
            h = self.source_side(robot_side)
            cal = self.calibration.side(h)
            R = cal.rotation_matrix
            e_sl, w_sl, r6_sl, g_sl = _ACTION_SLICES[h]
            e_h, w_h = a[..., e_sl], a[..., w_sl]
            u = cal.upper_arm_scale * ((e_h - np.asarray(cal.shoulder)) @ R.T)
            f = cal.forearm_scale * ((w_h - e_h) @ R.T)
            Q = R @ matrix_from_rot6d(a[..., r6_sl])
            if self.mirror:
                u, f, Q = mirror_point(u), mirror_point(f), mirror_rotation(Q)
            elbow = np.asarray(self.robot_arms[robot_side].shoulder) + u
            sides[robot_side] = ArmTarget(
                elbow=elbow,
                wrist=elbow + f,
                wrist_rot=Q,
                gripper_opening=1.0 - np.clip(a[..., g_sl], 0.0, 1.0),
            )
        return ArmTargets(**sides)

    def inverse_map(self, targets: ArmTargets) -> np.ndarray:
        """Robot IK targets -> the human poses that ``map`` sends to them.

        Args:
            targets: robot targets (e.g. a scripted robot-space plan), any common leading dimensions.

        Returns:
            (..., 26) action (human poses relative to the human waist, grip triggers ``1 - opening``).
        """
        if not isinstance(targets, ArmTargets):
            raise TactError(f"targets is a {type(targets).__name__}; valid: ArmTargets")
        parts = {}
        for robot_side in SIDES:
            t = targets.side(robot_side)
            elbow, wrist = np.asarray(t.elbow, dtype=float), np.asarray(t.wrist, dtype=float)
            rot = np.asarray(t.wrist_rot, dtype=float)
            if elbow.shape[-1:] != (3,) or wrist.shape != elbow.shape or rot.shape != elbow.shape + (3,):
                raise TactError(
                    f"targets.{robot_side}: elbow {elbow.shape}, wrist {wrist.shape}, wrist_rot {rot.shape}; "
                    "valid: (..., 3), (..., 3), (..., 3, 3) with equal leading dimensions"
                )
            h = self.source_side(robot_side)
            cal = self.calibration.side(h)
            R = cal.rotation_matrix
            u = elbow - np.asarray(self.robot_arms[robot_side].shoulder)
            f = wrist - elbow
            if self.mirror:
                u, f, rot = mirror_point(u), mirror_point(f), mirror_rotation(rot)
            e_h = np.asarray(cal.shoulder) + (u / cal.upper_arm_scale) @ R
            w_h = e_h + (f / cal.forearm_scale) @ R
            parts[h] = (
                e_h,
                w_h,
                rot6d_from_matrix(R.T @ rot),
                1.0 - np.asarray(t.gripper_opening, dtype=float),
            )
        batch = parts["left"][0].shape[:-1]
        out = np.empty(batch + (ACTION_DIM,))
        for h in SIDES:
            e_sl, w_sl, r6_sl, g_sl = _ACTION_SLICES[h]
            e_h, w_h, r6, g = parts[h]
            out[..., e_sl], out[..., w_sl], out[..., r6_sl], out[..., g_sl] = e_h, w_h, r6, g
        return out


def _check_action(action: ArrayLike) -> np.ndarray:
    a = np.asarray(action, dtype=float)
    if a.ndim < 1 or a.shape[-1] != ACTION_DIM:
        raise TactError(f"action has shape {a.shape}; valid: (..., {ACTION_DIM})")
    if not np.all(np.isfinite(a)):
        raise TactError(
            "action contains NaN or inf; valid: finite values (gate tracker data with TrackerGate)"
        )
    return a


__all__ = [
    "ArmCalibration",
    "ArmModel",
    "ArmTarget",
    "ArmTargets",
    "Calibration",
    "DEFAULT_HUMAN_ARMS",
    "DEFAULT_SCALE",
    "POSTURES",
    "Retargeter",
    "SIDES",
    "TARGET_NAMES",
    "fit_arm",
    "mirror_action",
    "other_side",
    "rest_action",
]
