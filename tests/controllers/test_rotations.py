import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_tact.controllers.rotations import (
    SAGITTAL_MIRROR,
    is_rotation,
    matrix_from_rot6d,
    mirror_point,
    mirror_rotation,
    project_to_so3,
    rot6d_from_matrix,
    rotation_angle,
    slerp,
)
from lerobot_tact.errors import TactError


def _rots(n, seed=0):
    return Rotation.random(n, random_state=seed).as_matrix()


def test_rot6d_layout_is_first_two_columns_column_wise():
    R = _rots(1)[0]
    r6 = rot6d_from_matrix(R)
    expected = [R[0, 0], R[1, 0], R[2, 0], R[0, 1], R[1, 1], R[2, 1]]
    np.testing.assert_array_equal(r6, expected)


def test_rot6d_round_trip_batched():
    R = _rots(1000).reshape(10, 100, 3, 3)
    back = matrix_from_rot6d(rot6d_from_matrix(R))
    assert back.shape == R.shape
    assert np.abs(back - R).max() < 1e-12


def test_gram_schmidt_gives_proper_rotation_and_keeps_first_direction():
    rng = np.random.default_rng(1)
    r6 = rng.normal(size=(500, 6))
    R = matrix_from_rot6d(r6)
    assert is_rotation(R, atol=1e-12)
    a1 = r6[:, :3] / np.linalg.norm(r6[:, :3], axis=1, keepdims=True)
    assert np.abs(R[:, :, 0] - a1).max() < 1e-12
    # a2 stays in the plane of the first two columns, on the positive side of b2
    assert np.all(np.einsum("ni,ni->n", R[:, :, 1], r6[:, 3:]) > 0)
    assert np.abs(np.einsum("ni,ni->n", R[:, :, 2], r6[:, 3:])).max() < 1e-12


@pytest.mark.parametrize(
    "bad", [np.zeros(6), np.array([1.0, 0, 0, 2.0, 0, 0]), np.array([np.nan, 0, 0, 0, 1, 0])]
)
def test_degenerate_rot6d_raises(bad):
    with pytest.raises(TactError):
        matrix_from_rot6d(bad)


def test_wrong_shapes_raise():
    with pytest.raises(TactError, match=r"\(\.\.\., 6\)"):
        matrix_from_rot6d(np.zeros(5))
    with pytest.raises(TactError, match=r"\(\.\.\., 3, 3\)"):
        rot6d_from_matrix(np.eye(4))


def test_mirror_is_an_involution_and_keeps_rotations_proper():
    R = _rots(200, seed=2)
    p = np.random.default_rng(2).normal(size=(200, 3))
    np.testing.assert_array_equal(mirror_rotation(mirror_rotation(R)), R)
    np.testing.assert_array_equal(mirror_point(mirror_point(p)), p)
    M = mirror_rotation(R)
    assert is_rotation(M, atol=1e-12)
    np.testing.assert_allclose(M, SAGITTAL_MIRROR @ R @ SAGITTAL_MIRROR, atol=1e-15)
    np.testing.assert_array_equal(mirror_point(p), p * [1, -1, 1])
    # consistent with points: mirror(R) mirror(v) = mirror(R v)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", M, mirror_point(p)), mirror_point(np.einsum("nij,nj->ni", R, p)), atol=1e-12
    )


def test_mirror_rotation_is_rpy_minus_roll_minus_yaw():
    rpy = np.array([0.3, -0.4, 1.1])
    R = Rotation.from_euler("xyz", rpy).as_matrix()
    expected = Rotation.from_euler("xyz", rpy * [-1, 1, -1]).as_matrix()
    np.testing.assert_allclose(mirror_rotation(R), expected, atol=1e-12)


def test_project_to_so3_recovers_perturbed_rotation():
    R = _rots(50, seed=3)
    noisy = R + 1e-4 * np.random.default_rng(3).normal(size=R.shape)
    P = project_to_so3(noisy)
    assert is_rotation(P, atol=1e-12)
    assert rotation_angle(P, R).max() < 1e-3
    # a reflection projects to a proper rotation
    assert is_rotation(project_to_so3(np.diag([1.0, 1.0, -1.0])), atol=1e-12)


def test_slerp_endpoints_and_midpoint():
    R0, R1 = _rots(2, seed=4)
    np.testing.assert_allclose(slerp(R0, R1, 0.0), R0, atol=1e-12)
    np.testing.assert_allclose(slerp(R0, R1, 1.0), R1, atol=1e-12)
    mid = slerp(R0, R1, 0.5)
    total = rotation_angle(R0, R1)
    assert abs(rotation_angle(R0, mid) - total / 2) < 1e-12
    assert abs(rotation_angle(mid, R1) - total / 2) < 1e-12


def test_rotation_angle_of_known_rotation():
    R = Rotation.from_rotvec([0.0, 0.0, 0.7]).as_matrix()
    assert abs(rotation_angle(R) - 0.7) < 1e-12
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))
