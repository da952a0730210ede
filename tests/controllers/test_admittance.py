import numpy as np
import pytest

from lerobot_tact.controllers.admittance import (
    DEFAULT_PATCHES,
    HANDLED_PATCHES,
    PATCH_NAMES,
    AdmittanceParams,
    TactileAdmittance,
)
from lerobot_tact.controllers.retargeting import TARGET_NAMES
from lerobot_tact.errors import TactError

DT = 0.002
N_OUT = np.array([0.0, 0.6, 0.8])  # outward patch normal
POINT = np.array([0.3, 0.25, 1.0])


def _press(force_n, tangential=(0.0, 0.0, 0.0), normal=N_OUT):
    """Wrench of an object pressing on a patch with ``force_n`` [N] plus a tangential (friction) part."""
    return (-force_n * np.asarray(normal) + np.asarray(tangential), np.asarray(normal), POINT)


def _steady(params, wrenches, **kw):
    adm = TactileAdmittance(params)
    return adm.update(wrenches, DT, **kw)


def _zero(shifts):
    return all(np.array_equal(v, np.zeros(3)) for v in shifts.values())


NO_LAG = AdmittanceParams(gain=1e-3, max_shift=0.05, tau=0.0)


def test_table_names_eleven_patches():
    assert len(PATCH_NAMES) == 11 and "chest" in PATCH_NAMES and "chest" not in HANDLED_PATCHES
    assert set(DEFAULT_PATCHES) == {
        "l_wrist",
        "r_wrist",
        "l_forearm_a",
        "l_forearm_b",
        "r_forearm_a",
        "r_forearm_b",
    }


def test_shift_is_proportional_and_against_the_pressure():
    s10 = _steady(NO_LAG, {"l_wrist": _press(10.0)})
    s20 = _steady(NO_LAG, {"l_wrist": _press(20.0)})
    np.testing.assert_allclose(s10["l_wrist"], -1e-3 * 10.0 * N_OUT, atol=1e-15)  # inward, 1 cm
    np.testing.assert_allclose(s20["l_wrist"], 2.0 * s10["l_wrist"], rtol=1e-12)
    assert set(s10) == set(TARGET_NAMES)
    for name in ("l_elbow", "r_elbow", "r_wrist"):
        np.testing.assert_array_equal(s10[name], np.zeros(3))


def test_shift_is_along_the_normal_and_uses_only_normal_pressure():
    friction = np.array([3.0, -4.0, 3.0]) - (np.array([3.0, -4.0, 3.0]) @ N_OUT) * N_OUT
    s = _steady(NO_LAG, {"r_wrist": _press(10.0, tangential=friction)})["r_wrist"]
    np.testing.assert_allclose(s, -0.01 * N_OUT, atol=1e-15)
    # a non-unit normal is normalised; a pulling (adhesive) force gives nothing
    s2 = _steady(NO_LAG, {"r_wrist": (-10.0 * N_OUT, 5.0 * N_OUT, POINT)})["r_wrist"]
    np.testing.assert_allclose(s2, s, atol=1e-15)
    assert _zero(_steady(NO_LAG, {"r_wrist": (+10.0 * N_OUT, N_OUT, POINT)}))


def test_shift_saturates():
    s = _steady(NO_LAG, {"l_wrist": _press(500.0)})["l_wrist"]
    assert abs(np.linalg.norm(s) - 0.05) < 1e-15
    np.testing.assert_allclose(s / np.linalg.norm(s), -N_OUT, atol=1e-15)
    # two patches on one target: the sum is saturated too
    both = _steady(NO_LAG, {"l_forearm_a": _press(80.0), "l_wrist": _press(40.0)})["l_wrist"]
    assert np.linalg.norm(both) <= 0.05 + 1e-15


def test_disabled_gives_zeros():
    params = AdmittanceParams(enabled=False, tau=0.0)
    assert _zero(_steady(params, {name: _press(30.0) for name in PATCH_NAMES}))


