"""Preview control (cart-table LIPM, BWC formulation) and the LIPM maps: properties, not timings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lerobot_tact.controllers.footstep_planner import FootstepParams, FootstepPlanner
from lerobot_tact.controllers.preview_control import (
    PreviewController,
    PreviewControlParams,
    dcm,
    lipm_step,
    omega,
    preview_gains,
    zmp_from_com,
)
from lerobot_tact.errors import TactError

H = 0.8
DT = 0.002
FEET = {"left": ((0.0, 0.105), 0.0), "right": ((0.0, -0.105), 0.0)}


@pytest.fixture(scope="module")
def params():
    return PreviewControlParams(com_height=H, dt=DT)


def test_params_validate():
    with pytest.raises(TactError, match="com_height"):
        PreviewControlParams(com_height=0.0)
    with pytest.raises(TactError, match="r_jerk"):
        PreviewControlParams(com_height=H, r_jerk=-1.0)
    with pytest.raises(TactError, match="horizon"):
        PreviewControlParams(com_height=H, dt=0.01, horizon=0.005)
    with pytest.raises(TactError):
        PreviewController("not params")  # type: ignore[arg-type]


def test_n_preview_and_cache(params):
    assert params.n_preview == 1000  # 2.0 s / 2 ms, robust to 2.0 / 0.002 round-off
    g1 = preview_gains(params)
    assert preview_gains(PreviewControlParams(com_height=H, dt=DT)) is g1  # cached per params
    assert g1.f.shape == (1000,)
    assert not g1.f.flags.writeable and not g1.K.flags.writeable
    assert g1.riccati_residual < 1e-10


def test_closed_loop_stable(params):
    eig = PreviewController(params).closed_loop_eigenvalues()
    assert np.all(np.abs(eig) < 1.0)
    assert np.abs(eig).max() == pytest.approx(0.9930, abs=1e-3)


def test_bwc_gains_reproduced():
    """At BWC's own settings (h 0.825 m, dt 5 ms) K and the slowest pole match the notes' sweep."""
    g = preview_gains(PreviewControlParams(com_height=0.825, dt=0.005))
    np.testing.assert_allclose(g.K, [2218.6, 1298.5, 193.4], atol=0.1)
    eig = np.linalg.eigvals(g.A - np.outer(g.B, g.K))
    assert np.abs(eig).max() == pytest.approx(0.983, abs=1e-3)


def test_preview_gains_relationships(params):
    g = preview_gains(params)
    m = 1.0 / (params.r_jerk + g.B @ g.P @ g.B)
    # First gain: f_0 = q (R + B'PB)^-1 B'C' (the jerk reacts to the next reference sample through C B).
    assert g.f[0] == pytest.approx(params.q_zmp * m * (g.C @ g.B), rel=1e-12)
    # Tail correction: the last gain uses P C' instead of C' q.
    ac = g.A - np.outer(g.B, g.K)
    n = params.n_preview
    assert g.f[-1] == pytest.approx(m * (np.linalg.matrix_power(ac, n - 1) @ g.B) @ (g.P @ g.C), rel=1e-9)
    # Steady state: at rest above a constant reference the jerk is zero, i.e. sum f = K[0].
    assert g.f.sum() == pytest.approx(g.K[0], rel=1e-6)
    # Same gains as the naive per-sample recurrence.
    v, naive = g.B.copy(), []
    for _ in range(n):
        naive.append(params.q_zmp * m * (g.C @ v))
        v = ac @ v
    naive[-1] = g.f[-1]
    np.testing.assert_allclose(g.f, naive, rtol=1e-9, atol=1e-12 * np.abs(g.f).max())


def test_preview_gains_decay(params):
    f = np.abs(preview_gains(params).f[:-1])  # the tail gain stands for the whole reference beyond
    peak = f.max()
    assert f[int(0.5 / DT) :].max() < 0.02 * peak
    assert f[int(1.0 / DT) :].max() < 1e-3 * peak
    # The envelope decreases: each 0.25 s block's maximum is below the previous one's.
    blocks = [f[i : i + 125].max() for i in range(0, f.size - 124, 125)]
    assert all(b < a for a, b in zip(blocks[:-1], blocks[1:], strict=True))


def test_rest_stays_at_rest(params):
    pc = PreviewController(params)
    pc.reset(np.array([0.1, -0.2]))
    window = np.tile([0.1, -0.2], (1000, 1))
    for _ in range(500):
        st = pc.update(window)
    np.testing.assert_allclose(st.com_pos, [0.1, -0.2], atol=1e-9)
    np.testing.assert_allclose(st.zmp, [0.1, -0.2], atol=1e-9)
    assert np.abs(st.com_jerk).max() < 1e-4


def test_short_window_holds_last_row(params):
    a, b = PreviewController(params), PreviewController(params)
    short = np.linspace([0.0, 0.0], [0.1, 0.05], 300)
    full = np.vstack([short, np.tile(short[-1], (700, 1))])
    sa, sb = a.update(short), b.update(full)
    np.testing.assert_allclose(sa.com_jerk, sb.com_jerk, rtol=1e-12)
    with pytest.raises(TactError, match="shape"):
        a.update(np.zeros((10, 3)))


def test_planned_zmp_is_cart_table_zmp(params):
    pc = PreviewController(params)
    window = np.tile([0.05, 0.0], (1000, 1))
    st = pc.update(window)
    st = pc.update(window)
    np.testing.assert_allclose(st.zmp, zmp_from_com(st.com_pos, st.com_acc, H, params.gravity), atol=1e-15)
    np.testing.assert_allclose(pc.zmp, st.zmp)
    np.testing.assert_allclose(pc.state, np.stack([st.com_pos, st.com_vel, st.com_acc]))


def test_tracks_step_sequence_reference(params):
    """On the pure cart-table model the plan tracks a 2 m walk's ZMP reference (15 steps, +-10.5 cm sway)."""
    planner = FootstepPlanner(FootstepParams(), FEET)
    steps = planner.walk_to(2.0, 0.0, 0.0, t_now=0.0)
    pc = PreviewController(params)
    pc.reset(np.zeros(2))
    n = int((steps[-1].transit_end + 1.0) / DT)
    err = np.empty(n)
    for k in range(n):
        window = planner.zmp_reference((k + 1) * DT, 1000, DT)
        st = pc.update(window)
        err[k] = np.linalg.norm(st.zmp - window[0])
    rms, worst = math.sqrt(np.mean(err**2)), err.max()
    assert rms < 2e-3  # measured 0.43 mm
    assert worst < 10e-3  # measured 4.0 mm
    np.testing.assert_allclose(st.com_pos, [2.0, 0.0], atol=2e-3)


