"""Quality criteria of a simulated walk (docs/method.md §8).

The paper's criterion: the moments on the feet should be as small as possible. With
:math:`m_i(t) = \\sqrt{M_{x,i}^2 + M_{y,i}^2}` the horizontal moment of foot :math:`i`
about its sole centre, in its frame (docs/method.md §7), over a set :math:`W` of samples
(time, foot in contact):

.. math::

    \\text{peak} = \\max_{(t,i) \\in W} m_i(t), \\qquad
    \\text{RMS} = \\sqrt{\\tfrac{1}{|W|} \\textstyle\\sum_{(t,i) \\in W} m_i(t)^2}

Two windows of time, each with every foot in contact or only the support foot during
planned single support:

- **the whole walk** (the headline figures, ``summary.json``'s top-level keys): from the
  first planned lift-off to the last planned touch-down, double support between steps
  included, i.e. the start, steady and stop modules without the standing still before
  the first step and after the last (the end of the run if it ended before). A run
  whose plan has no single support (standing) counts whole.
- **the steady part** (method §8, what the optimiser minimises): the steady modules.

The ZMP margin is the distance from the support foot's centre of pressure (the ZMP in
single support) to the nearest edge of its sole, positive inside:
:math:`\\min(L/2 - |x_{cop}|, W/2 - |y_{cop}|)`, sole length :math:`L` and width
:math:`W` from the gait (``gait.foot_length``, ``gait.foot_width``).

A figure whose window holds no sample is NaN, and :attr:`Criteria.null_reasons` says why.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.pose import SIDES
from harmonic_gait.sim.series import SimSeries

if TYPE_CHECKING:
    from harmonic_gait.gait.gaitfile import Gait

_TIME_TOL = 1e-9
"""Tolerance in [s] when comparing walk times with module bounds."""

SATURATION_FRACTION = 0.999
"""A drive counts as saturated at this fraction of its torque limit or above."""


class ModuleTimes(Protocol):
    """What the criteria read of a module: its kind and time span in [s]."""

    @property
    def kind(self) -> str: ...

    @property
    def t_start(self) -> float: ...

    @property
    def t_end(self) -> float: ...


class ModulePlan(Protocol):
    """What the criteria read of a planned walk: a :class:`~harmonic_gait.gait.walk.Walk`, or
    the module schedule of trajectories planned otherwise (the simplified model's)."""

    @property
    def modules(self) -> Sequence[ModuleTimes]: ...

    @property
    def steady(self) -> Sequence[ModuleTimes]: ...

    @property
    def gait(self) -> Gait: ...


@dataclass(frozen=True)
class MomentStats:
    """Peak and RMS of the horizontal foot moment over a set of samples.

    Attributes:
        peak: maximum in [N m] (NaN without samples).
        rms: root mean square in [N m] (NaN without samples).
        samples: number of (time, foot) samples.
    """

    peak: float
    rms: float
    samples: int

    @classmethod
    def of(cls, values: NDArray[np.float64]) -> MomentStats:
        """Statistics of a flat array of moments [N m]."""
        if values.size == 0:
            return cls(math.nan, math.nan, 0)
        return cls(float(np.max(values)), float(np.sqrt(np.mean(values**2))), int(values.size))


@dataclass(frozen=True)
class Criteria:
    """Method §8 criteria of one run (NaN where the run does not cover the window).

    Whole walk (first planned lift-off to last planned touch-down, module docstring):

    Attributes:
        peak_foot_moment, rms_foot_moment: every foot in contact, [N m] (the headline
            figures; the same as ``whole_walk``).
        whole_walk: the same as :class:`MomentStats`.
        whole_walk_single_support: the support foot during planned single support.
        whole_walk_zmp_margin_min: support-foot CoP to the sole edge in single support,
            [m], positive inside the sole.
        walk_start, walk_end: the window in walk time [s] (NaN for an empty run).
        distance: horizontal CoM displacement over the window, [m].
        walk_speed: ``distance`` over the window's duration, [m/s].

    Steady part (the steady modules; what the optimiser minimises):

    Attributes:
        steady: every foot in contact; ``per_foot``: each foot alone.
        single_support: the support foot during planned single support.
        single_support_per_foot: the same, per support foot.
        zmp_margin_min, zmp_margin_mean: support-foot CoP to the sole edge in single
            support, [m], positive inside the sole.
        steady_distance: horizontal CoM displacement over the steady modules completed
            (NaN if none was), [m].
        mean_speed: ``steady_distance`` over its duration, [m/s] (method §4, Table 1).

    The run:

    Attributes:
        steps_completed: modules (steps) finished before the run ended.
        torque_peak: peak absolute drive torque per leg joint, [N m].
        torque_peak_max: the largest of them, [N m].
        torque_saturation: fraction of samples with some drive at its torque limit
            (:data:`SATURATION_FRACTION`).
        joint_speed_peak: peak absolute leg joint speed, [rad/s].
        velocity_limit_exceeded: some joint moved faster than the drive's flow limit.
        null_reasons: why a figure is NaN, by attribute name (one line each).
    """

    peak_foot_moment: float
    rms_foot_moment: float
    whole_walk: MomentStats
    whole_walk_single_support: MomentStats
    whole_walk_zmp_margin_min: float
    walk_start: float
    walk_end: float
    distance: float
    walk_speed: float
    steady: MomentStats
    per_foot: dict[str, MomentStats]
    single_support: MomentStats
    single_support_per_foot: dict[str, MomentStats]
    zmp_margin_min: float
    zmp_margin_mean: float
    steady_distance: float
    mean_speed: float
    steps_completed: int
    torque_peak: dict[str, float] = field(default_factory=dict)
    torque_peak_max: float = math.nan
    torque_saturation: float = 0.0
    joint_speed_peak: float = math.nan
    velocity_limit_exceeded: bool = False
    null_reasons: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form (JSON-ready after NaN clean-up)."""
        return asdict(self)


@dataclass(frozen=True)
class Windows:
    """Which samples of a run each criterion reads (module docstring).

    Attributes:
        steady: sample in a steady module, shape (n,).
        walk: sample in the whole walk (first lift-off to last touch-down), shape (n,).
        support: index of the planned support foot (0 left, 1 right), shape (n,).
        single_support: planned single support with the support foot in contact, (n,).
    """

    steady: NDArray[np.bool_]
    walk: NDArray[np.bool_]
    support: NDArray[np.int64]
    single_support: NDArray[np.bool_]

    @classmethod
    def of(cls, series: SimSeries, walk: ModulePlan | None, end_time: float) -> Windows:
        """The windows of ``series`` for the planned ``walk`` (``None``: every sample
        steady), the run having ended at walk time ``end_time`` [s]."""
        n = len(series)
        if walk is not None and n:
            steady_module = np.array([mod.kind == "steady" for mod in walk.modules])
            steady = steady_module[np.clip(series.module, 0, len(steady_module) - 1)]
            cut_short = end_time < walk.modules[-1].t_end - _TIME_TOL
        else:
            steady = np.ones(n, dtype=bool)
            cut_short = False
        support = np.where(series.swing_side > 0, 1, 0)
        rows = np.arange(n)
        return cls(
            steady=steady,
            walk=_whole_walk(series.single_support, cut_short=cut_short),
            support=support,
            single_support=series.single_support & series.contact[rows, support],
        )


def _whole_walk(single_support: NDArray[np.bool_], *, cut_short: bool) -> NDArray[np.bool_]:
    """Samples from the first planned lift-off to the last planned touch-down (to the end
    if the run was ``cut_short``); every sample if the plan has no single support."""
    n = single_support.shape[0]
    lifted = np.flatnonzero(single_support)
    if lifted.size == 0:
        return np.ones(n, dtype=bool)
    last = n - 1 if cut_short else int(lifted[-1])
    rows = np.arange(n)
    return (rows >= lifted[0]) & (rows <= last)


def zmp_margin(cop: NDArray[np.float64], foot_size: tuple[float, float]) -> NDArray[np.float64]:
    """Distance in [m] from centres of pressure ``cop`` (..., 2) in the foot frame to the
    nearest edge of a sole of ``foot_size`` (length, width) [m], positive inside."""
    return np.minimum(
        0.5 * foot_size[0] - np.abs(cop[..., 0]), 0.5 * foot_size[1] - np.abs(cop[..., 1])
    )


def _support_figures(
    series: SimSeries, windows: Windows, window: NDArray[np.bool_], foot_size: tuple[float, float]
) -> tuple[MomentStats, dict[str, MomentStats], NDArray[np.float64]]:
    """Support-foot moment statistics (all, per foot) and ZMP margins [m] in planned
    single support within ``window``."""
    rows = np.arange(len(series))
    support = windows.support
    in_window = windows.single_support & window
    m_support = series.horizontal_moment[rows, support]
    stats = MomentStats.of(m_support[in_window])
    per_foot = {
        side: MomentStats.of(m_support[in_window & (support == i)]) for i, side in enumerate(SIDES)
    }
    margin = zmp_margin(series.cop[rows, support], foot_size)[in_window]
    return stats, per_foot, margin


def _contact_figures(
    series: SimSeries, window: NDArray[np.bool_]
) -> tuple[MomentStats, dict[str, MomentStats]]:
    """Moment statistics of every foot in contact within ``window`` (all, per foot)."""
    m = series.horizontal_moment
    in_window = series.contact & window[:, None]
    per_foot = {side: MomentStats.of(m[in_window[:, i], i]) for i, side in enumerate(SIDES)}
    return MomentStats.of(m[in_window]), per_foot


def _travel(series: SimSeries, ia: int, ib: int) -> tuple[float, float]:
    """Horizontal CoM displacement [m] from row ``ia`` to row ``ib`` and its mean speed
    [m/s] (NaN, NaN unless ``ib > ia``)."""
    if ib <= ia:
        return math.nan, math.nan
    com = series.com
    distance = float(np.hypot(*(com[ib, :2] - com[ia, :2])))
    return distance, distance / float(series.t[ib] - series.t[ia])


def _steady_rows(
    series: SimSeries, steady_modules: Sequence[ModuleTimes], end_time: float
) -> tuple[int, int]:
    """First and last rows of the steady modules completed by ``end_time`` [s]
    (``(0, -1)`` when none was)."""
    done = [mod for mod in steady_modules if mod.t_end <= end_time + _TIME_TOL]
    if not done:
        return 0, -1  # an empty series or a zero-length span also gives ib <= ia
    ia = int(np.searchsorted(series.t, done[0].t_start - _TIME_TOL))
    ib = int(np.searchsorted(series.t, done[-1].t_end + _TIME_TOL)) - 1
    return ia, ib


def _drive_figures(
    series: SimSeries, torque_limit: float, velocity_limit: float
) -> dict[str, Any]:
    """Peak torques [N m], saturation fraction, peak joint speed [rad/s] of the drives."""
    tau = np.abs(series.torque)
    torque_peak = {
        name: float(v)
        for name, v in zip(series.joint_names, tau.max(axis=0, initial=0.0), strict=False)
    }
    saturated = np.any(tau >= torque_limit * SATURATION_FRACTION, axis=1)
    # no sample: no drive moved (0); no leg joint at all: undefined, as the torque peak
    speeds = np.abs(series.joint_velocities)
    speed_peak = float(np.max(speeds, initial=0.0)) if speeds.shape[-1] else math.nan
    return {
        "torque_peak": torque_peak,
        "torque_peak_max": max(torque_peak.values(), default=math.nan),
        "torque_saturation": float(saturated.mean()) if len(series) else 0.0,
        "joint_speed_peak": speed_peak,
        "velocity_limit_exceeded": bool(speed_peak > velocity_limit),
    }


def _min(values: NDArray[np.float64]) -> float:
    return float(values.min()) if values.size else math.nan


def _null_reasons(
    series: SimSeries, foot_size: tuple[float, float], figures: dict[str, Any]
) -> dict[str, str]:
    """One line per NaN figure of ``figures`` saying why it cannot be computed."""
    if not series.single_support.any():
        no_single = "the plan has no single support"
    else:
        no_single = "the support foot was never in contact in planned single support"
    no_margin = "no gait given, so no sole size" if math.isnan(foot_size[0]) else no_single
    no_contact = "no foot in contact during the whole walk"
    reasons = {
        "peak_foot_moment": no_contact,
        "rms_foot_moment": no_contact,
        "whole_walk": no_contact,
        "whole_walk_single_support": no_single,
        "whole_walk_zmp_margin_min": no_margin,
        "walk_start": "no sample was measured",
        "walk_end": "no sample was measured",
        "distance": "the whole walk lasted no time (no sample after its first)",
        "walk_speed": "the whole walk lasted no time (no sample after its first)",
        "steady": "no foot in contact in the steady modules",
        "single_support": no_single + " (steady modules)",
        "zmp_margin_min": no_margin + " (steady modules)",
        "zmp_margin_mean": no_margin + " (steady modules)",
        "steady_distance": "no steady step was completed",
        "mean_speed": "no steady step was completed",
        "torque_peak_max": "no leg joint was measured",
        "joint_speed_peak": "no leg joint was measured",
    }
    return {name: why for name, why in reasons.items() if _undefined(figures[name])}


def _undefined(figure: Any) -> bool:
    """A NaN float, or moment statistics without samples."""
    if isinstance(figure, MomentStats):
        return figure.samples == 0
    return isinstance(figure, float) and math.isnan(figure)


def compute_criteria(
    series: SimSeries,
    *,
    walk: ModulePlan | None,
    end_time: float,
    torque_limit: float,
    velocity_limit: float,
) -> Criteria:
    """Criteria of a measured run (see the module docstring).

    Args:
        series: the measured time series.
        walk: the planned walk (module kinds and times, sole size from its gait);
            ``None``: every sample counts as steady, no steps, no ZMP margin.
        end_time: walk time in [s] where the run ended (the fall, or the end).
        torque_limit: drive torque limit in [N m] (:data:`SATURATION_FRACTION`).
        velocity_limit: drive flow limit in [rad/s].
    """
    n = len(series)
    windows = Windows.of(series, walk, end_time)
    if walk is not None:
        foot_size = (float(walk.gait.gait.foot_length), float(walk.gait.gait.foot_width))
        steady_modules: Sequence[ModuleTimes] = walk.steady
        steps = sum(1 for mod in walk.modules if mod.t_end <= end_time + _TIME_TOL)
    else:
        foot_size = (math.nan, math.nan)
        steady_modules = []
        steps = 0
    whole, _ = _contact_figures(series, windows.walk)
    steady, per_foot = _contact_figures(series, windows.steady)
    walk_single, _, walk_margin = _support_figures(series, windows, windows.walk, foot_size)
    single, single_per, margin = _support_figures(series, windows, windows.steady, foot_size)
    walk_rows = np.flatnonzero(windows.walk)
    ia, ib = (int(walk_rows[0]), int(walk_rows[-1])) if walk_rows.size else (0, -1)
    distance, walk_speed = _travel(series, ia, ib)
    steady_distance, mean_speed = _travel(series, *_steady_rows(series, steady_modules, end_time))
    figures: dict[str, Any] = {
        "peak_foot_moment": whole.peak,
        "rms_foot_moment": whole.rms,
        "whole_walk": whole,
        "whole_walk_single_support": walk_single,
        "whole_walk_zmp_margin_min": _min(walk_margin),
        "walk_start": float(series.t[ia]) if n else math.nan,
        "walk_end": float(series.t[ib]) if n else math.nan,
        "distance": distance,
        "walk_speed": walk_speed,
        "steady": steady,
        "per_foot": per_foot,
        "single_support": single,
        "single_support_per_foot": single_per,
        "zmp_margin_min": _min(margin),
        "zmp_margin_mean": float(margin.mean()) if margin.size else math.nan,
        "steady_distance": steady_distance,
        "mean_speed": mean_speed,
        "steps_completed": int(steps),
        **_drive_figures(series, torque_limit, velocity_limit),
    }
    return Criteria(**figures, null_reasons=_null_reasons(series, foot_size, figures))


__all__ = ["Criteria", "MomentStats", "Windows", "compute_criteria", "zmp_margin"]
