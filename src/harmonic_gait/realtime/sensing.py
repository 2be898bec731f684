"""The robot's sensors in the streamer: freshness of sensor datagrams, and the correction
held, then decayed, when they stop (docs/method.md §10, ``docs/streaming.md`` section 6).

Two pieces, both pure (no socket, no clock of their own) so that they are tested with
hand-made times:

* :class:`SensorGate` decodes each sensor datagram (:class:`~.protocol.SensorDecoder`)
  and rejects the *stale* ones: a sequence number not newer than the last accepted one
  (``seq`` 0 after a higher one is the robot restarting its stream: accepted, counted,
  and the age measured afresh), or an **age** above ``max_age_s``. The robot's clock has an unknown offset to the
  streamer's, so the age is measured against the smallest offset seen (the sample that
  travelled fastest), allowed to creep up by ``drift`` seconds per second so that two
  clocks running at slightly different rates do not make every sample stale:

  .. math::

      o_i = r_i - s_i, \\qquad
      b_i = \\min\\bigl(o_i,\\; b_{i-1} + \\delta\\,(r_i - r_{i-1})\\bigr), \\qquad
      \\mathrm{age}_i = o_i - b_i,

  with :math:`r_i` the receive time (streamer clock), :math:`s_i` the datagram's
  ``robot_ns`` (robot clock) and :math:`\\delta` the drift allowance. On one machine
  (the simulation playing the robot) :math:`b` is the smallest one-way latency, so the
  age is the extra delay of a sample over the fastest one.

* :class:`CorrectionHold`: the stabiliser's last good joint correction :math:`c_g`, taken
  at plan time :math:`t_g`, is applied unchanged for ``hold_s`` after it, then decays
  to the open-loop plan with the time constant ``decay_s``:

  .. math::

      c(t) = c_g \\quad (t - t_g \\le T_h), \\qquad
      c(t) = c_g\\, e^{-(t - t_g - T_h)/\\tau} \\quad (t - t_g > T_h).
"""

from __future__ import annotations

import math
import socket
import time
from concurrent.futures import Future
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final, Protocol

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.control.plan import in_support_frame, planned_support
from harmonic_gait.control.sensors import SensorReading
from harmonic_gait.exceptions import ConfigError, check_seconds
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.realtime.protocol import (
    N_JOINTS,
    SENSOR_SIZE,
    Command,
    ProtocolError,
    SensorDatagram,
    SensorDecoder,
)

if TYPE_CHECKING:
    from harmonic_gait.control.stabiliser import PlanTick, Stabiliser
    from harmonic_gait.control.telemetry import StabiliserLog, StabiliserRecorder
    from harmonic_gait.realtime.compliance import TickFeedforward
    from harmonic_gait.realtime.online import OnlineFrame, OnlineGenerator
    from harmonic_gait.realtime.streaming import FrameTuple

MAX_AGE_S: Final[float] = 0.02
"""Default age limit of a sensor datagram in [s] (10 ticks at 500 Hz)."""

CLOCK_DRIFT: Final[float] = 1e-4
"""Default drift allowance between the robot's and the streamer's clocks in [s/s]
(100 ppm, several times a quartz clock's)."""

HOLD_S: Final[float] = 0.05
"""Default time the last good correction is held after the last good datagram, [s]."""

DECAY_S: Final[float] = 0.2
"""Default time constant of the decay of a held correction to the open-loop plan, [s]."""

SENSOR_RATE_HZ: Final[float] = 500.0
"""Default rate of a simulated robot's sensor datagrams in [Hz]
(:mod:`harmonic_gait.realtime.asrobot`)."""

FIRST_FRAME_TIMEOUT_S: Final[float] = 60.0
"""Default time a simulated robot waits for the first joint frame in [s]."""

IDLE_TIMEOUT_S: Final[float] = 0.5
"""Default silence after the last joint frame that ends a simulated robot's run in [s]."""

_WHERE: Final[str] = "<library call>"


