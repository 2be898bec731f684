"""``hgait run``: the main job (the paper's gait end to end on the shipped robot)."""

from __future__ import annotations

import argparse

from harmonic_gait.commands.common import (
    add_gait_arguments,
    add_output_folder,
    add_robot_argument,
    robot_and_gait,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    summary = "the main job: a gait end to end, figures and summary"
    p = sub.add_parser("run", help=summary, description=summary)
    add_gait_arguments(p, steps=True)
    add_robot_argument(p)
    add_output_folder(p, default="results")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from harmonic_gait.pipeline import run_paper_job

    robot, gait = robot_and_gait(args)  # a preset scaled (§14)
    result = run_paper_job(args.out, gait=gait, robot=robot)
    for path in result.files:
        print(f"wrote {path}")
    return 0
