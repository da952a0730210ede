import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_tact.controllers.retargeting import (
    DEFAULT_HUMAN_ARMS,
    POSTURES,
    SIDES,
    TARGET_NAMES,
    ArmCalibration,
    ArmModel,
    ArmTargets,
    Calibration,
    Retargeter,
    fit_arm,
    mirror_action,
    rest_action,
)
from lerobot_tact.controllers.rotations import is_rotation, mirror_point, rot6d_from_matrix, rotation_angle
from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACT_L_ELBOW,
    ACT_L_GRIP,
    ACT_L_WRIST,
    ACT_L_WRIST_ROT6D,
    ACT_R_ELBOW,
    ACT_R_GRIP,
    ACT_R_WRIST,
    ACT_R_WRIST_ROT6D,
    ACTION_DIM,
)

# A robot whose limbs are 0.8 of the default human's, shoulders narrower and lower.
ROBOT = {
    "left": ArmModel((0.02, 0.16, 0.30), 0.8 * 0.30, 0.8 * 0.27),
    "right": ArmModel((0.02, -0.16, 0.30), 0.8 * 0.30, 0.8 * 0.27),
}
SIGN = {"left": 1.0, "right": -1.0}


def _synthetic_postures(rng, n, noise):
    """Straight-arm postures of a random human (shoulder, calibration rotation, lengths) with noise."""
    truth, postures = {}, {}
    for side in SIDES:
        s = np.array([0.05, SIGN[side] * 0.2, 0.4]) + rng.normal(scale=0.03, size=3)
        R = Rotation.from_rotvec(rng.normal(scale=0.3, size=3)).as_matrix()  # calibration -> aligned
        lu, lf = rng.uniform(0.27, 0.33), rng.uniform(0.24, 0.29)
        T = np.diag([1.0, SIGN[side], 1.0])
        postures[side] = {}
        for i, name in enumerate(POSTURES):
            d = R.T @ T[:, i]
            elbow = s + lu * d + rng.normal(scale=noise, size=(n, 3))
            wrist = s + (lu + lf) * d + rng.normal(scale=noise, size=(n, 3))
            postures[side][name] = (elbow, wrist)
        truth[side] = (s, R, lu, lf)
    return truth, postures


def _random_actions(rng, n):
    a = rng.uniform(-0.6, 0.6, size=(n, ACTION_DIM))
    rots = Rotation.random(2 * n, random_state=int(rng.integers(1 << 31))).as_matrix()
    a[:, ACT_L_WRIST_ROT6D] = rot6d_from_matrix(rots[:n])
    a[:, ACT_R_WRIST_ROT6D] = rot6d_from_matrix(rots[n:])
    a[:, [ACT_L_GRIP, ACT_R_GRIP]] = rng.uniform(0, 1, size=(n, 2))
    return a


def _calibrated(seed=0, mirror=True):
    _, postures = _synthetic_postures(np.random.default_rng(seed), 20, 0.005)
    return Calibration.calibrate(postures, ROBOT, mirror=mirror)


# --- calibration -------------------------------------------------------------------------------------------


def test_calibration_exact_without_noise():
    truth, postures = _synthetic_postures(np.random.default_rng(0), 1, 0.0)
    for refine in (False, True):
        cal = Calibration.calibrate(postures, ROBOT, mirror=False, refine=refine)
        for side in SIDES:
            s, R, lu, lf = truth[side]
            c = cal.side(side)
            assert np.abs(np.array(c.shoulder) - s).max() < 1e-9
            assert rotation_angle(c.rotation_matrix, R) < 1e-7
            assert abs(c.upper_arm_scale - ROBOT[side].upper_arm_length / lu) < 1e-9
            assert abs(c.forearm_scale - ROBOT[side].forearm_length / lf) < 1e-9


def test_calibration_recovers_truth_from_noisy_postures():
    """1 cm tracker noise, 150 samples a posture (5 s at 30 Hz), 20 random operators x 2 arms."""
    worst = np.zeros(4)
    for seed in range(20):
        truth, postures = _synthetic_postures(np.random.default_rng(100 + seed), 150, 0.01)
        cal = Calibration.calibrate(postures, ROBOT, mirror=False)
        for side in SIDES:
            s, R, lu, lf = truth[side]
            c = cal.side(side)
            err = [
                np.linalg.norm(np.array(c.shoulder) - s),
                np.degrees(rotation_angle(c.rotation_matrix, R)),
                abs(c.upper_arm_scale * lu / ROBOT[side].upper_arm_length - 1),
                abs(c.forearm_scale * lf / ROBOT[side].forearm_length - 1),
            ]
            worst = np.maximum(worst, err)
    assert worst[0] < 0.005, f"shoulder error {worst[0] * 1e3:.2f} mm"
    assert worst[1] < 1.0, f"rotation error {worst[1]:.3f} deg"
    assert worst[2] < 0.02 and worst[3] < 0.02, f"scale errors {worst[2]:.4f}, {worst[3]:.4f}"


