"""Real-time frame streaming over UDP: pacing, commands, and the reference listener.

docs/method.md §10: frames are produced at a fixed rate, online, while the robot
walks, and the parameters of the next step can change during the walk. This
module is the transport for that:

* :class:`Streamer` (and the one-call :func:`stream`) pulls one frame per tick
  from a :class:`FrameSource`, sends it as one UDP datagram (format in
  :mod:`harmonic_gait.realtime.protocol`), paced on the monotonic clock against absolute
  deadlines ``t0 + k / rate``, and serves text commands on a second UDP socket;
* :class:`Listener` (and :func:`listen`) receives and decodes the datagrams and
  measures loss, reordering, rate, latency and jitter: it is the reference
  decoder for robot-side code.

Pacing (see ``docs/streaming.md`` for the full definition). Tick ``k`` has the
deadline :math:`d_k = t_0 + k / f` on ``time.monotonic_ns()``. Its frame is
computed and encoded *before* :math:`d_k`; the streamer then waits in
``select()`` on the command socket (so commands are served in the idle time)
until ``spin_s`` before :math:`d_k`, busy-waits to :math:`d_k`, stamps the send
time and sends. Deadlines never move, so the long-run rate is exact; a late
tick is sent at once and the following ticks keep their own deadlines (the
stream catches up, no frame is skipped).

Jitter of tick ``k`` is its lateness :math:`s_k - d_k \\ge 0` (:math:`s_k` the
send time stamped into the datagram). A tick is a *deadline miss* when its
lateness exceeds ``miss_fraction`` (default 0.5) times the period.
"""

from __future__ import annotations

import contextlib
import enum
import gc
import math
import os
import select
import socket
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, fields
from typing import Any, Final, Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError, check_seconds
from harmonic_gait.realtime.protocol import (
    MAX_DATAGRAM,
    Command,
    CommandError,
    DecodedFrame,
    FrameEncoder,
    ProtocolError,
    decode_frame,
    parse_command,
)

__all__ = [
    "Command",
    "FrameSource",
    "FrameTuple",
    "ListenStats",
    "Listener",
    "NoReplyError",
    "NsHistogram",
    "RealtimeUnavailableWarning",
    "StopReason",
    "StreamStats",
    "Streamer",
    "bind_udp",
    "check_port",
    "check_rate",
    "check_seconds",
    "enter_realtime",
    "frozen_heap",
    "frozen_loops",
    "listen",
    "resolve_host",
    "send_command",
    "stream",
]

MAX_RATE_HZ: Final[float] = 10_000.0
"""Highest frame rate accepted, in [Hz]."""

MAX_COMMAND_DATAGRAM: Final[int] = 4096
"""Longest command datagram accepted, in [bytes]; it may hold several lines."""

REORDER_WINDOW: Final[int] = 4096
"""How far back (in sequence numbers) the listener still recognises a late datagram."""

_WHERE: Final[str] = "<library call>"


class RealtimeUnavailableWarning(UserWarning):
    """``realtime=True`` was asked for but ``SCHED_FIFO`` was refused; the stream runs
    at normal priority."""


# -- the frame source -------------------------------------------------------------------

FrameTuple = tuple[float, int, int, NDArray[np.float64], NDArray[np.float64] | None]
"""``(t [s], module, swing_side, pose (11,), joints (12,) [rad] or None)``."""


@runtime_checkable
class FrameSource(Protocol):
    """What the streamer pulls frames from (the online gait generator, or a replay).

    ``next_frame`` is called once per tick, ahead of the tick's deadline; it should
    take well under one period. ``command`` applies or queues a parsed command
    (``speed``, ``step_length``, ``lift_height``, ``turn``, ``body_tilt``,
    ``com_shift``, ``start``, ``stop``); it refuses a command by raising a
    :class:`~harmonic_gait.exceptions.HarmonicGaitError` subclass whose message is
    sent back to the client. A command that needs a long check returns a
    :class:`~concurrent.futures.Future` instead: the streamer keeps ticking and sends
    the reply when the future is done (its result is the acknowledgement, its
    exception the refusal). A command received while tick ``k`` waits for its
    deadline can affect frames from ``k + 1`` on (frame ``k`` is already encoded).
    """

    def next_frame(self) -> FrameTuple:
        """Return ``(t [s], module, swing_side, pose (11,), joints (12,) [rad] or None)``."""
        ...

    def command(self, cmd: Command) -> str | Future[str] | None:
        """Apply or queue ``cmd``; raise a HarmonicGaitError subclass to refuse it.

        May return a short acknowledgement, appended to the ``ok`` reply, or a future
        of it (the verdict comes later; it must never block).
        """
        ...

    @property
    def finished(self) -> bool:
        """``True`` once the source has no more frames."""
        ...


# -- statistics -------------------------------------------------------------------------


