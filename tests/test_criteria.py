"""The foot-moment criteria (docs/method.md §8) on hand-made time series.

Every expected figure is recomputed here from the definitions (a plain loop over the
samples with the window conditions written out, or numbers worked by hand), never taken
from the code under test.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.sim.criteria import (
    SATURATION_FRACTION,
    MomentStats,
    compute_criteria,
    zmp_margin,
)
from harmonic_gait.sim.drives import SimulationConfig
from harmonic_gait.sim.series import SimSeries
from harmonic_gait.sim.simulation import SimulationResult
from synthetic import MODULE_T, Mod, Plan, plan_of, series_of, timeline

GAIT = load_preset("paper")
FOOT_L, FOOT_W = GAIT.gait.foot_length, GAIT.gait.foot_width
KINDS = ("start", "steady", "steady", "stop")
SWING = (1, -1, 1, -1)  # +1: left swings, the right foot (index 1) supports
SPIKE = 1000.0
"""Moment [N m] while standing before the first lift-off and after the last touch-down."""
AIRBORNE = 5000.0
"""Moment [N m] reported by a foot that is not in contact (must never count)."""


PLAN = plan_of(KINDS, GAIT)


def synthetic_series(n: int | None = None) -> SimSeries:
    """A 4-module walk sampled every 0.1 s (the first ``n`` samples): moments 3-4-5
    triangles with a known size per sample, spikes outside the whole walk and on a
    foot in the air, CoP and CoM on known paths."""
    tl = timeline(SWING)
    t, contact = tl.t, tl.contact
    rows = np.arange(tl.n)
    size = np.stack([1.0 + rows % 7, 2.0 + rows % 5], axis=1)  # |M| / 5 per foot
    size[t < 0.5 - 1e-9] = SPIKE / 5
    size[t > 7.5 + 1e-9] = SPIKE / 5
    size[~contact] = AIRBORNE / 5
    moment = np.zeros((t.size, 2, 3))
    moment[..., 0] = 3.0 * size
    moment[..., 1] = -4.0 * size
    moment[..., 2] = 7.0  # M_z does not count
    force = np.zeros((t.size, 2, 3))
    force[..., 2] = np.where(contact, 1000.0, 0.0)
    cop = np.stack([0.01 * (rows % 17) - 0.08, 0.006 * (rows % 11) - 0.03], axis=1)
    cop = np.repeat(cop[:, None, :], 2, axis=1)
    com = np.zeros((t.size, 3))
    com[:, 0] = 0.05 * t**2
    com[:, 1] = 0.02 * t
    torque = np.stack([100.0 * np.sin(t), 40.0 * t], axis=1)
    torque[30, 0] = 3000.0
    joint_velocities = np.stack([np.cos(t), 0.5 * t], axis=1)
    series = series_of(
        tl,
        foot_moment=moment,
        foot_force=force,
        cop=cop,
        com=com,
        torque=torque,
        joint_velocities=joint_velocities,
    )
    return series if n is None else series.head(n)


def reference(series: SimSeries, end_time: float) -> dict[str, float]:
    """The criteria by their definitions, one sample at a time."""
    t = series.t
    planned_end = len(KINDS) * MODULE_T
    lifted = [i for i in range(len(t)) if series.single_support[i]]
    walk_first = lifted[0]
    walk_last = len(t) - 1 if end_time < planned_end - 1e-9 else lifted[-1]
    whole, steady, single, single_walk, margins, margins_walk = [], [], [], [], [], []
    per_foot: dict[int, list[float]] = {0: [], 1: []}
    for i in range(len(t)):
        in_walk = walk_first <= i <= walk_last
        in_steady = KINDS[series.module[i]] == "steady"
        sup = 1 if series.swing_side[i] > 0 else 0
        for foot in (0, 1):
            mx, my = series.foot_moment[i, foot, :2]
            m = math.sqrt(mx * mx + my * my)
            if not series.contact[i, foot]:
                continue
            if in_walk:
                whole.append(m)
            if in_steady:
                steady.append(m)
                per_foot[foot].append(m)
            if foot == sup and series.single_support[i]:
                x, y = series.cop[i, foot]
                margin = min(FOOT_L / 2 - abs(x), FOOT_W / 2 - abs(y))
                if in_walk:
                    single_walk.append(m)
                    margins_walk.append(margin)
                if in_steady:
                    single.append(m)
                    margins.append(margin)

    def rms(v: list[float]) -> float:
        return math.sqrt(sum(x * x for x in v) / len(v))

    def travel(i: int, j: int) -> tuple[float, float]:
        d = math.dist(series.com[i, :2], series.com[j, :2])
        return d, d / (t[j] - t[i])

    steady_done = [m for m in PLAN.steady if m.t_end <= end_time + 1e-9]
    i_a = next(i for i in range(len(t)) if t[i] >= steady_done[0].t_start - 1e-9)
    i_b = max(i for i in range(len(t)) if t[i] <= steady_done[-1].t_end + 1e-9)
    distance, walk_speed = travel(walk_first, walk_last)
    steady_distance, mean_speed = travel(i_a, i_b)
    return {
        "whole_peak": max(whole),
        "whole_rms": rms(whole),
        "whole_samples": len(whole),
        "steady_peak": max(steady),
        "steady_rms": rms(steady),
        "left_rms": rms(per_foot[0]),
        "right_peak": max(per_foot[1]),
        "single_peak": max(single),
        "single_rms": rms(single),
        "single_walk_peak": max(single_walk),
        "single_walk_rms": rms(single_walk),
        "margin_min": min(margins),
        "margin_mean": sum(margins) / len(margins),
        "margin_walk_min": min(margins_walk),
        "distance": distance,
        "walk_speed": walk_speed,
        "steady_distance": steady_distance,
        "mean_speed": mean_speed,
        "walk_start": t[walk_first],
        "walk_end": t[walk_last],
    }


def criteria_of(series: SimSeries, end_time: float):
    return compute_criteria(
        series, walk=PLAN, end_time=end_time, torque_limit=3000.0, velocity_limit=2.0
    )


def test_moment_stats_by_hand() -> None:
    """Moments 5, 10 and 15 N m: peak 15, RMS sqrt((25 + 100 + 225) / 3)."""
    stats = MomentStats.of(np.array([5.0, 10.0, 15.0]))
    assert stats.peak == 15.0
    assert stats.rms == pytest.approx(math.sqrt(350.0 / 3.0), rel=1e-15)
    assert stats.rms != pytest.approx(10.0)  # not the plain mean
    assert stats.samples == 3
    empty = MomentStats.of(np.array([]))
    assert math.isnan(empty.peak) and math.isnan(empty.rms) and empty.samples == 0


def test_zmp_margin_by_hand() -> None:
    """Sole 0.32 x 0.18 m: CoP (0.10, 0.02) is 0.06 m from the toe edge and 0.07 m from
    the side; (0, -0.085) is 5 mm inside the side edge; (0.2, 0) is 0.04 m outside."""
    cop = np.array([[0.10, 0.02], [0.0, -0.085], [0.2, 0.0]])
    np.testing.assert_allclose(zmp_margin(cop, (0.32, 0.18)), [0.06, 0.005, -0.04], atol=1e-15)


def test_criteria_windows_of_a_synthetic_walk() -> None:
    series = synthetic_series()
    c = criteria_of(series, end_time=len(KINDS) * MODULE_T)
    ref = reference(series, end_time=len(KINDS) * MODULE_T)
    # whole walk: 0.5 s (first lift-off) to 7.5 s (last touch-down), double support in
    assert (c.walk_start, c.walk_end) == pytest.approx((0.5, 7.5))
    assert c.peak_foot_moment == pytest.approx(ref["whole_peak"], rel=1e-12)
    assert c.rms_foot_moment == pytest.approx(ref["whole_rms"], rel=1e-12)
    assert c.whole_walk.samples == ref["whole_samples"]
    assert c.peak_foot_moment < SPIKE  # standing before and after is not the walk
    # 71 samples from 0.5 s to 7.5 s, two feet each, minus the 4 x 11 in the air
    assert c.whole_walk.samples == 2 * 71 - 4 * 11
    assert c.whole_walk_single_support.peak == pytest.approx(ref["single_walk_peak"], rel=1e-12)
    assert c.whole_walk_single_support.rms == pytest.approx(ref["single_walk_rms"], rel=1e-12)
    assert c.whole_walk_zmp_margin_min == pytest.approx(ref["margin_walk_min"], rel=1e-12)
    assert c.distance == pytest.approx(ref["distance"], rel=1e-12)
    assert c.walk_speed == pytest.approx(ref["walk_speed"], rel=1e-12)
    # steady part: modules 1 and 2 (2 s to 6 s), every foot in contact
    assert c.steady.peak == pytest.approx(ref["steady_peak"], rel=1e-12)
    assert c.steady.rms == pytest.approx(ref["steady_rms"], rel=1e-12)
    assert c.per_foot["left"].rms == pytest.approx(ref["left_rms"], rel=1e-12)
    assert c.per_foot["right"].peak == pytest.approx(ref["right_peak"], rel=1e-12)
    assert c.single_support.peak == pytest.approx(ref["single_peak"], rel=1e-12)
    assert c.single_support.rms == pytest.approx(ref["single_rms"], rel=1e-12)
    assert c.single_support.samples == 2 * 11  # two steady steps, 0.5 s to 1.5 s each
    assert c.zmp_margin_min == pytest.approx(ref["margin_min"], rel=1e-12)
    assert c.zmp_margin_mean == pytest.approx(ref["margin_mean"], rel=1e-12)
    assert c.steady_distance == pytest.approx(ref["steady_distance"], rel=1e-12)
    assert c.mean_speed == pytest.approx(ref["mean_speed"], rel=1e-12)
    # CoM x = 0.05 t^2, y = 0.02 t: by hand over 2 s to 6 s
    assert c.steady_distance == pytest.approx(math.hypot(0.05 * (36 - 4), 0.02 * 4), rel=1e-12)
    assert c.steps_completed == 4
    assert c.null_reasons == {}


def test_drive_figures_of_a_synthetic_walk() -> None:
    series = synthetic_series()
    c = criteria_of(series, end_time=len(KINDS) * MODULE_T)
    t = series.t
    assert c.torque_peak["knee"] == 3000.0  # the one saturated sample
    assert c.torque_peak["ankle"] == pytest.approx(40.0 * t[-1])
    assert c.torque_saturation == pytest.approx(1 / len(t))
    assert c.joint_speed_peak == pytest.approx(0.5 * t[-1])  # 4 rad/s > 2 rad/s
    assert c.velocity_limit_exceeded


def test_a_run_cut_short_ends_the_whole_walk_at_its_end() -> None:
    """A fall at 5.0 s (double support of the second steady step): the whole walk runs
    to the last sample; one steady step and the start module were completed."""
    series = synthetic_series(51)
    c = criteria_of(series, end_time=5.0)
    ref = reference(series, end_time=5.0)
    assert (c.walk_start, c.walk_end) == pytest.approx((0.5, 5.0))
    assert c.peak_foot_moment == pytest.approx(ref["whole_peak"], rel=1e-12)
    assert c.rms_foot_moment == pytest.approx(ref["whole_rms"], rel=1e-12)
    assert c.steps_completed == 2
    assert c.mean_speed == pytest.approx(ref["mean_speed"], rel=1e-12)
    assert c.steady_distance == pytest.approx(math.hypot(0.05 * (16 - 4), 0.02 * 2), rel=1e-12)


def test_standing_without_a_plan_gives_reasons_not_nan() -> None:
    """No walk and no single support: every sample is the walk; ZMP margin and steady
    speed cannot be computed, and the summary and console say why."""
    series = synthetic_series()
    series.single_support[:] = False
    series.contact[:] = True
    c = compute_criteria(
        series, walk=None, end_time=float(series.t[-1]), torque_limit=3000.0, velocity_limit=5.0
    )
    m = np.hypot(series.foot_moment[..., 0], series.foot_moment[..., 1])
    assert c.peak_foot_moment == AIRBORNE and c.whole_walk.samples == m.size  # all in contact
    assert c.rms_foot_moment == pytest.approx(math.sqrt(np.sum(m**2) / m.size), rel=1e-12)
    assert c.steps_completed == 0
    assert set(c.null_reasons) == {
        "whole_walk_single_support",
        "whole_walk_zmp_margin_min",
        "single_support",
        "zmp_margin_min",
        "zmp_margin_mean",
        "steady_distance",
        "mean_speed",
    }
    assert c.null_reasons["mean_speed"] == "no steady step was completed"
    assert "no gait given" in c.null_reasons["zmp_margin_min"]
    result = SimulationResult(
        status="completed",
        fall=None,
        series=series,
        criteria=c,
        config=SimulationConfig(),
        duration=float(series.t[-1]),
        wall_time={"simulation": 1.0, "ik": 0.0},
        robot="synthetic",
    )
    summary = result.summary()
    json.dumps(summary, allow_nan=False)  # null, never NaN
    nulls = {k for k, v in summary.items() if v is None}
    assert nulls == {
        "fall_time_s",
        "fall_cause",
        "fall_detail",
        "single_support_peak_foot_moment_Nm",
        "single_support_rms_foot_moment_Nm",
        "min_zmp_margin_m",
        "steady_mean_speed_mps",
        "stabiliser",
        "sensor_noise",
        "cop_bound_m",
    }
    assert set(summary["null_reasons"]) == nulls
    assert summary["null_reasons"]["stabiliser"] == "open loop (no stabiliser)"
    assert summary["null_reasons"]["single_support_rms_foot_moment_Nm"] == (
        "the plan has no single support"
    )
    assert summary["peak_foot_moment_Nm"] == AIRBORNE
    lines = "\n".join(result.headline())
    assert "nan" not in lines
    assert "single support n/a (the plan has no single support)" in lines
    assert "steady part n/a (no steady step was completed)" in lines
    assert f"whole walk {AIRBORNE:.0f}/{c.rms_foot_moment:.0f} N·m" in lines


def moments(series: SimSeries) -> np.ndarray:
    """Horizontal moment of each foot, sqrt(M_x^2 + M_y^2) written out, shape (n, 2)."""
    return np.sqrt(series.foot_moment[..., 0] ** 2 + series.foot_moment[..., 1] ** 2)


def quiet_criteria(series: SimSeries, walk: Plan | None, end_time: float, **limits: float):
    """``compute_criteria`` with every warning an error (a run never prints numpy noise)."""
    kwargs = {"torque_limit": 3000.0, "velocity_limit": 2.0} | limits
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return compute_criteria(series, walk=walk, end_time=end_time, **kwargs)


def test_single_support_per_foot_of_a_synthetic_walk() -> None:
    """Steady single support: the left foot supports in module 1 (the right swings), the
    right foot in module 2; each foot's figures are its own step's 11 samples."""
    series = synthetic_series()
    c = criteria_of(series, end_time=len(KINDS) * MODULE_T)
    m = moments(series)
    for module, foot, side in ((1, 0, "left"), (2, 1, "right")):
        rows = [
            i
            for i in range(len(series))
            if series.module[i] == module and series.single_support[i]
        ]
        stats = c.single_support_per_foot[side]
        assert stats.samples == len(rows) == 11
        assert stats.peak == pytest.approx(max(m[i, foot] for i in rows), rel=1e-12)
        rms = math.sqrt(sum(m[i, foot] ** 2 for i in rows) / len(rows))
        assert stats.rms == pytest.approx(rms, rel=1e-12)


@pytest.mark.parametrize("n", [57, 77])
def test_a_run_cut_short_in_double_support_ends_the_walk_at_its_last_sample(n: int) -> None:
    """Falls at 5.6 s and 7.6 s, both in double support after a touch-down (local time
    1.6 s): the whole walk still runs to the last sample, not to the last touch-down."""
    series = synthetic_series(n)
    end_time = float(series.t[-1])
    c = criteria_of(series, end_time=end_time)
    ref = reference(series, end_time=end_time)
    assert (c.walk_start, c.walk_end) == pytest.approx((0.5, end_time), abs=1e-12)
    assert c.walk_end == pytest.approx(ref["walk_end"], abs=1e-12)
    assert c.whole_walk.samples == ref["whole_samples"]
    assert c.distance == pytest.approx(ref["distance"], rel=1e-12)


def test_end_times_within_a_nanosecond_of_a_module_end_complete_it() -> None:
    """The run's end time is compared with module ends to 1e-9 s: ending exactly at the
    end of the second steady step, or a float rounding (1 ns) before it, completes it."""
    series = synthetic_series()
    by_hand = math.hypot(0.05 * (36 - 4), 0.02 * 4)  # CoM over 2 s to 6 s
    for end_time in (6.0, 6.0 - 1e-9):
        c = criteria_of(series.head(61), end_time=end_time)
        assert c.steps_completed == 3
        assert c.steady_distance == pytest.approx(by_hand, rel=1e-12)
    # a run that ends a nanosecond before the plan's end is not cut short
    c = criteria_of(series, end_time=len(KINDS) * MODULE_T - 1e-9)
    assert c.steps_completed == 4
    assert c.walk_end == pytest.approx(7.5, abs=1e-12)


def test_module_indices_outside_the_plan_clamp_to_its_first_and_last_module() -> None:
    """A plan of two modules (start 0-2 s, steady 2-8 s) under the four-module series:
    indices 2 and 3 count as the last (steady) module, index -1 as the first (start)."""
    series = synthetic_series()
    series.module[:5] = -1
    plan = Plan([Mod("start", 0.0, 2.0), Mod("steady", 2.0, 8.0)], GAIT)
    m = moments(series)
    steady = [
        m[i, f]
        for i in range(len(series))
        for f in (0, 1)
        if series.t[i] >= 2.0 - 1e-9 and series.contact[i, f]
    ]
    c = compute_criteria(series, walk=plan, end_time=8.0, torque_limit=3000.0, velocity_limit=2.0)
    assert c.steady.samples == len(steady)
    assert c.steady.rms == pytest.approx(math.sqrt(sum(v * v for v in steady) / len(steady)))


def test_without_a_plan_the_walk_runs_from_first_lift_off_to_last_touch_down() -> None:
    """No plan cannot end a run early: the whole walk is 0.5 s to 7.5 s as planned."""
    series = synthetic_series()
    c = quiet_criteria(series, None, end_time=float(series.t[-1]))
    assert (c.walk_start, c.walk_end) == pytest.approx((0.5, 7.5), abs=1e-12)
    assert c.steady.samples == int(series.contact.sum())  # every sample steady
    assert c.steps_completed == 0


def test_reasons_when_the_support_foot_never_touches_in_single_support() -> None:
    """Single support planned but the support foot never in contact: the single-support
    figures and ZMP margins are NaN, each with the reason spelled out."""
    series = synthetic_series()
    rows = np.flatnonzero(series.single_support)
    support = np.where(series.swing_side[rows] > 0, 1, 0)
    series.contact[rows, support] = False
    c = quiet_criteria(series, PLAN, end_time=8.0)
    never = "the support foot was never in contact in planned single support"
    assert c.null_reasons == {
        "whole_walk_single_support": never,
        "whole_walk_zmp_margin_min": never,
        "single_support": never + " (steady modules)",
        "zmp_margin_min": never + " (steady modules)",
        "zmp_margin_mean": never + " (steady modules)",
    }
    assert math.isnan(c.zmp_margin_min) and math.isnan(c.zmp_margin_mean)
    assert c.single_support.samples == 0


def test_reasons_with_a_plan_but_no_single_support_and_no_contact() -> None:
    """A planned walk whose series has no single support and no foot ever in contact:
    the sole size is known, so the margin's reason is the missing single support."""
    series = synthetic_series()
    series.single_support[:] = False
    series.contact[:] = False
    c = quiet_criteria(series, PLAN, end_time=8.0)
    none = "the plan has no single support"
    no_contact = "no foot in contact during the whole walk"
    assert c.null_reasons == {
        "peak_foot_moment": no_contact,
        "rms_foot_moment": no_contact,
        "whole_walk": no_contact,
        "whole_walk_single_support": none,
        "whole_walk_zmp_margin_min": none,
        "steady": "no foot in contact in the steady modules",
        "single_support": none + " (steady modules)",
        "zmp_margin_min": none + " (steady modules)",
        "zmp_margin_mean": none + " (steady modules)",
    }
    assert math.isnan(c.peak_foot_moment) and math.isnan(c.rms_foot_moment)


