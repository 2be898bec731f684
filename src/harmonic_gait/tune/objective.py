"""The optimisation objective: a gait and a study to an :class:`Evaluation` (docs/method.md §8).

An objective is a function ``(gait, study) -> Evaluation``. Two are built in:

- :func:`simulation_objective` simulates the walk on the detailed model
  (docs/method.md §7) and measures, for each foot in contact, the horizontal moment

  .. math::

      |M_h| = \\sqrt{M_x^2 + M_y^2}

  over three windows, single support of the steady modules, the steady modules and the
  whole walk (first planned lift-off to last planned touch-down, start and stop
  modules included), as a peak and an RMS (:func:`simulation_metrics`);
- :func:`zmp_objective` estimates the same moments from the planned walk with the
  cart-table model (docs/method.md §9): :math:`p = c_{xy} - (z_c / g)\\, \\ddot c_{xy}` and
  :math:`|M_h| = m g\\, |p - s|`, with :math:`s` the support sole centre (or the closest
  point of the segment between both sole centres in double support).

The criterion (:func:`criterion_value`) is

.. math::

    J = \\operatorname{measure}_{window} |M_h| + \\sum_k w_k\\, term_k \\quad [N·m],

where ``measure`` is ``peak`` or ``rms``, ``window`` is ``single_support``, ``steady`` or
``whole_walk``, and the weighted terms are the other window, the other measure and the
drive torques' peak and RMS. A gait is *infeasible* (no value, a cause and a kind
instead) when the simulated robot falls, when the minimum ZMP margin in single support
is negative (the support foot was tipping; in the steady modules, or over the whole walk
when the window is ``whole_walk``), when inverse kinematics cannot reach a frame, or
when the gait generator refuses the gait (:func:`evaluate`).
"""

from __future__ import annotations

import functools
import importlib
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from harmonic_gait.exceptions import ConfigError, GaitError, UnreachablePoseError
from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.simplified.lipm import GRAVITY
from harmonic_gait.tune.study import Criterion, StudySpec

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from harmonic_gait.robot.robotfile import Robot
    from harmonic_gait.sim.simulation import SimulationResult, Simulator

METRIC_KEYS: tuple[str, ...] = (
    "peak_single_support",
    "rms_single_support",
    "peak_steady",
    "rms_steady",
    "peak_whole_walk",
    "rms_whole_walk",
    "peak_whole_walk_single_support",
    "rms_whole_walk_single_support",
    "drive_torque_peak",
    "drive_torque_rms",
    "mean_speed",
    "zmp_margin_min",
    "zmp_margin_min_whole_walk",
    "steps_completed",
    "fall_time",
)
"""Metrics an objective may report: moments and torques [N·m], speed [m/s], ZMP margin [m],
steps, fall time [s]."""


@dataclass(frozen=True)
class Evaluation:
    """The outcome of evaluating one gait.

    Attributes:
        feasible: the walk was evaluated to the end (no fall, every frame reachable, the
            ZMP never left the support sole).
        value: the criterion in [N·m] (``nan`` when infeasible).
        cause: why the gait is infeasible (``""`` when feasible), one line.
        kind: class of the cause: ``"fall"``, ``"zmp"`` (the ZMP left the support sole),
            ``"ik"`` (unreachable frame), ``"gait"`` (refused by the generator) or
            ``"other"`` (``""`` when feasible).
        metrics: numbers of :data:`METRIC_KEYS` the objective measured (see there for
            units); stored with the trial.
        series: optional time series for the report, not stored: ``t`` [s] and
            ``moment_left``, ``moment_right`` (horizontal foot moments [N·m], ``nan``
            when the foot is not in contact).
    """

    feasible: bool
    value: float
    cause: str = ""
    kind: str = ""
    metrics: dict[str, float] = field(default_factory=dict)
    series: dict[str, NDArray[np.float64]] | None = field(default=None, repr=False)

    @classmethod
    def infeasible(cls, cause: str, kind: str = "other", **metrics: float) -> Evaluation:
        """An infeasible evaluation with its ``cause`` (first line kept) and ``kind``."""
        line = cause.splitlines()[0] if cause else kind
        return cls(feasible=False, value=math.nan, cause=line, kind=kind, metrics=metrics)