class NsHistogram:
    """Fixed-memory histogram of non-negative durations in [ns], for percentiles.

    Bins are ``resolution_ns`` wide up to ``range_ns``; larger values fall in a
    last overflow bin. :meth:`add` is O(1) and allocation-free, so it can run on
    every tick; :meth:`percentile` is O(bins). Count, sum, min and max are exact.

    Args:
        resolution_ns: bin width in [ns].
        range_ns: upper end of the regular bins in [ns].
    """

    def __init__(self, resolution_ns: int = 1_000, range_ns: int = 20_000_000) -> None:
        self.resolution_ns = int(resolution_ns)
        self._last = int(range_ns) // self.resolution_ns
        self._bins = np.zeros(self._last + 1, dtype=np.int64)
        self.count = 0
        self.sum_ns = 0
        self.min_ns = 0
        self.max_ns = 0

    def add(self, value_ns: int) -> None:
        """Add one value in [ns]; negative values count in the first bin (min stays exact)."""
        i = value_ns // self.resolution_ns
        if i < 0:
            i = 0
        elif i > self._last:
            i = self._last
        self._bins[i] += 1
        if self.count == 0:
            self.min_ns = self.max_ns = value_ns
        elif value_ns > self.max_ns:
            self.max_ns = value_ns
        elif value_ns < self.min_ns:
            self.min_ns = value_ns
        self.count += 1
        self.sum_ns += value_ns

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile in [ns] (inverted-CDF definition), 0 when empty.

        Accurate to half a bin; clamped to the exact [min, max]. A percentile in
        the overflow bin is reported as the maximum.
        """
        if self.count == 0:
            return 0.0
        target = max(1, math.ceil(q / 100.0 * self.count))
        idx = int(np.searchsorted(np.cumsum(self._bins), target))
        if idx >= self._last:
            return float(self.max_ns)
        value = (idx + 0.5) * self.resolution_ns
        return float(min(max(value, self.min_ns), self.max_ns))

    @property
    def mean_ns(self) -> float:
        """Mean in [ns], 0 when empty."""
        return self.sum_ns / self.count if self.count else 0.0


def _kv_line(obj: object, skip: tuple[str, ...] = ()) -> str:
    """``key=value`` pairs of a stats dataclass; ``*_s`` fields printed as ``*_us``."""
    parts = []
    for f in fields(obj):  # type: ignore[arg-type]
        if f.name in skip:
            continue
        value = getattr(obj, f.name)
        if f.name.endswith("_s") and isinstance(value, float):
            parts.append(f"{f.name[:-2]}_us={value * 1e6:.1f}")
        elif isinstance(value, float):
            parts.append(f"{f.name}={value:.3f}")
        elif isinstance(value, enum.Enum):
            parts.append(f"{f.name}={value.value}")
        elif isinstance(value, str):
            parts.append(f"{f.name}={value!r}")
        else:
            parts.append(f"{f.name}={value}")
    return " ".join(parts)


class StopReason(enum.StrEnum):
    """Why a stream ended."""

    FINISHED = "finished"
    """The source reported ``finished``."""
    DURATION = "duration"
    """The requested duration elapsed."""
    STOP_COMMAND = "stop_command"
    """A ``stop`` command: the source finished after it, or a second ``stop`` arrived."""
    STOP_REQUESTED = "stop_requested"
    """:meth:`Streamer.request_stop` was called."""
    INTERRUPTED = "interrupted"
    """KeyboardInterrupt (Ctrl-C)."""


@dataclass(frozen=True)
class StreamStats:
    """Pacing statistics of a stream (a snapshot while running, final at the end).

    Attributes:
        rate_hz: requested frame rate in [Hz].
        ticks: number of frames sent (attempted; see ``send_errors``).
        duration_s: time from the first to the last send in [s].
        achieved_rate_hz: ``(ticks - 1) / duration_s`` in [Hz] (0 below two ticks).
        misses: ticks whose lateness exceeded ``miss_threshold_s``.
        miss_threshold_s: lateness above which a tick is a deadline miss, in [s]
            (``miss_fraction`` x period).
        jitter_p50_s: median lateness (send time - deadline) in [s].
        jitter_p99_s: 99th-percentile lateness in [s].
        jitter_max_s: largest lateness in [s].
        source_mean_s: mean time of ``source.next_frame()`` in [s].
        source_max_s: longest ``source.next_frame()`` in [s].
        send_path_mean_s: mean cost of the send path (encode + stamp + send) in [s].
        send_path_max_s: longest send path in [s].
        send_errors: sends that failed (e.g. ICMP port unreachable: nobody listening).
        commands_ok: commands accepted.
        commands_refused: well-formed commands the source refused.
        commands_malformed: command lines that could not be parsed.
        realtime: whether the loop ran under ``SCHED_FIFO``.
        stop_reason: why the stream ended; ``None`` while it runs.
    """

    rate_hz: float
    ticks: int
    duration_s: float
    achieved_rate_hz: float
    misses: int
    miss_threshold_s: float
    jitter_p50_s: float
    jitter_p99_s: float
    jitter_max_s: float
    source_mean_s: float
    source_max_s: float
    send_path_mean_s: float
    send_path_max_s: float
    send_errors: int
    commands_ok: int
    commands_refused: int
    commands_malformed: int
    realtime: bool = False
    stop_reason: StopReason | None = None

    @property
    def miss_ratio(self) -> float:
        """``misses / ticks`` (0 when no tick was sent)."""
        return self.misses / self.ticks if self.ticks else 0.0

    def summary(self) -> str:
        """One ``key=value`` line; durations in [us]. Also the reply to ``stats``."""
        return _kv_line(self, skip=("miss_threshold_s",))


# -- the streamer -----------------------------------------------------------------------


def check_port(port: int | None, *, field: str, allow_zero: bool, source: str = _WHERE) -> None:
    """Raise a :class:`ConfigError` naming ``source`` and ``field`` unless ``port`` is a UDP port.

    ``None`` passes (no socket); 0 (an ephemeral port) only with ``allow_zero``.
    """
    low = 0 if allow_zero else 1
    if port is None:
        return
    if isinstance(port, bool) or not isinstance(port, int) or not low <= port <= 65535:
        raise ConfigError(source, field, port, f"an integer port in {low}-65535")


def resolve_host(host: str, *, field: str = "host", source: str = _WHERE) -> str:
    """The IPv4 address of ``host`` (a name or an address), resolved once.

    Raises:
        ConfigError: the name does not resolve (names ``source`` and ``field``).
    """
    try:
        infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        reason = exc.strerror if isinstance(exc, socket.gaierror) else str(exc)
        raise ConfigError(
            source, field, host, f"not a known host ({reason}); use an IPv4 address or a name"
        ) from None
    return str(infos[0][4][0])


def check_rate(rate: float, *, source: str = _WHERE) -> None:
    """Raise a :class:`ConfigError` unless ``rate`` is a frame rate the streamer accepts."""
    if not (isinstance(rate, int | float) and math.isfinite(rate) and 0 < rate <= MAX_RATE_HZ):
        raise ConfigError(source, "rate", rate, f"a frame rate in (0, {MAX_RATE_HZ:g}] Hz")


def enter_realtime(
    priority: int, doing: str, *, stacklevel: int = 2
) -> tuple[int, os.sched_param] | None:
    """Switch the calling process to ``SCHED_FIFO`` at ``priority`` (best effort).

    Returns the policy to restore (``os.sched_setscheduler(0, *previous)``), or ``None``
    when it was refused: a :class:`RealtimeUnavailableWarning` then says why, and that
    the work (``doing``, e.g. ``"streaming"``) goes on at normal priority.
    """
    try:
        previous = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:  # not Linux, or no privilege
        reason = exc.strerror if isinstance(exc, OSError) else "not available on this OS"
        warnings.warn(
            f"realtime: SCHED_FIFO refused ({reason}); {doing} at normal priority, "
            "so ticks can be late by milliseconds on a loaded machine. Grant "
            "CAP_SYS_NICE (sudo setcap cap_sys_nice+ep <python>) or an rtprio limit",
            RealtimeUnavailableWarning,
            stacklevel=stacklevel,
        )
        return None
    return previous


def lowest_priority() -> None:
    """Step the calling process down to the lowest CPU priority there is: ``SCHED_IDLE`` on
    Linux, else ``nice`` 19 (a background worker beside a stream, docs/streaming.md
    section 8.3: it then uses only CPU time nothing else needs, and a streamer waking up
    for its next tick takes the core from it at once). On Linux a policy is a thread's:
    every thread the process has is stepped down (the ones its imports started, such as
    a BLAS pool's; threads started later take the policy of the thread that starts
    them). Lowering one's own priority needs no privilege; where it is refused the
    process runs as it is."""
    idle = getattr(os, "SCHED_IDLE", None)
    if idle is not None:
        try:
            threads = [int(tid) for tid in os.listdir("/proc/self/task")]
        except OSError:
            threads = [0]  # the calling thread
        try:
            for tid in threads:
                with contextlib.suppress(ProcessLookupError):  # the thread has ended
                    os.sched_setscheduler(tid, idle, os.sched_param(0))
            return
        except OSError:  # refused: nice instead
            pass
    with contextlib.suppress(OSError):
        os.nice(19)


def terminate_workers(pool: ProcessPoolExecutor) -> None:
    """End the worker processes of ``pool`` now (``SIGTERM``) and shut it down. A worker
    stepped down to idle priority (:func:`lowest_priority`) would wait, in its own
    shutdown, for a CPU no other process wants (with both cores of a 2-core machine
    busy, ``hgait stream`` took 50 s to exit); for a worker that holds nothing to save."""
    # CPython's executor keeps its processes by pid; nothing else is touched
    workers: dict[int, Any] = getattr(pool, "_processes", None) or {}
    for process in list(workers.values()):
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


_FROZEN_LOCK = threading.Lock()
_frozen_users = 0
"""How many loops run inside :func:`frozen_heap` now."""


def frozen_loops() -> int:
    """How many real-time loops run inside :func:`frozen_heap` now (any thread)."""
    return _frozen_users


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Keep Python's cyclic garbage collector off the objects of the set-up while a
    real-time loop runs (docs/streaming.md §2).

    On entry one full collection runs, then ``gc.freeze()`` moves every tracked object
    to the permanent generation: a full collection during the loop scans only what the
    loop has allocated since. After importing MuJoCo, NumPy and the walk, a full
    collection scans about 130 000 objects and takes about 20–30 ms (ten 500-Hz ticks);
    frozen, a few microseconds. A loop entered while another runs (nested, or in
    another thread) freezes its own set-up too; the objects are unfrozen when the last
    of them ends. Nothing is disabled: cycles the loops make are still collected.
    """
    global _frozen_users
    with _FROZEN_LOCK:
        gc.collect()
        gc.freeze()
        _frozen_users += 1
    try:
        yield
    finally:
        with _FROZEN_LOCK:
            _frozen_users -= 1
            if _frozen_users == 0:
                gc.unfreeze()


