"""Tuning the stabiliser's gains on the detailed model (docs/method.md §16.6).

A gait is tuned by varying its parameters (:mod:`harmonic_gait.tune.study`); the
stabiliser's ``[stabiliser]`` table is tuned the same way, with the walk held fixed. Each
trial runs the stabilised simulation of every :class:`GainCase` (a gait, a number of
steady steps, perturbations) with one candidate table and scores it

.. math::

    J = \\max_c \\Big(\\frac{\\hat M^{ss}_c}{r_{ss}\\, M^{ss}_{c,open}},\\;
        \\frac{\\hat M^{w}_c}{r_w\\, M^{w}_{c,open}}\\Big)\\quad [-]

where :math:`\\hat M^{ss}` and :math:`\\hat M^{w}` are the peak horizontal foot moments
of single support and of the whole walk (docs/method.md §8.2–§8.3), measured on the same
case open loop (:math:`M_{open}`) and :math:`r_{ss}, r_w` the target ratios (issue 12:
0.3 and 0.5): :math:`J \\le 1` meets both targets. A walk that falls, or whose steady
mean speed (docs/method.md §8.3; not judged without a steady step) is off the planned
speed by more than ``speed_tolerance``, is infeasible: a fall scores
:data:`FALL_SCORE` plus the part of the walk it did not complete (so CMA-ES still sees
that a later fall is better), a missed speed :data:`FALL_SCORE` + 1. The sampler is Optuna's CMA-ES (the project's
:func:`~harmonic_gait.tune.optimize.make_storage` keeps the study, so a run resumes).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

from harmonic_gait.exceptions import ConfigError

if TYPE_CHECKING:
    import optuna

    from harmonic_gait.control.stabiliser import StabiliserConfig
    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.robot.robotfile import Robot
    from harmonic_gait.sim.perturbations import Perturbations
    from harmonic_gait.sim.simulation import PlannedWalk, SimulationResult, Simulator

FALL_SCORE: Final = 10.0
"""Score of a walk that falls or misses its speed: above every standing walk's score
(whose peaks stay below 10x the targets)."""

GAIN_SPACE: Final[dict[str, tuple[float, float, bool]]] = {
    "ankle_damping_roll": (100.0, 10000.0, True),
    "ankle_damping_pitch": (100.0, 10000.0, True),
    "ankle_leak": (0.05, 5.0, True),
    "dcm_gain": (0.0, 8.0, False),
    "planned_cop_weight": (0.0, 1.0, False),
    "attitude_gain": (0.0, 2.0, False),
    "attitude_rate_gain": (0.0, 0.5, False),
    "contact_force": (10.0, 500.0, True),
}
"""Searched gains: name -> (low, high, log scale). ``ankle_damping_roll`` and
``ankle_damping_pitch`` are the two entries of ``ankle_damping`` [N m s/rad]; the other
names are :class:`~harmonic_gait.control.stabiliser.StabiliserConfig` fields (units
there)."""


def config_of(base: StabiliserConfig, params: dict[str, float]) -> StabiliserConfig:
    """``base`` with the searched gains ``params`` (names of :data:`GAIN_SPACE`).

    Raises:
        ConfigError: an unknown name, or a value the ``[stabiliser]`` table refuses.
    """
    from harmonic_gait.control.stabiliser import StabiliserConfig

    table = base.model_dump()
    damping = list(table["ankle_damping"])
    for name, value in params.items():
        if name == "ankle_damping_roll":
            damping[0] = value
        elif name == "ankle_damping_pitch":
            damping[1] = value
        elif name in GAIN_SPACE:
            table[name] = value
        else:
            raise ConfigError("<library call>", "gains", name, f"one of {', '.join(GAIN_SPACE)}")
    table["ankle_damping"] = tuple(damping)
    return StabiliserConfig.from_table(table, "<gain search>")


def gain_params(config: StabiliserConfig) -> dict[str, float]:
    """The searched gains of ``config`` (the inverse of :func:`config_of`)."""
    out = {name: float(getattr(config, name)) for name in GAIN_SPACE if hasattr(config, name)}
    out["ankle_damping_roll"], out["ankle_damping_pitch"] = map(float, config.ankle_damping)
    return out


@dataclass
class GainCase:
    """One walk a gain trial runs: a gait, steady steps and perturbations.

    Attributes:
        label: a name for reports.
        gait: the validated gait.
        steps: steady steps.
        perturbations: slope, model errors (no pushes needed; ``None``: none).
        open_single_support: open-loop single-support peak foot moment [N m] (measured by
            :meth:`prepare` when ``None``).
        open_whole_walk: open-loop whole-walk peak [N m] (idem).
        scored: its peaks enter the score; ``False``: it must only walk (no fall, the
            speed kept), as a case that falls open loop has no open-loop figure.
        feedforward: the stabilised walks command the drives with the compliance
            feedforward (docs/method.md §7.10); the open-loop figures stay the planned
            angles' (the paper's detailed model).
    """

    label: str
    gait: Gait
    steps: int
    perturbations: Perturbations | None = None
    open_single_support: float | None = None
    open_whole_walk: float | None = None
    scored: bool = True
    feedforward: bool = False
    _planned: PlannedWalk | None = field(default=None, repr=False)
    _simulator: Simulator | None = field(default=None, repr=False)

    @property
    def prepared(self) -> bool:
        """:meth:`prepare` has run."""
        return self._planned is not None

    def prepare(self, robot: Robot) -> None:
        """Build the simulator, solve IK once, and measure the open loop if not given."""
        from harmonic_gait.sim.perturbations import Perturbations
        from harmonic_gait.sim.simulation import SimOptions, Simulator, plan_trajectory

        pert = self.perturbations or Perturbations()
        self._simulator = Simulator(robot, None, pert.model_part())
        self._planned = plan_trajectory(self.gait, robot, steps=self.steps)
        if self.scored and (self.open_single_support is None or self.open_whole_walk is None):
            res = self.run(SimOptions(perturbations=pert, feedforward=False))
            c = res.criteria
            self.open_single_support = float(c.whole_walk_single_support.peak)
            self.open_whole_walk = float(c.whole_walk.peak)

    def run(self, options: Any) -> SimulationResult:
        """The case's walk with ``options`` (a :class:`SimOptions`)."""
        if self._planned is None or self._simulator is None:
            raise ConfigError("<library call>", "GainCase", self.label, "prepare() it first")
        p = self._planned
        return self._simulator.run(
            p.trajectory,
            frames=p.frames,
            walk=p.walk,
            options=options,
            gait_name=p.walk.gait.gait.name,
        )


