"""A gait tuned for a robot and a speed: the paper's whole method in one call (docs/method.md §15).

:func:`tune_gait` runs the method of the paper for a robot and a walking speed:

1. **Initial parameters from the simplified model.** The ``paper`` preset is scaled to
   the robot (:func:`initial_base`, docs/method.md §14) at the requested speed and step,
   and the harmonic fit of the linear inverted pendulum
   (:func:`~harmonic_gait.simplified.fit.fit_gait`, docs/method.md §9.5) gives the element
   parameters of the start, steady and stop modules at that speed:
   ``initial_gait.toml``.
2. **A walk that stands up.** Stage one is a CMA-ES study on the detailed model whose
   value is the *feasibility deficit* of the whole walk (:func:`feasibility_deficit`):
   zero for a walk without a fall whose ZMP stays on the sole over the whole walk, in
   (0, 1] for a walk that stands but tips a foot, above 1 for a fall (the earlier, the
   larger). It stops at the first walk with no deficit.
3. **The criterion.** Stage two is a CMA-ES study from that walk minimising the peak
   horizontal foot moment of the whole walk (first planned lift-off to last planned
   touch-down, start, steady and stop modules, single and double support), a fall or a
   negative whole-walk ZMP margin being infeasible (docs/method.md §8.6).

Both stages are ordinary studies (:mod:`harmonic_gait.tune.study`, written to
``study-feasibility.toml`` and ``study.toml`` in the output folder, so ``hgait optimize``
can run them too) in one Optuna storage, run by :func:`~harmonic_gait.tune.optimize.optimise`
with its workers: a killed tune continues where it stopped when run again with the same
output folder. The searched parameters are :func:`tune_parameters`.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import tomli_w

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.gaitfile import Gait, load_gait, load_preset
from harmonic_gait.io import check_output_folder, write_text_atomic
from harmonic_gait.robot.robotfile import LAB_BIPED, load_robot
from harmonic_gait.sim.criteria import Windows, zmp_margin
from harmonic_gait.tune.objective import (
    Evaluation,
    criterion_value,
    simulate_study_walk,
    simulation_evaluation,
)
from harmonic_gait.tune.study import Criterion, StudySpec, load_study

if TYPE_CHECKING:
    from harmonic_gait.robot.robotfile import Robot
    from harmonic_gait.robot.scaling import ScaledGait
    from harmonic_gait.sim.simulation import SimulationResult
    from harmonic_gait.tune.optimize import OptimisationResult

WHOLE_WALK: Final = Criterion("peak", "whole_walk")
"""What stage two minimises: the peak horizontal foot moment of the whole walk [N·m]."""

TUNED_WINDOWS: Final[tuple[str, ...]] = (
    "com_forward",
    "com_sideways",
    "lift",
    "transfer",
    "lower_fast",
    "lower_slow",
    "tilt",
    "tilt_return",
    "com_return",
)
"""The generated windows whose ``t_b`` and ``T`` are searched (every one but ``turn``,
which straight walking does not generate)."""

WINDOW_SHIFT: Final = 0.08
"""How far a window's start may move, as a fraction of the module duration."""

WINDOW_STRETCH: Final = 0.3
"""How much a window's duration may shrink or grow, as a fraction of itself."""

START_CORRECTIONS: Final[tuple[tuple[str, str], ...]] = (
    ("com_x_start", "com_x"),
    ("com_y_start", "com_y"),
)
"""Corrective CoM elements layered on the start module (name, component); zero at first."""

MAX_TRIALS: Final = 1_000_000
"""The budget of a run bounded by ``minutes`` only (a study's largest budget)."""

FEASIBILITY_OBJECTIVE: Final = "harmonic_gait.tune.tuning:feasibility_objective"
"""Stage one's objective, by the name a study file gives it."""

CRITERION_OBJECTIVE: Final = "harmonic_gait.tune.tuning:whole_walk_objective"
"""Stage two's objective, by the name a study file gives it."""

EDGE_PENALTY_NM: Final = 5000.0
"""What :func:`edge_penalised_objective` adds per unit share of the whole walk's single
support spent on a sole edge [N·m] (one 1-ms sample of 4 steady steps: about 4 N·m)."""

SPEED_TOLERANCE: Final = 0.05
"""Largest relative error of the measured steady mean speed a tuned walk may have."""


