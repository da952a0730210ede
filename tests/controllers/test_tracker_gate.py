import numpy as np
import pytest

from lerobot_tact.controllers.retargeting import rest_action
from lerobot_tact.controllers.rotations import matrix_from_rot6d, rot6d_from_matrix, rotation_angle
from lerobot_tact.controllers.tracker_gate import TrackerGate, TrackerGateParams, smoothstep
from lerobot_tact.errors import TactError
from lerobot_tact.features import ACT_L_WRIST, ACT_L_WRIST_ROT6D, ACT_R_ELBOW

DT = 0.01  # control period [s]
EVERY = 3  # a tracker sample every 3 ticks (33 Hz)


def _held():
    return rest_action()


def _live():
    a = rest_action()
    a[ACT_L_WRIST] += [0.1, 0.05, 0.2]
    a[ACT_L_WRIST_ROT6D] = rot6d_from_matrix(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]))  # 90 deg yaw
    return a


def _run(gate, t0, duration, sample_fn):
    """Tick the gate; sample_fn(k, t) returns a sample or None. Returns times, weights, postures."""
    ts, ws, ps = [], [], []
    n = int(round(duration / DT))
    for k in range(n):
        t = t0 + k * DT
        sample = sample_fn(k, t) if k % EVERY == 0 else None
        ws.append(gate.update(t, sample, DT))
        ts.append(t)
        ps.append(gate.posture)
    return np.array(ts), np.array(ws), ps


def _engaged_gate():
    gate = TrackerGate()
    gate.reset(held=_held())
    live = _live()
    _run(gate, 0.0, 2.5, lambda k, t: live)
    assert gate.weight == 1.0
    return gate, live


def test_ramp_is_smooth_and_monotone_over_two_seconds():
    gate = TrackerGate()
    held, live = _held(), _live()
    gate.reset(held=held)
    assert gate.weight == 0.0 and np.array_equal(gate.posture, held)
    ts, ws, ps = _run(gate, 0.0, 2.5, lambda k, t: live)
    assert ws[0] == 0.0 and np.all(np.diff(ws) >= 0)
    assert ws[ts < 2.0 - 1e-9].max() < 1.0 and np.all(ws[ts >= 2.0 - 1e-9] == 1.0)
    assert abs(ws[np.argmin(abs(ts - 1.0))] - 0.5) < 1e-9  # smoothstep midpoint
    np.testing.assert_array_equal(ps[0], held)
    np.testing.assert_array_equal(ps[-1], live)
    # the commanded posture approaches the live one monotonically, positions and wrist rotation alike
    dist = [np.linalg.norm(p[ACT_L_WRIST] - live[ACT_L_WRIST]) for p in ps]
    ang = [
        rotation_angle(matrix_from_rot6d(p[ACT_L_WRIST_ROT6D]), matrix_from_rot6d(live[ACT_L_WRIST_ROT6D]))
        for p in ps
    ]
    assert np.all(np.diff(dist) <= 1e-15) and np.all(np.diff(ang) <= 1e-12)


def _assert_disengaged_and_holding(gate, reason, expected_hold, tail):
    assert gate.weight == 0.0 and not gate.engaged and gate.reason == reason
    for p in tail:
        np.testing.assert_array_equal(p, expected_hold)


