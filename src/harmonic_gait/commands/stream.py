"""``hgait stream``, ``hgait listen``: real-time frames over UDP (docs/method.md §10).

The datagram format and the command protocol are in ``docs/streaming.md``. Every option
is checked before a socket is opened; a library check that fails is reported under the
flag the user typed.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import warnings
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING

from harmonic_gait.commands.common import (
    add_cop_bound_argument,
    add_feedforward_argument,
    add_gait_arguments,
    add_robot_argument,
    blame_flags,
    cop_bound_of,
    feedforward_flag,
    host_name,
    nonnegative_float,
    output_file,
    port_or_any,
    positive_float,
    robot_and_gait,
)
from harmonic_gait.exceptions import ConfigError

if TYPE_CHECKING:
    from pathlib import Path

    from harmonic_gait.realtime.online import OnlineGenerator
    from harmonic_gait.realtime.sensing import StabilisedSource
    from harmonic_gait.realtime.streaming import FrameSource
    from harmonic_gait.robot.robotfile import Robot

LIBRARY_CALL = "<library call>"


def parse_host_port(text: str, flag: str) -> tuple[str, int]:
    """``HOST:PORT`` typed for ``flag`` as ``(IPv4 address, port)``; resolves the host.

    Raises:
        ConfigError: not ``HOST:PORT``, a port outside 1-65535 or an unknown host.
    """
    from harmonic_gait.realtime.streaming import check_port, resolve_host

    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(flag, "HOST:PORT", text, "expected e.g. 127.0.0.1:9870")
    check_port(int(port), field="port", allow_zero=False, source=f"{flag} {text}")
    return resolve_host(host, source=f"{flag} {text}"), int(port)


@contextlib.contextmanager
def flags_named(flags: Mapping[str, str]) -> Iterator[None]:
    """Report a library :class:`ConfigError` on field ``f`` as one on the flag ``flags[f]``."""
    try:
        yield
    except ConfigError as exc:
        if exc.source != LIBRARY_CALL or exc.field not in flags:
            raise
        raise ConfigError(flags[exc.field], exc.field, exc.value, exc.allowed) from None


@contextlib.contextmanager
def realtime_warnings_to_stderr() -> Iterator[None]:
    """Print a :class:`RealtimeUnavailableWarning` as one ``hgait: warning:`` line."""
    from harmonic_gait.realtime.streaming import RealtimeUnavailableWarning

    def show(message: Warning | str, category: type[Warning], *args: object) -> None:
        print(f"hgait: warning: --realtime: {message}", file=sys.stderr, flush=True)

    with warnings.catch_warnings():
        warnings.simplefilter("always", RealtimeUnavailableWarning)
        warnings.showwarning = show  # type: ignore[assignment]
        yield


STREAM_FLAGS = {"command_port": "--command-port"}
"""Library fields checked only when the sockets open, and the flags that set them."""
LISTEN_FLAGS = {"port": "--port"}


def add_parser(sub: argparse._SubParsersAction) -> None:
    summary = "walk online and stream one UDP frame per tick; take commands meanwhile"
    p = sub.add_parser("stream", help=summary, description=summary + " (docs/streaming.md)")
    add_gait_arguments(p, steps=False)
    add_robot_argument(p)
    p.add_argument(
        "--rate", type=float, default=500.0, metavar="HZ", help="tick rate [Hz] (default: 500)"
    )
    p.add_argument("--to", required=True, metavar="HOST:PORT", help="where frames go")
    p.add_argument(
        "--command-port",
        type=int,
        default=9871,
        metavar="PORT",
        help="UDP port for commands, 0: any free (default: 9871)",
    )
    p.add_argument("--joints", action="store_true", help="add the 12 joint angles (IK)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop streaming after S seconds (default: when the walk ends)",
    )
    p.add_argument("--wait", action="store_true", help="stand until a 'start' command")
    p.add_argument(
        "--steps", type=int, metavar="N", help="stop after N steady steps (default: no limit)"
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run the loop under SCHED_FIFO; warns and goes on without the privilege (default: off)",
    )
    add_stabiliser_arguments(p)
    add_feedforward_argument(
        p,
        "add to the joints the planned motion's torques over the drives' kp (the robot "
        "file's [simulation] drive kp), computed tick by tick; needs --joints",
    )
    add_cop_bound_argument(
        p,
        "walk the CoM of the dynamics filter, its shift of each kind of step filtered on "
        "two short walks before the stream starts (docs/streaming.md §6.5)",
    )
    p.add_argument(
        "--refilter",
        choices=("on", "off"),
        default="off",
        help="with --cop-bound: filter a commanded gait too, in a worker at idle priority "
        "while the stream runs (docs/streaming.md §6.5: it takes the CPU time the stream "
        "leaves); off: a commanded gait walks unfiltered (default: off)",
    )
    p.set_defaults(func=run_stream)

    summary = (
        "receive, decode and check a frame stream: loss, rate, latency, jitter (docs/streaming.md)"
    )
    p = sub.add_parser("listen", help=summary, description=summary)
    p.add_argument(
        "--port",
        type=int,
        required=True,
        metavar="PORT",
        help="UDP port to listen on, 0: any free (the first line names it)",
    )
    p.add_argument(
        "--host", default="127.0.0.1", metavar="HOST", help="address to bind (default: 127.0.0.1)"
    )
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: no limit)"
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        metavar="S",
        help="stop after S s of silence (default: wait for ever)",
    )
    p.add_argument("--joints", action="store_true", help="require joint angles in every frame")
    p.set_defaults(func=run_listen)


def add_stabiliser_arguments(p: argparse.ArgumentParser) -> None:
    """``--stabiliser on|off``, the sensor socket's flags (docs/streaming.md section 6) and
    ``--stabiliser-log``."""
    from harmonic_gait.realtime.sensing import DECAY_S, HOLD_S, MAX_AGE_S

    g = p.add_argument_group("stabiliser (docs/streaming.md section 6)")
    g.add_argument(
        "--stabiliser",
        choices=("on", "off"),
        default="off",
        help="correct the joints with the robot file's [stabiliser] fed by the robot's "
        "sensor datagrams; needs --joints (default: off, the open-loop plan)",
    )
    g.add_argument(
        "--sensor-port",
        type=port_or_any,
        default=SENSOR_PORT,
        metavar="PORT",
        help=f"UDP port the sensor datagrams come to, 0: any free (default: {SENSOR_PORT})",
    )
    g.add_argument(
        "--sensor-host",
        type=host_name,
        default="127.0.0.1",
        metavar="HOST",
        help="address the sensor socket binds to (default: 127.0.0.1; 0.0.0.0 for a robot "
        "on another machine)",
    )
    g.add_argument(
        "--sensor-max-age",
        type=positive_float,
        default=MAX_AGE_S,
        metavar="S",
        help=f"an older sensor datagram is stale [s] (default: {MAX_AGE_S:g})",
    )
    g.add_argument(
        "--sensor-hold",
        type=nonnegative_float,
        default=HOLD_S,
        metavar="S",
        help="without fresh sensor datagrams, hold the last correction this long [s] "
        f"(default: {HOLD_S:g})",
    )
    g.add_argument(
        "--sensor-decay",
        type=positive_float,
        default=DECAY_S,
        metavar="S",
        help="then decay it to the open-loop plan with this time constant [s] "
        f"(default: {DECAY_S:g})",
    )
    g.add_argument(
        "--stabiliser-log",
        type=output_file((".csv",)),
        metavar="FILE.csv",
        help="write the stabiliser's terms at every tick it ran (docs/method.md §16.10) "
        "when the stream ends; needs --stabiliser on (default: not written)",
    )


SENSOR_PORT = 9872
"""Default UDP port of the sensor datagrams (frames 9870, commands 9871)."""


def run_stream(args: argparse.Namespace) -> int:
    from harmonic_gait.realtime.compliance import FeedforwardSource
    from harmonic_gait.realtime.online import JointSolver, OnlineGenerator, end_checks
    from harmonic_gait.realtime.streaming import Streamer, check_port, check_rate, check_seconds

    host, port = parse_host_port(args.to, "--to")
    check_rate(args.rate, source="--rate")
    check_port(args.command_port, field="command_port", allow_zero=True, source="--command-port")
    check_seconds("duration", args.duration, source="--duration")
    if args.steps is not None and args.steps < 0:
        raise ConfigError("--steps", "steps", args.steps, ">= 0")
    stabilised = args.stabiliser == "on"
    if args.stabiliser_log is not None and not stabilised:
        raise ConfigError(
            "--stabiliser-log", "stabiliser_log", str(args.stabiliser_log), "needs --stabiliser on"
        )
    if stabilised and not args.joints:
        raise ConfigError(
            "--stabiliser", "stabiliser", "on", "needs --joints (it corrects the joint angles)"
        )
    robot, gait = robot_and_gait(args)
    feedforward = feedforward_flag(args)
    if feedforward is None:
        feedforward = bool(gait.gait.feedforward) and args.joints
    if feedforward and not args.joints:
        raise ConfigError(
            "--feedforward", "feedforward", "on", "needs --joints (it offsets the joint angles)"
        )
    bound = cop_bound_of(args.cop_bound, gait)
    refilter = args.refilter == "on"
    if refilter and bound is None:
        raise ConfigError("--refilter", "refilter", "on", "needs --cop-bound (what it filters)")
    shifts = None
    if bound is not None:
        from harmonic_gait.realtime.filter_shift import FilterShiftLibrary, plan_filter_shifts

        first = plan_filter_shifts(robot, gait, bound, args.rate)
        commanded = "filtered while streaming" if refilter else "walks unfiltered (--refilter on)"
        print(
            f"dynamics filter: the CoM shifts of '{gait.gait.name}' within {bound * 100:g} cm "
            f"of the soles (planned CoP at most {first.cop_radius * 100:.2f} cm off), "
            f"filtered in {first.seconds:.1f} s; a commanded gait {commanded}",
            flush=True,
        )
        shifts = FilterShiftLibrary(first, robot.path if refilter else None)
    ik = JointSolver(robot, gait.gait.k_h)
    # every commanded step is IK-checked before it takes effect, joints sent or not
    with contextlib.ExitStack() as stack:
        stack.callback(end_checks)  # last: the worker's own exit would wait at idle priority
        if shifts is not None:
            stack.callback(shifts.close)  # its worker too
        gen = stack.enter_context(
            OnlineGenerator(
                gait,
                rate=args.rate,
                solver=ik if args.joints else None,
                checker=ik.checker,
                steps=args.steps,
                filter_shifts=shifts,
            )
        )
        source: FrameSource = gen
        stabilised_source = None
        if stabilised:
            stabilised_source = stack.enter_context(
                stabilised_stream(gen, robot, args, feedforward=feedforward)
            )
            source = stabilised_source
            if args.stabiliser_log is not None:
                # written as the stream ends, however it ends (Ctrl-C included)
                stack.callback(write_stabiliser_log, stabilised_source, args.stabiliser_log)
        elif feedforward:
            source = FeedforwardSource(gen, robot)
        stack.enter_context(flags_named(STREAM_FLAGS))
        stack.enter_context(realtime_warnings_to_stderr())
        gen.prepare_checks()  # start the checking worker before the first tick
        if shifts is not None:
            shifts.prepare()  # and the filtering one
        if not args.wait:
            gen.request("start")
        sensors = (
            f"; stabiliser on, sensors on UDP {stabilised_source.address[1]}"
            if stabilised_source is not None
            else ""
        )
        streamer = stack.enter_context(
            Streamer(
                source, host, port, args.rate, command_port=args.command_port,
                realtime=args.realtime,
            )
        )  # fmt: skip
        # the command port bound: the one asked for, or the system's pick for 0
        command_address = streamer.command_address
        print(
            f"streaming '{gait.gait.name}' at {args.rate:g} Hz to {host}:{port}"
            f"{' with joints' if args.joints else ''}"
            f"{' and the compliance feedforward' if feedforward else ''}; "
            f"commands on UDP {command_address[1] if command_address else args.command_port}"
            f"{sensors}",
            flush=True,
        )
        stats = streamer.run(duration=args.duration)
        # what the library filtered, read before the stack ends its worker
        filtered = shifts.summary() if shifts is not None and refilter else None
    print(stats.summary())
    if filtered is not None:
        print(filtered)
    if stabilised_source is not None:
        print(f"stabiliser: {stabilised_source.stats().summary()}")
    return 0


def stabilised_stream(
    gen: OnlineGenerator, robot: Robot, args: argparse.Namespace, *, feedforward: bool = False
) -> StabilisedSource:
    """The generator corrected by the robot file's stabiliser, run at the stream rate, fed
    by the sensor socket of the flags (a context manager closing the socket); with the
    feedforward gains when the drives have the compliance feedforward (docs/method.md
    §16.9)."""
    from harmonic_gait.control.stabiliser import Stabiliser, stabiliser_config
    from harmonic_gait.realtime.compliance import TickFeedforward
    from harmonic_gait.realtime.sensing import StabilisedSource

    config = stabiliser_config(robot).model_copy(update={"rate": float(args.rate)})
    if feedforward:
        config = config.with_feedforward()
    recorder = None
    if args.stabiliser_log is not None:
        from harmonic_gait.control.telemetry import StabiliserRecorder

        block = round(LOG_BLOCK_S * float(args.rate))
        recorder = StabiliserRecorder(block, robot.joint_names, config.contact_force)
    with blame_flags(SENSOR_FLAGS):
        return StabilisedSource(
            gen,
            Stabiliser(robot, config),
            recorder=recorder,
            listen=(args.sensor_host, args.sensor_port),
            max_age_s=args.sensor_max_age,
            hold_s=args.sensor_hold,
            decay_s=args.sensor_decay,
            feedforward=TickFeedforward(gen, robot) if feedforward else None,
        )


LOG_BLOCK_S = 10.0
"""Seconds of stream per block of the stabiliser's log (allocated when the last fills)."""