class Objective(Protocol):
    """What :func:`optimise` minimises: ``(gait, study) -> Evaluation``.

    It must be a module-level function (workers are spawned processes that import it) and
    deterministic (the best gait file reproduces the best trial). It may raise
    :class:`~harmonic_gait.exceptions.UnreachablePoseError`,
    :class:`~harmonic_gait.exceptions.GaitError` or
    :class:`~harmonic_gait.exceptions.ConfigError` for an infeasible gait; any other
    exception is a bug and stops the run.
    """

    def __call__(self, gait: Gait, study: StudySpec, /) -> Evaluation: ...


class CriterionError(ConfigError):
    """The criterion weights a term the objective does not measure (a study mistake)."""


OTHER_WINDOW: dict[str, str] = {
    "single_support": "steady",
    "steady": "single_support",
    "whole_walk": "whole_walk_single_support",
}
"""The window of the ``other_window`` term, by criterion window: the steady part and its
single support swap; the whole walk's is its own single support."""


def criterion_metrics(criterion: Criterion) -> dict[str, str]:
    """The metric key of :data:`METRIC_KEYS` behind each term the criterion uses.

    ``"main"`` is ``measure_window`` (e.g. ``peak_single_support``); the other keys are
    the weighted terms of :data:`~harmonic_gait.tune.study.WEIGHT_TERMS` with a non-zero
    weight.
    """
    other_window = OTHER_WINDOW[criterion.window]
    other_measure = "rms" if criterion.measure == "peak" else "peak"
    names = {
        "other_window": f"{criterion.measure}_{other_window}",
        "other_measure": f"{other_measure}_{criterion.window}",
        "drive_torque_peak": "drive_torque_peak",
        "drive_torque_rms": "drive_torque_rms",
    }
    used = {term: names[term] for term, w in criterion.weights.items() if w}
    return {"main": f"{criterion.measure}_{criterion.window}", **used}


def _criterion_field(term: str) -> str:
    return "criterion" if term == "main" else f"criterion.weights.{term}"


def criterion_value(metrics: dict[str, float], criterion: Criterion) -> float:
    """The criterion of docs/method.md §8 from an objective's metrics, in [N·m].

    .. math::

        J = \\operatorname{measure}_{window} |M_h| + \\sum_k w_k\\, term_k

    Raises:
        CriterionError: the objective did not measure a term the criterion needs.
    """
    value = 0.0
    for term, key in criterion_metrics(criterion).items():
        v = metrics.get(key)
        if v is None or not math.isfinite(v):
            raise CriterionError(
                "<study>",
                _criterion_field(term),
                key,
                f"the objective does not measure it; it measures: {', '.join(sorted(metrics))}",
            )
        value += float(v) if term == "main" else criterion.weights[term] * float(v)
    return value


def _window_stats(
    moment: NDArray[np.float64], mask: NDArray[np.bool_], name: str
) -> dict[str, float]:
    """Peak and RMS of ``moment`` [N·m] over ``mask`` (``nan`` if the window is empty)."""
    m = moment[mask]
    m = m[np.isfinite(m)]
    if m.size == 0:
        return {f"peak_{name}": math.nan, f"rms_{name}": math.nan}
    return {f"peak_{name}": float(np.max(m)), f"rms_{name}": float(np.sqrt(np.mean(m * m)))}


@functools.lru_cache(maxsize=4)
def _robot(path: str | None) -> Robot:
    from harmonic_gait.robot.robotfile import load_robot

    return load_robot(path)


