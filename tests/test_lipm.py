"""Tests of the simplified model (docs/method.md §9): pendulum, ZMP plan, periodic BVP, preview."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.pose import LEFT, RIGHT
from harmonic_gait.simplified import lipm

# The paper's walk (docs/method.md §4): v = 0.08 m/s, L = 0.4 m, feet 0.35 m apart, z_c = 1.2 m.
PAPER = {"speed": 0.08, "step_length": 0.4, "foot_spacing": 0.35, "com_height": 1.2}
STEPS = 10
G = lipm.GRAVITY


@pytest.fixture(scope="module")
def paper_walk() -> lipm.LipmWalk:
    return lipm.solve_walk(**PAPER, steps=STEPS)


@pytest.fixture(scope="module")
def paper_preview(paper_walk: lipm.LipmWalk) -> lipm.LipmSolution:
    return paper_walk.preview(0.005)


def _module_zmp_reference(gait: lipm.PeriodicGait, t: np.ndarray) -> np.ndarray:
    """Plain piecewise-linear ZMP of one module, built from the footholds only."""
    fh = gait.footholds
    T_m = gait.module_duration
    knots = [0.0, gait.double_support * T_m, T_m]
    return np.column_stack(
        [
            np.interp(t, knots, [fh["rear"][i], fh["support"][i], fh["support"][i]])
            for i in range(2)
        ]
    )


# -- footholds and ZMP plan ------------------------------------------------------------


def test_footholds_follow_spec_pattern() -> None:
    fh = lipm.plan_footholds(0.4, 0.35, 3)
    assert fh.kind == ("start", "steady", "steady", "steady", "stop")
    np.testing.assert_array_equal(fh.swing_side, [LEFT, RIGHT, LEFT, RIGHT, LEFT])
    travel = fh.swing_to[:, 0] - fh.swing_from[:, 0]
    np.testing.assert_allclose(travel, [0.4, 0.8, 0.8, 0.8, 0.4])
    # lateral positions never change: each foot stays on its side
    np.testing.assert_allclose(fh.swing_to[:, 1], fh.swing_side * 0.175)
    np.testing.assert_allclose(fh.support[:, 1], -fh.swing_side * 0.175)
    # the last foot lands beside the support foot
    np.testing.assert_allclose(fh.swing_to[-1, 0], fh.support[-1, 0])
    positions, sides = fh.sequence
    # initial stance (swing foot of module 0 first), then the landings, sides alternating
    np.testing.assert_allclose(positions[:2], [[0.0, 0.175], [0.0, -0.175]])
    np.testing.assert_array_equal(sides[2:], fh.swing_side)
    np.testing.assert_array_equal(sides[1:] * sides[:-1], -np.ones(len(sides) - 1))
    np.testing.assert_allclose(positions[-1], [1.6, 0.175])


def test_footholds_first_side_right_mirrors() -> None:
    a = lipm.plan_footholds(0.3, 0.2, 2)
    b = lipm.plan_footholds(0.3, 0.2, 2, first_side="right")
    np.testing.assert_array_equal(b.swing_side, -a.swing_side)
    np.testing.assert_allclose(b.swing_to * [1, -1], a.swing_to)


def test_zmp_plan_on_support_foot_and_continuous(paper_walk: lipm.LipmWalk) -> None:
    plan = paper_walk.plan
    fh = paper_walk.footholds
    # continuous at every breakpoint
    np.testing.assert_allclose(plan.end[:-1], plan.start[1:])
    T_m = paper_walk.module_duration
    T_ds = 0.45 * T_m
    for m in range(fh.n_modules):
        t_ss = m * T_m + np.linspace(T_ds, T_m, 7)[:-1]
        np.testing.assert_allclose(plan(t_ss), np.tile(fh.support[m], (6, 1)), atol=1e-15)
        # halfway through double support the ZMP is halfway between the feet
        prev = plan(m * T_m)
        mid = plan(m * T_m + 0.5 * T_ds)
        np.testing.assert_allclose(mid, 0.5 * (prev + fh.support[m]), atol=1e-12)
    np.testing.assert_allclose(plan(-1.0), [0.0, 0.0])
    np.testing.assert_allclose(plan(1e3), [0.4 * (STEPS + 1), 0.0])


def test_zmp_plan_derivatives_match_finite_differences() -> None:
    for shape in ("linear", "cosine"):
        plan = lipm.solve_walk(**PAPER, steps=2, shape=shape).plan
        # sample away from breakpoints (the linear plan has kinks there)
        t = np.linspace(plan.times[0], plan.times[-1], 3001)
        t = t[np.min(np.abs(t[:, None] - plan.times[None, :]), axis=1) > 1e-3]
        h = 1e-5
        _, dp, ddp = plan.evaluate(t)
        np.testing.assert_allclose(dp, (plan(t + h) - plan(t - h)) / (2 * h), atol=1e-7)
        fd2 = (plan.evaluate(t + h)[1] - plan.evaluate(t - h)[1]) / (2 * h)
        np.testing.assert_allclose(ddp, fd2, atol=1e-5)


def test_zmp_inset_moves_target_toward_midline() -> None:
    fh = lipm.plan_footholds(0.4, 0.35, 1)
    plan = lipm.zmp_plan(fh, 5.0, 0.45, zmp_inset=0.03)
    t_ss = 4.0  # single support of module 0: right foot supports
    np.testing.assert_allclose(plan(t_ss), [0.0, -0.175 + 0.03])


def test_zmp_plan_segments_by_hand_on_footholds_off_the_origin() -> None:
    """Every segment of a three-module plan, written out from the docstring's timing: a
    stance off the origin (so the middle of the stance is not zero), the left foot
    swinging first, a 5 cm inset toward the midline (+y under the right foot)."""
    fh = lipm.Footholds(
        step_length=0.3,
        foot_spacing=0.4,
        left0=np.array([1.0, 0.5]),
        right0=np.array([1.0, 0.1]),
        kind=("start", "steady", "stop"),
        swing_side=np.array([LEFT, RIGHT, LEFT]),
        support=np.array([[1.0, 0.1], [1.3, 0.5], [1.6, 0.1]]),
        swing_from=np.array([[1.0, 0.5], [1.0, 0.1], [1.3, 0.5]]),
        swing_to=np.array([[1.3, 0.5], [1.6, 0.1], [1.6, 0.5]]),
    )
    plan = lipm.zmp_plan(fh, 2.0, 0.25, zmp_inset=0.05, t_pre=1.0, t_post=1.5)
    middle, under = [1.0, 0.3], [[1.0, 0.15], [1.3, 0.45], [1.6, 0.15]]
    final = [1.6, 0.3]
    segments = [  # (duration, start, end, phase, module)
        (1.0, middle, middle, "stand", -1),
        (0.5, middle, under[0], "double", 0),
        (1.5, under[0], under[0], "single", 0),
        (0.5, under[0], under[1], "double", 1),
        (1.5, under[1], under[1], "single", 1),
        (0.5, under[1], under[2], "double", 2),
        (1.5, under[2], under[2], "single", 2),
        (0.5, under[2], final, "double", 2),
        (1.5, final, final, "stand", 3),
    ]
    np.testing.assert_allclose(
        plan.times, -1.0 + np.cumsum([0.0] + [d for d, *_ in segments]), atol=1e-12
    )
    np.testing.assert_allclose(plan.start, [a for _, a, *_ in segments], atol=1e-12)
    np.testing.assert_allclose(plan.end, [b for _, _, b, *_ in segments], atol=1e-12)
    assert plan.phase == tuple(ph for *_, ph, _ in segments)
    assert plan.module.tolist() == [m for *_, m in segments]
    assert plan.shape == "linear" and plan.duration == pytest.approx(9.0)
    # outside the plan the ZMP holds the stances' middles
    np.testing.assert_allclose(plan([-5.0, 20.0]), [middle, final], atol=1e-12)


def test_zmp_plan_defaults_are_the_documented_ones() -> None:
    """double_support 0.45, t_pre = t_post = 2 s, the linear shape, no inset."""
    fh = lipm.plan_footholds(0.4, 0.35, 2)
    plan = lipm.zmp_plan(fh, 5.0)
    assert plan.times[0] == pytest.approx(-2.0)
    assert plan.times[2] == pytest.approx(0.45 * 5.0)
    assert plan.times[-1] == pytest.approx(4 * 5.0 + 0.45 * 5.0 + 2.0)
    assert plan.shape == "linear"
    np.testing.assert_allclose(plan.end[1], fh.support[0], atol=1e-12)
    cosine = lipm.zmp_plan(fh, 5.0, shape="cosine")
    assert cosine.shape == "cosine"
    np.testing.assert_allclose(cosine.times, plan.times)


# -- periodic boundary-value problem ---------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"shape": "cosine"},
        {"double_support": 0.2, "zmp_inset": 0.02},
        {"swing_side": RIGHT},
    ],
)
@pytest.mark.parametrize(
    "params",
    [PAPER, {"speed": 0.5, "step_length": 0.3, "foot_spacing": 0.2, "com_height": 0.8}],
)
def test_periodic_boundary_conditions(params: dict, kwargs: dict) -> None:
    gait = lipm.solve_periodic(**params, **kwargs)
    T_m = gait.module_duration
    ends = gait.evaluate([0.0, T_m], wrap=False)
    L = params["step_length"]
    x, v = ends.com, ends.com_velocity
    assert abs(x[1, 0] - (x[0, 0] + L)) < 1e-9
    assert abs(v[1, 0] - v[0, 0]) < 1e-9
    assert abs(x[1, 1] + x[0, 1]) < 1e-9
    assert abs(v[1, 1] + v[0, 1]) < 1e-9
    assert gait.periodicity_error < 1e-9
    # the CoM really sways: not a trivial solution
    assert abs(x[0, 1]) > 0.1 * params["foot_spacing"] / 2


@pytest.mark.parametrize("shape", ["linear", "cosine"])
def test_periodic_zmp_recomputed_from_acceleration_matches_plan(shape: str) -> None:
    gait = lipm.solve_periodic(**PAPER, shape=shape)
    t = np.linspace(0.0, gait.module_duration, 5001)
    sol = gait.evaluate(t, wrap=False)
    omega2 = G / PAPER["com_height"]
    zmp = sol.com - sol.com_acceleration / omega2
    if shape == "linear":
        ref = _module_zmp_reference(gait, t)
    else:
        fh, T_ds = gait.footholds, gait.double_support * gait.module_duration
        s = np.clip(t / T_ds, 0.0, 1.0)[:, None]
        ref = fh["rear"] + (fh["support"] - fh["rear"]) * 0.5 * (1 - np.cos(np.pi * s))
    assert np.abs(zmp - ref).max() < 1e-9
    assert sol.max_zmp_error() < 1e-9


def test_periodic_continues_smoothly_across_modules() -> None:
    gait = lipm.solve_periodic(**PAPER)
    T_m = gait.module_duration
    eps = 1e-7
    for k in (1, 2, 3):
        a = gait.evaluate(k * T_m - eps)
        b = gait.evaluate(k * T_m + eps)
        np.testing.assert_allclose(a.com, b.com, atol=1e-7)
        np.testing.assert_allclose(a.com_velocity, b.com_velocity, atol=1e-6)
    # module 1 is module 0 shifted by L and mirrored
    t = np.linspace(0.0, T_m, 101)[:-1]
    m0, m1 = gait.evaluate(t), gait.evaluate(t + T_m)
    np.testing.assert_allclose(m1.com_x, m0.com_x + 0.4, atol=1e-12)
    np.testing.assert_allclose(m1.com_y, -m0.com_y, atol=1e-12)
    # mean speed is the requested one
    advance = gait.evaluate(10 * T_m).com_x[0] - gait.evaluate(0.0).com_x[0]
    assert advance / (10 * T_m) == pytest.approx(0.08)


def test_periodic_matches_numerical_integration() -> None:
    """The closed form against a plain ODE integration of x'' = w^2 (x - p(t))."""
    gait = lipm.solve_periodic(**PAPER)
    omega2 = G / PAPER["com_height"]
    x0 = gait.evaluate(0.0, wrap=False)

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        p = _module_zmp_reference(gait, np.array([t]))[0]
        return np.concatenate([z[2:], omega2 * (z[:2] - p)])

    T_ds = gait.double_support * gait.module_duration
    t_eval = np.linspace(0.0, T_ds + 0.5, 60)  # across the phase change; unstable after
    z0 = np.concatenate([x0.com[0], x0.com_velocity[0]])
    out = solve_ivp(
        rhs, (0.0, t_eval[-1]), z0, t_eval=t_eval, rtol=1e-11, atol=1e-13, max_step=0.01
    )
    ref = gait.evaluate(t_eval, wrap=False)
    np.testing.assert_allclose(out.y[:2].T, ref.com, atol=1e-7)


def test_closed_form_derivatives_match_finite_differences(paper_walk: lipm.LipmWalk) -> None:
    h = 1e-5
    gait = lipm.solve_periodic(**PAPER, shape="cosine")
    for obj, t in (
        (paper_walk, np.linspace(-1.0, 62.0, 2001)),
        (gait, np.linspace(0.01, 9.99, 999)),
    ):
        # the jerk jumps at the plan's breakpoints: keep the samples off them by > h
        knots = np.concatenate([obj.plan.times + k * 5.0 for k in (0, 1)])
        t = t[np.min(np.abs(t[:, None] - knots[None, :]), axis=1) > 1e-3]
        s, sp, sm = obj.evaluate(t), obj.evaluate(t + h), obj.evaluate(t - h)
        np.testing.assert_allclose(s.com_velocity, (sp.com - sm.com) / (2 * h), atol=1e-8)
        fd2 = (sp.com_velocity - sm.com_velocity) / (2 * h)
        np.testing.assert_allclose(s.com_acceleration, fd2, atol=1e-6)


# -- whole walk ------------------------------------------------------------------------


def test_walk_zmp_and_rest_at_both_ends(paper_walk: lipm.LipmWalk) -> None:
    t = paper_walk.times(0.01)
    sol = paper_walk.evaluate(t)
    assert sol.max_zmp_error() < 1e-9
    first, last = paper_walk.evaluate([paper_walk.t_start, paper_walk.t_end]).com[[0, 1]]
    np.testing.assert_allclose(first, [0.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(last, [0.4 * (STEPS + 1), 0.0], atol=1e-3)
    far = paper_walk.evaluate([-100.0, 200.0])
    np.testing.assert_allclose(far.com, [[0.0, 0.0], [4.4, 0.0]], atol=1e-12)
    np.testing.assert_allclose(far.com_velocity, 0.0, atol=1e-12)


def test_walk_takes_every_argument_it_is_given() -> None:
    """A walk with no default left: its footholds and ZMP plan are the ones built from the
    same arguments by hand, its pendulum is the one of its own gravity (the ZMP of the
    closed form recomputed with that omega is on the plan), and its preview runs with
    the weights it is given."""
    kwargs = {
        "double_support": 0.3,
        "shape": "cosine",
        "zmp_inset": 0.02,
        "t_pre": 1.0,
        "t_post": 3.0,
    }
    walk = lipm.solve_walk(
        0.1, 0.3, 0.25, 0.9, 2, first_side=RIGHT, lift_height=0.05,
        swing_shape="cycloid", gravity=9.0, **kwargs,
    )  # fmt: skip
    fh = lipm.plan_footholds(0.3, 0.25, 2, first_side=RIGHT)
    plan = lipm.zmp_plan(fh, 3.0, **kwargs)
    np.testing.assert_array_equal(walk.footholds.swing_side, fh.swing_side)
    np.testing.assert_allclose(walk.plan.times, plan.times)
    np.testing.assert_allclose(walk.plan.start, plan.start)
    np.testing.assert_allclose(walk.plan.end, plan.end)
    assert walk.plan.shape == "cosine" and walk.plan.phase == plan.phase
    assert (walk.double_support, walk.lift_height, walk.swing_shape) == (0.3, 0.05, "cycloid")
    assert (walk.com_height, walk.gravity) == (0.9, 9.0)
    assert walk.omega == pytest.approx(math.sqrt(9.0 / 0.9))
    t = walk.times(0.01)
    sol, ref = walk.evaluate(t), plan(t)
    assert sol.max_zmp_error() < 1e-9
    np.testing.assert_allclose(sol.zmp_ref, ref, atol=1e-12)
    preview = walk.preview(0.01, preview_time=1.0, q_e=3.0, r=2e-5)
    direct = lipm.preview_control(
        ref[:, 0], ref[:, 1], 0.01, 0.9, preview_time=1.0, q_e=3.0, r=2e-5, gravity=9.0
    )
    np.testing.assert_allclose(preview.com, direct.com, atol=1e-12)
    np.testing.assert_allclose(preview.t, t)
    default = lipm.preview_control(ref[:, 0], ref[:, 1], 0.01, 0.9, gravity=9.0)
    np.testing.assert_allclose(walk.preview(0.01).com, default.com, atol=1e-12)


def test_max_zmp_error_over_a_mask() -> None:
    """The largest |zmp - zmp_ref| of either axis, over the masked samples only, and 0 for
    none: a hand-made solution."""
    sol = lipm.LipmSolution(
        t=np.arange(3.0),
        com=np.zeros((3, 2)),
        com_velocity=np.zeros((3, 2)),
        com_acceleration=np.zeros((3, 2)),
        zmp=np.array([[0.0, 0.5], [0.1, 0.0], [0.0, -0.02]]),
        zmp_ref=np.zeros((3, 2)),
        com_height=1.0,
        gravity=G,
    )
    assert sol.max_zmp_error() == pytest.approx(0.5)
    assert sol.max_zmp_error(np.array([False, True, True])) == pytest.approx(0.1)
    assert sol.max_zmp_error(np.array([False, False, True])) == pytest.approx(0.02)
    assert sol.max_zmp_error(np.zeros(3, dtype=bool)) == 0.0


def test_walk_steady_modules_equal_periodic_solution(paper_walk: lipm.LipmWalk) -> None:
    fh = paper_walk.footholds
    T_m = paper_walk.module_duration
    tl = np.linspace(0.0, T_m, 501)
    for m in (3, 6):
        gait = lipm.solve_periodic(**PAPER, swing_side=int(fh.swing_side[m]))
        a = paper_walk.evaluate(tl + paper_walk.module_start[m])
        b = gait.evaluate(tl, wrap=False)
        shift = np.array([fh.swing_from[m, 0], 0.0])
        np.testing.assert_allclose(a.com, b.com + shift, atol=1e-9)
        np.testing.assert_allclose(a.com_velocity, b.com_velocity, atol=1e-9)


def test_walk_swing_foot_and_feet(paper_walk: lipm.LipmWalk) -> None:
    fh = paper_walk.footholds
    T_m = paper_walk.module_duration
    for m in range(fh.n_modules):
        t0 = paper_walk.module_start[m]
        ds = paper_walk.swing(t0 + np.array([0.1, 2.0]))
        np.testing.assert_allclose(ds.position[:, :2], np.tile(fh.swing_from[m], (2, 1)))
        np.testing.assert_allclose(ds.position[:, 2], 0.0)
        mid = paper_walk.swing(t0 + 0.5 * (0.45 + 1.0) * T_m).position[0]
        assert mid[2] == pytest.approx(0.04)
        end = paper_walk.swing(t0 + T_m - 1e-9).position[0]
        np.testing.assert_allclose(end[:2], fh.swing_to[m], atol=1e-9)
    t = paper_walk.times(0.05)
    left, right = paper_walk.feet(t)
    assert np.all(left[:, 1] == pytest.approx(0.175)) and np.all(right[:, 1] == -0.175)
    assert np.all(np.diff(left[:, 0]) >= -1e-12) and np.all(np.diff(right[:, 0]) >= -1e-12)
    assert left[-1, 0] == pytest.approx(4.4) and right[-1, 0] == pytest.approx(4.4)
    # at most one foot is off the ground
    assert np.all(np.minimum(left[:, 2], right[:, 2]) == 0.0)


@pytest.mark.parametrize("wrap_side", [LEFT, RIGHT])
def test_periodic_swing_continues_on_the_other_foot(wrap_side: int) -> None:
    """Past module 0 the swing foot is the other foot: in module 1 the support foot of
    module 0, ``(L, -side s/2)``, lifts off at ``T_m + T_ds`` and lands ``2L`` ahead at
    ``2 T_m``; module 2 is module 0 moved by ``2L``. Positions from the footholds, not from
    the module's own pattern; the lift stays upward on every module."""
    L, s, h = 0.4, 0.35, 0.04
    gait = lipm.solve_periodic(0.08, L, s, 1.2, swing_side=wrap_side, lift_height=h)
    T_m, T_ds, y = gait.module_duration, 0.45 * gait.module_duration, wrap_side * s / 2
    t = np.array([T_m + T_ds, 1.5 * T_m + 0.5 * T_ds, 2 * T_m - 1e-9, 2 * T_m + T_ds])
    out = gait.swing(t)
    np.testing.assert_allclose(
        out.position, [[L, -y, 0.0], [2 * L, -y, h], [3 * L, -y, 0.0], [2 * L, y, 0.0]], atol=1e-6
    )
    np.testing.assert_allclose(out.t, t)
    # module 1 mirrors module 0's velocities in y (a time-shifted copy of it, moved by L)
    tau = np.linspace(T_ds, T_m, 7, endpoint=False)
    first, second = gait.swing(tau), gait.swing(tau + T_m)
    np.testing.assert_allclose(second.position[:, 0], first.position[:, 0] + L, atol=1e-12)
    np.testing.assert_allclose(second.velocity * [1, -1, 1], first.velocity, atol=1e-12)
    np.testing.assert_allclose(second.acceleration * [1, -1, 1], first.acceleration, atol=1e-12)
    # unwrapped, the module's own pattern: before lift-off the foot rests at the rear
    np.testing.assert_allclose(gait.swing([T_m + T_ds], wrap=False).position, [[2 * L, y, 0.0]])
    np.testing.assert_allclose(gait.swing([0.5 * T_ds], wrap=False).position, [[0.0, y, 0.0]])