def test_refinement_beats_line_intersection_on_rotation():
    worst = {False: 0.0, True: 0.0}
    for seed in range(20):
        truth, postures = _synthetic_postures(np.random.default_rng(100 + seed), 100, 0.01)
        for refine in worst:
            cal = Calibration.calibrate(postures, ROBOT, mirror=False, refine=refine)
            for side in SIDES:
                err = np.degrees(rotation_angle(cal.side(side).rotation_matrix, truth[side][1]))
                worst[refine] = max(worst[refine], err)
    assert worst[True] < worst[False]


def test_calibration_scales_compare_with_the_driven_robot_arm():
    truth, postures = _synthetic_postures(np.random.default_rng(3), 1, 0.0)
    robot = {"left": ArmModel((0, 0.2, 0.3), 0.20, 0.18), "right": ArmModel((0, -0.2, 0.3), 0.25, 0.22)}
    for mirror in (False, True):
        cal = Calibration.calibrate(postures, robot, mirror=mirror)
        assert cal.mirror is mirror
        for side in SIDES:
            driven = robot[("right" if side == "left" else "left") if mirror else side]
            assert abs(cal.side(side).upper_arm_scale - driven.upper_arm_length / truth[side][2]) < 1e-9
    with pytest.raises(TactError, match="mirror"):
        Retargeter(robot, Calibration.calibrate(postures, robot, mirror=True), mirror=False)


def test_calibration_rejects_bad_postures():
    _, postures = _synthetic_postures(np.random.default_rng(4), 5, 0.0)
    missing = {s: {k: v for k, v in postures[s].items() if k != "up"} for s in SIDES}
    with pytest.raises(TactError, match="up"):
        Calibration.calibrate(missing, ROBOT)
    parallel = {s: {k: postures[s]["forward"] for k in POSTURES} for s in SIDES}
    with pytest.raises(TactError, match="parallel"):
        Calibration.calibrate(parallel, ROBOT)
    nan = {s: dict(postures[s]) for s in SIDES}
    nan["left"]["up"] = (np.full(3, np.nan), np.zeros(3))
    with pytest.raises(TactError, match="NaN"):
        Calibration.calibrate(nan, ROBOT)
    with pytest.raises(TactError, match="left"):
        Calibration.calibrate({"right": postures["right"]}, ROBOT)


def test_fit_arm_accepts_single_samples():
    truth, postures = _synthetic_postures(np.random.default_rng(5), 1, 0.0)
    single = {k: (e[0], w[0]) for k, (e, w) in postures["left"].items()}
    arm, R = fit_arm(single, "left")
    assert abs(arm.upper_arm_length - truth["left"][2]) < 1e-9
    assert is_rotation(R)


def test_calibration_json_round_trip(tmp_path):
    cal = _calibrated()
    path = tmp_path / "calibration.json"
    cal.save(path)
    assert Calibration.load(path) == cal
    assert Calibration.from_dict(Calibration.default().to_dict()) == Calibration.default()
    with pytest.raises(TactError, match="format"):
        Calibration.from_dict({"format": "something else"})


def test_default_calibration():
    cal = Calibration.default()
    assert cal.mirror is None
    for side in SIDES:
        c = cal.side(side)
        assert c.upper_arm_scale == c.forearm_scale == 0.8
        np.testing.assert_array_equal(c.rotation_matrix, np.eye(3))
        assert c.shoulder == DEFAULT_HUMAN_ARMS[side].shoulder