def zmp_objective(gait: Gait, study: StudySpec) -> Evaluation:
    """Cheap estimate of the foot moments from the planned walk (cart-table model).

    The zero-moment point of the cart-table model (docs/method.md §9),

    .. math::

        p = c_{xy} - \\frac{z_c}{g}\\, \\ddot c_{xy},

    with the whole robot's weight :math:`m g` on the feet gives the horizontal moment
    about a support sole centre :math:`s`: :math:`|M_h| = m g\\, |p - s|` in single
    support. In double support the load is shared so as to make the moments smallest:
    :math:`m g` times the distance from :math:`p` to the segment joining the two sole
    centres. No dynamics of the legs, no drives, no falls: a lower bound useful for a
    quick pre-tuning of the CoM timing and for testing the optimisation machinery.
    """
    from harmonic_gait.gait.walk import plan_walk

    walk = plan_walk(gait, study.steps)
    frames = walk.frames()
    mass = float(_robot(str(study.robot) if study.robot else None).total_mass)
    zmp = frames.zmp(GRAVITY)
    support = frames.support[:, :2]
    swing = frames.swing_foot[:, :2]
    airborne = frames["swing_z"] - frames.support[:, 2] > 1e-6
    # distance from the ZMP to the support centre, or to the segment between the feet
    d = swing - support
    s = np.clip(
        np.einsum("ij,ij->i", zmp - support, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12),
        0.0,
        1.0,
    )
    closest = np.where(airborne[:, None], support, support + s[:, None] * d)
    moment = mass * GRAVITY * np.linalg.norm(zmp - closest, axis=1)
    steady_modules = {m.index for m in walk.steady}
    steady = np.isin(frames.module, list(steady_modules))
    lifted = np.flatnonzero(airborne)
    rows = np.arange(moment.size)
    whole = (rows >= lifted[0]) & (rows <= lifted[-1]) if lifted.size else np.ones_like(airborne)
    metrics = {
        **_window_stats(moment, steady & airborne, "single_support"),
        **_window_stats(moment, steady, "steady"),
        **_window_stats(moment, whole, "whole_walk"),
        **_window_stats(moment, whole & airborne, "whole_walk_single_support"),
        "mean_speed": float(
            (walk.modules[-1].com_end[0] - walk.modules[0].start[INDEX["com_x"]]) / walk.duration
        ),
    }
    left = np.where(airborne & (frames.swing_side > 0), np.nan, moment)
    right = np.where(airborne & (frames.swing_side < 0), np.nan, moment)
    value = criterion_value(metrics, study.criterion)
    return Evaluation(
        feasible=True,
        value=value,
        metrics=metrics,
        series={"t": frames.t, "moment_left": left, "moment_right": right},
    )


@functools.lru_cache(maxsize=4)
def _simulator(path: str | None) -> Simulator:
    from harmonic_gait.sim.simulation import Simulator

    return Simulator(_robot(path))


def simulation_objective(gait: Gait, study: StudySpec) -> Evaluation:
    """Simulate the walk on the detailed model and measure the foot moments (method §7, §8).

    Runs :func:`harmonic_gait.sim.simulation.simulate_walk` for ``study.steps`` steady steps
    on the study's robot (physics from its ``[simulation]`` table), with a simulator
    built once per process, and judges the run with :func:`simulation_evaluation`.
    """
    return simulation_evaluation(simulate_study_walk(gait, study), study.criterion)


def simulate_study_walk(gait: Gait, study: StudySpec) -> SimulationResult:
    """The walk of ``gait`` over ``study.steps`` steady steps, simulated on the study's
    robot with a simulator built once per process (what every simulating objective runs);
    with the robot file's ``[stabiliser]`` in the loop when ``study.stabiliser``
    (docs/method.md §16), and the compliance feedforward when ``study.feedforward``
    (§7.10)."""
    from harmonic_gait.sim.simulation import simulate_walk, stabilised_options

    sim = _simulator(str(study.robot) if study.robot else None)
    options = stabilised_options(
        sim.robot,
        stabiliser=study.stabiliser,
        feedforward=study.feedforward,
        stabiliser_log=False,  # a trial reads only the criteria
    )
    return simulate_walk(gait, steps=study.steps, options=options, simulator=sim)


def simulation_evaluation(result: SimulationResult, criterion: Criterion) -> Evaluation:
    """The :class:`Evaluation` of a simulated walk (docs/method.md §8).

    Infeasible, in this order: a fall (cause: its time and kind), then a ZMP that left the
    support sole, i.e. a minimum ZMP margin below zero in single support (the foot was
    tipping about a sole edge; cause: the margin in [m]): in the steady modules, or over
    the whole walk when the criterion's window is ``whole_walk``. Otherwise the criterion.
    """
    metrics = simulation_metrics(result)
    if result.fall is not None:
        return Evaluation.infeasible(str(result.fall), "fall", **metrics)
    whole = criterion.window == "whole_walk"
    margin = metrics["zmp_margin_min_whole_walk" if whole else "zmp_margin_min"]
    if margin < 0.0:
        where = "the whole walk" if whole else "the steady modules"
        return Evaluation.infeasible(
            f"ZMP left the sole: minimum margin {margin:.2g} m in single support of {where} "
            "(the support foot was tipping)",
            "zmp",
            **metrics,
        )
    value = criterion_value(metrics, criterion)
    return Evaluation(
        feasible=True, value=value, metrics=metrics, series=simulation_series(result)
    )


