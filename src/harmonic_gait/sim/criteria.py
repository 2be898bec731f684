"""Quality criteria of a simulated walk (SPEC section 8).

The paper's criterion: the moments on the feet should be as small as possible. With
:math:`m_i(t) = \\sqrt{M_{x,i}^2 + M_{y,i}^2}` the horizontal moment of foot :math:`i`
about its sole centre, in its frame (SPEC section 7), over a set :math:`W` of samples
(time, foot in contact):

.. math::

    \\text{peak} = \\max_{(t,i) \\in W} m_i(t), \\qquad
    \\text{RMS} = \\sqrt{\\tfrac{1}{|W|} \\textstyle\\sum_{(t,i) \\in W} m_i(t)^2}

``W`` is every foot in contact during the steady modules (the headline figures), each
foot alone, or the support foot during planned single support of the steady modules.
The ZMP margin is the distance from the support foot's centre of pressure (the ZMP in
single support) to the nearest edge of its sole, positive inside:
:math:`\\min(L/2 - |x_{cop}|, W/2 - |y_{cop}|)`.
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
    """SPEC section 8 criteria of one run (NaN where the run does not cover the window).

    Attributes:
        peak_foot_moment, rms_foot_moment: over every foot in contact in the steady
            modules, [N m] (the headline figures).
        steady: the same as :class:`MomentStats`; ``per_foot``: each foot alone.
        single_support: the support foot during planned single support (steady modules).
        single_support_per_foot: the same, per support foot.
        zmp_margin_min, zmp_margin_mean: support-foot CoP to the sole edge in single
            support (steady), [m], positive inside the sole.
        distance: horizontal CoM displacement from start to the end of the run, [m].
        steady_distance: horizontal CoM displacement over the steady modules completed
            (NaN if none was), [m].
        mean_speed: ``steady_distance`` over its duration, [m/s] (SPEC section 4, Table 1).
        steps_completed: modules (steps) finished before the run ended.
        torque_peak: peak absolute drive torque per leg joint, [N m].
        torque_peak_max: the largest of them, [N m].
        torque_saturation: fraction of samples with some drive at its torque limit.
        joint_speed_peak: peak absolute leg joint speed, [rad/s].
        velocity_limit_exceeded: some joint moved faster than the drive's flow limit.
    """

    peak_foot_moment: float
    rms_foot_moment: float
    steady: MomentStats
    per_foot: dict[str, MomentStats]
    single_support: MomentStats
    single_support_per_foot: dict[str, MomentStats]
    zmp_margin_min: float
    zmp_margin_mean: float
    distance: float
    steady_distance: float
    mean_speed: float
    steps_completed: int
    torque_peak: dict[str, float] = field(default_factory=dict)
    torque_peak_max: float = math.nan
    torque_saturation: float = 0.0
    joint_speed_peak: float = math.nan
    velocity_limit_exceeded: bool = False

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form (JSON-ready after NaN clean-up)."""
        return asdict(self)


def compute_criteria(
    series: SimSeries,
    *,
    walk: ModulePlan | None,
    end_time: float,
    torque_limit: float,
    velocity_limit: float,
    foot_size: tuple[float, float] = (0.32, 0.18),
) -> Criteria:
    """Criteria of a measured run (see the module docstring).

    Args:
        series: the measured time series.
        walk: the planned walk (module kinds and times); ``None``: every sample counts as
            steady, no steps.
        end_time: walk time in [s] where the run ended (the fall, or the end).
        torque_limit: drive torque limit in [N m] (saturation counts within 0.1 %).
        velocity_limit: drive flow limit in [rad/s].
        foot_size: sole length and width in [m] for the ZMP margin.
    """
    n = len(series)
    m = series.horizontal_moment
    contact = series.contact
    if walk is not None and n:
        kinds = np.array([mod.kind == "steady" for mod in walk.modules])
        steady = kinds[np.clip(series.module, 0, len(kinds) - 1)]
        steps = sum(1 for mod in walk.modules if mod.t_end <= end_time + 1e-9)
        st_mods = walk.steady
    else:
        steady = np.ones(n, dtype=bool)
        steps = 0
        st_mods = []
    w = contact & steady[:, None]
    per_foot = {side: MomentStats.of(m[w[:, i], i]) for i, side in enumerate(SIDES)}
    all_steady = MomentStats.of(m[w])
    support = np.where(series.swing_side > 0, 1, 0)
    rows = np.arange(n)
    ss = series.single_support & steady & contact[rows, support]
    m_sup = m[rows, support]
    single = MomentStats.of(m_sup[ss])
    single_per = {side: MomentStats.of(m_sup[ss & (support == i)]) for i, side in enumerate(SIDES)}
    cop = series.cop[rows, support]
    margin = np.minimum(
        0.5 * foot_size[0] - np.abs(cop[:, 0]), 0.5 * foot_size[1] - np.abs(cop[:, 1])
    )
    margin = margin[ss]
    com = series.com
    distance = float(np.hypot(*(com[-1, :2] - com[0, :2]))) if n else math.nan
    steady_distance = mean_speed = math.nan
    done = [mod for mod in st_mods if mod.t_end <= end_time + 1e-9]  # whole steady steps
    if done and n:
        t_a = done[0].t_start
        t_b = done[-1].t_end
        if t_b > t_a:
            ia = int(np.searchsorted(series.t, t_a - 1e-9))
            ib = int(np.searchsorted(series.t, t_b + 1e-9)) - 1
            if ib > ia:
                steady_distance = float(np.hypot(*(com[ib, :2] - com[ia, :2])))
                mean_speed = steady_distance / float(series.t[ib] - series.t[ia])
    tau = np.abs(series.torque)
    torque_peak = {
        name: float(v)
        for name, v in zip(series.joint_names, tau.max(axis=0, initial=0.0), strict=False)
    }
    saturated = np.any(tau >= torque_limit * 0.999, axis=1)
    speed_peak = float(np.max(np.abs(series.joint_velocities), initial=0.0))
    return Criteria(
        peak_foot_moment=all_steady.peak,
        rms_foot_moment=all_steady.rms,
        steady=all_steady,
        per_foot=per_foot,
        single_support=single,
        single_support_per_foot=single_per,
        zmp_margin_min=float(margin.min()) if margin.size else math.nan,
        zmp_margin_mean=float(margin.mean()) if margin.size else math.nan,
        distance=distance,
        steady_distance=steady_distance,
        mean_speed=mean_speed,
        steps_completed=int(steps),
        torque_peak=torque_peak,
        torque_peak_max=max(torque_peak.values(), default=math.nan),
        torque_saturation=float(saturated.mean()) if n else 0.0,
        joint_speed_peak=speed_peak,
        velocity_limit_exceeded=bool(speed_peak > velocity_limit),
    )


__all__ = ["Criteria", "MomentStats", "compute_criteria"]