# ---------------------------------------------------------------------------------------
# stage one: the feasibility deficit
# ---------------------------------------------------------------------------------------


def speed_error(result: SimulationResult, speed: float) -> float:
    """Relative error of the measured steady mean speed (docs/method.md §8.3) against the
    planned ``speed`` [m/s]: :math:`|\\bar v / v - 1|` (NaN when no steady step was
    completed)."""
    return abs(result.criteria.mean_speed / speed - 1.0)


def unwalked_fraction(result: SimulationResult) -> float:
    """The part of the planned walk a fall left undone, :math:`(T_{plan} - t_{fall}) /
    T_{plan}` in [0, 1] (0 without a fall)."""
    if result.fall is None:
        return 0.0
    return max(0.0, result.duration - result.fall.time) / result.duration


def tipping_fraction(result: SimulationResult, foot_size: tuple[float, float]) -> float:
    """Share of the whole walk's single-support samples whose ZMP margin
    (docs/method.md §8.4) is below zero, for a sole ``foot_size`` (length, width) [m]:
    how long the support foot stood on a sole edge (0 without single support)."""
    series = result.series
    windows = Windows.of(series, result.walk, result.simulated_time)
    rows = np.arange(len(series))
    judged = windows.single_support & windows.walk
    margin = zmp_margin(series.cop[rows, windows.support], foot_size)[judged]
    return float(np.mean(margin < 0.0)) if margin.size else 0.0


def feasibility_deficit(
    result: SimulationResult, foot_size: tuple[float, float], speed: float
) -> float:
    """How far a simulated walk is from feasible (dimensionless; 0 when feasible).

    .. math::

        d = \\begin{cases}
        1 + (T_{plan} - t_{fall}) / T_{plan} & \\text{a fall at } t_{fall} \\\\
        \\min\\bigl(1,\\ f_{edge} + \\max(0, |\\bar v / v - 1| - \\epsilon_v)\\bigr)
            & \\text{no fall}
        \\end{cases}

    with :math:`T_{plan}` the planned duration [s], :math:`f_{edge}` the share of the
    whole walk's single support spent with a negative ZMP margin
    (:func:`tipping_fraction`: a tipping foot rests on its sole edge, so the margin
    itself barely changes with how badly it tips, while the time on the edge does),
    :math:`\\bar v` the measured steady mean speed and :math:`v` the planned one [m/s],
    :math:`\\epsilon_v` = :data:`SPEED_TOLERANCE`. A fall is worse than any tipping foot
    or slow walk, and a later fall better than an earlier one.
    """
    if result.fall is not None:
        return 1.0 + unwalked_fraction(result)
    tipping = tipping_fraction(result, foot_size)
    error = speed_error(result, speed)
    off_speed = error - SPEED_TOLERANCE if error > SPEED_TOLERANCE else 0.0
    return min(1.0, tipping + off_speed)


def feasibility_objective(gait: Gait, study: StudySpec) -> Evaluation:
    """Stage one's objective: the walk's :func:`feasibility_deficit` as its value.

    Every simulated walk gets a value (a fall ranks by its time), so that CMA-ES can move
    toward walks that stand; gaits the generator refuses or IK cannot reach stay
    infeasible (:func:`~harmonic_gait.tune.objective.evaluate`). The metrics are those of
    the whole-walk criterion (:func:`~harmonic_gait.tune.objective.simulation_evaluation`).
    """
    result = simulate_study_walk(gait, study)
    judged = _judged(result, gait, WHOLE_WALK)
    sole = (gait.gait.foot_length, gait.gait.foot_width)
    deficit = feasibility_deficit(result, sole, gait.gait.speed)
    return Evaluation(
        feasible=True,
        value=deficit,
        cause=judged.cause,
        kind=judged.kind,
        metrics=judged.metrics,
        series=judged.series,
    )


def whole_walk_objective(gait: Gait, study: StudySpec) -> Evaluation:
    """Stage two's objective: the study's criterion (the peak whole-walk foot moment),
    infeasible after a fall, a negative whole-walk ZMP margin
    (:func:`~harmonic_gait.tune.objective.simulation_evaluation`) or a steady mean speed
    more than :data:`SPEED_TOLERANCE` off the planned one (kind ``"speed"``)."""
    return _judged(simulate_study_walk(gait, study), gait, study.criterion)


