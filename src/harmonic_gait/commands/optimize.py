"""``hgait optimize``: tune a gait against the foot moments (docs/method.md §8)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from harmonic_gait.commands.common import add_output_folder
from harmonic_gait.exceptions import ConfigError

if TYPE_CHECKING:
    from harmonic_gait.tune.study import StudySpec


def add_parser(sub: argparse._SubParsersAction) -> None:
    from harmonic_gait.tune.study import study_preset_names

    shipped = ", ".join(study_preset_names())
    p = sub.add_parser(
        "optimize",
        help="tune a gait against the foot moments (Optuna; resumable, parallel)",
        description=(
            "Run or resume the study of a study file (TOML): every finished trial is kept in "
            "the storage, so the same command continues a killed run. Writes best_gait.toml, "
            "report.md and trials.csv into --out."
        ),
    )
    p.add_argument(
        "study",
        nargs="?",
        help=f"study file (TOML), or the name of a shipped study ({shipped}) (default: --preset-study)",
    )
    p.add_argument(
        "--preset-study",
        metavar="NAME",
        help=f"run a shipped study ({shipped}) (default: the STUDY argument)",
    )
    add_output_folder(p, required=True)
    p.add_argument(
        "--trials",
        type=int,
        metavar="N",
        help="budget of finished trials (default: the study file's)",
    )
    p.add_argument(
        "--jobs", type=int, default=1, metavar="J", help="worker processes (default: 1)"
    )
    p.add_argument(
        "--storage",
        metavar="URL",
        help="Optuna RDB storage: sqlite:///study.db (default: OUT/study.db) or "
        "postgresql+psycopg2://user:pw@host:port/db to share a study between machines",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true", help="no report.md and figures")
    p.set_defaults(func=run_optimize)


def study_from_args(args: argparse.Namespace) -> StudySpec:
    """The study a command line names: a file, a shipped name, or ``--preset-study``."""
    from harmonic_gait.tune.study import load_study, load_study_preset

    if args.preset_study and args.study:
        raise ConfigError(
            "hgait optimize", "study", args.study, "give a study file or --preset-study, not both"
        )
    name = args.preset_study
    if (
        name is None
        and args.study is not None
        and not Path(args.study).exists()
        and not args.study.endswith(".toml")
    ):
        name = args.study
    if name is not None:
        return load_study_preset(name)
    if args.study is None:
        raise ConfigError("hgait optimize", "study", None, "a study file, or --preset-study paper")
    return load_study(args.study)


def command_line() -> str | None:
    """``hgait ...`` as typed, when run from the ``hgait`` script (for best_gait.toml)."""
    if Path(sys.argv[0]).name in ("hgait", "hgait.exe"):
        return shlex.join(["hgait", *sys.argv[1:]])
    return None


def run_optimize(args: argparse.Namespace) -> int:
    from harmonic_gait.tune.optimize import check_run, default_storage, optimise, redact_url

    study = study_from_args(args)
    url = args.storage or default_storage(args.out)
    budget = study.trials if args.trials is None else args.trials
    # every argument is checked before anything (folder, database) is created
    check_run(study, out=args.out, storage=url, trials=budget, jobs=args.jobs)
    print(
        f"study '{study.name}' ({study.source}): {len(study.parameters)} parameters, "
        f"{study.sampler}, objective {study.objective}, {study.steps} steady steps per trial, "
        f"budget {budget} trials, {args.jobs} job(s); storage {redact_url(url)}",
        flush=True,
    )
    result = optimise(
        study,
        out=args.out,
        storage=url,
        trials=args.trials,
        jobs=args.jobs,
        progress=not args.no_progress,
        report=not args.no_report,
        command=command_line(),
    )
    c = result.counts
    print(
        f"{c.finished} trials finished ({c.complete} feasible, {c.pruned} infeasible, "
        f"{c.failed} failed or lost) in {result.wall_time:.1f} s"
    )
    print(
        f"starting gait: {result.start_value:.4g}; best: {result.best_value:.4g} "
        f"(trial {result.best_number}, {result.ratio:.3f} of the start)"
    )
    for path in result.files:
        print(f"wrote {path}")
    return 0