# -- preview control -------------------------------------------------------------------


def test_preview_gains_structure() -> None:
    gains = lipm.preview_gains(0.005, 1.2)
    assert gains.horizon == 320
    assert gains.G_p[0] == pytest.approx(-gains.G_i)
    # the preview gains fade over the horizon
    assert abs(gains.G_p[-1]) < 0.05 * abs(gains.G_p[0])
    # closed loop of the incremental system is stable
    A, B, C = gains.A, gains.B, gains.C
    At = np.block([[np.ones((1, 1)), (C @ A)[None]], [np.zeros((3, 1)), A]])
    Bt = np.concatenate([[C @ B], B])[:, None]
    K = np.concatenate([[gains.G_i], gains.G_x])[None]
    assert np.max(np.abs(np.linalg.eigvals(At - Bt @ K))) < 1.0


def test_preview_holds_still_on_constant_reference() -> None:
    out = lipm.preview_control(np.full(400, 0.3), np.full(400, -0.1), 0.01, 1.2)
    np.testing.assert_allclose(out.com, np.tile([0.3, -0.1], (400, 1)), atol=1e-12)


def test_preview_tracks_paper_walk_within_5mm(
    paper_walk: lipm.LipmWalk, paper_preview: lipm.LipmSolution
) -> None:
    """Whole walk, start and stop included: nothing is excluded."""
    assert paper_preview.t[0] == paper_walk.t_start
    assert paper_preview.max_zmp_error() < 5e-3
    # and its CoM is close to the exact bounded solution of the same plan
    exact = paper_walk.evaluate(paper_preview.t)
    assert np.abs(paper_preview.com - exact.com).max() < 5e-3
    # the model's ZMP of preview control is the cart-table output C x
    zmp = paper_preview.com - paper_preview.com_acceleration * 1.2 / G
    np.testing.assert_allclose(paper_preview.zmp, zmp, atol=1e-12)


