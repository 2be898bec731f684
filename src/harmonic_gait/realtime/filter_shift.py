"""The dynamics filter on the stream: each module's CoM shift, added tick by tick (docs/streaming.md §6.5).

The batch filter (:mod:`harmonic_gait.sim.dynamics_filter`, docs/method.md §7.11) moves
the CoM of a whole planned walk at once. Its shift :math:`\\Delta c(t)` anticipates (its
kernel :math:`e^{-\\omega_0 |t - s|}` looks about :math:`1/\\omega_0` ahead, and every
pass needs the whole-body inverse dynamics of the motion), so it cannot be computed tick
by tick. A walk of one gait repeats itself, though: in its module frame every steady step
of one swing side carries the same shift (on the laboratory biped's paper walk the
steady steps of one side differ by less than 0.03 mm), and so do the start, the first
steady step (which, on a turning gait, starts from parallel feet) and each side's stop.

:func:`plan_filter_shifts` therefore filters two short walks of the gait, with four and
with five steady steps (so that a stop of either swing side is among them), and keeps
the shift of each **role** of a module (:func:`role`) and swing side: the start, the
first steady step, a steady step between two steady ones, the stop. Each is turned into
the module frame (the module's ``heading``) and resampled at the stream's rate with its
rate and acceleration. :meth:`FilterShifts.add` adds the shift of a tick to the CoM of
the generator's pose, turned back by the heading of the module it is in: the joints
(IK), the compliance feedforward and the stabiliser's planned support then follow the
filtered plan, as in the batch simulation. What the stream cannot know is a stop before
it is asked for: the steady step before a stop carries a steady step's shift, where the
batch filter, knowing the stop, anticipates it (0.03 mm apart on the paper walk, 0.5 mm
on the same gait turning 0.1 rad a step).

A command that changes the gait (docs/streaming.md §3) makes the shifts of the gait they
were filtered for wrong for the modules planned after it. The first module of another
gait carries the shift it would have had, faded linearly to zero over the module, the
modules after it none, until that gait's own shifts are there: a
:class:`FilterShiftLibrary` filters every gait the generator walks once, in a worker
process at the lowest CPU priority, and keeps them; the first module planned after they
have come fades them in the same way. The CoM plan stays continuous: every shift starts
where the one of the module before it ended (the steps' shifts meet at their boundaries,
in the middle of the double support).
"""

from __future__ import annotations

import functools
import json
import math
import multiprocessing
import signal
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_for
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import HarmonicGaitError
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.realtime.streaming import lowest_priority, terminate_workers

if TYPE_CHECKING:
    import mujoco

    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.gait.walk import Module
    from harmonic_gait.robot.robotfile import Robot

_COM = (INDEX["com_x"], INDEX["com_y"])

SHORT_WALKS: tuple[int, int] = (4, 5)
"""Steady steps of the two walks filtered: a stop of each swing side is among them, and
steady steps of both sides between two steady ones."""

Role = Literal["start", "first", "steady", "stop"]
"""What a module is to the filter's shift (:func:`role`)."""


def role(module: Module) -> Role:
    """The role of ``module`` for its shift: ``"first"`` for the first steady step (the
    walk's module 1), else its kind."""
    if module.kind == "steady" and module.index == 1:
        return "first"
    return module.kind


def _key(gait: Gait) -> str:
    """The parameters of ``gait`` as one string (two gaits of equal parameters, one key)."""
    return json.dumps(gait.model_dump(mode="json"), sort_keys=True)


@dataclass(frozen=True)
class FilterShifts:
    """The dynamics filter's CoM shift of each kind of module, for one gait.

    Attributes:
        gait: the gait the shifts were filtered for.
        radius: the filter's bound in [m].
        rate: the tables' rate in [Hz] (the stream's tick rate).
        tables: ``(role, swing_side)`` (:func:`role`) -> array (n, 6): the shift :math:`\\Delta c`
            (x, y) in [m], its rate in [m/s] and its acceleration in [m/s^2], in the module
            frame, at module times ``k / rate``, k = 0 .. n - 1 (the module's end the
            last).
        cop_radius: the largest planned CoP distance from its sole centre the filter
            left on the short walks, in [m].
        seconds: wall time the filtering took, in [s].
    """

    gait: Gait
    radius: float
    rate: float
    tables: dict[tuple[Role, int], NDArray[np.float64]]
    cop_radius: float
    seconds: float

    def table(self, module: Module) -> NDArray[np.float64] | None:
        """The table of ``module``'s role and swing side (``None``: none)."""
        return self.tables.get((role(module), module.swing_side))

    def applies_to(self, gait: Gait) -> bool:
        """Whether ``gait`` is the one the shifts were filtered for (its parameters, not
        where it came from)."""
        return gait is self.gait or _key(gait) == _key(self.gait)

    def add(
        self,
        table: NDArray[np.float64],
        weight: int,
        module: Module,
        tau: float,
        pose: NDArray[np.float64],
        acceleration: list[float],
    ) -> None:
        """Per-tick path: add to ``pose`` (11,) the shift of ``table`` at module time
        ``tau`` [s] and write its acceleration (x, y) [m/s^2] into ``acceleration``,
        both in the world frame (turned by the module's heading).

        ``weight`` is 1 (the whole shift), -1 (faded out: :math:`(1 - \\tau / D)\\,
        \\Delta c` over the module's duration :math:`D`) or 0 (faded in:
        :math:`(\\tau / D)\\, \\Delta c`); the acceleration of a faded shift is
        :math:`w \\Delta\\ddot c + 2 \\dot w \\Delta\\dot c`, :math:`\\dot w = \\mp 1/D`.
        """
        i = min(int(tau * self.rate + 0.5), table.shape[0] - 1)
        dx, dy, vx, vy, ax, ay = table[i]
        if weight != 1:
            duration = module.duration
            w = min(tau / duration, 1.0)
            dw = 1.0 / duration
            if weight < 0:
                w, dw = 1.0 - w, -dw
            ax, ay = w * ax + 2.0 * dw * vx, w * ay + 2.0 * dw * vy
            dx, dy = w * dx, w * dy
        c, s = math.cos(module.heading), math.sin(module.heading)
        pose[_COM[0]] += c * dx - s * dy
        pose[_COM[1]] += s * dx + c * dy
        acceleration[0] = c * ax - s * ay
        acceleration[1] = s * ax + c * ay


