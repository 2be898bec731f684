"""The capture bound (docs/method.md §17.7): the pendulum's DCM box against an
integration of the pendulum, the bound without a useful step against its closed form, the
linear program against a second test of the same geometry (the hull of two rectangles as
a family of rectangles, searched over a grid of landing points), and the problem the
robustness search builds from the plan against the robot's documented dimensions."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.sim.capturability import CaptureModel, CaptureState, StepReach

OMEGA, MASS, HALF = 2.86, 220.0, (0.16, 0.09)
DURATION = 0.1


def _model(reach: StepReach, **kw: float) -> CaptureModel:
    return CaptureModel(omega=OMEGA, mass=MASS, sole_half=HALF, reach=reach, **kw)


def _ankle_bound(edge: float, dcm: float, omega: float = OMEGA, mass: float = MASS) -> float:
    """The largest push the sole alone holds: with the CoP on the edge from the push's
    start, the DCM stays inside iff dcm + P (1 - exp(-w d)) <= edge, P = J / (m d w^2)
    (the box of the module docstring, divided by exp(w T))."""
    return (edge - dcm) * mass * DURATION * omega**2 / (1.0 - math.exp(-omega * DURATION))


def test_the_dcm_box_ends_are_the_pendulum_with_its_cop_on_an_edge():
    """Each end of the box is the DCM of the pendulum integrated (scipy, RK45) with the
    CoP held on one edge of the sole and the push's force on for its duration."""
    model = _model(StepReach(0.5, 0.2, 0.6, 1.0))
    state = CaptureState(dcm=(0.02, -0.03), swing=(0.0, -0.35), swing_side=-1)
    impulse = np.array([60.0, -25.0])
    force = impulse / DURATION
    t_end = 0.7
    for sign in (-1.0, 1.0):
        cop = sign * np.asarray(HALF)

        def rhs(t: float, xi: np.ndarray, cop: np.ndarray = cop) -> np.ndarray:
            f = force if t < DURATION else 0.0 * force
            return OMEGA * (xi - cop) + f / (MASS * OMEGA)

        push = solve_ivp(rhs, (0.0, DURATION), state.dcm, rtol=1e-11, atol=1e-12)
        after = solve_ivp(rhs, (DURATION, t_end), push.y[:, -1], rtol=1e-11, atol=1e-12)
        centre, half = model.dcm_box(state, impulse, DURATION, t_end)
        # the CoP on the + edge slows the DCM most: it gives the box's lower end
        np.testing.assert_allclose(after.y[:, -1], centre - sign * half, atol=1e-7)


def test_without_a_useful_step_the_bound_is_the_soles_closed_form():
    """Standing on the left foot, the right foot swinging: a push to the left (toward the
    support foot's outer edge) can be held by that sole only, since the right foot never
    lands across it; the bound is the closed form of :func:`_ankle_bound`, whatever the
    reach and speed of the step."""
    state = CaptureState(dcm=(0.0, -0.03), swing=(0.05, -0.35), swing_side=-1)
    expected = _ankle_bound(HALF[1], -0.03)
    for reach in (StepReach(1.0, 0.18, 1.4, 3.3), StepReach(0.2, 0.3, 0.4, 0.5)):
        got = _model(reach).limit(state, (0.0, 1.0), DURATION, tolerance=0.01)
        assert got == pytest.approx(expected, abs=0.02)
    # a swing foot behind that cannot move (speed 0) leaves the forward push to the toe
    behind = CaptureState(dcm=(0.0, -0.03), swing=(-0.3, -0.35), swing_side=-1)
    still = _model(StepReach(1.0, 0.18, 1.4, 0.0))
    got = still.limit(behind, (1.0, 0.0), DURATION, tolerance=0.01)
    assert got == pytest.approx(_ankle_bound(HALF[0], 0.0), abs=0.02)