def _batch_optimum(
    ref: np.ndarray, dt: float, z_c: float, q_e: float, r: float, g: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZMP, CoM and CoM velocity of the cart-table model started at rest on ``ref[0]``
    whose jerk increments minimise ``sum_k q_e (p_k - ref_k)^2 + r sum_k du_k^2`` over the whole
    reference at once: one least-squares problem, no Riccati equation, no gains."""
    m = ref.size
    A = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt**3 / 6.0, dt * dt / 2.0, dt])
    C = np.array([1.0, 0.0, -z_c / g])
    # row k of each response: C A^k x_0 (free) and C A^k B (one jerk sample); the jerk
    # is the running sum of its increments, so an increment at j moves p_k (k > j) by
    # the sum of the pulses up to k - 1 - j: a lower-triangular Toeplitz matrix
    state_free, state_pulse = np.empty((m, 3)), np.empty((m, 3))
    x, ab = np.array([ref[0], 0.0, 0.0]), B.copy()
    for k in range(m):
        state_free[k], state_pulse[k] = x, ab
        x, ab = A @ x, A @ ab
    free, pulse = state_free @ C, state_pulse @ C

    def response(p: np.ndarray) -> np.ndarray:
        return scipy.linalg.toeplitz(np.concatenate([[0.0], np.cumsum(p)[:-1]]), np.zeros(m))

    from_du = response(pulse)
    lhs = np.vstack([math.sqrt(q_e) * from_du[1:], math.sqrt(r) * np.eye(m)])
    rhs = np.concatenate([math.sqrt(q_e) * (ref[1:] - free[1:]), np.zeros(m)])
    du = scipy.linalg.lstsq(lhs, rhs, lapack_driver="gelsy")[0]
    com, velocity = (state_free[:, i] + response(state_pulse[:, i]) @ du for i in (0, 1))
    return free + from_du @ du, com, velocity


@pytest.mark.parametrize(("q_e", "r", "g"), [(1.0, 1e-6, G), (3.0, 2e-5, 15.0)])
def test_preview_control_is_the_least_squares_optimum_of_its_cost(
    q_e: float, r: float, g: float
) -> None:
    """With a preview as long as the reference (4 s: no later sample is cut off), Kajita's
    law is the optimum of its cost over the whole walk, which a batch least-squares
    problem gives directly: a step reference on x, a sine on y that ends on a slope. Past
    its end the reference holds its last value (the law's preview, and the batch's 4 s
    more, so that the batch's end does not reach back)."""
    dt, z_c, n = 0.02, 1.2, 200
    t = dt * np.arange(n)
    ref_x = np.select([t < 1.0, t < 2.0], [0.0, 0.1], -0.05)
    ref_y = 0.05 * np.sin(2.0 * np.pi * t / 1.5)
    out = lipm.preview_control(ref_x, ref_y, dt, z_c, preview_time=4.0, q_e=q_e, r=r, gravity=g)
    for axis, ref in enumerate((ref_x, ref_y)):
        held = np.concatenate([ref, np.full(200, ref[-1])])
        zmp, com, velocity = _batch_optimum(held, dt, z_c, q_e, r, g)
        np.testing.assert_allclose(out.zmp[:, axis], zmp[:n], atol=1e-9)
        np.testing.assert_allclose(out.com[:, axis], com[:n], atol=1e-9)
        np.testing.assert_allclose(out.com_velocity[:, axis], velocity[:n], atol=1e-8)
    np.testing.assert_allclose(out.zmp_ref, np.column_stack([ref_x, ref_y]))
    np.testing.assert_allclose(out.t, t)
    assert (out.method, out.com_height, out.gravity) == ("preview control", z_c, g)
    # the cart-table ZMP of the solution's own CoM and acceleration, with its gravity
    np.testing.assert_allclose(out.zmp, out.com - out.com_acceleration * z_c / g, atol=1e-12)


def test_preview_short_horizon_fails_the_tracking_bound(paper_walk: lipm.LipmWalk) -> None:
    """The 5 mm bound is not trivial: 0.4 s of preview is far outside it."""
    assert paper_walk.preview(0.01, preview_time=0.4).max_zmp_error() > 1e-2


def test_zmp_plan_evaluate_by_hand_inside_at_and_past_its_ends() -> None:
    """A hand-made two-segment plan: p, dp, ddp from the docstring's formulas on each
    segment, right-sided at a breakpoint, held (with zero rates) outside the plan, and
    shaped like the times given."""
    kw = {"times": np.array([0.0, 2.0, 3.0]), "phase": ("double", "single")}
    kw |= {"start": np.array([[0.0, 0.0], [1.0, 0.0]]), "end": np.array([[1.0, 0.0], [1.0, 0.5]])}
    kw["module"] = np.zeros(2, dtype=np.int64)
    linear = lipm.ZmpPlan(shape="linear", **kw)
    p, dp, ddp = linear.evaluate([-1.0, 0.0, 1.0, 2.0, 2.5, 3.0, 4.0])
    np.testing.assert_allclose(
        p, [[0, 0], [0, 0], [0.5, 0], [1, 0], [1, 0.25], [1, 0.5], [1, 0.5]], atol=1e-12
    )
    np.testing.assert_allclose(
        dp, [[0, 0], [0.5, 0], [0.5, 0], [0, 0.5], [0, 0.5], [0, 0], [0, 0]], atol=1e-12
    )
    np.testing.assert_allclose(ddp, 0.0)
    cosine = lipm.ZmpPlan(shape="cosine", **kw)
    p, dp, ddp = cosine.evaluate([-1.0, 0.0, 0.5, 2.0, 3.0, 4.0])
    w = math.pi / 2.0
    np.testing.assert_allclose(p[2], [0.5 * (1 - math.cos(w * 0.5)), 0.0], atol=1e-12)
    np.testing.assert_allclose(dp[2], [0.5 * w * math.sin(w * 0.5), 0.0], atol=1e-12)
    # at the start of a segment the ramp accelerates, before and after the plan nothing
    np.testing.assert_allclose(ddp[1], [0.5 * w**2, 0.0], atol=1e-12)
    np.testing.assert_allclose(ddp[3], [0.0, 0.25 * math.pi**2], atol=1e-12)
    np.testing.assert_allclose(ddp[[0, 4, 5]], 0.0)
    np.testing.assert_allclose(dp[[0, 4, 5]], 0.0)
    np.testing.assert_allclose(p[[4, 5]], [[1.0, 0.5]] * 2)
    grid = np.array([[0.5, 1.0, 2.5], [-1.0, 2.0, 3.5]])
    shaped = cosine.evaluate(grid)
    flat = cosine.evaluate(grid.ravel())
    for a, b in zip(shaped, flat, strict=True):
        assert a.shape == (2, 3, 2)
        np.testing.assert_allclose(a.reshape(-1, 2), b)
    assert cosine(1.0).shape == (2,)


@pytest.mark.parametrize("side", [LEFT, RIGHT])
def test_periodic_module_plan_by_hand(side: int) -> None:
    """The periodic module's ZMP plan: from the rear foot onto the support foot in
    double support, then held there; the inset moves both targets toward the midline."""
    gait = lipm.solve_periodic(**PAPER, swing_side=side, zmp_inset=0.03, double_support=0.4)
    plan, hs = gait.plan, 0.175
    np.testing.assert_allclose(plan.times, [0.0, 2.0, 5.0])
    np.testing.assert_allclose(plan.start, [[0.0, side * (hs - 0.03)], [0.4, -side * (hs - 0.03)]])
    np.testing.assert_allclose(plan.end, [[0.4, -side * (hs - 0.03)]] * 2)
    assert plan.phase == ("double", "single")
    assert plan.module.tolist() == [0, 0]


def test_periodic_zmp_plan_continues_on_the_other_foot() -> None:
    """Past module 0 the planned ZMP is module 0's moved by L and mirrored in y."""
    gait = lipm.solve_periodic(**PAPER)
    T_m = gait.module_duration
    t = np.linspace(0.0, T_m, 50, endpoint=False)
    m0, m1 = gait.evaluate(t), gait.evaluate(t + T_m)
    np.testing.assert_allclose(m1.zmp_ref[:, 0], m0.zmp_ref[:, 0] + 0.4, atol=1e-12)
    np.testing.assert_allclose(m1.zmp_ref[:, 1], -m0.zmp_ref[:, 1], atol=1e-12)
    np.testing.assert_allclose(m1.t, t + T_m)


@pytest.mark.parametrize("walk_of", ["walk", "periodic"])
def test_closed_form_is_continuous_at_every_breakpoint(walk_of: str) -> None:
    """CoM and its rate are continuous across every breakpoint of the ZMP plan (and, for
    the periodic module, every module boundary), on a walk whose segments all last
    differently and whose gravity is not Earth's: continuity is what the coefficients'
    rows impose; the ZMP equation alone holds for any coefficients."""
    if walk_of == "walk":
        sol = lipm.solve_walk(0.1, 0.3, 0.25, 0.9, 2, t_pre=1.3, t_post=2.7, gravity=9.0)
        cuts = sol.plan.times[1:-1]
    else:
        sol = lipm.solve_periodic(0.1, 0.3, 0.25, 0.9, double_support=0.3, gravity=15.0)
        cuts = np.concatenate([sol.plan.times[1:-1], sol.module_duration * np.arange(1, 4)])
    eps = 1e-8
    before, after = sol.evaluate(cuts - eps), sol.evaluate(cuts + eps)
    np.testing.assert_allclose(before.com, after.com, atol=1e-7)
    np.testing.assert_allclose(before.com_velocity, after.com_velocity, atol=1e-6)
    assert sol.evaluate(cuts).max_zmp_error() < 1e-9


# -- swing trajectory ------------------------------------------------------------------


def _assert_rates_are_finite_differences(
    swing, t: np.ndarray, atol_velocity: float, atol_acceleration: float
) -> None:
    """The velocity and acceleration ``swing(t)`` reports are the central differences
    (step 1e-6 s) of its positions and velocities."""
    h = 1e-6
    c, plus, minus = swing(t), swing(t + h), swing(t - h)
    np.testing.assert_allclose(
        c.velocity, (plus.position - minus.position) / (2 * h), atol=atol_velocity
    )
    np.testing.assert_allclose(
        c.acceleration, (plus.velocity - minus.velocity) / (2 * h), atol=atol_acceleration
    )


@pytest.mark.parametrize("shape", ["quintic", "cycloid"])
def test_swing_trajectory_shape(shape: str) -> None:
    t = np.linspace(1.0, 4.0, 3001)
    out = lipm.swing_trajectory(t, (0.0, 0.175), (0.8, 0.175), 2.0, 3.0, 0.04, shape=shape)
    i0, i1, imid = np.searchsorted(t, [2.0, 3.0, 2.5])
    np.testing.assert_allclose(out.position[: i0 + 1], [[0.0, 0.175, 0.0]] * (i0 + 1))
    np.testing.assert_allclose(out.position[i1:], [[0.8, 0.175, 0.0]] * (t.size - i1))
    np.testing.assert_allclose(out.position[imid], [0.4, 0.175, 0.04], atol=1e-12)
    assert out.position[:, 2].min() >= 0.0 and out.position[:, 2].max() <= 0.04 + 1e-15
    assert np.all(np.diff(out.position[:, 0]) >= 0.0)
    np.testing.assert_allclose(out.velocity[[i0, i1]], 0.0, atol=1e-12)
    _assert_rates_are_finite_differences(
        lambda tt: lipm.swing_trajectory(
            tt, (0.0, 0.175), (0.8, 0.175), 2.0, 3.0, 0.04, shape=shape
        ),
        np.linspace(2.001, 2.999, 401),
        1e-6,
        1e-4,
    )
    if shape == "quintic":
        np.testing.assert_allclose(out.acceleration[[i0, i1]], 0.0, atol=1e-12)


@pytest.mark.parametrize("shape", ["quintic", "cycloid"])
def test_swing_trajectory_by_hand_over_a_long_swing(shape: str) -> None:
    """A 2.5 s swing between soles at different heights: the docstring's horizontal and
    vertical profiles at a quarter of the swing, rates against finite differences of the
    positions, and the standing foot (no rate) at exactly lift-off and touch-down."""
    start, end, t0, t1, h = (0.1, 0.2, 0.05), (0.9, 0.1, 0.0), 1.0, 3.5, 0.04
    quarter = lipm.swing_trajectory(t0 + 0.625, start, end, t0, t1, h, shape=shape)
    s = 0.25
    if shape == "quintic":
        f, g = 10 * s**3 - 15 * s**4 + 6 * s**5, 64 * s**3 * (1 - s) ** 3
    else:
        f, g = s - math.sin(2 * math.pi * s) / (2 * math.pi), 0.5 * (1 - math.cos(2 * math.pi * s))
    a, b = np.array(start), np.array(end)
    np.testing.assert_allclose(quarter.position[0], a + f * (b - a) + [0, 0, h * g], atol=1e-12)
    _assert_rates_are_finite_differences(
        lambda tt: lipm.swing_trajectory(tt, start, end, t0, t1, h, shape=shape),
        np.linspace(1.01, 3.49, 125),
        1e-7,
        1e-6,
    )
    edges = lipm.swing_trajectory([t0, t1], start, end, t0, t1, h, shape=shape)
    np.testing.assert_allclose(edges.position, [start, end], atol=1e-12)
    np.testing.assert_allclose(edges.velocity, 0.0)
    np.testing.assert_allclose(edges.acceleration, 0.0)  # the cycloid's jump comes after
    if shape == "cycloid":
        lifted = lipm.swing_trajectory([t0 + 1e-9], start, end, t0, t1, h, shape=shape)
        assert lifted.acceleration[0, 2] == pytest.approx(2 * math.pi**2 * h / 2.5**2, rel=1e-6)


def test_walk_swing_of_a_given_module_and_its_rates(paper_walk: lipm.LipmWalk) -> None:
    """``module=`` follows one module's swing foot at every time: the module's own times
    give what the walk gives, earlier times its lift-off sole, later ones its landing
    (where the walk's own swing would follow the next module's foot). The rates are the
    positions' finite differences."""
    m2 = paper_walk.module_start[2]
    T_m = paper_walk.module_duration
    inside = m2 + np.linspace(0.05, 0.95, 19) * T_m
    np.testing.assert_allclose(
        paper_walk.swing(inside, module=2).position, paper_walk.swing(inside).position
    )
    fh = paper_walk.footholds
    held = paper_walk.swing([m2 - 1.0, m2 + T_m + 1.0], module=2)
    np.testing.assert_allclose(held.position[:, :2], [fh.swing_from[2], fh.swing_to[2]])
    np.testing.assert_allclose(held.position[:, 2], 0.0)
    assert paper_walk.swing([m2 + T_m + 1.0]).position[0, :2] == pytest.approx(fh.swing_from[3])
    _assert_rates_are_finite_differences(paper_walk.swing, inside, 1e-7, 1e-6)
    np.testing.assert_allclose(paper_walk.swing(inside).t, inside)


def test_documented_defaults_of_the_walk_the_module_and_the_preview() -> None:
    """What the docstrings promise when nothing is given: a 4 cm lift, 2 s of standing
    before and after the walk, the preview sampled every 5 ms with Q_e = 1, R = 1e-6, and
    solutions that carry their model's height, gravity and times."""
    walk = lipm.solve_walk(**PAPER, steps=1)
    periodic = lipm.solve_periodic(**PAPER)
    assert walk.lift_height == periodic.lift_height == 0.04
    assert (walk.plan.times[0], walk.plan.times[-1] - walk.plan.times[-2]) == (-2.0, 2.0)
    t = np.array([1.0, 2.0])
    for sol in (walk.evaluate(t), periodic.evaluate(t)):
        assert (sol.com_height, sol.gravity) == (1.2, G)
        np.testing.assert_allclose(sol.t, t)
    preview = walk.preview()
    np.testing.assert_allclose(np.diff(preview.t), 0.005)
    given = lipm.preview_gains(0.01, 1.2, preview_time=1.6, q_e=1.0, r=1e-6, gravity=G)
    default = lipm.preview_gains(0.01, 1.2)
    np.testing.assert_allclose(default.G_p, given.G_p)
    np.testing.assert_allclose(default.G_x, given.G_x)


def test_gains_built_for_another_height_are_refused() -> None:
    """Gains are checked against the call's dt and its CoM height alike."""
    with pytest.raises(ConfigError) as info:
        lipm.preview_control([0.0], [0.0], 0.01, 1.2, gains=lipm.preview_gains(0.01, 0.8))
    assert str(info.value) == (
        "<library call>: lipm.gains = (0.01, 0.8): "
        "expected gains built for dt = 0.01, com_height = 1.2"
    )
    out = lipm.preview_control([0.0], [0.0], 0.01, 1.2, gains=lipm.preview_gains(0.01, 1.2))
    np.testing.assert_allclose(out.com, [[0.0, 0.0]])


def test_the_shortest_preview_is_one_sample() -> None:
    """A horizon of exactly ``dt`` is allowed: one preview gain, ``G_p(1) = -G_I``."""
    gains = lipm.preview_gains(0.01, 1.2, preview_time=0.01)
    assert gains.horizon == 1 and gains.G_p[0] == pytest.approx(-gains.G_i)
    assert (gains.dt, gains.com_height, gains.gravity) == (0.01, 1.2, G)


# -- validation and figures ------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"speed": 0.0}, "lipm.speed"),
        ({"speed": -0.1}, "lipm.speed"),
        ({"com_height": 0.0}, "lipm.com_height"),
        ({"step_length": math.nan}, "lipm.step_length"),
        ({"foot_spacing": -0.35}, "lipm.foot_spacing"),
        ({"double_support": 1.0}, "lipm.double_support"),
        ({"shape": "spline"}, "lipm.shape"),
        ({"zmp_inset": 0.2}, "lipm.zmp_inset"),
        ({"swing_side": 0}, "lipm.swing_side"),
        ({"lift_height": -0.01}, "lipm.lift_height"),
    ],
)
def test_invalid_periodic_input_raises_config_error(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError) as info:
        lipm.solve_periodic(**{**PAPER, **kwargs})
    assert info.value.field == field
    msg = str(info.value)
    assert "\n" not in msg and field in msg and "expected" in msg


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: lipm.solve_periodic(**{**PAPER, "speed": -0.1}),
            "<library call>: lipm.speed = -0.1: expected a finite number greater than 0 [m/s]",
        ),
        (
            lambda: lipm.solve_periodic(**{**PAPER, "com_height": math.inf}),
            "<library call>: lipm.com_height = inf: expected a finite number [m]",
        ),
        (
            lambda: lipm.solve_periodic(**{**PAPER, "double_support": 1.2}),
            "<library call>: lipm.double_support = 1.2: "
            "expected a finite number less than 1 [share of the module duration]",
        ),
        (
            lambda: lipm.solve_periodic(**{**PAPER, "shape": "spline"}),
            "<library call>: lipm.shape = 'spline': expected 'linear' or 'cosine'",
        ),
        (
            lambda: lipm.solve_periodic(**{**PAPER, "swing_side": 0}),
            "<library call>: lipm.swing_side = 0: expected 1, -1, 'left' or 'right'",
        ),
        (
            lambda: lipm.plan_footholds(0.4, 0.35, 2, first_side=True),
            "<library call>: lipm.first_side = True: "
            "expected 1 / 'left' or -1 / 'right', not a boolean",
        ),
        (
            lambda: lipm.solve_walk(**PAPER, steps=2.5),
            "<library call>: lipm.steps = 2.5: expected an integer",
        ),
        (
            lambda: lipm.swing_trajectory([0.0], (0, 0), (1, 0), 0.0, 1.0, -0.04),
            "<library call>: lipm.swing.height = -0.04: "
            "expected a finite number greater than or equal to 0 [m]",
        ),
        (
            lambda: lipm.preview_gains(0.01, 1.2, r="small"),
            "<library call>: lipm.r = 'small': "
            "expected a valid number, unable to parse string as a number [s^6/m^2]",
        ),
        (
            lambda: lipm.swing_trajectory([0.0], (0, 0), (1, 0), 1.0, 1.0, 0.04),
            "<library call>: lipm.swing.t_end = 1.0: expected > t_start = 1 s",
        ),
        (
            lambda: lipm.swing_trajectory([0.0], (0, 0, 0, 0), (1, 0), 0.0, 1.0, 0.04),
            "<library call>: lipm.swing.start/end = ((0, 0, 0, 0), (1, 0)): expected (x, y[, z])",
        ),
        (
            lambda: lipm.preview_gains(0.01, 1.2, preview_time=0.001),
            "<library call>: lipm.preview_time = 0.001: expected >= dt = 0.01",
        ),
        (
            lambda: lipm.preview_control([0.0, 0.0], [0.0], 0.01, 1.2),
            "<library call>: lipm.zmp_ref = (2, 1): "
            "expected two non-empty reference arrays of equal length",
        ),
        (
            lambda: lipm.preview_control([0.0, math.nan], [0.0, 0.0], 0.01, 1.2),
            "<library call>: lipm.zmp_ref = 'non-finite sample': expected finite [m]",
        ),
        (
            lambda: lipm.preview_control(
                [0.0], [0.0], 0.01, 1.2, gains=lipm.preview_gains(0.02, 1.2)
            ),
            "<library call>: lipm.gains = (0.02, 1.2): "
            "expected gains built for dt = 0.01, com_height = 1.2",
        ),
        (
            lambda: lipm.solve_walk(**PAPER, steps=1).times(0.0),
            "<library call>: lipm.dt = 0.0: expected a finite number greater than 0 [s]",
        ),
        (
            lambda: lipm.lipm_figure(
                lipm.solve_walk(**PAPER, steps=1), dt=-1.0, foot_size=(0.2, 0.1)
            ),
            "<library call>: lipm.plot.dt = -1.0: expected a finite number greater than 0 [s]",
        ),
        (
            lambda: lipm.plan_footholds(0.4, 0.35, -1),
            "<library call>: lipm.steps = -1: expected an integer greater than or equal to 0",
        ),
        (
            lambda: lipm.zmp_plan(lipm.plan_footholds(0.4, 0.35, 1), 5.0, zmp_inset=0.2),
            "<library call>: lipm.zmp_inset = 0.2: "
            "expected 0 <= zmp_inset < foot_spacing / 2 = 0.175 [m]",
        ),
    ],
)
def test_invalid_input_messages_name_field_value_and_allowed_range(call, message) -> None:
    with pytest.raises(ConfigError) as info:
        call()
    assert str(info.value) == message


