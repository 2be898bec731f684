"""The simulation playing the robot in real time over UDP (docs/method.md §10).

``hgait simulate --as-robot HOST:PORT`` tests the whole deployment path without
hardware: the streamer (``hgait stream --joints``, with or without its stabiliser)
sends joint frames to ``HOST:PORT`` as it would to a robot controller; this module
receives them, steps the detailed model of :mod:`harmonic_gait.sim.simulation` (the
same :class:`~harmonic_gait.sim.simulation.Simulator` scene, drives and sensors as the
batch simulation) against the wall clock, and sends the robot's sensor datagrams back
(``docs/streaming.md`` section 6).

Pacing. The first frame received starts the clock: simulation step :math:`k` (time
step :math:`\\Delta t` of the robot file's ``[simulation]`` table) is computed at the
absolute wall-clock deadline :math:`w_0 + k\\,\\Delta t`, never earlier. Between
deadlines the loop waits in ``select()`` on the frame socket and takes every frame that
arrives; the newest frame's joints are the drive command (zero-order hold, through the
drives' slew limit, :func:`~harmonic_gait.sim.drives.slew_step`) from the next step on.
A step computed late is counted (``late_steps``) and the loop catches up without
skipping a step, so simulated time never drifts from wall-clock time. Every
``round(1 / (sensor_rate * dt))`` steps a sensor datagram goes out, stamped with the
step's deadline on the monotonic clock: the six-axis sensors of the feet, the base
attitude and its angular rate in the base frame (the IMU), and the leg joint angles.

The run ends when no frame came for ``idle_timeout`` seconds, or when the planned walk's
duration has been simulated from its first walking frame (module 0). It is then
measured exactly as a batch run (:meth:`~harmonic_gait.sim.simulation.Simulator.measure_recording`):
the same summary, criteria and figures as ``hgait simulate``. The walk time of the
series is the stream's frame time minus that of its first walking frame, so the planned
walk (the same gait flags as the stream's) gives the modules and single-support windows
of the criteria.
"""

from __future__ import annotations

import json
import math
import os
import select
import socket
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Final

import mujoco
import numpy as np
from numpy.typing import NDArray

from harmonic_gait.control.sensors import SensorModel, SensorReading
from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.io import write_text_atomic
from harmonic_gait.realtime.protocol import (
    MAX_DATAGRAM,
    NO_FRAME,
    ProtocolError,
    SensorDatagram,
    SensorEncoder,
    decode_frame,
)
from harmonic_gait.realtime.sensing import FIRST_FRAME_TIMEOUT_S, IDLE_TIMEOUT_S, SENSOR_RATE_HZ
from harmonic_gait.realtime.streaming import (
    bind_udp,
    check_port,
    check_seconds,
    enter_realtime,
    frozen_heap,
    resolve_host,
)
from harmonic_gait.sim.drives import slew_step
from harmonic_gait.sim.perturbations import push_force
from harmonic_gait.sim.simulation import (
    PlannedWalk,
    Recording,
    SimOptions,
    SimulationResult,
    Simulator,
    plan_trajectory,
)

if TYPE_CHECKING:
    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.gait.walk import Walk
    from harmonic_gait.robot.ik import JointTrajectory

REALTIME_PRIORITY: Final[int] = 10
"""``SCHED_FIFO`` priority of the loop with ``realtime`` (the streamer's default)."""

_ROWS: Final[int] = 1000
"""Steps per block of the recording (blocks are joined at the end)."""

_WHERE: Final[str] = "<library call>"


def check_sensor_rate(rate: float, timestep: float) -> None:
    """Raise a :class:`ConfigError` unless ``rate`` [Hz] is a sensor rate a simulation of
    time step ``timestep`` [s] can send: at most one datagram per step."""
    if not (math.isfinite(rate) and 0 < rate <= 1.0 / timestep):
        raise ConfigError(
            _WHERE, "sensor_rate", rate, f"in (0, {1.0 / timestep:g}] Hz (one per time step)"
        )


class NoFramesError(HarmonicGaitError):
    """No joint frame came within the first-frame timeout."""