@dataclass(frozen=True)
class SensorStats:
    """What a :class:`SensorGate` saw.

    Attributes:
        received: datagrams offered.
        accepted: datagrams decoded, fresh and accepted.
        malformed: rejected by the decoder (size, magic, version, flags, CRC, NaN, quaternion).
        stale: rejected as stale (sequence not newer, or older than the age limit).
        restarts: times the robot restarted its sensor stream (``seq`` 0 after a higher
            one: accepted, and the age is measured afresh from it).
        age_max_s: largest age of an accepted datagram in [s] (module docstring).
        last_error: message of the last rejected datagram ("" if none).
    """

    received: int
    accepted: int
    malformed: int
    stale: int
    restarts: int
    age_max_s: float
    last_error: str = ""

    def summary(self) -> str:
        """One ``key=value`` line (ages in [us])."""
        return (
            f"received={self.received} accepted={self.accepted} malformed={self.malformed} "
            f"stale={self.stale} restarts={self.restarts} "
            f"age_max_us={self.age_max_s * 1e6:.1f} "
            f"last_error={self.last_error!r}"
        )


class SensorGate:
    """Decodes sensor datagrams and accepts only well-formed, fresh ones (module docstring).

    Args:
        max_age_s: age limit in [s]; an older datagram is stale.
        drift: clock drift allowance in [s/s].

    Raises:
        ConfigError: ``max_age_s`` not > 0 or ``drift`` not >= 0.
    """

    def __init__(self, *, max_age_s: float = MAX_AGE_S, drift: float = CLOCK_DRIFT) -> None:
        check_seconds("max_age_s", max_age_s)
        if not (math.isfinite(drift) and drift >= 0):
            raise ConfigError(_WHERE, "drift", drift, ">= 0 s/s")
        self.max_age_ns = max_age_s * 1e9
        self.drift = drift
        self._decoder = SensorDecoder()
        self._last_seq = -1
        self._base_ns: int | None = None
        self._base_recv_ns = 0
        self._received = self._accepted = self._malformed = self._stale = self._restarts = 0
        self._age_max_ns = 0.0
        self._last_error = ""

    def offer(self, data: bytes | bytearray | memoryview, recv_ns: int) -> SensorDatagram | None:
        """The decoded sample if ``data`` is well-formed and fresh, else ``None`` (counted).

        Args:
            data: the datagram payload.
            recv_ns: when it was received, on the streamer's monotonic clock [ns].

        Returns:
            The sample (its arrays are reused by the next accepted datagram), or ``None``.
        """
        self._received += 1
        try:
            sample = self._decoder.decode(data)
        except ProtocolError as exc:
            self._malformed += 1
            self._last_error = str(exc)
            return None
        if sample.seq == 0 and self._last_seq > 0:  # the robot restarted its sensor stream
            self._restarts += 1
            self._last_seq = -1
            self._base_ns = None  # its clock may have restarted too
        offset = recv_ns - sample.robot_ns
        if self._base_ns is None:
            base = offset
        else:
            leaked = self._base_ns + round(self.drift * (recv_ns - self._base_recv_ns))
            base = min(offset, leaked)
        self._base_ns, self._base_recv_ns = base, recv_ns
        age = offset - base
        if sample.seq <= self._last_seq:
            self._reject(f"sensor seq {sample.seq} not newer than {self._last_seq}")
            return None
        if age > self.max_age_ns:
            self._reject(
                f"sensor seq {sample.seq} is {age / 1e6:.3f} ms old "
                f"(limit {self.max_age_ns / 1e6:g} ms)"
            )
            return None
        self._last_seq = sample.seq
        self._accepted += 1
        self._age_max_ns = max(self._age_max_ns, float(age))
        return sample

    def _reject(self, why: str) -> None:
        self._stale += 1
        self._last_error = why

    def stats(self) -> SensorStats:
        """The counts so far."""
        return SensorStats(
            received=self._received,
            accepted=self._accepted,
            malformed=self._malformed,
            stale=self._stale,
            restarts=self._restarts,
            age_max_s=self._age_max_ns / 1e9,
            last_error=self._last_error,
        )


