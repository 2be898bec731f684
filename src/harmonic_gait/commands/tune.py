"""``hgait tune``: a gait tuned for a robot and a speed (docs/method.md §15)."""

from __future__ import annotations

import argparse
from typing import Annotated

from pydantic import Field

from harmonic_gait.commands.common import (
    add_output_folder,
    input_file,
    nonnegative_int,
    positive_float,
    positive_int,
    value_type,
)
from harmonic_gait.commands.optimize import command_line


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune",
        help="tune a gait for a robot and a speed: simplified-model fit, then CMA-ES on the "
        "detailed model over the whole walk (resumable)",
        description=(
            "The paper's method for a robot and a speed: the paper preset on the robot, "
            "the harmonic fit of the simplified model (LIP) as the initial parameters, "
            "then CMA-ES on the detailed model, first to a walk without a fall and with "
            "the ZMP on the sole over the whole walk, then against the peak whole-walk "
            "foot moment (docs/method.md §15). Every trial is kept in the storage: the "
            "same command continues a killed run. Writes gait.toml, report.md and its "
            "figures into --out."
        ),
    )
    p.add_argument(
        "--robot", metavar="FILE", type=input_file, required=True, help="robot file (TOML)"
    )
    p.add_argument(
        "--speed", type=positive_float, required=True, metavar="V", help="mean speed [m/s]"
    )
    p.add_argument(
        "--step-length",
        type=positive_float,
        metavar="L",
        help="step length [m] (default: the paper preset's, 0.4)",
    )
    budget = p.add_mutually_exclusive_group()
    budget.add_argument(
        "--trials",
        type=positive_int,
        metavar="N",
        help="budget of finished trials over both stages; a run again continues to it "
        "(default: 100)",
    )
    budget.add_argument(
        "--minutes",
        type=positive_float,
        metavar="M",
        help="wall-time budget of this run [min], the fit included, instead of --trials; "
        "not reproducible (default: none, --trials)",
    )
    p.add_argument(
        "--jobs", type=positive_int, default=1, metavar="J", help="worker processes (default: 1)"
    )
    p.add_argument(
        "--steps",
        type=positive_int,
        default=4,
        metavar="N",
        help="steady steps simulated per trial (default: 4)",
    )
    p.add_argument(
        "--seed", type=nonnegative_int, default=1, metavar="S", help="CMA-ES seed (default: 1)"
    )
    p.add_argument(
        "--stabiliser",
        choices=("on", "off"),
        default="off",
        help="simulate every trial with the robot file's [stabiliser] in the loop "
        "(docs/method.md §16.7); off tunes open loop, the paper's method (default: off)",
    )
    p.add_argument(
        "--feedforward",
        choices=("on", "off"),
        default="off",
        help="command the drives of every trial with the compliance feedforward "
        "(docs/method.md §7.10); the tuned gait then says feedforward = true (default: off, "
        "the planned angles)",
    )
    p.add_argument(
        "--name",
        type=value_type(Annotated[str, Field(min_length=1, max_length=200)]),
        metavar="NAME",
        help="gait.name of the tuned gait (default: <robot>-v<speed>)",
    )
    add_output_folder(p, required=True)
    p.add_argument(
        "--storage",
        metavar="URL",
        help="Optuna RDB storage (default: OUT/study.db); see hgait optimize",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run_tune)


def run_tune(args: argparse.Namespace) -> int:
    from harmonic_gait.tune.optimize import check_storage_url
    from harmonic_gait.tune.tuning import tune_gait

    if args.storage is not None:
        check_storage_url(args.storage)
    result = tune_gait(
        args.robot,
        args.speed,
        out=args.out,
        step_length=args.step_length,
        trials=args.trials,
        minutes=args.minutes,
        jobs=args.jobs,
        steps=args.steps,
        seed=args.seed,
        stabiliser=args.stabiliser == "on",
        feedforward=args.feedforward == "on",
        name=args.name,
        storage=args.storage,
        progress=not args.no_progress,
        command=command_line(),
        log=lambda msg: print(msg, flush=True),
    )
    r1, r2 = result.feasibility, result.criterion
    print(
        f"{result.trials} trials in {result.wall_time:.1f} s: stage 1 reached a feasible walk "
        f"at trial {r1.best_number}; stage 2 best {r2.best_value:.4g} N·m "
        f"(trial {r2.best_number}, {r2.ratio:.3f} of its start)"
    )
    for path in result.files:
        print(f"wrote {path}")
    return 0


__all__ = ["add_parser"]