def test_reasons_without_a_plan_name_the_missing_sole_size() -> None:
    series = synthetic_series()
    c = quiet_criteria(series, None, end_time=8.0)
    no_gait = "no gait given, so no sole size"
    assert c.null_reasons == {
        "whole_walk_zmp_margin_min": no_gait,
        "zmp_margin_min": no_gait + " (steady modules)",
        "zmp_margin_mean": no_gait + " (steady modules)",
        "steady_distance": "no steady step was completed",
        "mean_speed": "no steady step was completed",
    }


def test_an_empty_run_has_reasons_and_no_drive_activity() -> None:
    """No sample at all: every moment figure and time is NaN with its reason; no drive
    ever saturated, and the torque and speed peaks over nothing are 0."""
    series = synthetic_series(0)
    c = quiet_criteria(series, PLAN, end_time=0.0)
    assert math.isnan(c.walk_start) and math.isnan(c.walk_end)
    assert math.isnan(c.distance) and math.isnan(c.walk_speed)
    assert c.steps_completed == 0
    assert c.torque_saturation == 0.0
    assert c.torque_peak == {"knee": 0.0, "ankle": 0.0}
    assert c.joint_speed_peak == 0.0 and not c.velocity_limit_exceeded
    assert c.null_reasons["walk_start"] == "no sample was measured"
    assert c.null_reasons["walk_end"] == "no sample was measured"
    assert c.null_reasons["steady_distance"] == "no steady step was completed"
    assert c.null_reasons["whole_walk"] == "no foot in contact during the whole walk"