def bind_udp(address: str, port: int, *, field: str, source: str = _WHERE) -> socket.socket:
    """A non-blocking UDP socket bound to ``address:port`` (an IPv4 address, already
    resolved); the caller owns it.

    Raises:
        ConfigError: the port cannot be bound (in use, no permission); names ``field``.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((address, port))
    except OSError as exc:
        sock.close()
        raise ConfigError(
            source, field, port, f"cannot bind {address}:{port}: {exc.strerror}"
        ) from None
    sock.setblocking(False)
    return sock


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


class _Stoppable:
    """Context manager closing its sockets on exit, with a thread-safe stop request.

    Shared by :class:`Streamer` and :class:`Listener`; subclasses set ``_stop_event``
    and define :meth:`close`.
    """

    _stop_event: threading.Event

    def close(self) -> None:
        """Close the sockets (idempotent)."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def request_stop(self) -> None:
        """Ask :meth:`run` to end; safe from any thread.

        The streamer ends after the current tick, the listener within about 0.1 s.
        """
        self._stop_event.set()


class Streamer(_Stoppable):
    """Paced UDP sender of frames with a command socket; a context manager owning both.

    Sockets are opened on construction and closed by :meth:`close` (or leaving
    the ``with`` block). :meth:`run` streams until the source is finished, the
    duration elapses, a ``stop`` command arrives or :meth:`request_stop` is called.

    Args:
        source: where frames come from.
        host: destination host (IPv4 address or name, resolved once).
        port: destination UDP port.
        rate: frame rate in [Hz], 0 < rate <= 10000.
        command_port: UDP port of the command socket, 0 for an ephemeral one (see
            :attr:`command_address`), ``None`` for no command socket.
        command_host: address the command socket binds to; the default accepts
            commands from this machine only.
        spin_s: how long before each deadline the streamer stops sleeping and
            busy-waits, in [s]. Larger is more accurate and burns more CPU.
        miss_fraction: lateness, as a fraction of the period, above which a tick
            counts as a deadline miss.
        progress: called with a :class:`StreamStats` snapshot about every
            ``progress_every`` seconds, in the idle time between ticks.
        progress_every: interval of ``progress`` calls in [s].
        realtime: try to run :meth:`run` under ``SCHED_FIFO`` (Linux, needs
            ``CAP_SYS_NICE`` or root; best effort: without the privilege the stream
            runs at normal priority, :attr:`StreamStats.realtime` is ``False`` and a
            :class:`RealtimeUnavailableWarning` says why). On a loaded machine this
            is what keeps deadline misses rare.
        realtime_priority: ``SCHED_FIFO`` priority (1-99) used with ``realtime``.
        graceful_stop: on the first ``stop`` command, forward it to the source and
            stream on until the source is finished (it walks its stop module); a
            second ``stop``, or a source that refuses, ends the stream after the
            current tick. ``False``: every ``stop`` ends the stream after the
            current tick (the source is told first).

    Raises:
        ConfigError: a bad rate, port, host or timing option, or a command port that
            cannot be bound.
        OSError: a socket cannot be created.
    """

    def __init__(
        self,
        source: FrameSource,
        host: str,
        port: int,
        rate: float,
        *,
        command_port: int | None = None,
        command_host: str = "127.0.0.1",
        spin_s: float = 0.0005,
        miss_fraction: float = 0.5,
        progress: Callable[[StreamStats], None] | None = None,
        progress_every: float = 1.0,
        realtime: bool = False,
        realtime_priority: int = 10,
        graceful_stop: bool = True,
    ) -> None:
        check_rate(rate)
        check_port(port, field="port", allow_zero=False)
        check_port(command_port, field="command_port", allow_zero=True)
        if not (math.isfinite(spin_s) and 0 <= spin_s < 1.0 / rate):
            raise ConfigError(_WHERE, "spin_s", spin_s, f"in [0, period = {1.0 / rate:g} s)")
        if not (math.isfinite(miss_fraction) and miss_fraction > 0):
            raise ConfigError(_WHERE, "miss_fraction", miss_fraction, "> 0")
        if not (isinstance(realtime_priority, int) and 1 <= realtime_priority <= 99):
            raise ConfigError(
                _WHERE, "realtime_priority", realtime_priority, "an integer in [1, 99]"
            )
        check_seconds("progress_every", progress_every)
        self.source = source
        self.rate = float(rate)
        self.period_ns = 1e9 / self.rate
        self.spin_ns = int(spin_s * 1e9)
        self.miss_ns = miss_fraction * self.period_ns
        self.progress = progress
        self.progress_every_ns = int(progress_every * 1e9)
        self.realtime = realtime
        self.realtime_priority = realtime_priority
        self.graceful_stop = graceful_stop
        address = resolve_host(host)
        command_address = None if command_port is None else resolve_host(command_host)

        self._sock: socket.socket | None = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cmd: socket.socket | None = None
        try:
            self._sock.connect((address, port))
            if command_address is not None:
                self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._bind_command_socket(self._cmd, command_address, command_port)
        except BaseException:
            self.close()
            raise
        self.destination: tuple[str, int] = self._sock.getpeername()
        """Resolved ``(address, port)`` frames are sent to."""

        self._encoder = FrameEncoder()
        self._stop_event = threading.Event()
        self._reset()

    # -- resources --

    @staticmethod
    def _bind_command_socket(sock: socket.socket, address: str, port: int | None) -> None:
        try:
            sock.bind((address, port))
        except OSError as exc:
            raise ConfigError(
                _WHERE, "command_port", port, f"cannot bind {address}:{port}: {exc.strerror}"
            ) from None
        sock.setblocking(False)

    @property
    def command_address(self) -> tuple[str, int] | None:
        """``(address, port)`` the command socket is bound to, or ``None``."""
        return None if self._cmd is None else self._cmd.getsockname()

    def close(self) -> None:
        """Close both sockets (idempotent)."""
        for sock in (self._sock, self._cmd):
            if sock is not None:
                sock.close()
        self._sock = self._cmd = None

    # -- control --

    def _reset(self) -> None:
        self._realtime_active = False
        self._jitter = NsHistogram()
        self._ticks = 0
        self._misses = 0
        self._first_send = 0
        self._last_send = 0
        self._source_sum = self._source_max = 0
        self._send_sum = self._send_max = 0
        self._send_errors = 0
        self._ok = self._refused = self._malformed = 0
        self._stop_command = False
        self._stopping = False
        self._stop_reason: StopReason | None = None
        self._next_progress = 0
        self._awaiting: list[tuple[Command, Future[str], tuple[str, int]]] = []

    def stats(self) -> StreamStats:
        """A snapshot of the pacing statistics (final once :meth:`run` has returned)."""
        n = self._ticks
        span = (self._last_send - self._first_send) / 1e9 if n > 1 else 0.0
        return StreamStats(
            rate_hz=self.rate,
            ticks=n,
            duration_s=span,
            achieved_rate_hz=(n - 1) / span if span > 0 else 0.0,
            misses=self._misses,
            miss_threshold_s=self.miss_ns / 1e9,
            jitter_p50_s=self._jitter.percentile(50) / 1e9,
            jitter_p99_s=self._jitter.percentile(99) / 1e9,
            jitter_max_s=self._jitter.max_ns / 1e9,
            source_mean_s=self._source_sum / n / 1e9 if n else 0.0,
            source_max_s=self._source_max / 1e9,
            send_path_mean_s=self._send_sum / n / 1e9 if n else 0.0,
            send_path_max_s=self._send_max / 1e9,
            send_errors=self._send_errors,
            commands_ok=self._ok,
            commands_refused=self._refused,
            commands_malformed=self._malformed,
            realtime=self._realtime_active,
            stop_reason=self._stop_reason,
        )

    # -- the loop --

    def run(self, *, duration: float | None = None) -> StreamStats:
        """Stream until the source is finished, ``duration`` elapses or a stop.

        Args:
            duration: stream length in [s] (``ceil(duration * rate)`` ticks), or
                ``None`` for no limit.

        Returns:
            The final statistics, ``stop_reason`` set. Ctrl-C ends the stream
            cleanly with ``StopReason.INTERRUPTED``.

        Raises:
            ConfigError: ``duration`` is not > 0.
            ProtocolError: the source returned a frame of the wrong shape.
            HarmonicGaitError: raised by ``source.next_frame()`` (the stream ends).
        """
        check_seconds("duration", duration)
        if self._sock is None:
            raise HarmonicGaitError("Streamer.run() after close(): create a new Streamer")
        self._reset()
        self._stop_event.clear()
        previous = self._enter_realtime() if self.realtime else None
        try:
            with frozen_heap():
                self._stop_reason = self._loop(duration)
        except KeyboardInterrupt:
            self._stop_reason = StopReason.INTERRUPTED
        finally:
            if previous is not None:
                os.sched_setscheduler(0, *previous)
            self._answer_unsettled()
        return self.stats()

    def _enter_realtime(self) -> tuple[int, os.sched_param] | None:
        """Switch the calling thread to ``SCHED_FIFO``; return the policy to restore."""
        previous = enter_realtime(self.realtime_priority, "streaming", stacklevel=4)
        self._realtime_active = previous is not None
        return previous

    def _loop(self, duration: float | None) -> StopReason:
        sock = self._sock
        assert sock is not None  # checked by run()
        source = self.source
        encoder = self._encoder
        jitter = self._jitter
        clock = time.monotonic_ns
        period_ns = self.period_ns
        n_ticks = math.ceil(duration * self.rate - 1e-9) if duration is not None else None
        # One period of lead time for the first frame.
        t0 = clock() + int(period_ns)
        self._next_progress = t0 + self.progress_every_ns
        k = 0
        while True:
            if self._stop_event.is_set():
                return StopReason.STOP_REQUESTED
            if source.finished:
                return StopReason.STOP_COMMAND if self._stopping else StopReason.FINISHED
            if n_ticks is not None and k >= n_ticks:
                return StopReason.DURATION
            deadline = t0 + round(k * period_ns)

            c0 = clock()
            t, module, side, pose, joints = source.next_frame()
            c1 = clock()
            data = encoder.encode(k, t, module, side, pose, joints)
            c2 = clock()

            self._wait_until(deadline)

            now = clock()
            encoder.stamp(now)
            try:
                sock.send(data)
            except OSError:
                self._send_errors += 1
            c3 = clock()

            late = now - deadline
            jitter.add(late)
            if late > self.miss_ns:
                self._misses += 1
            if k == 0:
                self._first_send = now
            self._last_send = now
            src = c1 - c0
            send = (c2 - c1) + (c3 - now)
            self._source_sum += src
            self._send_sum += send
            if src > self._source_max:
                self._source_max = src
            if send > self._send_max:
                self._send_max = send
            k += 1
            self._ticks = k
            if self._stop_command:
                return StopReason.STOP_COMMAND

    def _wait_until(self, deadline: int) -> None:
        """Sleep (serving commands) until ``spin_ns`` before ``deadline``, then spin."""
        clock = time.monotonic_ns
        wake = deadline - self.spin_ns
        cmd = self._cmd
        now = clock()
        if self._awaiting:
            self._send_verdicts()
        if self.progress is not None and now >= self._next_progress and now < wake:
            self._next_progress += self.progress_every_ns
            self.progress(self.stats())
            now = clock()
        while now < wake:
            timeout = (wake - now) / 1e9
            if cmd is None:
                time.sleep(timeout)
            else:
                readable, _, _ = select.select((cmd,), (), (), timeout)
                if readable:
                    self._serve_one(cmd)
                if self._awaiting:
                    self._send_verdicts()
            now = clock()
        while clock() < deadline:
            pass

    # -- commands --

    def _serve_one(self, cmd_sock: socket.socket) -> None:
        """Receive one command datagram and answer each of its lines (some later)."""
        try:
            data, addr = cmd_sock.recvfrom(MAX_COMMAND_DATAGRAM + 1)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # e.g. ICMP error from an earlier reply; nothing to answer
            return
        if len(data) > MAX_COMMAND_DATAGRAM:
            self._malformed += 1
            self._reply(f"error command datagram longer than {MAX_COMMAND_DATAGRAM} bytes", addr)
            return
        for line in [line for line in data.split(b"\n") if line.strip()] or [data]:
            outcome = self._execute(line)
            if isinstance(outcome, str):
                self._reply(outcome, addr)
            else:
                self._awaiting.append((*outcome, addr))

    def _reply(self, text: str, addr: tuple[str, int]) -> None:
        if self._cmd is not None:
            with contextlib.suppress(OSError):
                self._cmd.sendto(text.encode("utf-8") + b"\n", addr)

    def _send_verdicts(self) -> None:
        """Answer the commands whose deferred verdict has come (in the idle time)."""
        still = []
        for cmd, verdict, addr in self._awaiting:
            if verdict.done():
                self._reply(self._verdict_reply(cmd, verdict), addr)
            else:
                still.append((cmd, verdict, addr))
        self._awaiting[:] = still

    def _answer_unsettled(self) -> None:
        """At the end of a stream: answer every command still waiting for its verdict."""
        for cmd, verdict, addr in self._awaiting:
            if verdict.done():
                self._reply(self._verdict_reply(cmd, verdict), addr)
            else:
                self._refused += 1
                self._reply(f"error {cmd.name} not applied: the stream ended first", addr)
        self._awaiting.clear()

    def handle_line(self, line: str | bytes) -> str:
        """Parse and execute one command line; return its one-line reply.

        Replies are ``ok <what was done>`` or ``error <reason>``; nothing here
        raises for a bad line or a refused command. A deferred verdict is waited
        for. Exposed so that another transport (a TCP server, a GUI) can reuse the
        same semantics; the streamer itself never waits. Sources need not be
        thread-safe (the online generator is not): call this from the thread that
        drives the source, and, for the online generator, while it ticks (its
        verdicts are picked up by ``tick()``) or after ``await_reply``.
        """
        outcome = self._execute(line)
        if isinstance(outcome, str):
            return outcome
        cmd, verdict = outcome
        verdict.exception()  # waits
        return self._verdict_reply(cmd, verdict)

    def _execute(self, line: str | bytes) -> str | tuple[Command, Future[str]]:
        """The reply to ``line``, or the command and the future of its verdict."""
        try:
            cmd = parse_command(line)
        except CommandError as exc:
            self._malformed += 1
            return f"error {_one_line(str(exc))}"
        if cmd.name == "ping":
            self._ok += 1
            return "ok pong"
        if cmd.name == "stats":
            self._ok += 1
            return f"ok stats {self.stats().summary()}"
        if cmd.name == "stop":
            return self._handle_stop(cmd)
        try:
            ack = self.source.command(cmd)
        except HarmonicGaitError as exc:
            return self._refusal(cmd, exc)
        if isinstance(ack, Future):
            return cmd, ack
        return self._acceptance(cmd, ack)

    def _verdict_reply(self, cmd: Command, verdict: Future[str]) -> str:
        """The reply to ``cmd`` once its deferred ``verdict`` is done."""
        exc = verdict.exception()
        if exc is None:
            return self._acceptance(cmd, verdict.result())
        if isinstance(exc, HarmonicGaitError):
            return self._refusal(cmd, exc)
        return self._refusal(cmd, HarmonicGaitError(f"its check failed: {exc!r}"))

    def _acceptance(self, cmd: Command, ack: str | None) -> str:
        self._ok += 1
        return f"ok {cmd}: {_one_line(ack)}" if ack else f"ok {cmd}"

    def _refusal(self, cmd: Command, exc: HarmonicGaitError) -> str:
        self._refused += 1
        return f"error {cmd.name} refused: {_one_line(str(exc))}"

    def _handle_stop(self, cmd: Command) -> str:
        """``stop``: graceful (source finishes) the first time, immediate otherwise."""
        self._ok += 1
        if self.graceful_stop and not self._stopping:
            try:
                ack = self.source.command(cmd)
                if isinstance(ack, Future):  # a stop needs no check: settled at once
                    ack = ack.result() if ack.done() else None
            except HarmonicGaitError as exc:
                self._stop_command = True
                return (
                    f"ok stop after seq {self._ticks} "
                    f"(source refused a graceful stop: {_one_line(str(exc))})"
                )
            self._stopping = True
            note = f": {_one_line(ack)}" if ack else ""
            return f"ok stop when the source finishes{note}; send stop again to end now"
        if not self._stopping:
            with contextlib.suppress(HarmonicGaitError):  # told first, best effort
                self.source.command(cmd)
        self._stop_command = True
        return f"ok stop after seq {self._ticks}"


