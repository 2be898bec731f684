"""Direction-of-motion frame and body orientation (docs/method.md §5).

The direction-of-motion frame ND has its origin at the midpoint of the ground
projection of the two sole centres, z vertical, x along the walking direction:

.. math::

    R_{nd} = R_z(\\psi), \\qquad \\psi = \\text{frames.heading}, \\qquad
    p_{nd} = \\text{frames.nd\\_origin}.

The *initial* body orientation leans the body up-axis toward the required CoM,
scaled down by the under-rotation coefficient :math:`K_H \\in [0, 1]`:

.. math::

    r &= R_{nd}^T (r_{cm} - p_{nd})                      && \\text{CoM in ND} \\\\
    r' &= (0,\\; K_H r_y,\\; r_z)                          && \\text{projection on ND's yz plane} \\\\
    z'_b &= r' / \\lVert r' \\rVert, \\quad x'_b = (1, 0, 0), \\quad y'_b = z'_b \\times x'_b \\\\
    R'_b &= [x'_b \\; y'_b \\; z'_b]                        && \\text{columns, in ND}

which is a rotation about ND's x axis, :math:`R'_b = R_x(\\varphi)` with
:math:`\\varphi = \\operatorname{atan2}(-K_H r_y, r_z)`: the top of the body leans toward
the side the CoM is on. The final body orientation adds the extra angles of S:

.. math::

    R_b = R_{nd}\\, R_z(\\gamma_k)\\, R_y(\\beta_k)\\, R_x(\\alpha_k)\\, R'_b

with :math:`(\\alpha_k, \\beta_k, \\gamma_k)` = ``(body_roll, body_pitch, body_yaw)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.pose import rotation_rpy_batch, rotation_rpy_values


def _rz_batch(yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((yaw.shape[0], 3, 3))
    out[:, 0, 0] = c
    out[:, 0, 1] = -s
    out[:, 1, 0] = s
    out[:, 1, 1] = c
    out[:, 2, 2] = 1.0
    return out


def check_k_h(k_h: float, source: str = "<library call>", field: str = "k_h") -> float:
    """Validate the under-rotation coefficient: ``0 <= k_h <= 1`` (docs/method.md §5)."""
    k = float(k_h)
    if not 0.0 <= k <= 1.0:
        raise ConfigError(source, field, k_h, "0 <= k_h <= 1 (under-rotation coefficient)")
    return k


def nd_rotation(heading: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation of the direction-of-motion frame, ``Rz(heading)``, shape (n, 3, 3)."""
    return _rz_batch(np.asarray(heading, dtype=float).reshape(-1))


def initial_body_rotation(
    heading: NDArray[np.float64],
    nd_origin: NDArray[np.float64],
    com: NDArray[np.float64],
    k_h: float,
) -> NDArray[np.float64]:
    """Initial body orientation :math:`R'_b` expressed in ND (docs/method.md §5), shape (n, 3, 3).

    Args:
        heading: yaw of ND in [rad], shape (n,).
        nd_origin: origin of ND (world) in [m], shape (n, 3).
        com: required whole-robot CoM (world) in [m], shape (n, 3).
        k_h: under-rotation coefficient, ``0 <= k_h <= 1``.
    """
    k = check_k_h(k_h)
    heading = np.asarray(heading, dtype=float).reshape(-1)
    d = np.asarray(com, dtype=float) - np.asarray(nd_origin, dtype=float)
    c, s = np.cos(heading), np.sin(heading)
    # r = R_nd^T (r_cm - p_nd); only its y and z components are used
    r_y = -s * d[:, 0] + c * d[:, 1]
    r_z = d[:, 2]
    ry, rz = k * r_y, r_z
    norm = np.hypot(ry, rz)
    if np.any(norm <= 0.0) or np.any(rz <= 0.0):
        i = int(np.argmax((norm <= 0.0) | (rz <= 0.0)))
        raise ConfigError(
            "<library call>", "com_z", float(com[i][2]), "the CoM must be above the ground (> 0)"
        )
    zy, zz = ry / norm, rz / norm
    out = np.zeros((heading.shape[0], 3, 3))
    out[:, 0, 0] = 1.0  # x'_b = (1, 0, 0)
    out[:, 1, 1] = zz  # y'_b = z'_b x x'_b = (0, z_z, -z_y)
    out[:, 2, 1] = -zy
    out[:, 1, 2] = zy  # z'_b
    out[:, 2, 2] = zz
    return out


