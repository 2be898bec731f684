"""Rotations and side names of gait.pose against scipy and hand-made cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from harmonic_gait.gait.pose import (
    LEFT,
    RIGHT,
    mean_yaw,
    rotation_rpy,
    rotation_rpy_batch,
    rpy_from_rotation,
    side_name,
)

RNG = np.random.default_rng(11)


def test_side_names() -> None:
    assert (side_name(LEFT), side_name(RIGHT)) == ("left", "right")
    assert (side_name(1), side_name(-1)) == ("left", "right")


def test_rotation_rpy_is_rz_ry_rx() -> None:
    for roll, pitch, yaw in RNG.uniform(-1.5, 1.5, (10, 3)):
        expected = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        np.testing.assert_allclose(rotation_rpy(roll, pitch, yaw), expected, atol=1e-15)


def test_batch_equals_one_by_one_and_round_trips() -> None:
    angles = RNG.uniform(-1.5, 1.5, (20, 3))
    batch = rotation_rpy_batch(angles[:, 0], angles[:, 1], angles[:, 2])
    for i, (r, p, y) in enumerate(angles):
        np.testing.assert_allclose(batch[i], rotation_rpy(r, p, y), atol=1e-15)
    np.testing.assert_allclose(rpy_from_rotation(batch), angles, atol=1e-12)
    # any leading shape
    np.testing.assert_allclose(
        rpy_from_rotation(batch.reshape(4, 5, 3, 3)), angles.reshape(4, 5, 3), atol=1e-12
    )


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_pitch_of_a_numerically_overshooting_rotation_is_clipped_not_nan(sign: float) -> None:
    """R[2, 0] = -sin(pitch) a hair beyond +-1 (rounding): pitch is -+pi/2, never NaN."""
    R = rotation_rpy(0.0, -sign * math.pi / 2, 0.0)
    R[2, 0] = sign * (1.0 + 4e-16)
    rpy = rpy_from_rotation(R)
    assert np.all(np.isfinite(rpy))
    assert rpy[1] == pytest.approx(-sign * math.pi / 2, abs=1e-15)


def test_mean_yaw_is_circular() -> None:
    assert mean_yaw(0.2, 0.4) == pytest.approx(0.3)
    # across the +-pi seam: 170 and -170 degrees average to 180 (or -180)
    m = mean_yaw(math.radians(170), math.radians(-170))
    assert math.cos(m) == pytest.approx(-1.0) and math.sin(m) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(mean_yaw(np.array([0.0, 1.0]), np.array([0.5, 2.0])), [0.25, 1.5])
