import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_tact.controllers.lag_filter import DEFAULT_TAU, FirstOrderLag, RotationLag, lag_alpha
from lerobot_tact.controllers.rotations import is_rotation, rotation_angle
from lerobot_tact.errors import TactError


def _time_to_fraction(values, dt, fraction):
    """First time a monotone step response (from 0 at t=0) crosses ``fraction``, interpolated."""
    v = np.concatenate([[0.0], values])
    k = int(np.argmax(v >= fraction))
    return dt * (k - 1 + (fraction - v[k - 1]) / (v[k] - v[k - 1]))


@pytest.mark.parametrize("dt", [0.002, 0.01])
def test_step_reaches_63_percent_at_tau(dt):
    lag = FirstOrderLag()
    assert lag.tau == DEFAULT_TAU == 0.16
    lag.reset(np.zeros(3))
    n = int(round(0.5 / dt))
    ys = np.array([lag.update(np.ones(3), dt)[0] for _ in range(n)])
    t63 = _time_to_fraction(ys, dt, 1.0 - np.exp(-1.0))
    assert abs(t63 - 0.16) < 0.05 * 0.16, t63
    # exact at the sample instants: y(k dt) = 1 - exp(-k dt / tau)
    np.testing.assert_allclose(ys, 1.0 - np.exp(-dt * np.arange(1, n + 1) / 0.16), rtol=1e-12)


def test_independent_of_step_size():
    rng = np.random.default_rng(0)
    a, b = FirstOrderLag(0.16), FirstOrderLag(0.16)
    a.reset(np.zeros(4))
    b.reset(np.zeros(4))
    target = rng.normal(size=4)
    dts = rng.uniform(0.001, 0.02, size=50)
    for dt in dts:
        a.update(target, dt)
    b.update(target, float(dts.sum()))
    np.testing.assert_allclose(a.value, b.value, rtol=1e-12)


def test_first_update_without_reset_starts_at_target_and_tau_zero_passes_through():
    lag = FirstOrderLag()
    np.testing.assert_array_equal(lag.update([1.0, 2.0], 0.002), [1.0, 2.0])
    passthrough = FirstOrderLag(0.0)
    passthrough.reset([0.0])
    np.testing.assert_array_equal(passthrough.update([5.0], 0.002), [5.0])
    assert lag_alpha(0.16, 0.0) == 0.0


def test_lag_validation():
    with pytest.raises(TactError, match="tau"):
        FirstOrderLag(-0.1)
    lag = FirstOrderLag()
    lag.reset(np.zeros(3))
    with pytest.raises(TactError, match="shape"):
        lag.update(np.zeros(2), 0.002)
    with pytest.raises(TactError, match="dt"):
        lag.update(np.zeros(3), -0.002)
    with pytest.raises(TactError, match="NaN"):
        lag.update([np.nan, 0, 0], 0.002)


@pytest.mark.parametrize("dt", [0.002, 0.01])
def test_rotation_lag_decays_angle_exponentially_on_the_geodesic(dt):
    axis = np.array([1.0, 2.0, -1.0]) / np.sqrt(6.0)
    R0 = Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix()
    R1 = R0 @ Rotation.from_rotvec(np.radians(90) * axis).as_matrix()
    lag = RotationLag(0.16)
    lag.reset(R0)
    n = int(round(0.16 / dt))
    for _ in range(n):
        R = lag.update(R1, dt)
    assert is_rotation(R, atol=1e-12)
    remaining = rotation_angle(R, R1) / np.radians(90)
    assert abs(remaining - np.exp(-1.0)) < 1e-9
    # still on the same axis
    rel = Rotation.from_matrix(R0.T @ R).as_rotvec()
    np.testing.assert_allclose(rel / np.linalg.norm(rel), axis, atol=1e-9)


def test_rotation_lag_batched_and_validation():
    R = Rotation.random(6, random_state=1).as_matrix().reshape(2, 3, 3, 3)
    lag = RotationLag()
    np.testing.assert_array_equal(lag.update(R, 0.002), R)
    with pytest.raises(TactError, match="shape"):
        lag.update(R[0], 0.002)


def test_rotation_lag_step_equals_slerp_by_alpha():
    """The quaternion step is the geodesic slerp of ``rotations.slerp``, for any pair not near 180 deg."""
    from lerobot_tact.controllers.rotations import slerp

    R0 = Rotation.random(50, random_state=3).as_matrix()
    R1 = Rotation.random(50, random_state=4).as_matrix()
    keep = rotation_angle(R0, R1) < np.pi - 1e-2
    lag = RotationLag(0.16)
    lag.reset(R0[keep])
    got = lag.update(R1[keep], 0.002)
    np.testing.assert_allclose(got, slerp(R0[keep], R1[keep], lag_alpha(0.16, 0.002)), atol=1e-12)
    assert is_rotation(got, atol=1e-12)


def test_set_target_then_advance_is_update_bit_for_bit():
    """The 500 Hz path (target set once, advanced each tick) computes exactly what ``update`` does."""
    rng = np.random.default_rng(5)
    x0, x1 = rng.normal(size=(2, 4, 3))
    R0 = Rotation.random(2, random_state=6).as_matrix()
    R1 = Rotation.random(2, random_state=7).as_matrix()
    a, b = FirstOrderLag(0.16), FirstOrderLag(0.16)
    ra, rb = RotationLag(0.16), RotationLag(0.16)
    a.reset(x0), b.reset(x0), ra.reset(R0), rb.reset(R0)
    target, R_target = x1.copy(), R1.copy()
    b.set_target(target)
    rb.set_target(R_target)
    target[:] = 0.0  # the lags keep their own copies of the targets
    R_target[:] = 0.0
    for _ in range(30):
        np.testing.assert_array_equal(b.advance(0.002), a.update(x1, 0.002))
        np.testing.assert_array_equal(rb.advance(0.002), ra.update(R1, 0.002))
    assert rotation_angle(rb.value[0], R1[0]) < rotation_angle(R0[0], R1[0])


def test_advance_needs_a_target_and_set_target_checks_it():
    for lag, bad_shape in ((FirstOrderLag(), np.zeros(2)), (RotationLag(), np.eye(3)[None].repeat(3, 0))):
        with pytest.raises(TactError, match="set_target"):
            lag.advance(0.002)
        lag.update(np.eye(3)[None].repeat(2, 0) if isinstance(lag, RotationLag) else np.zeros(3), 0.002)
        with pytest.raises(TactError, match="shape"):
            lag.set_target(bad_shape)
    with pytest.raises(TactError, match="NaN"):
        FirstOrderLag().set_target([0.0, np.inf])
    with pytest.raises(TactError, match="non-finite"):
        RotationLag().set_target(np.full((3, 3), np.nan))
