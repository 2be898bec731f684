"""Online frame generator: one frame per tick while walking (SPEC section 10).

The generator starts from a standing robot and yields frames at a fixed rate. Commands
(start, stop, new speed / step length / lift height / turn) take effect at the next
module boundary, never mid-step: the next module is planned with
:func:`~harmonic_gait.gait.walk.plan_module` from the state the current one leaves, exactly
as the batch planner does, so for the same command sequence the frames are identical to
the batch generator's (:func:`~harmonic_gait.gait.walk.plan_walk`).

A command that would make the next step impossible is refused when it arrives (before
it takes effect): the new parameters are validated, the next module is planned on trial
and, when an IK is attached, solved at a coarse rate. The robot keeps walking with the
last good parameters.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.gait.pose import N_COMPONENTS, mean_yaw, rotation_rpy
from harmonic_gait.gait.walk import Module, ModuleKind, WalkState, plan_module

if TYPE_CHECKING:
    from harmonic_gait.robot.robotfile import Robot

#: Parameters a running walk may change, with the ``[gait]`` key each one sets.
TUNABLE: dict[str, str] = {
    "speed": "speed",
    "step_length": "step_length",
    "lift_height": "lift_height",
    "turn": "turn_per_step",
    "body_tilt": "body_tilt",
    "com_shift": "com_shift",
}


@dataclass
class OnlineFrame:
    """One tick's frame. Arrays are reused between ticks: copy them to keep them.

    Attributes:
        t: time in [s] since the generator started.
        module: index of the current module (0 = start module), -1 while standing.
        swing_side: +1 left swings, -1 right swings (the next swing side while standing).
        pose: the pose vector S, shape (11,), [m] and [rad].
        support: support-foot pose ``[x, y, z, roll, pitch, yaw]``, shape (6,).
        joints: the 12 leg joint angles in [rad] when an IK is attached, else ``None``.
    """

    t: float
    module: int
    swing_side: int
    pose: NDArray[np.float64]
    support: NDArray[np.float64]
    joints: NDArray[np.float64] | None = None


@dataclass
class _Pending:
    overrides: dict[str, Any] = field(default_factory=dict)
    start: bool = False
    stop: bool = False


class OnlineGenerator:
    """Frames one tick at a time, with commands applied at module boundaries.

    Args:
        gait: the gait to walk (its ``steps`` is ignored: the walk goes on until ``stop``).
        rate: tick rate in [Hz] (default: the gait's ``rate``).
        solver: optional per-frame joint solver ``solver(frame, com_z) -> joints (12,)``
            (e.g. :class:`JointSolver`, a warm-started whole-body IK).
        checker: optional ``checker(module, gait) -> None`` that raises to refuse a
            module (e.g. IK of its frames at a coarse rate).
        steps: if given, stop by itself after this many steady modules (as the batch
            walk with ``steps`` does); otherwise walk until a ``stop`` command.

    Example:
        >>> gen = OnlineGenerator(load_preset("paper"), rate=500)
        >>> gen.request("start")
        >>> frame = gen.tick()
    """

    def __init__(
        self,
        gait: Gait,
        *,
        rate: float | None = None,
        solver: Callable[[OnlineFrame, float], NDArray[np.float64]] | None = None,
        checker: Callable[[Module, Gait], None] | None = None,
        steps: int | None = None,
    ) -> None:
        self.gait = gait
        self.rate = float(gait.gait.rate if rate is None else rate)
        if not (self.rate > 0 and math.isfinite(self.rate)):
            raise ConfigError("<library call>", "rate", rate, "must be > 0 Hz")
        self.solver = solver
        self.checker = checker
        self.steps = steps
        self.state = WalkState.standing(gait)
        self.module: Module | None = None
        self.modules: list[Module] = []
        self._pending = _Pending()
        self._tick = 0
        self._stopping = False
        self._finished = False
        self._pose_list = [0.0] * N_COMPONENTS
        self._frame = OnlineFrame(
            t=0.0,
            module=-1,
            swing_side=self.state.next_swing,
            pose=np.zeros(N_COMPONENTS),
            support=np.zeros(6),
        )
        self._standing_pose()

    # -- commands -------------------------------------------------------------------

    def request(self, name: str, value: Any = None) -> str:
        """Queue a command; returns a one-line acknowledgement.

        Commands: ``start``, ``stop``, or one of :data:`TUNABLE` with a value.

        Raises:
            ConfigError: unknown command, bad value, or parameters that make the next
                step impossible; nothing is queued then.
        """
        if name == "start":
            if self._finished:
                raise ConfigError("command", "start", None, "the walk has ended")
            self._pending.start = True
            return "start queued"
        if name == "stop":
            self._pending.stop = True
            return "stop at the next module boundary"
        if name not in TUNABLE:
            allowed = ", ".join(["start", "stop", *TUNABLE])
            raise ConfigError("command", name, value, f"unknown command; valid: {allowed}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ConfigError("command", name, value, "needs a number") from None
        overrides = {**self._pending.overrides, TUNABLE[name]: number}
        candidate = self.gait.with_overrides(overrides, source="command")
        self._trial(candidate)
        self._pending.overrides = overrides
        return f"{name} = {number:g} from the next module"

    def _trial(self, gait: Gait) -> None:
        """Plan (and check) the module that would follow with ``gait``; raise to refuse."""
        state = self.module.end_state() if self.module is not None else self.state
        kind: ModuleKind = "steady" if self.module is not None else "start"
        turn = gait.gait.turn_per_step if kind == "steady" else 0.0
        try:
            module = plan_module(gait, state, kind, turn)
            if self.checker is not None:
                self.checker(module, gait)
        except HarmonicGaitError as exc:
            raise ConfigError("command", "next step", "refused", str(exc)) from None

    # -- ticking --------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """True once the stop module has ended and the robot stands."""
        return self._finished

    @property
    def time(self) -> float:
        """Time of the next tick in [s]."""
        return self._tick / self.rate

    def tick(self) -> OnlineFrame:
        """Advance one tick and return its frame (arrays reused between calls)."""
        t = self._tick / self.rate
        self._tick += 1
        module = self.module
        while module is not None and t >= module.t_end:
            module = self._next_module(module)
        if module is None and self._pending.start and not self._finished:
            module = self._begin(t)
        frame = self._frame
        frame.t = t
        if module is None:
            self._standing_pose()
        else:
            module.value_into(min(t - module.t_start, module.duration), self._pose_list)
            frame.pose[:] = self._pose_list
            if frame.module != module.index:  # the support foot changes with the module
                frame.support[:] = module.support.as_array()
            frame.module = module.index
            frame.swing_side = module.swing_side
        if self.solver is not None:
            frame.joints = self.solver(frame, self.gait.gait.com_height)
        return frame

    # -- the streaming FrameSource protocol (harmonic_gait.realtime.streaming) ---------------

    def next_frame(
        self,
    ) -> tuple[float, int, int, NDArray[np.float64], NDArray[np.float64] | None]:
        """One tick as ``(t, module, swing_side, pose, joints or None)``."""
        f = self.tick()
        return f.t, f.module, f.swing_side, f.pose, f.joints

    def command(self, cmd: Any) -> str:
        """Apply a parsed streaming command (``cmd.name``, ``cmd.value``)."""
        return self.request(cmd.name, cmd.value)

    def _apply_pending(self) -> None:
        if self._pending.overrides:
            self.gait = self.gait.with_overrides(self._pending.overrides, source="command")
            self._pending.overrides = {}

    def _begin(self, t: float) -> Module | None:
        self._pending.start = False
        self._apply_pending()
        self.state = WalkState(
            t=t,
            left=self.state.left,
            right=self.state.right,
            com_x=self.state.com_x,
            com_y=self.state.com_y,
            body=self.state.body,
            heading=self.state.heading,
            next_swing=self.state.next_swing,
            next_index=len(self.modules),
        )
        kind: ModuleKind = "stop" if self._pending.stop else "start"
        if kind == "stop":
            # asked to stop before walking: nothing to do
            self._pending.stop = False
            return None
        return self._plan(kind, self.state)

    def _next_module(self, current: Module) -> Module | None:
        state = current.end_state()
        self.state = state
        if current.kind == "stop":
            self.module = None
            self._finished = True
            return None
        self._apply_pending()
        steady = sum(m.kind == "steady" for m in self.modules)
        if self.steps is not None and steady >= self.steps:
            self._pending.stop = True
        kind: ModuleKind = "stop" if self._pending.stop else "steady"
        if kind == "stop":
            self._pending.stop = False
        return self._plan(kind, state)

    def _plan(self, kind: ModuleKind, state: WalkState) -> Module:
        turn = self.gait.gait.turn_per_step if kind == "steady" else 0.0
        module = plan_module(self.gait, state, kind, turn)
        self.modules.append(module)
        self.module = module
        return module

    def _standing_pose(self) -> None:
        s = self.state
        swing = s.foot(s.next_swing)
        support = s.foot(-s.next_swing)
        pose = self._frame.pose
        pose[0:6] = swing.as_array()
        pose[6], pose[7] = s.com_x, s.com_y
        pose[8:11] = s.body
        self._frame.support[:] = support.as_array()
        self._frame.module = -1
        self._frame.swing_side = s.next_swing


class JointSolver:
    """Warm-started whole-body IK per tick, and the IK check of a planned module.

    Use as ``OnlineGenerator(gait, solver=js, checker=js.check)``.

    Args:
        robot: the robot (:func:`~harmonic_gait.robot.robotfile.load_robot`).
        k_h: under-rotation coefficient of SPEC section 5.
        check_rate: frame rate in [Hz] at which :meth:`check` solves a planned module.
    """

    def __init__(self, robot: Robot, k_h: float, *, check_rate: float = 10.0) -> None:
        from harmonic_gait.robot.ik import FrameTargets, WholeBodyIK

        self.robot = robot
        self.k_h = float(k_h)
        self.check_rate = float(check_rate)
        self.ik = WholeBodyIK(robot)
        self._checker = WholeBodyIK(robot)
        self._joints = np.zeros(12)
        self._targets = FrameTargets(
            left_position=np.zeros(3),
            left_rotation=np.eye(3),
            right_position=np.zeros(3),
            right_rotation=np.eye(3),
            com=np.zeros(3),
            body_rotation=np.eye(3),
        )
        self._heading = np.zeros(1)
        self._origin = np.zeros((1, 3))
        self._com = np.zeros((1, 3))
        self._angles = np.zeros((1, 3))

    def __call__(self, frame: OnlineFrame, com_z: float) -> NDArray[np.float64]:
        """Joint angles of ``frame`` in [rad], shape (12,) (reused between calls)."""
        from harmonic_gait.robot.orientation import body_rotation_from

        pose, support, tg = frame.pose, frame.support, self._targets
        swing_left = frame.swing_side > 0
        left = pose[0:6] if swing_left else support
        right = support if swing_left else pose[0:6]
        tg.left_position[:] = left[0:3]
        tg.left_rotation[:] = rotation_rpy(left[3], left[4], left[5])
        tg.right_position[:] = right[0:3]
        tg.right_rotation[:] = rotation_rpy(right[3], right[4], right[5])
        tg.com[0], tg.com[1], tg.com[2] = pose[6], pose[7], com_z
        self._heading[0] = mean_yaw(left[5], right[5])
        self._origin[0, 0] = 0.5 * (left[0] + right[0])
        self._origin[0, 1] = 0.5 * (left[1] + right[1])
        self._com[0] = tg.com
        self._angles[0] = pose[8:11]
        tg.body_rotation[:] = body_rotation_from(
            self._heading, self._origin, self._com, self._angles, self.k_h
        )[0]
        self.ik.solve_frame(frame.t, tg)
        self._joints[:] = self.robot.joints_of(self.ik.qpos)
        return self._joints

    def check(self, module: Module, gait: Gait) -> None:
        """Solve ``module`` at :attr:`check_rate`; raise if a frame is out of reach."""
        from harmonic_gait.gait.walk import Walk

        walk = Walk(modules=[module], com_z=gait.gait.com_height, gait=gait)
        n = max(2, int(module.duration * self.check_rate) + 1)
        frames = walk.evaluate(module.t_start + np.linspace(0.0, module.duration, n))
        self._checker.solve_frames(frames, gait.gait.k_h)