def stream(
    source: FrameSource,
    host: str,
    port: int,
    rate: float,
    *,
    command_port: int | None = None,
    command_host: str = "127.0.0.1",
    duration: float | None = None,
    progress: Callable[[StreamStats], None] | None = None,
    realtime: bool = False,
    graceful_stop: bool = True,
) -> StreamStats:
    """Stream ``source`` to ``host:port`` at ``rate`` [Hz]; the CLI's ``hgait stream``.

    Args:
        source: where frames come from.
        host: destination host.
        port: destination UDP port.
        rate: frame rate in [Hz].
        command_port: UDP port for commands (``None``: no command socket).
        command_host: address the command socket binds to.
        duration: stream length in [s], ``None`` until the source finishes or stops.
        progress: called with a :class:`StreamStats` snapshot about once a second.
        realtime: best-effort ``SCHED_FIFO`` for the loop (see :class:`Streamer`).
        graceful_stop: how ``stop`` ends the stream (see :class:`Streamer`).

    Returns:
        The final :class:`StreamStats`.

    Raises:
        ConfigError, ProtocolError, HarmonicGaitError, OSError: as :class:`Streamer`.
    """
    check_seconds("duration", duration)  # before any socket is opened
    with Streamer(
        source, host, port, rate, command_port=command_port, command_host=command_host,
        progress=progress, realtime=realtime, graceful_stop=graceful_stop,
    ) as streamer:  # fmt: skip
        return streamer.run(duration=duration)