def edge_penalised_objective(gait: Gait, study: StudySpec) -> Evaluation:
    """The study's criterion with the whole walk's ZMP rule made soft (docs/method.md §8.9).

    .. math:: J' = J + P\\, f_{edge}

    with :math:`J` the study's criterion [N·m], :math:`f_{edge}` the share of the whole
    walk's single support spent with a negative ZMP margin (:func:`tipping_fraction`) and
    :math:`P` = :data:`EDGE_PENALTY_NM`. Infeasible after a fall, a tipping foot in the
    steady modules, or a steady mean speed more than :data:`SPEED_TOLERANCE` off the
    planned one. Why: a start or stop module whose swing foot lands early stands on the
    support sole's edge for a few milliseconds while the other foot already carries
    much of the weight; the hard rule of the whole-walk window then prunes every trial
    near such a walk, and CMA-ES has nothing to rank.
    """
    return edge_penalised_evaluation(simulate_study_walk(gait, study), gait, study.criterion)


# what the files of a study with this objective say its value and its feasibility are
setattr(  # noqa: B010 (attributes of a function, read with getattr by the optimiser)
    edge_penalised_objective,
    "value_label",
    "Criterion ({criterion}) plus the edge penalty (docs/method.md §8.9)",
)
setattr(  # noqa: B010
    edge_penalised_objective,
    "feasibility",
    "the walk ran to the end without a fall, every frame reachable, the ZMP on the "
    "support sole in single support of the steady modules, and the steady mean speed "
    f"within {100 * SPEED_TOLERANCE:g} % of the plan; the time a support foot spends on "
    f"its sole edge elsewhere is charged {EDGE_PENALTY_NM:g} N·m per unit share of the "
    "whole walk's single support, not pruned (docs/method.md §8.9)",
)


def edge_penalised_evaluation(
    result: SimulationResult, gait: Gait, criterion: Criterion
) -> Evaluation:
    """:func:`edge_penalised_objective`'s judgement of a simulated walk of ``gait``."""
    judged = _judged(result, gait, replace(criterion, window="steady"))
    if not judged.feasible:
        return judged
    sole = (gait.gait.foot_length, gait.gait.foot_width)
    value = criterion_value(judged.metrics, criterion)
    value += EDGE_PENALTY_NM * tipping_fraction(result, sole)
    return Evaluation(feasible=True, value=value, metrics=judged.metrics, series=judged.series)


def _judged(result: SimulationResult, gait: Gait, criterion: Criterion) -> Evaluation:
    """:func:`~harmonic_gait.tune.objective.simulation_evaluation`, and the speed check."""
    judged = simulation_evaluation(result, criterion)
    if not judged.feasible:
        return judged
    speed = gait.gait.speed
    error = speed_error(result, speed)
    if not error <= SPEED_TOLERANCE:
        return Evaluation.infeasible(
            f"steady mean speed {result.criteria.mean_speed:.4g} m/s is {100 * error:.1f} % "
            f"off the planned {speed:g} m/s (tolerance {100 * SPEED_TOLERANCE:g} %)",
            "speed",
            **judged.metrics,
        )
    return judged


# ---------------------------------------------------------------------------------------
# the search space
# ---------------------------------------------------------------------------------------


def initial_base(robot: Robot, speed: float, step_length: float | None) -> ScaledGait:
    """The ``paper`` preset scaled to ``robot`` (docs/method.md §14) at ``speed`` [m/s]
    and ``step_length`` [m] (default the leg-scaled step, 0.4 m on the laboratory biped),
    with the scaling's warnings."""
    from harmonic_gait.robot.scaling import scale_gait

    return scale_gait(load_preset("paper"), robot, speed=speed, step_length=step_length)


def _interval(low: float, high: float, value: float) -> list[float]:
    """``[low, high]`` widened to contain ``value``, rounded outward to the gait file's
    1e-6 grid (a value off the grid, as a fitted time is, stays inside its bounds)."""
    lo, hi = round(min(low, value), 6), round(max(high, value), 6)
    if lo > value:
        lo = round(lo - 1e-6, 6)
    if hi < value:
        hi = round(hi + 1e-6, 6)
    return [lo, hi]


