r"""Tactile admittance on the arm IK targets (paper §III-B, Fig. sim-result (F)).

When a skin patch on a wrist or forearm is pressed, the IK target of that arm segment is shifted so that the
arm yields: along the patch's *inward* normal (the direction the environment pushes), in proportion to the
normal pressure, saturated, and smoothed by a first-order lag. Per patch with outward unit normal :math:`n`
and contact force :math:`f` exerted *on the robot* by the environment:

.. math::

    p = \max(0, -f \cdot n - p_0), \qquad \delta = -k\,p\,n

(:math:`p_0` the dead band, :math:`k` the gain). The shifts of all handled patches are distributed to the
targets with the weights of ``PATCH_SEGMENTS`` (below), summed per target, clipped to a norm of ``max_shift``
and then low-passed with time constant ``tau``. Because the lag output is a convex combination of clipped
inputs, it never exceeds ``max_shift`` either.

Segment rules (``PATCH_SEGMENTS`` is the one table that names the patches):

- ``wrist`` patch: the whole shift goes to that side's wrist target.
- ``forearm`` patch: the shift is split between the elbow and wrist targets by the contact's fraction ``lam``
  along the forearm, elbow ``(1 - lam)``, wrist ``lam`` (a contact at the elbow moves only the elbow target).
  ``lam`` is the projection of the patch's contact point onto the elbow->wrist segment when the current elbow
  and wrist positions are passed as ``arm_points``, else ``AdmittanceParams.forearm_split``.
- ``upper_arm`` patch: the full shift goes to both the elbow and the wrist target (the forearm is carried
  along while the shoulder stays); not in the default ``patches``.
- ``chest``: no arm target; it cannot be listed in ``patches``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from lerobot_tact.envs import names
from lerobot_tact.errors import TactError

from .lag_filter import FirstOrderLag
from .retargeting import TARGET_NAMES

PATCH_SEGMENTS: dict[str, tuple[str, str] | None] = {
    "chest": None,
    "l_upper_arm_a": ("l", "upper_arm"),
    "l_upper_arm_b": ("l", "upper_arm"),
    "r_upper_arm_a": ("r", "upper_arm"),
    "r_upper_arm_b": ("r", "upper_arm"),
    "l_forearm_a": ("l", "forearm"),
    "l_forearm_b": ("l", "forearm"),
    "r_forearm_a": ("r", "forearm"),
    "r_forearm_b": ("r", "forearm"),
    "l_wrist": ("l", "wrist"),
    "r_wrist": ("r", "wrist"),
}
"""Skin patch name -> (side prefix, arm segment), or None for patches without an arm IK target."""

PATCH_NAMES = tuple(PATCH_SEGMENTS)
"""The 11 skin patches."""

HANDLED_PATCHES = tuple(name for name, seg in PATCH_SEGMENTS.items() if seg is not None)
"""Patches that have an arm IK target and may be listed in ``AdmittanceParams.patches``."""

DEFAULT_PATCHES = tuple(
    name for name, seg in PATCH_SEGMENTS.items() if seg is not None and seg[1] != "upper_arm"
)
"""Wrist and forearm patches (paper: "when pressure is detected by the tactile sensor at the wrist ...")."""


@dataclass(frozen=True)
class AdmittanceParams:
    """Parameters of the tactile admittance.

    Attributes:
        gain: target shift per unit normal pressure [m/N] (or [m] per unit intensity for intensity inputs).
        max_shift: saturation of each target's shift norm [m].
        tau: time constant of the first-order lag on the shift [s] (0: none).
        deadband: normal pressure ignored before the shift starts [N] (or intensity units).
        forearm_split: fraction of a forearm patch's shift given to the wrist target when the arm points are
            not passed [-], in [0, 1].
        enabled: False makes every shift zero [-].
        patches: skin patches the admittance acts on [-], a subset of ``HANDLED_PATCHES``.
    """

    gain: float = 1.0e-3
    max_shift: float = 0.04
    tau: float = 0.05
    deadband: float = 0.0
    forearm_split: float = 0.5
    enabled: bool = True
    patches: tuple[str, ...] = DEFAULT_PATCHES

    def __post_init__(self) -> None:
        for name in ("gain", "max_shift", "tau", "deadband"):
            v = getattr(self, name)
            if not _is_number(v) or not np.isfinite(v) or v < 0:
                raise TactError(f"AdmittanceParams.{name} = {v!r}; valid: a finite number >= 0")
        if not _is_number(self.forearm_split) or not 0.0 <= self.forearm_split <= 1.0:
            raise TactError(
                f"AdmittanceParams.forearm_split = {self.forearm_split!r}; valid: a number in [0, 1]"
            )
        if not isinstance(self.enabled, bool | np.bool_):
            raise TactError(f"AdmittanceParams.enabled = {self.enabled!r}; valid: True or False")
        if isinstance(self.patches, str):
            raise TactError(f"AdmittanceParams.patches = {self.patches!r}; valid: a tuple of patch names")
        patches = tuple(self.patches)
        bad = [p for p in patches if p not in HANDLED_PATCHES]
        if bad:
            raise TactError(f"AdmittanceParams.patches has {bad}; valid: any of {', '.join(HANDLED_PATCHES)}")
        if len(set(patches)) != len(patches):
            raise TactError(f"AdmittanceParams.patches = {patches} repeats a patch; valid: distinct names")
        object.__setattr__(self, "patches", patches)


def _is_number(v: object) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


class TactileAdmittance:
    """Shifts the elbow/wrist IK targets away from skin pressure (module docstring for the law).

    Args:
        params: parameters (default ``AdmittanceParams()``).
    """

    def __init__(self, params: AdmittanceParams | None = None) -> None:
        self.params = AdmittanceParams() if params is None else params
        if not isinstance(self.params, AdmittanceParams):
            raise TactError(f"params is a {type(self.params).__name__}; valid: AdmittanceParams or None")
        self._lag = FirstOrderLag(self.params.tau)
        self.reset()

    def reset(self) -> None:
        """Zero the filtered shifts."""
        self._lag.reset(np.zeros((len(TARGET_NAMES), 3)))

    def raw_shifts(
        self,
        patch_wrenches: Mapping[str, tuple[ArrayLike, ArrayLike, ArrayLike]],
        arm_points: Mapping[str, ArrayLike] | None = None,
    ) -> np.ndarray:
        """Unfiltered, saturated shifts, (4, 3) [m] in the order of ``TARGET_NAMES``, in the wrench frame.

        Args:
            patch_wrenches: see ``update``.
            arm_points: see ``update``.

        Returns:
            (4, 3) shifts.
        """
        p = self.params
        shifts = np.zeros((len(TARGET_NAMES), 3))
        if not isinstance(patch_wrenches, Mapping):
            raise TactError(
                f"patch_wrenches is a {type(patch_wrenches).__name__}; valid: a mapping patch -> wrench"
            )
        unknown = [name for name in patch_wrenches if name not in PATCH_SEGMENTS]
        if unknown:
            raise TactError(f"unknown skin patches {unknown}; valid: {', '.join(PATCH_NAMES)}")
        if arm_points is not None:
            bad = [name for name in arm_points if name not in TARGET_NAMES]
            if bad:
                raise TactError(f"arm_points has {bad}; valid: {', '.join(TARGET_NAMES)}")
        if not p.enabled:
            return shifts
        for name in p.patches:
            if name not in patch_wrenches:
                continue
            force, normal, point = _check_wrench(name, patch_wrenches[name])
            pressure = max(0.0, -float(force @ normal) - p.deadband)
            if pressure == 0.0:
                continue
            shift = -p.gain * pressure * normal
            side, segment = PATCH_SEGMENTS[name]
            for target, weight in self._weights(side, segment, point, arm_points):
                shifts[TARGET_NAMES.index(target)] += weight * shift
        norms = np.linalg.norm(shifts, axis=1, keepdims=True)
        scale = np.minimum(1.0, p.max_shift / np.maximum(norms, 1e-300))
        return shifts * scale

    def update(
        self,
        patch_wrenches: Mapping[str, tuple[ArrayLike, ArrayLike, ArrayLike]],
        dt: float,
        arm_points: Mapping[str, ArrayLike] | None = None,
        rotation: ArrayLike | None = None,
    ) -> dict[str, np.ndarray]:
        """Advance the admittance by ``dt``.

        Args:
            patch_wrenches: ``{patch: (force (3,) [N], normal (3,), point (3,) [m])}``: the net contact force
                the environment exerts *on* the patch, the patch's outward normal (normalised here) and the
                contact point (centre of pressure), all in one frame (e.g. world). Patches may be missing (no
                contact); patches not in ``params.patches`` are ignored.
            dt: control period [s].
            arm_points: optional ``{"l_elbow" | "l_wrist" | "r_elbow" | "r_wrist": (3,) [m]}`` current
                positions in the wrenches' frame; with both points of a side, forearm contacts are split by
                their position.
            rotation: optional (3, 3) rotation from the wrenches' frame to the output frame (e.g.
                ``R_waist^T`` to express the shifts relative to the robot waist, like the IK targets).

        Returns:
            ``{target name: shift (3,) [m]}`` for all of ``TARGET_NAMES`` (zeros where nothing presses), ready
            for ``ArmTargets.shifted``.
        """
        raw = self.raw_shifts(patch_wrenches, arm_points)
        out = self._lag.update(raw, dt)
        if rotation is not None:
            R = np.asarray(rotation, dtype=float)
            if R.shape != (3, 3) or not np.all(np.isfinite(R)):
                raise TactError(
                    f"rotation has shape {R.shape} or non-finite values; valid: a finite (3, 3) rotation"
                )
            out = out @ R.T
        return {name: out[i].copy() for i, name in enumerate(TARGET_NAMES)}

    def _weights(
        self, side: str, segment: str, point: np.ndarray, arm_points: Mapping[str, ArrayLike] | None
    ) -> tuple[tuple[str, float], ...]:
        elbow, wrist = names.ELBOW_SITES[side], names.WRIST_SITES[side]
        if segment == "wrist":
            return ((wrist, 1.0),)
        if segment == "upper_arm":
            return ((elbow, 1.0), (wrist, 1.0))
        lam = self.params.forearm_split
        if arm_points is not None and elbow in arm_points and wrist in arm_points:
            e = np.asarray(arm_points[elbow], dtype=float)
            w = np.asarray(arm_points[wrist], dtype=float)
            if e.shape != (3,) or w.shape != (3,) or not (np.all(np.isfinite(e)) and np.all(np.isfinite(w))):
                raise TactError(
                    f"arm_points {elbow!r}, {wrist!r}: shapes {e.shape}, {w.shape}; valid: finite (3,) [m]"
                )
            seg = w - e
            length2 = float(seg @ seg)
            if length2 > 1e-12:
                lam = float(np.clip((point - e) @ seg / length2, 0.0, 1.0))
        return ((elbow, 1.0 - lam), (wrist, lam))


def _check_wrench(name: str, wrench: tuple[ArrayLike, ArrayLike, ArrayLike]) -> tuple[np.ndarray, ...]:
    try:
        force, normal, point = (np.asarray(x, dtype=float) for x in wrench)
    except (TypeError, ValueError):
        raise TactError(f"patch_wrenches[{name!r}] must be (force, normal, point); got {wrench!r}") from None
    if force.shape != (3,) or normal.shape != (3,) or point.shape != (3,):
        raise TactError(
            f"patch_wrenches[{name!r}]: shapes {force.shape}, {normal.shape}, {point.shape}; valid: (3,) each"
        )
    if not (np.all(np.isfinite(force)) and np.all(np.isfinite(normal)) and np.all(np.isfinite(point))):
        raise TactError(f"patch_wrenches[{name!r}] contains NaN or inf; valid: finite values")
    n = float(np.linalg.norm(normal))
    if n < 1e-9:
        raise TactError(f"patch_wrenches[{name!r}]: normal has norm {n:.3g}; valid: a non-zero (unit) vector")
    return force, normal / n, point