def simulation_metrics(result: SimulationResult) -> dict[str, float]:
    """Metrics of :data:`METRIC_KEYS` from a :class:`~harmonic_gait.sim.simulation.SimulationResult`."""
    c = result.criteria
    tau = np.asarray(result.series.torque)
    out = {
        "peak_single_support": c.single_support.peak,
        "rms_single_support": c.single_support.rms,
        "peak_steady": c.steady.peak,
        "rms_steady": c.steady.rms,
        "peak_whole_walk": c.whole_walk.peak,
        "rms_whole_walk": c.whole_walk.rms,
        "peak_whole_walk_single_support": c.whole_walk_single_support.peak,
        "rms_whole_walk_single_support": c.whole_walk_single_support.rms,
        "drive_torque_peak": c.torque_peak_max,
        "drive_torque_rms": float(np.sqrt(np.mean(tau**2))) if tau.size else math.nan,
        "mean_speed": c.mean_speed,
        "zmp_margin_min": c.zmp_margin_min,
        "zmp_margin_min_whole_walk": c.whole_walk_zmp_margin_min,
        "steps_completed": float(c.steps_completed),
    }
    if result.fall is not None:
        out["fall_time"] = float(result.fall.time)
    return {k: float(v) for k, v in out.items()}


def simulation_series(
    result: SimulationResult, decimation: int = 10
) -> dict[str, NDArray[np.float64]]:
    """Horizontal foot moments over time (``nan`` out of contact), every n-th step."""
    s = result.series
    m = np.where(s.contact, s.horizontal_moment, np.nan)[::decimation]
    return {"t": np.asarray(s.t)[::decimation], "moment_left": m[:, 0], "moment_right": m[:, 1]}


BUILTIN: dict[str, Objective] = {"simulation": simulation_objective, "zmp": zmp_objective}

MEASURED: dict[str, frozenset[str]] = {
    "simulation": frozenset(METRIC_KEYS),
    # every foot-moment statistic of every window, and the planned speed
    "zmp": frozenset(k for k in METRIC_KEYS if k.startswith(("peak_", "rms_"))) | {"mean_speed"},
}
"""Metrics of :data:`METRIC_KEYS` each built-in objective measures (finite for a feasible
walk; ``fall_time`` only when it falls)."""


def check_criterion(study: StudySpec, objective: Objective) -> None:
    """Refuse, before any trial, a criterion that needs a metric the objective lacks.

    Only the built-in objectives declare what they measure (:data:`MEASURED`); a
    user's objective that lacks a term stops the run at its first trial instead.

    Raises:
        CriterionError: naming the study file, the criterion field and the measured metrics.
    """
    name = next((k for k, fn in BUILTIN.items() if fn is objective), None)
    if name is None:
        return
    measured = MEASURED[name]
    for term, key in criterion_metrics(study.criterion).items():
        if key not in measured:
            raise CriterionError(
                study.source,
                _criterion_field(term),
                study.criterion.weights.get(term, key),
                f"objective '{name}' does not measure {key} (it measures: "
                f"{', '.join(sorted(measured))}); drop the term or use objective 'simulation'",
            )


def resolve_objective(name: str, source: str = "<study>") -> Objective:
    """The objective a study names: ``simulation``, ``zmp`` or ``package.module:function``.

    Raises:
        ConfigError: the module or function cannot be imported.
    """
    if name in BUILTIN:
        return BUILTIN[name]
    module_name, _, attr = name.partition(":")
    try:
        fn = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(source, "study.objective", name, f"cannot import it: {exc}") from None
    if not callable(fn):
        raise ConfigError(
            source, "study.objective", name, "not a callable (gait, study) -> Evaluation"
        )
    return fn


def evaluate(
    gait_or_params: Gait | dict[str, float], study: StudySpec, objective: Objective | None = None
) -> Evaluation:
    """Evaluate one gait (or a parameter set of the study) with the study's objective.

    A gait the generator refuses, an unreachable frame or a fall gives an infeasible
    :class:`Evaluation` naming the cause; other exceptions propagate.

    Raises:
        CriterionError: the objective does not measure a term of the study's criterion
            (the study's mistake, the same for every gait).
    """
    fn = objective or resolve_objective(study.objective, study.source)
    try:
        gait = (
            study.gait_of(gait_or_params) if isinstance(gait_or_params, dict) else gait_or_params
        )
        return fn(gait, study)
    except CriterionError:
        raise  # the study's mistake, not the gait's: stop rather than prune every trial
    except UnreachablePoseError as exc:
        return Evaluation.infeasible(f"IK: {exc}", "ik")
    except (GaitError, ConfigError) as exc:
        return Evaluation.infeasible(f"gait refused: {exc}", "gait")