def test_without_a_step_each_axis_is_the_soles_closed_form():
    """``reach=None``: only the support sole holds the DCM; along each axis of the sole
    the bound is the closed form, from the DCM to that edge (here the DCM 2 cm ahead and
    3 cm inside: 14 cm to the toe, 18 to the heel, 12 to the left edge, 6 to the
    right)."""
    model = CaptureModel(OMEGA, MASS, HALF, None)
    state = CaptureState(dcm=(0.02, -0.03), swing=(0.05, -0.35), swing_side=-1)
    for u, gap in (
        ((1.0, 0.0), 0.14),
        ((-1.0, 0.0), 0.18),
        ((0.0, 1.0), 0.12),
        ((0.0, -1.0), 0.06),
    ):
        got = model.limit(state, u, DURATION, tolerance=0.01)
        assert got == pytest.approx(_ankle_bound(gap, 0.0), abs=0.02)
    assert model.landing_box(state, 1.0) is None


def _captured_on_a_grid(
    model: CaptureModel,
    state: CaptureState,
    impulse: np.ndarray,
    t: float,
    landed_half: tuple[float, float],
    n: int = 61,
) -> bool:
    """Second method. The hull of the support sole (centre 0, half sizes a) and a landed
    sole (centre q, half sizes a', both axis-aligned) is the union over lambda in [0, 1] of
    the rectangles centred at (1 - lambda) q with half sizes lambda a + (1 - lambda) a';
    the DCM box meets it iff one of them overlaps the box. Searched over a grid of
    landing points q in the landing box and of lambda."""
    landing = model.landing_box(state, t)
    if landing is None:
        return False
    lo, hi = landing
    centre, half = model.dcm_box(state, impulse, DURATION, t)
    qx, qy = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    q = np.stack([qx.ravel(), qy.ravel()], axis=1)[:, None, :]  # (points, 1, 2)
    lam = np.linspace(0.0, 1.0, 121)[None, :, None]  # (1, lambdas, 1)
    a, b = np.asarray(model.sole_half), np.asarray(landed_half)
    sizes = lam * a + (1.0 - lam) * b + half
    return bool((np.abs((1.0 - lam) * q - centre) <= sizes + 1e-12).all(axis=2).any())


@pytest.mark.parametrize(
    ("direction", "yaw"),
    [((1.0, 0.0), 0.0), ((-1.0, 0.0), 0.0), ((0.0, -1.0), 0.0), ((0.6, -0.8), math.pi / 2)],
)
def test_the_linear_program_agrees_with_a_search_over_landing_points(direction, yaw):
    """Forward, backward and outward pushes (and one with the landed sole turned by 90
    degrees, whose half sizes then swap): at every landing time the linear program says
    captured exactly when the grid search finds a landing point that captures, away from
    the boundary (the grid's impulses 2 % inside and outside the program's limit)."""
    reach = StepReach(forward=0.6, inner=0.2, outer=0.6, speed=0.8)
    model = _model(reach, horizon=1.2, time_step=0.05)
    state = CaptureState(dcm=(0.01, -0.02), swing=(0.0, -0.35), swing_side=-1, swing_yaw=yaw)
    u = np.asarray(direction)
    landed = (HALF[1], HALF[0]) if yaw else HALF
    limit = model.limit(state, u, DURATION, tolerance=0.05)
    assert 20.0 < limit < 2000.0
    times = model.landing_times(DURATION)
    inside = [_captured_on_a_grid(model, state, 0.98 * limit * u, t, landed) for t in times]
    outside = [_captured_on_a_grid(model, state, 1.02 * limit * u, t, landed) for t in times]
    assert any(inside) and not any(outside)
    for t, grid in zip(times, inside, strict=True):
        assert model.captured_at(state, 0.98 * limit * u, DURATION, float(t)) == grid


def test_a_faster_or_longer_step_never_lowers_the_bound():
    """More reach or more speed only adds landing points: the bound does not fall."""
    state = CaptureState(dcm=(0.0, -0.03), swing=(0.05, -0.35), swing_side=-1)
    limits = [
        _model(StepReach(f, 0.18, 0.6, v)).limit(state, (1.0, 0.0), DURATION, tolerance=0.1)
        for f, v in ((0.3, 0.3), (0.5, 0.3), (0.5, 1.0), (1.0, 3.0))
    ]
    assert limits == sorted(limits)
    assert limits[-1] > limits[0] + 50.0