def test_unhandled_patches_give_zeros():
    # chest has no arm target; upper arms are handled but not in the default patch list
    others = ("chest", "l_upper_arm_a", "l_upper_arm_b", "r_upper_arm_a", "r_upper_arm_b")
    assert _zero(_steady(AdmittanceParams(tau=0.0), {name: _press(30.0) for name in others}))
    only_left = AdmittanceParams(tau=0.0, patches=("l_wrist",))
    assert _zero(_steady(only_left, {"r_wrist": _press(30.0), "l_forearm_a": _press(30.0)}))
    upper = AdmittanceParams(tau=0.0, patches=("r_upper_arm_b",))
    s = _steady(upper, {"r_upper_arm_b": _press(10.0)})
    np.testing.assert_allclose(s["r_elbow"], -0.01 * N_OUT, atol=1e-15)
    np.testing.assert_allclose(s["r_wrist"], -0.01 * N_OUT, atol=1e-15)


def test_forearm_split_by_contact_position():
    s = _steady(NO_LAG, {"l_forearm_b": _press(10.0)})
    np.testing.assert_allclose(s["l_elbow"], -0.005 * N_OUT, atol=1e-15)  # default split 0.5 / 0.5
    np.testing.assert_allclose(s["l_wrist"], -0.005 * N_OUT, atol=1e-15)
    elbow, wrist = POINT - [0.2, 0.0, 0.0], POINT + [0.2 / 3, 0.0, 0.0]  # contact at 3/4 of the forearm
    s = _steady(NO_LAG, {"l_forearm_b": _press(10.0)}, arm_points={"l_elbow": elbow, "l_wrist": wrist})
    np.testing.assert_allclose(s["l_elbow"], -0.0025 * N_OUT, atol=1e-15)
    np.testing.assert_allclose(s["l_wrist"], -0.0075 * N_OUT, atol=1e-15)


def test_lag_on_the_shift():
    params = AdmittanceParams(gain=1e-3, max_shift=0.05, tau=0.05)
    adm = TactileAdmittance(params)
    n = int(round(0.05 / DT))
    for _ in range(n):
        s = adm.update({"l_wrist": _press(10.0)}, DT)["l_wrist"]
    np.testing.assert_allclose(s, (1 - np.exp(-1)) * -0.01 * N_OUT, rtol=1e-9)
    for _ in range(2000):
        s = adm.update({"l_wrist": _press(1000.0)}, DT)["l_wrist"]
        assert np.linalg.norm(s) <= 0.05 + 1e-15
    adm.reset()
    assert _zero(adm.update({}, DT))


def test_deadband_and_output_rotation():
    params = AdmittanceParams(gain=1e-3, tau=0.0, deadband=3.0)
    assert _zero(_steady(params, {"l_wrist": _press(2.9)}))
    s = _steady(params, {"l_wrist": _press(13.0)})["l_wrist"]
    np.testing.assert_allclose(s, -0.01 * N_OUT, atol=1e-15)
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    r = _steady(params, {"l_wrist": _press(13.0)}, rotation=Rz)["l_wrist"]
    np.testing.assert_allclose(r, Rz @ s, atol=1e-15)


def test_validation():
    with pytest.raises(TactError, match="chest"):
        AdmittanceParams(patches=("chest",))
    with pytest.raises(TactError, match="gain"):
        AdmittanceParams(gain=-1.0)
    with pytest.raises(TactError, match="unknown skin patches"):
        TactileAdmittance().update({"l_hand": _press(1.0)}, DT)
    with pytest.raises(TactError, match="NaN"):
        TactileAdmittance().update({"l_wrist": (np.full(3, np.nan), N_OUT, POINT)}, DT)
    with pytest.raises(TactError, match="normal"):
        TactileAdmittance().update({"l_wrist": (np.ones(3), np.zeros(3), POINT)}, DT)
