"""Cart-table (LIPM) ZMP preview control with jerk input (Kajita et al., ICRA 2003), BWC/CCC formulation.

The model, for each horizontal axis independently (x and y are the two columns of every state array)::

    state  x = [c, c', c'']        (CoM position [m], velocity [m/s], acceleration [m/s^2])
    input  u = c'''                (CoM jerk [m/s^3])
    x[k+1] = A x[k] + B u[k],   A = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]],  B = [dt^3/6, dt^2/2, dt]
    z[k]   = C x[k],            C = [1, 0, -h/g]   (the ZMP of the cart-table model)

The cost is ``sum_k q (z[k] - z_ref[k])^2 + r u[k]^2`` with no error integrator (the non-integral form of
CCC's ``PreviewControlZmp``, not Katayama's servo form). With P the solution of the discrete algebraic
Riccati equation (scipy ``solve_discrete_are``) and ``M = 1 / (r + B'PB)``::

    K   = M B'PA                                   (state feedback, (3,))
    f_i = M B' [(A - BK)']^i C' q    for i < N-1   (preview gains)
    f_N-1 = M B' [(A - BK)']^(N-1) P C'            (tail correction, euslisp/jskeus PR #551)
    u[k] = -K x[k] + sum_{i=0}^{N-1} f_i z_ref[k + 1 + i]

The tail gain stands for the reference held constant beyond the horizon: ``P C'`` is close to, not equal to,
the exact infinite sum ``(I - (A - BK)')^-1 C' q`` (the tail gains differ by < 1e-4 relative at the BWC
settings), so ``sum_i f_i`` equals ``K[0]`` to ~1e-7 relative: a CoM at rest above a constant reference gets
(almost exactly) zero jerk.

The module also holds the LIPM maps used by the rest of the walking layer (:func:`omega`, :func:`dcm`,
:func:`zmp_from_com`, :func:`lipm_step`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from lerobot_tact.errors import TactError

__all__ = [
    "PlannedState",
    "PreviewControlParams",
    "PreviewController",
    "PreviewGains",
    "dcm",
    "lipm_step",
    "omega",
    "preview_gains",
    "zmp_from_com",
]


def _require_positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise TactError(f"{name}={value!r} is not allowed: it must be a finite number > 0")


@dataclass(frozen=True)
class PreviewControlParams:
    """Parameters of the preview controller (BWC defaults, except ``dt``: our control period is 2 ms).

    Attributes:
        com_height: Height of the LIPM (CoM above the ZMP plane) [m].
        dt: Control and preview sampling period [s].
        horizon: Preview horizon [s]; ``ceil(horizon / dt)`` preview samples (1000 at the defaults).
        q_zmp: Weight of the squared ZMP error [1/m^2].
        r_jerk: Weight of the squared CoM jerk [s^6/m^2].
        gravity: Gravitational acceleration [m/s^2].
    """

    com_height: float  # [m]
    dt: float = 0.002  # [s]
    horizon: float = 2.0  # [s]
    q_zmp: float = 1.0  # [1/m^2]
    r_jerk: float = 1e-8  # [s^6/m^2]
    gravity: float = 9.81  # [m/s^2]

    def __post_init__(self) -> None:
        for name in ("com_height", "dt", "horizon", "q_zmp", "r_jerk", "gravity"):
            _require_positive(name, getattr(self, name))
        if self.horizon < self.dt:
            raise TactError(
                f"horizon={self.horizon} [s] is not allowed: it must be at least dt={self.dt} [s]"
            )

    @property
    def n_preview(self) -> int:
        """Number of preview samples ``ceil(horizon / dt)`` (tolerant to round-off)."""
        return max(1, math.ceil(self.horizon / self.dt - 1e-9))


@dataclass(frozen=True, eq=False)
class PreviewGains:
    """Model matrices and gains of the preview controller (read-only arrays).

    Attributes:
        A: State matrix (3, 3).
        B: Input matrix (3,).
        C: Output (ZMP) matrix (3,).
        P: Riccati solution (3, 3).
        K: State feedback gain (3,); the jerk is ``-K @ x + f @ z_ref_window``.
        f: Preview gains (N,), ``f[i]`` weighting ``z_ref`` i + 1 ticks ahead.
        riccati_residual: Max-abs residual of the Riccati equation relative to max|P| [-].
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    P: np.ndarray
    K: np.ndarray
    f: np.ndarray
    riccati_residual: float