# -- the listener -----------------------------------------------------------------------


@dataclass(frozen=True)
class ListenStats:
    """What a listener saw.

    Attributes:
        received: valid frames received (duplicates included).
        bad: datagrams rejected by the decoder (or by ``expect_joints``).
        lost: sequence numbers skipped and not received later. Frames lost after
            the last one received cannot be seen.
        reordered: frames that arrived after a higher sequence number.
        duplicates: frames whose sequence number had already been received.
        restarts: times the sequence restarted at 0 (a new stream).
        joints_frames: frames that carried joint angles.
        first_seq: sequence number of the first frame received (-1: none).
        last_seq: highest sequence number of the current stream (-1: none).
        duration_s: time from the first to the last frame received in [s].
        rate_hz: ``(received - 1) / duration_s`` in [Hz].
        latency_p50_s: median one-way latency (receive time - ``send_ns``) in [s];
            meaningful only when sender and listener share the monotonic clock
            (same machine).
        latency_p99_s: 99th-percentile latency in [s].
        latency_max_s: largest latency in [s].
        interarrival_mean_s: mean time between consecutive frames in [s].
        interarrival_std_s: standard deviation of that time in [s].
        jitter_s: RFC 3550 interarrival jitter in [s]: the smoothed
            ``|(r_j - r_i) - (s_j - s_i)|`` of consecutive frames.
        last_error: message of the last rejected datagram ("" if none).
    """

    received: int
    bad: int
    lost: int
    reordered: int
    duplicates: int
    restarts: int
    joints_frames: int
    first_seq: int
    last_seq: int
    duration_s: float
    rate_hz: float
    latency_p50_s: float
    latency_p99_s: float
    latency_max_s: float
    interarrival_mean_s: float
    interarrival_std_s: float
    jitter_s: float
    last_error: str = ""

    def summary(self) -> str:
        """One ``key=value`` line; durations in [us]."""
        return _kv_line(self)


