"""``hgait robustness``: bisect the pushes, slopes and model errors a walk survives
(docs/method.md §17)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import TYPE_CHECKING, Annotated

from pydantic import Field

from harmonic_gait.commands.common import (
    add_cop_bound_argument,
    add_feedforward_argument,
    add_gait_arguments,
    add_output_folder,
    add_robot_argument,
    blame_flags,
    cop_bound_of,
    feedforward_flag,
    positive_float,
    positive_int,
    robot_and_gait,
    value_type,
)
from harmonic_gait.sim.robustness_settings import LIMITS, MODES, PUSHED_STEP, RobustnessSettings

if TYPE_CHECKING:
    from pathlib import Path

    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.sim.robustness import RobustnessReport

_DEFAULTS = RobustnessSettings()

_FLAGS = {
    "steps": "--steps",
    "push_duration": "--push-duration",
    "impulse_max": "--impulse-max",
    "impulse_tolerance": "--impulse-tol",
    "slope_max": "--slope-max",
    "slope_tolerance": "--slope-tol",
    "scale_min": "--scale-min",
    "scale_max": "--scale-max",
    "scale_tolerance": "--scale-tol",
    "jobs": "--jobs",
    "limits": "--limits",
}
"""The flag of each :class:`RobustnessSettings` field (and ``jobs``)."""

_HELP = {
    "push_duration": ("S", "how long each push lasts [s]"),
    "impulse_max": ("NS", "the largest push impulse tried [N s]"),
    "impulse_tolerance": ("NS", "bisection tolerance of the impulse [N s]"),
    "slope_max": ("DEG", "the steepest slope tried, up and down [deg]"),
    "slope_tolerance": ("DEG", "bisection tolerance of the slope [deg]"),
    "scale_min": ("F", "the smallest mass and drive-gain factor tried, 0 < F < 1"),
    "scale_max": ("F", "the largest mass and drive-gain factor tried, F > 1"),
    "scale_tolerance": ("F", "bisection tolerance of the factors"),
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    summary = (
        "bisect the largest push, the steepest slopes and the mass and drive-gain ranges "
        "a walk survives, open loop and stabilised"
    )
    p = sub.add_parser(
        "robustness",
        help=summary,
        description=summary[0].upper() + summary[1:] + ". Writes robustness.json, "
        "robustness.md, robustness_cases.json (every simulation) and robustness.png into "
        "--out. Survived: the short walk runs to its planned end without a fall.",
    )
    add_gait_arguments(p, steps=False)
    p.add_argument(
        "--steps",
        type=value_type(Annotated[int, Field(ge=PUSHED_STEP)]),
        default=_DEFAULTS.steps,
        metavar="N",
        help=f"steady steps of the short walk, >= {PUSHED_STEP} (step {PUSHED_STEP} is "
        f"pushed) (default: {_DEFAULTS.steps})",
    )
    add_robot_argument(p)
    add_output_folder(p, required=True)
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=1,
        metavar="J",
        help="worker processes, each running whole bisections (default: 1)",
    )
    p.add_argument(
        "--mode",
        choices=("both", *MODES),
        default="both",
        help="run the open loop, the stabilised walk (the robot file's [stabiliser], "
        "docs/method.md §16) or both (default: both)",
    )
    add_feedforward_argument(p, "command the drives of both modes with the compliance feedforward")
    add_cop_bound_argument(p, "plan the walk of both modes through the dynamics filter")
    p.add_argument(
        "--limits",
        nargs="+",
        choices=tuple(LIMITS),
        default=list(LIMITS),
        metavar="LIMIT",
        help="the limits to search, one or more of "
        + ", ".join(f"{name} ({', '.join(parts)})" for name, parts in LIMITS.items())
        + "; the others are null in robustness.json (default: all)",
    )
    g = p.add_argument_group("bisection bounds and tolerances")
    for name, (metavar, text) in _HELP.items():
        g.add_argument(
            _FLAGS[name],
            dest=name,
            type=positive_float,
            default=getattr(_DEFAULTS, name),
            metavar=metavar,
            help=f"{text} (default: {getattr(_DEFAULTS, name):g})",
        )
    p.add_argument(
        "--falls",
        action="store_true",
        help="simulate each search's first failed value again and write that walk into "
        "--out/falls/MODE/PART-KEY/ as hgait simulate does (summary, series, figures; the "
        "stabiliser's log and figure in closed loop, docs/method.md §16.10) (default: off)",
    )
    p.add_argument(
        "--format", choices=("png", "svg"), default="png", help="figure format (default: png)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from harmonic_gait.sim.robustness import robustness
    from harmonic_gait.viz.progress import progress_bar
    from harmonic_gait.viz.sim_plots import plot_robustness

    with blame_flags(_FLAGS):
        settings = RobustnessSettings(
            steps=args.steps,
            limits=tuple(dict.fromkeys(args.limits)),
            feedforward=feedforward_flag(args),
            **{name: getattr(args, name) for name in _HELP},
        )
    _, gait = robot_and_gait(args)  # the workers load the robot from its file
    settings = replace(settings, cop_bound=cop_bound_of(args.cop_bound, gait))
    bar = progress_bar(unit="bisection", desc="robustness", leave=False)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        report = robustness(
            gait,
            args.robot,
            settings=settings,
            jobs=args.jobs,
            modes=MODES if args.mode == "both" else (args.mode,),
            progress=progress,
        )
    finally:
        bar.close()
    written = report.save(args.out)
    written.append(plot_robustness(report, args.out / f"robustness.{args.format}"))
    print(report.markdown().rstrip())
    for path in written:
        print(f"wrote {path}")
    if args.falls:
        write_falls(gait, args.robot, report, args.out / "falls", args.format)
    return 0


def write_falls(
    gait: Gait, robot: Path | None, report: RobustnessReport, out: Path, ext: str
) -> None:
    """Each search's first fall, simulated again (:func:`replay_falls`), into
    ``out/MODE/PART-KEY/``: what ``hgait simulate`` writes (``summary.json``, the series,
    the figures; in closed loop ``stabiliser.csv`` and its figure); one line printed each."""
    from harmonic_gait.sim.robustness import replay_falls
    from harmonic_gait.viz.sim_plots import plot_walk_figures

    for fall in replay_falls(gait, robot, report):
        folder = out / fall.name
        folder.mkdir(parents=True, exist_ok=True)
        fall.result.save(folder)
        plot_walk_figures(fall.result, folder, ext=ext)
        what = str(fall.result.fall) if fall.result.fall else "no fall (not repeatable?)"
        print(f"wrote {folder} ({fall.search.key} {fall.value:g}: {what})")