def body_rotation_from(
    heading: NDArray[np.float64],
    nd_origin: NDArray[np.float64],
    com: NDArray[np.float64],
    body_angles: NDArray[np.float64],
    k_h: float,
) -> NDArray[np.float64]:
    """Body orientation :math:`R_b` in the world frame from arrays (docs/method.md §5).

    Args:
        heading: yaw of ND in [rad], shape (n,).
        nd_origin: origin of ND (world) in [m], shape (n, 3).
        com: required whole-robot CoM (world) in [m], shape (n, 3).
        body_angles: ``[body_roll, body_pitch, body_yaw]`` in [rad], shape (n, 3).
        k_h: under-rotation coefficient, ``0 <= k_h <= 1``.

    Returns:
        :math:`R_b = R_{nd} R_z(\\gamma_k) R_y(\\beta_k) R_x(\\alpha_k) R'_b`, shape (n, 3, 3).
    """
    rb0 = initial_body_rotation(heading, nd_origin, com, k_h)
    ang = np.asarray(body_angles, dtype=float)
    extra = rotation_rpy_batch(ang[:, 0], ang[:, 1], ang[:, 2])
    return nd_rotation(heading) @ extra @ rb0


def body_rotation_of_frame(
    heading: float,
    nd_origin: Sequence[float],
    com: Sequence[float],
    body_angles: Sequence[float],
    k_h: float,
    out: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """:func:`body_rotation_from` of one frame, in Python floats: the per-tick path of the
    online generator (docs/method.md §5, §10), where the batch function's NumPy calls on
    arrays of one frame cost some 0.1 ms. The same arguments as scalars and 3-tuples
    (world frame, [rad], [m]); writes into ``out`` (3, 3) when given.

    With :math:`R_{nd} R_z(\\gamma_k) = R_z(\\psi + \\gamma_k)`, :math:`R_b` is the roll-pitch-yaw
    rotation of :math:`(\\alpha_k, \\beta_k, \\psi + \\gamma_k)` times :math:`R'_b`, whose
    second and third columns are :math:`(0, z_z, -z_y)` and :math:`(0, z_y, z_z)`.

    Raises:
        ConfigError: the CoM is not above the ground (as :func:`initial_body_rotation`).
    """
    k = check_k_h(k_h)
    c, s = math.cos(heading), math.sin(heading)
    dx, dy, dz = com[0] - nd_origin[0], com[1] - nd_origin[1], com[2] - nd_origin[2]
    ry = k * (-s * dx + c * dy)
    norm = math.hypot(ry, dz)
    if not (norm > 0.0 and dz > 0.0):
        raise ConfigError(
            "<library call>", "com_z", float(com[2]), "the CoM must be above the ground (> 0)"
        )
    zy, zz = ry / norm, dz / norm
    e0, e1, e2, e3, e4, e5, e6, e7, e8 = rotation_rpy_values(
        body_angles[0], body_angles[1], body_angles[2] + heading
    )
    rb = np.empty((3, 3)) if out is None else out
    rb[...] = (
        (e0, zz * e1 - zy * e2, zy * e1 + zz * e2),
        (e3, zz * e4 - zy * e5, zy * e4 + zz * e5),
        (e6, zz * e7 - zy * e8, zy * e7 + zz * e8),
    )
    return rb


def body_rotation(frames: Frames, k_h: float) -> NDArray[np.float64]:
    """Body orientation :math:`R_b` of every frame, world frame, shape (n, 3, 3) (docs/method.md §5).

    ND's yaw is ``frames.heading``, its origin ``frames.nd_origin``; the CoM is
    ``frames.com`` and the extra angles ``frames.body_angles``.
    """
    return body_rotation_from(
        frames.heading, frames.nd_origin, frames.com, frames.body_angles, k_h
    )


__all__ = [
    "body_rotation",
    "body_rotation_from",
    "body_rotation_of_frame",
    "check_k_h",
    "initial_body_rotation",
    "nd_rotation",
]