def test_the_limit_reports_its_ends():
    """An unpushed pendulum outside every reachable support gives 0; a search bound that
    is captured gives the bound."""
    far = CaptureState(dcm=(0.0, 0.5), swing=(0.0, -0.35), swing_side=-1)
    model = _model(StepReach(1.0, 0.18, 1.4, 3.3))
    assert model.limit(far, (1.0, 0.0), DURATION) == 0.0
    near = CaptureState(dcm=(0.0, -0.03), swing=(0.05, -0.35), swing_side=-1)
    assert model.limit(near, (0.0, -1.0), DURATION, upper=50.0) == 50.0


@pytest.mark.parametrize(
    ("make", "field", "value", "allowed"),
    [
        (lambda: StepReach(-0.1, 0.2, 0.4, 1.0), "reach.forward", -0.1, "a finite value >= 0"),
        (lambda: StepReach(0.5, 0.4, 0.2, 1.0), "reach.outer", 0.2, ">= reach.inner 0.4"),
        (
            lambda: StepReach(0.5, 0.2, 0.4, math.inf),
            "reach.speed",
            math.inf,
            "a finite value >= 0",
        ),
        (
            lambda: CaptureState((0.0, 0.0), (0.0, -0.35), 0),
            "swing_side",
            0,
            "+1 (left) or -1 (right)",
        ),
        (
            lambda: CaptureState((0.0, 0.0), (0.0, -0.35), 2),
            "swing_side",
            2,
            "+1 (left) or -1 (right)",
        ),
        (
            lambda: _model(StepReach(0.5, 0.2, 0.4, 1.0), horizon=0.0),
            "horizon",
            0.0,
            "a finite value > 0",
        ),
        (
            lambda: CaptureModel(OMEGA, MASS, (0.16, 0.0), StepReach(0.5, 0.2, 0.4, 1.0)),
            "sole_half",
            [0.16, 0.0],
            "> 0 m each",
        ),
    ],
)
def test_bad_values_name_their_field_value_and_what_is_allowed(make, field, value, allowed):
    with pytest.raises(ConfigError) as err:
        make()
    e = err.value
    assert (e.source, e.field, e.value, e.allowed) == ("<library call>", field, value, allowed)


def test_soles_side_by_side_are_a_valid_reach():
    """inner == outer (the swing foot lands at one lateral distance) is allowed."""
    assert StepReach(0.5, 0.3, 0.3, 1.0).outer == 0.3


@pytest.mark.parametrize(
    ("kwargs", "field", "value", "allowed"),
    [
        ({"direction": (1.0, 1.0)}, "direction", [1.0, 1.0], "a unit vector (x, y)"),
        ({"duration": 0.0}, "duration", 0.0, "> 0 s and < horizon 2.0 s"),
        ({"duration": 2.0}, "duration", 2.0, "> 0 s and < horizon 2.0 s"),
        ({"tolerance": 0.0}, "tolerance", 0.0, "> 0 N s, with upper > 0 N s"),
        ({"upper": 0.0}, "tolerance", 0.5, "> 0 N s, with upper > 0 N s"),
    ],
)
def test_bad_limit_arguments_name_their_field(kwargs, field, value, allowed):
    model = _model(StepReach(0.5, 0.2, 0.4, 1.0))
    state = CaptureState((0.0, 0.0), (0.0, -0.35), -1)
    args = {"direction": (1.0, 0.0), "duration": DURATION, **kwargs}
    with pytest.raises(ConfigError) as err:
        model.limit(
            state,
            args.pop("direction"),
            args.pop("duration"),
            **args,
        )
    e = err.value
    assert (e.source, e.field, e.value, e.allowed) == ("<library call>", field, value, allowed)