@dataclass(frozen=True)
class GainScore:
    """The score of one gain table over its cases.

    Attributes:
        value: :math:`J` of the module docstring [-] (<= 1: both targets met).
        feasible: no case fell or missed its speed.
        figures: per case label, ``single_support`` and ``whole_walk`` peaks [N m],
            ``mean_speed`` [m/s] and ``fall_time`` [s] (``nan``: no fall).
    """

    value: float
    feasible: bool
    figures: dict[str, dict[str, float]]


def score_gains(
    config: StabiliserConfig,
    cases: list[GainCase],
    *,
    single_support_ratio: float = 0.3,
    whole_walk_ratio: float = 0.5,
    speed_tolerance: float = 0.05,
) -> GainScore:
    """Run every (prepared) case stabilised with ``config`` and score it (module docstring)."""
    from harmonic_gait.sim.perturbations import Perturbations
    from harmonic_gait.sim.simulation import SimOptions
    from harmonic_gait.tune.tuning import unwalked_fraction

    value, feasible = 0.0, True
    figures: dict[str, dict[str, float]] = {}
    for case in cases:
        if not case.prepared:
            raise ConfigError("<library call>", "GainCase", case.label, "prepare() it first")
        opts = SimOptions(
            # with the feedforward the loop runs feedforward_dcm_gain and _cop_weight
            # (StabiliserConfig.with_feedforward): the searched values go there
            stabiliser=config.model_copy(
                update={
                    "feedforward_dcm_gain": config.dcm_gain,
                    "feedforward_cop_weight": config.planned_cop_weight,
                }
            )
            if case.feedforward
            else config,
            perturbations=case.perturbations or Perturbations(),
            feedforward=case.feedforward,
            stabiliser_log=False,  # a trial reads only the criteria
        )
        res = case.run(opts)
        c = res.criteria
        planned_speed = float(case.gait.gait.speed)
        speed = float(c.mean_speed)
        fall_time = float(res.fall.time) if res.fall is not None else math.nan
        ss, whole = float(c.whole_walk_single_support.peak), float(c.whole_walk.peak)
        figures[case.label] = {
            "single_support": ss,
            "whole_walk": whole,
            "mean_speed": speed,
            "fall_time": fall_time,
        }
        # no steady step (steps = 0): no Table-1 speed to judge (docs/method.md §8.3)
        off = math.isfinite(speed) and abs(speed / planned_speed - 1.0) > speed_tolerance
        if res.fall is not None or off:
            feasible = False
            value = max(value, FALL_SCORE + (unwalked_fraction(res) if res.fall else 1.0))
            continue
        if not case.scored or case.open_single_support is None or case.open_whole_walk is None:
            continue
        value = max(
            value,
            ss / (single_support_ratio * case.open_single_support),
            whole / (whole_walk_ratio * case.open_whole_walk),
        )
    return GainScore(value=value, feasible=feasible, figures=figures)