def tune_parameters(gait: Gait) -> tuple[dict[str, list[float]], list[dict[str, Any]]]:
    """The searched parameters (path -> ``[low, high]``) and the corrective elements.

    Around the initial gait, with :math:`T_m` its module duration [s] (docs/method.md §15):

    - every window of :data:`TUNED_WINDOWS`: start :math:`t_b \\pm 0.08\\,T_m`
      (:data:`WINDOW_SHIFT`, not below 0), duration :math:`T (1 \\pm 0.3)`
      (:data:`WINDOW_STRETCH`), the upper bounds cut so that the window ends within its
      module even at both upper bounds (docs/method.md §3.9);
    - ``timing.lower_fast_fraction`` :math:`\\pm 0.15` within [0.05, 0.95];
    - ``gait.com_shift`` :math:`\\times [0.8, 1.2]`, ``gait.com_lead``
      :math:`\\pm l/8` (sole length :math:`l`), ``gait.body_tilt`` in [0, 0.1] rad,
      ``gait.k_h`` in [0.3, 1];
    - two corrective CoM elements on the start module (:data:`START_CORRECTIONS`),
      ``H = 0`` at first: window start in :math:`[0, 0.6\\,T_m]`, duration in
      :math:`[0.1, 0.4]\\,T_m`, change :math:`\\pm l/4` on ``com_x`` and
      :math:`\\pm b/4` on ``com_y`` (sole width :math:`b`).

    The element entries are appended to the gait's own, so their paths are
    ``element.<n + k>`` with ``n`` the gait's own element count.
    """
    g, timing = gait.gait, gait.timing
    T_m = timing.module_duration
    vary: dict[str, list[float]] = {}
    for name in TUNED_WINDOWS:
        w = getattr(timing, name)
        shift = WINDOW_SHIFT * T_m
        # a window must end within its module (docs/method.md §3.9), but the stop
        # module's com_return sets that module's length
        room = math.inf if name == "com_return" else T_m
        t_b_high = min(w.t_b + shift, room - w.T)
        vary[f"timing.{name}.t_b"] = _interval(max(0.0, w.t_b - shift), t_b_high, w.t_b)
        vary[f"timing.{name}.T"] = _interval(
            w.T * (1.0 - WINDOW_STRETCH), min(w.T * (1.0 + WINDOW_STRETCH), room - t_b_high), w.T
        )
    f = timing.lower_fast_fraction
    vary["timing.lower_fast_fraction"] = _interval(max(0.05, f - 0.15), min(0.95, f + 0.15), f)
    vary["gait.com_shift"] = _interval(0.8 * g.com_shift, 1.2 * g.com_shift, g.com_shift)
    lead = g.foot_length / 8.0
    vary["gait.com_lead"] = _interval(g.com_lead - lead, g.com_lead + lead, g.com_lead)
    vary["gait.body_tilt"] = _interval(0.0, 0.1, g.body_tilt)
    vary["gait.k_h"] = _interval(0.3, 1.0, g.k_h)
    elements: list[dict[str, Any]] = []
    n = len(gait.element)
    reach = {"com_x": g.foot_length / 4.0, "com_y": g.foot_width / 4.0}
    for k, (name, component) in enumerate(START_CORRECTIONS):
        t_b, T = round(0.2 * T_m, 6), round(0.3 * T_m, 6)
        elements.append(
            {
                "name": name,
                "component": component,
                "t_b": t_b,
                "T": T,
                "H": 0.0,
                "kind": "harmonic",
                "modules": "start",
                "mirror": True,
            }
        )
        vary[f"element.{n + k}.t_b"] = _interval(0.0, 0.6 * T_m, t_b)
        vary[f"element.{n + k}.T"] = _interval(0.1 * T_m, 0.4 * T_m, T)
        vary[f"element.{n + k}.H"] = _interval(-reach[component], reach[component], 0.0)
    return vary, elements


