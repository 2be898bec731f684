"""The pose vector S and foot poses (docs/method.md §2, Conventions).

S has 11 components, in this order::

    swing_x, swing_y, swing_z, swing_roll, swing_pitch, swing_yaw,
    com_x, com_y, body_roll, body_pitch, body_yaw

``swing_*`` is the swing-foot sole centre and orientation in the world frame,
``com_x, com_y`` the ground projection of the whole-robot centre of mass, and
``body_*`` the extra body rotation on top of the orientation of docs/method.md §5.
Angles are in [rad], positions in [m]. A rotation built from roll, pitch, yaw is
``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

COMPONENTS: Final[tuple[str, ...]] = (
    "swing_x",
    "swing_y",
    "swing_z",
    "swing_roll",
    "swing_pitch",
    "swing_yaw",
    "com_x",
    "com_y",
    "body_roll",
    "body_pitch",
    "body_yaw",
)
"""Names of the pose-vector components, in the order of S (docs/method.md §2)."""

INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(COMPONENTS)}
"""Component name -> column of S."""

N_COMPONENTS: Final[int] = len(COMPONENTS)

LATERAL: Final[frozenset[str]] = frozenset(
    {"swing_y", "swing_roll", "swing_yaw", "com_y", "body_roll", "body_yaw"}
)
"""Components whose element changes flip sign with the swing side (docs/method.md §3)."""

SIDES: Final[tuple[str, str]] = ("left", "right")
LEFT: Final[int] = 1
RIGHT: Final[int] = -1
"""Swing side codes: +1 left, -1 right (the sign that mirrors lateral quantities)."""


def side_name(side: int) -> str:
    """``+1 -> "left"``, ``-1 -> "right"``."""
    return "left" if side > 0 else "right"


def mean_yaw(yaw_a: ArrayLike, yaw_b: ArrayLike) -> Any:
    """Circular mean of two yaws [rad] (scalars or arrays): the walking direction of the
    direction-of-motion frame from the two foot yaws (docs/method.md §5).

    .. math:: \\bar\\gamma = \\gamma_b + \\tfrac12\\,\\operatorname{atan2}(\\sin(\\gamma_a -
        \\gamma_b), \\cos(\\gamma_a - \\gamma_b))

    Two Python floats (the online generator's tick) give a Python float, by ``math``:
    NumPy's calls on scalars cost several microseconds.
    """
    if type(yaw_a) is float and type(yaw_b) is float:
        e = yaw_a - yaw_b
        return yaw_b + 0.5 * math.atan2(math.sin(e), math.cos(e))
    d = np.subtract(yaw_a, yaw_b)
    return np.add(yaw_b, 0.5 * np.arctan2(np.sin(d), np.cos(d)))


def rotation_rpy_values(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """:func:`rotation_rpy` as nine row-major Python floats (the per-tick path, where the
    floats are used as they are: :func:`~harmonic_gait.robot.orientation.body_rotation_of_frame`)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    )  # fmt: skip


def rotation_rpy(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """Rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (docs/method.md, Conventions)."""
    return np.array(rotation_rpy_values(roll, pitch, yaw)).reshape(3, 3)


def rotation_rpy_batch(
    roll: NDArray[np.float64], pitch: NDArray[np.float64], yaw: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Vectorised :func:`rotation_rpy`: arrays of shape (n,) -> (n, 3, 3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    out = np.empty((np.shape(roll)[0], 3, 3))
    out[:, 0, 0] = cy * cp
    out[:, 0, 1] = cy * sp * sr - sy * cr
    out[:, 0, 2] = cy * sp * cr + sy * sr
    out[:, 1, 0] = sy * cp
    out[:, 1, 1] = sy * sp * sr + cy * cr
    out[:, 1, 2] = sy * sp * cr - cy * sr
    out[:, 2, 0] = -sp
    out[:, 2, 1] = cp * sr
    out[:, 2, 2] = cp * cr
    return out


def rpy_from_rotation(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of :func:`rotation_rpy_batch`: rotations (..., 3, 3) -> ``[roll, pitch, yaw]``
    (..., 3), pitch in [-pi/2, pi/2]."""
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


@dataclass(frozen=True, slots=True)
class FootPose:
    """Pose of a sole centre in the world frame (docs/method.md, Conventions).

    Attributes:
        x, y, z: sole-centre position in [m].
        roll, pitch, yaw: orientation in [rad], ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
    """

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def as_array(self) -> NDArray[np.float64]:
        """``[x, y, z, roll, pitch, yaw]``."""
        return np.array([self.x, self.y, self.z, self.roll, self.pitch, self.yaw])

    @property
    def position(self) -> NDArray[np.float64]:
        """Sole-centre position in [m], shape (3,)."""
        return np.array([self.x, self.y, self.z])

    @property
    def rotation(self) -> NDArray[np.float64]:
        """Rotation matrix of the foot frame in the world frame, shape (3, 3)."""
        return rotation_rpy(self.roll, self.pitch, self.yaw)
