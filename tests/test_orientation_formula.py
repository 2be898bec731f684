"""Body orientation (docs/method.md §5) against the formula written out here, vector by
vector, and against scipy's rotations; the K_H check and the CoM-above-ground check with
their messages."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.robot.orientation import (
    body_rotation_from,
    body_rotation_of_frame,
    check_k_h,
    initial_body_rotation,
    nd_rotation,
)

RNG = np.random.default_rng(7)


def formula_initial(heading: float, origin, com, k_h: float) -> np.ndarray:
    """method §5, one frame: r = Rnd^T (r_cm - p_nd); r' = (0, K_H r_y, r_z); columns
    x'_b = (1, 0, 0), z'_b = r'/|r'|, y'_b = z'_b x x'_b."""
    Rnd = Rotation.from_euler("z", heading).as_matrix()
    r = Rnd.T @ (np.asarray(com, float) - np.asarray(origin, float))
    rp = np.array([0.0, k_h * r[1], r[2]])
    z = rp / np.linalg.norm(rp)
    x = np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def random_case(n: int):
    heading = RNG.uniform(-np.pi, np.pi, n)
    origin = np.column_stack([RNG.uniform(-2, 2, (n, 2)), np.zeros(n)])
    com = origin + np.column_stack([RNG.uniform(-0.3, 0.3, (n, 2)), RNG.uniform(0.5, 1.5, n)])
    return heading, origin, com


@pytest.mark.parametrize("k_h", [0.0, 0.35, 1.0, 1])
def test_initial_rotation_is_the_formula_frame_by_frame(k_h: float) -> None:
    heading, origin, com = random_case(20)
    got = initial_body_rotation(heading, origin, com, k_h)
    assert got.shape == (20, 3, 3)
    for i in range(20):
        np.testing.assert_allclose(
            got[i], formula_initial(heading[i], origin[i], com[i], k_h), atol=1e-14
        )


def test_k_h_zero_keeps_the_body_upright_and_one_leans_it_toward_the_com() -> None:
    com = np.array([[0.0, 0.3, 1.2]])
    origin = np.zeros((1, 3))
    upright = initial_body_rotation([0.0], origin, com, 0.0)[0]
    np.testing.assert_allclose(upright, np.eye(3), atol=1e-15)
    lean = initial_body_rotation([0.0], origin, com, 1.0)[0]
    np.testing.assert_allclose(lean[:, 2], com[0] / np.linalg.norm(com[0]), atol=1e-15)


def test_heading_is_flattened_from_any_shape() -> None:
    heading, origin, com = random_case(5)
    flat = initial_body_rotation(heading, origin, com, 0.6)
    column = initial_body_rotation(heading.reshape(5, 1), origin, com, 0.6)
    np.testing.assert_array_equal(column, flat)
    np.testing.assert_array_equal(nd_rotation(heading.reshape(5, 1)), nd_rotation(heading))
    one = initial_body_rotation(np.float64(heading[0]), origin[:1], com[:1], 0.6)
    np.testing.assert_array_equal(one, flat[:1])


def test_nd_rotation_is_rz() -> None:
    heading = RNG.uniform(-np.pi, np.pi, 6)
    expected = Rotation.from_euler("z", heading[:, None]).as_matrix()
    np.testing.assert_allclose(nd_rotation(heading), expected, atol=1e-15)
    scalar = Rotation.from_euler("z", [[0.3]]).as_matrix()
    np.testing.assert_allclose(nd_rotation(np.float64(0.3)), scalar, atol=1e-15)


def test_body_rotation_composes_nd_extra_angles_and_the_initial_rotation() -> None:
    heading, origin, com = random_case(12)
    angles = RNG.uniform(-0.3, 0.3, (12, 3))
    got = body_rotation_from(heading, origin, com, angles, 0.8)
    for i in range(12):
        extra = Rotation.from_euler("ZYX", angles[i, ::-1]).as_matrix()  # Rz Ry Rx
        expected = (
            Rotation.from_euler("z", heading[i]).as_matrix()
            @ extra
            @ formula_initial(heading[i], origin[i], com[i], 0.8)
        )
        np.testing.assert_allclose(got[i], expected, atol=1e-14)