def closed_loop_markov(Ac: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """Return ``V[i] = Ac^i B`` for i < n, shape (n, 3), by doubling (log2(n) matmuls, no loop over i)."""
    V = B[None, :].copy()
    power = Ac.copy()  # Ac^len(V)
    while V.shape[0] < n:
        V = np.concatenate([V, V @ power.T], axis=0)
        power = power @ power
    return V[:n]


@functools.lru_cache(maxsize=32)
def preview_gains(params: PreviewControlParams) -> PreviewGains:
    """Compute (and cache per params) the model and gains of the preview controller.

    Args:
        params: Preview control parameters.

    Returns:
        The gains; arrays are read-only because they are shared between controllers with equal params.
    """
    dt, h, g = params.dt, params.com_height, params.gravity
    A = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt**3 / 6.0, 0.5 * dt * dt, dt])
    C = np.array([1.0, 0.0, -h / g])
    Qx = params.q_zmp * np.outer(C, C)
    R = np.array([[params.r_jerk]])
    P = scipy.linalg.solve_discrete_are(A, B[:, None], Qx, R)
    P = 0.5 * (P + P.T)
    M = 1.0 / (params.r_jerk + B @ P @ B)
    K = M * (B @ P @ A)
    residual = P - (A.T @ P @ A + Qx - M * np.outer(A.T @ P @ B, B @ P @ A))
    rel_residual = float(np.abs(residual).max() / np.abs(P).max())
    if not rel_residual < 1e-6:
        raise TactError(
            f"Riccati equation not solved for {params}: relative residual {rel_residual:.3g} > 1e-6"
        )
    Ac = A - np.outer(B, K)
    n = params.n_preview
    # f_i = M B' (Ac')^i C' q = M q C Ac^i B: the closed-loop Markov parameters seen through C.
    V = closed_loop_markov(Ac, B, n)
    f = (M * params.q_zmp) * (V @ C)
    f[-1] = M * (V[-1] @ (P @ C))
    for arr in (A, B, C, P, K, f):
        arr.setflags(write=False)
    return PreviewGains(A=A, B=B, C=C, P=P, K=K, f=f, riccati_residual=rel_residual)


@dataclass(frozen=True, eq=False)
class PlannedState:
    """Planned CoM state and ZMP at the next tick, both axes.

    Attributes:
        com_pos: CoM position (2,) [m].
        com_vel: CoM velocity (2,) [m/s].
        com_acc: CoM acceleration (2,) [m/s^2].
        com_jerk: CoM jerk applied over the tick that led here (2,) [m/s^3].
        zmp: Cart-table ZMP ``C @ x`` of this state (2,) [m].
    """

    com_pos: np.ndarray
    com_vel: np.ndarray
    com_acc: np.ndarray
    com_jerk: np.ndarray
    zmp: np.ndarray