class _SequenceTracker:
    """Loss / reordering / duplicate accounting on sequence numbers."""

    def __init__(self) -> None:
        self.lost = self.reordered = self.duplicates = self.restarts = 0
        self.first = self.highest = -1
        self._missing: set[int] = set()

    def add(self, seq: int) -> None:
        if self.highest < 0:
            self.first = self.highest = seq
            return
        if seq == self.highest + 1:
            self.highest = seq
        elif seq > self.highest:
            self._missing.update(range(self.highest + 1, seq))
            self.lost += seq - self.highest - 1
            self.highest = seq
            if len(self._missing) > REORDER_WINDOW:
                floor = seq - REORDER_WINDOW
                self._missing = {s for s in self._missing if s >= floor}
        elif seq in self._missing:
            self._missing.discard(seq)
            self.lost -= 1
            self.reordered += 1
        elif seq == 0 or seq < self.highest - REORDER_WINDOW:
            self.restarts += 1
            self._missing.clear()
            self.highest = seq
        else:
            self.duplicates += 1


class Listener(_Stoppable):
    """Receives frame datagrams on a UDP port; a context manager owning the socket.

    Args:
        port: UDP port to bind, 0 for an ephemeral one (see :attr:`address`).
        host: address to bind.
        rcvbuf: requested socket receive buffer in [bytes] (absorbs bursts while
            the listener is busy).

    Raises:
        ConfigError: a bad port or host, or the socket cannot be bound.
    """

    def __init__(self, port: int, *, host: str = "127.0.0.1", rcvbuf: int = 1 << 20) -> None:
        check_port(port, field="port", allow_zero=True)
        address = resolve_host(host)
        self._sock: socket.socket | None = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            self._sock.bind((address, port))
        except OSError as exc:
            self.close()
            raise ConfigError(
                _WHERE, "port", port, f"cannot bind {address}:{port}: {exc.strerror}"
            ) from None
        except BaseException:
            self.close()
            raise
        self._stop_event = threading.Event()

    @property
    def address(self) -> tuple[str, int]:
        """``(address, port)`` the socket is bound to."""
        if self._sock is None:
            raise HarmonicGaitError("Listener is closed")
        return self._sock.getsockname()

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def run(
        self,
        *,
        duration: float | None = None,
        expect_joints: bool | None = None,
        report_every: float | None = 1.0,
        out: Callable[[str], object] = print,
        idle_timeout: float | None = None,
        max_frames: int | None = None,
        on_frame: Callable[[DecodedFrame, int], object] | None = None,
    ) -> ListenStats:
        """Receive until ``duration``, ``idle_timeout``, ``max_frames`` or a stop.

        Args:
            duration: how long to listen in [s]; ``None`` for no limit.
            expect_joints: ``True``/``False`` rejects frames without/with joints
                (counted as ``bad``); ``None`` accepts both.
            report_every: interval of the periodic summary line in [s]; ``None``
                or 0 for only the final one.
            out: where summary lines go.
            idle_timeout: end when no datagram arrived for this long in [s], counted
                from the last datagram (or from the start if none arrived yet).
            max_frames: end after this many valid frames.
            on_frame: called with each valid frame and its receive time [ns].

        Returns:
            The statistics. Ctrl-C ends listening cleanly.
        """
        sock = self._sock
        if sock is None:
            raise HarmonicGaitError("Listener.run() after close(): create a new Listener")
        check_seconds("duration", duration)
        check_seconds("idle_timeout", idle_timeout)
        self._stop_event.clear()
        clock = _ListenClock(duration, idle_timeout, report_every)
        counts = _ListenCounts(expect_joints, on_frame)
        buf = bytearray(MAX_DATAGRAM + 1)
        view = memoryview(buf)
        try:
            while not self._stop_event.is_set():
                now = time.monotonic_ns()
                if clock.report_due(now):
                    out("listen: " + counts.result().summary())
                if clock.expired(now):
                    break
                sock.settimeout(clock.timeout_s(now))
                try:
                    n = sock.recv_into(buf)
                except TimeoutError:
                    continue
                recv_ns = time.monotonic_ns()
                clock.last_activity = recv_ns
                counts.add(view[:n], recv_ns)
                if max_frames is not None and counts.arrivals.received >= max_frames:
                    break
        except KeyboardInterrupt:
            pass
        result = counts.result()
        if report_every is not None:
            out("listen: final: " + result.summary())
        return result


