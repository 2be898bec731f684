"""``hgait``: the command-line face of the library.

Each subcommand lives in :mod:`harmonic_gait.commands`; it parses, calls the library and
prints. A user's mistake prints one line and exits with code 2, without a traceback: a
flag the parser refuses (``hgait frames: error: argument --rate: ...``, checked before any
work starts, see :mod:`harmonic_gait.commands.common`), or a
:class:`~harmonic_gait.exceptions.HarmonicGaitError` found later (``hgait: error: ...``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from harmonic_gait import __version__
from harmonic_gait.commands import COMMAND_MODULES
from harmonic_gait.exceptions import HarmonicGaitError


class HgaitArgumentParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``hgait <cmd>: error: ...``, exit 2.

    argparse prints the usage before the message; here ``hgait <cmd> --help`` has it.
    Subparsers are made of the same class, so the rule holds for every subcommand.
    """

    def error(self, message: str) -> NoReturn:
        """Print ``<prog>: error: <message>`` on one line and exit with code 2."""
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``hgait`` argument parser with every subcommand registered."""
    parser = HgaitArgumentParser(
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
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a flag refused (message printed)
        return exc.code if isinstance(exc.code, int) else 2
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
    except OSError as exc:  # last line of defence: a path or address the parser let through
        print(f"hgait: error: {describe_os_error(exc)}", file=sys.stderr)
        return 2


def describe_os_error(exc: OSError) -> str:
    """One line for an operating-system error: the file (if any) and the reason."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is None:
        return f"{reason} ({type(exc).__name__})"
    return f"{exc.filename}: {reason}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