def study_document(
    *,
    name: str,
    gait_file: str,
    robot: Path,
    steps: int,
    trials: int,
    seed: int,
    sigma0: float,
    objective: str,
    vary: dict[str, list[float]],
    elements: list[dict[str, Any]],
    stabiliser: bool = False,
    feedforward: bool = False,
) -> dict[str, Any]:
    """A study file's document (:mod:`harmonic_gait.tune.study`) for one stage: the
    whole-walk criterion, speed and step fixed; closed loop when ``stabiliser``, the
    drives with the compliance feedforward when ``feedforward``."""
    return {
        "study": {
            "name": name,
            "gait": gait_file,
            "robot": str(robot),
            "steps": steps,
            "trials": trials,
            "sampler": "cmaes",
            "seed": seed,
            "sigma0": sigma0,
            "objective": objective,
            "fixed": ["gait.speed", "gait.step_length", "gait.foot_spacing"],
            **({"stabiliser": True} if stabiliser else {}),
            **({"feedforward": True} if feedforward else {}),
        },
        "criterion": {"measure": WHOLE_WALK.measure, "window": WHOLE_WALK.window},
        "vary": vary,
        "element": elements,
    }


# ---------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------

FEASIBILITY_SIGMA0: Final = 0.1
"""Stage one's initial CMA-ES step, a fraction of each range: the fitted walk is near a
walk that stands, and wider steps fall nearly every time (0.2 did at 0.25 m/s)."""

CRITERION_SIGMA0: Final = 0.1
"""Stage two's initial CMA-ES step, a fraction of each range (the shipped study's)."""


@dataclass
class TuneResult:
    """What :func:`tune_gait` measured and wrote.

    Attributes:
        gait: the tuned gait (also ``out/gait.toml``).
        initial: the gait it started from, the harmonic fit (``out/initial_gait.toml``).
        feasibility: stage one's run (its best value is the deficit, 0).
        criterion: stage two's run (peak whole-walk foot moment [N·m]).
        trials: finished trials of both stages.
        wall_time: wall time of this run in [s] (fit, both stages, report).
        files: files written.
    """

    gait: Gait
    initial: Gait
    feasibility: OptimisationResult
    criterion: OptimisationResult
    trials: int
    wall_time: float
    files: list[Path] = field(default_factory=list)


def check_tune(
    *,
    speed: float,
    step_length: float | None,
    trials: int | None,
    minutes: float | None,
    jobs: int,
    steps: int,
    out: Path,
) -> None:
    """Check the arguments of :func:`tune_gait` before anything is created.

    Raises:
        ConfigError: naming the flag, the value and what is allowed.
    """
    if not (math.isfinite(speed) and speed > 0.0):
        raise ConfigError("--speed", "speed", speed, "a walking speed > 0 [m/s]")
    if step_length is not None and not (math.isfinite(step_length) and step_length > 0.0):
        raise ConfigError("--step-length", "step_length", step_length, "a step length > 0 [m]")
    if trials is not None and minutes is not None:
        raise ConfigError("--minutes", "minutes", minutes, "give --trials or --minutes, not both")
    if trials is not None and not 1 <= trials <= MAX_TRIALS:
        raise ConfigError("--trials", "trials", trials, f"a budget of 1 to {MAX_TRIALS} trials")
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0.0):
        raise ConfigError("--minutes", "minutes", minutes, "a wall-time budget > 0 [min]")
    if jobs < 1:
        raise ConfigError("--jobs", "jobs", jobs, "at least 1 worker process")
    if steps < 1:
        raise ConfigError("--steps", "steps", steps, "at least 1 steady step per trial")
    check_output_folder(out, source="--out")


def _check_same_request(out: Path, request: dict[str, Any]) -> None:
    """Refuse to continue, in ``out``, a tune made with other arguments."""
    path = out / "tune.json"
    if not path.is_file():
        return
    stored = json.loads(path.read_text())
    keys = [*request, *(k for k in stored if k not in request)]  # a key only one side has
    diff = {k: stored.get(k) for k in keys if stored.get(k) != request.get(k)}
    if diff:
        k, v = next(iter(diff.items()))
        raise ConfigError(
            "--out",
            "out",
            str(out),
            f"holds a tune with {k} = {v!r} (this one has {request.get(k)!r}); run it again "
            "with the same arguments to continue it, or choose another folder",
        )