def test_validation_errors_name_the_value():
    with pytest.raises(TactError, match="upper_arm_length"):
        ArmModel((0, 0.2, 0.3), -0.1, 0.2)
    with pytest.raises(TactError, match="shoulder"):
        ArmModel((0, 0.2), 0.3, 0.2)
    with pytest.raises(TactError, match="rotation"):
        ArmCalibration((0, 0, 0), rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(TactError, match="valid: exactly"):
        Retargeter({"left": ROBOT["left"]})


# --- mapping -----------------------------------------------------------------------------------------------


def test_default_calibration_maps_rest_pose_to_robot_rest_pose():
    """Arms hanging, forearms forward -> the robot's arms hanging, forearms forward, at its own lengths."""
    a = rest_action()
    for mirror in (True, False):
        t = Retargeter(ROBOT, mirror=mirror).map(a)
        for side in SIDES:
            arm, tgt = ROBOT[side], t.side(side)
            expected_elbow = np.array(arm.shoulder) + [0, 0, -arm.upper_arm_length]
            np.testing.assert_allclose(tgt.elbow, expected_elbow, atol=1e-12)
            np.testing.assert_allclose(tgt.wrist, expected_elbow + [arm.forearm_length, 0, 0], atol=1e-12)
            np.testing.assert_allclose(tgt.wrist_rot, np.eye(3), atol=1e-12)
            assert SIGN[side] * tgt.elbow[1] > 0  # the left arm stays on the left
            assert tgt.gripper_opening == 1.0  # trigger released -> open


def test_map_inverse_map_round_trip():
    rng = np.random.default_rng(6)
    a = _random_actions(rng, 200)
    for mirror in (True, False):
        rt = Retargeter(ROBOT, _calibrated(mirror=mirror), mirror=mirror)
        t = rt.map(a)
        assert t.left.elbow.shape == (200, 3) and t.right.wrist_rot.shape == (200, 3, 3)
        assert np.abs(rt.inverse_map(t) - a).max() < 1e-12
        t2 = rt.map(rt.inverse_map(t))
        for side in SIDES:
            for field in ("elbow", "wrist", "wrist_rot", "gripper_opening"):
                assert np.abs(getattr(t2.side(side), field) - getattr(t.side(side), field)).max() < 1e-12


def test_map_scales_each_segment_by_its_ratio():
    rng = np.random.default_rng(7)
    a = _random_actions(rng, 50)
    cal = _calibrated(mirror=False)
    t = Retargeter(ROBOT, cal, mirror=False).map(a)
    for side, (e_sl, w_sl) in {
        "left": (ACT_L_ELBOW, ACT_L_WRIST),
        "right": (ACT_R_ELBOW, ACT_R_WRIST),
    }.items():
        c = cal.side(side)
        human_upper = np.linalg.norm(a[:, e_sl] - np.array(c.shoulder), axis=1)
        human_fore = np.linalg.norm(a[:, w_sl] - a[:, e_sl], axis=1)
        robot_upper = np.linalg.norm(t.side(side).elbow - np.array(ROBOT[side].shoulder), axis=1)
        robot_fore = np.linalg.norm(t.side(side).wrist - t.side(side).elbow, axis=1)
        np.testing.assert_allclose(robot_upper, c.upper_arm_scale * human_upper, rtol=1e-12)
        np.testing.assert_allclose(robot_fore, c.forearm_scale * human_fore, rtol=1e-12)


def test_mirror_action_is_an_involution():
    a = _random_actions(np.random.default_rng(8), 100)
    np.testing.assert_array_equal(mirror_action(mirror_action(a)), a)
    m = mirror_action(a)
    np.testing.assert_array_equal(m[:, ACT_L_ELBOW], mirror_point(a[:, ACT_R_ELBOW]))
    np.testing.assert_array_equal(m[:, ACT_L_GRIP], a[:, ACT_R_GRIP])


def test_mirrored_retargeting_equals_unmirrored_of_mirrored_action():
    """With a left-right symmetric calibration, mirror=True is exactly mirror_action then mirror=False."""
    a = _random_actions(np.random.default_rng(9), 100)
    t1 = Retargeter(ROBOT, mirror=True).map(a)
    t2 = Retargeter(ROBOT, mirror=False).map(mirror_action(a))
    for side in SIDES:
        for field in ("elbow", "wrist", "wrist_rot", "gripper_opening"):
            assert np.abs(getattr(t1.side(side), field) - getattr(t2.side(side), field)).max() < 1e-12


def test_mirroring_maps_human_right_arm_to_robot_left_arm():
    rt = Retargeter(ROBOT, mirror=True)
    a = rest_action()
    base = rt.map(a)
    b = a.copy()
    b[ACT_R_WRIST] += [0.1, -0.1, 0.05]  # operator's right wrist forward, to their right, up
    b[ACT_R_GRIP] = 1.0
    moved = rt.map(b)
    np.testing.assert_allclose(moved.right.wrist, base.right.wrist, atol=1e-15)  # untouched
    np.testing.assert_allclose(
        moved.left.wrist - base.left.wrist, 0.8 * np.array([0.1, 0.1, 0.05]), atol=1e-12
    )
    assert moved.left.gripper_opening == 0.0 and moved.right.gripper_opening == 1.0


def test_map_orthonormalises_rot6d_and_clips_grips():
    a = rest_action()
    a[ACT_L_WRIST_ROT6D] = [2.0, 0.1, 0.0, 0.3, 1.5, 0.2]
    a[ACT_L_GRIP], a[ACT_R_GRIP] = 1.3, -0.2
    t = Retargeter(ROBOT, mirror=False).map(a)
    assert is_rotation(t.left.wrist_rot, atol=1e-12)
    assert t.left.gripper_opening == 0.0 and t.right.gripper_opening == 1.0


def test_map_rejects_bad_actions():
    rt = Retargeter(ROBOT)
    with pytest.raises(TactError, match=r"\(\.\.\., 26\)"):
        rt.map(np.zeros(25))
    a = rest_action()
    a[3] = np.nan
    with pytest.raises(TactError, match="NaN"):
        rt.map(a)


def test_shifted_adds_offsets():
    t = Retargeter(ROBOT).map(rest_action())
    s = t.shifted({"l_wrist": [0, 0, 0.01]})
    assert set(t.positions()) == set(TARGET_NAMES)
    np.testing.assert_allclose(s.left.wrist - t.left.wrist, [0, 0, 0.01])
    np.testing.assert_array_equal(s.left.elbow, t.left.elbow)
    np.testing.assert_array_equal(s.right.wrist, t.right.wrist)
    assert isinstance(s, ArmTargets)
    with pytest.raises(TactError, match="unknown target"):
        t.shifted({"l_hand": [0, 0, 0]})