class _ListenClock:
    """When the listener reports, when it ends, and how long one receive may wait."""

    def __init__(
        self, duration: float | None, idle_timeout: float | None, report_every: float | None
    ) -> None:
        start = time.monotonic_ns()
        self.end = start + int(duration * 1e9) if duration is not None else None
        self.idle_ns = int(idle_timeout * 1e9) if idle_timeout is not None else None
        self.report_ns = int(report_every * 1e9) if report_every else None
        self.next_report = start + self.report_ns if self.report_ns else None
        self.last_activity = start

    def report_due(self, now: int) -> bool:
        """True (once per interval) when a periodic summary is due."""
        if self.next_report is None or self.report_ns is None or now < self.next_report:
            return False
        self.next_report += self.report_ns
        return True

    def expired(self, now: int) -> bool:
        """True when ``duration`` or ``idle_timeout`` has run out."""
        if self.end is not None and now >= self.end:
            return True
        return self.idle_ns is not None and now >= self.last_activity + self.idle_ns

    def timeout_s(self, now: int) -> float:
        """How long the next receive may wait in [s]: at most 0.1 s, for ``request_stop``."""
        limits = [now + 100_000_000]
        if self.end is not None:
            limits.append(self.end)
        if self.idle_ns is not None:
            limits.append(self.last_activity + self.idle_ns)
        if self.next_report is not None:
            limits.append(self.next_report)
        return max(min(limits) - now, 1_000) / 1e9


