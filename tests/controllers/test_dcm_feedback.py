"""DCM feedback on the ZMP: the law, the gain condition k_xi > 1, and the error decay on the LIPM."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lerobot_tact.controllers.dcm_feedback import DcmFeedback, DcmFeedbackParams, com_acc_from_zmp
from lerobot_tact.controllers.preview_control import dcm, lipm_step, omega
from lerobot_tact.errors import TactError

H = 0.8


@pytest.mark.parametrize("k", [1.0, 0.5, -2.0, float("nan")])
def test_gain_must_exceed_one(k):
    with pytest.raises(TactError, match="k_xi"):
        DcmFeedbackParams(k_xi=k)


def test_ff_gain_validated():
    with pytest.raises(TactError, match="zmp_ff_gain"):
        DcmFeedbackParams(zmp_ff_gain=-0.1)
    with pytest.raises(TactError):
        DcmFeedback("not params")  # type: ignore[arg-type]


def test_control_zmp_law():
    fb = DcmFeedback(DcmFeedbackParams())
    z = fb.control_zmp(
        zmp_plan=np.array([0.1, -0.05]),
        zmp_ref_vel=np.array([0.5, 1.0]),
        xi_meas=np.array([0.13, -0.02]),
        xi_plan=np.array([0.12, -0.04]),
    )
    np.testing.assert_allclose(z, [0.1 + 0.02 * 0.5 + 2.0 * 0.01, -0.05 + 0.02 * 1.0 + 2.0 * 0.02])
    # No error, no reference motion: the plan itself.
    np.testing.assert_allclose(
        fb.control_zmp(np.ones(2), np.zeros(2), np.ones(2) * 3, np.ones(2) * 3), np.ones(2)
    )


def test_com_acc_from_zmp():
    w = omega(H)
    np.testing.assert_allclose(
        com_acc_from_zmp(np.array([0.1, 0.0]), np.array([0.0, 0.02]), w), [0.1 * w**2, -0.02 * w**2]
    )


@pytest.mark.parametrize("k", [1.5, 2.0, 4.0])
def test_dcm_error_decays_at_omega_k_minus_1(k):
    """On the LIPM driven by z_ctrl, the DCM error obeys e' = omega (1 - k) e."""
    w, dt = omega(H), 0.002
    fb = DcmFeedback(DcmFeedbackParams(k_xi=k, zmp_ff_gain=0.0))
    c_plan, v_plan = np.zeros(2), np.zeros(2)  # standing plan: z_plan = xi_plan = 0
    c, v = np.array([0.01, -0.02]), np.array([0.05, 0.0])  # disturbed state
    e0 = np.linalg.norm(dcm(c, v, w) - dcm(c_plan, v_plan, w))
    t_end = 0.5
    for _ in range(round(t_end / dt)):
        z = fb.control_zmp(np.zeros(2), np.zeros(2), dcm(c, v, w), dcm(c_plan, v_plan, w))
        c, v = lipm_step(c, v, z, w, dt)
    e1 = np.linalg.norm(dcm(c, v, w))
    # Exact in discrete time with the ZMP held per tick: each tick multiplies e by (k - (k - 1) e^{w dt}).
    expected = abs(k - (k - 1) * math.exp(w * dt)) ** round(t_end / dt)
    assert e1 / e0 == pytest.approx(expected, rel=1e-9)
    assert e1 / e0 == pytest.approx(math.exp(-w * (k - 1) * t_end), rel=0.1)  # continuous-time rate


def test_gain_one_or_less_would_not_stabilise():
    """The reason for the check: with k = 1 the DCM error stays, below 1 it grows (computed by hand here)."""
    w, dt = omega(H), 0.002
    for k, grows in ((1.0, False), (0.5, True)):
        c, v = np.array([0.01, 0.0]), np.zeros(2)
        e0 = np.linalg.norm(dcm(c, v, w))
        for _ in range(250):
            c, v = lipm_step(c, v, k * dcm(c, v, w), w, dt)
        e1 = np.linalg.norm(dcm(c, v, w))
        assert (e1 > 1.5 * e0) if grows else (e1 == pytest.approx(e0, rel=1e-9))


def test_disabled_feedback_drops_only_the_dcm_term():
    """``enabled=False``: plan + feed-forward, whatever the measured DCM (the push benchmark's baseline)."""
    z_plan, z_vel = np.array([0.01, -0.02]), np.array([0.3, 0.1])
    xi_plan, xi_meas = np.array([0.02, 0.0]), np.array([0.07, -0.04])
    on = DcmFeedback(DcmFeedbackParams(k_xi=2.0, zmp_ff_gain=0.02))
    off = DcmFeedback(DcmFeedbackParams(k_xi=2.0, zmp_ff_gain=0.02, enabled=False))
    np.testing.assert_allclose(off.control_zmp(z_plan, z_vel, xi_meas, xi_plan), z_plan + 0.02 * z_vel)
    np.testing.assert_allclose(
        on.control_zmp(z_plan, z_vel, xi_meas, xi_plan) - off.control_zmp(z_plan, z_vel, xi_meas, xi_plan),
        2.0 * (xi_meas - xi_plan),
    )
    assert off.params.gain == 0.0 and on.params.gain == 2.0
    with pytest.raises(TactError, match="enabled"):
        DcmFeedbackParams(enabled="no")


def test_float_step_path_equals_the_array_path():
    """``control_zmp_step`` (per-axis floats in the walking layer) is ``control_zmp`` on a step over dt."""
    rng = np.random.default_rng(3)
    dt = 0.002
    for enabled in (True, False):
        fb = DcmFeedback(DcmFeedbackParams(k_xi=2.5, zmp_ff_gain=0.03, enabled=enabled))
        for _ in range(20):
            z_plan, step, xi_meas, xi_plan = rng.normal(scale=0.1, size=(4, 2))
            floats = [
                fb.control_zmp_step(
                    float(z_plan[i]), float(step[i]), dt, float(xi_meas[i]), float(xi_plan[i])
                )
                for i in range(2)
            ]
            assert all(isinstance(z, float) for z in floats)
            np.testing.assert_array_equal(floats, fb.control_zmp_step(z_plan, step, dt, xi_meas, xi_plan))
            np.testing.assert_allclose(
                floats, fb.control_zmp(z_plan, step / dt, xi_meas, xi_plan), rtol=0, atol=1e-15
            )
            # A unit period makes the step a velocity: the array law bit for bit.
            np.testing.assert_array_equal(
                fb.control_zmp_step(z_plan, step, 1.0, xi_meas, xi_plan),
                fb.control_zmp(z_plan, step, xi_meas, xi_plan),
            )
