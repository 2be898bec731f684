"""What the stabiliser reads of the plan: which feet are planned on the ground and where
their centres of pressure are planned (docs/method.md §16).

The same functions serve the simulation's closed loop (the whole walk at once) and the
streamer (one tick at a time): :func:`planned_support` and :func:`in_support_frame`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.frames import LIFT_HEIGHT


def planned_support(
    com: NDArray[np.float64],
    com_acceleration: NDArray[np.float64],
    com_z: float,
    gravity: float,
    support: NDArray[np.float64],
    swing_lift: NDArray[np.float64],
    swing_side: NDArray[np.int64],
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Feet planned on the ground and their planned CoPs, for ``n`` planned instants.

    In single support (swing foot more than :data:`LIFT_HEIGHT` above its support) the
    swing foot is planned off the ground and the support foot's CoP is the cart-table ZMP
    of the planned CoM (docs/method.md §9.1) in the support sole's frame; in double
    support both feet are on the ground with their CoPs at the sole centres:

    .. math::

        p_{zmp} = c_{xy} - \\frac{z_c}{g}\\,\\ddot c_{xy}, \\qquad
        p^{sole} = R_z(\\psi_s)^T (p_{zmp} - s_{xy}).

    Args:
        com: planned CoM (x, y) in [m], (n, 2).
        com_acceleration: its acceleration in [m/s^2], (n, 2).
        com_z: CoM height in [m].
        gravity: magnitude of gravity in [m/s^2].
        support: support-foot pose ``[x, y, z, roll, pitch, yaw]``, (n, 6).
        swing_lift: swing-foot height above the support foot in [m], (n,).
        swing_side: +1 left swings, -1 right swings, (n,).

    Returns:
        ``contact`` (n, 2) bool and ``cop`` (n, 2, 2) [m] (feet index 0 left, 1 right).
    """
    n = com.shape[0]
    local = in_support_frame(support, com - (com_z / gravity) * com_acceleration)
    single = swing_lift > LIFT_HEIGHT
    support_foot = np.where(swing_side > 0, 1, 0)  # the left swings: the right supports
    contact = np.ones((n, 2), dtype=bool)
    cop = np.zeros((n, 2, 2))
    for f in range(2):
        on = single & (support_foot == f)
        cop[on, f] = local[on]
        contact[single & (support_foot != f), f] = False
    return contact, cop


def in_support_frame(
    support: NDArray[np.float64], points: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Horizontal points in the support sole's frame, for ``n`` planned instants: the
    planned CoP (:func:`planned_support`) and the lever of the stabiliser's swing-foot
    clearance, the swing-sole centre (docs/method.md §16.2),

    .. math:: p^{sole} = R_z(\\psi_s)^T (p_{xy} - s_{xy}).

    Args:
        support: support-foot pose ``[x, y, z, roll, pitch, yaw]``, (n, 6).
        points: world points (x, y) in [m], (n, 2).

    Returns:
        (n, 2) points (x forward, y left of the support sole centre) in [m].
    """
    c, s = np.cos(support[:, 5]), np.sin(support[:, 5])
    dx, dy = points[:, 0] - support[:, 0], points[:, 1] - support[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)
