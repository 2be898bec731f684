"""Online frame generator: one frame per tick while walking (docs/method.md §10).

The generator starts from a standing robot and yields frames at a fixed rate. Commands
(start, stop, new speed / step length / lift height / turn / body tilt / CoM shift) take
effect at a module boundary, never mid-step: the next module is planned with
:func:`~harmonic_gait.gait.walk.plan_module` from the state the current one leaves, exactly
as the batch planner does, so for the same command sequence the frames are identical to
the batch generator's (:func:`~harmonic_gait.gait.walk.plan_walk`).

A command that would make the next step impossible is refused before it takes effect:
the new parameters are validated, the next module is planned on trial and, with a
``checker`` (e.g. :class:`IKCheck`), solved at a coarse rate. That trial costs tens of
milliseconds of Python, so it never runs on the caller's thread: :meth:`OnlineGenerator.submit`
hands it to a worker *process* (a thread would hold the GIL and delay the ticks) and
returns a :class:`~concurrent.futures.Future` of the reply. Trials run one at a time, in
the order the commands came, each on top of the ones accepted before it. The generator
itself is single-threaded: :meth:`~OnlineGenerator.tick` (cheaply) picks up a finished
trial, so the thread that ticks never waits for one and nothing is locked.

The verdict takes effect at the next module boundary. If that boundary arrives while
the trial still runs, the walk goes on with the last good parameters (as for a refused
command), and the trial is run again against the module that is now next: the command
then takes effect at the following boundary, and its reply comes once that check is
done. Only after :data:`MAX_CHECK_ATTEMPTS` such misses is the command refused (send it
again).
"""

from __future__ import annotations

import functools
import math
import multiprocessing
import signal
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Self

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.gait.pose import N_COMPONENTS, mean_yaw, rotation_rpy
from harmonic_gait.gait.walk import Module, ModuleKind, WalkState, plan_module
from harmonic_gait.realtime.filter_shift import FilterShiftLibrary, FilterShifts
from harmonic_gait.realtime.streaming import lowest_priority, terminate_workers

if TYPE_CHECKING:
    from harmonic_gait.robot.ik import WholeBodyIK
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


MAX_CHECK_ATTEMPTS: Final[int] = 3
"""Module boundaries a command's trial may miss before the command is refused."""

ModuleChecker = Callable[[Module, Gait], None]
"""``checker(module, gait)`` raises a HarmonicGaitError to refuse a planned module.

It runs in the checking worker process, so it must be picklable (a module-level
function or an object such as :class:`IKCheck`, not a lambda or a closure).
"""


@dataclass
class _Pending:
    """What takes effect at the next module boundary."""

    overrides: dict[str, Any] = field(default_factory=dict)
    gait: Gait | None = None  # the gait with ``overrides``, checked
    start: bool = False
    stop: bool = False


@dataclass(frozen=True)
class TrialVerdict:
    """Outcome of a trial of commanded parameters (:func:`trial_module`).

    Attributes:
        gait: the gait with the overrides applied, when the next module is feasible.
        refusal: why it is not (one line), when ``gait`` is ``None``.
    """

    gait: Gait | None
    refusal: str = ""


def trial_module(
    checker: ModuleChecker | None,
    gait: Gait,
    overrides: dict[str, Any],
    state: WalkState,
    kind: ModuleKind,
) -> TrialVerdict:
    """Apply ``overrides`` to ``gait``, plan the ``kind`` module from ``state`` and check it.

    Pure (inputs in, verdict out) and picklable, so that it can run in a worker process.
    A refusal is returned, not raised: the package's exceptions carry several
    constructor arguments and do not survive pickling.
    """
    try:
        candidate = gait.with_overrides(overrides, source="command")
        turn = candidate.gait.turn_per_step if kind == "steady" else 0.0
        module = plan_module(candidate, state, kind, turn)
        if checker is not None:
            checker(module, candidate)
    except HarmonicGaitError as exc:
        return TrialVerdict(None, str(exc))
    return TrialVerdict(candidate)