def write_stabiliser_log(source: StabilisedSource, path: Path) -> None:
    """Write ``source``'s stabiliser log to ``path`` (whole or not at all) and say so."""
    log = source.stabiliser_log()
    if log is not None:
        print(f"wrote {log.save(path)} ({len(log)} ticks)", flush=True)


SENSOR_FLAGS = {"sensor_port": "--sensor-port", "sensor_host": "--sensor-host"}
"""Library fields of the sensor socket and the flags that set them."""


def run_listen(args: argparse.Namespace) -> int:
    from harmonic_gait.realtime.streaming import Listener, check_port, check_seconds, resolve_host

    check_port(args.port, field="port", allow_zero=True, source="--port")
    resolve_host(args.host, source="--host")
    check_seconds("duration", args.duration, source="--duration")
    check_seconds("idle_timeout", args.idle_timeout, source="--idle-timeout")
    with flags_named(LISTEN_FLAGS), Listener(args.port, host=args.host) as listener:
        # the port bound: the one asked for, or the system's pick for 0
        print(f"listening on UDP {args.host}:{listener.address[1]}", flush=True)
        stats = listener.run(
            duration=args.duration,
            expect_joints=True if args.joints else None,
            idle_timeout=args.idle_timeout,
        )
    return 0 if stats.bad == 0 and stats.lost == 0 else 1
