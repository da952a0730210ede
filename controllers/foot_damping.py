"""Foot damping control and foot wrench distribution (BWC ``FootManager`` impedance gains, paper eq. 3).

Wrench convention: a foot wrench is a (6,) array ``[fx, fy, fz, tx, ty, tz]`` [N, N m], the wrench the ground
exerts on the foot, expressed in the sole frame (origin at the sole centre on the ground, x forward, z up) and
taken about that origin. So ``fz > 0`` when the foot is loaded and the centre of pressure in the sole frame is
``(-ty / fz, tx / fz)``. (An ankle force/torque sensor reading must be moved to the sole frame by the caller.)

Damping control: each foot's sole pose gets an offset ``(dz [m], droll [rad], dpitch [rad])`` in its sole
frame, obeying the mass-free admittance of mc_rtc's ``firstOrderImpedance`` task per axis::

    D x' + K x = K_f (w_meas - w_cmd)

with the BWC gains per phase (:class:`FootDampingParams`). Sign: too much measured force lifts the foot
(``dz' > 0``), a measured CoP left of (``tx`` above) the commanded one rolls the foot positively, lifting its
left edge, and one behind it (``ty`` above) pitches it positively, lifting the heel: each moves the CoP back
towards the command. Single support: roll/pitch damper 100 N m s/rad with no spring (pure damping control), z
held by its spring; double support adds z force-difference control (damper 1e4 N s/m, no spring); swing:
wrench gains 0 and springs that pull the offset back to zero. The integration is implicit Euler (stable for
any ``dt``), the measured wrench is low-passed (first order, BWC's 0.01 s) and the offsets are saturated.

In double support the z error of each foot is taken as half the force *difference* error,
``e_left = ((fz_l - fz_r)_meas - (fz_l - fz_r)_cmd) / 2 = -e_right``: it equals BWC's per-foot law when the
measured and commanded total forces agree, and it does not drive both feet (i.e. the pelvis height) when they
do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lerobot_tact.envs.names import SIDE_KEYS
from lerobot_tact.errors import TactError

__all__ = ["DampingGains", "FootDamping", "FootDampingParams", "check_wrenches", "measured_zmp", "zmp_of"]

_SIDES = SIDE_KEYS  # the wrench dicts' keys
_PHASES = ("double", "left_support", "right_support")


def _check(name: str, value: float, lo: float = 0.0, strict: bool = False) -> None:
    ok = isinstance(value, int | float) and math.isfinite(value) and (value > lo if strict else value >= lo)
    if not ok:
        raise TactError(
            f"{name}={value!r} is not allowed: it must be a finite number {'>' if strict else '>='} {lo}"
        )


@dataclass(frozen=True)
class DampingGains:
    """Admittance gains of one phase: ``D x' + K x = K_f (w_meas - w_cmd)`` for z and for roll/pitch.

    Attributes:
        damper_z: Linear damper D along the sole z [N s/m] (> 0).
        damper_rot: Angular damper D about the sole x and y [N m s/rad] (> 0).
        spring_z: Linear spring K along z [N/m].
        spring_rot: Angular spring K about x and y [N m/rad].
        wrench_gain_z: Force gain K_f along z [-].
        wrench_gain_rot: Torque gain K_f about x and y [-].
    """

    damper_z: float  # [N s/m]
    damper_rot: float  # [N m s/rad]
    spring_z: float  # [N/m]
    spring_rot: float  # [N m/rad]
    wrench_gain_z: float  # [-]
    wrench_gain_rot: float  # [-]

    def __post_init__(self) -> None:
        _check("damper_z", self.damper_z, strict=True)
        _check("damper_rot", self.damper_rot, strict=True)
        for name in ("spring_z", "spring_rot", "wrench_gain_z", "wrench_gain_rot"):
            _check(name, getattr(self, name))


@dataclass(frozen=True)
class FootDampingParams:
    """Foot damping gains (BWC ``impedanceGains``), limits, wrench filter and sole geometry.

    Attributes:
        single_support: Gains of the support foot in single support (roll/pitch damping control).
        double_support: Gains of both feet in double support (adds z force-difference control).
        swing: Gains of the swing foot (stiff: springs only).
        max_dz: Saturation of the z offset [m].
        max_dangle: Saturation of the roll and pitch offsets [rad].
        wrench_filter_period: Time constant of the low-pass on the measured wrench [s] (0 disables it).
        sole_half_length: Half length of the sole along its x [m].
        sole_half_width: Half width of the sole along its y [m].
        cop_margin: Distance kept between a commanded CoP and the sole edge [m].
        min_fz: Vertical force below which a foot counts as unloaded for the measured ZMP [N].
    """

    single_support: DampingGains = field(
        default_factory=lambda: DampingGains(300.0, 100.0, 2250.0, 0.0, 0.0, 1.0)
    )
    double_support: DampingGains = field(default_factory=lambda: DampingGains(1e4, 100.0, 0.0, 0.0, 1.0, 1.0))
    swing: DampingGains = field(default_factory=lambda: DampingGains(300.0, 40.0, 2250.0, 400.0, 0.0, 0.0))
    max_dz: float = 0.04  # [m]
    max_dangle: float = 0.3  # [rad]
    wrench_filter_period: float = 0.01  # [s]
    sole_half_length: float = 0.12  # [m]
    sole_half_width: float = 0.06  # [m]
    cop_margin: float = 0.01  # [m]
    min_fz: float = 10.0  # [N]

    def __post_init__(self) -> None:
        for name in ("single_support", "double_support", "swing"):
            if not isinstance(getattr(self, name), DampingGains):
                raise TactError(f"{name}={getattr(self, name)!r} is not allowed: expected a DampingGains")
        for name in ("max_dz", "max_dangle", "sole_half_length", "sole_half_width"):
            _check(name, getattr(self, name), strict=True)
        for name in ("wrench_filter_period", "cop_margin", "min_fz"):
            _check(name, getattr(self, name))
        if self.cop_margin >= min(self.sole_half_length, self.sole_half_width):
            raise TactError(
                f"cop_margin={self.cop_margin} [m] is not allowed: it must be below the sole half sizes "
                f"({self.sole_half_length}, {self.sole_half_width}) [m]"
            )


def check_wrenches(name: str, wrenches) -> dict[str, list[float]]:
    """Validate ``{side: (6,)}`` wrenches and return them as lists of 6 floats (cheap: called every tick).

    Args:
        name: The argument's name, for the error message.
        wrenches: ``{'left': (6,), 'right': (6,)}`` in the sole frames (module convention) [N, N m].

    Returns:
        ``{side: [fx, fy, fz, tx, ty, tz]}`` floats, the input form of :func:`zmp_of`,
        :meth:`FootDamping.step` and what :meth:`FootDamping.distribute` returns.

    Raises:
        TactError: If the keys are not exactly the two sides or a wrench is not a finite (6,) array.
    """
    if not isinstance(wrenches, dict) or len(wrenches) != 2 or any(side not in wrenches for side in _SIDES):
        raise TactError(f"{name}={wrenches!r} is not allowed: expected a dict with exactly the keys {_SIDES}")
    out = {}
    for side in _SIDES:
        w = wrenches[side]
        arr = w if isinstance(w, np.ndarray) else np.asarray(w, dtype=float)
        vals = arr.tolist() if arr.shape == (6,) else None
        if vals is None or not math.isfinite(float(sum(vals))):
            raise TactError(
                f"{name}[{side!r}] = {w!r} is not allowed: expected a finite (6,) wrench [N, N m]"
            )
        out[side] = vals
    return out


def _flat_feet(feet: dict) -> dict[str, tuple[float, float, float]]:
    """``{side: (pos, yaw)}`` -> ``{side: (x, y, yaw)}`` floats."""
    try:
        return {
            side: (float(feet[side][0][0]), float(feet[side][0][1]), float(feet[side][1])) for side in _SIDES
        }
    except (KeyError, IndexError, TypeError, ValueError):
        raise TactError(
            f"feet={feet!r} is not allowed: expected {{'left': (pos, yaw), 'right': (pos, yaw)}}, "
            "pos (2,) or (3,) [m], yaw [rad]"
        ) from None


def zmp_of(wrenches: dict[str, list[float]], feet: dict, min_fz: float) -> tuple[float, float] | None:
    """:func:`measured_zmp` on floats (the hot path): ``(x, y)`` [m], or None when no foot is loaded.

    Args:
        wrenches: Wrenches as :func:`check_wrenches` returns them.
        feet: ``{side: (x [m], y [m], yaw [rad])}`` sole poses (floats, not checked).
        min_fz: Load threshold [N].
    """
    sx = sy = sf = 0.0
    for side in _SIDES:
        _, _, fz, tx, ty, _ = wrenches[side]
        if fz < min_fz:
            continue
        x, y, yaw = feet[side]
        px, py = -ty / fz, tx / fz
        c, s = math.cos(yaw), math.sin(yaw)
        sx += fz * (x + c * px - s * py)
        sy += fz * (y + s * px + c * py)
        sf += fz
    return None if sf <= 0.0 else (sx / sf, sy / sf)


def measured_zmp(wrenches: dict, feet: dict, min_fz: float = 10.0) -> np.ndarray:
    """ZMP (2,) [m] of the foot wrenches: the fz-weighted mean of the feet's centres of pressure.

    Exact on flat ground with the wrenches taken at the sole centres on the ground. Feet with ``fz < min_fz``
    are left out; the result is NaN when no foot is loaded.

    Args:
        wrenches: ``{side: (6,)}`` in the sole frames (module convention).
        feet: ``{side: (pos (2,) or (3,) [m], yaw [rad])}`` sole poses.
        min_fz: Load threshold [N].
    """
    z = zmp_of(check_wrenches("wrenches", wrenches), _flat_feet(feet), min_fz)
    return np.full(2, np.nan) if z is None else np.array(z)


class FootDamping:
    """Per-foot sole admittance (damping control) plus the commanded foot wrench distribution.

    Args:
        params: Gains, limits and sole geometry.
    """

    def __init__(self, params: FootDampingParams) -> None:
        if not isinstance(params, FootDampingParams):
            raise TactError(f"params={params!r} is not allowed: expected a FootDampingParams")
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Zero the offsets and forget the wrench filter state."""
        self._x = {side: [0.0, 0.0, 0.0] for side in _SIDES}  # dz, droll, dpitch
        self._filt: dict[str, list[float]] | None = None  # filtered (fz, tx, ty) per side

    @property
    def offsets(self) -> dict[str, np.ndarray]:
        """Current offsets ``{side: (dz [m], droll [rad], dpitch [rad])}``."""
        return {side: np.array(x) for side, x in self._x.items()}

    @property
    def offset_floats(self) -> dict[str, list[float]]:
        """:attr:`offsets` as ``{side: [dz, droll, dpitch]}`` floats, not copied (the hot path).

        The dict itself is live (each :meth:`step` puts new per-side lists into it; it never mutates a
        list): copy the dict, not the lists, to keep the offsets of one tick.
        """
        return self._x

    def update(self, phase: str, wrench_meas: dict, wrench_cmd: dict, dt: float) -> dict[str, np.ndarray]:
        """Integrate the admittance over one tick.

        Args:
            phase: ``'double'``, ``'left_support'`` or ``'right_support'``.
            wrench_meas: Measured ``{side: (6,)}`` wrenches (module convention) [N, N m].
            wrench_cmd: Commanded ``{side: (6,)}`` wrenches, e.g. from :meth:`distribute_wrench`.
            dt: Time step [s] (> 0).

        Returns:
            The offsets ``{side: (dz [m], droll [rad], dpitch [rad])}`` in the sole frames.
        """
        if phase not in _PHASES:
            raise TactError(f"phase={phase!r} is not allowed: expected one of {_PHASES}")
        if not (isinstance(dt, int | float) and dt > 0 and math.isfinite(dt)):
            raise TactError(f"dt={dt!r} is not allowed: it must be a finite number > 0 [s]")
        meas = check_wrenches("wrench_meas", wrench_meas)
        cmd = check_wrenches("wrench_cmd", wrench_cmd)
        self.step(phase, meas, cmd, dt)
        return self.offsets

    def step(self, phase: str, meas: dict[str, list[float]], cmd: dict[str, list[float]], dt: float) -> None:
        """:meth:`update` on validated inputs, returning nothing (the hot path; read :attr:`offset_floats`).

        Args:
            phase: ``'double'``, ``'left_support'`` or ``'right_support'`` (not checked: any other value
                counts as right support).
            meas: Measured wrenches as :func:`check_wrenches` returns them [N, N m].
            cmd: Commanded wrenches, likewise (e.g. from :meth:`distribute`).
            dt: Time step [s] (> 0, not checked).
        """
        p = self.params
        ml, mr = meas["left"], meas["right"]
        if self._filt is None:
            fl, fr = [ml[2], ml[3], ml[4]], [mr[2], mr[3], mr[4]]
        else:
            a = 1.0 if p.wrench_filter_period <= 0 else dt / (p.wrench_filter_period + dt)
            fl, fr = self._filt["left"], self._filt["right"]
            fl = [fl[0] + a * (ml[2] - fl[0]), fl[1] + a * (ml[3] - fl[1]), fl[2] + a * (ml[4] - fl[2])]
            fr = [fr[0] + a * (mr[2] - fr[0]), fr[1] + a * (mr[3] - fr[1]), fr[2] + a * (mr[4] - fr[2])]
        self._filt = {"left": fl, "right": fr}
        cl, cr = cmd["left"], cmd["right"]
        if phase == "double":
            diff = 0.5 * ((fl[0] - fr[0]) - (cl[2] - cr[2]))
            ez_l, ez_r = diff, -diff
            gl = gr = p.double_support
        else:
            ez_l, ez_r = fl[0] - cl[2], fr[0] - cr[2]
            gl, gr = (p.single_support, p.swing) if phase == "left_support" else (p.swing, p.single_support)
        lz, la = p.max_dz, p.max_dangle
        for side, g, f, c, ez in (("left", gl, fl, cl, ez_l), ("right", gr, fr, cr, ez_r)):
            z, roll, pitch = self._x[side]
            dz, dr = g.damper_z, g.damper_rot
            z = (z + dt * g.wrench_gain_z * ez / dz) / (1.0 + dt * g.spring_z / dz)
            kr = 1.0 + dt * g.spring_rot / dr
            roll = (roll + dt * g.wrench_gain_rot * (f[1] - c[3]) / dr) / kr
            pitch = (pitch + dt * g.wrench_gain_rot * (f[2] - c[4]) / dr) / kr
            self._x[side] = [min(max(z, -lz), lz), min(max(roll, -la), la), min(max(pitch, -la), la)]

    def distribute_wrench(
        self,
        z_ctrl: np.ndarray,
        total_fz: float,
        feet: dict,
        support_weights: dict,
        total_fxy: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Split the desired total wrench between the feet so that their joint ZMP is ``z_ctrl``.

        Closed form (instead of BWC's QP over the sole vertices): foot i carries the share ``w_i`` of the
        force (``fz_i = w_i total_fz``, likewise the horizontal force), and its CoP is its sole centre ``p_i``
        shifted by the common offset ``d = z_ctrl - sum_j w_j p_j``. Then ``sum_i w_i (p_i + d) = z_ctrl``
        exactly, and in single support (``w = 1``) the support foot's CoP is ``z_ctrl`` itself. Each CoP is
        clipped to its sole rectangle shrunk by ``cop_margin``; its torque is ``tx = py fz``, ``ty = -px fz``,
        ``tz = 0`` for the CoP ``(px, py)`` in the sole frame.

        Weight shift (double support, ``0 < w < 1``): when a CoP is clipped, the shares stop being the plan's.
        The residual between ``z_ctrl`` and the clipped feet's ZMP is projected on the line between the sole
        centres, the left share moves by it (clipped to [0, 1]) and the offsets are recomputed from the new
        shares. Why: BWC's QP places the ZMP anywhere in the convex hull of both soles, so a ZMP beyond one
        foot's centre loads that foot. With the plan's shares kept, the ZMP could leave the weighted centre
        only by a sole half width less the margin (5 cm sideways), and the z force-difference control then
        held the feet at the plan's split against the body's own weight transfer: in the safety benchmark
        (``benchmarks/bench_safety.py``, v7) a DCM drifting sideways was followed by a measured ZMP stuck
        5-9 cm from the feet's centre line and a commanded 50/50 split until the robot rolled over one
        foot's edge. For side-by-side soles the projection realises every ZMP of their hull exactly (a
        property test); beyond the outer foot it loads that foot alone and the ZMP saturates at its sole
        edge; for staggered soles it is one step towards the hull point. Single support (``w`` 0 or 1, the
        other foot may swing) keeps the plan's share.

        Args:
            z_ctrl: Desired ZMP (2,) [m] in the world frame.
            total_fz: Total vertical force [N] (e.g. m g).
            feet: ``{side: (pos (2,) or (3,) [m], yaw [rad])}`` sole poses.
            support_weights: ``{'left': w, 'right': 1 - w}`` load shares (e.g.
                ``FootstepPlanner.support_weights``); only ``w`` is read, ``right`` is taken as ``1 - w``.
            total_fxy: Total horizontal force (2,) [N] in the world frame (e.g. ``m omega^2 (c - z_ctrl)``);
                zero by default.

        Returns:
            The commanded ``{side: (6,)}`` wrenches in the sole frames (module convention).
        """
        wl = float(support_weights["left"])
        if not 0.0 <= wl <= 1.0:
            raise TactError(f"support_weights['left']={wl!r} is not allowed: it must be in [0, 1]")
        fxy = (0.0, 0.0) if total_fxy is None else (float(total_fxy[0]), float(total_fxy[1]))
        out = self.distribute(float(z_ctrl[0]), float(z_ctrl[1]), float(total_fz), fxy, _flat_feet(feet), wl)
        return {side: np.array(w) for side, w in out.items()}

    def distribute(
        self, zx: float, zy: float, total_fz: float, fxy: tuple[float, float], feet: dict, wl: float
    ) -> dict[str, list[float]]:
        """:meth:`distribute_wrench` on floats, unchecked (the hot path).

        Args:
            zx: Desired ZMP x [m] (world frame).
            zy: Desired ZMP y [m].
            total_fz: Total vertical force [N].
            fxy: Total horizontal force ``(fx, fy)`` [N] in the world frame.
            feet: ``{side: (x [m], y [m], yaw [rad])}`` sole poses.
            wl: Left foot's load share in [0, 1] (the right one carries ``1 - wl``).

        Returns:
            The commanded ``{side: [fx, fy, fz, tx, ty, tz]}`` floats in the sole frames [N, N m].
        """
        p = self.params
        (xl, yl, yawl), (xr, yr, yawr) = feet["left"], feet["right"]
        lx, ly = p.sole_half_length - p.cop_margin, p.sole_half_width - p.cop_margin
        rot = ((math.cos(yawl), math.sin(yawl)), (math.cos(yawr), math.sin(yawr)))
        cops, clipped = _offset_cops(zx, zy, xl, yl, xr, yr, wl, rot, lx, ly)
        if clipped and 0.0 < wl < 1.0:
            # The clipped feet's ZMP, and the residual to z_ctrl along the line between the soles.
            wr = 1.0 - wl
            (axl, ayl), (axr, ayr) = cops
            (cl, sl), (cr, sr) = rot
            ex = zx - wl * (xl + cl * axl - sl * ayl) - wr * (xr + cr * axr - sr * ayr)
            ey = zy - wl * (yl + sl * axl + cl * ayl) - wr * (yr + sr * axr + cr * ayr)
            ux, uy = xl - xr, yl - yr
            n2 = ux * ux + uy * uy
            if n2 > 0.0:
                wl = min(max(wl + (ex * ux + ey * uy) / n2, 0.0), 1.0)
                cops, _ = _offset_cops(zx, zy, xl, yl, xr, yr, wl, rot, lx, ly)
        wr = 1.0 - wl
        fxw, fyw = fxy
        out = {}
        for side, w, (c, s), (cop_x, cop_y) in zip(("left", "right"), (wl, wr), rot, cops, strict=True):
            fz = w * total_fz
            out[side] = [w * (c * fxw + s * fyw), w * (-s * fxw + c * fyw), fz, cop_y * fz, -cop_x * fz, 0.0]
        return out


def _offset_cops(zx, zy, xl, yl, xr, yr, wl, rot, lx, ly) -> tuple[tuple, bool]:
    """Both soles' clipped CoPs for a common offset, and whether a clip acted.

    The offset is ``(zx, zy)`` minus the feet's centre weighted by the left share ``wl``; each CoP is in its
    sole frame (``rot``: per sole ``(cos yaw, sin yaw)``), clipped to ``(+-lx, +-ly)``.
    """
    wr = 1.0 - wl
    dx = zx - (wl * xl + wr * xr)
    dy = zy - (wl * yl + wr * yr)
    cops, clipped = [], False
    for c, s in rot:
        x, y = c * dx + s * dy, -s * dx + c * dy
        cx, cy = min(max(x, -lx), lx), min(max(y, -ly), ly)
        clipped = clipped or cx != x or cy != y
        cops.append((cx, cy))
    return tuple(cops), clipped
