"""Tests of the simplified model (docs/method.md §9): pendulum, ZMP plan, periodic BVP, preview."""

from __future__ import annotations

import math

import numpy as np
import pytest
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


def test_preview_short_horizon_fails_the_tracking_bound(paper_walk: lipm.LipmWalk) -> None:
    """The 5 mm bound is not trivial: 0.4 s of preview is far outside it."""
    assert paper_walk.preview(0.01, preview_time=0.4).max_zmp_error() > 1e-2


# -- swing trajectory ------------------------------------------------------------------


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
    h = 1e-6
    tt = np.linspace(2.001, 2.999, 401)
    p = lipm.swing_trajectory(tt + h, (0.0, 0.175), (0.8, 0.175), 2.0, 3.0, 0.04, shape=shape)
    m = lipm.swing_trajectory(tt - h, (0.0, 0.175), (0.8, 0.175), 2.0, 3.0, 0.04, shape=shape)
    c = lipm.swing_trajectory(tt, (0.0, 0.175), (0.8, 0.175), 2.0, 3.0, 0.04, shape=shape)
    np.testing.assert_allclose(c.velocity, (p.position - m.position) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(c.acceleration, (p.velocity - m.velocity) / (2 * h), atol=1e-4)
    if shape == "quintic":
        np.testing.assert_allclose(out.acceleration[[i0, i1]], 0.0, atol=1e-12)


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