def test_valid_input_forms_are_accepted_and_converted() -> None:
    # numpy integers count as step counts, side names as sides, integers as lengths
    fh = lipm.plan_footholds(1, 0.35, np.int64(2), first_side="right")
    assert fh.n_modules == 4 and fh.step_length == 1.0
    np.testing.assert_array_equal(fh.swing_side, [RIGHT, LEFT, RIGHT, LEFT])


def test_invalid_walk_and_preview_input_raises_config_error() -> None:
    with pytest.raises(ConfigError, match=r"lipm\.steps"):
        lipm.solve_walk(**PAPER, steps=-1)
    with pytest.raises(ConfigError, match=r"lipm\.steps"):
        lipm.solve_walk(**PAPER, steps=2.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"lipm\.zmp_ref"):
        lipm.preview_control([0.0, 0.0], [0.0], 0.01, 1.2)
    with pytest.raises(ConfigError, match=r"lipm\.dt"):
        lipm.preview_control([0.0], [0.0], 0.0, 1.2)
    with pytest.raises(ConfigError, match=r"lipm\.preview_time"):
        lipm.preview_gains(0.01, 1.2, preview_time=0.001)
    with pytest.raises(ConfigError, match=r"lipm\.swing\.t_end"):
        lipm.swing_trajectory([0.0], (0, 0), (1, 0), 1.0, 1.0, 0.04)


