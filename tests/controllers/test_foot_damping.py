"""Foot damping control (BWC gain table) and the closed-form wrench distribution."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lerobot_tact.controllers.foot_damping import (
    DampingGains,
    FootDamping,
    FootDampingParams,
    check_wrenches,
    measured_zmp,
    zmp_of,
)
from lerobot_tact.errors import TactError

DT = 0.002
MG = 75.0 * 9.81
FEET = {"left": (np.array([0.0, 0.105, 0.0]), 0.0), "right": (np.array([0.0, -0.105, 0.0]), 0.0)}


def wrench(fz=0.0, tx=0.0, ty=0.0, fx=0.0, fy=0.0):
    return np.array([fx, fy, fz, tx, ty, 0.0])


def both(left, right):
    return {"left": left, "right": right}


def nofilter() -> FootDamping:
    return FootDamping(FootDampingParams(wrench_filter_period=0.0))


def test_params_validate():
    with pytest.raises(TactError, match="damper_z"):
        DampingGains(0.0, 100.0, 0.0, 0.0, 0.0, 1.0)
    with pytest.raises(TactError, match="cop_margin"):
        FootDampingParams(cop_margin=0.07)
    with pytest.raises(TactError, match="phase"):
        FootDamping(FootDampingParams()).update(
            "flying", both(wrench(), wrench()), both(wrench(), wrench()), DT
        )
    with pytest.raises(TactError, match="wrench_meas"):
        FootDamping(FootDampingParams()).update("double", {"left": wrench()}, both(wrench(), wrench()), DT)
    with pytest.raises(TactError, match="dt"):
        FootDamping(FootDampingParams()).update(
            "double", both(wrench(), wrench()), both(wrench(), wrench()), 0.0
        )


def test_bwc_gain_table():
    p = FootDampingParams()
    assert (p.single_support.damper_rot, p.single_support.spring_rot, p.single_support.wrench_gain_rot) == (
        100.0,
        0.0,
        1.0,
    )
    assert p.single_support.wrench_gain_z == 0.0
    assert (p.double_support.damper_z, p.double_support.spring_z, p.double_support.wrench_gain_z) == (
        1e4,
        0.0,
        1.0,
    )
    assert p.swing.wrench_gain_z == p.swing.wrench_gain_rot == 0.0 and p.swing.spring_rot > 0


@pytest.mark.parametrize("phase", ["double", "left_support", "right_support"])
def test_zero_offsets_when_measured_equals_commanded(phase):
    fd = FootDamping(FootDampingParams())
    cmd = both(wrench(0.6 * MG, 3.0, -5.0, 10.0, 0.0), wrench(0.4 * MG, -2.0, 4.0))
    for _ in range(500):
        off = fd.update(phase, {k: v.copy() for k, v in cmd.items()}, cmd, DT)
    for side in ("left", "right"):
        np.testing.assert_array_equal(off[side], np.zeros(3))


def test_too_much_force_lifts_the_foot_in_double_support():
    fd = nofilter()
    cmd = both(wrench(0.5 * MG), wrench(0.5 * MG))
    meas = both(wrench(0.5 * MG + 50.0), wrench(0.5 * MG - 50.0))
    off = fd.update("double", meas, cmd, DT)
    assert off["left"][0] > 0 > off["right"][0]  # the overloaded foot rises (sole z up), the other one lowers
    # Rate: force-difference error / 2 / damper 1e4, as BWC's per-foot law when the totals agree.
    assert off["left"][0] == pytest.approx(DT * 50.0 / 1e4)
    assert off["right"][0] == pytest.approx(-DT * 50.0 / 1e4)
    # A common excess (both feet) does not move them: it is not a force difference.
    fd2 = nofilter()
    off2 = fd2.update("double", both(wrench(0.5 * MG + 30), wrench(0.5 * MG + 30)), cmd, DT)
    assert off2["left"][0] == off2["right"][0] == 0.0


def test_roll_pitch_damping_signs_in_single_support():
    """CoP left of / behind the command (tx / ty above it) rolls / pitches the sole positively: lifting that
    edge moves the CoP back. Left support: the right foot swings and ignores its wrench."""
    fd = nofilter()
    cmd = both(wrench(MG, tx=0.0, ty=0.0), wrench())
    meas = both(wrench(MG, tx=20.0, ty=10.0), wrench(0.0, tx=50.0, ty=50.0))
    off = fd.update("left_support", meas, cmd, DT)
    assert off["left"][1] == pytest.approx(DT * 20.0 / 100.0)  # damper 100, wrench gain 1, no spring
    assert off["left"][2] == pytest.approx(DT * 10.0 / 100.0)
    assert off["left"][0] == 0.0  # no z force control in single support
    np.testing.assert_array_equal(off["right"], np.zeros(3))
    # No spring: the offset stays once the error is gone.
    off = fd.update("left_support", cmd, cmd, DT)
    assert off["left"][1] == pytest.approx(DT * 20.0 / 100.0)


def test_closed_loop_on_a_compliant_ground_converges_to_the_command():
    """Ground model: rolling the sole by d lowers tx by k d (the lifted edge unloads). The damping drives the
    measured torque to the commanded one; likewise the force difference in double support."""
    k_roll, k_z = 3000.0, 2e5  # [N m/rad], [N/m]
    fd = FootDamping(FootDampingParams())
    cmd = both(wrench(0.5 * MG, tx=5.0), wrench(0.5 * MG))
    off = {"left": np.zeros(3), "right": np.zeros(3)}
    for _ in range(int(1.5 / DT)):
        dzl, dzr = off["left"][0], off["right"][0]
        meas = both(
            wrench(0.5 * MG + 40.0 - k_z * (dzl - dzr) / 2, tx=25.0 - k_roll * off["left"][1]),
            wrench(0.5 * MG - 40.0 + k_z * (dzl - dzr) / 2, tx=-k_roll * off["right"][1]),
        )
        off = fd.update("double", meas, cmd, DT)
    assert abs(meas["left"][3] - 5.0) < 0.05
    assert abs(meas["left"][2] - meas["right"][2]) < 1.0


def test_swing_pulls_offsets_back_to_zero():
    fd = nofilter()
    meas = both(wrench(MG, tx=300.0), wrench(0.0))
    cmd = both(wrench(MG), wrench(0.0))
    for _ in range(200):
        off = fd.update("left_support", meas, cmd, DT)
    roll0 = off["left"][1]
    assert roll0 > 0.1
    zero = both(wrench(), wrench())
    for _ in range(int(0.5 / DT)):  # the left foot now swings: spring 400 / damper 40 -> tau 0.1 s
        off = fd.update("right_support", zero, zero, DT)
    assert 0 < off["left"][1] < roll0 * math.exp(-0.5 / 0.1) * 1.2


def test_saturation():
    fd = nofilter()
    meas = both(wrench(MG + 1e5, tx=1e5, ty=-1e5), wrench(0.0))
    cmd = both(wrench(MG), wrench(0.0))
    for _ in range(2000):
        off = fd.update("double", meas, cmd, DT)
    p = fd.params
    np.testing.assert_allclose(off["left"], [p.max_dz, p.max_dangle, -p.max_dangle])
    np.testing.assert_allclose(off["right"][0], -p.max_dz)


def test_measured_wrench_low_pass():
    fd = FootDamping(FootDampingParams(wrench_filter_period=0.01))
    cmd = both(wrench(MG), wrench())
    fd.update("left_support", cmd, cmd, DT)  # initialises the filter at the command
    off = fd.update("left_support", both(wrench(MG, tx=100.0), wrench()), cmd, DT)
    a = DT / (0.01 + DT)
    assert off["left"][1] == pytest.approx(DT * a * 100.0 / 100.0)


def test_distribute_wrench_realises_the_zmp():
    fd = FootDamping(FootDampingParams())
    z = np.array([0.03, 0.02])
    out = fd.distribute_wrench(z, MG, FEET, {"left": 0.7, "right": 0.3}, total_fxy=np.array([20.0, -10.0]))
    assert out["left"][2] + out["right"][2] == pytest.approx(MG)
    assert out["left"][2] == pytest.approx(0.7 * MG)
    np.testing.assert_allclose(out["left"][:2] + out["right"][:2], [20.0, -10.0])
    np.testing.assert_allclose(measured_zmp(out, FEET), z, atol=1e-12)
    assert out["left"][5] == out["right"][5] == 0.0


def test_distribute_wrench_single_support_and_clipping():
    fd = FootDamping(FootDampingParams())
    yaw = 0.4
    feet = {"left": (np.array([0.2, 0.1]), yaw), "right": (np.array([0.0, -0.1]), 0.0)}
    z = np.array([0.2 + 0.03 * math.cos(yaw), 0.1 + 0.03 * math.sin(yaw)])  # 3 cm ahead along the left sole
    out = fd.distribute_wrench(z, MG, feet, {"left": 1.0, "right": 0.0})
    np.testing.assert_array_equal(out["right"], np.zeros(6))
    np.testing.assert_allclose([-out["left"][4] / MG, out["left"][3] / MG], [0.03, 0.0], atol=1e-12)
    np.testing.assert_allclose(measured_zmp(out, feet), z, atol=1e-12)
    # Far outside the sole: the CoP saturates at the sole edge less the margin.
    far = fd.distribute_wrench(np.array([1.0, -1.0]), MG, FEET, {"left": 1.0, "right": 0.0})
    p = fd.params
    cop = np.array([-far["left"][4], far["left"][3]]) / MG
    np.testing.assert_allclose(cop, [p.sole_half_length - p.cop_margin, -(p.sole_half_width - p.cop_margin)])
    with pytest.raises(TactError, match="support_weights"):
        fd.distribute_wrench(z, MG, FEET, {"left": 1.5, "right": -0.5})


def test_distribute_wrench_shifts_weight_to_a_zmp_beyond_the_common_offset():
    """Double support: a ZMP between the feet is realised exactly whatever the planned shares; one beyond
    the outer foot loads that foot alone, with its CoP at the sole edge less the margin."""
    fd = FootDamping(FootDampingParams())
    p = fd.params
    ly = p.sole_half_width - p.cop_margin
    planned = {"left": 0.5, "right": 0.5}
    z = np.array([0.02, 0.09])  # 9 cm left of the feet's centre: beyond the 5 cm common offset
    out = fd.distribute_wrench(z, MG, FEET, planned)
    assert out["left"][2] > 0.5 * MG
    assert out["left"][2] + out["right"][2] == pytest.approx(MG)
    np.testing.assert_allclose(measured_zmp(out, FEET), z, atol=1e-12)
    beyond = fd.distribute_wrench(np.array([0.0, 0.4]), MG, FEET, planned)
    assert beyond["left"][2] == pytest.approx(MG) and beyond["right"][2] == 0.0
    np.testing.assert_allclose(measured_zmp(beyond, FEET), [0.0, FEET["left"][0][1] + ly], atol=1e-12)


def test_distribute_wrench_realises_every_zmp_of_the_support_hull():
    """Property (side-by-side soles): any ZMP in the convex hull of both shrunk soles is realised exactly,
    from any planned share strictly between 0 and 1; the forces stay non-negative and sum to the total."""
    fd = FootDamping(FootDampingParams())
    p = fd.params
    lx, ly = p.sole_half_length - p.cop_margin, p.sole_half_width - p.cop_margin
    y_left, y_right = FEET["left"][0][1], FEET["right"][0][1]
    rng = np.random.default_rng(0)
    for _ in range(500):
        z = np.array([rng.uniform(-lx, lx), rng.uniform(y_right - ly, y_left + ly)])
        wl = float(rng.uniform(0.01, 0.99))
        out = fd.distribute_wrench(z, MG, FEET, {"left": wl, "right": 1.0 - wl})
        assert min(out["left"][2], out["right"][2]) >= 0.0
        assert out["left"][2] + out["right"][2] == pytest.approx(MG)
        # The feet's joint CoP, every foot counted (measured_zmp drops a foot below min_fz).
        zmp = (
            sum(out[s][2] * FEET[s][0][:2] + np.array([-out[s][4], out[s][3]]) for s in ("left", "right"))
            / MG
        )
        np.testing.assert_allclose(zmp, z, atol=1e-9)


def test_distribute_wrench_keeps_the_planned_share_in_single_support():
    """A planned share of 0 or 1 (the other foot may swing) is kept even when the CoP saturates."""
    fd = FootDamping(FootDampingParams())
    out = fd.distribute_wrench(np.array([0.0, -0.3]), MG, FEET, {"left": 1.0, "right": 0.0})
    assert out["left"][2] == pytest.approx(MG) and out["right"][2] == 0.0


def test_measured_zmp_unloaded_is_nan():
    assert np.all(np.isnan(measured_zmp(both(wrench(1.0), wrench(0.0)), FEET)))
    z = measured_zmp(
        both(wrench(100.0, tx=0.0, ty=-2.0), wrench(0.0)), FEET
    )  # CoP 2 cm ahead of the left sole
    np.testing.assert_allclose(z, [0.02, 0.105])


def test_float_paths_equal_the_checked_ones():
    """The float paths (check_wrenches, zmp_of, distribute, step, offset_floats) equal the checked API."""
    flat = {s: (float(p[0]), float(p[1]), float(y)) for s, (p, y) in FEET.items()}
    meas = both(wrench(400.0, tx=3.0, ty=-5.0, fx=2.0), wrench(300.0, tx=-1.0, ty=2.0))
    checked = check_wrenches("meas", meas)
    assert checked == {s: meas[s].tolist() for s in meas}
    np.testing.assert_array_equal(measured_zmp(meas, FEET), zmp_of(checked, flat, 10.0))
    assert zmp_of(check_wrenches("w", both(wrench(1.0), wrench(0.0))), flat, 10.0) is None
    with pytest.raises(TactError, match=r"meas\['right'\]"):
        check_wrenches("meas", both(wrench(), np.zeros(5)))
    a, b = FootDamping(FootDampingParams()), FootDamping(FootDampingParams())
    z = np.array([0.03, 0.02])
    cmd = a.distribute_wrench(z, MG, FEET, {"left": 0.7, "right": 0.3}, total_fxy=np.array([20.0, -10.0]))
    cmd_floats = b.distribute(0.03, 0.02, MG, (20.0, -10.0), flat, 0.7)
    for s in cmd:
        np.testing.assert_array_equal(cmd[s], cmd_floats[s])
    for phase in ("double", "left_support", "double", "right_support"):
        off = a.update(phase, meas, cmd, DT)
        live = b.offset_floats
        b.step(phase, checked, cmd_floats, DT)
        assert b.offset_floats is live  # the live dict: copy it to keep a tick's offsets
        for s in off:
            np.testing.assert_array_equal(off[s], b.offset_floats[s])
            np.testing.assert_array_equal(b.offsets[s], b.offset_floats[s])
