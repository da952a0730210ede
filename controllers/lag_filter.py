r"""First-order lag on IK targets (paper §III-B: time constant about 0.16 s).

Exact discretisation of :math:`\tau \dot x = x_{target} - x` for a target held over the step:

.. math::  x_{k+1} = x_k + \alpha (x_{target} - x_k), \quad \alpha = 1 - e^{-dt / \tau}

so a step reaches :math:`1 - e^{-1} \approx 63.2\,\%` at :math:`t = \tau` whatever ``dt`` is, and two steps of
``dt`` equal one step of ``2 dt``. ``tau = 0`` disables the lag (``x = x_target``).

Rotations (``RotationLag``) follow the same law on the geodesic: :math:`R \leftarrow R \exp(\alpha \log(R^T
R_{target}))` (slerp by ``alpha``), so the angle to a fixed target decays exactly as :math:`e^{-t/\tau}` about
a fixed axis and the result is always a rotation. Filtering rot6d and re-orthonormalising was rejected: its
angle response depends on the step size and it degenerates for a 180 degree step. The state is kept as unit
quaternions and the step is two MuJoCo calls (``mju_subQuat``, ``mju_quatIntegrate``): the same geodesic step
as :func:`~lerobot_tact.controllers.rotations.slerp` (equal to 1e-12, tested) at a tenth of the cost; the
numpy log/exp it replaced took 29 % of a 500 Hz controller tick.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from lerobot_tact.errors import TactError

DEFAULT_TAU = 0.16
"""Time constant of the retargeting lag [s] (paper §III-B)."""


def _check_tau(tau: float) -> float:
    t = float(tau)
    if not np.isfinite(t) or t < 0.0:
        raise TactError(f"tau = {tau!r} [s]; valid: a finite number >= 0 (0 disables the lag)")
    return t


def lag_alpha(tau: float, dt: float) -> float:
    """Blend factor of one exact first-order step.

    Args:
        tau: time constant [s], >= 0.
        dt: step [s], >= 0.

    Returns:
        ``1 - exp(-dt / tau)`` (1 when ``tau == 0``).
    """
    tau = _check_tau(tau)
    d = float(dt)
    if not np.isfinite(d) or d < 0.0:
        raise TactError(f"dt = {dt!r} [s]; valid: a finite number >= 0")
    if tau == 0.0:
        return 1.0
    return float(-np.expm1(-d / tau))


class _Lag:
    """Base of the lags: the blend factor, computed once per step size (a 500 Hz loop asks for the same).

    Subclasses set ``tau`` [s] and implement ``set_target`` and ``advance``; ``update`` is the two in one.
    """

    tau: float
    _key: tuple | None = None  # (tau, dt) of the cached factor
    _alpha_dt: float = 1.0

    def _alpha(self, dt: float) -> float:
        key = (self.tau, dt)
        if key != self._key:  # a bad tau or dt raises in lag_alpha, so it is never cached
            self._alpha_dt, self._key = lag_alpha(self.tau, dt), key
        return self._alpha_dt

    def set_target(self, target: ArrayLike) -> None:  # implemented by each lag
        raise NotImplementedError

    def advance(self, dt: float) -> np.ndarray:  # implemented by each lag
        raise NotImplementedError

    def update(self, target: ArrayLike, dt: float) -> np.ndarray:
        """Advance by ``dt`` towards ``target`` (held constant over the step): ``set_target`` + ``advance``.

        Args:
            target: target with the state's shape (rotations: (..., 3, 3)).
            dt: step [s], >= 0.

        Returns:
            The new output (a copy).
        """
        self._alpha(dt)  # a bad dt raises before the target is changed
        self.set_target(target)
        return self.advance(dt)


class FirstOrderLag(_Lag):
    """First-order lag on arrays of any shape (positions, gripper commands, ...).

    ``update(x_target, dt)`` is one step towards a target. A loop whose target changes less often than it
    steps (a 500 Hz controller tracking 10 Hz commands) calls :meth:`set_target` when the target changes and
    :meth:`advance` each step: the same arithmetic, with the target checked once instead of every step.

    Args:
        tau: time constant [s], >= 0 (0 passes the target through).
    """

    def __init__(self, tau: float = DEFAULT_TAU) -> None:
        self.tau = _check_tau(tau)
        self._x: np.ndarray | None = None
        self._target: np.ndarray | None = None

    @property
    def value(self) -> np.ndarray | None:
        """Current filter output (a copy), or None before the first ``reset``/``update``."""
        return None if self._x is None else self._x.copy()

    def reset(self, x: ArrayLike | None = None) -> None:
        """Set the state to ``x``; with None, the next step starts at its target (no transient)."""
        if x is None:
            self._x = None
            return
        x = np.array(x, dtype=float)
        if not np.all(np.isfinite(x)):
            raise TactError("FirstOrderLag.reset: x contains NaN or inf; valid: finite values")
        self._x = x

    def set_target(self, x_target: ArrayLike) -> None:
        """Set the target that the following :meth:`advance` calls move towards (held constant).

        Raises:
            TactError: a non-finite target, or one whose shape is not the state's.
        """
        target = np.array(x_target, dtype=float)
        if not np.all(np.isfinite(target)):
            raise TactError("FirstOrderLag: x_target contains NaN or inf; valid: finite values")
        if self._x is not None and self._x.shape != target.shape:
            raise TactError(
                f"FirstOrderLag: x_target has shape {target.shape}, the state {self._x.shape}; "
                "valid: the state's shape (reset to change it)"
            )
        self._target = target

    def advance(self, dt: float) -> np.ndarray:
        """Advance by ``dt`` towards the target of :meth:`set_target`; returns the output (a copy)."""
        target = self._target
        if target is None:
            raise TactError("FirstOrderLag.advance: no target; call set_target() or update() first")
        alpha = self._alpha(dt)
        if self._x is None or self._x.shape != target.shape:
            if self._x is not None:  # reset() changed the shape after set_target()
                raise TactError(
                    f"FirstOrderLag: the target has shape {target.shape}, the state {self._x.shape}; "
                    "valid: the state's shape (reset to change it)"
                )
            self._x = target.copy()
        else:
            self._x = self._x + alpha * (target - self._x)
        return self._x.copy()


class RotationLag(_Lag):
    """First-order lag on rotation matrices along the geodesic (slerp by ``alpha`` each step).

    Like :class:`FirstOrderLag`: ``update(R_target, dt)`` is one step, or :meth:`set_target` once and
    :meth:`advance` each step (the target's quaternions are then computed once).

    Args:
        tau: time constant [s], >= 0 (0 passes the target through).
    """

    def __init__(self, tau: float = DEFAULT_TAU) -> None:
        self.tau = _check_tau(tau)
        self._R: np.ndarray | None = None  # (..., 3, 3), the state as matrices
        self._q: np.ndarray | None = None  # (n, 4), the same as unit quaternions (w, x, y, z)
        self._rows: list[tuple[np.ndarray, np.ndarray]] = []  # per rotation: (quaternion, matrix row) views
        self._target: np.ndarray | None = None  # (..., 3, 3)
        self._qt: list[np.ndarray] = []  # the target's quaternions, one (4,) per rotation
        self._v = np.zeros(3)

    @property
    def value(self) -> np.ndarray | None:
        """Current rotation(s) (a copy), or None before the first ``reset``/``update``."""
        return None if self._R is None else self._R.copy()

    def reset(self, R: ArrayLike | None = None) -> None:
        """Set the state to rotations ``R`` (..., 3, 3); with None, the next step starts at its target."""
        if R is None:
            self._R = self._q = None
            self._rows = []
            return
        self._set(_check_rot(R, "reset: R"))

    def _set(self, R: np.ndarray) -> None:
        self._R = R.copy()
        flat = self._R.reshape(-1, 9)  # a view
        self._q = _quaternions(flat)
        self._rows = list(zip(self._q, flat, strict=True))

    def set_target(self, R_target: ArrayLike) -> None:
        """Set the target rotations (..., 3, 3) that the following :meth:`advance` calls move towards.

        Raises:
            TactError: non-finite values, not (..., 3, 3), or not the state's shape.
        """
        target = _check_rot(R_target, "R_target")
        if self._R is not None and self._R.shape != target.shape:
            raise TactError(
                f"RotationLag: R_target has shape {target.shape}, the state {self._R.shape}; "
                "valid: the state's shape (reset to change it)"
            )
        self._target = target
        self._qt = list(_quaternions(target.reshape(-1, 9)))

    def advance(self, dt: float) -> np.ndarray:
        """Advance by ``dt`` towards the target of :meth:`set_target`; returns the rotations (a copy)."""
        target = self._target
        if target is None:
            raise TactError("RotationLag.advance: no target; call set_target() or update() first")
        alpha = self._alpha(dt)
        if self._R is None:
            self._set(target)
        elif self._R.shape != target.shape:  # reset() changed the shape after set_target()
            raise TactError(
                f"RotationLag: the target has shape {target.shape}, the state {self._R.shape}; "
                "valid: the state's shape (reset to change it)"
            )
        elif alpha == 1.0:
            self._set(target)
        else:
            v = self._v
            for qt, (q, r) in zip(self._qt, self._rows, strict=True):
                mujoco.mju_subQuat(v, qt, q)  # q exp(v) = qt, v in q's frame (shorter way round)
                mujoco.mju_quatIntegrate(q, v, alpha)  # q <- q exp(alpha v), normalised
                mujoco.mju_quat2Mat(r, q)
        return self._R.copy()


def _quaternions(flat: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4) of rotation matrices given as rows (n, 9)."""
    q = np.zeros((len(flat), 4))
    for qi, m in zip(q, flat, strict=True):
        mujoco.mju_mat2Quat(qi, m)
    return q


def _check_rot(R: ArrayLike, what: str) -> np.ndarray:
    R = np.array(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3) or not np.all(np.isfinite(R)):
        raise TactError(
            f"RotationLag.{what} has shape {R.shape} or non-finite values; valid: finite (..., 3, 3)"
        )
    return R