class PreviewController:
    """Cart-table preview controller for x and y at once (state (3, 2): rows pos/vel/acc, columns x/y).

    Each :meth:`update` consumes the reference ZMP window starting at the *next* tick and advances the
    internal (planned, open-loop) state by one tick ``params.dt``. The cost per tick is one (N,) @ (N, 2) dot
    product.

    Args:
        params: Preview control parameters (the gains are computed once per distinct params and cached).
    """

    def __init__(self, params: PreviewControlParams) -> None:
        if not isinstance(params, PreviewControlParams):
            raise TactError(f"params={params!r} is not allowed: expected a PreviewControlParams")
        self.params = params
        self.gains = preview_gains(params)
        # Hot path in Python floats: numpy calls on (3, 2) arrays cost ~1-3 us each, more than the arithmetic.
        self._x = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]  # rows pos/vel/acc, columns x/y
        self._u = [0.0, 0.0]
        self._f = np.array(self.gains.f)
        self._n = self._f.shape[0]
        self._k = [float(k) for k in self.gains.K]
        self._c2 = float(self.gains.C[2])
        dt = params.dt
        self._dt, self._dt2, self._dt3 = dt, 0.5 * dt * dt, dt**3 / 6.0

    @property
    def n_preview(self) -> int:
        """Number of preview samples N the controller expects in a reference window."""
        return self._n

    @property
    def state(self) -> np.ndarray:
        """Copy of the planned state (3, 2): rows CoM pos [m] / vel [m/s] / acc [m/s^2], columns x / y."""
        return np.array(self._x)

    @property
    def state_floats(self) -> list[list[float]]:
        """The planned state as nested floats ``[[cx, cy], [vx, vy], [ax, ay]]`` [m, m/s, m/s^2], not copied.

        The hot-path form of :attr:`state` (no array is built). Read-only: each :meth:`advance` and
        :meth:`reset` replaces the lists, never mutates them, so a reference taken before an advance keeps
        the old state.
        """
        return self._x

    @property
    def zmp_acc_factor(self) -> float:
        """``C[2] = -h / g`` [s^2]: the cart-table ZMP of a state is ``c + zmp_acc_factor * c''`` [m]."""
        return self._c2

    @property
    def zmp(self) -> np.ndarray:
        """Cart-table ZMP of the current planned state (2,) [m]."""
        (cx, cy), _, (ax, ay) = self._x
        return np.array([cx + self._c2 * ax, cy + self._c2 * ay])

    def reset(
        self,
        com_pos: np.ndarray,
        com_vel: np.ndarray | None = None,
        com_acc: np.ndarray | None = None,
    ) -> None:
        """Set the planned state.

        Args:
            com_pos: CoM position (2,) [m].
            com_vel: CoM velocity (2,) [m/s]; zeros by default.
            com_acc: CoM acceleration (2,) [m/s^2]; zeros by default.
        """
        x = np.zeros((3, 2))
        for row, (name, value) in enumerate(
            (("com_pos", com_pos), ("com_vel", com_vel), ("com_acc", com_acc))
        ):
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != (2,) or not np.all(np.isfinite(arr)):
                raise TactError(f"{name}={value!r} is not allowed: expected a finite (2,) array (x, y)")
            x[row] = arr
        self._x = x.tolist()
        self._u = [0.0, 0.0]

    def update(self, zmp_ref_window: np.ndarray) -> PlannedState:
        """Advance the plan by one tick.

        Args:
            zmp_ref_window: Reference ZMP (n, 2) [m] at ticks k+1 .. k+n. If ``n < N`` the last row is held
                (the reference is assumed constant beyond it); rows beyond N are ignored.

        Returns:
            The planned state at tick k+1.
        """
        w = zmp_ref_window
        if not isinstance(w, np.ndarray) or w.ndim != 2 or w.shape[1] != 2 or w.shape[0] == 0:
            w = np.asarray(w, dtype=float)
            if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] == 0:
                raise TactError(f"zmp_ref_window has shape {w.shape}: expected (n, 2) with n >= 1")
        x = self.advance(w)
        c2 = self._c2
        return PlannedState(
            com_pos=np.array(x[0]),
            com_vel=np.array(x[1]),
            com_acc=np.array(x[2]),
            com_jerk=np.array(self._u),
            zmp=np.array([x[0][0] + c2 * x[2][0], x[0][1] + c2 * x[2][1]]),
        )

    def advance(self, w: np.ndarray) -> list[list[float]]:
        """:meth:`update` without the checks and the :class:`PlannedState`: the hot path.

        Args:
            w: Reference ZMP window (n, 2) [m], a float ``np.ndarray`` with n >= 1 (not checked; as in
                :meth:`update`, a short window's last row is held and rows beyond N are ignored).

        Returns:
            The new planned state as :attr:`state_floats` (nested floats, 3 x 2).
        """
        n = self._n
        if w.shape[0] >= n:
            fx, fy = (self._f @ w[:n]).tolist()
        else:
            m = w.shape[0]
            fx, fy = (self._f[:m] @ w + self._f[m:].sum() * w[-1]).tolist()
        k0, k1, k2 = self._k
        dt, dt2, dt3 = self._dt, self._dt2, self._dt3
        (cx, cy), (vx, vy), (ax, ay) = self._x
        ux = fx - (k0 * cx + k1 * vx + k2 * ax)
        uy = fy - (k0 * cy + k1 * vy + k2 * ay)
        x = [
            [cx + dt * vx + dt2 * ax + dt3 * ux, cy + dt * vy + dt2 * ay + dt3 * uy],
            [vx + dt * ax + dt2 * ux, vy + dt * ay + dt2 * uy],
            [ax + dt * ux, ay + dt * uy],
        ]
        self._x = x
        self._u = [ux, uy]
        return x

    def closed_loop_eigenvalues(self) -> np.ndarray:
        """Eigenvalues (3,) of the closed-loop matrix ``A - B K`` (inside the unit circle when stable)."""
        return np.linalg.eigvals(self.gains.A - np.outer(self.gains.B, self.gains.K))


