"""``hgait design``: the gait designer in the browser (docs/method.md §1-§8)."""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import sys
from pathlib import Path

from harmonic_gait.commands.common import (
    add_gait_arguments,
    add_robot_argument,
    output_file,
    port_number,
    robot_and_gait,
)
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.io import GAIT_SUFFIXES

LOOPBACK = "127.0.0.1"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "design",
        help="serve the gait designer page (controls, 3-D replay, plots, simulation)",
        description=(
            "Serve the gait designer on http://HOST:PORT. It listens on 127.0.0.1; any other "
            "address must be named with --host, and the page has no authentication."
        ),
    )
    add_gait_arguments(p)
    add_robot_argument(p)
    p.add_argument("--port", type=port_number, default=8080, help="TCP port (default: 8080)")
    p.add_argument(
        "--host",
        default=LOOPBACK,
        help="address to listen on; any other is reachable by anyone on the network and "
        "the page has no authentication (default: 127.0.0.1)",
    )
    p.add_argument(
        "--file",
        type=output_file(GAIT_SUFFIXES),
        default=Path("design.toml"),
        help="gait file that Save writes and Load reads; editable on the page "
        "(default: design.toml)",
    )
    p.set_defaults(func=run_design)


def check_host(host: str) -> bool:
    """Whether ``host`` is a loopback address (``False``: warn, the page is open to others).

    Raises:
        ConfigError: ``host`` is not an IP address or ``localhost``.
    """
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        raise ConfigError(
            "--host", "host", host, "expected an IP address such as 127.0.0.1 or 0.0.0.0"
        ) from None


def run_design(args: argparse.Namespace) -> int:
    if not check_host(args.host):
        print(
            f"hgait: warning: listening on {args.host}: anyone who can reach this address "
            "can use the page; it has no authentication",
            file=sys.stderr,
        )
    from harmonic_gait.design.app import DesignApp
    from harmonic_gait.design.session import DesignSession

    robot, gait = robot_and_gait(args)
    session = DesignSession(gait, robot)
    app = DesignApp(session, host=args.host, port=args.port, gait_path=args.file)
    url = f"http://{args.host}:{app.server.get_port()}"
    print(f"hgait design: serving the designer on {url} (Ctrl-C stops)", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        app.serve_forever()
    return 0