def test_plot_lipm_writes_png_and_svg(
    tmp_path, paper_walk: lipm.LipmWalk, paper_preview: lipm.LipmSolution
) -> None:
    from harmonic_gait.gait.gaitfile import load_preset

    paper = load_preset("paper").gait
    sole = (paper.foot_length, paper.foot_width)
    png = lipm.plot_lipm(paper_walk, tmp_path / "walk.png", preview=paper_preview, foot_size=sole)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = lipm.plot_lipm(lipm.solve_periodic(**PAPER), tmp_path / "module.svg", foot_size=sole)
    assert b"<svg" in svg.read_bytes()[:2000]
    with pytest.raises(ConfigError, match=r"lipm\.plot\.path"):
        lipm.plot_lipm(paper_walk, tmp_path / "walk.pdf", foot_size=sole)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["module.svg", "walk.png"]


def _lines(fig) -> dict[str, object]:
    """Every labelled line of a figure, by label."""
    return {ln.get_label(): ln for ax in fig.axes for ln in ax.get_lines()}


def _footprints(fig) -> tuple[np.ndarray, list[str]]:
    """The centre (x, y) and the foot (by its outline's colour) of every footprint of a
    figure, in drawing order."""
    from matplotlib.colors import to_rgba

    patches = [p for ax in fig.axes for p in ax.patches]
    feet = {to_rgba("tab:blue"): "left", to_rgba("tab:red"): "right"}
    centres = np.array([p.get_xy()[:4].mean(axis=0) for p in patches])
    return centres, [feet[tuple(p.get_edgecolor())] for p in patches]