def plan_filter_shifts(
    robot: Robot,
    gait: Gait,
    radius: float,
    rate: float,
    *,
    model: mujoco.MjModel | None = None,
) -> FilterShifts:
    """The dynamics filter's shifts of ``gait`` on ``robot`` (module docstring).

    Args:
        robot: the robot.
        gait: the gait the stream walks.
        radius: the filter's bound in [m], > 0 (docs/method.md §7.11).
        rate: the stream's tick rate in [Hz].
        model: the model of the filter's inverse dynamics (default: the robot's own).

    Raises:
        ConfigError: ``radius`` not > 0.
        UnreachablePoseError: IK cannot reach a frame of the short walks.
    """
    from harmonic_gait.robot.ik import WholeBodyIK
    from harmonic_gait.sim.dynamics_filter import filter_cop

    t0 = time.perf_counter()
    tables: dict[tuple[Role, int], NDArray[np.float64]] = {}
    worst = 0.0
    k_h = gait.gait.k_h
    ik = WholeBodyIK(robot)
    for steps in SHORT_WALKS:
        walk = plan_walk(gait, steps)
        frames = walk.frames()
        trajectory = ik.solve_frames(frames, k_h)
        filtered = filter_cop(
            robot.model if model is None else model, robot, frames, trajectory, k_h, radius
        )
        worst = max(worst, filtered.cop_radius)
        # the shift and its rate and acceleration, as the filter added them to the frames
        every = np.concatenate(
            [
                filtered.com_shift,
                filtered.frames.velocity[:, _COM] - frames.velocity[:, _COM],
                filtered.frames.acceleration[:, _COM] - frames.acceleration[:, _COM],
            ],
            axis=1,
        )
        # the first module of each role and side: the four-step walk's steady steps 2 and
        # 3 are between two steady ones, its step 4 (before the stop) comes after them
        for module in walk.modules:
            key = (role(module), module.swing_side)
            if key not in tables:
                tables[key] = _module_table(module, frames.t, every, rate)
    return FilterShifts(gait, float(radius), float(rate), tables, worst, time.perf_counter() - t0)


def _module_table(
    module: Module, t: NDArray[np.float64], every: NDArray[np.float64], rate: float
) -> NDArray[np.float64]:
    """Rows of ``every`` (frame times ``t``) over ``module``, at module times ``k / rate``,
    turned into the module frame: the table of :class:`FilterShifts`."""
    tau = np.arange(math.floor(module.duration * rate + 1e-9) + 1) / rate
    out = np.empty((tau.shape[0], 6))
    for j in range(6):
        out[:, j] = np.interp(module.t_start + tau, t, every[:, j])
    c, s = math.cos(module.heading), math.sin(module.heading)
    for j in (0, 2, 4):
        x, y = out[:, j].copy(), out[:, j + 1].copy()
        out[:, j] = c * x + s * y
        out[:, j + 1] = -s * x + c * y
    return out


