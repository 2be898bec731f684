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

import dataclasses
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.walk import Module, Walk
from harmonic_gait.robot.ik import JointTrajectory, WholeBodyIK

_KEY_DECIMALS = 9
"""Relative targets are compared rounded to 1e-9 m / 1e-9 rad."""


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


def solve_replay(ik: WholeBodyIK, walk: Walk, rate: float, k_h: float) -> JointTrajectory:
    """IK of ``walk`` on :func:`replay_times`, each distinct module solved once.

    Returns:
        The joint trajectory; frames of a reused module have ``method`` ``"reused"``
        and 0 iterations; ``meta["solved_modules"]`` lists the modules IK ran on.

    Raises:
        UnreachablePoseError: the first frame of a solved module that IK cannot reach.
    """
    ik.reset()
    seen: dict[bytes, JointTrajectory] = {}
    parts: list[JointTrajectory] = []
    solved: list[int] = []
    warm = True  # the solver's warm start is the previous module's last frame
    for module, t in zip(walk.modules, replay_times(walk, rate), strict=True):
        frames = walk.evaluate(t)
        key = _key(frames, module)
        origin = (module.support.x, module.support.y)
        yaw = module.support.yaw
        if key in seen:
            rel = seen[key]
            p, q = _rotate_base(rel.base_position, rel.base_quaternion, origin, yaw)
            parts.append(
                dataclasses.replace(
                    rel,
                    t=t,
                    base_position=p,
                    base_quaternion=q,
                    iterations=np.zeros_like(rel.iterations),
                    method=("reused",) * len(t),
                )
            )
            warm = False
            continue
        if not warm:
            last = parts[-1]
            ik.reset(
                ik.robot.qpos(last.base_position[-1], last.base_quaternion[-1], last.joints[-1])
            )
        traj = ik.solve_frames(frames, k_h, reset=False)
        offset = traj.base_position - np.array([origin[0], origin[1], 0.0])
        rel_p, rel_q = _rotate_base(offset, traj.base_quaternion, (0.0, 0.0), -yaw)
        seen[key] = dataclasses.replace(traj, base_position=rel_p, base_quaternion=rel_q)
        parts.append(traj)
        solved.append(module.index)
        warm = True
    t_all = np.concatenate([p.t for p in parts])
    joints = np.concatenate([p.joints for p in parts])
    return JointTrajectory(
        t=t_all,
        base_position=np.concatenate([p.base_position for p in parts]),
        base_quaternion=np.concatenate([p.base_quaternion for p in parts]),
        joints=joints,
        joint_velocities=np.gradient(joints, t_all, axis=0) if len(t_all) > 1 else 0 * joints,
        joint_names=ik.robot.joint_names,
        iterations=np.concatenate([p.iterations for p in parts]),
        residual=np.concatenate([p.residual for p in parts]),
        method=tuple(m for p in parts for m in p.method),
        robot=ik.robot.name,
        meta={"k_h": float(k_h), "solved_modules": tuple(solved)},
    )
