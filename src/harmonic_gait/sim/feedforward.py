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

import copy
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


class FrameDynamics:
    """The inverse dynamics of one planned instant (module docstring): the joint torques
    and the two sole wrenches that give the motion :math:`(q, \\dot q, \\ddot q)` with
    the load split by the left foot's share. It works on its own copy of ``model`` with
    the constraints (contacts, limits) off, as the split needs, so the caller's model is
    left as it is; buffers are allocated once and :meth:`solve` reuses them (the per-tick
    path of the stream, :class:`OnlineFeedforward`).

    Args:
        model: the model the torques are for (module docstring of :func:`planned_dynamics`).
        robot: the robot (joints, free base, sole sites).
    """

    def __init__(self, model: mujoco.MjModel, robot: Robot) -> None:
        own = copy.deepcopy(model)
        own.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.model = own
        self.data = mujoco.MjData(own)
        base_joint = int(own.body_jntadr[own.body(robot.base_body).id])
        b0 = int(own.jnt_dofadr[base_joint])
        self._base = slice(b0, b0 + 6)
        self._dofs = np.array([own.jnt_dofadr[own.joint(j).id] for j in robot.joint_names])
        self._sites = [int(own.site(SOLE_SITE[s]).id) for s in ("left", "right")]
        self._bodies = [int(own.site_bodyid[s]) for s in self._sites]
        self._jac = np.zeros((2, 6, own.nv))
        self._jac12 = self._jac.reshape(12, own.nv)  # a view: the two feet's rows
        self._a = np.zeros((6, 12))
        self._aw = np.zeros((6, 12))
        self._m = np.zeros((6, 6))
        self._y = np.zeros(6)
        self._w = np.zeros(12)
        self._wrench = self._w.reshape(2, 6)  # a view
        self._ground = np.zeros(own.nv)
        self._torques = np.zeros(len(self._dofs))

    def solve(
        self,
        qpos: NDArray[np.float64],
        qvel: NDArray[np.float64],
        qacc: NDArray[np.float64],
        share: float,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint torques [N m] (12,) and sole wrenches (2, 6) of one instant, the left foot
        carrying ``share`` of the load. The returned arrays are buffers, overwritten by
        the next call (copy to keep them)."""
        model, data, jac, base = self.model, self.data, self._jac, self._base
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        data.qacc[:] = qacc
        mujoco.mj_inverse(model, data)
        for k in range(2):
            site = self._sites[k]
            mujoco.mj_jac(
                model, data, jac[k, :3], jac[k, 3:], data.site_xpos[site], self._bodies[k]
            )
        # w = S A^T (A S A^T)^{-1} f_base, A the base rows of [J_1^T J_2^T] (6 x 12)
        a, aw, m = self._a, self._aw, self._m
        a[:, :6] = jac[0][:, base].T
        a[:, 6:] = jac[1][:, base].T
        aw[:, :6] = a[:, :6] * share
        aw[:, 6:] = a[:, 6:] * (1.0 - share)
        np.dot(aw, a.T, out=m)
        mujoco.mju_cholFactor(m, 0.0)
        mujoco.mju_cholSolve(self._y, m, data.qfrc_inverse[base])
        np.dot(self._y, aw, out=self._w)
        np.dot(self._w, self._jac12, out=self._ground)
        np.subtract(data.qfrc_inverse, self._ground, out=self._ground)
        np.take(self._ground, self._dofs, out=self._torques)
        return self._torques, self._wrench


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
    solver = FrameDynamics(model, robot)
    torques = np.empty((n, len(robot.joint_names)))
    wrenches = np.zeros((n, 2, 6))
    for i in range(n):
        torques[i], wrenches[i] = solver.solve(qpos[i], qvel[i], qacc[i], float(share[i]))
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


def share_between(
    zmp: tuple[float, float],
    left: tuple[float, float],
    right: tuple[float, float],
) -> float:
    """One instant of :func:`left_share` in double support: the place of the ZMP (x, y)
    on the segment from the right sole centre (0) to the left (1), clipped to it; all in
    [m], world frame (the per-tick path: Python floats)."""
    ex, ey = left[0] - right[0], left[1] - right[1]
    share = ((zmp[0] - right[0]) * ex + (zmp[1] - right[1]) * ey) / (ex * ex + ey * ey)
    return 0.0 if share < 0.0 else 1.0 if share > 1.0 else share


class OnlineFeedforward:
    """The compliance feedforward one tick at a time, for a plan produced online (the
    stream, docs/streaming.md §6.4): the offset :math:`\\tau / k_p` of the drive commands
    (module docstring).

    Each :meth:`update` takes the tick's planned whole-body pose (the IK's ``qpos``, base
    included) and the left foot's planned share of the load. The velocities and
    accelerations are central differences over the last three ticks, so the torque is
    that of the tick before, one period late (2 ms at 500 Hz); before three ticks the
    first pose counts as held still (a walk starts from standing). The batch
    :func:`planned_dynamics` differs only in its difference stencils.

    Args:
        model: the model the torques are for (the robot's own, level gravity).
        robot: the robot.
        kp: the drives' position gain :math:`k_p` in [N m/rad].
        rate: the tick rate in [Hz].

    Raises:
        ConfigError: ``kp`` or ``rate`` not a finite number > 0.
    """

    def __init__(self, model: mujoco.MjModel, robot: Robot, kp: float, rate: float) -> None:
        for name, value in (("kp", kp), ("rate", rate)):
            if not (np.isfinite(value) and value > 0):
                raise ConfigError("<library call>", name, value, "a finite number > 0")
        self.kp = float(kp)
        self.dt = 1.0 / float(rate)
        self.dynamics = FrameDynamics(model, robot)
        self.offset = np.zeros(len(robot.joint_names))
        """The last offset of the joint commands [rad] (reused between ticks)."""
        self.torques = np.zeros(len(robot.joint_names))
        """The torques [N m] that offset delivers (the tick before's planned motion)."""
        self.wrenches = np.zeros((2, 6))
        """The ground's wrench on each sole of that motion (force, moment about the sole
        centre; world frame), left then right, as in :class:`PlannedDynamics`."""
        self._q = np.zeros((3, model.nq))  # q_{k-2}, q_{k-1}, q_k
        self._shares = [0.5, 0.5]  # the shares of ticks k-1 and k
        self._v = np.zeros((2, model.nv))
        self._qvel = np.zeros(model.nv)
        self._qacc = np.zeros(model.nv)
        self._ticks = 0

    @property
    def ticks(self) -> int:
        """Ticks since the start (or the last :meth:`reset`)."""
        return self._ticks

    def reset(self) -> None:
        """Forget the history (a new walk)."""
        self._ticks = 0

    def update(self, qpos: NDArray[np.float64], share: float) -> NDArray[np.float64]:
        """The offset [rad] for this tick, whose planned pose is ``qpos`` and in which the
        left foot carries ``share`` of the load (1: it alone, 0: the right alone)."""
        q, model = self._q, self.dynamics.model
        if self._ticks == 0:
            q[:] = qpos
            self._shares[:] = (share, share)
        else:
            q[0] = q[1]
            q[1] = q[2]
            q[2] = qpos
            self._shares[0] = self._shares[1]
            self._shares[1] = share
        self._ticks += 1
        dt = self.dt
        v = self._v  # the rates over (k-2, k-1) and (k-1, k)
        mujoco.mj_differentiatePos(model, v[0], dt, q[0], q[1])
        mujoco.mj_differentiatePos(model, v[1], dt, q[1], q[2])
        np.add(v[0], v[1], out=self._qvel)
        self._qvel *= 0.5
        np.subtract(v[1], v[0], out=self._qacc)
        self._qacc /= dt
        torques, wrenches = self.dynamics.solve(q[1], self._qvel, self._qacc, self._shares[0])
        self.torques[:] = torques
        self.wrenches[:] = wrenches
        np.divide(torques, self.kp, out=self.offset)
        return self.offset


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


__all__ = [
    "FrameDynamics",
    "OnlineFeedforward",
    "PlannedDynamics",
    "compensated",
    "left_share",
    "planned_dynamics",
    "share_between",
    "sole_cops",
]
