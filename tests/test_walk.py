"""Modules and walks (docs/method.md §2–4): the paper's tables, periodicity, mirroring,
start and stop, turning, and the per-frame path against the batch path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harmonic_gait.gait.characteristics import Characteristics, format_table, measure, requested
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.gait.walk import Walk, WalkState, plan_walk


@pytest.fixture(scope="module")
def paper_walk() -> Walk:
    return plan_walk(load_preset("paper"), steps=10)


def _ramp(tau: np.ndarray, t_b: float, T: float, H: float) -> np.ndarray:
    x = np.clip(tau - t_b, 0.0, T)
    return 0.5 * H * (1 - np.cos(np.pi * x / T))


def test_table2_element_values_exact(paper_walk: Walk) -> None:
    """Module 2 (left swing, steady) reproduces Table 2 exactly at any time."""
    m = paper_walk.modules[2]
    assert m.swing_side == 1 and m.kind == "steady"
    tau = np.linspace(0.0, 5.0, 2001)
    f = paper_walk.evaluate(m.t_start + tau)
    # the frames at exactly t_start + 5 belong to the next module; drop the last
    tau, pose = tau[:-1], f.pose[:-1]
    com_x = m.start[INDEX["com_x"]] + _ramp(tau, 0.0, 2.48, 0.4)
    com_y = m.start[INDEX["com_y"]] + _ramp(tau, 0.5, 2.0, -0.29)
    swing_z = _ramp(tau, 2.25, 0.5, 0.04) + _ramp(tau, 3.25, 0.75, -0.032)
    swing_z += _ramp(tau, 4.0, 0.5, -0.008)
    body_roll = _ramp(tau, 2.25, 0.5, 0.05) + _ramp(tau, 3.25, 1.25, -0.05)
    np.testing.assert_allclose(pose[:, INDEX["com_x"]], com_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose[:, INDEX["com_y"]], com_y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose[:, INDEX["swing_z"]], swing_z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose[:, INDEX["body_roll"]], body_roll, rtol=0, atol=1e-12)
    # and the amplitudes are Table 2's A = H / 2
    amps = {e.name: e.A for e in m.elements}
    assert amps["com_forward"] == pytest.approx(0.2, abs=1e-12)
    assert amps["com_sideways"] == pytest.approx(-0.145, abs=1e-12)
    assert amps["lift"] == pytest.approx(0.02, abs=1e-12)
    assert amps["lower_fast"] == pytest.approx(-0.016, abs=1e-12)
    assert amps["lower_slow"] == pytest.approx(-0.004, abs=1e-12)
    assert amps["tilt"] == pytest.approx(0.025, abs=1e-12)


def test_table1_figures_within_one_percent(paper_walk: Walk) -> None:
    c = measure(paper_walk)
    for measured, wanted in [
        (c.mean_speed, 0.08),
        (c.lift_height, 0.04),
        (c.step_length, 0.4),
        (c.foot_spacing, 0.35),
        (c.com_shift, 0.29),
        (c.body_tilt, 0.05),
    ]:
        assert measured == pytest.approx(wanted, rel=0.01)


def test_table1_figures_do_not_depend_on_where_the_walk_starts_or_heads() -> None:
    """Each figure is measured in the modules' own frames: the same walk started at
    (1.5, -2) m and heading 0.7 rad gives every figure of the walk at the origin."""
    home = measure(plan_walk(load_preset("paper"), steps=4)).as_dict()
    gait = load_preset("paper", {"heading": 0.7})
    moved = plan_walk(gait, steps=4, start=WalkState.standing(gait, x=1.5, y=-2.0))
    assert moved.modules[1].heading == pytest.approx(0.7)
    got = measure(moved).as_dict()
    assert got.keys() == home.keys()
    for key, value in home.items():
        assert got[key] == pytest.approx(value, abs=1e-9), key


def test_table1_figures_of_a_walk_without_steady_modules() -> None:
    """Start and stop only: the figures come from both modules. By hand from the plan:
    the CoM goes from the middle of the first stance to the middle of the last (L =
    0.4 m ahead) in 5 + 6.5 s; both landings are at x = L (the stop foot lands beside),
    so the step length is 0; the CoM shift of each module is read off the frames."""
    walk = plan_walk(load_preset("paper"), steps=0)
    c = measure(walk)
    assert [m.kind for m in walk.modules] == ["start", "stop"]
    assert c.distance == pytest.approx(0.4, abs=1e-12)
    assert c.duration == pytest.approx(11.5)
    assert c.mean_speed == pytest.approx(0.4 / 11.5, abs=1e-12)
    assert c.step_length == pytest.approx(0.0, abs=1e-12)
    assert c.foot_spacing == pytest.approx(0.35, abs=1e-12)
    assert c.lift_height == pytest.approx(0.04, abs=1e-6)
    assert c.body_tilt == pytest.approx(0.05, abs=1e-6)
    f = walk.frames(2000.0)
    ptp = [np.ptp(f["com_y"][f.module == m.index]) for m in walk.modules]
    assert c.com_shift == pytest.approx(np.mean(ptp), abs=1e-5)


def test_requested_figures_and_their_table() -> None:
    """What the gait asks for (the tilt by its size), and the table of `hgait info`:
    figure, requested, measured, error in % of the request (0 for a request of 0), unit;
    the figures nobody requests have no request and no error."""
    gait = load_preset("paper", {"body_tilt": -0.05, "speed": 0.1})
    wanted = requested(plan_walk(gait, steps=1))
    assert wanted == {
        "mean_speed": 0.1,
        "lift_height": 0.04,
        "step_length": 0.4,
        "foot_spacing": 0.35,
        "com_shift": 0.29,
        "body_tilt": 0.05,
    }
    measured = Characteristics(
        mean_speed=0.101,
        lift_height=0.039,
        step_length=0.4,
        foot_spacing=0.35,
        com_shift=0.29,
        body_tilt=0.02,
        distance=2.5,
        duration=30.0,
    )
    lines = format_table(measured, {**wanted, "body_tilt": 0.0}).splitlines()
    assert lines[0].split() == ["figure", "requested", "measured", "error", "unit"]
    rows = {line.split()[0]: line.split()[1:] for line in lines[1:]}
    assert rows["mean_speed"] == ["0.1", "0.101", "1.00%", "m/s"]
    assert rows["lift_height"] == ["0.04", "0.039", "-2.50%", "m"]
    assert rows["body_tilt"] == ["0", "0.02", "0.00%", "rad"]
    assert rows["distance"] == ["2.5", "m"]
    assert rows["duration"] == ["30", "s"]
    assert len(lines) == 1 + 8


def test_steady_modules_periodic_with_period_two_modules(paper_walk: Walk) -> None:
    """Module k+2 equals module k shifted by 2L forward (docs/method.md §3)."""
    L = 0.4
    for k in (1, 2, 5):
        a, b = paper_walk.modules[k], paper_walk.modules[k + 2]
        tau = np.linspace(0, a.duration, 500, endpoint=False)
        fa = paper_walk.evaluate(a.t_start + tau)
        fb = paper_walk.evaluate(b.t_start + tau)
        shift = np.zeros(11)
        shift[INDEX["swing_x"]] = shift[INDEX["com_x"]] = 2 * L
        np.testing.assert_allclose(fb.pose, fa.pose + shift, atol=1e-12)
        np.testing.assert_allclose(fb.velocity, fa.velocity, atol=1e-12)


def test_consecutive_modules_are_mirror_images(paper_walk: Walk) -> None:
    """Module k+1 is module k mirrored about the walking line and shifted by L."""
    a, b = paper_walk.modules[3], paper_walk.modules[4]
    assert a.swing_side == -b.swing_side
    tau = np.linspace(0, a.duration, 400, endpoint=False)
    pa = paper_walk.evaluate(a.t_start + tau).pose
    pb = paper_walk.evaluate(b.t_start + tau).pose
    mirror = np.ones(11)
    for name in ("swing_y", "swing_roll", "swing_yaw", "com_y", "body_roll", "body_yaw"):
        mirror[INDEX[name]] = -1
    shift = np.zeros(11)
    shift[INDEX["swing_x"]] = shift[INDEX["com_x"]] = 0.4
    np.testing.assert_allclose(pb, pa * mirror + shift, atol=1e-12)


def test_position_and_velocity_continuous_across_module_boundaries(paper_walk: Walk) -> None:
    h = 1e-7
    for m in paper_walk.modules[1:]:
        f = paper_walk.evaluate(np.array([m.t_start - h, m.t_start + h]))
        # S's swing_* columns change feet at a boundary; the feet themselves are continuous
        for arr in (f.left_foot, f.right_foot, f.com, f.body_angles):
            np.testing.assert_allclose(arr[0], arr[1], atol=1e-6)
        # velocities are zero at a boundary (both feet down, CoM at rest)
        np.testing.assert_allclose(f.velocity, 0.0, atol=1e-5)
        # the landed swing foot becomes the next support foot
        prev = paper_walk.modules[m.index - 1]
        assert m.support == prev.landing


def assert_derivatives_are_finite_differences(walk: Walk, n: int = 2001) -> None:
    """Velocity and acceleration of the frames equal central differences of the positions
    (and of the velocities), at ``n`` times away from the knots where S is not smooth."""
    h = 1e-5
    t = np.linspace(0.0, walk.duration, n)
    knots = walk.knots()
    gap = np.min(np.abs(t[:, None] - knots[None, :]), axis=1)
    t = t[gap > 2 * h]
    now, ahead, behind = walk.evaluate(t), walk.evaluate(t + h), walk.evaluate(t - h)
    velocity_fd = (ahead.pose - behind.pose) / (2 * h)
    acceleration_fd = (ahead.velocity - behind.velocity) / (2 * h)
    second_difference = (ahead.pose - 2 * now.pose + behind.pose) / h**2
    scale_v = max(1.0, float(np.abs(velocity_fd).max()))
    scale_a = max(1.0, float(np.abs(acceleration_fd).max()))
    # central differences: truncation ~ h^2 x third derivative, rounding ~ eps |S| / h
    np.testing.assert_allclose(now.velocity, velocity_fd, rtol=0, atol=1e-7 * scale_v)
    np.testing.assert_allclose(now.acceleration, acceleration_fd, rtol=0, atol=1e-7 * scale_a)
    # the second difference of the positions alone (rounding ~ eps |S| / h^2 ~ 1e-5)
    np.testing.assert_allclose(now.acceleration, second_difference, rtol=0, atol=1e-3 * scale_a)


def test_walk_derivatives_against_finite_differences_straight(paper_walk: Walk) -> None:
    assert_derivatives_are_finite_differences(paper_walk)


@pytest.mark.parametrize("turn", [0.15, -0.3])
def test_walk_derivatives_against_finite_differences_turning(turn: float) -> None:
    walk = plan_walk(load_preset("paper", {"turn_per_step": turn, "heading": 0.7}), steps=4)
    assert_derivatives_are_finite_differences(walk)


def test_start_and_stop_stand_with_feet_side_by_side(paper_walk: Walk) -> None:
    f = paper_walk.evaluate(np.array([0.0, paper_walk.duration]))
    for i in (0, 1):
        left, right = f.left_foot[i], f.right_foot[i]
        assert left[0] == pytest.approx(right[0], abs=1e-12)
        assert left[1] - right[1] == pytest.approx(0.35, abs=1e-12)
        np.testing.assert_allclose([left[2], right[2]], 0.0, atol=1e-12)
        # CoM between the feet, body upright
        assert f["com_x"][i] == pytest.approx(left[0], abs=1e-12)
        assert f["com_y"][i] == pytest.approx(0.5 * (left[1] + right[1]), abs=1e-12)
        np.testing.assert_allclose(f.body_angles[i], 0.0, atol=1e-12)
    # standing still at both ends: all velocities zero
    np.testing.assert_allclose(f.velocity, 0.0, atol=1e-12)
    # start: the swing foot travels L; stop: the last one lands beside the support foot
    assert paper_walk.modules[0].landing.x == pytest.approx(0.4)
    assert paper_walk.modules[-1].landing.x == pytest.approx(paper_walk.modules[-1].support.x)
    assert paper_walk.modules[0].com_end[1] == pytest.approx(-0.145)


@pytest.mark.parametrize("steps", [0, 1, 2, 7])
def test_any_number_of_steps_ends_standing(steps: int) -> None:
    walk = plan_walk(load_preset("paper"), steps=steps)
    assert len(walk.modules) == steps + 2
    end = walk.evaluate(np.array([walk.duration]))
    assert end.left_foot[0, 0] == pytest.approx(end.right_foot[0, 0], abs=1e-12)
    assert end.left_foot[0, 0] == pytest.approx(0.4 * (steps + 1), abs=1e-12)
    np.testing.assert_allclose(end.velocity, 0.0, atol=1e-12)


def test_turning_walk_footholds_turn_by_requested_heading() -> None:
    turn = 0.15
    walk = plan_walk(load_preset("paper", {"turn_per_step": turn}), steps=6)
    headings = [m.heading for m in walk.modules]
    np.testing.assert_allclose(np.diff(headings[1:-1]), turn, atol=1e-12)
    for m in walk.modules:
        assert m.landing.yaw == pytest.approx(m.heading, abs=1e-12)
        # the foothold is the support foot plus the step, rotated by the heading
        c, s = math.cos(m.heading), math.sin(m.heading)
        d = 0.0 if m.kind == "stop" else 0.4
        off = np.array([m.landing.x - m.support.x, m.landing.y - m.support.y])
        np.testing.assert_allclose(
            off, [c * d - s * m.swing_side * 0.35, s * d + c * m.swing_side * 0.35], atol=1e-12
        )
    # the swing-foot yaw element reaches the landing yaw; heading of the ND frame is smooth
    f = walk.frames(200)
    assert np.max(np.abs(np.diff(f.heading))) < 0.01
    assert f.left_foot[-1, 5] == pytest.approx(5 * turn + turn, abs=1e-12)
    # ends standing with parallel feet
    assert f.left_foot[-1, 5] == pytest.approx(f.right_foot[-1, 5], abs=1e-12)


def test_path_of_headings() -> None:
    turns = [0.1, 0.1, -0.05, 0.0]
    walk = plan_walk(load_preset("paper"), steps=4, turns=turns)
    np.testing.assert_allclose(
        [m.heading for m in walk.modules[1:-1]], np.cumsum(turns), atol=1e-12
    )
    walk2 = plan_walk(load_preset("paper", {"turns": turns, "steps": 4}))
    np.testing.assert_allclose(walk2.frames(50).pose, walk.frames(50).pose, atol=0)


def test_per_frame_path_equals_batch(paper_walk: Walk) -> None:
    t = np.linspace(0, paper_walk.duration, 2500)
    batch = paper_walk.evaluate(t).pose
    out = [0.0] * 11
    single = np.array([list(paper_walk.pose_at(float(x), out)) for x in t])
    np.testing.assert_allclose(single, batch, atol=1e-14)
    turning = plan_walk(load_preset("paper", {"turn_per_step": 0.1}), steps=3)
    t = np.linspace(0, turning.duration, 700)
    single = np.array([turning.pose_at(float(x)) for x in t])
    np.testing.assert_allclose(single, turning.evaluate(t).pose, atol=1e-13)


def test_speed_scales_timings_with_module_duration() -> None:
    slow = plan_walk(load_preset("paper"), steps=2)
    fast = plan_walk(load_preset("paper", {"speed": 0.16}), steps=2)
    assert fast.modules[1].duration == pytest.approx(2.5)
    for a, b in zip(slow.modules[1].elements, fast.modules[1].elements, strict=True):
        assert b.t_b == pytest.approx(a.t_b / 2) and pytest.approx(a.T / 2) == b.T
        assert pytest.approx(a.H) == b.H
    tau = np.linspace(0, 2.5, 300, endpoint=False)
    np.testing.assert_allclose(
        fast.evaluate(fast.modules[1].t_start + tau).pose,
        slow.evaluate(slow.modules[1].t_start + 2 * tau).pose,
        atol=1e-12,
    )


def test_extra_elements_layer_and_mirror() -> None:
    extra = {
        "name": "lean",
        "component": "body_yaw",
        "t_b": 1.0,
        "T": 0.5,
        "H": 0.02,
        "modules": "steady",
    }
    back = {**extra, "name": "lean_back", "t_b": 3.0, "H": -0.02}
    base = load_preset("paper")
    data = base.to_dict()
    data["element"] = [extra, back]  # elements hold H: a correction goes out and back
    gait = type(base).from_dict(data, source="test")
    walk = plan_walk(gait, steps=2)
    plain = plan_walk(base, steps=2)
    for m in walk.modules[1:3]:
        t = m.t_start + 2.0
        diff = walk.evaluate([t]).pose[0] - plain.evaluate([t]).pose[0]
        assert diff[INDEX["body_yaw"]] == pytest.approx(0.02 * m.swing_side)
        assert np.count_nonzero(np.abs(diff) > 1e-15) == 1
    # not in the start module
    t0 = walk.modules[0].t_start + 2.0
    np.testing.assert_allclose(walk.evaluate([t0]).pose, plain.evaluate([t0]).pose)


def test_com_lead_puts_the_com_ahead_of_the_support_foot_and_still_ends_standing() -> None:
    lead = 0.03
    walk = plan_walk(load_preset("paper", {"com_lead": lead}), steps=3)
    for m in walk.modules[:-1]:
        assert m.com_end[0] == pytest.approx(m.support.x + lead, abs=1e-12)
    # steady modules keep their period and their forward change L
    a, b = walk.modules[1], walk.modules[3]
    tau = np.linspace(0, a.duration, 200, endpoint=False)
    shift = np.zeros(11)
    shift[INDEX["swing_x"]] = shift[INDEX["com_x"]] = 0.8
    np.testing.assert_allclose(
        walk.evaluate(b.t_start + tau).pose,
        walk.evaluate(a.t_start + tau).pose + shift,
        atol=1e-12,
    )
    end = walk.evaluate([walk.duration])
    assert end["com_x"][0] == pytest.approx(end.left_foot[0, 0], abs=1e-12)
    np.testing.assert_allclose(end.velocity, 0.0, atol=1e-12)


def test_extra_elements_on_a_list_of_module_kinds() -> None:
    base = load_preset("paper")
    data = base.to_dict()
    data["element"] = [
        {
            "component": "body_pitch",
            "t_b": 1.0,
            "T": 0.5,
            "H": 0.01,
            "modules": ["steady", "stop"],
        },
        {
            "component": "body_pitch",
            "t_b": 2.0,
            "T": 0.5,
            "H": -0.01,
            "modules": ["steady", "stop"],
        },
    ]
    walk = plan_walk(type(base).from_dict(data, source="test"), steps=2)
    counts = [sum(e.component == "body_pitch" for e in m.elements) for m in walk.modules]
    assert counts == [0, 2, 2, 2]


def test_an_extra_element_that_holds_carries_into_the_next_module() -> None:
    """A CoM element with a net change: S stays continuous, the next module's generated
    CoM elements take the CoM on to their own target; a swing_x one moves the foothold."""
    base = load_preset("paper")
    data = base.to_dict()
    data["element"] = [
        {"component": "com_x", "t_b": 2.5, "T": 1.0, "H": 0.02},
        {"component": "com_y", "t_b": 2.5, "T": 1.0, "H": 0.01},
        {"component": "swing_x", "t_b": 2.6, "T": 1.0, "H": 0.03},
    ]
    walk = plan_walk(type(base).from_dict(data, source="test"), steps=3)
    h = 1e-7
    for m in walk.modules[1:]:
        f = walk.evaluate(np.array([m.t_start - h, m.t_start + h]))
        for arr in (f.left_foot, f.right_foot, f.com):
            np.testing.assert_allclose(arr[0], arr[1], atol=1e-6)
    plain = plan_walk(base, steps=3)
    for a, b in zip(walk.modules[1:-1], plain.modules[1:-1], strict=True):
        assert a.landing.x == pytest.approx(b.landing.x + 0.03 * a.index)  # cumulative
        assert a.com_end[0] == pytest.approx(a.support.x + 0.02)


def test_a_bump_element_goes_out_and_back_and_leaves_the_footholds() -> None:
    """``kind = "bump"``: H sin^2(pi tau / T) on its window (a formula, not the two
    halves it is built from), mirrored, zero outside; the landing spots do not move."""
    t_b, T, H = 0.4, 1.2, 0.03
    base = load_preset("paper")
    data = base.to_dict()
    data["element"] = [
        {"component": "swing_roll", "t_b": t_b, "T": T, "H": H, "kind": "bump"},
    ]
    walk = plan_walk(type(base).from_dict(data, source="test"), steps=3)
    plain = plan_walk(base, steps=3)
    for a, b in zip(walk.modules, plain.modules, strict=True):
        assert (a.landing.x, a.landing.y, a.landing.roll) == pytest.approx(
            (b.landing.x, b.landing.y, b.landing.roll), abs=1e-15
        )
    for m in walk.modules[1:-1]:
        tau = np.linspace(0.0, m.duration, 501)
        diff = walk.evaluate(m.t_start + tau).pose - plain.evaluate(m.t_start + tau).pose
        x = np.clip(tau - t_b, 0.0, T)
        expected = m.swing_side * H * np.sin(np.pi * x / T) ** 2
        np.testing.assert_allclose(diff[:, INDEX["swing_roll"]], expected, atol=1e-12)
        others = np.delete(diff, INDEX["swing_roll"], axis=1)
        np.testing.assert_allclose(others, 0.0, atol=1e-15)
    # the analytic rate is the formula's derivative (finite difference)
    m = walk.modules[1]
    t = m.t_start + t_b + np.array([0.1, 0.5, 0.9, 1.1])
    h = 1e-6
    numeric = (walk.evaluate(t + h).pose - walk.evaluate(t - h).pose) / (2 * h)
    np.testing.assert_allclose(walk.evaluate(t).velocity, numeric, atol=1e-6)