def tune_gait(
    robot: str | Path | None,
    speed: float,
    *,
    out: str | Path,
    step_length: float | None = None,
    trials: int | None = None,
    minutes: float | None = None,
    jobs: int = 1,
    steps: int = 4,
    seed: int = 1,
    stabiliser: bool = False,
    feedforward: bool = False,
    name: str | None = None,
    storage: str | None = None,
    progress: bool = True,
    command: str | None = None,
    log: Any = None,
    initial: Gait | None = None,
) -> TuneResult:
    """Tune a gait for ``robot`` at ``speed`` (module docstring; docs/method.md §15).

    Args:
        robot: robot file (``None``: the shipped laboratory biped).
        speed: requested mean walking speed [m/s].
        out: output folder: ``gait.toml``, ``report.md``, figures, studies, storage.
        step_length: step length [m] (default the paper preset's, 0.4 m).
        trials: budget of finished trials over both stages (default 100 without
            ``minutes``); a run again continues to the same budget.
        minutes: wall-time budget of this run [min] instead, counted from this call (the
            fit included): no trial starts after it, the trials under way finish (not
            reproducible).
        jobs: worker processes.
        steps: steady steps simulated per trial.
        seed: CMA-ES seed (with ``jobs = 1`` and ``trials``, the same seed gives the same
            gait).
        stabiliser: simulate every trial of both stages with the robot file's
            ``[stabiliser]`` in the loop (docs/method.md §16.7); ``False``: open loop.
        feedforward: command the drives of every trial with the compliance feedforward
            (docs/method.md §7.10); the tuned gait then carries ``feedforward = true``.
        name: ``gait.name`` of the tuned gait (default ``<robot>-v<speed>``).
        storage: RDB URL (default ``sqlite:///OUT/study.db``).
        progress: progress bars.
        command: the command line, recorded in ``gait.toml``.
        log: a ``print``-like callable for progress lines (default: silent).
        initial: the initial gait instead of the harmonic fit (its speed and step are
            replaced by ``speed`` and ``step_length``; its own CoM height is kept).

    Raises:
        ConfigError: a bad argument (before anything is created), or ``out`` holding a
            tune of other arguments.
        HarmonicGaitError: no trial of stage one walked the whole walk feasibly.
    """
    from harmonic_gait.simplified.fit import fit_gait
    from harmonic_gait.tune.optimize import default_storage, optimise

    say = log or (lambda *_: None)
    out = Path(out)
    check_tune(
        speed=speed,
        step_length=step_length,
        trials=trials,
        minutes=minutes,
        jobs=jobs,
        steps=steps,
        out=out,
    )
    t0 = time.perf_counter()
    deadline = time.time() + 60.0 * minutes if minutes is not None else None
    robot_path = Path(robot).resolve() if robot is not None else LAB_BIPED
    loaded = load_robot(robot_path)
    scaled = initial_base(loaded, speed, step_length)
    base = scaled.gait
    L = base.gait.step_length
    request = {
        "robot": str(robot_path),
        "speed": speed,
        "step_length": L,
        "steps": steps,
        "seed": seed,
        # only when closed loop, so that open-loop tunes written before it still resume
        **({"stabiliser": True} if stabiliser else {}),
        **({"feedforward": True} if feedforward else {}),
    }
    _check_same_request(out, request)
    budget = MAX_TRIALS if minutes is not None else (trials or 100)
    url = storage or default_storage(out)
    name = name or f"{loaded.name}-v{speed:g}"

    for warning in scaled.warnings:
        say(f"warning: {warning}")
    fitted = out / "initial_gait.toml"
    if initial is None and (out / "tune.json").is_file() and fitted.is_file():
        say(f"initial parameters: {fitted} (the fit of this tune's first run)")
        start = load_gait(fitted)
    elif initial is None:
        say(f"fitting the simplified model (LIP) at v = {speed:g} m/s, L = {L:g} m ...")
        start = fit_gait(base, robot=loaded, name=f"{name}-fit").gait
    else:
        start = initial.with_overrides(
            {"gait.speed": speed, "gait.step_length": L}, source="hgait tune"
        )
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "tune.json", json.dumps(request, indent=2) + "\n")
    files = [start.save(fitted)]
    vary, elements = tune_parameters(start)

    # stage one: a walk without a fall and with the ZMP on the sole
    doc1 = study_document(
        name="feasibility",
        gait_file="initial_gait.toml",
        robot=robot_path,
        steps=steps,
        trials=budget,
        seed=seed,
        sigma0=FEASIBILITY_SIGMA0,
        objective=FEASIBILITY_OBJECTIVE,
        vary=vary,
        elements=elements,
        stabiliser=stabiliser,
        feedforward=feedforward,
    )
    study1 = _write_study(out / "study-feasibility.toml", doc1)
    say(
        f"stage 1: {len(study1.parameters)} parameters, CMA-ES until a walk of {steps} "
        "steady steps has no fall and a whole-walk ZMP margin >= 0"
    )
    r1 = optimise(
        study1,
        out=out / "feasibility",
        storage=url,
        trials=budget,
        jobs=jobs,
        progress=progress,
        report=False,
        command=command,
        deadline=deadline,
        target=0.0,
        gait_file="feasible_gait.toml",
        gait_name=f"{name}-feasible",
        value_label="Feasibility deficit (docs/method.md §15.3; 0: no fall, ZMP on the sole, speed)",
    )
    if not r1.best_value <= 0.0:
        raise HarmonicGaitError(
            f"no walk of {r1.counts.finished} trials stood the whole walk "
            f"(least deficit {r1.best_value:.3g}, trial {r1.best_number}: see "
            f"{out / 'feasibility' / 'trials.csv'}); run again with a larger budget to go on"
        )

    # stage two: the whole-walk criterion from the first feasible walk
    remaining = budget - r1.counts.finished
    budget2 = remaining + 1 if remaining > 0 else 1  # + its start: stage one's walk again
    study_elements: list[dict[str, Any]] = []  # already in feasible_gait.toml
    doc2 = study_document(
        name="whole-walk",
        gait_file="feasibility/feasible_gait.toml",
        robot=robot_path,
        steps=steps,
        trials=min(budget2, MAX_TRIALS),
        seed=seed,
        sigma0=CRITERION_SIGMA0,
        objective=CRITERION_OBJECTIVE,
        vary=vary,
        elements=study_elements,
        stabiliser=stabiliser,
        feedforward=feedforward,
    )
    study2 = _write_study(out / "study.toml", doc2)
    say(f"stage 2: CMA-ES on the {WHOLE_WALK.label} from trial {r1.best_number} of stage 1")
    notes = [
        f"- initial parameters: harmonic fit of the LIP at {speed:g} m/s, L = {L:g} m "
        "(`initial_gait.toml`); stage 1 (`study-feasibility.toml`): feasibility deficit "
        f"(docs/method.md §15), {r1.counts.finished} trials to a feasible walk (trial "
        f"{r1.best_number}, `feasibility/feasible_gait.toml`)",
        f"- stage 2 also counts infeasible a steady mean speed more than "
        f"{100 * SPEED_TOLERANCE:g} % off {speed:g} m/s (kind `speed`)",
    ]
    r2 = optimise(
        study2,
        out=out,
        storage=url,
        trials=min(budget2, MAX_TRIALS),
        jobs=jobs,
        progress=progress,
        report=True,
        command=command,
        deadline=deadline,
        gait_file="gait.toml",
        gait_name=name,
        report_notes=notes,
    )
    files += [*r1.files, *r2.files]
    return TuneResult(
        gait=load_gait(out / "gait.toml"),
        initial=start,
        feasibility=r1,
        criterion=r2,
        trials=r1.counts.finished + r2.counts.finished,
        wall_time=time.perf_counter() - t0,
        files=files,
    )


def _write_study(path: Path, doc: dict[str, Any]) -> StudySpec:
    """Write a stage's study file and load it (validated as any study file)."""
    text = (
        "# Written by hgait tune (docs/method.md §15): one stage of the tune, as a study\n"
        "# file `hgait optimize` can run too.\n\n" + tomli_w.dumps(doc)
    )
    write_text_atomic(path, text)
    return load_study(path)


__all__ = [
    "CRITERION_OBJECTIVE",
    "CRITERION_SIGMA0",
    "EDGE_PENALTY_NM",
    "FEASIBILITY_OBJECTIVE",
    "FEASIBILITY_SIGMA0",
    "SPEED_TOLERANCE",
    "START_CORRECTIONS",
    "TUNED_WINDOWS",
    "WHOLE_WALK",
    "TuneResult",
    "check_tune",
    "edge_penalised_evaluation",
    "edge_penalised_objective",
    "feasibility_deficit",
    "feasibility_objective",
    "initial_base",
    "speed_error",
    "study_document",
    "tipping_fraction",
    "tune_gait",
    "tune_parameters",
    "whole_walk_objective",
]