class CorrectionHold:
    """The joint correction applied each tick: the last good one, held, then decayed.

    Args:
        hold_s: hold time :math:`T_h` in [s] after the last good correction.
        decay_s: decay time constant :math:`\\tau` in [s].
        n: number of joints.

    Raises:
        ConfigError: ``hold_s`` < 0 or ``decay_s`` not > 0.
    """

    def __init__(self, *, hold_s: float = HOLD_S, decay_s: float = DECAY_S, n: int = N_JOINTS):
        check_seconds("hold_s", hold_s, allow_zero=True)
        check_seconds("decay_s", decay_s)
        self.hold_s = hold_s
        self.decay_s = decay_s
        self._good = np.zeros(n)
        self._out = np.zeros(n)
        self._t_good: float | None = None

    def fresh(self, correction: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        """Take ``correction`` [rad] computed from a good reading at plan time ``t`` [s];
        returns it (a reused array)."""
        self._good[:] = correction
        self._t_good = t
        self._out[:] = correction
        return self._out

    def factor(self, t: float) -> float:
        """How much of the last good correction applies at plan time ``t`` [s] (0 before
        any): 1 within the hold time, then :math:`e^{-(t - t_g - T_h)/\\tau}`."""
        if self._t_good is None:
            return 0.0
        late = t - self._t_good - self.hold_s
        return 1.0 if late <= 0 else math.exp(-late / self.decay_s)

    def held(self, t: float) -> NDArray[np.float64]:
        """The correction at plan time ``t`` [s] without a new reading (a reused array)."""
        np.multiply(self._good, self.factor(t), out=self._out)
        return self._out


class Corrector(Protocol):
    """What the streamer's stabiliser is to the stream: one correction per tick
    (:class:`~harmonic_gait.control.stabiliser.Stabiliser` is one).

    ``update(reading, plan)`` gets the newest fresh sensor reading and the tick's plan
    (:class:`~harmonic_gait.control.stabiliser.PlanTick`) and returns the joint
    corrections in [rad], shape (12,), added to the planned joints.
    """

    def update(self, reading: SensorReading, plan: PlanTick) -> NDArray[np.float64]:
        """The joint corrections [rad], (12,), for this tick."""
        ...


class OnlinePlan:
    r"""The stabiliser's view of the plan, one streamer tick at a time (docs/method.md §16).

    The same quantities as the closed-loop simulation reads from the batch plan: the
    planned joints (the tick's IK), the planned base attitude (the IK's base) and its
    rate in the base frame (from the attitude of the tick before,
    :math:`\omega = \log(q_{k-1}^{-1} q_k) f`), and which feet are planned on the ground
    with their planned CoPs (:func:`~harmonic_gait.control.plan.planned_support`, with the
    CoM acceleration of the current module).

    Args:
        generator: the online generator; its joint solver's IK holds the planned base pose.

    Raises:
        ConfigError: the generator has no :class:`~harmonic_gait.realtime.online.JointSolver`.
    """

    def __init__(self, generator: OnlineGenerator) -> None:
        from harmonic_gait.control.stabiliser import PlanTick
        from harmonic_gait.realtime.online import JointSolver

        if not isinstance(generator.solver, JointSolver):
            raise ConfigError(
                _WHERE, "generator", "without joints", "a generator with a JointSolver"
            )
        self.generator = generator
        self.solver = generator.solver
        self.rate = generator.rate
        robot = self.solver.robot
        self._base = robot.base_qpos_adr
        self.gravity = float(np.linalg.norm(robot.model.opt.gravity))
        self.tick = PlanTick.empty(len(robot.joint_names))
        self._previous: NDArray[np.float64] | None = None
        self._com = np.zeros((1, 2))
        self._acc = np.zeros((1, 2))
        self._support = np.zeros((1, 6))
        self._lift = np.zeros(1)
        self._side = np.zeros(1, dtype=np.int64)
        self._swing = np.zeros((1, 2))

    def fill(self, frame: OnlineFrame) -> PlanTick:
        """The plan of ``frame``, just produced by the generator; a reused :class:`PlanTick`."""
        module = self.generator.module
        tick = self.tick
        tick.t = frame.t
        assert frame.joints is not None  # the generator has a joint solver
        tick.joints[:] = frame.joints
        q = self.solver.ik.qpos[self._base + 3 : self._base + 7]
        if self._previous is None:
            tick.base_angular_velocity[:] = 0.0
            self._previous = np.array(q, dtype=float)
        else:
            _rate_between(self._previous, q, self.rate, tick.base_angular_velocity)
            self._previous[:] = q
        tick.base_quaternion[:] = q
        if module is None:
            tick.contact[:] = True
            tick.cop[:] = 0.0
            tick.swing_offset[:] = 0.0
            return tick
        self._com[0] = frame.pose[INDEX["com_x"]], frame.pose[INDEX["com_y"]]
        self._acc[0] = self.generator.com_acceleration()
        self._support[0] = frame.support
        self._lift[0] = frame.pose[INDEX["swing_z"]] - frame.support[2]
        self._side[0] = frame.swing_side
        contact, cop = planned_support(
            self._com,
            self._acc,
            self.generator.gait.gait.com_height,
            self.gravity,
            self._support,
            self._lift,
            self._side,
        )
        tick.contact[:] = contact[0]
        tick.cop[:] = cop[0]
        self._swing[0] = frame.pose[INDEX["swing_x"]], frame.pose[INDEX["swing_y"]]
        tick.swing_offset[:2] = in_support_frame(self._support, self._swing)[0]
        tick.swing_offset[2] = self._lift[0]
        return tick


def _rate_between(
    q0: NDArray[np.float64], q1: NDArray[np.float64], rate: float, out: NDArray[np.float64]
) -> None:
    """Angular velocity in the body frame [rad/s] that turns attitude ``q0`` into ``q1``
    (w, x, y, z) in ``1 / rate`` seconds: the rotation vector of :math:`q_0^{-1} q_1`."""
    aw, ax, ay, az = q0
    bw, bx, by, bz = q1
    w = aw * bw + ax * bx + ay * by + az * bz
    x = aw * bx - ax * bw - ay * bz + az * by
    y = aw * by + ax * bz - ay * bw - az * bx
    z = aw * bz - ax * by + ay * bx - az * bw
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(norm, w) / norm * rate if norm > 0.0 else 2.0 * rate
    out[0], out[1], out[2] = scale * x, scale * y, scale * z


@dataclass(frozen=True)
class StabilisedStats:
    """What the stabilised source did, tick by tick.

    Attributes:
        ticks: frames produced.
        corrected: ticks with a correction from a fresh sensor sample.
        held: ticks with the last good correction held unchanged.
        decayed: ticks with the held correction decaying (factor < 1).
        open_loop: ticks with no correction at all (before the first sample, or once the
            decay has run out below 1e-6).
        sensors: the sensor datagrams' counts (:class:`SensorStats`).
    """

    ticks: int
    corrected: int
    held: int
    decayed: int
    open_loop: int
    sensors: SensorStats

    def summary(self) -> str:
        """One ``key=value`` line: the tick counts, then the sensor counts."""
        return (
            f"ticks={self.ticks} corrected={self.corrected} held={self.held} "
            f"decayed={self.decayed} open_loop={self.open_loop} {self.sensors.summary()}"
        )


OPEN_LOOP_FACTOR: Final[float] = 1e-6
"""A decayed correction below this fraction of the last good one counts as open loop."""


class StabilisedSource:
    """A :class:`~harmonic_gait.realtime.streaming.FrameSource` that corrects the planned
    joints with a stabiliser fed by the robot's sensor datagrams.

    Each tick (:meth:`next_frame`, called by the streamer ahead of the tick's deadline):

    1. every sensor datagram waiting on the sensor socket goes through the
       :class:`SensorGate`; the newest accepted one is the tick's reading;
    2. the generator's next planned frame (with its IK joints) is taken;
    3. with a reading, ``corrector.update(reading, plan)`` (the tick's plan,
       :class:`OnlinePlan`) gives the correction
       (:meth:`CorrectionHold.fresh`); without one, the last good correction is held for
       ``hold_s`` and then decays to zero with the time constant ``decay_s``
       (:meth:`CorrectionHold.held`), on the plan's clock;
    4. the frame goes out with the planned pose and the joints ``planned + correction``.

    Args:
        generator: the online generator, with a joint solver (``--joints``).
        corrector: the stabiliser.
        listen: ``(host, port)`` the sensor socket binds to (port 0: any free one).
        max_age_s, drift: the :class:`SensorGate`'s limits.
        hold_s, decay_s: the :class:`CorrectionHold`'s times.
        feedforward: the compliance feedforward of the generator's ticks
            (:class:`~harmonic_gait.realtime.compliance.TickFeedforward`, docs/streaming.md
            §6.4): its offset is added to the joints, and its planned CoPs replace the
            cart-table ones of the plan the stabiliser reads.
        recorder: record the stabiliser's terms at every tick it runs (a fresh sample)
            (:class:`~harmonic_gait.control.telemetry.StabiliserRecorder`, docs/method.md
            §16.10; :meth:`stabiliser_log`); ``corrector`` must then be a
            :class:`~harmonic_gait.control.stabiliser.Stabiliser`.

    Raises:
        ConfigError: a bad option, a generator without joints, or a sensor port that
            cannot be bound.
    """

    def __init__(
        self,
        generator: OnlineGenerator,
        corrector: Corrector,
        *,
        listen: tuple[str, int],
        max_age_s: float = MAX_AGE_S,
        drift: float = CLOCK_DRIFT,
        hold_s: float = HOLD_S,
        decay_s: float = DECAY_S,
        feedforward: TickFeedforward | None = None,
        recorder: StabiliserRecorder | None = None,
    ) -> None:
        from harmonic_gait.control.stabiliser import Stabiliser
        from harmonic_gait.realtime.streaming import bind_udp, check_port, resolve_host

        self._logging: tuple[StabiliserRecorder, Stabiliser] | None = None
        if recorder is not None:
            if not isinstance(corrector, Stabiliser):
                raise ConfigError(
                    _WHERE, "recorder", type(corrector).__name__, "a Stabiliser as the corrector"
                )
            self._logging = (recorder, corrector)

        check_port(listen[1], field="sensor_port", allow_zero=True)
        address = resolve_host(listen[0], field="sensor_host")
        self.generator = generator
        self.corrector = corrector
        self.gate = SensorGate(max_age_s=max_age_s, drift=drift)
        self.hold = CorrectionHold(hold_s=hold_s, decay_s=decay_s)
        self.plan = OnlinePlan(generator)
        self.feedforward = feedforward
        self._joints = np.zeros(N_JOINTS)
        self._buf = bytearray(SENSOR_SIZE + 1)
        self._view = memoryview(self._buf)
        self._ticks = self._corrected = self._held = self._decayed = self._open = 0
        self._sock: socket.socket | None = bind_udp(address, listen[1], field="sensor_port")

    @property
    def address(self) -> tuple[str, int]:
        """``(address, port)`` the sensor socket is bound to."""
        if self._sock is None:
            raise ConfigError(_WHERE, "sensor socket", "closed", "an open StabilisedSource")
        return self._sock.getsockname()

    def fileno(self) -> int:
        """The sensor socket's file descriptor, so that :func:`select.select` can wait for
        a sensor datagram (e.g. before the stream starts)."""
        if self._sock is None:
            raise ConfigError(_WHERE, "sensor socket", "closed", "an open StabilisedSource")
        return self._sock.fileno()

    def close(self) -> None:
        """Close the sensor socket (idempotent); the generator is the caller's."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> StabilisedSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _newest_reading(self) -> SensorDatagram | None:
        """The newest fresh sample among the datagrams waiting (each one counted)."""
        sock, newest = self._sock, None
        if sock is None:
            return None
        while True:
            try:
                n = sock.recv_into(self._view)
            except (BlockingIOError, InterruptedError):
                return newest
            except OSError:
                return newest
            sample = self.gate.offer(self._view[:n], time.monotonic_ns())
            if sample is not None:
                newest = sample
        return newest

    def next_frame(self) -> FrameTuple:
        """One tick: the planned frame with corrected joints (class docstring)."""
        reading = self._newest_reading()
        frame = self.generator.tick()
        assert frame.joints is not None  # checked in __init__: the generator has a solver
        self._ticks += 1
        plan = self.plan.fill(frame)
        compliance = self.feedforward
        if compliance is not None:  # the CoPs the compensated drives stand on (§16.9)
            compliance.update()
            plan.cop[:] = compliance.cop
        if reading is not None:
            correction = self.hold.fresh(self.corrector.update(reading.reading, plan), frame.t)
            self._corrected += 1
            if self._logging is not None:
                recorder, stabiliser = self._logging
                recorder.record(frame.t, stabiliser, reading.reading)
        else:
            factor = self.hold.factor(frame.t)
            correction = self.hold.held(frame.t)
            if factor >= 1.0:
                self._held += 1
            elif factor >= OPEN_LOOP_FACTOR:
                self._decayed += 1
            else:
                self._open += 1
        np.add(frame.joints, correction, out=self._joints)
        if compliance is not None:
            self._joints += compliance.offset
        return frame.t, frame.module, frame.swing_side, frame.pose, self._joints

    def command(self, cmd: Command) -> str | Future[str] | None:
        """Commands go to the generator."""
        return self.generator.command(cmd)

    @property
    def finished(self) -> bool:
        """The generator's walk has ended."""
        return self.generator.finished

    def stabiliser_log(self) -> StabiliserLog | None:
        """The stabiliser's terms at the ticks it ran so far (docs/method.md §16.10), or
        ``None`` without a recorder."""
        return None if self._logging is None else self._logging[0].log()

    def stats(self) -> StabilisedStats:
        """The tick and sensor counts so far."""
        return StabilisedStats(
            ticks=self._ticks,
            corrected=self._corrected,
            held=self._held,
            decayed=self._decayed,
            open_loop=self._open,
            sensors=self.gate.stats(),
        )