def test_the_landing_times_and_the_landing_box_by_hand():
    """Landing times every time step from the push's end to the horizon, both ends
    included; the landing box is the reach box (on the swing foot's side) cut to the
    swing sole's travel at its top speed."""
    model = _model(StepReach(0.6, 0.2, 0.5, 0.5), horizon=0.5, time_step=0.1)
    np.testing.assert_allclose(model.landing_times(0.1), [0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(model.landing_times(0.05), [0.05, 0.15, 0.25, 0.35, 0.45])
    np.testing.assert_allclose(model.landing_times(0.45), [0.45])  # no step fits after it
    right = CaptureState((0.0, 0.0), (0.1, -0.35), -1)
    lo, hi = model.landing_box(right, 0.4)  # travel 0.2 m along each axis
    np.testing.assert_allclose(lo, [-0.1, -0.5])
    np.testing.assert_allclose(hi, [0.3, -0.2])
    left = CaptureState((0.0, 0.0), (0.5, 0.25), 1)
    lo, hi = model.landing_box(left, 0.2)  # travel 0.1 m
    np.testing.assert_allclose(lo, [0.4, 0.2])
    np.testing.assert_allclose(hi, [0.6, 0.35])
    # a swing foot inside the support side's gap that cannot move lands nowhere: the
    # support sole alone holds a DCM on its centre, not one 20 cm off it
    stuck = CaptureState((0.0, 0.0), (0.0, -0.1), -1)
    still = _model(StepReach(0.6, 0.2, 0.5, 0.0))
    assert still.landing_box(stuck, 0.5) is None
    assert still.captured_at(stuck, (0.0, 0.0), DURATION, 0.5)
    off = CaptureState((0.0, 0.2), (0.0, -0.1), -1)
    assert not still.captured_at(off, (0.0, 0.0), DURATION, 0.5)


def _fixed_foothold_case(
    rng: np.random.Generator, draw_yaw: Callable[[], float]
) -> tuple[np.ndarray, CaptureState, np.ndarray, float]:
    """A random case of a swing foot that cannot move (speed 0 in the tests' reach: its
    landing box is the point itself): its landing point q (either foot), the state with
    the landed sole's yaw from ``draw_yaw``, an impulse [N s] and a landing time [s]."""
    side = int(rng.choice([-1, 1]))
    q = np.array([rng.uniform(-0.6, 0.6), side * rng.uniform(0.2, 0.5)])
    yaw = draw_yaw()
    state = CaptureState(
        dcm=(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)),
        swing=(float(q[0]), float(q[1])),
        swing_side=side,
        swing_yaw=yaw,
    )
    impulse = rng.uniform(-120.0, 120.0, size=2)
    return q, state, impulse, float(rng.uniform(DURATION, 0.6))


def _hull_meets_box(
    q: np.ndarray, a: np.ndarray, landed: np.ndarray, centre: np.ndarray, half: np.ndarray
) -> tuple[bool, bool]:
    """Second method for one landing point ``q`` (both soles axis-aligned): whether the
    DCM box meets the hull, computed with the box shrunk and grown by 1 mm, over a fine
    grid of lambda (the hull is the union of the rectangles centred at (1 - lambda) q
    with half sizes lambda a + (1 - lambda) a')."""
    lam = np.linspace(0.0, 1.0, 2001)[:, None]
    sizes = lam * a + (1.0 - lam) * landed
    gap = np.abs((1.0 - lam) * q - centre) - sizes - half
    worst = gap.max(axis=1)  # the box meets rectangle lambda iff worst <= 0
    return bool((worst <= -1e-3).any()), bool((worst <= 1e-3).any())


def test_the_linear_program_against_the_hull_of_fixed_footholds():
    """Random fixed landing points (a swing foot that cannot move: its landing box is the
    point itself), either foot, soles straight or turned by 90 degrees, random pushes and
    landing times: the linear program says captured where the second method does, for
    every case clear of the boundary by 1 mm."""
    rng = np.random.default_rng(7)
    a = np.asarray(HALF)
    checked = {True: 0, False: 0}
    model = _model(StepReach(0.6, 0.2, 0.5, 0.0))
    for _ in range(400):
        q, state, impulse, t = _fixed_foothold_case(
            rng, lambda: float(rng.choice([0.0, math.pi / 2]))
        )
        landed = a[::-1] if state.swing_yaw else a
        centre, half = model.dcm_box(state, impulse, DURATION, t)
        surely, maybe = _hull_meets_box(q, a, landed, centre, half)
        if surely != maybe:
            continue  # within 1 mm of the boundary
        assert model.captured_at(state, impulse, DURATION, t) == surely
        checked[surely] += 1
    assert min(checked.values()) > 60  # both outcomes, many times


def _separation(hull: np.ndarray, centre: np.ndarray, half: np.ndarray) -> float:
    """Third method, for soles at any yaw: the largest gap between the convex polygon
    ``hull`` (its vertices) and the axis-aligned DCM box along the edge normals of both
    (the separating-axis theorem: they meet iff it is <= 0)."""
    from scipy.spatial import ConvexHull

    ring = hull[ConvexHull(hull).vertices]
    edges = np.roll(ring, -1, axis=0) - ring
    normals = np.vstack([np.stack([edges[:, 1], -edges[:, 0]], axis=1), np.eye(2)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    corners = centre + half * np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]])
    a, b = ring @ normals.T, corners @ normals.T
    return float(np.max(np.maximum(b.min(axis=0) - a.max(axis=0), a.min(axis=0) - b.max(axis=0))))