def _init_check_worker() -> None:
    """Set up the checking worker: Ctrl-C is the parent's (the worker ignores ``SIGINT``
    and ends when the parent closes it). Its priority is lowered after its first check
    (:func:`_worker_trial`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


_STEPPED_DOWN = False
"""In the checking worker: its priority has been lowered (:func:`_worker_trial`)."""


def _worker_trial(*trial: Any) -> TrialVerdict:
    """:func:`trial_module` of the arguments ``trial`` in the checking worker; after it,
    the worker steps down once to the lowest CPU priority there is: ``SCHED_IDLE`` on
    Linux, else ``nice`` 19.

    A check during a stream then uses only CPU time that nothing else needs, and a
    streamer waking up for its next tick takes the core from it at once instead of
    waiting for its time slice (at normal priority a check made ticks 1-9 ms late;
    docs/streaming.md section 8.3). The first check, which a streamer runs before its
    stream starts (:meth:`OnlineGenerator.prepare_checks`: the worker's start-up and the
    current parameters), runs at normal priority: at idle priority, on a machine whose
    cores are busy with other work, the start would wait for minutes (0.3 % of a core).
    Lowering one's own priority needs no privilege; where it is refused the worker runs
    as it is.
    """
    global _STEPPED_DOWN
    try:
        return trial_module(*trial)
    finally:
        if not _STEPPED_DOWN:
            _STEPPED_DOWN = True
            lowest_priority()


@functools.cache
def _shared_executor() -> ProcessPoolExecutor:
    """The worker process of every generator without its own ``check_executor``."""
    return ProcessPoolExecutor(
        max_workers=1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_check_worker,
    )


def end_checks() -> None:
    """End the shared checking worker now, if it runs (a command's last step).

    Its own shutdown, at the idle priority it steps down to (:func:`_worker_trial`), waits
    for a CPU no other process wants: with two other processes holding both cores of a
    2-core machine, ``hgait stream`` took 50 s to exit after its stream had ended. The
    worker holds nothing to save, so it is terminated (``SIGTERM``); a generator created
    later starts a new one.
    """
    if _shared_executor.cache_info().currsize == 0:
        return
    executor = _shared_executor()
    _shared_executor.cache_clear()
    terminate_workers(executor)


@dataclass(frozen=True)
class _CheckJob:
    """A commanded parameter waiting for its verdict."""

    name: str
    key: str
    number: float
    reply: Future[str]


@dataclass(frozen=True)
class _Trial:
    """A job's trial under way in the worker, against the module next at ``epoch``."""

    job: _CheckJob
    epoch: int
    attempt: int
    overrides: dict[str, Any]
    verdict: Future[TrialVerdict]


class OnlineGenerator:
    """Frames one tick at a time, with commands applied at module boundaries.

    Args:
        gait: the gait to walk (its ``steps`` is ignored: the walk goes on until ``stop``).
        rate: tick rate in [Hz] (default: the gait's ``rate``).
        solver: optional per-frame joint solver ``solver(frame, com_z) -> joints (12,)``
            (e.g. :class:`JointSolver`, a warm-started whole-body IK).
        checker: optional :data:`ModuleChecker` that raises to refuse a module (e.g.
            :class:`IKCheck`: IK of its frames at a coarse rate); picklable.
        steps: if given, stop by itself after this many steady modules (as the batch
            walk with ``steps`` does); otherwise walk until a ``stop`` command.
        check_executor: where trials of commanded parameters run; default: one
            worker process shared by all generators (started on first use). A
            :class:`~concurrent.futures.ThreadPoolExecutor` accepts unpicklable
            checkers but delays the ticks while it runs (the GIL).
        filter_shifts: the dynamics filter's CoM shifts at ``rate``, added to every
            module's CoM (docs/streaming.md §6.5): those of ``gait``
            (:func:`~harmonic_gait.realtime.filter_shift.plan_filter_shifts`), or a
            :class:`~harmonic_gait.realtime.filter_shift.FilterShiftLibrary` that filters
            a commanded gait in the background; ``None``: the gait's CoM as planned.

    Raises:
        ConfigError: ``rate`` not > 0; ``filter_shifts`` sampled at another rate.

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
        checker: ModuleChecker | None = None,
        steps: int | None = None,
        check_executor: Executor | None = None,
        filter_shifts: FilterShifts | FilterShiftLibrary | None = None,
    ) -> None:
        self.gait = gait
        self.rate = float(gait.gait.rate if rate is None else rate)
        if not (self.rate > 0 and math.isfinite(self.rate)):
            raise ConfigError("<library call>", "rate", rate, "must be > 0 Hz")
        if filter_shifts is not None and filter_shifts.rate != self.rate:
            raise ConfigError(
                "<library call>",
                "filter_shifts",
                f"sampled at {filter_shifts.rate:g} Hz",
                f"shifts sampled at the generator's rate, {self.rate:g} Hz",
            )
        if isinstance(filter_shifts, FilterShifts):
            filter_shifts = FilterShiftLibrary(filter_shifts)  # that gait's shifts alone
        self.filter_shifts = filter_shifts
        # the filter's shift of the current module (its shifts, table, weight;
        # FilterShifts.add), its acceleration at the last tick, and the shifts whose table
        # the last module ended on whole (None: it ended on no shift, as a standing robot)
        self._shift: tuple[FilterShifts, NDArray[np.float64], int] | None = None
        self._shift_acceleration = [0.0, 0.0]
        self._shift_source: FilterShifts | None = None
        self.solver = solver
        self.checker = checker
        self.steps = steps
        self.state = WalkState.standing(gait)
        self.module: Module | None = None
        self.modules: list[Module] = []
        self._pending = _Pending()
        self._epoch = 0  # +1 whenever the module that follows the current one changes
        self._executor = check_executor
        self._jobs: deque[_CheckJob] = deque()
        self._trial: _Trial | None = None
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

    def submit(self, name: str, value: Any = None) -> Future[str]:
        """Queue a command without waiting for its check; returns its reply's future.

        ``start`` and ``stop`` are settled at once; a :data:`TUNABLE` parameter is
        tried (planned and checked, see the module docstring) off the caller's thread.
        The future's result is a one-line acknowledgement; its exception a
        :class:`~harmonic_gait.exceptions.ConfigError` when the command is refused (the
        walk then goes on with the last good parameters).

        Raises:
            ConfigError: unknown command or a value that is not a number.
        """
        reply: Future[str] = Future()
        if name in ("start", "stop"):
            reply.set_result(self._start_or_stop(name))
            return reply
        if name not in TUNABLE:
            allowed = ", ".join(["start", "stop", *TUNABLE])
            raise ConfigError("command", name, value, f"unknown command; valid: {allowed}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ConfigError("command", name, value, "needs a number") from None
        self._jobs.append(_CheckJob(name, TUNABLE[name], number, reply))
        if self._trial is None:
            self._launch_next()
        return reply

    def request(self, name: str, value: Any = None) -> str:
        """Apply a command and wait for its verdict; returns a one-line acknowledgement.

        Commands: ``start``, ``stop``, or one of :data:`TUNABLE` with a value.

        Raises:
            ConfigError: unknown command, bad value, or parameters that make the next
                step impossible; nothing is queued then.
        """
        return self.await_reply(self.submit(name, value))

    def await_reply(self, reply: Future[str], timeout: float | None = None) -> str:
        """Wait, without ticking, until ``reply`` (from :meth:`submit`) is settled.

        For a caller that does not tick meanwhile: trials are settled here instead
        of in :meth:`tick` (a verdict that comes late for its module is re-tried).

        Returns:
            The acknowledgement.

        Raises:
            ConfigError: the command was refused.
            TimeoutError: not settled within ``timeout`` [s].
        """
        while not reply.done():
            if self._trial is not None:
                done, _ = wait([self._trial.verdict], timeout=timeout)
                if not done:
                    raise TimeoutError(f"no verdict within {timeout} s")
            self._poll_trial()
        return reply.result()

    def prepare_checks(self) -> str:
        """Start the checking worker and try the current parameters (loads the checker).

        Call before a real-time stream so that the first command is not answered
        late by the worker's start-up.

        Raises:
            ConfigError: the gait's next module is not feasible.
        """
        return self.request("speed", self.gait.gait.speed)

    def close(self) -> None:
        """Refuse the commands still waiting for a verdict (idempotent).

        The shared worker process stays for the next generator.
        """
        if self._trial is not None:  # its job is still the first waiting one
            self._trial.verdict.cancel()
            self._trial = None
        while self._jobs:
            job = self._jobs.popleft()
            job.reply.set_exception(
                ConfigError("command", job.name, job.number, "not applied: the walk ended")
            )

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _start_or_stop(self, name: str) -> str:
        if name == "stop":
            self._pending.stop = True
            return "stop at the next module boundary"
        if self._finished:
            raise ConfigError("command", "start", None, "the walk has ended")
        self._pending.start = True
        return "start queued"

    def _launch_next(self, attempt: int = 1) -> None:
        """Send the first waiting job to the worker, tried against the module next now."""
        if not self._jobs:
            self._trial = None
            return
        job = self._jobs[0]
        overrides = {**self._pending.overrides, job.key: job.number}
        state, kind = self._next_start()
        executor: Executor
        if self._executor is None:  # the shared worker: it steps down after its first check
            executor, trial = _shared_executor(), _worker_trial
        else:
            executor, trial = self._executor, trial_module
        verdict = executor.submit(trial, self.checker, self.gait, overrides, state, kind)
        self._trial = _Trial(job, self._epoch, attempt, overrides, verdict)

    def _poll_trial(self) -> None:
        """Settle the trial under way if its verdict has come (cheap when it has not)."""
        trial = self._trial
        if trial is None or not trial.verdict.done():
            return
        job = trial.job
        if trial.epoch != self._epoch:  # the boundary came first: try the module now next
            if trial.attempt < MAX_CHECK_ATTEMPTS:
                self._launch_next(trial.attempt + 1)
                return
            self._jobs.popleft()
            job.reply.set_exception(
                ConfigError(
                    "command",
                    job.name,
                    job.number,
                    f"not applied: {MAX_CHECK_ATTEMPTS} module boundaries passed during "
                    "its check; send it again",
                )
            )
        else:
            self._jobs.popleft()
            self._settle(job, trial)
        self._launch_next()

    def _settle(self, job: _CheckJob, trial: _Trial) -> None:
        """Accept (for the next boundary) or refuse ``job`` on its current verdict."""
        try:
            verdict = trial.verdict.result()
        except Exception as exc:  # a broken worker: the client gets an answer anyway
            job.reply.set_exception(exc)
            return
        if verdict.gait is None:
            refusal = ConfigError("command", "next step", "refused", verdict.refusal)
            job.reply.set_exception(refusal)
            return
        self._pending.overrides = trial.overrides
        self._pending.gait = verdict.gait
        job.reply.set_result(f"{job.name} = {job.number:g} from the next module")

    def _next_start(self) -> tuple[WalkState, ModuleKind]:
        """Where the next module starts and its kind (``start`` while standing)."""
        if self.module is not None:
            return self.module.end_state(), "steady"
        return self.state, "start"

    # -- ticking --------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """True once the stop module has ended and the robot stands."""
        return self._finished

    @property
    def time(self) -> float:
        """Time of the next tick in [s]."""
        return self._tick / self.rate

    @property
    def frame(self) -> OnlineFrame:
        """The last tick's frame (the one :meth:`tick` returned; reused between ticks)."""
        return self._frame

    def tick(self) -> OnlineFrame:
        """Advance one tick and return its frame (arrays reused between calls)."""
        t = self._tick / self.rate
        self._tick += 1
        if self._trial is not None:
            self._poll_trial()  # a verdict that has come takes effect at this boundary
        module = self.module
        if (module is not None and t >= module.t_end) or (module is None and self._pending.start):
            while module is not None and t >= module.t_end:
                module = self._next_module(module)
            if module is None and self._pending.start and not self._finished:
                module = self._begin(t)
            self._epoch += 1
        frame = self._frame
        frame.t = t
        if module is None:
            self._standing_pose()
        else:
            tau = min(t - module.t_start, module.duration)
            module.value_into(tau, self._pose_list)
            frame.pose[:] = self._pose_list
            if self._shift is not None:
                shifts, table, weight = self._shift
                shifts.add(table, weight, module, tau, frame.pose, self._shift_acceleration)
            if frame.module != module.index:  # the support foot changes with the module
                frame.support[:] = module.support.as_array()
            frame.module = module.index
            frame.swing_side = module.swing_side
        if self.solver is not None:
            frame.joints = self.solver(frame, self.gait.gait.com_height)
        return frame

    def com_acceleration(self) -> tuple[float, float]:
        """The planned CoM acceleration (x, y) in [m/s^2], world frame, at the last tick:
        its module's (:meth:`~harmonic_gait.gait.walk.Module.com_acceleration`) plus that
        of the dynamics filter's shift, if any; 0 while standing."""
        module = self.module
        if module is None:
            return 0.0, 0.0
        ax, ay = module.com_acceleration(min(self._frame.t - module.t_start, module.duration))
        if self._shift is not None:
            ax += self._shift_acceleration[0]
            ay += self._shift_acceleration[1]
        return ax, ay

    # -- the streaming FrameSource protocol (harmonic_gait.realtime.streaming) ---------------

    def next_frame(
        self,
    ) -> tuple[float, int, int, NDArray[np.float64], NDArray[np.float64] | None]:
        """One tick as ``(t, module, swing_side, pose, joints or None)``."""
        f = self.tick()
        return f.t, f.module, f.swing_side, f.pose, f.joints

    def command(self, cmd: Any) -> Future[str]:
        """Submit a parsed streaming command (``cmd.name``, ``cmd.value``); see :meth:`submit`.

        The streamer sends the reply when the future is done, so the trial never
        holds up its pacing loop.
        """
        return self.submit(cmd.name, cmd.value)

    def _apply_pending(self) -> None:
        """Switch to the checked parameters."""
        if self._pending.gait is not None:
            self.gait = self._pending.gait
            self._pending.gait = None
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
        """Plan and enter the next module."""
        turn = self.gait.gait.turn_per_step if kind == "steady" else 0.0
        module = plan_module(self.gait, state, kind, turn)
        self.modules.append(module)
        self.module = module
        self._choose_shift(module)
        return module

    def _choose_shift(self, module: Module) -> None:
        """The dynamics filter's shift of ``module`` (docs/streaming.md §6.5), continuous
        from the module before: the whole shift of its gait when the module before ended
        on the whole shift of the same gait's table (or the robot stood: every start
        begins at rest); faded out, the table the last gait's shifts have for this
        module, when it ended on another gait's; faded in when it ended on none and the
        gait's shifts are here (a commanded gait's, once filtered); else none."""
        library = self.filter_shifts
        if library is None:
            return
        shifts = library.get(self.gait)
        last = self._shift_source
        chosen: tuple[FilterShifts, int] | None = None
        if last is not None and last is not shifts:
            chosen = (last, -1)
        elif shifts is not None:
            at_rest = last is None and module.kind == "start"
            chosen = (shifts, 1 if last is not None or at_rest else 0)
        table = None if chosen is None else chosen[0].table(module)
        if chosen is None or table is None:
            self._shift, self._shift_source = None, None
            return
        self._shift = (chosen[0], table, chosen[1])
        self._shift_source = None if chosen[1] < 0 else chosen[0]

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

    Use as ``OnlineGenerator(gait, solver=js, checker=js.checker)``.

    Args:
        robot: the robot (:func:`~harmonic_gait.robot.robotfile.load_robot`).
        k_h: under-rotation coefficient of docs/method.md §5.
        check_rate: frame rate in [Hz] at which :attr:`checker` solves a planned module.
    """

    def __init__(self, robot: Robot, k_h: float, *, check_rate: float = 10.0) -> None:
        from harmonic_gait.robot.ik import FrameTargets, WholeBodyIK

        self.robot = robot
        self.k_h = float(k_h)
        self.checker = IKCheck(robot.path, check_rate=check_rate)
        """The IK check of a planned module, for ``OnlineGenerator(checker=...)``."""
        self.ik = WholeBodyIK(robot)
        self._joints = np.zeros(12)
        self._targets = FrameTargets(
            left_position=np.zeros(3),
            left_rotation=np.eye(3),
            right_position=np.zeros(3),
            right_rotation=np.eye(3),
            com=np.zeros(3),
            body_rotation=np.eye(3),
        )

    def __call__(self, frame: OnlineFrame, com_z: float) -> NDArray[np.float64]:
        """Joint angles of ``frame`` in [rad], shape (12,) (reused between calls)."""
        from harmonic_gait.robot.orientation import body_rotation_of_frame

        pose, support, tg = frame.pose, frame.support, self._targets
        swing_left = frame.swing_side > 0
        left = pose[0:6] if swing_left else support
        right = support if swing_left else pose[0:6]
        tg.left_position[:] = left[0:3]
        tg.left_rotation[:] = rotation_rpy(left[3], left[4], left[5])
        tg.right_position[:] = right[0:3]
        tg.right_rotation[:] = rotation_rpy(right[3], right[4], right[5])
        tg.com[0], tg.com[1], tg.com[2] = pose[6], pose[7], com_z
        lx, ly, _, _, _, l_yaw = left.tolist()
        rx, ry, _, _, _, r_yaw = right.tolist()
        body_rotation_of_frame(
            mean_yaw(l_yaw, r_yaw),  # two floats: a float
            (0.5 * (lx + rx), 0.5 * (ly + ry), 0.0),
            (float(pose[6]), float(pose[7]), float(com_z)),
            tuple(pose[8:11].tolist()),
            self.k_h,
            out=tg.body_rotation,
        )
        self.ik.solve_frame(frame.t, tg)
        self._joints[:] = self.robot.joints_of(self.ik.qpos)
        return self._joints


@functools.lru_cache(maxsize=4)
def _checking_ik(robot_path: Path) -> WholeBodyIK:
    """One whole-body IK per robot file, kept by the process that checks modules."""
    from harmonic_gait.robot.ik import WholeBodyIK
    from harmonic_gait.robot.robotfile import load_robot

    return WholeBodyIK(load_robot(robot_path))


@dataclass(frozen=True)
class IKCheck:
    """The IK check of a planned module: solve its frames at ``check_rate``; picklable.

    A :data:`ModuleChecker`: it raises
    :class:`~harmonic_gait.exceptions.UnreachablePoseError` when a frame is out of reach.
    It carries only the robot file's path, so it can be sent to the checking worker
    process, which loads the robot once and keeps its IK.

    Attributes:
        robot_path: the robot file (:attr:`~harmonic_gait.robot.robotfile.Robot.path`).
        check_rate: frame rate in [Hz] at which a module is solved.
    """

    robot_path: Path
    check_rate: float = 10.0

    def __call__(self, module: Module, gait: Gait) -> None:
        """Solve ``module`` at :attr:`check_rate`; raise if a frame is out of reach."""
        from harmonic_gait.gait.walk import Walk

        walk = Walk(modules=[module], com_z=gait.gait.com_height, gait=gait)
        n = max(2, int(module.duration * self.check_rate) + 1)
        frames = walk.evaluate(module.t_start + np.linspace(0.0, module.duration, n))
        _checking_ik(Path(self.robot_path)).solve_frames(frames, gait.gait.k_h)