@pytest.mark.parametrize("k_h", [0.0, 0.8, 1.0])
def test_one_frames_body_rotation_is_the_formula_and_writes_where_told(k_h: float) -> None:
    """The per-tick function (Python floats) against the same formula as the batch one:
    :math:`R_{nd} R_z R_y R_x R'_b` from scipy's rotations, origins off the ground
    included; into ``out`` when given, a new array otherwise."""
    heading, origin, com = random_case(12)
    origin[:, 2] = RNG.uniform(-0.1, 0.1, 12)
    angles = RNG.uniform(-0.3, 0.3, (12, 3))
    out = np.full((3, 3), np.nan)
    for i in range(12):
        extra = Rotation.from_euler("ZYX", angles[i, ::-1]).as_matrix()  # Rz Ry Rx
        expected = (
            Rotation.from_euler("z", heading[i]).as_matrix()
            @ extra
            @ formula_initial(heading[i], origin[i], com[i], k_h)
        )
        args = (float(heading[i]), tuple(origin[i]), tuple(com[i]), tuple(angles[i]), k_h)
        np.testing.assert_allclose(body_rotation_of_frame(*args), expected, atol=1e-14)
        assert body_rotation_of_frame(*args, out=out) is out
        np.testing.assert_allclose(out, expected, atol=1e-14)


def test_one_frames_body_rotation_refuses_what_the_batch_refuses() -> None:
    """A CoM at or below the ND origin's height, and a bad K_H, with the batch function's
    one-line messages."""
    for com_z in (0.0, -0.2):
        with pytest.raises(ConfigError) as batch:
            body_rotation_from([0.1], [[0, 0, 0]], [[0.1, 0.2, com_z]], [[0, 0, 0]], 0.5)
        with pytest.raises(ConfigError) as one:
            body_rotation_of_frame(0.1, (0, 0, 0), (0.1, 0.2, com_z), (0, 0, 0), 0.5)
        assert str(one.value) == str(batch.value)
    with pytest.raises(ConfigError, match="k_h"):
        body_rotation_of_frame(0.0, (0, 0, 0), (0, 0, 1), (0, 0, 0), 1.5)


@pytest.mark.parametrize("k_h", [0.0, 0.5, 1.0, 1])
def test_check_k_h_accepts_the_closed_interval(k_h: float) -> None:
    value = check_k_h(k_h)
    assert value == float(k_h) and type(value) is float


@pytest.mark.parametrize("k_h", [-1e-9, 1.0 + 1e-9, float("nan"), 2])
def test_check_k_h_refuses_with_one_line_naming_source_field_value(k_h: float) -> None:
    with pytest.raises(ConfigError) as info:
        check_k_h(k_h, "walk.toml", "gait.k_h")
    assert (
        str(info.value)
        == f"walk.toml: gait.k_h = {k_h!r}: 0 <= k_h <= 1 (under-rotation coefficient)"
    )
    with pytest.raises(ConfigError, match=r"^<library call>: k_h = "):
        check_k_h(k_h)


@pytest.mark.parametrize("bad_z", [0.0, -0.2])
def test_a_com_on_or_below_the_ground_names_the_first_such_frame(bad_z: float) -> None:
    # frames 0-1 have CoM heights under 1 m (so a threshold of 1 would pick them), frame 2
    # is the first one on or below the ground, frame 3 is below too
    origin = np.zeros((4, 3))
    com = np.array([[0.0, 0.1, 0.6], [0.0, -0.1, 0.4], [0.0, 0.2, bad_z], [0.0, 0.0, -0.5]])
    with pytest.raises(ConfigError) as info:
        initial_body_rotation(np.zeros(4), origin, com, 1.0)
    assert str(info.value) == (
        f"<library call>: com_z = {bad_z!r}: the CoM must be above the ground (> 0)"
    )