class _ListenCounts:
    """Decodes each datagram and keeps the sequence, latency and arrival statistics."""

    def __init__(
        self,
        expect_joints: bool | None,
        on_frame: Callable[[DecodedFrame, int], object] | None,
    ) -> None:
        self.expect_joints = expect_joints
        self.on_frame = on_frame
        self.seqs = _SequenceTracker()
        self.latency = NsHistogram()
        self.arrivals = _ArrivalStats()

    def add(self, data: memoryview, recv_ns: int) -> None:
        """Count one datagram received at ``recv_ns`` [ns]."""
        try:
            frame = self._decode(data)
        except ProtocolError as exc:
            self.arrivals.bad += 1
            self.arrivals.last_error = str(exc)
            return
        restarts = self.seqs.restarts
        self.seqs.add(frame.seq)
        if self.seqs.restarts != restarts:
            self.arrivals.prev_recv = None  # a new stream: no interarrival across the gap
        self.latency.add(recv_ns - frame.send_ns)
        self.arrivals.add(recv_ns, frame.send_ns, frame.joints is not None)
        if self.on_frame is not None:
            self.on_frame(frame, recv_ns)

    def _decode(self, data: memoryview) -> DecodedFrame:
        frame = decode_frame(data)
        if self.expect_joints is not None and (frame.joints is not None) != self.expect_joints:
            raise ProtocolError(
                f"frame seq {frame.seq} {'has no' if self.expect_joints else 'has'} joints "
                f"(listening with expect_joints={self.expect_joints})"
            )
        return frame

    def result(self) -> ListenStats:
        """The statistics so far."""
        return self.arrivals.result(self.seqs, self.latency)


class _ArrivalStats:
    """Running arrival statistics of the listener (Welford and RFC 3550)."""

    def __init__(self) -> None:
        self.received = self.bad = self.joints = 0
        self.last_error = ""
        self.first_recv = self.last_recv = 0
        self.prev_recv: int | None = None
        self.prev_send = 0
        self.n_int = 0
        self.mean_int = 0.0
        self.m2_int = 0.0
        self.jitter = 0.0

    def add(self, recv_ns: int, send_ns: int, has_joints: bool) -> None:
        if self.received == 0:
            self.first_recv = recv_ns
        self.received += 1
        self.joints += has_joints
        self.last_recv = recv_ns
        if self.prev_recv is not None:
            interval = recv_ns - self.prev_recv
            self.n_int += 1
            delta = interval - self.mean_int
            self.mean_int += delta / self.n_int
            self.m2_int += delta * (interval - self.mean_int)
            d = abs(interval - (send_ns - self.prev_send))
            self.jitter += (d - self.jitter) / 16.0
        self.prev_recv = recv_ns
        self.prev_send = send_ns

    def result(self, seqs: _SequenceTracker, latency: NsHistogram) -> ListenStats:
        span = (self.last_recv - self.first_recv) / 1e9 if self.received > 1 else 0.0
        std = math.sqrt(self.m2_int / (self.n_int - 1)) if self.n_int > 1 else 0.0
        return ListenStats(
            received=self.received,
            bad=self.bad,
            lost=seqs.lost,
            reordered=seqs.reordered,
            duplicates=seqs.duplicates,
            restarts=seqs.restarts,
            joints_frames=self.joints,
            first_seq=seqs.first,
            last_seq=seqs.highest,
            duration_s=span,
            rate_hz=(self.received - 1) / span if span > 0 else 0.0,
            latency_p50_s=latency.percentile(50) / 1e9,
            latency_p99_s=latency.percentile(99) / 1e9,
            latency_max_s=latency.max_ns / 1e9,
            interarrival_mean_s=self.mean_int / 1e9,
            interarrival_std_s=std / 1e9,
            jitter_s=self.jitter / 1e9,
            last_error=self.last_error,
        )


def listen(
    port: int,
    *,
    host: str = "127.0.0.1",
    duration: float | None = None,
    expect_joints: bool | None = None,
    report_every: float | None = 1.0,
    out: Callable[[str], object] = print,
    idle_timeout: float | None = None,
    max_frames: int | None = None,
) -> ListenStats:
    """Listen for frames on ``host:port``; the CLI's ``hgait listen --port PORT``.

    Prints a summary line every ``report_every`` seconds and at the end. See
    :meth:`Listener.run` for the arguments.

    Returns:
        The :class:`ListenStats`.
    """
    with Listener(port, host=host) as listener:
        return listener.run(
            duration=duration,
            expect_joints=expect_joints,
            report_every=report_every,
            out=out,
            idle_timeout=idle_timeout,
            max_frames=max_frames,
        )


# -- the command client -----------------------------------------------------------------


class NoReplyError(HarmonicGaitError):
    """A command got no reply: nothing listens there, or the datagram was lost."""


def send_command(host: str, port: int, line: str, *, timeout: float = 2.0) -> str:
    """Send one command line to a streamer's command socket; return its reply line.

    The client of ``docs/streaming.md`` section 3 (``hgait command``). The command is
    sent once: a lost datagram is not resent, since ``stop`` twice is not ``stop``.

    Args:
        host: the streamer's host (name or IPv4 address).
        port: its command port.
        line: one command line, e.g. ``"speed 0.1"``.
        timeout: how long to wait for the reply in [s].

    Returns:
        The reply without its newline: ``ok ...`` or ``error ...``.

    Raises:
        ConfigError: a bad port, host or timeout.
        NoReplyError: no reply within ``timeout``, or nothing listens on the port.
    """
    check_port(port, field="port", allow_zero=False)
    check_seconds("timeout", timeout)
    address = resolve_host(host)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(timeout)
        sock.connect((address, port))
        try:
            sock.send(line.encode("utf-8"))
            reply = sock.recv(MAX_COMMAND_DATAGRAM)
        except TimeoutError:
            raise NoReplyError(
                f"no reply from {host}:{port} within {timeout:g} s "
                f"(is 'hgait stream --command-port {port}' running there?)"
            ) from None
        except ConnectionRefusedError:
            raise NoReplyError(
                f"nothing listens on {host}:{port} "
                f"(start 'hgait stream --command-port {port}' first)"
            ) from None
    return reply.decode("utf-8", errors="replace").rstrip("\n")