def test_the_linear_program_against_the_separating_axes_of_turned_soles():
    """Random fixed landing points with the landed sole turned by any yaw up to 0.6 rad:
    the linear program says captured where the separating-axis test of the two soles'
    hull and the DCM box does, for every case clear of the boundary by 1 mm."""
    rng = np.random.default_rng(11)
    a = np.asarray(HALF)
    square = a * np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]])
    checked = {True: 0, False: 0}
    model = _model(StepReach(0.6, 0.2, 0.5, 0.0))
    for _ in range(300):
        q, state, impulse, t = _fixed_foothold_case(rng, lambda: float(rng.uniform(-0.6, 0.6)))
        c, s_ = math.cos(state.swing_yaw), math.sin(state.swing_yaw)
        landed = q + square @ np.array([[c, s_], [-s_, c]])  # corners turned by yaw
        centre, half = model.dcm_box(state, impulse, DURATION, t)
        gap = _separation(np.vstack([square, landed]), centre, half)
        if abs(gap) < 1e-3:
            continue
        assert model.captured_at(state, impulse, DURATION, t) == (gap < 0.0)
        checked[gap < 0.0] += 1
    assert min(checked.values()) > 40


def test_a_mirrored_robot_has_mirrored_bounds():
    """The left foot swinging, the state mirrored about the sole's x axis: each
    direction's bound is the mirrored direction's."""
    reach = StepReach(0.6, 0.2, 0.6, 0.8)
    model = _model(reach)
    right = CaptureState(dcm=(0.01, -0.03), swing=(0.05, -0.35), swing_side=-1, swing_yaw=0.1)
    left = CaptureState(dcm=(0.01, 0.03), swing=(0.05, 0.35), swing_side=1, swing_yaw=-0.1)
    for u in ((1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (-0.6, 0.8)):
        mirrored = (u[0], -u[1])
        got = model.limit(left, mirrored, DURATION, tolerance=0.1)
        assert got == pytest.approx(model.limit(right, u, DURATION, tolerance=0.1), abs=0.11)


def test_small_bounds_and_the_default_search():
    """A DCM 1 mm inside the sole's edge: a bound under 1 N s, found to 0.01 N s; with
    the default tolerance the bound is within 0.5 N s of the closed form; a search whose
    upper end is captured returns it, by default 2000 N s."""
    state = CaptureState(dcm=(0.0, HALF[1] - 0.001), swing=(0.05, -0.35), swing_side=-1)
    model = _model(StepReach(1.0, 0.18, 1.4, 3.3))
    tiny = model.limit(state, (0.0, 1.0), DURATION, tolerance=0.01)
    assert tiny == pytest.approx(_ankle_bound(HALF[1], HALF[1] - 0.001), abs=0.01)
    assert tiny < 1.0
    wide = CaptureState(dcm=(0.0, -0.03), swing=(0.05, -0.35), swing_side=-1)
    assert model.limit(wide, (0.0, 1.0), DURATION) == pytest.approx(
        _ankle_bound(HALF[1], -0.03), abs=0.5
    )
    # a sole larger than any push can carry the DCM across: the default upper end, 2000
    huge = CaptureModel(OMEGA, MASS, (50.0, 50.0), StepReach(1.0, 0.18, 1.4, 3.3))
    assert huge.limit(wide, (1.0, 0.0), DURATION) == 2000.0
    assert huge.limit(wide, (1.0, 0.0), DURATION, upper=0.5) == 0.5  # any upper end > 0


def test_the_lab_biped_problem_from_the_plan_and_its_documented_dimensions():
    """The problem built where the robustness search pushes: the DCM of the planned CoM
    relative to the left sole (the third steady step swings the right foot), the leg of
    lab_biped.xml (thigh 0.5, shank 0.5, sole 0.12 below the ankle: l = 1.12 m) from hips
    0.175 m off the base origin along its rolled y axis, the flow limit 3 rad/s; and its
    left-push bound, the left sole's closed form."""
    from scipy.spatial.transform import Rotation

    from harmonic_gait.gait.frames import INDEX
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.sim.robustness import (
        RobustnessSettings,
        _prepare,
        capture_bounds,
        capture_problem,
    )

    gait = load_preset("paper")
    settings = RobustnessSettings(steps=3)
    case = _prepare(gait, None, settings)
    t0 = case.times.single_support - 0.5 * settings.push_duration
    model, state = capture_problem(gait, case.frames, case.trajectory, case.robot, t0)
    f = case.frames
    i = int(np.searchsorted(f.t, t0, side="right") - 1)
    omega = math.sqrt(9.81 / 1.2)
    assert model.omega == pytest.approx(omega)
    assert model.mass == pytest.approx(220.0)
    assert model.sole_half == (0.16, 0.09)
    assert state.swing_side == -1 and state.swing_yaw == pytest.approx(0.0)
    com = [np.interp(t0, f.t, f.pose[:, INDEX[c]]) for c in ("com_x", "com_y")]
    vel = [np.interp(t0, f.t, f.velocity[:, INDEX[c]]) for c in ("com_x", "com_y")]
    left = f.support[i]
    expected = np.array(com) + np.array(vel) / omega - left[:2]
    np.testing.assert_allclose(state.dcm, expected, atol=1e-9)
    np.testing.assert_allclose(state.swing, f.swing_foot[i, :2] - left[:2], atol=1e-9)
    j = int(np.searchsorted(case.trajectory.t, t0, side="right") - 1)
    rot = Rotation.from_quat(case.trajectory.base_quaternion[j], scalar_first=True)
    hips = case.trajectory.base_position[j] + rot.apply([[0.0, 0.175, 0.0], [0.0, -0.175, 0.0]])
    r = math.sqrt(1.12**2 - (hips[1, 2] - left[2]) ** 2)
    assert model.reach.forward == pytest.approx(2.0 * r, abs=1e-6)
    assert model.reach.outer == pytest.approx(abs(hips[0, 1] - hips[1, 1]) + 2.0 * r, abs=1e-6)
    assert model.reach.inner == pytest.approx(0.18)
    assert model.reach.speed == pytest.approx(3.0 * 1.12, abs=1e-6)
    bounds = capture_bounds(gait, f, case.trajectory, case.robot, case.times, settings)
    step, sole = bounds["push_impulse_Ns"], bounds["push_impulse_no_step_Ns"]
    # without a step, each direction is the closed form to the sole's edge from the DCM
    for d, gap in (
        ("forward", 0.16 - state.dcm[0]),
        ("backward", 0.16 + state.dcm[0]),
        ("left", 0.09 - state.dcm[1]),
        ("right", 0.09 + state.dcm[1]),
    ):
        assert sole[d] == pytest.approx(_ankle_bound(gap, 0.0, omega, 220.0), abs=0.02)
    # the step adds nothing toward the support foot's outer edge, much elsewhere
    assert step["left"] == pytest.approx(sole["left"], abs=0.02)
    assert min(step["forward"], step["backward"], step["right"]) > 2.0 * step["left"]
    with pytest.raises(ConfigError, match="single support"):
        capture_problem(gait, f, case.trajectory, case.robot, case.times.double_support)
