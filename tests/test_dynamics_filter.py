"""The dynamics filter (docs/method.md §7.11).

Expected values come from outside the filter: the CoM shift must solve the cart-table
relation, checked by finite differences of the shift itself; the ZMP correction on a
hand-made wrench turned by a hand-made heading; and the filtered plan's centres of
pressure from a fresh inverse dynamics of the trajectory the filter returns, whose
ground moments on a rigid robot are then bounded by the normal force times the bound.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.pose import INDEX, N_COMPONENTS
from harmonic_gait.sim.dynamics_filter import (
    com_shift,
    default_cop_bound,
    filter_cop,
    zmp_correction,
)
from harmonic_gait.sim.feedforward import PlannedDynamics, planned_dynamics
from harmonic_gait.sim.robustness import RobustnessSettings, _prepare
from harmonic_gait.sim.simulation import SimOptions, plan_trajectory, simulate_walk

BOUND = 0.03


def _filter(sim, planned, radius, *, k_h=None, **options):
    """:func:`filter_cop` of a planned walk on ``sim``'s nominal model (its gait's k_h)."""
    k_h = planned.walk.gait.gait.k_h if k_h is None else k_h
    return filter_cop(
        sim.nominal_model, sim.robot, planned.frames, planned.trajectory, k_h, radius, **options
    )


@pytest.fixture(scope="module")
def filtered(lab_simulator, paper_one_step):
    return _filter(lab_simulator, paper_one_step, BOUND)


def _sole_moments(dynamics: PlannedDynamics) -> tuple[np.ndarray, np.ndarray]:
    """Normal force [N] and horizontal moment about the sole centre [N m] of each foot."""
    return dynamics.wrenches[:, :, 2], np.linalg.norm(dynamics.wrenches[:, :, 3:5], axis=2)


def test_the_com_shift_solves_the_cart_table_relation():
    """A smooth bump of wanted ZMP shift e: the returned shift c satisfies
    c - c''/w^2 = e, c'' by second differences of c itself, and the returned
    acceleration is that second difference; far from the bump the shift decays as
    exp(-w |t|), the anticipation of the bounded solution."""
    dt, omega = 0.002, 3.0
    t = np.arange(-4.0, 4.0, dt)
    e = np.stack([0.02 * np.exp(-(t**2) / 0.05), -0.01 * np.exp(-((t - 0.5) ** 2) / 0.02)], 1)
    shift, acceleration = com_shift(e, dt, omega)
    second = (shift[2:] - 2 * shift[1:-1] + shift[:-2]) / dt**2
    inner = slice(1, -1)
    np.testing.assert_allclose(shift[inner] - second / omega**2, e[inner], atol=2e-6)
    np.testing.assert_allclose(acceleration[inner], second, atol=2e-3)
    # the integral as a plain sum over every pair of samples, on a short stretch
    short, tt = e[1800:2300], t[1800:2300]
    direct = 0.5 * omega * dt * np.exp(-omega * np.abs(tt[:, None] - tt[None, :])) @ short
    np.testing.assert_allclose(com_shift(short, dt, omega)[0], direct, atol=1e-15)
    # before the bump the CoM already moves, decaying by exp(-w) per second away from it
    i1, i2 = np.searchsorted(t, [-2.0, -1.0])
    assert shift[i2, 0] / shift[i1, 0] == pytest.approx(np.exp(omega * 1.0), rel=1e-3)
    assert shift[i2, 0] > 1e-4


def _frames(yaw: float, single: bool) -> Frames:
    """Two hand-made frames: the right foot supports at the origin turned by ``yaw``, the
    left swings 0.2 m to its left (lifted 5 cm when ``single``)."""
    n = 2
    pose = np.zeros((n, N_COMPONENTS))
    pose[:, 1] = 0.2
    pose[:, 2] = 0.05 if single else 0.0
    pose[:, 5] = yaw
    support = np.zeros((n, 6))
    support[:, 5] = yaw
    return Frames(
        t=np.array([0.0, 0.01]),
        module=np.zeros(n, dtype=np.int64),
        swing_side=np.ones(n, dtype=np.int64),
        pose=pose,
        velocity=np.zeros_like(pose),
        acceleration=np.zeros_like(pose),
        support=support,
        com_z=1.0,
    )


def test_zmp_correction_pulls_each_cop_back_onto_the_bound():
    """The right foot turned 90 degrees carries 2000 N with its CoP 6 cm ahead of its
    centre (sole frame: +x is world +y): with a 4 cm bound the ZMP must move 2 cm back,
    i.e. (0, -0.02) in the world. In double support the left foot, with a centred CoP,
    takes a quarter of the load: the pull is three quarters of it."""
    yaw = np.pi / 2
    fz, cop = 2000.0, 0.06
    wrenches = np.zeros((2, 2, 6))
    wrenches[:, 1, 2] = fz
    # CoP x in the sole frame is -My/Fz in that frame; turned by +90 deg, the sole's y
    # axis is world -x, so a sole moment My_sole = -Fz * cop is a world Mx of +Fz * cop
    wrenches[:, 1, 3] = fz * cop
    dyn = PlannedDynamics(np.zeros(2), np.zeros((2, 12)), wrenches, np.zeros(2))
    correction, worst = zmp_correction(dyn, _frames(yaw, single=True), 0.04)
    np.testing.assert_allclose(correction, [[0.0, -0.02]] * 2, atol=1e-12)
    assert worst == pytest.approx(cop)
    wrenches[:, 0, 2] = fz / 3.0  # the left foot: a quarter of the whole
    correction, _ = zmp_correction(dyn, _frames(yaw, single=False), 0.04)
    np.testing.assert_allclose(correction, [[0.0, -0.015]] * 2, atol=1e-12)
    correction, worst = zmp_correction(dyn, _frames(yaw, single=False), 0.07)
    np.testing.assert_allclose(correction, 0.0, atol=1e-15)  # within the bound: no pull


def test_zmp_correction_turns_the_pull_by_the_soles_heading():
    """A CoP with both components, (5, 3) cm under the right sole turned 30 degrees, with
    a 4 cm bound: the pull (-(1 - 0.04 / |p|) p in the sole frame) turned into the world by
    the heading, written out as a rotation matrix; the largest distance is |p|."""
    yaw, fz = np.radians(30.0), 1500.0
    p = np.array([0.05, 0.03])
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.array([[c, -s], [s, c]])
    sole_moment = np.array([fz * p[1], -fz * p[0]])  # (M_x, M_y) in the sole frame
    wrenches = np.zeros((2, 2, 6))
    wrenches[:, 1, 2] = fz
    wrenches[:, 1, 3:5] = turn @ sole_moment
    dyn = PlannedDynamics(np.zeros(2), np.zeros((2, 12)), wrenches, np.zeros(2))
    correction, worst = zmp_correction(dyn, _frames(yaw, single=True), 0.04)
    r = np.hypot(*p)
    np.testing.assert_allclose(correction, [turn @ (-(1.0 - 0.04 / r) * p)] * 2, atol=1e-12)
    assert worst == pytest.approx(r)


def test_one_pass_moves_the_com_by_the_bounded_solution(lab_simulator, paper_one_step):
    """One pass: the CoM shift is com_shift of the ZMP correction of the unfiltered plan's
    own inverse dynamics, with w0 = sqrt(g / z_c) and the frames' step; the frames' CoM
    rates change by the shift's first and second differences, the other components not
    at all."""
    one = _filter(lab_simulator, paper_one_step, BOUND, max_passes=1)
    dyn = planned_dynamics(
        lab_simulator.nominal_model,
        lab_simulator.robot,
        paper_one_step.trajectory,
        paper_one_step.frames,
    )
    correction, _ = zmp_correction(dyn, paper_one_step.frames, BOUND)
    dt = paper_one_step.frames.t[1] - paper_one_step.frames.t[0]
    omega = np.sqrt(9.81 / paper_one_step.frames.com_z)
    expected, _ = com_shift(correction, dt, omega)
    np.testing.assert_allclose(one.com_shift, expected, atol=1e-12)
    cols = [INDEX["com_x"], INDEX["com_y"]]
    dv = one.frames.velocity[:, cols] - paper_one_step.frames.velocity[:, cols]
    da = one.frames.acceleration[:, cols] - paper_one_step.frames.acceleration[:, cols]
    inner = slice(1, -1)
    central = (expected[2:] - expected[:-2]) / (2 * dt)
    np.testing.assert_allclose(dv[inner], central, atol=1e-12)
    second = (expected[2:] - 2 * expected[1:-1] + expected[:-2]) / dt**2
    np.testing.assert_allclose(da[inner], second, atol=2e-3 * np.abs(second).max())
    assert np.abs(da).max() > 0.01  # the CoM does accelerate differently
    others = [i for i in range(paper_one_step.frames.pose.shape[1]) if i not in cols]
    for name in ("pose", "velocity", "acceleration"):
        np.testing.assert_array_equal(
            getattr(one.frames, name)[:, others], getattr(paper_one_step.frames, name)[:, others]
        )


def test_filtered_plan_keeps_its_cops_within_the_bound(lab_simulator, paper_one_step, filtered):
    """A fresh inverse dynamics of the filtered trajectory: on a rigid robot every sole's
    moment about its centre is at most its F_z times the bound, plus the filter's ZMP
    tolerance (1 mm) times the whole load, where the unfiltered plan needs up to twice
    the bound; the CoM moved by centimetres, not more."""
    fz0, m0 = _sole_moments(
        planned_dynamics(
            lab_simulator.nominal_model,
            lab_simulator.robot,
            paper_one_step.trajectory,
            paper_one_step.frames,
        )
    )
    dyn = planned_dynamics(
        lab_simulator.nominal_model, lab_simulator.robot, filtered.trajectory, filtered.frames
    )
    fz, moment = _sole_moments(dyn)
    total = fz.sum(axis=1, keepdims=True)
    assert np.all(moment <= np.maximum(fz, 0.0) * BOUND + 0.001 * total)
    assert np.max(m0[fz0 > 100.0] / fz0[fz0 > 100.0]) > 1.5 * BOUND  # the filter had work
    assert moment.max() < 0.6 * m0.max()
    assert filtered.cop_radius < 0.04
    shifted = filtered.frames.pose[:, [INDEX["com_x"], INDEX["com_y"]]]
    original = paper_one_step.frames.pose[:, [INDEX["com_x"], INDEX["com_y"]]]
    np.testing.assert_allclose(shifted - original, filtered.com_shift, atol=1e-12)
    assert 0.003 < np.abs(filtered.com_shift).max() < 0.05
    # the feet's targets are the plan's: only the CoM moved
    np.testing.assert_array_equal(filtered.frames.swing_foot, paper_one_step.frames.swing_foot)
    np.testing.assert_array_equal(filtered.frames.support, paper_one_step.frames.support)
    assert 1 <= filtered.passes <= 5


def test_a_bound_the_plan_keeps_changes_nothing(lab_simulator, paper_one_step):
    """With a bound wider than any planned CoP the filter runs no pass."""
    out = _filter(lab_simulator, paper_one_step, 0.5)
    assert out.passes == 0
    np.testing.assert_array_equal(out.com_shift, 0.0)
    np.testing.assert_array_equal(out.trajectory.joints, paper_one_step.trajectory.joints)
    assert out.trajectory.meta["cop_bound"] == 0.5
    assert "cop_bound" not in paper_one_step.trajectory.meta  # the plan given is left as it was


@pytest.mark.parametrize("radius", [0.0, -0.01, float("nan")])
def test_a_bound_not_above_zero_is_refused(lab_simulator, paper_one_step, radius):
    with pytest.raises(ConfigError) as e:
        _filter(lab_simulator, paper_one_step, radius, k_h=0.5)
    err = e.value
    assert (err.source, err.field, err.allowed) == (
        "<library call>",
        "cop_bound",
        "a distance > 0 m",
    )
    assert err.value is radius


@pytest.mark.parametrize("passes", [0, -1])
def test_no_pass_at_all_is_refused(lab_simulator, paper_one_step, passes):
    with pytest.raises(ConfigError) as e:
        _filter(lab_simulator, paper_one_step, BOUND, k_h=0.5, max_passes=passes)
    err = e.value
    assert (err.source, err.field, err.value, err.allowed) == (
        "<library call>",
        "max_passes",
        passes,
        ">= 1",
    )


def test_the_filter_stops_at_its_tolerance_or_its_last_pass(
    lab_simulator, paper_one_step, filtered
):
    """The default run stops at the first pass whose wanted ZMP shift is within 1 mm: its
    last pass is, the one before was not; one pass allowed runs one; a tolerance never
    met runs the five passes allowed by default."""
    left, _ = zmp_correction(filtered.dynamics, filtered.frames, BOUND)
    assert np.abs(left).max() <= 1e-3
    before = _filter(lab_simulator, paper_one_step, BOUND, max_passes=filtered.passes - 1)
    assert before.passes == filtered.passes - 1
    assert np.abs(zmp_correction(before.dynamics, before.frames, BOUND)[0]).max() > 1e-3
    one = _filter(lab_simulator, paper_one_step, BOUND, max_passes=1)
    assert one.passes == 1
    endless = _filter(lab_simulator, paper_one_step, BOUND, tolerance=0.0)
    assert endless.passes == 5


def test_simulate_walk_plans_through_the_filter_and_says_so(lab_simulator):
    """``SimOptions(cop_bound=...)``: the replayed trajectory is the filter's (the same as
    an independent filter of the same plan), and the result and its summary say so;
    with the feedforward the simulated paper_one_step's peak foot moment falls below the
    unfiltered paper_one_step's."""
    gait = load_preset("paper")
    plain = simulate_walk(
        gait, steps=1, simulator=lab_simulator, options=SimOptions(feedforward=True)
    )
    res = simulate_walk(
        gait,
        steps=1,
        simulator=lab_simulator,
        options=SimOptions(feedforward=True, cop_bound=BOUND),
    )
    planned = plan_trajectory(gait, lab_simulator.robot, steps=1)
    expected = _filter(lab_simulator, planned, BOUND)
    np.testing.assert_allclose(res.trajectory.joints, expected.trajectory.joints, atol=1e-12)
    assert res.cop_bound == BOUND and plain.cop_bound is None
    assert res.summary()["cop_bound_m"] == BOUND
    assert "CoP bound 30 mm" in res.loop_description()
    assert not res.fell and not plain.fell
    assert res.criteria.peak_foot_moment < 0.85 * plain.criteria.peak_foot_moment