def test_lipm_figure_draws_the_walk_it_is_given() -> None:
    """The curves of the figure are the walk's own samples against their times: the CoM,
    the planned ZMP, the preview's CoM on its own times, the swing foot (its lift in mm
    on the right axis), and one footprint per foothold taken, at the footholds."""
    walk = lipm.solve_walk(**PAPER, steps=3)
    preview = walk.preview(0.01)
    fig = lipm.lipm_figure(walk, dt=0.05, preview=preview, foot_size=(0.2, 0.1))
    t = walk.t_start + 0.05 * np.arange(round((walk.t_end - walk.t_start) / 0.05) + 1)
    sol, swing = walk.evaluate(t), walk.swing(t)
    lines = _lines(fig)
    for i, name in enumerate("xy"):
        np.testing.assert_allclose(lines[f"com_{name}"].get_xdata(), t)
        np.testing.assert_allclose(lines[f"com_{name}"].get_ydata(), sol.com[:, i])
        np.testing.assert_allclose(lines[f"ZMP {name} (plan)"].get_xdata(), t)
        np.testing.assert_allclose(lines[f"ZMP {name} (plan)"].get_ydata(), sol.zmp_ref[:, i])
        np.testing.assert_allclose(lines[f"com_{name} (preview)"].get_xdata(), preview.t)
        np.testing.assert_allclose(lines[f"com_{name} (preview)"].get_ydata(), preview.com[:, i])
    for i, name in enumerate(("swing_x", "swing_y")):
        np.testing.assert_allclose(lines[f"{name} [m]"].get_xdata(), t)
        np.testing.assert_allclose(lines[f"{name} [m]"].get_ydata(), swing.position[:, i])
    lift = lines["swing_z [mm], right axis"]
    np.testing.assert_allclose(lift.get_xdata(), t)
    np.testing.assert_allclose(lift.get_ydata(), 1e3 * swing.position[:, 2])
    np.testing.assert_allclose(lines["CoM"].get_xydata(), sol.com)
    np.testing.assert_allclose(lines["ZMP (plan)"].get_xydata(), sol.zmp_ref)
    # the footholds by hand: the stance at x = 0, then every 0.4 m, the last one beside
    hs = 0.175
    taken = [[0, hs], [0, -hs], [0.4, hs], [0.8, -hs], [1.2, hs], [1.6, -hs], [1.6, hs]]
    centres, feet = _footprints(fig)
    np.testing.assert_allclose(centres, taken, atol=1e-12)
    assert feet == ["left", "right"] * 3 + ["left"]
    assert fig.texts[0].get_text().startswith("LIP walk, 3 steady steps, v = 0.08 m/s, L = 0.4 m")
    # every curve is in a legend: the swing panel's includes the right axis's lift
    legends = [
        [x.get_text() for x in ax.get_legend().get_texts()] for ax in fig.axes if ax.get_legend()
    ]
    assert ["swing_x [m]", "swing_y [m]", "swing_z [mm], right axis"] in legends
    assert ["left footprint", "right footprint", "CoM", "ZMP (plan)"] in legends
    assert ["com_x", "ZMP x (plan)", "com_x (preview)"] in legends