@dataclass(frozen=True)
class RobotPlayStats:
    """What the simulated robot saw and did.

    Attributes:
        frames_received: datagrams received on the frame socket.
        frames_applied: frames whose joints became the drive command.
        frames_bad: datagrams rejected (decoder, or a frame without joints).
        frames_old: frames older (by ``seq``) than one applied before, ignored.
        sensors_sent: sensor datagrams sent.
        send_errors: sensor datagrams that could not be sent (nobody listening).
        steps: simulation steps computed.
        late_steps: steps computed more than one time step after their deadline.
        lateness_max_s: largest lateness of a step in [s].
        walk_start_s: frame time of the first walking frame (module 0) in [s], ``None``
            when none came.
        last_error: message of the last rejected datagram ("" if none).
    """

    frames_received: int
    frames_applied: int
    frames_bad: int
    frames_old: int
    sensors_sent: int
    send_errors: int
    steps: int
    late_steps: int
    lateness_max_s: float
    walk_start_s: float | None
    last_error: str = ""

    def save(self, path: str | Path) -> Path:
        """Write the statistics as JSON (``as_robot.json`` of ``hgait simulate
        --as-robot``), whole or not at all."""
        return write_text_atomic(path, json.dumps(asdict(self), indent=2))

    def summary(self) -> str:
        """One ``key=value`` line (durations in [us])."""
        start = "None" if self.walk_start_s is None else f"{self.walk_start_s:.3f}"
        return (
            f"frames_received={self.frames_received} frames_applied={self.frames_applied} "
            f"frames_bad={self.frames_bad} frames_old={self.frames_old} "
            f"sensors_sent={self.sensors_sent} send_errors={self.send_errors} "
            f"steps={self.steps} late_steps={self.late_steps} "
            f"lateness_max_us={self.lateness_max_s * 1e6:.1f} walk_start_s={start} "
            f"last_error={self.last_error!r}"
        )


@dataclass
class _Blocks:
    """The recording, block by block (no reallocation while running)."""

    widths: tuple[int, int, int]
    filled: int = _ROWS
    blocks: list[tuple[NDArray[np.float64], ...]] = field(default_factory=list)

    def row(self) -> tuple[NDArray[np.float64], ...]:
        """The next rows to fill: (state, sensordata, ctrl) views."""
        if self.filled == _ROWS:
            self.blocks.append(tuple(np.empty((_ROWS, w)) for w in self.widths))
            self.filled = 0
        i = self.filled
        self.filled += 1
        return tuple(b[i] for b in self.blocks[-1])

    def joined(self) -> tuple[NDArray[np.float64], ...]:
        if not self.blocks:
            return tuple(np.empty((0, w)) for w in self.widths)
        last = [b[: self.filled] for b in self.blocks[-1]]
        parts = [*self.blocks[:-1], tuple(last)]
        return tuple(np.concatenate([p[j] for p in parts]) for j in range(len(self.widths)))