def test_stale_stream_disengages_and_holds():
    gate, live = _engaged_gate()
    ts, ws, ps = _run(gate, 2.5, 4.0, lambda k, t: None)  # tracker silent
    last_sample_t = DT * EVERY * ((int(round(2.5 / DT)) - 1) // EVERY)  # stamp of the last sample sent
    assert np.all(ws[ts - last_sample_t < 3.0 - 1e-9] == 1.0)
    assert np.all(ws[ts - last_sample_t > 3.0 + 1e-9] == 0.0)
    _assert_disengaged_and_holding(gate, "stale", live, ps[-50:])


def test_sample_older_than_three_seconds_is_rejected():
    gate, live = _engaged_gate()
    gate.update(2.5, live, DT, stamp=-1.0)
    assert gate.reason == "non_monotonic"  # earlier than the previous stamp
    gate2 = TrackerGate()
    gate2.update(10.0, live, DT, stamp=6.9)
    assert gate2.reason == "stale" and gate2.weight == 0.0 and not gate2.engaged


def test_too_fast_disengages_and_holds():
    gate, live = _engaged_gate()
    jump = live.copy()
    jump[ACT_L_WRIST] += [0.6, 0.0, 0.0]  # 0.6 m in 1/33 s = 20 m/s
    gate.update(2.5, jump, DT)
    _assert_disengaged_and_holding(gate, "too_fast", live, [gate.posture])


def test_too_far_disengages_and_holds():
    gate, live = _engaged_gate()
    far = live.copy()
    far[ACT_R_ELBOW] = [0.0, -2.1, 0.0]  # 2.1 m from the waist, reached slowly
    t = 2.5
    for s in np.linspace(0, 1, 400)[1:]:
        step = live.copy()
        step[ACT_R_ELBOW] = (1 - s) * live[ACT_R_ELBOW] + s * far[ACT_R_ELBOW]
        t += 0.03
        gate.update(t, step, 0.03)
        if not gate.engaged:
            break
    assert gate.reason == "too_far"
    assert np.linalg.norm(gate.posture[ACT_R_ELBOW]) <= 2.0  # holds the last valid (within 2 m) posture


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_disengages_and_holds(bad):
    gate, live = _engaged_gate()
    corrupt = live.copy()
    corrupt[4] = bad
    gate.update(2.5, corrupt, DT)
    _assert_disengaged_and_holding(gate, "non_finite", live, [gate.posture])
    _, ws, ps = _run(gate, 2.51, 0.2, lambda k, t: None)
    assert np.all(ws == 0.0)
    _assert_disengaged_and_holding(gate, "non_finite", live, ps)


def test_reengage_ramps_from_held_to_live_without_jumps():
    gate, live = _engaged_gate()
    gate.update(2.5, np.full(26, np.nan), DT)  # fault
    held = gate.posture
    new_live = live.copy()
    new_live[ACT_L_WRIST] += [0.0, 0.0, -0.3]
    ts, ws, ps = _run(gate, 2.51, 2.5, lambda k, t: new_live)
    assert gate.engaged and ws[-1] == 1.0 and np.all(np.diff(ws) >= 0)
    np.testing.assert_array_equal(ps[0], held)
    np.testing.assert_array_equal(ps[-1], new_live)
    steps = [np.abs(b - a).max() for a, b in zip(ps[:-1], ps[1:], strict=True)]
    assert max(steps) < 0.3 * 1.5 * DT / 2.0 * 1.01  # smoothstep peak slope 1.5 / ramp


def test_disengage_mid_ramp_holds_the_blended_posture():
    gate = TrackerGate()
    held, live = _held(), _live()
    gate.reset(held=held)
    _run(gate, 0.0, 1.0, lambda k, t: live)
    w = gate.weight
    commanded = gate.posture
    assert 0.0 < w < 1.0
    gate.update(1.0, np.full(26, np.nan), DT)
    np.testing.assert_array_equal(gate.posture, commanded)
    np.testing.assert_allclose(commanded, gate.blend(held, live, w), atol=1e-15)


def test_first_engagement_without_held_posture_follows_live():
    gate = TrackerGate()
    live = _live()
    assert gate.posture is None
    gate.update(0.0, live, DT)
    np.testing.assert_array_equal(gate.posture, live)


def test_blend_and_params_validation():
    gate = TrackerGate()
    held, live = _held(), _live()
    np.testing.assert_array_equal(gate.blend(held, live, 0.0), held)
    np.testing.assert_array_equal(gate.blend(held, live, 1.0), live)
    mid = gate.blend(held, live, 0.5)
    assert abs(rotation_angle(matrix_from_rot6d(mid[ACT_L_WRIST_ROT6D])) - np.pi / 4) < 1e-12
    with pytest.raises(TactError, match="weight"):
        gate.blend(held, live, 1.5)
    with pytest.raises(TactError, match="max_speed"):
        TrackerGateParams(max_speed=0.0)
    with pytest.raises(TactError, match="non-decreasing"):
        gate.update(1.0, None, DT)
        gate.update(0.5, None, DT)
    with pytest.raises(TactError, match=r"\(26,\)"):
        TrackerGate().update(0.0, np.zeros(5), DT)
    np.testing.assert_allclose(smoothstep([-1, 0, 0.5, 1, 2]), [0, 0, 0.5, 1, 1])


def test_no_ramp_when_engage_ramp_is_zero():
    gate = TrackerGate(TrackerGateParams(engage_ramp=0.0))
    gate.reset(held=_held())
    assert gate.update(0.0, _live(), DT) == 1.0
