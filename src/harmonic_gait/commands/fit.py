"""``hgait fit`` and ``hgait compare``: gaits from the simplified model (docs/method.md §7–9)."""

from __future__ import annotations

import argparse
import json
from typing import Annotated

from pydantic import Field

from harmonic_gait.commands.common import (
    add_gait_arguments,
    add_output_file,
    add_output_folder,
    add_robot_argument,
    checked_by,
    gait_from_args,
    nonnegative_float,
    nonnegative_int,
    robot_and_gait,
    value_type,
)
from harmonic_gait.gait.gaitfile import parse_override, preset_names
from harmonic_gait.io import FIGURE_SUFFIXES, GAIT_SUFFIXES, JSON_SUFFIXES, write_text_atomic


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit",
        help="fit harmonic elements to the simplified model (LIP) at a speed and step",
        description=(
            "Least-squares fit of the element parameters of a steady module to the periodic "
            "linear-inverted-pendulum module at the gait's speed and step, then of the start "
            "and stop modules to the pendulum's whole walk from rest to rest "
            "(docs/method.md §9.5). Set the speed and step with --set speed=V --set "
            "step_length=L; the CoM height comes from --robot's file if given (unless --set "
            "com_height=...), else from the base gait."
        ),
    )
    add_gait_arguments(p, steps=False)
    add_robot_argument(p)
    add_output_file(p, "gait file to write", GAIT_SUFFIXES, required=True)
    add_output_file(p, "figure of the fit", FIGURE_SUFFIXES, flags=("--plot",), default="none")
    add_output_file(
        p, "fit summary (residuals, status)", JSON_SUFFIXES, flags=("--json",), default="none"
    )
    p.add_argument(
        "--layers",
        type=value_type(Annotated[int, Field(ge=0, le=4)]),
        default=2,
        metavar="N",
        help="zero-net element pairs on com_x, com_y, 0-4 (default: 2)",
    )
    p.add_argument(
        "--zmp-inset",
        type=nonnegative_float,
        default=0.0,
        metavar="M",
        help="pendulum ZMP inset [m] (default: 0)",
    )
    p.add_argument(
        "--modules",
        type=checked_by(_fit_modules),
        default="start,steady,stop",  # argparse parses a string default with the type
        metavar="LIST",
        help="comma-separated modules to fit, among start,steady,stop and with steady "
        "('steady' alone: the steady-only fit, whose start module has no layers of its "
        "own) (default: start,steady,stop)",
    )
    p.set_defaults(func=run_fit)

    p = sub.add_parser(
        "compare",
        help="simulate gaits side by side: foot moments, ZMP margin, speed, falls",
        description=(
            "Each GAIT is a gait file, a preset "
            f"({', '.join(preset_names())}), 'fitted' (the harmonic fit of the simplified "
            "model at the base gait's speed and step on the robot) or 'zmp' (the "
            "simplified model's trajectories used directly). The base gait of 'fitted' and "
            "'zmp' is --preset/--gait (default: paper)."
        ),
    )
    p.add_argument("gaits", nargs="+", metavar="GAIT", help="gait file, preset, fitted or zmp")
    add_gait_arguments(p, steps=False)
    add_robot_argument(p)
    p.add_argument(
        "--steps", type=nonnegative_int, default=10, metavar="N", help="steady steps (default: 10)"
    )
    add_output_folder(p, "folder of compare.png/.json/.csv", default_help="print the table only")
    p.set_defaults(func=run_compare)
    add_lipm_parser(sub)


def add_lipm_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lipm",
        help="the simplified model's walk (LIP, method §9) drawn like the paper's Figs. 3 and 4",
        description="The simplified model's walk (LIP, docs/method.md §9) drawn like the "
        "paper's Figs. 3 and 4.",
    )
    add_gait_arguments(p)
    add_output_file(p, "figure", FIGURE_SUFFIXES, required=True)
    p.add_argument(
        "--preview", action="store_true", help="draw Kajita's preview control over it too"
    )
    p.set_defaults(func=run_lipm)


def run_lipm(args: argparse.Namespace) -> int:
    from harmonic_gait.simplified.compare import lipm_walk_for
    from harmonic_gait.simplified.lipm import plot_lipm

    gait = gait_from_args(args)
    walk = lipm_walk_for(gait)
    preview = walk.preview(0.005) if args.preview else None
    sole = (gait.gait.foot_length, gait.gait.foot_width)
    path = plot_lipm(walk, args.output, preview=preview, foot_size=sole)
    if preview is not None:
        print(f"preview control: max ZMP tracking error {1e3 * preview.max_zmp_error():.2f} mm")
    print(f"wrote {path}")
    return 0


def _fit_modules(text: str) -> tuple[str, ...]:
    from harmonic_gait.simplified.arguments import fit_modules

    return fit_modules([name.strip() for name in text.split(",")])


def run_fit(args: argparse.Namespace) -> int:
    from harmonic_gait.simplified.fit import fit_gait, plot_fit

    robot, base = robot_and_gait(args)  # a preset scaled (§14)
    overrides = dict(parse_override(text) for text in args.overrides)
    com_height = base.gait.com_height if "com_height" in overrides else None
    fit = fit_gait(
        base,
        com_height=com_height,
        robot=robot,
        layers=args.layers,
        zmp_inset=args.zmp_inset,
        modules=args.modules,
    )
    fit.save(args.output)
    p = fit.gait.gait
    print(
        f"fit of the pendulum ({', '.join(fit.modules)}): v = {p.speed:g} m/s, "
        f"L = {p.step_length:g} m, "
        f"z_c = {p.com_height:g} m, module {p.module_duration:.4g} s, "
        f"{fit.layers} layer pair(s) on com_x and com_y"
    )
    print(fit.format_residuals())
    print(
        f"com_shift = {p.com_shift:.4f} m, com_lead = {p.com_lead:.4f} m, "
        f"lift_height = {p.lift_height:.4f} m"
    )
    print(f"wrote {args.output}")
    if args.plot is not None:
        print(f"wrote {plot_fit(fit, args.plot)}")
    if args.json is not None:
        write_text_atomic(args.json, json.dumps(fit.summary(), indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    from harmonic_gait.simplified.compare import compare_gaits

    robot, base = robot_and_gait(args)  # a preset scaled (§14)
    specs = [g for g in args.gaits]
    table = compare_gaits(
        specs,
        robot=robot,
        steps=args.steps,
        base=base,
        log=lambda msg: print(msg, flush=True),
    )
    print(table.format())
    if args.out is not None:
        for path in table.save(args.out):
            print(f"wrote {path}")
    return 0


__all__ = ["add_parser"]