class SimulatedRobot:
    """The detailed model as a robot on the network; a context manager owning its sockets.

    Args:
        simulator: the compiled scene (its ``data`` is stepped).
        trajectory: the planned joint trajectory: its first frame is the pose the robot
            stands in (settled on its pads) before the first frame arrives.
        listen: ``(host, port)`` the frame socket binds to (port 0: any free one).
        sensors_to: ``(host, port)`` sensor datagrams go to.
        sensor_rate: sensor datagrams per second [Hz], at most one per time step.
        first_frame_timeout: how long :meth:`run` waits for the first frame [s].
        idle_timeout: silence after the last frame that ends the run [s].
        duration: planned walk duration [s]: the run ends once this much walk time
            (from the first walking frame) is simulated; ``None``: only the idle
            timeout ends it.
        options: the sensor model's noise, latency (in sensor datagrams) and seed
            (``sensor_noise``, ``sensor_latency``, ``sensor_seed``); the rest is for
            the measurement.
        realtime: run the real-time loop under ``SCHED_FIFO`` (best effort, as
            :class:`~harmonic_gait.realtime.streaming.Streamer`'s ``realtime``).

    Raises:
        ConfigError: a bad option, or the frame socket cannot be bound.
    """

    def __init__(
        self,
        simulator: Simulator,
        trajectory: JointTrajectory,
        *,
        listen: tuple[str, int],
        sensors_to: tuple[str, int],
        sensor_rate: float = SENSOR_RATE_HZ,
        first_frame_timeout: float = FIRST_FRAME_TIMEOUT_S,
        idle_timeout: float = IDLE_TIMEOUT_S,
        duration: float | None = None,
        options: SimOptions | None = None,
        realtime: bool = False,
    ) -> None:
        dt = simulator.config.timestep
        check_sensor_rate(sensor_rate, dt)
        check_seconds("first_frame_timeout", first_frame_timeout)
        check_seconds("idle_timeout", idle_timeout)
        check_seconds("duration", duration)
        check_port(listen[1], field="listen", allow_zero=True)
        check_port(sensors_to[1], field="sensors_to", allow_zero=False)
        self.simulator = simulator
        self.trajectory = trajectory
        self.sensor_every = max(1, round(1.0 / (sensor_rate * dt)))
        self.first_frame_timeout = first_frame_timeout
        self.idle_timeout = idle_timeout
        self.duration = duration
        self.options = options or SimOptions()
        self.realtime = realtime
        self.realtime_active = False
        """Whether the last :meth:`run` ran under ``SCHED_FIFO``."""
        listen_address = resolve_host(listen[0], field="listen")
        sensors_address = resolve_host(sensors_to[0], field="sensors_to")
        self._frames: socket.socket | None = bind_udp(listen_address, listen[1], field="listen")
        self._sensors: socket.socket | None = None
        try:
            self._sensors = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sensors.connect((sensors_address, sensors_to[1]))
            self._sensors.setblocking(False)
        except BaseException:
            self.close()
            raise
        self._buf = bytearray(MAX_DATAGRAM + 1)
        self._view = memoryview(self._buf)

    @property
    def address(self) -> tuple[str, int]:
        """``(address, port)`` the frame socket is bound to."""
        if self._frames is None:
            raise HarmonicGaitError("SimulatedRobot is closed")
        return self._frames.getsockname()

    def close(self) -> None:
        """Close both sockets (idempotent)."""
        for sock in (self._frames, self._sensors):
            if sock is not None:
                sock.close()
        self._frames = self._sensors = None

    def __enter__(self) -> SimulatedRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def run(
        self, *, progress: Callable[[float, float], None] | None = None
    ) -> tuple[Recording, RobotPlayStats]:
        """Stand, wait for the first frame, then play the robot until the run ends.

        Args:
            progress: called about twice a second with ``(walk time, duration)`` [s].

        Returns:
            The recording (its clock column is walk time: frame time minus the first
            walking frame's) and the statistics.

        Raises:
            NoFramesError: no frame within ``first_frame_timeout``.
        """
        if self._frames is None or self._sensors is None:
            raise HarmonicGaitError("SimulatedRobot.run() after close(): create a new one")
        loop = _PlayLoop(self, self._frames, self._sensors, self._view)
        previous = (
            enter_realtime(REALTIME_PRIORITY, "playing the robot") if self.realtime else None
        )
        self.realtime_active = previous is not None
        try:
            with frozen_heap():
                return loop.run(progress)
        finally:
            if previous is not None:
                os.sched_setscheduler(0, *previous)


