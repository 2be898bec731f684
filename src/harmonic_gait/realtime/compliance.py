"""The compliance feedforward on the stream: joints offset by the planned torques (docs/streaming.md §6.4).

In the simulation the drive commands :math:`u = q + \\tau/k_p` are computed for the whole
planned walk at once (:mod:`harmonic_gait.sim.feedforward`, docs/method.md §7.10). On the
stream the plan is made tick by tick, so :class:`FeedforwardSource` computes the torque of
each tick's planned pose with :class:`~harmonic_gait.sim.feedforward.OnlineFeedforward`
and adds the offset to the joints of any frame source: the online generator alone, or the
stabilised source (the stabiliser's correction then rides on the compensated commands, as
in the closed-loop simulation).

The load split between the feet is the batch one: a foot planned in the air carries
nothing; in double support the share follows the cart-table ZMP of the planned CoM
(docs/method.md §9.1) along the segment between the sole centres.
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.frames import LIFT_HEIGHT
from harmonic_gait.sim.feedforward import OnlineFeedforward, share_between

if TYPE_CHECKING:
    from harmonic_gait.realtime.online import OnlineFrame, OnlineGenerator
    from harmonic_gait.realtime.protocol import Command
    from harmonic_gait.realtime.streaming import FrameTuple
    from harmonic_gait.robot.robotfile import Robot

_WHERE = "<library call>"


def planned_left_share(frame: OnlineFrame, generator: OnlineGenerator, gravity: float) -> float:
    """The left foot's planned share of the load at ``frame`` (just produced by
    ``generator``): 1 or 0 in single support (the swing sole more than
    :data:`~harmonic_gait.gait.frames.LIFT_HEIGHT` above its support), else the place of
    the cart-table ZMP :math:`c - (z_c/g)\\ddot c` between the sole centres (standing: the
    CoM's place, at rest); ``gravity`` in [m/s^2]."""
    pose, support = frame.pose, frame.support
    swing_left = frame.swing_side > 0
    module = generator.module
    if module is not None and pose[2] - support[2] > LIFT_HEIGHT:
        return 0.0 if swing_left else 1.0
    ax, ay = generator.com_acceleration()
    lean = generator.gait.gait.com_height / gravity
    zmp = (pose[6] - lean * ax, pose[7] - lean * ay)
    swing = (pose[0], pose[1])
    held = (support[0], support[1])
    left, right = (swing, held) if swing_left else (held, swing)
    return share_between(zmp, left, right)


class TickFeedforward:
    """The compliance feedforward of the generator's current tick (module docstring):
    :meth:`update` after each tick gives the offset of its joints and the planned CoP of
    each sole, the planned motion's (its inverse dynamics), which the stabiliser on
    feedforward drives aims at (docs/method.md §16.9).

    Args:
        generator: the online generator, with a
            :class:`~harmonic_gait.realtime.online.JointSolver` (its IK holds the planned
            whole-body pose of the tick).
        robot: the robot; its own model gives the torques.
        kp: the drives' position gain in [N m/rad] (default: the robot file's
            ``[simulation]`` drive ``kp``, which must be the real drives' gain).

    Attributes:
        cop: the planned CoP of each sole (x, y) in its sole frame [m], (2, 2), left then
            right (the sole centre on a foot carrying less than 1 N), the tick before's,
            as the torques are.

    Raises:
        ConfigError: a generator without joints, or a bad ``kp`` or ``[simulation]`` table.
    """

    def __init__(self, generator: OnlineGenerator, robot: Robot, *, kp: float | None = None):
        from harmonic_gait.realtime.online import JointSolver
        from harmonic_gait.sim.simulation import simulation_config

        if not isinstance(generator.solver, JointSolver):
            raise ConfigError(
                _WHERE, "generator", "without joints", "a generator with a JointSolver"
            )
        self.generator = generator
        self._ik = generator.solver.ik
        gain = simulation_config(robot).drive.kp if kp is None else kp
        self.feedforward = OnlineFeedforward(robot.model, robot, gain, generator.rate)
        self.gravity = float(np.linalg.norm(robot.model.opt.gravity))
        self.cop = np.zeros((2, 2))
        self._yaws = [0.0, 0.0]  # the soles' yaws of the tick before, left then right

    @property
    def offset(self) -> NDArray[np.float64]:
        """The last tick's offset of the joints [rad]."""
        return self.feedforward.offset

    def update(self) -> NDArray[np.float64]:
        """The offset [rad] of the tick the generator has just produced (reused array)."""
        frame = self.generator.frame
        share = planned_left_share(frame, self.generator, self.gravity)
        offset = self.feedforward.update(self._ik.qpos, share)
        swing, support = float(frame.pose[5]), float(frame.support[5])
        yaws = (swing, support) if frame.swing_side > 0 else (support, swing)
        if self.feedforward.ticks == 1:  # the first pose, held still: its own yaws
            self._yaws[:] = yaws
        # the wrenches are the tick before's: turn them by that tick's sole yaws
        w = self.feedforward.wrenches.tolist()
        for k in range(2):
            fz, mx, my = w[k][2], w[k][3], w[k][4]
            if fz > 1.0:
                c, s = math.cos(self._yaws[k]), math.sin(self._yaws[k])
                self.cop[k, 0] = -(-s * mx + c * my) / fz
                self.cop[k, 1] = (c * mx + s * my) / fz
            else:
                self.cop[k] = 0.0
        self._yaws[:] = yaws
        return offset


class FeedforwardSource:
    """A :class:`~harmonic_gait.realtime.streaming.FrameSource`: the generator's frames
    with the compliance feedforward's offset added to their joints (the open-loop stream;
    with the stabiliser, :class:`~harmonic_gait.realtime.sensing.StabilisedSource` takes
    the :class:`TickFeedforward` itself).

    Args:
        generator: the online generator, with a joint solver.
        robot: the robot.
        kp: the drives' position gain (:class:`TickFeedforward`).
    """

    def __init__(self, generator: OnlineGenerator, robot: Robot, *, kp: float | None = None):
        self.generator = generator
        self.compliance = TickFeedforward(generator, robot, kp=kp)
        self._joints = np.zeros(len(robot.joint_names))

    def next_frame(self) -> FrameTuple:
        """One tick: the generator's frame with the feedforward added to its joints."""
        t, module, side, pose, joints = self.generator.next_frame()
        assert joints is not None  # the generator has a joint solver (checked above)
        np.add(joints, self.compliance.update(), out=self._joints)
        return t, module, side, pose, self._joints

    def command(self, cmd: Command) -> str | Future[str] | None:
        """Commands go to the generator."""
        return self.generator.command(cmd)

    @property
    def finished(self) -> bool:
        """The generator's walk has ended."""
        return self.generator.finished


__all__ = ["FeedforwardSource", "TickFeedforward", "planned_left_share"]