def test_a_run_without_leg_joints_has_no_drive_peaks() -> None:
    """Samples but no leg joint measured: the torque and speed peaks are undefined (NaN,
    null with the same reason), not 0, and no flow limit is exceeded."""
    import dataclasses

    full = synthetic_series()
    n = len(full)
    series = dataclasses.replace(
        full, joint_names=(), torque=np.zeros((n, 0)), joint_velocities=np.zeros((n, 0))
    )
    c = quiet_criteria(series, PLAN, end_time=float(series.t[-1]))
    assert c.torque_peak == {}
    assert math.isnan(c.torque_peak_max) and math.isnan(c.joint_speed_peak)
    assert not c.velocity_limit_exceeded
    assert c.null_reasons["torque_peak_max"] == "no leg joint was measured"
    assert c.null_reasons["joint_speed_peak"] == "no leg joint was measured"


def test_a_run_of_one_sample_lasted_no_time() -> None:
    """One sample in single support: the whole walk is that sample, so no distance."""
    series = synthetic_series().rows(np.array([10]))  # t = 1.0 s, single support
    c = quiet_criteria(series, PLAN, end_time=1.0)
    assert c.walk_start == c.walk_end == pytest.approx(1.0)
    assert c.whole_walk.samples == 1
    no_time = "the whole walk lasted no time (no sample after its first)"
    assert c.null_reasons["distance"] == no_time
    assert c.null_reasons["walk_speed"] == no_time
    assert math.isnan(c.distance) and math.isnan(c.walk_speed)