def test_lipm_figure_of_a_periodic_module_draws_two_modules() -> None:
    """Two modules of the periodic gait, on [0, 2 T_m) sampled every dt, and the four
    footholds they use (the right foot swinging here)."""
    gait = lipm.solve_periodic(**PAPER, swing_side=RIGHT)
    fig = lipm.lipm_figure(gait, dt=0.1, foot_size=(0.2, 0.1))
    t = 0.1 * np.arange(100)
    lines = _lines(fig)
    np.testing.assert_allclose(lines["com_y"].get_xdata(), t, atol=1e-12)
    np.testing.assert_allclose(lines["com_y"].get_ydata(), gait.evaluate(t).com[:, 1])
    np.testing.assert_allclose(lines["swing_y [m]"].get_ydata(), gait.swing(t).position[:, 1])
    assert "com_x (preview)" not in lines
    hs = 0.175
    centres, feet = _footprints(fig)
    np.testing.assert_allclose(centres, [[0, -hs], [0.4, hs], [0.8, -hs], [1.2, hs]], atol=1e-12)
    assert feet == ["right", "left", "right", "left"]


def test_module_duration_is_the_decimal_quotient_of_step_and_speed() -> None:
    from decimal import Decimal

    # binary division misses these by one unit in the last place
    assert 0.35 / 0.1 != 3.5 and 0.3 / 0.1 != 3.0
    for step, speed in (("0.35", "0.1"), ("0.3", "0.1"), ("0.4", "0.08"), ("0.7", "0.25")):
        expected = float(Decimal(step) / Decimal(speed))
        assert lipm.module_duration(float(step), float(speed)) == expected
    rng = np.random.default_rng(3)
    for L, v in rng.uniform(0.05, 1.0, (200, 2)):
        assert abs(lipm.module_duration(L, v) - L / v) <= math.ulp(L / v)
    gait = lipm.solve_periodic(0.1, 0.35, 0.35, 1.2)
    assert gait.module_duration == 3.5
    assert gait.plan.times[-1] == 3.5