class _PlayLoop:
    """One run of :class:`SimulatedRobot` (its state and counters)."""

    def __init__(
        self,
        robot: SimulatedRobot,
        frames: socket.socket,
        sensors: socket.socket,
        view: memoryview,
    ) -> None:
        self.robot = robot
        self.frames, self.sensors, self.view = frames, sensors, view
        sim = robot.simulator
        self.sim = sim
        self.n_legs = len(sim.robot.joint_names)
        trajectory = robot.trajectory
        self.target = np.array(trajectory.joints[0], dtype=float)
        self.received = self.applied = self.bad = self.old = 0
        self.sent = self.send_errors = 0
        self.late = 0
        self.lateness_max = 0
        self.last_error = ""
        self.last_seq = -1
        self.walk_start: float | None = None
        self.last_frame_ns = 0
        self.frame_t = 0.0
        self.encoder = SensorEncoder()
        self.sample = SensorDatagram.empty()
        self.true_reading = SensorReading.empty(self.n_legs)
        self.sensor_model = SensorModel(
            self.n_legs,
            noise=robot.options.sensor_noise,
            latency=robot.options.sensor_latency,
            seed=robot.options.sensor_seed,
        )

    # -- frames --

    def _drain(self, now: int) -> None:
        """Take every frame waiting on the socket; the newest becomes the target."""
        while True:
            try:
                n = self.frames.recv_into(self.view)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # an ICMP error from an earlier send: nothing to read
                return
            self.received += 1
            try:
                frame = decode_frame(self.view[:n])
                if frame.joints is None:
                    raise ProtocolError(f"frame seq {frame.seq} has no joints (stream --joints)")
            except ProtocolError as exc:
                self.bad += 1
                self.last_error = str(exc)
                continue
            if frame.seq <= self.last_seq:
                self.old += 1
                continue
            self.last_seq = frame.seq
            self.applied += 1
            self.last_frame_ns = now
            self.target[:] = frame.joints
            if self.walk_start is None and frame.module >= 0:
                self.walk_start = frame.t
            self.frame_t = frame.t

    def _wait_first_frame(self) -> None:
        deadline = time.monotonic_ns() + int(self.robot.first_frame_timeout * 1e9)
        while self.applied == 0:
            now = time.monotonic_ns()
            if now >= deadline:
                host, port = self.frames.getsockname()
                raise NoFramesError(
                    f"no joint frame on {host}:{port} within {self.robot.first_frame_timeout:g} s "
                    f"(start 'hgait stream --joints --to {host}:{port}')"
                )
            readable, _, _ = select.select((self.frames,), (), (), (deadline - now) / 1e9)
            if readable:
                self._drain(time.monotonic_ns())

    # -- sensors --

    def _send_sensors(self, sd: NDArray[np.float64], robot_ns: int) -> None:
        """Send what the robot's sensors read in the sensor row ``sd`` (through the
        simulation's sensor model: its noise and latency), stamped ``robot_ns``."""
        self.sim.sensor_reading(self.true_reading, sd)
        s = self.sample
        s.reading.copy_from(self.sensor_model.apply(self.true_reading))
        s.robot_ns = robot_ns
        s.frame_seq = self.last_seq if self.last_seq >= 0 else NO_FRAME
        try:
            self.sensors.send(self.encoder.encode(s))
        except OSError:
            self.send_errors += 1
        self.sent += 1
        s.seq += 1

    # -- the loop --

    def run(
        self, progress: Callable[[float, float], None] | None
    ) -> tuple[Recording, RobotPlayStats]:
        sim, robot = self.sim, self.robot
        model, data = sim.model, sim.data
        spec = sim.state_spec
        dt = sim.config.timestep
        du = sim.config.drive.velocity_limit * dt
        ctrl = sim.command(self.target)
        state0, warm = sim.settled_state(robot.trajectory, ctrl)
        mujoco.mj_setState(model, data, state0, spec)
        if warm is not None:
            data.qacc_warmstart[:] = warm
        data.ctrl[:] = ctrl
        command = self.target.copy()  # the slew-limited leg command
        blocks = _Blocks((sim.state_size, model.nsensordata, model.nu))
        dt_ns = dt * 1e9
        idle_ns = int(robot.idle_timeout * 1e9)
        hits = 0
        pushes = robot.options.perturbations.pushes
        push_row = data.xfrc_applied[sim.robot.base_body_id]

        self._wait_first_frame()
        wall0 = time.perf_counter()
        anchor = time.monotonic_ns()
        data.time = self.frame_t
        state0 = np.empty(sim.state_size)
        mujoco.mj_getState(model, data, state0, spec)
        next_progress = 0.0
        k = 0
        while True:
            deadline = anchor + round(k * dt_ns)
            now = time.monotonic_ns()
            if now < deadline:
                readable, _, _ = select.select((self.frames,), (), (), (deadline - now) / 1e9)
                if readable:
                    self._drain(time.monotonic_ns())
                continue
            self._drain(now)
            if now - self.last_frame_ns > idle_ns:
                break
            walk_t = data.time - (self.walk_start if self.walk_start is not None else math.inf)
            if robot.duration is not None and walk_t > robot.duration:
                break
            late = now - deadline
            if late > dt_ns:
                self.late += 1
            self.lateness_max = max(self.lateness_max, late)
            hits += slew_step(command, self.target, du)
            data.ctrl[: self.n_legs] = command
            if pushes:  # on the walk's clock, as in the batch simulation (§17)
                push_row[0], push_row[1] = push_force(pushes, walk_t, dt)
            mujoco.mj_step(model, data)
            st, sd, u = blocks.row()
            mujoco.mj_getState(model, data, st, spec)
            sd[:] = data.sensordata
            u[:] = data.ctrl
            if k % robot.sensor_every == 0:
                self._send_sensors(sd, deadline)
            k += 1
            if progress is not None and robot.duration is not None and walk_t >= next_progress:
                next_progress = walk_t + 0.5
                progress(max(walk_t, 0.0), robot.duration)
        wall = time.perf_counter() - wall0
        states, sensordata, controls = blocks.joined()
        start = self.walk_start if self.walk_start is not None else self.frame_t
        sensordata[:, sim.sensor_columns("hg_clock")] -= start
        state0[sim.time_slice] -= start
        states[:, sim.time_slice] -= start
        recording = Recording(
            state0=state0,
            states=states,
            sensordata=sensordata,
            ctrl=controls,
            wall_time=wall,
            velocity_limit_hits=hits,
        )
        return recording, self._stats(k)

    def _stats(self, steps: int) -> RobotPlayStats:
        return RobotPlayStats(
            frames_received=self.received,
            frames_applied=self.applied,
            frames_bad=self.bad,
            frames_old=self.old,
            sensors_sent=self.sent,
            send_errors=self.send_errors,
            steps=steps,
            late_steps=self.late,
            lateness_max_s=self.lateness_max / 1e9,
            walk_start_s=self.walk_start,
            last_error=self.last_error,
        )