def test_robustness_plans_both_modes_through_the_filter():
    """``RobustnessSettings(cop_bound=...)``: the short paper_one_step of every case is the
    filtered plan."""
    settings = RobustnessSettings(steps=3, cop_bound=BOUND)
    case = _prepare(load_preset("paper"), None, settings)
    plain = _prepare(load_preset("paper"), None, RobustnessSettings(steps=3))
    assert case.trajectory.meta["cop_bound"] == BOUND
    assert "cop_bound" not in plain.trajectory.meta
    assert np.abs(case.frames["com_y"] - plain.frames["com_y"]).max() > 0.003


def test_the_filter_reads_the_frames_step_not_their_clock(lab_simulator, paper_one_step):
    """A paper_one_step whose clock starts at 100 s, not 0, is filtered alike: the time step is a
    difference of frame times (one pass, the same shift)."""
    from dataclasses import replace

    k_h = paper_one_step.walk.gait.gait.k_h
    late_frames = replace(paper_one_step.frames, t=paper_one_step.frames.t + 100.0)
    late_trajectory = replace(paper_one_step.trajectory, t=paper_one_step.trajectory.t + 100.0)
    one = _filter(lab_simulator, paper_one_step, BOUND, max_passes=1)
    late = filter_cop(
        lab_simulator.nominal_model,
        lab_simulator.robot,
        late_frames,
        late_trajectory,
        k_h,
        BOUND,
        max_passes=1,
    )
    np.testing.assert_allclose(late.com_shift, one.com_shift, atol=1e-9)


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        ({}, 0.18 / 6),  # the laboratory biped's 0.32 x 0.18 m sole: 3 cm
        ({"foot_width": 0.12}, 0.12 / 6),
        ({"foot_length": 0.15, "foot_width": 0.2}, 0.15 / 6),  # the nearer edge is the toe
    ],
)
def test_the_default_bound_is_a_third_of_the_way_to_the_nearer_sole_edge(overrides, expected):
    assert default_cop_bound(load_preset("paper", overrides)) == pytest.approx(expected, abs=1e-15)


def test_simulate_cop_bound_auto_takes_the_gaits_sole(tmp_path):
    """``hgait simulate --cop-bound auto``: the bound of the gait's own sole reaches the
    walk (``cop_bound_m`` in its summary), a sole changed by ``--set`` included."""
    from harmonic_gait.cli import main

    for width, out in ((None, "paper"), (0.15, "narrow")):
        extra = ["--set", f"foot_width={width}"] if width else []
        args = ["simulate", "--preset", "paper", "--steps", "1", "--cop-bound", "auto"]
        assert main([*args, *extra, "--out", str(tmp_path / out)]) == 0
    for out, width in (("paper", 0.18), ("narrow", 0.15)):
        summary = json.loads((tmp_path / out / "summary.json").read_text())
        assert summary["cop_bound_m"] == pytest.approx(width / 6, abs=1e-12)