def omega(com_height: float, gravity: float = 9.81) -> float:
    """LIPM natural frequency ``sqrt(g / h)`` [1/s].

    Args:
        com_height: CoM height above the ZMP plane [m].
        gravity: Gravitational acceleration [m/s^2].
    """
    _require_positive("com_height", com_height)
    _require_positive("gravity", gravity)
    return math.sqrt(gravity / com_height)


def dcm(com_pos: np.ndarray, com_vel: np.ndarray, omega: float) -> np.ndarray:
    """Divergent component of motion ``xi = c + c' / omega`` [m] (any matching shapes, e.g. (2,)).

    Args:
        com_pos: CoM position [m].
        com_vel: CoM velocity [m/s].
        omega: LIPM natural frequency [1/s].
    """
    return np.asarray(com_pos, dtype=float) + np.asarray(com_vel, dtype=float) / omega


def zmp_from_com(
    com_pos: np.ndarray, com_acc: np.ndarray, com_height: float, gravity: float = 9.81
) -> np.ndarray:
    """LIPM (cart-table) ZMP ``z = c - (h / g) c''`` [m].

    Args:
        com_pos: CoM position [m].
        com_acc: CoM acceleration [m/s^2].
        com_height: CoM height above the ZMP plane [m].
        gravity: Gravitational acceleration [m/s^2].
    """
    return np.asarray(com_pos, dtype=float) - (com_height / gravity) * np.asarray(com_acc, dtype=float)


def lipm_step(
    com_pos: np.ndarray, com_vel: np.ndarray, zmp: np.ndarray, omega: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact LIPM flow over ``dt`` with the ZMP held constant: ``c'' = omega^2 (c - z)``.

    ``c(dt) = z + (c0 - z) cosh(w dt) + (c0' / w) sinh(w dt)``,
    ``c'(dt) = (c0 - z) w sinh(w dt) + c0' cosh(w dt)``.

    Args:
        com_pos: CoM position [m].
        com_vel: CoM velocity [m/s].
        zmp: ZMP held over the interval [m].
        omega: LIPM natural frequency [1/s].
        dt: Duration [s] (any real, negative integrates backwards).

    Returns:
        Position [m] and velocity [m/s] after ``dt``.
    """
    ch, sh = math.cosh(omega * dt), math.sinh(omega * dt)
    d = np.asarray(com_pos, dtype=float) - zmp
    v = np.asarray(com_vel, dtype=float)
    return zmp + d * ch + v * (sh / omega), d * (omega * sh) + v * ch