@dataclass(frozen=True)
class RobotPlay:
    """Outcome of :func:`play_robot`.

    Attributes:
        result: the run measured as a batch simulation is (summary, criteria, series).
        stats: what the simulated robot received and sent.
        planned: the planned walk and its IK (the plan of the criteria).
    """

    result: SimulationResult
    stats: RobotPlayStats
    planned: PlannedWalk


def play_robot(
    gait_or_walk: Gait | Walk,
    simulator: Simulator,
    *,
    listen: tuple[str, int],
    sensors_to: tuple[str, int],
    sensor_rate: float = SENSOR_RATE_HZ,
    first_frame_timeout: float = FIRST_FRAME_TIMEOUT_S,
    idle_timeout: float = IDLE_TIMEOUT_S,
    options: SimOptions | None = None,
    ready: Callable[[tuple[str, int]], None] | None = None,
    realtime: bool = False,
) -> RobotPlay:
    """Play the robot for a streamer: ``hgait simulate --as-robot HOST:PORT`` (module
    docstring).

    Args:
        gait_or_walk: the walk the streamer streams (the same gait flags): its first
            frame is the standing pose, its plan the windows of the criteria.
        simulator: the compiled scene.
        listen: ``(host, port)`` joint frames are received on.
        sensors_to: ``(host, port)`` sensor datagrams are sent to (the streamer's
            ``--sensor-port``).
        sensor_rate: sensor datagrams per second [Hz].
        first_frame_timeout: how long to wait for the first frame [s].
        idle_timeout: silence that ends the run [s].
        options: measurement options (as :func:`~harmonic_gait.sim.simulation.simulate_walk`).
        ready: called with the bound frame address once the robot stands and listens.
        realtime: run the real-time loop under ``SCHED_FIFO`` (best effort).

    Raises:
        NoFramesError: no frame came.
        ConfigError: a bad option or address.
        UnreachablePoseError: IK cannot reach a planned frame.
    """
    opts = options or SimOptions()
    check_sensor_rate(sensor_rate, simulator.config.timestep)  # before the IK
    planned = plan_trajectory(gait_or_walk, simulator.robot, rate=opts.rate)
    duration = float(planned.trajectory.t[-1] - planned.trajectory.t[0])
    with SimulatedRobot(
        simulator,
        planned.trajectory,
        listen=listen,
        sensors_to=sensors_to,
        sensor_rate=sensor_rate,
        first_frame_timeout=first_frame_timeout,
        idle_timeout=idle_timeout,
        duration=duration,
        options=opts,
        realtime=realtime,
    ) as robot:
        if ready is not None:
            ready(robot.address)
        recording, stats = robot.run(progress=opts.progress)
    result = simulator.measure_recording(
        recording,
        trajectory=planned.trajectory,
        frames=planned.frames,
        walk=planned.walk,
        options=opts,
        gait_name=planned.walk.gait.gait.name,
        ik_seconds=planned.ik_seconds,
    )
    return RobotPlay(result, stats, planned)
