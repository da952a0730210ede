"""DCM feedback on the ZMP (BWC ``CentroidalManager``; paper eq. 2; Englsberger et al., T-RO 2015).

The LIPM ``c'' = omega^2 (c - z)`` splits into a stable and an unstable mode; the unstable one is the DCM
``xi = c + c' / omega`` with ``xi' = omega (xi - z)``. Feeding back the DCM error,

    z_ctrl = z_plan + k_zv z_ref' + k_xi (xi_meas - xi_plan),

makes the error obey ``e' = omega (1 - k_xi) e``: it decays at the rate ``omega (k_xi - 1)`` iff ``k_xi > 1``.
The ``k_zv z_ref'`` term (BWC ``zmpVelGain``) is a feed-forward that compensates the ZMP tracking delay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lerobot_tact.errors import TactError

__all__ = ["DcmFeedback", "DcmFeedbackParams", "com_acc_from_zmp"]


@dataclass(frozen=True)
class DcmFeedbackParams:
    """Gains of the DCM feedback (BWC defaults).

    Attributes:
        k_xi: DCM error gain [-]; must be > 1 for the DCM error to decay (rate ``omega (k_xi - 1)``).
        zmp_ff_gain: Gain of the reference ZMP velocity feed-forward [s].
        enabled: False drops the ``k_xi`` term (``z_ctrl = z_plan + zmp_ff_gain z_ref'``, no feedback from the
            measured DCM): the baseline of comparisons such as ``benchmarks/bench_push.py``.
    """

    k_xi: float = 2.0  # [-]
    zmp_ff_gain: float = 0.02  # [s]
    enabled: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.k_xi, int | float) and math.isfinite(self.k_xi) and self.k_xi > 1.0):
            raise TactError(
                f"k_xi={self.k_xi!r} is not allowed: it must be a finite number > 1 (the DCM error then "
                "decays at omega * (k_xi - 1); k_xi <= 1 leaves it constant or growing)"
            )
        if not (
            isinstance(self.zmp_ff_gain, int | float)
            and math.isfinite(self.zmp_ff_gain)
            and self.zmp_ff_gain >= 0
        ):
            raise TactError(
                f"zmp_ff_gain={self.zmp_ff_gain!r} [s] is not allowed: it must be a finite number >= 0"
            )
        if not isinstance(self.enabled, bool):
            raise TactError(f"enabled={self.enabled!r} is not allowed: it must be True or False")

    @property
    def gain(self) -> float:
        """The DCM error gain in effect: ``k_xi``, or 0 when the feedback is off."""
        return self.k_xi if self.enabled else 0.0


class DcmFeedback:
    """Computes the feedback-adjusted ("control") ZMP from the planned ZMP and the DCM error.

    Args:
        params: DCM feedback gains.
    """

    def __init__(self, params: DcmFeedbackParams) -> None:
        if not isinstance(params, DcmFeedbackParams):
            raise TactError(f"params={params!r} is not allowed: expected a DcmFeedbackParams")
        self.params = params

    def control_zmp(
        self,
        zmp_plan: np.ndarray,
        zmp_ref_vel: np.ndarray,
        xi_meas: np.ndarray,
        xi_plan: np.ndarray,
    ) -> np.ndarray:
        """``z_ctrl = z_plan + zmp_ff_gain * z_ref' + k_xi * (xi_meas - xi_plan)`` (no k_xi term when off).

        :meth:`control_zmp_step` on arrays, with the reference ZMP velocity as the step over a unit period.

        Args:
            zmp_plan: Planned ZMP (2,) [m].
            zmp_ref_vel: Reference ZMP velocity (2,) [m/s].
            xi_meas: Measured DCM (2,) [m].
            xi_plan: Planned DCM (2,) [m].

        Returns:
            The control ZMP (2,) [m].
        """
        return self.control_zmp_step(
            np.asarray(zmp_plan, dtype=float),
            np.asarray(zmp_ref_vel, dtype=float),
            1.0,
            np.asarray(xi_meas, dtype=float),
            np.asarray(xi_plan, dtype=float),
        )

    def control_zmp_step(
        self,
        zmp_plan: float | np.ndarray,
        zmp_ref_step: float | np.ndarray,
        dt: float,
        xi_meas: float | np.ndarray,
        xi_plan: float | np.ndarray,
    ) -> float | np.ndarray:
        """The feedback law, reference ZMP velocity as a step over ``dt``: the one copy of the formula.

        ``z_ctrl = z_plan + zmp_ff_gain * (z_ref(t + dt) - z_ref(t)) / dt + gain * (xi_meas - xi_plan)``, on
        floats (one axis: the walking layer's 500 Hz hot path calls it per axis) or elementwise on arrays
        (:meth:`control_zmp`). ``gain`` is :attr:`DcmFeedbackParams.gain` (0 when the feedback is off).

        Args:
            zmp_plan: Planned ZMP [m].
            zmp_ref_step: Reference ZMP step ``z_ref(t + dt) - z_ref(t)`` [m].
            dt: The step's period [s] (> 0, not checked).
            xi_meas: Measured DCM [m].
            xi_plan: Planned DCM [m].

        Returns:
            The control ZMP [m], a float or an array like the inputs.
        """
        p = self.params
        return zmp_plan + p.zmp_ff_gain * zmp_ref_step / dt + p.gain * (xi_meas - xi_plan)


def com_acc_from_zmp(com_pos: np.ndarray, zmp: np.ndarray, omega: float) -> np.ndarray:
    """CoM acceleration of the LIPM with a given ZMP: ``c'' = omega^2 (c - z)`` [m/s^2].

    Args:
        com_pos: CoM position (2,) [m].
        zmp: ZMP (2,) [m] (e.g. the control ZMP of :meth:`DcmFeedback.control_zmp`).
        omega: LIPM natural frequency [1/s].
    """
    return (omega * omega) * (np.asarray(com_pos, dtype=float) - np.asarray(zmp, dtype=float))
