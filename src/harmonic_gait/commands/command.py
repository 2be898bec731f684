"""``hgait command HOST:PORT COMMAND``: send one command to a running stream.

The client side of the command protocol of ``docs/streaming.md`` section 3, so that a
fresh machine needs no netcat. It prints the reply and exits 2 on an ``error`` reply.
"""

from __future__ import annotations

import argparse

from harmonic_gait.commands.stream import parse_host_port
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.realtime.protocol import COMMANDS, CommandError, parse_command


def add_parser(sub: argparse._SubParsersAction) -> None:
    summary = "send one command to a running 'hgait stream' and print its reply"
    p = sub.add_parser("command", help=summary, description=summary + " (docs/streaming.md)")
    p.add_argument(
        "address",
        metavar="HOST:PORT",
        help="the stream's command socket, e.g. 127.0.0.1:9871 (required)",
    )
    p.add_argument(
        "line",
        metavar="COMMAND",
        help=f"e.g. 'speed 0.1' or 'stats'; one of: {', '.join(COMMANDS)} (required)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="how long to wait for the reply [s] (default: 2)",
    )
    p.set_defaults(func=run_command)


def run_command(args: argparse.Namespace) -> int:
    from harmonic_gait.realtime.streaming import check_seconds, send_command

    host, port = parse_host_port(args.address, "HOST:PORT")
    try:
        parse_command(args.line)  # the stream would refuse it too; no datagram needed
    except CommandError as exc:
        raise ConfigError("COMMAND", "command", args.line, str(exc)) from None
    check_seconds("timeout", args.timeout, source="--timeout")
    reply = send_command(host, port, args.line, timeout=args.timeout)
    print(reply)
    return 2 if reply.startswith("error") else 0
