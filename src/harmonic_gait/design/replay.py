"""The IK'd walk of the 3-D replay, solving each *distinct* module once (docs/method.md §6).

A straight walk repeats itself: every steady left step is the same motion as the one
before, moved along the floor. Seen from its support foot (position ``s`` and yaw
``psi_s``), a module's targets -- both sole poses, the CoM, the extra body angles, and
so the body orientation of §5, which depends on the feet and the CoM only -- are

.. math::

    p_{rel} = R_z(-\\psi_s)\\,(p - s), \\qquad \\psi_{rel} = \\psi - \\psi_s,

and two modules with the same relative targets (sampled on the same local times
``tau = 0, 1/rate, ...``) have the same joint angles, the base pose moved by the same
rigid motion about the vertical:

.. math::

    p_{base} = s + R_z(\\psi_s)\\, p_{base,rel}, \\qquad
    q_{base} = q_z(\\psi_s) \\otimes q_{base,rel}.

:func:`solve_replay` evaluates every module on its local grid, keys it by its relative
targets (rounded to 1 nm / 1 nrad) and runs IK only on modules it has not seen; the
test suite checks the result against plain IK of every frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.walk import Module, Walk
from harmonic_gait.robot.ik import WholeBodyIK

_KEY_DECIMALS = 9
"""Relative targets are compared rounded to 1e-9 m / 1e-9 rad."""


@dataclass(frozen=True)
class ReplayTrajectory:
    """IK of a walk on module-aligned local times.

    Attributes:
        t: frame times in [s], shape (n,): every module from its start at ``1/rate``
            steps, then the end of the walk.
        base_position: base-body origin (world) [m], shape (n, 3).
        base_quaternion: base orientation (w, x, y, z), shape (n, 4).
        joints: the 12 leg joints [rad], shape (n, 12).
        residual: IK task error per frame ([m], [rad]), shape (n,).
        solved_modules: modules IK actually ran on (the others were reused).
    """

    t: NDArray[np.float64]
    base_position: NDArray[np.float64]
    base_quaternion: NDArray[np.float64]
    joints: NDArray[np.float64]
    residual: NDArray[np.float64]
    solved_modules: tuple[int, ...]


def replay_times(walk: Walk, rate: float) -> list[NDArray[np.float64]]:
    """Per module, the times ``t_start + k / rate`` within it; the last also ends the walk."""
    times = []
    for m in walk.modules:
        tau = np.arange(0.0, m.duration - 1e-9, 1.0 / rate)
        times.append(m.t_start + tau)
    times[-1] = np.append(times[-1], walk.duration)
    return times


def _relative(xy: NDArray[np.float64], support: tuple[float, float, float]) -> NDArray[np.float64]:
    """World ``(x, y)`` rows in the frame of a support foot ``(x, y, yaw)``."""
    c, s = math.cos(support[2]), math.sin(support[2])
    d = xy - support[:2]
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def relative_targets(frames: Frames, module: Module) -> NDArray[np.float64]:
    """The IK targets of ``frames`` seen from ``module``'s support foot (module docstring),
    shape (n, 17): left sole, right sole (x, y, z, roll, pitch, yaw), CoM (x, y), extra
    body angles."""
    sup = (module.support.x, module.support.y, module.support.yaw)
    cols = []
    for foot in (frames.left_foot, frames.right_foot):
        yaw = np.arctan2(np.sin(foot[:, 5] - sup[2]), np.cos(foot[:, 5] - sup[2]))
        cols += [_relative(foot[:, :2], sup), foot[:, 2:5], yaw[:, None]]
    cols += [_relative(frames.com[:, :2], sup), frames.body_angles]
    return np.concatenate(cols, axis=1)


def _key(frames: Frames, module: Module) -> bytes:
    rel = np.round(relative_targets(frames, module), _KEY_DECIMALS) + 0.0  # no -0.0
    return bytes([module.swing_side > 0]) + rel.tobytes()


def _yaw_quaternion(yaw: float) -> NDArray[np.float64]:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _rotate_base(
    position: NDArray[np.float64],
    quaternion: NDArray[np.float64],
    origin: tuple[float, float],
    yaw: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Base poses turned by ``yaw`` about the vertical, then moved to ``origin``."""
    c, s = math.cos(yaw), math.sin(yaw)
    moved = position.copy()
    moved[:, 0] = origin[0] + c * position[:, 0] - s * position[:, 1]
    moved[:, 1] = origin[1] + s * position[:, 0] + c * position[:, 1]
    turn = _yaw_quaternion(yaw)
    turned = np.empty_like(quaternion)
    for i, q in enumerate(quaternion):
        mujoco.mju_mulQuat(turned[i], turn, q)
    return moved, turned


def solve_replay(ik: WholeBodyIK, walk: Walk, rate: float, k_h: float) -> ReplayTrajectory:
    """IK of ``walk`` on :func:`replay_times`, each distinct module solved once.

    Raises:
        UnreachablePoseError: the first frame of a solved module that IK cannot reach.
    """
    ik.reset()
    seen: dict[bytes, tuple[NDArray[np.float64], ...]] = {}
    parts: list[tuple[NDArray[np.float64], ...]] = []
    solved: list[int] = []
    warm = True  # the solver's warm start is the previous module's last frame
    for module, t in zip(walk.modules, replay_times(walk, rate), strict=True):
        frames = walk.evaluate(t)
        key = _key(frames, module)
        origin = (module.support.x, module.support.y)
        yaw = module.support.yaw
        if key in seen:
            joints, rel_p, rel_q, residual = seen[key]
            p, q = _rotate_base(rel_p, rel_q, origin, yaw)
            parts.append((t, p, q, joints, residual))
            warm = False
            continue
        if not warm and parts:
            _, p, q, joints, _ = parts[-1]
            ik.reset(ik.robot.qpos(p[-1], q[-1], joints[-1]))
        traj = ik.solve_frames(frames, k_h, reset=False)
        offset = traj.base_position - np.array([origin[0], origin[1], 0.0])
        rel_p, rel_q = _rotate_base(offset, traj.base_quaternion, (0.0, 0.0), -yaw)
        seen[key] = (traj.joints, rel_p, rel_q, traj.residual)
        parts.append((t, traj.base_position, traj.base_quaternion, traj.joints, traj.residual))
        solved.append(module.index)
        warm = True
    return ReplayTrajectory(
        t=np.concatenate([p[0] for p in parts]),
        base_position=np.concatenate([p[1] for p in parts]),
        base_quaternion=np.concatenate([p[2] for p in parts]),
        joints=np.concatenate([p[3] for p in parts]),
        residual=np.concatenate([p[4] for p in parts]),
        solved_modules=tuple(solved),
    )
