"""``hgait``: the command-line face of the library.

Each subcommand lives in :mod:`harmonic_gait.commands`; it parses, calls the library and
prints. A user's mistake (:class:`~harmonic_gait.exceptions.HarmonicGaitError`) prints one
line ``hgait: error: ...`` and exits with code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from harmonic_gait import __version__
from harmonic_gait.commands import COMMAND_MODULES
from harmonic_gait.exceptions import HarmonicGaitError


def build_parser() -> argparse.ArgumentParser:
    """The ``hgait`` argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="hgait",
        description="Design, check and tune biped walking gaits built of harmonic elements.",
    )
    parser.add_argument("--version", action="version", version=f"hgait {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"harmonic_gait.commands.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hgait`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HarmonicGaitError as exc:
        print(f"hgait: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hgait: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. ``hgait info | head -1``: the reader has gone
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