def test_drive_figures_at_their_limits() -> None:
    """Small torques and speeds (below 1) are their own peaks; a drive exactly at the
    saturation fraction counts as saturated; a joint exactly at the flow limit does
    not exceed it."""
    series = synthetic_series(5)
    series.torque[:] = [[0.1, -0.2], [0.3, 0.05], [-0.4, 0.0], [0.0, 0.0], [0.0, 0.0]]
    series.joint_velocities[:] = [[0.1, -0.6], [0.2, 0.0], [0.0, 0.3], [0.0, 0.0], [0.0, 0.0]]
    c = quiet_criteria(series, PLAN, end_time=0.4, torque_limit=1000.0, velocity_limit=0.6)
    assert c.torque_peak == pytest.approx({"knee": 0.4, "ankle": 0.2})
    assert c.torque_peak_max == pytest.approx(0.4)
    assert c.joint_speed_peak == pytest.approx(0.6)
    assert not c.velocity_limit_exceeded  # 0.6 rad/s is not faster than 0.6 rad/s
    assert c.torque_saturation == 0.0
    series.torque[3, 1] = -1000.0 * SATURATION_FRACTION
    c = quiet_criteria(series, PLAN, end_time=0.4, torque_limit=1000.0, velocity_limit=0.5)
    assert c.torque_saturation == pytest.approx(1 / 5)
    assert c.velocity_limit_exceeded


def test_a_series_without_joint_names_has_no_torque_peaks() -> None:
    """Torques logged without joint names: no per-joint peak, and the peak is NaN with
    its reason."""
    series = synthetic_series()
    series.joint_names = ()
    c = quiet_criteria(series, PLAN, end_time=8.0)
    assert c.torque_peak == {}
    assert math.isnan(c.torque_peak_max)
    assert c.null_reasons == {"torque_peak_max": "no leg joint was measured"}