def tune_gains(
    base: StabiliserConfig,
    cases: list[GainCase],
    *,
    trials: int,
    storage: str,
    study_name: str = "stabiliser-gains",
    seed: int = 0,
    sigma0: float = 0.25,
    **score: float,
) -> optuna.Study:
    """CMA-ES over :data:`GAIN_SPACE` from ``base`` (Optuna; the study is kept in
    ``storage`` and resumes there; its first trial is ``base``): ``trials`` more trials, each :func:`score_gains` of the
    prepared ``cases``. Each trial stores its figures as user attributes.

    Args:
        base: the starting table (its gains are CMA-ES's mean; other fields are kept).
        cases: prepared cases (:meth:`GainCase.prepare`).
        trials: trials to run in this call.
        storage: an Optuna RDB URL (``sqlite:///gains.db``).
        study_name: the study's name in the storage.
        seed: the sampler's seed.
        sigma0: CMA-ES's initial step, as a fraction of each (log) range.
        **score: keyword arguments of :func:`score_gains`.
    """
    import optuna

    from harmonic_gait.tune.optimize import FixedSpaceCmaEsSampler, make_storage

    x0 = {k: v for k, v in gain_params(base).items() if k in GAIN_SPACE}
    for name, (low, high, _) in GAIN_SPACE.items():
        x0[name] = min(max(x0[name], low), high)
    with warnings.catch_warnings():  # as make_sampler: sigma0 is deprecated, not gone
        warnings.simplefilter("ignore", FutureWarning)
        sampler = FixedSpaceCmaEsSampler(
            {
                name: optuna.distributions.FloatDistribution(low, high, log=log)
                for name, (low, high, log) in GAIN_SPACE.items()
            },
            x0=x0,
            sigma0=sigma0,
            seed=seed,
        )
    study = optuna.create_study(
        study_name=study_name,
        storage=make_storage(storage),
        sampler=sampler,
        direction="minimize",
        load_if_exists=True,
    )
    if not study.trials:
        study.enqueue_trial(x0)  # the starting table is the first trial: the "before"

    def objective(trial: optuna.Trial) -> float:
        params = {
            name: trial.suggest_float(name, low, high, log=log)
            for name, (low, high, log) in GAIN_SPACE.items()
        }
        result = score_gains(config_of(base, params), cases, **score)
        trial.set_user_attr("feasible", result.feasible)
        trial.set_user_attr("figures", result.figures)
        return result.value

    study.optimize(objective, n_trials=trials)
    return study


__all__ = [
    "FALL_SCORE",
    "GAIN_SPACE",
    "GainCase",
    "GainScore",
    "config_of",
    "gain_params",
    "score_gains",
    "tune_gains",
]
