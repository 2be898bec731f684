"""Compliance feedforward: drive commands that deliver the planned motion's torques (docs/method.md §7.10).

A position servo holds its joint where it is told only when it carries no load: under a
torque :math:`\\tau` it settles :math:`\\tau / k_p` short of the command (the laboratory
biped's knees sag by 0.02 rad in single support), and the robot walks a motion other than
the plan. Fed forward, the torque that the planned motion needs becomes an offset of the
command,

.. math::

    u(t) = q(t) + \\frac{\\tau(t)}{k_p},

so that at the planned angle the servo exerts :math:`\\tau` (the kind of joint compliance
compensation used on position-controlled humanoids, e.g. HRP-2 and HRP-4). The command is
still open loop: it is computed from the plan and the nominal robot model, and reads no
sensor.

:math:`\\tau` is the inverse dynamics of the planned motion (:func:`planned_dynamics`): the
whole-body IK trajectory (base included, §6) with its velocities and accelerations by
finite differences, MuJoCo's ``mj_inverse`` without contacts giving the generalised force
:math:`f = M(q)\\ddot q + c(q, \\dot q)`, of which the free base's six rows must be the
ground's. A foot planned on the ground carries a wrench :math:`w_k` (force and moment about
its sole centre, world frame) acting through its Jacobian :math:`J_k`; in single support
the support foot's wrench is the one that solves the base rows, in double support the
split is the one of least :math:`\\sum_k |w_k|^2 / s_k`, the weight :math:`s_k` being the
planned share of each foot: where the cart-table ZMP of the frames,
:math:`p = c_{xy} - (z_c/g)\\ddot c_{xy}`, lies on the segment between the sole centres
(clipped to it). With :math:`S = \\mathrm{diag}(s_k I_6)` and :math:`A` the base rows of
:math:`[J_1^T\\ J_2^T]`,

.. math::

    w = S A^T (A S A^T)^{-1} f_{base}, \\qquad \\tau = f_{joints} - \\sum_k (J_k^T w_k)_{joints}.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.robot.robotfile import SOLE_SITE

if TYPE_CHECKING:
    from harmonic_gait.gait.frames import Frames
    from harmonic_gait.robot.ik import JointTrajectory
    from harmonic_gait.robot.robotfile import Robot


@dataclass(frozen=True)
class PlannedDynamics:
    """The inverse dynamics of a planned motion, frame by frame.

    Attributes:
        t: frame times in [s], shape (n,).
        torques: the leg joint torques the motion needs in [N m], shape (n, 12), in the
            robot's joint order.
        wrenches: the ground's wrench on each sole in [N] and [N m] (force, then moment
            about the sole centre; world frame), shape (n, 2, 6), left then right; zero on
            a foot planned in the air.
        left_share: the planned share of the left foot in the load, shape (n,): 1 or 0 in
            single support, from the cart-table ZMP in double support.
    """

    t: NDArray[np.float64]
    torques: NDArray[np.float64]
    wrenches: NDArray[np.float64]
    left_share: NDArray[np.float64]


def left_share(frames: Frames, gravity: float) -> NDArray[np.float64]:
    """The planned share of the left foot in the load, shape (n,) (module docstring):
    1 when the left foot supports alone, 0 when the right does, and in double support the
    place of the cart-table ZMP (``gravity`` in [m/s^2]) on the segment from the right
    sole centre (0) to the left (1), clipped to it."""
    zmp = frames.zmp(gravity)
    left, right = frames.left_foot[:, :2], frames.right_foot[:, :2]
    e = left - right
    share = np.clip(np.sum((zmp - right) * e, axis=1) / np.sum(e * e, axis=1), 0.0, 1.0)
    single = frames.single_support
    return np.where(single, (frames.swing_side < 0).astype(float), share)


def planned_dynamics(
    model: mujoco.MjModel, robot: Robot, trajectory: JointTrajectory, frames: Frames
) -> PlannedDynamics:
    """Joint torques and sole wrenches of the planned motion (module docstring).

    Args:
        model: the robot model the torques are for (a simulation scene of ``robot``, or
            its own model), with level gravity (it also gives the ZMP of the load split);
            its contacts and other constraints are left out.
        robot: the robot (joints, free base, sole sites).
        trajectory: the planned joint trajectory, at evenly spaced times.
        frames: its frames (which feet are on the ground, the CoM for the split).

    Raises:
        ConfigError: the frames are not the trajectory's, or it has fewer than 3 frames.
    """
    n = len(trajectory)
    if len(frames) != n or n < 3:
        raise ConfigError(
            "<library call>",
            "frames",
            len(frames),
            f"the trajectory's {n} frames (at least 3)",
        )
    dt = float(trajectory.t[1] - trajectory.t[0])
    qpos = np.array([trajectory.qpos(robot, i) for i in range(n)])
    qvel = np.empty((n, model.nv))
    for i in range(n):
        a, b = max(i - 1, 0), min(i + 1, n - 1)
        mujoco.mj_differentiatePos(model, qvel[i], (b - a) * dt, qpos[a], qpos[b])
    qacc = np.gradient(qvel, dt, axis=0)
    share = left_share(frames, float(np.linalg.norm(model.opt.gravity)))
    base_joint = int(model.body_jntadr[model.body(robot.base_body).id])
    b0 = int(model.jnt_dofadr[base_joint])
    base = slice(b0, b0 + 6)
    dofs = np.array([model.jnt_dofadr[model.joint(j).id] for j in robot.joint_names])
    sites = [int(model.site(SOLE_SITE[s]).id) for s in ("left", "right")]
    bodies = [int(model.site_bodyid[s]) for s in sites]

    data = mujoco.MjData(model)
    flags = model.opt.disableflags
    model.opt.disableflags = flags | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    torques = np.empty((n, len(dofs)))
    wrenches = np.zeros((n, 2, 6))
    jac = np.zeros((2, 6, model.nv))
    try:
        for i in range(n):
            data.qpos[:] = qpos[i]
            data.qvel[:] = qvel[i]
            data.qacc[:] = qacc[i]
            mujoco.mj_inverse(model, data)
            for k in range(2):
                mujoco.mj_jac(
                    model, data, jac[k, :3], jac[k, 3:], data.site_xpos[sites[k]], bodies[k]
                )
            weights = np.repeat([share[i], 1.0 - share[i]], 6)
            a_base = np.concatenate([jac[0][:, base], jac[1][:, base]]).T  # 6 x 12
            w = weights * (
                a_base.T @ np.linalg.solve((a_base * weights) @ a_base.T, data.qfrc_inverse[base])
            )
            wrenches[i] = w.reshape(2, 6)
            ground = jac[0].T @ w[:6] + jac[1].T @ w[6:]
            torques[i] = (data.qfrc_inverse - ground)[dofs]
    finally:
        model.opt.disableflags = flags
    return PlannedDynamics(trajectory.t.copy(), torques, wrenches, share)


def sole_cops(
    dynamics: PlannedDynamics, frames: Frames, min_force: float = 1.0
) -> NDArray[np.float64]:
    """The planned CoP of each foot in its sole frame (x forward, y left of the sole
    centre) [m], shape (n, 2, 2), left then right: :math:`(-M_y / F_z, M_x / F_z)` of the
    wrenches turned into the sole's heading; the sole centre where the foot carries less
    than ``min_force`` [N]."""
    out = np.zeros((len(frames), 2, 2))
    for k, foot in enumerate((frames.left_foot, frames.right_foot)):
        c, s = np.cos(foot[:, 5]), np.sin(foot[:, 5])
        mx, my = dynamics.wrenches[:, k, 3], dynamics.wrenches[:, k, 4]
        fz = dynamics.wrenches[:, k, 2]
        loaded = fz > min_force
        sole_mx, sole_my = c * mx + s * my, -s * mx + c * my
        safe = np.where(loaded, fz, 1.0)
        out[:, k, 0] = np.where(loaded, -sole_my / safe, 0.0)
        out[:, k, 1] = np.where(loaded, sole_mx / safe, 0.0)
    return out


def compensated(
    trajectory: JointTrajectory, torques: NDArray[np.float64], kp: float
) -> JointTrajectory:
    """The drive commands :math:`u = q + \\tau / k_p` as a joint trajectory (module
    docstring): the joints offset by ``torques`` [N m] (shape (n, 12)) over the position
    gain ``kp`` [N m/rad], their rates by the offset's finite-difference rate."""
    offset = torques / kp
    rate = np.gradient(offset, trajectory.t, axis=0)
    return replace(
        trajectory,
        joints=trajectory.joints + offset,
        joint_velocities=trajectory.joint_velocities + rate,
    )


__all__ = ["PlannedDynamics", "compensated", "left_share", "planned_dynamics", "sole_cops"]
