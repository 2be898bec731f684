"""``hgait stream`` and ``hgait listen``: real-time frames over UDP (SPEC section 10).

The datagram format and the command protocol are in ``docs/streaming.md``.
"""

from __future__ import annotations

import argparse

from harmonic_gait.commands.common import add_gait_arguments, add_robot_argument, gait_from_args
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
from harmonic_gait.realtime.streaming import listen, stream
from harmonic_gait.robot.robotfile import load_robot


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError("--to", "HOST:PORT", text, "expected e.g. 127.0.0.1:9870")
    return host, int(port)


def add_parser(sub: argparse._SubParsersAction) -> None:
    summary = "walk online and stream frames over UDP (method §10)"
    p = sub.add_parser("stream", help=summary, description=summary)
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
    p.add_argument("--realtime", action="store_true", help="try SCHED_FIFO for the loop")
    p.set_defaults(func=run_stream)

    summary = "receive, decode and check a frame stream (docs/streaming.md)"
    p = sub.add_parser("listen", help=summary, description=summary)
    p.add_argument("--port", type=int, required=True, metavar="PORT", help="UDP port to listen on")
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


def run_stream(args: argparse.Namespace) -> int:
    host, port = _host_port(args.to)
    gait = gait_from_args(args)
    # the IK checks every commanded step before it takes effect, joints sent or not
    ik = JointSolver(load_robot(args.robot), gait.gait.k_h)
    gen = OnlineGenerator(
        gait,
        rate=args.rate,
        solver=ik if args.joints else None,
        checker=ik.check,
        steps=args.steps,
    )
    if not args.wait:
        gen.request("start")
    print(
        f"streaming '{gait.gait.name}' at {args.rate:g} Hz to {host}:{port}"
        f"{' with joints' if args.joints else ''}; commands on UDP {args.command_port}"
    )
    stats = stream(
        gen,
        host,
        port,
        args.rate,
        command_port=args.command_port,
        duration=args.duration,
        realtime=args.realtime,
    )
    print(stats.summary())
    return 0


def run_listen(args: argparse.Namespace) -> int:
    stats = listen(
        args.port,
        host=args.host,
        duration=args.duration,
        expect_joints=True if args.joints else None,
        idle_timeout=args.idle_timeout,
    )
    return 0 if stats.bad == 0 and stats.lost == 0 else 1
