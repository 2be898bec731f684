"""Direction-of-motion frame and body orientation (docs/method.md §5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.pose import INDEX, rotation_rpy
from harmonic_gait.robot.orientation import (
    body_rotation,
    body_rotation_from,
    initial_body_rotation,
)

MIRROR = np.diag([1.0, -1.0, 1.0])


def rx(a: float) -> np.ndarray:
    return rotation_rpy(a, 0.0, 0.0)


def rz(a: float) -> np.ndarray:
    return rotation_rpy(0.0, 0.0, a)


def one(heading=0.0, nd=(0.0, 0.0, 0.0), com=(0.0, 0.0, 1.2), body=(0.0, 0.0, 0.0), k_h=0.5):
    return body_rotation_from(
        np.array([heading]), np.array([nd]), np.array([com]), np.array([body]), k_h
    )[0]


def test_k_h_zero_gives_upright_body():
    R = one(com=(0.1, 0.12, 1.2), k_h=0.0)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-15)


def test_com_above_nd_origin_gives_upright_body():
    for k in (0.0, 0.3, 1.0):
        R = one(nd=(0.4, -0.05, 0.0), com=(0.4, -0.05, 1.2), k_h=k)
        np.testing.assert_allclose(R, np.eye(3), atol=1e-15)


def test_hand_computed_lean():
    # r = (0.1, 0.1, 1.2) in ND, K_H = 0.5: r' = (0, 0.05, 1.2), z'_b = r'/|r'|
    R = one(com=(0.1, 0.1, 1.2), k_h=0.5)
    n = math.hypot(0.05, 1.2)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.05 / n, 1.2 / n], atol=1e-15)
    np.testing.assert_allclose(R[:, 0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(R[:, 1], np.cross(R[:, 2], R[:, 0]), atol=1e-15)
    # the same as a rotation about x by atan2(-K_H r_y, r_z): the top leans toward +y
    np.testing.assert_allclose(R, rx(math.atan2(-0.05, 1.2)), atol=1e-15)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_lean_is_measured_in_the_nd_frame():
    # heading 90 deg: ND's y axis is world -x; a CoM at world x = -0.1 is r_y = +0.1
    psi = math.pi / 2
    R = one(heading=psi, nd=(1.0, 2.0, 0.0), com=(0.9, 2.0, 1.2), k_h=1.0)
    np.testing.assert_allclose(R, rz(psi) @ rx(math.atan2(-0.1, 1.2)), atol=1e-14)


def test_extra_angles_compose_after_nd_and_before_initial_rotation():
    roll, pitch, yaw, psi = 0.05, -0.03, 0.02, 0.3
    com = np.array([0.05, 0.1, 1.1])
    R = one(heading=psi, com=tuple(com), body=(roll, pitch, yaw), k_h=0.7)
    r = rz(psi).T @ com
    expected = rz(psi) @ rotation_rpy(roll, pitch, yaw) @ rx(math.atan2(-0.7 * r[1], r[2]))
    np.testing.assert_allclose(R, expected, atol=1e-14)


def test_mirror_symmetry():
    com = (0.07, 0.11, 1.2)
    body = (0.04, 0.02, 0.03)
    R = one(com=com, body=body, k_h=0.6)
    Rm = one(com=(com[0], -com[1], com[2]), body=(-body[0], body[1], -body[2]), k_h=0.6)
    np.testing.assert_allclose(Rm, MIRROR @ R @ MIRROR, atol=1e-14)


def test_k_h_out_of_range_is_a_config_error():
    with pytest.raises(ConfigError, match="k_h"):
        initial_body_rotation(np.zeros(1), np.zeros((1, 3)), np.array([[0, 0, 1.2]]), 1.5)


def test_body_rotation_of_frames_matches_arrays():
    n = 7
    rng = np.random.default_rng(1)
    pose = np.zeros((n, 11))
    pose[:, INDEX["swing_x"]] = np.linspace(-0.2, 0.2, n)
    pose[:, INDEX["swing_y"]] = 0.175
    pose[:, INDEX["swing_yaw"]] = np.linspace(0.0, 0.2, n)
    pose[:, INDEX["com_x"]] = rng.uniform(-0.1, 0.1, n)
    pose[:, INDEX["com_y"]] = rng.uniform(-0.15, 0.15, n)
    pose[:, INDEX["body_roll"]] = rng.uniform(-0.05, 0.05, n)
    support = np.zeros((n, 6))
    support[:, 1] = -0.175
    f = Frames(
        t=np.arange(n) * 0.1,
        module=np.zeros(n, dtype=np.int64),
        swing_side=np.ones(n, dtype=np.int64),
        pose=pose,
        velocity=np.zeros((n, 11)),
        acceleration=np.zeros((n, 11)),
        support=support,
        com_z=1.2,
    )
    R = body_rotation(f, 0.4)
    for i in range(n):
        expected = one(
            heading=f.heading[i],
            nd=tuple(f.nd_origin[i]),
            com=tuple(f.com[i]),
            body=tuple(f.body_angles[i]),
            k_h=0.4,
        )
        np.testing.assert_allclose(R[i], expected, atol=1e-15)


def test_rpy_from_rotation_inverts_rotation_rpy_batch():
    from harmonic_gait.gait.pose import rotation_rpy_batch, rpy_from_rotation

    rng = np.random.default_rng(7)
    rpy = rng.uniform([-3.0, -1.5, -3.0], [3.0, 1.5, 3.0], size=(200, 3))
    R = rotation_rpy_batch(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    np.testing.assert_allclose(rpy_from_rotation(R), rpy, atol=1e-12)
    np.testing.assert_allclose(rpy_from_rotation(R[0]), rpy[0], atol=1e-12)


def test_mean_yaw_is_circular_for_scalars_and_arrays():
    from harmonic_gait.gait.pose import mean_yaw

    assert mean_yaw(0.2, 0.4) == pytest.approx(0.3)
    across = float(mean_yaw(3.1, -3.1))  # the two yaws are 0.083 rad apart across +-pi
    assert abs(abs(across) - np.pi) < 1e-12
    np.testing.assert_allclose(
        mean_yaw(np.array([0.2, 3.1]), np.array([0.4, -3.1])), [0.3, -np.pi]
    )


def test_mean_yaw_of_two_floats_is_a_float_equal_to_the_array_path():
    """The per-tick path (two Python floats, by ``math``) against the array path (NumPy)
    on random pairs all round the circle, across +-pi included: the same mean to 1e-15
    rad, as a Python float; a NumPy scalar still takes the array path."""
    from harmonic_gait.gait.pose import mean_yaw

    rng = np.random.default_rng(5)
    a, b = rng.uniform(-np.pi, np.pi, (2, 200))
    batch = mean_yaw(a, b)
    for i in range(200):
        one = mean_yaw(float(a[i]), float(b[i]))
        assert type(one) is float
        assert one == pytest.approx(float(batch[i]), abs=1e-15)
    assert isinstance(mean_yaw(np.float64(0.2), 0.4), np.floating)