class FilterShiftLibrary:
    """The dynamics filter's shifts of every gait a stream walks (docs/streaming.md §6.5).

    It starts with the shifts of the stream's first gait, filtered before the stream
    starts (:func:`plan_filter_shifts`). A gait asked for that it does not have (a
    commanded change, :meth:`get`) is filtered in the background, once, and kept: in a
    worker process of its own, which steps down to the lowest CPU priority there is (the
    stream's ticks keep their cores; on a machine with no idle CPU time the filtering
    waits), or on ``executor``. Until its shifts have come :meth:`get` returns ``None``
    and the generator walks that gait unfiltered; a gait whose filtering failed (a frame
    the IK cannot reach) stays unfiltered. Without ``robot_path`` nothing is filtered:
    only the first gait has its shifts.

    Args:
        first: the shifts of the first gait; the library's radius and rate are theirs.
        robot_path: the robot file (:attr:`~harmonic_gait.robot.robotfile.Robot.path`)
            the worker reads to filter another gait.
        executor: where another gait is filtered (it runs
            :func:`plan_filter_shifts` on a picklable call); default: the library's own
            worker, started on first use and ended by :meth:`close`.
    """

    def __init__(
        self,
        first: FilterShifts,
        robot_path: str | Path | None = None,
        *,
        executor: Executor | None = None,
    ) -> None:
        self.radius, self.rate = first.radius, first.rate
        self.robot_path = None if robot_path is None else Path(robot_path)
        self._executor = executor
        self._own: ProcessPoolExecutor | None = None
        self._done: dict[str, FilterShifts | None] = {_key(first.gait): first}
        self._running: dict[str, Future[FilterShifts]] = {}
        self.failures: dict[str, str] = {}  # a gait's parameters (key) -> why not filtered

    def get(self, gait: Gait) -> FilterShifts | None:
        """The shifts of ``gait`` if they are here (never waits); if not, its filtering
        is started (once) and ``None`` returned until it has ended."""
        key = _key(gait)
        if key in self._done:
            return self._done[key]
        future = self._running.get(key)
        if future is None:
            if self.robot_path is not None:
                self._running[key] = self._pool().submit(
                    _filter_in_worker, str(self.robot_path), gait, self.radius, self.rate
                )
            return None
        if not future.done():
            return None
        del self._running[key]
        try:
            shifts: FilterShifts | None = future.result()
        except HarmonicGaitError as exc:  # e.g. a frame out of reach: that gait unfiltered
            self.failures[key] = str(exc)
            shifts = None
        self._done[key] = shifts
        return shifts

    def prepare(self) -> None:
        """Start the library's own worker now, without waiting for it: a stream calls it
        before its first tick (starting a process takes milliseconds of the caller's
        time, a tick at 500 Hz has 2). The worker then reads the robot file and imports
        the filter, so that a commanded gait's filtering starts with the work itself."""
        if self._executor is None and self._own is None and self.robot_path is not None:
            self._pool().submit(_worker_robot, str(self.robot_path))

    def wait(self, gait: Gait, timeout: float | None = None) -> FilterShifts | None:
        """:meth:`get`, after waiting up to ``timeout`` [s] for a filtering of ``gait``
        under way to end (one not started is started first)."""
        if self.get(gait) is None and (future := self._running.get(_key(gait))) is not None:
            wait_for([future], timeout)
        return self.get(gait)

    @property
    def filtered(self) -> list[FilterShifts]:
        """The shifts the library holds, the first gait's first."""
        return [s for s in self._done.values() if s is not None]

    def summary(self) -> str:
        """One line: the gaits filtered while streaming, those still under way or failed."""
        later = self.filtered[1:]
        parts = [
            f"{len(later)} commanded gait{'s' * (len(later) != 1)} filtered while streaming"
            + (f" ({', '.join(f'{s.seconds:.1f}' for s in later)} s)" if later else "")
        ]
        if self._running:
            parts.append(f"{len(self._running)} still filtering")
        if self.failures:
            parts.append(
                f"{len(self.failures)} could not be: {next(iter(self.failures.values()))}"
            )
        return "dynamics filter: " + "; ".join(parts)

    def close(self) -> None:
        """End the library's own worker now, if it runs (terminated: at its idle priority
        its own shutdown would wait, :func:`~harmonic_gait.realtime.streaming.terminate_workers`)."""
        pool, self._own = self._own, None
        if pool is not None:
            terminate_workers(pool)
            self._running.clear()

    def __enter__(self) -> FilterShiftLibrary:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _pool(self) -> Executor:
        if self._executor is not None:
            return self._executor
        if self._own is None:
            self._own = ProcessPoolExecutor(
                max_workers=1,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_filter_worker,
            )
        return self._own


def _init_filter_worker() -> None:
    """The filtering worker: Ctrl-C is the parent's, and it runs at the lowest priority."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    lowest_priority()


@functools.cache
def _worker_robot(robot_path: str) -> Robot:
    """The robot of ``robot_path``, read once per worker, with the filter's modules."""
    import harmonic_gait.robot.ik
    import harmonic_gait.sim.dynamics_filter  # noqa: F401
    from harmonic_gait.robot.robotfile import load_robot

    return load_robot(robot_path)


def _filter_in_worker(robot_path: str, gait: Gait, radius: float, rate: float) -> FilterShifts:
    """:func:`plan_filter_shifts` on the robot of ``robot_path`` (loaded once per worker)."""
    return plan_filter_shifts(_worker_robot(robot_path), gait, radius, rate)


__all__ = [
    "SHORT_WALKS",
    "FilterShiftLibrary",
    "FilterShifts",
    "Role",
    "plan_filter_shifts",
    "role",
]
