"""Arguments shared by the subcommands: which gait, overrides, steps, rate."""

from __future__ import annotations

import argparse
from pathlib import Path

from harmonic_gait.gait.gaitfile import Gait, load_gait, load_preset, parse_override, preset_names


def add_gait_arguments(parser: argparse.ArgumentParser, *, steps: bool = True) -> None:
    """``(--preset NAME | --gait FILE) [--set KEY=VALUE ...] [--steps N] [--rate HZ]``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--preset",
        metavar="NAME",
        help=f"a shipped gait ({', '.join(preset_names())}); default: paper",
    )
    group.add_argument("--gait", metavar="FILE", type=Path, help="a gait file (TOML)")
    parser.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        dest="overrides",
        help="override a gait key, e.g. --set speed=0.1 or --set timing.lift.t_b=2.3",
    )
    if steps:
        parser.add_argument("--steps", type=int, metavar="N", help="steady steps (default: gait)")
        parser.add_argument("--rate", type=float, metavar="HZ", help="frame rate (default: gait)")


def gait_from_args(args: argparse.Namespace) -> Gait:
    """The gait the arguments name, with ``--set`` overrides (and ``--steps``/``--rate``)."""
    overrides = dict(parse_override(text) for text in args.overrides)
    if getattr(args, "steps", None) is not None:
        overrides["steps"] = args.steps
    if getattr(args, "rate", None) is not None:
        overrides["rate"] = args.rate
    if args.gait is not None:
        return load_gait(args.gait, overrides)
    return load_preset(args.preset or "paper", overrides)


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    """``--robot FILE`` (default: the shipped laboratory biped)."""
    parser.add_argument(
        "--robot",
        metavar="FILE",
        type=Path,
        help="robot file (TOML); default: the shipped laboratory biped",
    )
