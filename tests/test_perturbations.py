"""Perturbations of the detailed model and the robustness search (docs/method.md §17).

Expected values come from hand formulas (impulse over mass, gravity turned by the slope,
the CoM of two point masses), a second MuJoCo scene (a tilted floor), the robot model's
own masses and gains, and hand-made survival predicates.
"""

from __future__ import annotations

import json
import math
import re

import mujoco
import numpy as np
import pytest

from harmonic_gait.cli import build_parser, main
from harmonic_gait.commands.simulate import perturbations_from_args
from harmonic_gait.control.sensors import SensorReading
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.sim.perturbations import (
    PUSH_KEYS,
    Perturbations,
    Push,
    base_wrench,
    parse_field,
    parse_pair,
    push_force,
)
from harmonic_gait.sim.robustness import (
    DIRECTIONS,
    PARTS,
    Bisection,
    Evaluation,
    PushTimes,
    RobustnessReport,
    RobustnessSettings,
    bisect_limit,
    direction_vector,
    searches,
)
from harmonic_gait.sim.simulation import (
    NO_CORRECTION,
    SimOptions,
    Simulator,
    standing_trajectory,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def nominal(robot):
    return Simulator(robot)


def _total_mass(model: mujoco.MjModel) -> float:
    return float(model.body_mass.sum())


# -- pushes ------------------------------------------------------------------------------


def test_a_push_changes_the_com_velocity_by_impulse_over_mass(robot, nominal):
    """In free flight (the robot lifted 10 m) only the push acts horizontally:
    Δv_CoM = (f_x, f_y) Δt / M, M the robot model's total mass."""
    traj = standing_trajectory(robot, 0.5)
    traj.base_position[:, 2] += 10.0
    push = Push(t=0.2, fx=300.0, fy=-100.0, duration=0.1)
    result = nominal.run(
        traj, options=SimOptions(perturbations=Perturbations(pushes=(push,)), stop_on_fall=False)
    )
    s = result.series
    assert not s.contact.any()  # never touched the floor
    v = np.diff(s.com[:, :2], axis=0) / np.diff(s.t)[:, None]
    before = v[(s.t[:-1] > 0.05) & (s.t[:-1] < 0.19)]
    after = v[s.t[:-1] > 0.31]
    mass = _total_mass(robot.model)
    expected = np.array([300.0, -100.0]) * 0.1 / mass
    # constant before and after (to 1e-4 of the change): the push acts in its window only
    tol = 1e-4 * np.abs(expected).max()
    assert np.ptp(before, axis=0).max() < tol and np.ptp(after, axis=0).max() < tol
    np.testing.assert_allclose(after.mean(0) - before.mean(0), expected, rtol=1e-4)


def test_pushed_rollout_is_the_stepping_path(robot, nominal):
    """Open loop, the rollout carries the push in its control vector (xfrc_applied);
    the closed-loop path with every correction zero writes it into ``data.xfrc_applied``
    before each step (a plain loop): the same run bit for bit."""
    p = Perturbations(pushes=(Push(t=0.3, fx=-400.0, fy=250.0, duration=0.1),))
    traj = standing_trajectory(robot, 0.8)
    fast = nominal.run(traj, options=SimOptions(perturbations=p))
    plain = nominal.run(traj, options=SimOptions(perturbations=p, stabiliser=NO_CORRECTION))
    unpushed = nominal.run(traj)
    np.testing.assert_array_equal(fast.series.qpos, plain.series.qpos)
    np.testing.assert_array_equal(fast.series.foot_force, plain.series.foot_force)
    assert np.abs(fast.series.qpos - unpushed.series.qpos).max() > 1e-3  # it did push


def test_base_wrench_counts_whole_steps():
    dt = 0.001
    t = dt * np.arange(1000)
    w = base_wrench((Push(t=0.2, fx=50.0, fy=0.0, duration=0.1),), t, dt)
    assert w.shape == (1000, 6)
    assert np.count_nonzero(w[:, 0]) == 100  # 0.1 s of 1 ms steps
    assert w[:, 0].sum() * dt == pytest.approx(5.0)  # the impulse, 50 N x 0.1 s
    assert not w[:, 1:].any()


def test_the_step_by_step_push_force_is_the_tabulated_one():
    """``push_force`` (one step at a time, the robot played over UDP) against
    ``base_wrench`` (the whole walk's table): two overlapping pushes, steps of 1 ms from
    a clock that does not start at a whole step."""
    dt = 0.001
    t = 0.0003 + dt * np.arange(-100, 1500)
    pushes = (
        Push(t=0.2, fx=50.0, fy=-20.0, duration=0.1),
        Push(t=0.25, fx=-10.0, fy=5.0, duration=0.5),
    )
    table = base_wrench(pushes, t, dt)
    steps = np.array([push_force(pushes, float(tk), dt) for tk in t])
    np.testing.assert_array_equal(steps, table[:, :2])
    assert push_force((), 0.25, dt) == (0.0, 0.0)
    assert push_force(pushes, -math.inf, dt) == (0.0, 0.0)  # before the walk starts


def test_a_push_acts_on_the_steps_that_start_in_its_window():
    """The window ``[t_p, t_p + d)`` to a millionth of a step, by hand: a step starting
    half that tolerance early is in, twice it early is out, at either end, in both the
    tabulated and the step-by-step rule."""
    dt = 0.001
    eps = 1e-6 * dt
    push = Push(t=0.25, fx=40.0, fy=-8.0, duration=0.5)
    on = {0.25 - 2 * eps: False, 0.25 - 0.5 * eps: True, 0.25: True, 0.5: True}
    on |= {0.75 - 2 * eps: True, 0.75 - 0.5 * eps: False, 0.75: False, 0.76: False}
    on |= {0.25 - eps: True, 0.75 - eps: False}  # the window's ends as the rule computes them
    t = np.array(list(on))
    expected = np.array([[40.0, -8.0] if v else [0.0, 0.0] for v in on.values()])
    np.testing.assert_array_equal(base_wrench((push,), t, dt)[:, :2], expected)
    steps = [push_force((push,), float(tk), dt) for tk in t]
    np.testing.assert_array_equal(steps, expected)


def test_push_text_is_parsed_and_checked():
    assert Push.parse("t=2.5, fx=300, fy=-20, duration=0.2") == Push(2.5, 300.0, -20.0, 0.2)
    assert Push.parse("fy=1,t=1,fx=0").duration == 0.1
    for bad, name in [
        ("t=1,fx=2", "push.fy"),
        ("t=1,fx=2,fy=x", "push.fy"),
        ("t=1,fx=2,fy=0,duration=0", "push.duration"),
        ("t=-1,fx=2,fy=0", "push.t"),
        ("t=1,fx=2,fy=0,mass=3", "push"),
        ("t=1,t=2,fx=2,fy=0", "push.t"),
    ]:
        with pytest.raises(ConfigError) as err:
            Push.parse(bad)
        assert err.value.field == name and err.value.source == "--push"


def _error(call, *args, **kwargs) -> tuple:
    with pytest.raises(ConfigError) as err:
        call(*args, **kwargs)
    return err.value.source, err.value.field, err.value.value, err.value.allowed


def test_push_errors_name_the_source_field_value_and_what_is_allowed():
    """Every error of a push, from text and from Python, whole: the one line a user reads
    (ConfigError's source, field, value, allowed)."""
    for text, field, allowed in [
        ("t=1,fx=2", "push.fy", "t, fx and fy are required, e.g. t=2.5,fx=300,fy=0,duration=0.1"),
        ("t=1,t=2,fx=2,fy=0", "push.t", "each key once"),
        ("t=1,fx=2,fy=0,mass=3", "push", f"KEY=VALUE pairs with keys {PUSH_KEYS}"),
        ("t=1,fx,fy=0", "push", f"KEY=VALUE pairs with keys {PUSH_KEYS}"),
    ]:
        assert _error(Push.parse, text, "gait.toml") == ("gait.toml", field, text, allowed)
    # the value of a key is all that follows its first '=': "=1" is no number
    assert _error(Push.parse, "t==1,fx=2,fy=0") == ("--push", "push.t", "=1", "a finite number")
    # a range error of the parsed push names the source it came from
    assert _error(Push.parse, "t=-1,fx=2,fy=0", "f") == (
        "f",
        "push.t",
        -1.0,
        "a finite time >= 0 s",
    )
    assert _error(Push.parse, "t=1,fx=2,fy=0,duration=0", "f") == (
        "f",
        "push.duration",
        0.0,
        "a finite time > 0 s",
    )
    lib = "<library call>"
    for kwargs, field, value, allowed in [
        ({"t": -0.5}, "push.t", -0.5, "a finite time >= 0 s"),
        ({"t": math.nan}, "push.t", math.nan, "a finite time >= 0 s"),
        ({"t": "soon"}, "push.t", "soon", "a finite time >= 0 s"),
        ({"fx": math.inf}, "push.fx", math.inf, "a finite force in N"),
        ({"fy": None}, "push.fy", None, "a finite force in N"),
        ({"duration": 0.0}, "push.duration", 0.0, "a finite time > 0 s"),
        ({"duration": -math.inf}, "push.duration", -math.inf, "a finite time > 0 s"),
    ]:
        push = {"t": 0.0, "fx": 1.0, "fy": 1.0, "duration": 0.1, **kwargs}
        source, name, got, text = _error(Push, **push)
        assert (source, name, text) == (lib, field, allowed), kwargs
        assert got is value or got == value, kwargs
    assert Push(t=0.0, fx=0.0, fy=0.0).t == 0.0  # a push at the walk's start is allowed
    push = Push(t=1.0, fx=1.0, fy=1.0)
    object.__setattr__(push, "fy", math.nan)
    source, name, got, text = _error(push.check, "f", "pushes[2]")
    assert (source, name, text) == ("f", "pushes[2].fy", "a finite force in N")
    assert math.isnan(got)


# -- model changes -----------------------------------------------------------------------


def test_slope_turns_gravity_about_the_lateral_axis(robot, nominal):
    g = np.linalg.norm(nominal.model.opt.gravity)
    for deg in (5.0, -3.0):
        sim = Simulator(robot, perturbations=Perturbations(slope_deg=deg))
        th = math.radians(deg)
        np.testing.assert_allclose(
            sim.model.opt.gravity, g * np.array([-math.sin(th), 0.0, -math.cos(th)]), atol=1e-12
        )


_BLOCK = """
<mujoco>
  <option timestep="0.001"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 .1" euler="0 {pitch} 0" friction="0.3"/>
    <body name="box" pos="0 0 0" euler="0 {pitch} 0">
      <freejoint/>
      <geom type="box" size=".1 .1 .05" pos="0 0 .05" mass="1" friction="0.3"/>
    </body>
  </worldbody>
</mujoco>
"""


def _slide(pitch_deg: float, gravity: np.ndarray | None) -> np.ndarray:
    """A box on a floor pitched by ``pitch_deg`` about y (MuJoCo's own tilted plane),
    or on the flat floor with ``gravity``: its travel after 1 s in the floor's frame."""
    m = mujoco.MjModel.from_xml_string(_BLOCK.format(pitch=pitch_deg))
    m.opt.gravity[:] = m.opt.gravity if gravity is None else gravity
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    start = d.xpos[1].copy()
    while d.time < 1.0:
        mujoco.mj_step(m, d)
    rot = d.geom_xmat[0].reshape(3, 3)  # floor frame
    return rot.T @ (d.xpos[1] - start)


def test_turned_gravity_is_the_tilted_floor():
    """A box on a slope slides the same in the slope's frame whether the floor is tilted
    (a second scene) or gravity is turned (docs/method.md §17). Uphill along +x is a
    floor rising along +x: MuJoCo's pitch -θ about y."""
    th = 20.0  # steeper than the friction angle atan(0.3) = 16.7 deg: it slides
    turned = Perturbations(slope_deg=th).gravity(np.array([0.0, 0.0, -9.81]))
    tilted = _slide(-th, None)
    flat = _slide(0.0, turned)
    assert tilted[0] < -0.1  # slides downhill, back along x
    np.testing.assert_allclose(flat, tilted, atol=1e-4)  # 0.3 m of travel; solver noise


def test_fall_detection_on_a_slope(robot):
    """Standing on a 2 deg slope leans the CoM 4 cm: no fall (tilt is measured from the
    planned attitude in the floor frame); on 20 deg the robot topples."""
    for deg, falls in ((2.0, False), (20.0, True)):
        p = Perturbations(slope_deg=deg)
        sim = Simulator(robot, perturbations=p)
        result = sim.run(standing_trajectory(robot, 1.5), options=SimOptions(perturbations=p))
        assert result.fell is falls, (deg, result.fall)


def test_imu_attitude_is_relative_to_gravity_on_a_slope(robot):
    """Standing upright on the floor of a slope rising at θ, the body leans back by θ
    from the vertical: the IMU reads the quaternion of R_y(-θ) R_floor."""
    th = math.radians(4.0)
    sim = Simulator(robot, perturbations=Perturbations(slope_deg=4.0))
    d = mujoco.MjData(sim.model)
    d.qpos[:] = robot.nominal_qpos
    mujoco.mj_forward(sim.model, d)
    n = len(robot.joint_names)
    reading = sim.sensor_reading(SensorReading.empty(n), d.sensordata)
    base = sim.model.body(robot.base_body).id
    floor_att = d.xmat[base].reshape(3, 3)
    lean_back = np.array(
        [[math.cos(th), 0.0, -math.sin(th)], [0.0, 1.0, 0.0], [math.sin(th), 0.0, math.cos(th)]]
    )  # R_y(-θ)
    got = np.empty(9)
    mujoco.mju_quat2Mat(got, reading.imu_quaternion)
    np.testing.assert_allclose(got.reshape(3, 3), lean_back @ floor_att, atol=1e-12)
    up = got.reshape(3, 3)[:, 2]
    assert up[0] < 0  # leaning downhill (back, -x) on an uphill slope


def test_mass_scale_scales_every_body(robot, nominal):
    sim = Simulator(robot, perturbations=Perturbations(mass_scale=1.2))
    assert _total_mass(sim.model) == pytest.approx(1.2 * _total_mass(robot.model), rel=1e-12)
    np.testing.assert_allclose(sim.model.body_inertia, 1.2 * nominal.model.body_inertia)
    assert mujoco.mj_getTotalmass(sim.model) == pytest.approx(1.2 * _total_mass(robot.model))


def test_heavier_robot_stands_on_heavier_feet(robot):
    """Standing, the feet carry s M g (M: the model's total mass)."""
    p = Perturbations(mass_scale=1.2)
    sim = Simulator(robot, perturbations=p)
    result = sim.run(standing_trajectory(robot, 0.5), options=SimOptions(perturbations=p))
    weight = 1.2 * _total_mass(robot.model) * np.linalg.norm(sim.model.opt.gravity)
    fz = result.series.foot_force[-100:, :, 2].sum(axis=1)
    np.testing.assert_allclose(fz, weight, rtol=2e-3)


def test_com_offset_moves_the_whole_robot_com(robot, nominal):
    """Moving the base CoM by Δ moves the robot's CoM by m_base Δ / M."""
    offset = (0.03, -0.02)
    sim = Simulator(robot, perturbations=Perturbations(com_offset=offset))
    base = robot.model.body(robot.base_body).id
    coms = []
    for s in (nominal, sim):
        d = mujoco.MjData(s.model)
        d.qpos[:] = robot.nominal_qpos
        mujoco.mj_forward(s.model, d)
        coms.append(d.subtree_com[base].copy())
        rot = d.xmat[base].reshape(3, 3)  # the offset is in the base body's frame
    m_base = robot.model.body_mass[base]
    expected = rot @ np.array([*offset, 0.0]) * m_base / _total_mass(robot.model)
    np.testing.assert_allclose(coms[1] - coms[0], expected, atol=1e-12)


@pytest.mark.parametrize("scale", [0.7, 2.0])
def test_drive_scale_scales_kp_and_kv(robot, nominal, scale):
    sim = Simulator(robot, perturbations=Perturbations(drive_scale=scale))
    kp, kv = nominal.config.drive.kp, nominal.config.drive.kv
    np.testing.assert_allclose(sim.model.actuator_gainprm[:, 0], scale * kp)
    np.testing.assert_allclose(sim.model.actuator_biasprm[:, 1], -scale * kp)
    np.testing.assert_allclose(sim.model.actuator_biasprm[:, 2], -scale * kv)
    np.testing.assert_allclose(sim.model.actuator_forcerange, nominal.model.actuator_forcerange)
    assert Perturbations(drive_scale=1.0).drive(nominal.config.drive) is nominal.config.drive


def test_the_com_offset_adds_to_a_base_com_off_its_origin():
    """A hand-made model whose base body's CoM is not at its origin: the offset moves it
    from where it was (the laboratory biped's base CoM is at its origin)."""
    model = mujoco.MjModel.from_xml_string(
        """<mujoco><worldbody><body name="base"><freejoint/>
        <inertial pos="0.1 0.05 0.2" mass="2" diaginertia="1 1 1"/>
        <body name="leg"><inertial pos="0 0 -0.3" mass="1" diaginertia="1 1 1"/>
        <joint type="hinge"/></body></body></worldbody></mujoco>"""
    )
    Perturbations(com_offset=(0.02, -0.01), mass_scale=1.5).apply_to_model(
        model, base_body=1, robot_bodies=np.array([1, 2])
    )
    np.testing.assert_allclose(model.body_ipos[1], [0.12, 0.04, 0.2], atol=1e-15)
    np.testing.assert_allclose(model.body_mass[1:], [3.0, 1.5])


def test_model_perturbations_must_be_the_scenes(robot, nominal):
    with pytest.raises(ConfigError) as err:
        nominal.run(
            standing_trajectory(robot, 0.1),
            options=SimOptions(perturbations=Perturbations(slope_deg=1.0)),
        )
    assert err.value.field == "perturbations"


@pytest.mark.parametrize(
    ("changes", "name", "value", "allowed"),
    [
        ({"slope_deg": 90.0}, "slope_deg", 90.0, "-90 < deg < 90"),
        ({"slope_deg": -90.0}, "slope_deg", -90.0, "-90 < deg < 90"),
        ({"slope_deg": "up"}, "slope_deg", "up", "a finite number"),
        ({"mass_scale": 0.0}, "mass_scale", 0.0, "a finite factor > 0"),
        ({"mass_scale": math.inf}, "mass_scale", math.inf, "a finite factor > 0"),
        ({"drive_scale": -1.0}, "drive_scale", -1.0, "a finite factor > 0"),
        ({"com_offset": (0.0, math.inf)}, "com_offset.y", math.inf, "a finite offset in m"),
        ({"com_offset": ("a", 0.0)}, "com_offset.x", "a", "a finite offset in m"),
        ({"com_offset": (0.0,)}, "com_offset", (0.0,), "two values X,Y in m"),
        ({"pushes": ((1.0, 2.0),)}, "pushes[0]", (1.0, 2.0), "a Push(t, fx, fy, duration)"),
        ({"pushes": 3}, "pushes", 3, "a sequence of Push"),
        ({"com_offset": 0.1}, "com_offset", 0.1, "two values X,Y in m"),
    ],
)
def test_perturbations_are_validated(changes, name, value, allowed):
    with pytest.raises(ConfigError) as err:
        Perturbations(**changes)
    assert (err.value.source, err.value.field, err.value.allowed) == (
        "<library call>",
        name,
        allowed,
    )
    assert err.value.value == value


def test_perturbations_keep_their_values_as_float_tuples():
    p = Perturbations(pushes=[Push(1.0, 2.0, 3.0)], com_offset=[1, -2], slope_deg=2)
    assert p.com_offset == (1.0, -2.0) and type(p.com_offset) is tuple
    assert all(type(v) is float for v in p.com_offset)
    assert p.pushes == (Push(1.0, 2.0, 3.0),) and type(p.pushes) is tuple


def test_with_pushes_replaces_only_the_pushes():
    p = Perturbations(pushes=(Push(1.0, 2.0, 3.0),), slope_deg=2.0, com_offset=(0.01, 0.0))
    q = p.with_pushes(Push(4.0, 5.0, 6.0), Push(7.0, 8.0, 9.0, 0.2))
    assert q.pushes == (Push(4.0, 5.0, 6.0), Push(7.0, 8.0, 9.0, 0.2))
    assert q.model_part() == p.model_part() and p.with_pushes().pushes == ()


def test_a_nan_slope_is_refused_as_no_number():
    with pytest.raises(ConfigError) as err:
        Perturbations(slope_deg=math.nan)
    assert (err.value.field, err.value.allowed) == ("slope_deg", "a finite number")
    assert math.isnan(err.value.value)
    assert Perturbations(slope_deg=89.9, pushes=[Push(1.0, 2.0, 3.0)]).pushes == (
        Push(1.0, 2.0, 3.0),
    )


def test_field_texts_are_parsed_and_checked_as_the_field_is():
    assert parse_field("slope_deg", " -2.5 ") == -2.5
    assert parse_field("com_offset", "0.02, -0.01") == (0.02, -0.01)
    assert parse_pair("1,2", "f", "n") == (1.0, 2.0)
    lib = "<library call>"
    for name, text, expected in [
        ("slope_deg", "steep", (lib, "slope_deg", "steep", "a finite number")),
        ("slope_deg", "95", (lib, "slope_deg", 95.0, "-90 < deg < 90")),
        ("mass_scale", "0", (lib, "mass_scale", 0.0, "a finite factor > 0")),
        (
            "com_offset",
            "0.1",
            (lib, "com_offset", "0.1", "two numbers X,Y in m, e.g. 0.02,-0.01"),
        ),
        ("com_offset", "0.1,y", (lib, "com_offset", "y", "two finite numbers X,Y in m")),
        ("com_offset", "0.1,inf", (lib, "com_offset", "inf", "two finite numbers X,Y in m")),
    ]:
        assert _error(parse_field, name, text) == expected, (name, text)
    assert _error(parse_pair, "1,2,3", "--com-offset", "com_offset") == (
        "--com-offset",
        "com_offset",
        "1,2,3",
        "two numbers X,Y in m, e.g. 0.02,-0.01",
    )
    assert _error(parse_pair, "1,nan", "--com-offset", "offset") == (
        "--com-offset",
        "offset",
        "nan",
        "two finite numbers X,Y in m",
    )


# -- the robustness search ---------------------------------------------------------------


def _threshold(limit: float, calls: list[float], lucky_above: float = math.inf):
    """Survives values below ``limit`` (and, non-monotone, above ``lucky_above``)."""

    def evaluate(x: float) -> Evaluation:
        calls.append(x)
        return Evaluation(x, abs(x) < limit or abs(x) > lucky_above)

    return evaluate


def test_bisection_finds_a_monotone_limit_within_the_tolerance():
    calls: list[float] = []
    b = bisect_limit(_threshold(37.3, calls), 0.0, 150.0, 0.5)
    assert b.value < 37.3 <= b.failed
    assert b.failed - b.value <= 0.5
    assert not b.at_bound
    # scan 9.375, 18.75, 37.5 (fails), then halve the 18.75-wide bracket to 0.5: 6 times
    assert calls[:3] == [9.375, 18.75, 37.5]
    assert len(calls) == 3 + math.ceil(math.log2(18.75 / 0.5))


def test_bisection_runs_towards_a_bound_below_safe():
    calls: list[float] = []

    def evaluate(x: float) -> Evaluation:
        calls.append(x)
        return Evaluation(x, x > 0.6)

    b = bisect_limit(evaluate, 1.0, 0.25, 0.02)
    assert b.failed <= 0.6 < b.value <= b.failed + 0.02


def test_bisection_reports_a_survived_bound():
    b = bisect_limit(_threshold(1e9, []), 0.0, 150.0, 2.0)
    assert b.at_bound and b.value == 150.0 and b.failed is None


def test_bisection_is_not_fooled_by_a_lucky_large_value():
    """A bound survived by luck above a failing range: the limit is the first failure."""
    b = bisect_limit(_threshold(40.0, [], lucky_above=140.0), 0.0, 150.0, 1.0)
    assert b.value < 40.0 <= b.failed


def test_push_directions_follow_the_heading():
    psi = 0.3
    fwd = np.array(direction_vector("forward", psi))
    left = np.array(direction_vector("left", psi))
    np.testing.assert_allclose(fwd, [math.cos(psi), math.sin(psi)])
    assert fwd[0] * left[1] - fwd[1] * left[0] == pytest.approx(1.0)  # 90 deg anticlockwise
    np.testing.assert_allclose(direction_vector("backward", psi), -fwd)
    np.testing.assert_allclose(direction_vector("right", psi), -left)


def test_robustness_command_writes_the_report(tmp_path):
    """A coarse search (tolerances as wide as the ranges: one simulation per limit) on
    the shortest walk, with two worker processes."""
    out = tmp_path / "rob"
    code = main(
        [
            "robustness",
            "--steps",
            "3",
            "--jobs",
            "2",
            "--mode",
            "open_loop",
            "--impulse-max",
            "200",
            "--impulse-tol",
            "200",
            "--slope-max",
            "20",
            "--slope-tol",
            "20",
            "--scale-tol",
            "5",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    report = json.loads((out / "robustness.json").read_text())
    assert set(report) == {"open_loop", "stabilised", "capture_bound"}
    assert report["stabilised"] is None  # not asked for
    bounds = report["capture_bound"]
    assert set(bounds) == {"push_impulse_Ns", "push_impulse_no_step_Ns"}
    step, sole = bounds["push_impulse_Ns"], bounds["push_impulse_no_step_Ns"]
    assert set(step) == set(sole) == set(DIRECTIONS)
    assert all(step[d] >= sole[d] > 0.0 for d in DIRECTIONS)  # a step only adds support
    table = (out / "robustness.md").read_text()
    for d in DIRECTIONS:  # every push fell: 0 % of the bounds, the stabilised part not run
        assert f"| {d} | {step[d]:.3g} | {sole[d]:.3g} | 0 (0% / 0%) | n/a |" in table
    assert re.search(r"^\| mass_scale min \| [^|]+ \| not run \|$", table, re.M), table
    part = report["open_loop"]
    assert set(part) == set(PARTS)
    assert set(part["push_impulse_Ns"]) == set(DIRECTIONS)
    assert set(part["push_impulse_double_support_Ns"]) == set(DIRECTIONS)
    assert set(part["slope_deg"]) == {"up", "down"}
    assert set(part["mass_scale"]) == set(part["drive_scale"]) == {"min", "max"}
    # one evaluation each: 200 N s topples the robot, 20 deg too (they fall: 0 survived)
    assert part["push_impulse_Ns"] == dict.fromkeys(DIRECTIONS, 0.0)
    assert part["slope_deg"] == {"up": 0.0, "down": 0.0}
    cases = json.loads((out / "robustness_cases.json").read_text())
    single = cases["searches"]["open_loop"]["push_impulse_Ns"]["forward"]["evaluations"]
    assert [e["value"] for e in single] == [200.0] and not single[0]["survived"]
    assert (out / "robustness.md").read_text().startswith("# Robustness")
    assert (out / "robustness.png").stat().st_size > 0


def test_limits_choose_the_searches():
    """``limits`` keeps the bisections of the chosen families only, in report order."""
    pushes = searches(RobustnessSettings(limits=("push",)))
    assert [(s.part, s.key) for s in pushes] == [
        (part, d)
        for part in ("push_impulse_Ns", "push_impulse_double_support_Ns")
        for d in DIRECTIONS
    ]
    both = searches(RobustnessSettings(limits=("drive", "slope")))
    assert [(s.part, s.key) for s in both] == [
        ("slope_deg", "up"),
        ("slope_deg", "down"),
        ("drive_scale", "min"),
        ("drive_scale", "max"),
    ]
    assert len(searches(RobustnessSettings())) == 2 * 4 + 3 * 2
    for bad in ((), ("pushes",)):
        with pytest.raises(ConfigError, match="limits"):
            RobustnessSettings(limits=bad)


def test_robustness_limits_flag_leaves_the_other_parts_null(tmp_path, capsys):
    """``--limits slope``: only the two slope searches run (one simulation each, the
    tolerance as wide as the range); every other value of the part is null. With
    ``--falls`` each search's first fall is simulated again and written: the same fall
    as the search's evaluation, and in closed loop the stabiliser's log."""
    out = tmp_path / "rob"
    args = "robustness --steps 3 --mode both --limits slope --slope-max 20 --slope-tol 20"
    assert main([*args.split(), "--falls", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    cases = json.loads((out / "robustness_cases.json").read_text())["searches"]
    for mode in ("open_loop", "stabilised"):
        for key in ("up", "down"):
            (evaluation,) = cases[mode]["slope_deg"][key]["evaluations"]
            assert evaluation["value"] == 20.0 and not evaluation["survived"]
            folder = out / "falls" / mode / f"slope_deg-{key}"
            summary = json.loads((folder / "summary.json").read_text())
            assert summary["fell"] is True
            assert evaluation["fall"].startswith(f"fell at t = {summary['fall_time_s']:.2f} s")
            assert f"({summary['fall_cause']}: {summary['fall_detail']})" in evaluation["fall"]
            assert summary["perturbations"]["slope_deg"] == (20.0 if key == "up" else -20.0)
            assert (folder / "series.npz").is_file() and (folder / "foot_loads.png").is_file()
            closed = mode == "stabilised"
            assert (folder / "stabiliser.csv").is_file() == closed
            assert (folder / "stabiliser.png").is_file() == closed
            assert f"wrote {folder} ({key} 20: {evaluation['fall']})" in printed
    part = json.loads((out / "robustness.json").read_text())["open_loop"]
    assert set(part) == set(PARTS)
    assert part["slope_deg"] == {"up": 0.0, "down": 0.0}  # 20 deg topples it both ways
    for key in ("push_impulse_Ns", "push_impulse_double_support_Ns", "mass_scale", "drive_scale"):
        assert set(part[key].values()) == {None}
    report = json.loads((out / "robustness.json").read_text())
    assert report["capture_bound"] is None  # no push searched, no bound
    searched = json.loads((out / "robustness_cases.json").read_text())["searches"]["open_loop"]
    assert set(searched) == {"slope_deg"}
    assert (
        "| mass_scale min | not searched | not searched |" in (out / "robustness.md").read_text()
    )


def test_simulate_flags_become_the_perturbations_in_the_summary(robot):
    """The ``hgait simulate`` flags parse into the perturbations a run records in its
    summary (the run itself: a standing robot, pushed)."""
    args = build_parser().parse_args(
        [
            "simulate",
            "--push",
            "t=0.2,fx=40,fy=-10,duration=0.2",
            "--push",
            "t=0.5,fx=0,fy=5",
            "--slope",
            "1",
            "--mass-scale",
            "1.05",
            "--com-offset",
            "0.01,-0.005",
            "--drive-scale",
            "1.1",
        ]
    )
    p = perturbations_from_args(args)
    assert p == Perturbations(
        pushes=(Push(0.2, 40.0, -10.0, 0.2), Push(0.5, 0.0, 5.0, 0.1)),
        slope_deg=1.0,
        mass_scale=1.05,
        com_offset=(0.01, -0.005),
        drive_scale=1.1,
    )
    sim = Simulator(robot, perturbations=p)
    summary = sim.run(
        standing_trajectory(robot, 0.8), options=SimOptions(perturbations=p)
    ).summary()
    assert json.loads(json.dumps(summary))["perturbations"] == {
        "pushes": [
            {"t": 0.2, "fx": 40.0, "fy": -10.0, "duration": 0.2, "impulse_Ns": [8.0, -2.0]},
            {"t": 0.5, "fx": 0.0, "fy": 5.0, "duration": 0.1, "impulse_Ns": [0.0, 0.5]},
        ],
        "slope_deg": 1.0,
        "mass_scale": 1.05,
        "com_offset": [0.01, -0.005],
        "drive_scale": 1.1,
    }


def test_the_robustness_figure_labels_every_bar_and_marks_a_survived_bound():
    """A hand-made report: every limit 10 (the double-support push to the left at its
    150 N s bound, survived, in both modes). Each bar is labelled with its value, the
    survived bounds with a >= and a hatch drawn in a colour unlike the bar's own, and no
    two labels of a panel overlap (they are written upright in text boxes that the
    renderer measures)."""
    from matplotlib.colors import to_rgba

    from harmonic_gait.viz.sim_plots import robustness_figure

    def part() -> dict[str, dict[str, Bisection]]:
        out = {
            key: {sub: Bisection(10.0, 12.0, ()) for sub in subs} for key, subs in PARTS.items()
        }
        out["push_impulse_double_support_Ns"]["left"] = Bisection(150.0, None, ())
        return out

    report = RobustnessReport(
        parts={"open_loop": part(), "stabilised": part()},
        nominal={m: Evaluation(0.0, True) for m in ("open_loop", "stabilised")},
        missing={},
        settings=RobustnessSettings(),
        times=PushTimes(1.0, 0.5, 0.0, 0.0),
        gait="hand-made",
        robot="none",
        capture_bound={
            "push_impulse_Ns": {"forward": 400.0, "backward": 300.0, "left": 86.0, "right": 12.5},
            "push_impulse_no_step_Ns": {
                "forward": 100.0,
                "backward": 50.0,
                "left": 86.0,
                "right": 10.0,
            },
        },
    )
    table = report.markdown()  # each mode's limit, 10 N s, as a share of each bound
    for d, shares in (
        ("forward", "2% / 10%"),
        ("backward", "3% / 20%"),
        ("left", "12% / 12%"),
        ("right", "80% / 100%"),
    ):
        step = report.capture_bound["push_impulse_Ns"][d]
        sole = report.capture_bound["push_impulse_no_step_Ns"][d]
        row = f"| {d} | {step:.3g} | {sole:.3g} | 10 ({shares}) | 10 ({shares}) |"
        assert row in table
    fig = robustness_figure(report)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    axes = [ax for ax in fig.axes if ax.patches]
    assert len(axes) == len(PARTS)
    for ax, (key, subs) in zip(axes, PARTS.items(), strict=True):
        labels = [t for t in ax.texts if t.get_text()]
        assert len(labels) == 2 * len(subs)  # a label per bar, two modes
        boxes = [t.get_window_extent(renderer) for t in labels]
        for i, a in enumerate(boxes):
            assert not any(a.overlaps(b) for b in boxes[i + 1 :]), key
        texts = sorted(t.get_text() for t in labels)
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        if key == "push_impulse_Ns":  # the capture bound under each direction
            assert ticks == [
                "forward\n≤ 400\n(100)",
                "backward\n≤ 300\n(50)",
                "left\n≤ 86\n(86)",
                "right\n≤ 12.5\n(10)",
            ]
            assert ax.get_xlabel() == "≤ capture bound, one step (no step)"
            tick_boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels()]
            for i, a in enumerate(tick_boxes):  # the bounds under the bars never overprint
                assert not any(a.overlaps(b) for b in tick_boxes[i + 1 :])
        else:
            assert ticks == list(subs)
        if key == "push_impulse_double_support_Ns":
            assert texts.count("≥150") == 2 and texts.count("10") == 6
            hatched = [p for p in ax.patches if p.get_hatch()]
            assert len(hatched) == 2
            for p in hatched:
                assert to_rgba(p.get_edgecolor()) != to_rgba(p.get_facecolor())
        else:
            assert set(texts) == {"10"}
            assert not any(p.get_hatch() for p in ax.patches)