def test_omega_and_dcm():
    w = omega(H)
    assert w == pytest.approx(math.sqrt(9.81 / H))
    np.testing.assert_allclose(dcm(np.array([1.0, 2.0]), np.array([w, -2 * w]), w), [2.0, 0.0])
    with pytest.raises(TactError):
        omega(-1.0)


def test_lipm_step_matches_closed_form():
    """x(t) = z + (x0 - z) cosh(w t) + v0 / w sinh(w t) for a constant ZMP, however the interval is cut."""
    w, z = omega(H), np.array([0.02, -0.01])
    x0, v0 = np.array([0.0, 0.03]), np.array([0.1, -0.05])
    t = 0.7
    exact = z + (x0 - z) * math.cosh(w * t) + v0 / w * math.sinh(w * t)
    exact_v = (x0 - z) * w * math.sinh(w * t) + v0 * math.cosh(w * t)
    x, v = x0, v0
    for _ in range(350):
        x, v = lipm_step(x, v, z, w, t / 350)
    np.testing.assert_allclose(x, exact, atol=1e-12)
    np.testing.assert_allclose(v, exact_v, atol=1e-12)
    # It solves the LIPM: the ZMP of the trajectory (c - c''/w^2 with c'' by central differences) is z.
    eps = 1e-4
    xp, _ = lipm_step(x0, v0, z, w, t + eps)
    xm, _ = lipm_step(x0, v0, z, w, t - eps)
    acc = (xp - 2 * exact + xm) / eps**2
    np.testing.assert_allclose(zmp_from_com(exact, acc, H, 9.81), z, atol=1e-5)


def test_dcm_dynamics():
    """xi' = w (xi - z): the DCM stays put when the ZMP is on it and diverges as exp(w t) otherwise."""
    w = omega(H)
    x0, v0 = np.array([0.05, 0.0]), np.array([0.1, 0.2])
    xi0 = dcm(x0, v0, w)
    x, v = lipm_step(x0, v0, xi0, w, 1.5)
    np.testing.assert_allclose(dcm(x, v, w), xi0, atol=1e-12)
    z = xi0 - 0.01
    x, v = lipm_step(x0, v0, z, w, 0.5)
    np.testing.assert_allclose(dcm(x, v, w), z + (xi0 - z) * math.exp(w * 0.5), atol=1e-12)


def test_advance_is_update_without_the_checks(params):
    """The hot path: ``advance`` and ``state_floats`` give the state of ``update`` bit for bit."""
    a, b = PreviewController(params), PreviewController(params)
    a.reset(np.array([0.01, -0.02]))
    b.reset(np.array([0.01, -0.02]))
    windows = [np.linspace([0.0, 0.0], [0.1, 0.05], n) for n in (1000, 1200, 300)]
    for w in windows:
        before = a.state_floats
        st = a.update(w)
        x = b.advance(w)
        assert x is b.state_floats and before is not a.state_floats  # replaced, not mutated
        np.testing.assert_array_equal(np.array(x), np.stack([st.com_pos, st.com_vel, st.com_acc]))
        np.testing.assert_array_equal(b.state, a.state)
    assert a.zmp_acc_factor == pytest.approx(-H / params.gravity, rel=1e-15)
    (cx, cy), _, (ax, ay) = a.state_floats
    np.testing.assert_array_equal(a.zmp, [cx + a.zmp_acc_factor * ax, cy + a.zmp_acc_factor * ay])
