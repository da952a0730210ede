"""Walking controller on pure-LIPM plants: tracking, DCM disturbance recovery, feet targets, commands."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lerobot_tact.controllers.dcm_feedback import DcmFeedbackParams
from lerobot_tact.controllers.foot_damping import measured_zmp
from lerobot_tact.controllers.preview_control import lipm_step
from lerobot_tact.controllers.walking_controller import WalkingController, WalkingControllerParams
from lerobot_tact.errors import TactError

H = 0.8
DT = 0.002
MASS = 75.0
FEET = {"left": ((0.0, 0.105, 0.0), 0.0), "right": ((0.0, -0.105, 0.0), 0.0)}
STAND = {
    "left": np.array([0.0, 0.0, MASS * 9.81 / 2, 0, 0, 0]),
    "right": np.array([0.0, 0.0, MASS * 9.81 / 2, 0, 0, 0]),
}


def make(**kw) -> WalkingController:
    return WalkingController(WalkingControllerParams(mass=MASS, **kw), H, FEET, DT)


def simulate_force_plant(wc, t_end, push_at=None, push=(0.0, 0.0)):
    """Plant whose ZMP is that of the commanded foot wrenches (perfect force control): c'' = w^2 (c - z).

    Returns per-tick arrays: DCM error (n, 2), |com target - plant CoM at t + dt| (n,), realised minus
    reference ZMP (n, 2), and the final plant CoM.
    """
    w = wc.omega
    c, v = np.zeros(2), np.zeros(2)
    meas = STAND
    n = round(t_end / DT)
    dcm_err, target_err, zmp_err = np.empty((n, 2)), np.empty(n), np.empty((n, 2))
    for k in range(n):
        t = k * DT
        if push_at is not None and k == round(push_at / DT):
            v = v + np.asarray(push)
        out = wc.update(t, np.r_[c, H], np.r_[v, 0.0], meas, DT)
        d = out.diagnostics
        feet = {s: (p, y) for s, (p, y) in d["feet_plan"].items()}
        z = measured_zmp(d["wrench_cmd"], feet)
        c, v = lipm_step(c, v, z, w, DT)
        meas = d["wrench_cmd"]  # the feet realise the commanded wrenches
        dcm_err[k] = d["dcm_meas"] - d["dcm_plan"]
        target_err[k] = np.linalg.norm(out.com[:2] - c)
        zmp_err[k] = z - d["zmp_ref"]
    return dcm_err, target_err, zmp_err, c


def simulate_position_plant(wc, t_end, lag=0.02, jump_at=None, jump=(0.0, 0.0)):
    """Plant whose CoM follows the CoM target through a first-order lag (stiff position control); the realised
    ZMP is the LIPM ZMP of that motion, c - c''/w^2."""
    w = wc.omega
    c, v = np.zeros(2), np.zeros(2)
    a = DT / (lag + DT)
    n = round(t_end / DT)
    dcm_err, zmp_err, zmp = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    for k in range(n):
        t = k * DT
        if jump_at is not None and k == round(jump_at / DT):
            c = c + np.asarray(jump)
        out = wc.update(t, np.r_[c, H], np.r_[v, 0.0], STAND, DT)
        d = out.diagnostics
        c_next = c + a * (out.com[:2] - c)
        v_next = (c_next - c) / DT
        zmp[k] = c - (v_next - v) / DT / w**2
        zmp_err[k] = zmp[k] - d["zmp_ref"]
        dcm_err[k] = d["dcm_meas"] - d["dcm_plan"]
        c, v = c_next, v_next
    return dcm_err, zmp_err, c


def test_params_and_inputs_validate():
    with pytest.raises(TactError, match="mass"):
        WalkingControllerParams(mass=0.0)
    with pytest.raises(TactError, match="measured_com_tau"):
        WalkingControllerParams(mass=MASS, measured_com_tau=-1.0)
    wc = make()
    with pytest.raises(TactError, match="dt"):
        wc.update(0.0, np.array([0, 0, H]), np.zeros(3), STAND, 0.004)
    with pytest.raises(TactError, match="com_meas"):
        wc.update(0.0, np.zeros(2), np.zeros(3), STAND, DT)
    with pytest.raises(TactError, match="wrench_meas"):
        wc.update(0.0, np.array([0, 0, H]), np.zeros(3), {"left": np.zeros(6)}, DT)


def test_standing_is_a_fixed_point():
    wc = make()
    for k in range(200):
        out = wc.update(k * DT, np.array([0.0, 0.0, H]), np.zeros(3), STAND, DT)
    np.testing.assert_allclose(out.com, [0.0, 0.0, H], atol=1e-12)
    d = out.diagnostics
    for key in ("zmp_ref", "zmp_plan", "zmp_ctrl", "zmp_meas", "dcm_plan", "dcm_meas"):
        np.testing.assert_allclose(d[key], [0.0, 0.0], atol=1e-12, err_msg=key)
    assert out.phase == d["phase"] == "double"
    for side, (pos, rot) in out.feet.items():
        np.testing.assert_allclose(pos, FEET[side][0], atol=1e-12)
        np.testing.assert_allclose(rot, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(d["wrench_cmd"][side], STAND[side], atol=1e-9)
        np.testing.assert_array_equal(d["damping_offsets"][side], np.zeros(3))


def test_dcm_error_decays_on_force_plant_when_standing():
    """A 5 cm/s push on a standing robot: the DCM error decays at omega (k_xi - 1) with k_xi = 2."""
    wc = make(measured_com_tau=0.0)
    dcm_err, target_err, _, c = simulate_force_plant(wc, 3.0, push_at=1.0, push=(0.05, 0.05))
    e = np.linalg.norm(dcm_err, axis=1)
    i = round(1.0 / DT)
    assert e[i] == pytest.approx(0.05 * math.sqrt(2) / wc.omega, rel=1e-3)
    ratio = e[i + round(0.5 / DT)] / e[i]
    assert ratio == pytest.approx(
        math.exp(-wc.omega * (2.0 - 1.0) * 0.5), rel=0.05
    )  # measured 0.171 vs 0.174
    assert e[-1] < 1e-3 * e[i]
    # With measured_com_tau = 0 the IK target is exactly the plant's next CoM.
    assert target_err.max() < 1e-9
    np.testing.assert_allclose(c, [0.0, 0.0], atol=1e-4)


@pytest.mark.parametrize("ff", [0.0, 0.02])
def test_walking_recovers_from_push_on_force_plant(ff):
    wc = make(measured_com_tau=0.0, dcm=DcmFeedbackParams(zmp_ff_gain=ff))
    wc.walk_to(1.0, 0.0, 0.0, t_now=0.0)
    dcm_err, _, zmp_err, c = simulate_force_plant(wc, 9.0, push_at=4.0, push=(0.05, 0.05))
    e = np.linalg.norm(dcm_err, axis=1)
    i = round(4.0 / DT)
    before = e[:i].max()
    assert before < (1.5e-3 if ff == 0.0 else 20e-3)  # measured 0.69 mm; 12.5 mm with the ZMP feed-forward
    assert e[i + round(1.0 / DT) :].max() < max(0.1 * e[i], 1.05 * before)  # back to the undisturbed level
    assert e[-1] < 1e-3
    np.testing.assert_allclose(c, [1.0, 0.0], atol=0.01)
    assert not wc.is_walking


def test_walking_tracks_on_position_plant_with_default_params():
    """Default (measured_com_tau = inf) on a CoM that follows its target with a 20 ms lag: the realised ZMP
    tracks the footstep reference, and a 2 cm CoM jump is recovered."""
    wc = make()
    wc.walk_to(1.0, 0.0, 0.0, t_now=0.0)
    dcm_err, zmp_err, c = simulate_position_plant(wc, 9.0, jump_at=4.0, jump=(0.0, 0.02))
    i = round(4.0 / DT)
    z = np.linalg.norm(zmp_err[:i], axis=1)
    assert math.sqrt(np.mean(z**2)) < 2e-3  # measured 0.9 mm
    assert z.max() < 10e-3  # measured 3.8 mm
    e = np.linalg.norm(dcm_err, axis=1)
    assert e[i + round(1.0 / DT) :].max() < 2e-3
    np.testing.assert_allclose(c, [1.0, 0.0], atol=0.01)


def test_position_plant_with_tau_zero_lags_behind():
    """Why the default is not 0: restarting from a lagging measurement every tick stalls the walk."""
    wc = make(measured_com_tau=0.0)
    wc.walk_to(1.0, 0.0, 0.0, t_now=0.0)
    _, _, c = simulate_position_plant(wc, 9.0)
    assert c[0] < 0.5


def test_feet_targets_swing_and_damping():
    wc = make()
    step = wc.walk_to(0.3, 0.0, 0.0, t_now=0.0)[0]  # left foot swings first
    com = np.array([0.0, 0.0, H])
    t_mid = 0.5 * (step.swing_start + step.swing_end)
    k = 0
    while k * DT < t_mid - DT / 2:
        out = wc.update(k * DT, com, np.zeros(3), STAND, DT)
        com = out.com
        k += 1
    assert out.phase == "right_support"
    assert out.feet["left"][0][2] == pytest.approx(wc.params.footstep.swing_height, abs=1e-4)
    for _, rot in out.feet.values():
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    # In double support, an overloaded left foot gets lifted and tilted by the damping.
    wc2 = make()
    meas = {
        "left": np.array([0.0, 0.0, MASS * 9.81 / 2 + 100.0, 5.0, 0.0, 0.0]),
        "right": np.array([0.0, 0.0, MASS * 9.81 / 2 - 100.0, 0.0, 0.0, 0.0]),
    }
    for k in range(100):
        out = wc2.update(k * DT, np.array([0.0, 0.0, H]), np.zeros(3), meas, DT)
    assert out.feet["left"][0][2] > 0 > out.feet["right"][0][2]
    droll = out.diagnostics["damping_offsets"]["left"][1]
    assert droll > 0
    np.testing.assert_allclose(out.feet["left"][1][2, 1], math.sin(droll), atol=1e-12)  # rotation about x


def test_commands_and_is_walking():
    wc = make()
    assert not wc.is_walking
    wc.set_velocity(0.1, 0.0, 0.0, t_now=0.0)
    assert wc.is_walking and len(wc.planner.queue) == 3
    with pytest.raises(TactError):
        wc.walk_to(1.0, 0.0, 0.0, t_now=0.0)
    com = np.array([0.0, 0.0, H])
    k = 0
    for k in range(round(3.0 / DT)):
        out = wc.update(k * DT, com, np.zeros(3), STAND, DT)
        com = out.com
        assert len(wc.planner.queue) == 3
    wc.stop(k * DT)
    while wc.is_walking:
        k += 1
        com = wc.update(k * DT, com, np.zeros(3), STAND, DT).com
    assert com[0] > 0.05


def test_dcm_disabled_gives_the_planned_zmp_whatever_the_measurement():
    """``DcmFeedbackParams(enabled=False, zmp_ff_gain=0)``: z_ctrl is the planned ZMP, whatever the DCM."""
    off = make(dcm=DcmFeedbackParams(zmp_ff_gain=0.0, enabled=False))
    on = make(dcm=DcmFeedbackParams(zmp_ff_gain=0.0))
    off.walk_to(0.3, 0.0, 0.0, t_now=0.0)
    on.walk_to(0.3, 0.0, 0.0, t_now=0.0)
    com, vel = np.array([0.03, -0.02, H]), np.array([0.1, 0.05, 0.0])  # far from the plan
    for k in range(800):
        d_off = off.update(k * DT, com, vel, STAND, DT).diagnostics
        d_on = on.update(k * DT, com, vel, STAND, DT).diagnostics
        np.testing.assert_array_equal(d_off["zmp_ctrl"], d_off["zmp_plan"])
        np.testing.assert_allclose(
            d_on["zmp_ctrl"] - d_on["zmp_plan"], 2.0 * (d_on["dcm_meas"] - d_on["dcm_plan"]), atol=1e-12
        )


def test_set_dcm_params_switches_the_gains_and_keeps_the_state():
    wc, ref = make(), make(dcm=DcmFeedbackParams(enabled=False))
    com = np.array([0.01, 0.0, H])
    for k in range(50):
        wc.update(k * DT, com, np.zeros(3), STAND, DT)
        ref.update(k * DT, com, np.zeros(3), STAND, DT)
    wc.set_dcm_params(DcmFeedbackParams(enabled=False))
    assert wc.params.dcm == DcmFeedbackParams(enabled=False) and wc.params.mass == MASS
    np.testing.assert_array_equal(wc.preview.state, ref.preview.state)  # the plan was not restarted
    d, d_ref = (c.update(50 * DT, com, np.zeros(3), STAND, DT).diagnostics for c in (wc, ref))
    np.testing.assert_array_equal(d["zmp_ctrl"], d_ref["zmp_ctrl"])
    with pytest.raises(TactError, match="dcm"):
        wc.set_dcm_params("off")  # type: ignore[arg-type]
