"""The stabiliser and the closed-loop simulation (docs/method.md §16).

Expected values come from the control law written out in the test (the docstring of
:mod:`harmonic_gait.control.stabiliser`) and from the robot model's own joint axes, read
here with MuJoCo; the open loop is compared with the rollout path bit for bit.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import harmonic_gait
from harmonic_gait.control.sensors import TYPICAL_NOISE, SensorModel, SensorNoise, SensorReading
from harmonic_gait.control.stabiliser import (
    PlanTick,
    Stabiliser,
    StabiliserConfig,
    _axis_map,
    stabiliser_config,
)
from harmonic_gait.control.telemetry import StabiliserRecorder
from harmonic_gait.exceptions import ConfigError, RobotModelError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.pose import SIDES
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.sim.perturbations import Perturbations, Push, base_wrench
from harmonic_gait.sim.simulation import (
    NO_CORRECTION,
    ControlPlan,
    SimOptions,
    Simulator,
    simulate_walk,
    simulation_config,
    stabilised_options,
    standing_trajectory,
)
from robot_files import lab_robot_text


@pytest.fixture(scope="module")
def sim():
    """The laboratory biped's scene (its robot is ``sim.robot``)."""
    return Simulator(load_robot())


@pytest.fixture(scope="module")
def robot(sim):
    return sim.robot


@pytest.fixture(scope="module")
def short_walk(robot):
    """The paper's start and stop modules (no steady step): frames and IK."""
    walk = plan_walk(load_preset("paper"), 0)
    frames = walk.frames()
    return walk, frames, WholeBodyIK(robot).solve_frames(frames, walk.gait.gait.k_h)


def _axis(robot, joint: str, frame: str) -> np.ndarray:
    """Joint axis in the frame of ``frame`` ('sole' of its leg, or 'base'), nominal pose."""
    d = robot.make_data()
    jid = robot.model.joint(joint).id
    side = joint.split("_")[0]
    if frame == "sole":
        rot = d.site_xmat[robot.legs[side].sole_site_id].reshape(3, 3)
    else:
        rot = d.xmat[robot.base_body_id].reshape(3, 3)
    return rot.T @ d.xaxis[jid]


def _loaded_reading(robot, fz: float) -> SensorReading:
    r = SensorReading.empty(len(robot.joint_names))
    r.foot_force[:, 2] = fz
    return r


# -- the law, against hand-made readings ------------------------------------------------


def test_cop_ahead_of_plan_turns_the_ankle_by_the_admittance_law(robot):
    """CoP 5 cm ahead of the planned sole centre: one tick integrates
    theta_y = dt (M_y - M_y^des) / D_pitch on the left foot only; the ankle pitch joint
    gets theta_y / (its axis' y component in the sole frame)."""
    cfg = StabiliserConfig(dcm_gain=0.0)
    stab = Stabiliser(robot, cfg)
    fz, cop_x = 1000.0, 0.05
    reading = _loaded_reading(robot, fz)
    reading.foot_torque[0, 1] = -fz * cop_x  # CoP_x = -M_y / F_z
    plan = PlanTick.empty(len(robot.joint_names))
    out = stab.update(reading, plan).copy()
    dt = 1.0 / cfg.rate
    theta_y = dt * (-fz * cop_x - 0.0) / cfg.ankle_damping[1]
    pitch = robot.joint_names.index("left_ankle_pitch")
    axis = _axis(robot, "left_ankle_pitch", "sole")
    assert abs(axis[1]) > 0.99  # the laboratory biped's ankle pitch axis is the sole's y
    assert out[pitch] == pytest.approx(theta_y / axis[1], rel=1e-9)
    assert out[pitch] < 0  # toe up against the shank: the drive presses the toe less
    others = np.delete(np.arange(len(out)), pitch)
    assert np.all(out[others] == 0.0)


def test_reset_forgets_the_walk_and_the_next_ticks_are_a_new_stabilisers(robot):
    """After ticks that integrate every state (both ankles, the attitude and swing
    biases, the swing foot's rise and foothold shift), ``reset`` makes the stabiliser
    tick as a new one does, bit for bit (on a walk whose other foot swings, so that what
    the first walk left would leak instead of being recomputed)."""
    n = len(robot.joint_names)

    def ticks(stab: Stabiliser, k: int, swing: int) -> list[np.ndarray]:
        reading = _loaded_reading(robot, 900.0)
        reading.foot_force[swing, 2] = 0.0  # the swing foot, unloaded
        reading.foot_torque[1 - swing, :2] = (40.0, -60.0)
        plan = PlanTick.empty(n)
        plan.contact[swing] = False
        plan.swing_offset[:] = (0.1, 0.3 if swing == 0 else -0.3, 0.03)
        out = []
        for i in range(k):
            a = 0.01 + 0.002 * i + (0.08 if i >= 20 else 0.0)  # a lean, then a push
            side = 1.0 if swing == 1 else -1.0  # toward the swing foot, and forward
            reading.imu_quaternion[:] = (
                math.cos(a / 2),
                side * 0.6 * math.sin(a / 2),
                0.8 * math.sin(a / 2),
                0.0,
            )
            reading.imu_angular_velocity[:] = (0.02, -0.03, 0.0)
            out.append(stab.update(reading, plan).copy())
        return out

    used = Stabiliser(robot)
    assert np.abs(ticks(used, 40, swing=1)[-1]).max() > 0.0
    for state in (used.ankle_rotation, used.attitude_bias, used.swing_bias):
        assert np.abs(state).max() > 0.0
    assert np.abs(used.swing_lift[1]) > 0.0 and np.abs(used.step_shift[1]).max() > 0.0
    used.reset()
    fresh = Stabiliser(robot)  # and its state is a new one's before the first tick
    for name in (
        "correction", "ankle_rotation", "cop_shift", "attitude_bias", "swing_lift",
        "step_shift", "swing_bias", "dcm_estimate", "desired_cop",
    ):  # fmt: skip
        np.testing.assert_array_equal(getattr(used, name), getattr(fresh, name), err_msg=name)
    for a, b in zip(ticks(used, 40, swing=0), ticks(Stabiliser(robot), 40, swing=0), strict=True):
        np.testing.assert_array_equal(a, b)


def test_sensor_model_reset_starts_the_latency_again():
    model = SensorModel(12, latency=2)
    r = SensorReading.empty(12)

    def times(start: float) -> list[float]:
        out = []
        for k in range(4):
            r.t = start + k
            out.append(model.apply(r).t)
        return out

    assert times(3.0) == [3.0, 3.0, 3.0, 4.0]
    model.reset()
    assert times(10.0) == [10.0, 10.0, 10.0, 11.0]  # not 2.0, 3.0 from before the reset


def test_roll_moment_and_leak_of_a_second_tick(robot):
    """Two ticks of the roll admittance toward a weighted planned CoP: theta_1 = dt e / D,
    theta_2 = theta_1 + dt (e / D - theta_1 / T), e = M_x - F_z w p_y^plan."""
    cfg = StabiliserConfig(
        dcm_gain=0.0, ankle_damping=(800.0, 1000.0), ankle_leak=0.05, planned_cop_weight=0.25
    )
    stab = Stabiliser(robot, cfg)
    fz, cop_y = 1500.0, -0.02
    reading = _loaded_reading(robot, fz)
    reading.foot_torque[1, 0] = fz * cop_y  # CoP_y = M_x / F_z (right foot)
    plan = PlanTick.empty(len(robot.joint_names))
    plan.cop[1] = (0.0, 0.01)  # planned 1 cm to the left of the sole centre
    dt = 1.0 / cfg.rate
    e = fz * cop_y - fz * (0.25 * 0.01)  # desired: the planned CoP times its weight
    th1 = dt * e / 800.0
    th2 = th1 + dt * (e / 800.0 - th1 / 0.05)
    stab.update(reading, plan)
    out = stab.update(reading, plan)
    roll = robot.joint_names.index("right_ankle_roll")
    axis = _axis(robot, "right_ankle_roll", "sole")
    assert out[roll] == pytest.approx(th2 / axis[0], rel=1e-9)


def test_pitched_imu_shifts_the_desired_cop_by_the_dcm_law(robot):
    """Base pitched forward by delta about its y axis and rotating at w: the desired CoP
    moves forward by k h (delta + w / omega0), omega0 = sqrt(g / h)."""
    cfg = StabiliserConfig(dcm_gain=2.0, attitude_bias_time=0.0, attitude_gain=0.0)
    stab = Stabiliser(robot, cfg)
    delta, w = 0.004, 0.01
    reading = _loaded_reading(robot, 0.0)  # feet unloaded: only the shift is computed
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, math.sin(delta / 2), 0.0)
    reading.imu_angular_velocity[1] = w
    h = robot.com_height
    g = float(np.linalg.norm(robot.model.opt.gravity))
    stab.update(reading, PlanTick.empty(len(robot.joint_names)))
    r_y = 2.0 * math.sin(delta / 2)  # the law's small rotation: 2 vec(q_err)
    assert stab.cop_shift[0] == pytest.approx(2.0 * h * (r_y + w / math.sqrt(g / h)), rel=1e-9)
    assert stab.cop_shift[1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(stab.correction == 0.0)  # no foot loaded, no attitude gain
    # a CoM height set in the table replaces the robot's, in the lever and in omega0
    high = Stabiliser(robot, cfg.model_copy(update={"com_height": 0.9}))
    high.update(reading, PlanTick.empty(len(robot.joint_names)))
    assert high.cop_shift[0] == pytest.approx(2.0 * 0.9 * (r_y + w / math.sqrt(g / 0.9)), rel=1e-9)


def test_the_logged_dcm_error_and_desired_cops_are_the_laws(robot):
    """The attributes the log reads (docs/method.md §16.10): the DCM error before the
    gain and limit, h (r_y + w_y / omega0, -(r_x + w_x / omega0)), and each foot's
    desired CoP, clip(w_p p^plan + clip(k dxi)) on the foot loaded and planned down,
    NaN on the other (planned in the air) and on an unloaded one."""
    cfg = StabiliserConfig(
        dcm_gain=4.0, attitude_bias_time=0.0, planned_cop_weight=0.5, cop_shift_limit=(0.1, 0.02)
    )
    stab = Stabiliser(robot, cfg)
    a, b, wx, wy = 0.01, -0.006, 0.02, -0.03  # roll, pitch [rad] and their rates
    reading = _loaded_reading(robot, 0.0)
    reading.foot_force[0, 2] = 800.0  # the left foot loaded, the right not
    rot = Rotation.from_rotvec([a, b, 0.0]).as_quat()  # (x, y, z, w)
    reading.imu_quaternion[:] = (rot[3], rot[0], rot[1], rot[2])
    reading.imu_angular_velocity[:2] = (wx, wy)
    plan = PlanTick.empty(len(robot.joint_names))
    plan.cop[0] = (0.03, -0.01)
    stab.update(reading, plan)
    h = robot.com_height
    omega = math.sqrt(float(np.linalg.norm(robot.model.opt.gravity)) / h)
    # the law's small rotation is 2 vec(q_err): 2 sin(|r|/2) r/|r| for the rotation r
    norm = math.hypot(a, b)
    rx, ry = (2.0 * math.sin(norm / 2) / norm) * np.array([a, b])
    expected = (h * (ry + wy / omega), -h * (rx + wx / omega))
    assert stab.dcm_estimate == pytest.approx(expected, rel=1e-12)
    shift = np.clip(4.0 * np.array(expected), [-0.1, -0.02], [0.1, 0.02])
    assert abs(4.0 * expected[1]) > 0.02  # the y shift is at its limit
    want = np.clip(0.5 * np.array([0.03, -0.01]) + shift, -np.array(cfg.cop_limit), cfg.cop_limit)
    assert stab.desired_cop[0] == pytest.approx(tuple(want), rel=1e-12)
    assert all(math.isnan(v) for v in stab.desired_cop[1])
    plan.contact[0] = False  # planned in the air, though loaded: the admittance is off
    stab.update(reading, plan)
    assert all(math.isnan(v) for foot in stab.desired_cop for v in foot)
    stab.reset()
    assert stab.dcm_estimate == (0.0, 0.0)
    assert all(math.isnan(v) for foot in stab.desired_cop for v in foot)


def test_attitude_bias_starts_at_the_first_error_and_follows_slowly(robot):
    """A lean the robot starts with (a slope) moves no CoP; a pitch of delta on top of it,
    one tick later, shifts it by k h (r_1 - b_1), with the bias
    b_1 = b_0 + (dt / T_b) (r_1 - b_0)."""
    cfg = StabiliserConfig(dcm_gain=2.0, attitude_bias_time=2.0)
    stab = Stabiliser(robot, cfg)
    lean, delta = 0.05, 0.003
    reading = _loaded_reading(robot, 0.0)
    plan = PlanTick.empty(len(robot.joint_names))
    reading.imu_quaternion[:] = (math.cos(lean / 2), 0.0, math.sin(lean / 2), 0.0)
    stab.update(reading, plan)
    assert stab.cop_shift[0] == pytest.approx(0.0, abs=1e-15)
    reading.imu_quaternion[:] = (
        math.cos((lean + delta) / 2),
        0.0,
        math.sin((lean + delta) / 2),
        0.0,
    )
    stab.update(reading, plan)
    r0, r1 = 2.0 * math.sin(lean / 2), 2.0 * math.sin((lean + delta) / 2)
    b1 = r0 + (1.0 / cfg.rate / 2.0) * (r1 - r0)
    assert stab.cop_shift[0] == pytest.approx(2.0 * robot.com_height * (r1 - b1), rel=1e-9)


def test_ankle_lean_leaks_a_loaded_foot_toward_the_attitude_bias(robot):
    """A robot leaning by delta from the first reading on (a slope): no CoP shift and no
    moment error, so the pitch admittance only leaks, toward lambda b instead of the plan:
    theta_1 = (dt / T) lambda b with b = r (the bias starts at the first error)."""
    lam, leak, delta = 1.5, 0.4, 0.04
    cfg = StabiliserConfig(attitude_bias_time=5.0, ankle_lean=lam, ankle_leak=leak)
    stab = Stabiliser(robot, cfg)
    reading = _loaded_reading(robot, 1200.0)  # both feet loaded, their CoP at the centre
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, math.sin(delta / 2), 0.0)
    plan = PlanTick.empty(len(robot.joint_names))  # planned CoP at the sole centres
    out = stab.update(reading, plan)
    assert stab.cop_shift[0] == pytest.approx(0.0, abs=1e-15)
    r_y = 2.0 * math.sin(delta / 2)
    theta = (1.0 / cfg.rate) / leak * lam * r_y
    assert stab.ankle_rotation[:, 1] == pytest.approx([theta, theta], rel=1e-12)
    assert stab.ankle_rotation[:, 0] == pytest.approx([0.0, 0.0], abs=1e-15)
    pitch = robot.joint_names.index("left_ankle_pitch")
    assert out[pitch] == pytest.approx(theta / _axis(robot, "left_ankle_pitch", "sole")[1])
    # without the lean the same tick leaves the feet on the plan
    plain = Stabiliser(
        robot, StabiliserConfig(attitude_bias_time=5.0, ankle_lean=0.0, ankle_leak=leak)
    )
    plain.update(reading, plan)
    assert np.all(plain.ankle_rotation == 0.0)


def test_attitude_error_turns_both_hips(robot):
    """Body rolled by delta about x: both hip roll joints turn by K_r r_x / axis_x, so
    that the body turns back against the thighs."""
    cfg = StabiliserConfig(dcm_gain=0.0, attitude_gain=0.5, attitude_rate_gain=0.0)
    stab = Stabiliser(robot, cfg)
    delta = -0.01
    reading = _loaded_reading(robot, 0.0)
    reading.imu_quaternion[:] = (math.cos(delta / 2), math.sin(delta / 2), 0.0, 0.0)
    out = stab.update(reading, PlanTick.empty(len(robot.joint_names)))
    for side in ("left", "right"):
        j = f"{side}_hip_roll"
        axis = _axis(robot, j, "base")
        r_x = 2.0 * math.sin(delta / 2)  # the law's small rotation: 2 vec(q_err)
        assert out[robot.joint_names.index(j)] == pytest.approx(0.5 * r_x / axis[0], rel=1e-9)
        assert out[robot.joint_names.index(f"{side}_hip_pitch")] == pytest.approx(0.0, abs=1e-12)


@pytest.fixture(scope="module")
def tilted_robot(tmp_path_factory):
    """A small synthetic biped (``hgait robot init`` of a hand-written URDF) whose ankle
    and hip roll and pitch axes are turned 20 deg about z: its ankle and hip maps are not
    diagonal."""
    from harmonic_gait.robot.robotinit import init_robot
    from test_robotinit import biped_urdf, write_urdf

    folder = tmp_path_factory.mktemp("tilted")
    a = math.radians(20.0)
    c, s = math.cos(a), math.sin(a)
    urdf = write_urdf(
        folder,
        biped_urdf(
            ankle_roll_axis=f"{c} {s} 0",
            ankle_pitch_axis=f"{-s} {c} 0",
            hip_axes={"roll": f"{c} {s} 0", "pitch": f"{-s} {c} 0"},
        ),
    )
    return init_robot(urdf, folder / "robot.toml")[1]


@pytest.mark.parametrize(
    "plan_euler",
    [(0.03, -0.02, 0.7), (2.5, 0.0, 0.0), (0.0, 2.5, 0.0), (0.0, 0.0, 2.5)],
    ids=["small", "turned-x", "turned-y", "turned-z"],
)
@pytest.mark.parametrize("which", ["lab_biped", "tilted"])
def test_two_general_ticks_follow_the_law_computed_independently(request, plan_euler, which):
    """Plan and IMU turned about every axis, a planned body rate, both feet loaded with
    moments about both axes and planned CoPs off centre, the bias, the lean and the hip
    terms on: two ticks against the law of docs/method.md §16.2 written out here, with
    the attitude error from SciPy's rotations and the joint angles from the joints' own
    axes (MuJoCo, nominal pose), not from the stabiliser's maps."""
    from scipy.spatial.transform import Rotation

    robot = request.getfixturevalue("robot" if which == "lab_biped" else "tilted_robot")
    cfg = StabiliserConfig(
        dcm_gain=1.7,
        attitude_bias_time=0.8,
        ankle_lean=1.5,
        ankle_damping=(700.0, 900.0),
        ankle_leak=0.3,
        planned_cop_weight=0.4,
        attitude_gain=0.6,
        attitude_rate_gain=0.07,
        cop_shift_limit=(0.5, 0.5),
        swing_clearance=0.0,
        step_gain=0.0,
        land_gain=0.0,
    )
    stab = Stabiliser(robot, cfg)
    n, dt, h = len(robot.joint_names), 1.0 / cfg.rate, robot.com_height
    omega0 = math.sqrt(float(np.linalg.norm(robot.model.opt.gravity)) / h)
    plan = PlanTick.empty(n)
    plan_rot = Rotation.from_euler("xyz", plan_euler)  # large: every quaternion term counts
    plan.base_quaternion[:] = plan_rot.as_quat(scalar_first=True)
    plan.base_angular_velocity[:] = (0.01, -0.02, 0.05)
    plan.cop[:] = ((0.02, -0.01), (-0.015, 0.025))
    reading = _loaded_reading(robot, 0.0)
    reading.foot_force[:, 2] = (1100.0, 800.0)
    reading.foot_torque[:, :2] = ((30.0, -45.0), (-20.0, 25.0))
    reading.imu_angular_velocity[:] = (0.04, 0.03, -0.1)
    errors = (
        Rotation.from_rotvec([0.01, -0.02, 0.03]),
        Rotation.from_rotvec([0.025, 0.01, -0.02]),
    )

    def solve(joints: tuple[str, str], frame: str, target: np.ndarray) -> np.ndarray:
        axes = np.array([_axis(robot, j, frame)[:2] for j in joints]).T
        return np.linalg.solve(axes, target)

    theta = np.zeros((2, 2))
    bias = None
    for k, err in enumerate(errors):
        imu = plan_rot * err
        sign = -1.0 if k == 1 else 1.0  # the second as -q: the same attitude
        reading.imu_quaternion[:] = sign * imu.as_quat(scalar_first=True)
        out = stab.update(reading, plan)
        qe = (plan_rot.inv() * imu).as_quat(scalar_first=True)
        r = 2.0 * np.sign(qe[0]) * qe[1:3]
        rate = (reading.imu_angular_velocity - plan.base_angular_velocity)[:2]
        bias = r.copy() if bias is None else bias + dt / cfg.attitude_bias_time * (r - bias)
        e = r - bias
        shift = cfg.dcm_gain * h * np.array([e[1] + rate[1] / omega0, -(e[0] + rate[0] / omega0)])
        np.testing.assert_allclose(stab.cop_shift, shift, rtol=1e-9, atol=1e-15)
        for f, side in enumerate(SIDES):
            fz = reading.foot_force[f, 2]
            des = cfg.planned_cop_weight * plan.cop[f] + shift
            e_roll = reading.foot_torque[f, 0] - fz * des[1]
            e_pitch = reading.foot_torque[f, 1] + fz * des[0]
            lean = cfg.ankle_lean * bias
            theta[f, 0] += dt * (
                e_roll / cfg.ankle_damping[0] - (theta[f, 0] - lean[0]) / cfg.ankle_leak
            )
            theta[f, 1] += dt * (
                e_pitch / cfg.ankle_damping[1] - (theta[f, 1] - lean[1]) / cfg.ankle_leak
            )
            ankle = (f"{side}_ankle_roll", f"{side}_ankle_pitch")
            q = solve(ankle, "sole", theta[f])
            for j, qj in zip(ankle, q, strict=True):
                assert out[robot.joint_names.index(j)] == pytest.approx(qj, rel=1e-9, abs=1e-15)
            hip = (f"{side}_hip_roll", f"{side}_hip_pitch")
            body = cfg.attitude_gain * r + cfg.attitude_rate_gain * rate
            q = np.clip(solve(hip, "base", body), -cfg.hip_limit, cfg.hip_limit)
            for j, qj in zip(hip, q, strict=True):
                assert out[robot.joint_names.index(j)] == pytest.approx(qj, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(stab.ankle_rotation, theta, rtol=1e-9, atol=1e-15)
    assert np.abs(stab.cop_shift).min() > 1e-4  # every term was exercised


def test_a_foot_at_the_contact_force_is_not_loaded(robot):
    """The admittance acts above ``contact_force``, not at it."""
    cfg = StabiliserConfig(dcm_gain=0.0, attitude_bias_time=0.0)
    stab = Stabiliser(robot, cfg)
    reading = _loaded_reading(robot, cfg.contact_force)
    reading.foot_torque[:, 1] = 50.0
    stab.update(reading, PlanTick.empty(len(robot.joint_names)))
    assert np.all(stab.ankle_rotation == 0.0)
    reading.foot_force[:, 2] = np.nextafter(cfg.contact_force, np.inf)
    stab.update(reading, PlanTick.empty(len(robot.joint_names)))
    assert np.all(stab.ankle_rotation[:, 1] != 0.0)


@pytest.mark.parametrize("term", ["swing_clearance", "step_gain", "land_gain"])
def test_each_swing_foot_term_alone_acts(robot, term):
    """Any one of the three swing-foot gains, however small, turns the swing-foot part
    on: a push-sized tilt toward the swinging left foot (and forward) changes its leg."""
    off = {"swing_clearance": 0.0, "step_gain": 0.0, "land_gain": 0.0}
    outs = []
    for table in (off, {**off, term: 0.5}):
        cfg = StabiliserConfig(dcm_gain=0.0, attitude_bias_time=0.0, swing_bias_time=0.0, **table)
        stab = Stabiliser(robot, cfg)
        reading = _loaded_reading(robot, 0.0)
        reading.foot_force[1, 2] = 1500.0
        plan = _swinging_left(robot, (0.1, 0.3), height=0.03)
        a = 0.1
        reading.imu_quaternion[:] = (
            math.cos(a / 2),
            -0.6 * math.sin(a / 2),
            0.8 * math.sin(a / 2),
            0,
        )
        stab.update(reading, plan)
        outs.append(stab.update(reading, plan).copy())
    assert not np.array_equal(outs[0], outs[1])


def test_the_swing_bias_starts_at_the_first_error(robot):
    """A robot tilted from its first reading on (toward its swinging left foot and
    forward, a slope): with the swing bias the swing-foot terms see no error on the first
    tick; without it the same tilt lifts the foot, and the bias takes the tilt's roll and
    pitch alike (each alone lifts the foot)."""
    for roll, pitch in ((-0.06, 0.0), (0.0, 0.06)):
        rot = (roll, pitch)
        lifted = {}
        for bias_time in (0.0, 1.0):
            cfg = StabiliserConfig(dcm_gain=0.0, attitude_bias_time=0.0, swing_bias_time=bias_time)
            stab = Stabiliser(robot, cfg)
            reading = _loaded_reading(robot, 0.0)
            reading.foot_force[1, 2] = 1500.0
            a = math.hypot(*rot)
            reading.imu_quaternion[:] = (
                math.cos(a / 2),
                math.sin(a / 2) * rot[0] / a,
                math.sin(a / 2) * rot[1] / a,
                0.0,
            )
            stab.update(reading, _swinging_left(robot, (0.1, 0.3), height=0.03))
            lifted[bias_time] = (float(stab.swing_lift[0]), stab.step_shift[0].tolist())
        assert lifted[1.0] == (0.0, [0.0, 0.0]), rot
        assert lifted[0.0][0] != 0.0, rot


def test_a_lifted_foot_planned_back_on_the_ground_lets_its_rise_leak(robot):
    """The swing foot raised by the clearance term, then planned on the ground (its
    touch-down): per tick its rise shrinks by (1 - dt / T_swing), the other leg's stays 0."""
    cfg = StabiliserConfig(dcm_gain=0.0, attitude_bias_time=0.0, swing_bias_time=0.0)
    stab = Stabiliser(robot, cfg)
    reading = _loaded_reading(robot, 0.0)
    reading.foot_force[1, 2] = 1500.0
    a = 0.06  # rolled toward the swinging left foot
    reading.imu_quaternion[:] = (math.cos(a / 2), -math.sin(a / 2), 0.0, 0.0)
    stab.update(reading, _swinging_left(robot, (0.1, 0.3), height=0.03))
    rise = float(stab.swing_lift[0])
    assert rise > 0.0
    landed = PlanTick.empty(len(robot.joint_names))  # both feet planned on the ground
    dt = 1.0 / cfg.rate
    for k in range(1, 4):
        stab.update(reading, landed)
        assert stab.swing_lift[0] == pytest.approx(rise * (1.0 - dt / cfg.swing_leak) ** k)
        assert stab.swing_lift[1] == 0.0


def test_unloaded_foot_returns_to_the_plan_and_limits_hold(robot):
    """A foot leaving the ground decays by (1 - dt / T_swing) per tick; the ankle
    correction never exceeds ankle_limit."""
    cfg = StabiliserConfig(dcm_gain=0.0, ankle_damping=(1.0, 1.0), ankle_limit=0.02)
    stab = Stabiliser(robot, cfg)
    reading = _loaded_reading(robot, 1000.0)
    reading.foot_torque[0, :2] = (-300.0, 300.0)
    plan = PlanTick.empty(len(robot.joint_names))
    for _ in range(5):
        stab.update(reading, plan)
    np.testing.assert_allclose(stab.ankle_rotation[0], (-0.02, 0.02))  # saturated
    reading.foot_force[0, 2] = 0.0
    stab.update(reading, plan)
    dt = 1.0 / cfg.rate
    decayed = 0.02 * (1.0 - dt / cfg.swing_leak)
    np.testing.assert_allclose(stab.ankle_rotation[0], (-decayed, decayed), rtol=1e-12)


def _sole_in_base(robot, side: str, correction: np.ndarray) -> tuple[np.ndarray, float]:
    """Forward kinematics (the robot's MuJoCo model) of the nominal pose plus
    ``correction``: the sole centre of ``side`` in the base frame, and the sole's pitch
    against the base."""
    q = robot.nominal_qpos.copy()
    q[robot.qpos_adr] += correction
    kin = robot.forward(q)
    base = kin.base_rotation
    p = base.T @ (kin.sole_position(side) - kin.base_position)
    r = base.T @ kin.sole_rotation(side)
    return p, math.atan2(r[0, 2], r[2, 2])


def _swinging_left(robot, offset: tuple[float, float], height: float = 0.0) -> PlanTick:
    """A plan tick of single support on the right foot, the left sole at ``offset``
    from the right one and ``height`` above it; its joints those of the nominal pose
    (the pose :func:`_sole_in_base` corrects)."""
    plan = PlanTick.empty(len(robot.joint_names))
    plan.joints[:] = robot.joints_of(robot.nominal_qpos)
    plan.base_quaternion[:] = robot.nominal_qpos[robot.base_qpos_adr + 3 : robot.base_qpos_adr + 7]
    plan.contact[:] = (False, True)
    plan.swing_offset[:] = (*offset, height)
    return plan


def _swing_term_only(**keys):
    """A table with the loaded-foot and body terms off and the raw attitude error (no
    slow parts): the swing-foot term under test acts alone (``keys`` turn the others
    off or set it)."""
    base = dict(
        dcm_gain=0.0,
        attitude_gain=0.0,
        swing_bias_time=0.0,
        attitude_bias_time=0.0,
        com_height=1.2,
    )
    return StabiliserConfig(**{**base, **keys})


@pytest.mark.parametrize("exact", [True, False])
def test_swing_clearance_lifts_the_swing_sole_by_the_height_the_tilt_lowered_it(robot, exact):
    """Body pitched forward by 0.02 rad and rolled by -0.01 rad (its left side down) over
    the right foot, the left sole 0.4 m ahead and 0.35 m to the left: turned about the
    support foot, the swing sole falls by r_y d_x - r_x d_y = 11.5 mm; the law raises it
    by k_c (11.5 mm - deadband). Forward kinematics of the corrected nominal pose (a
    second method) puts the sole that much higher, its forward position and pitch kept;
    the support leg is not touched; tilted the other way (the sole rises by itself)
    nothing moves. The same by the closed form and by the nominal-pose maps."""
    cfg = _swing_term_only(step_gain=0.0, com_height=None, exact_swing=exact)
    stab = Stabiliser(robot, cfg)
    rotation = np.array([-0.01, 0.02, 0.0])  # rotation vector, base frame
    angle = float(np.linalg.norm(rotation))
    quaternion = np.r_[math.cos(angle / 2), math.sin(angle / 2) * rotation / angle]
    reading = _loaded_reading(robot, 0.0)
    reading.foot_force[1, 2] = 2000.0
    reading.imu_quaternion[:] = quaternion
    out = stab.update(reading, _swinging_left(robot, (0.4, 0.35))).copy()
    r_x, r_y = 2.0 * quaternion[1:3]  # the law's small rotation: 2 vec(q_err)
    rise = cfg.swing_clearance * (r_y * 0.4 - r_x * 0.35 - cfg.clearance_deadband)
    assert stab.swing_lift[0] == pytest.approx(rise, rel=1e-12)
    assert rise > 0.01
    n_leg = len(robot.legs["left"].joints)
    assert np.all(out[n_leg:] == 0.0)  # the support leg keeps its plan
    p0, pitch0 = _sole_in_base(robot, "left", np.zeros_like(out))
    p1, pitch1 = _sole_in_base(robot, "left", out)
    assert p1[2] - p0[2] == pytest.approx(rise, rel=0.05)  # the map is linear at the nominal pose
    assert abs(p1[0] - p0[0]) < 0.05 * rise
    assert abs(pitch1 - pitch0) < 1e-3
    reading.imu_quaternion[:] = np.r_[quaternion[0], -quaternion[1:]]
    assert np.all(stab.update(reading, _swinging_left(robot, (0.4, 0.35))) == 0.0)


@pytest.mark.parametrize("exact", [True, False])
def test_the_swing_sole_moves_add_to_the_hip_attitude_correction(robot, exact):
    """Pitched and rolled over the right foot with the body attitude term on: the swing
    leg's correction is the clearance rise's (attitude term off) plus the attitude
    term's (clearance off), joint by joint; by the closed form and by the maps."""
    rotation = np.array([-0.01, 0.03, 0.0])
    angle = float(np.linalg.norm(rotation))
    reading = _loaded_reading(robot, 0.0)
    reading.foot_force[1, 2] = 2000.0
    reading.imu_quaternion[:] = np.r_[math.cos(angle / 2), math.sin(angle / 2) * rotation / angle]

    def correction(attitude_gain: float, swing_clearance: float) -> np.ndarray:
        cfg = _swing_term_only(
            step_gain=0.0,
            land_gain=0.0,
            attitude_gain=attitude_gain,
            swing_clearance=swing_clearance,
            exact_swing=exact,
        )
        return Stabiliser(robot, cfg).update(reading, _swinging_left(robot, (0.4, 0.35))).copy()

    both, rise, attitude = correction(0.5, 2.0), correction(0.0, 2.0), correction(0.5, 0.0)
    hip = robot.legs["left"]
    assert np.abs(rise[: len(hip.joints)]).max() > 0.005
    assert np.abs(attitude[: len(hip.joints)]).max() > 0.005
    np.testing.assert_allclose(both, rise + attitude, rtol=0.0, atol=1e-12)


def test_the_swing_terms_leave_out_the_slow_part_of_the_attitude_error(robot):
    """With swing_bias_time T_c the swing terms see r - b_c, b_c starting at the first
    reading's error and following with dt / T_c per tick: level at the first tick, then
    pitched by delta, the second tick sees delta (1 - dt / T_c); held for long, the error
    fades from the swing terms (a slope, not a push)."""
    cfg = StabiliserConfig(dcm_gain=0.0, attitude_gain=0.0, step_gain=0.0, swing_bias_time=0.5)
    stab = Stabiliser(robot, cfg)
    reading = _loaded_reading(robot, 0.0)
    plan = _swinging_left(robot, (0.3, 0.35))
    stab.update(reading, plan)
    delta = 0.04
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, math.sin(delta / 2), 0.0)
    stab.update(reading, plan)
    r_y, a = 2.0 * math.sin(delta / 2), (1.0 / cfg.rate) / cfg.swing_bias_time
    rise = cfg.swing_clearance * (r_y * (1.0 - a) * 0.3 - cfg.clearance_deadband)
    assert stab.swing_lift[0] == pytest.approx(rise, rel=1e-12)
    for _ in range(int(5 * cfg.swing_bias_time * cfg.rate)):
        stab.update(reading, plan)
    assert stab.swing_lift[0] == 0.0  # 5 T_c later the error is inside the deadband
    np.testing.assert_array_equal(stab.correction, 0.0)  # and the leg is back on its plan


@pytest.mark.parametrize("exact", [True, False])
def test_stepping_moves_a_swing_foot_forward_by_the_dcm_error_and_holds_it(robot, exact):
    """Body pitched forward by 0.1 rad: the DCM error h r_y is 0.12 m, 0.07 m beyond the
    deadband, so the left foot's foothold moves toward k_s 0.07 m ahead at step_rate;
    after 10 ticks it is 10 dt step_rate ahead, which forward kinematics of the corrected
    pose confirms (the leg turned about its hip, the sole kept level). Loaded, the foot
    keeps its shift; pitched backward, a swing foot never steps back. The same by the
    closed form and by the nominal-pose maps."""
    cfg = _swing_term_only(swing_clearance=0.0, exact_swing=exact)
    stab = Stabiliser(robot, cfg)
    delta = 0.1
    reading = _loaded_reading(robot, 0.0)
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, math.sin(delta / 2), 0.0)
    plan = _swinging_left(robot, (0.0, 0.35))
    for _ in range(10):
        out = stab.update(reading, plan).copy()
    dt = 1.0 / cfg.rate
    shift = 10 * dt * cfg.step_rate
    xi = 1.2 * 2.0 * math.sin(delta / 2)
    assert cfg.step_gain * (xi - cfg.step_deadband[0]) > shift  # still on its way
    np.testing.assert_allclose(stab.step_shift[0], [shift, 0.0], atol=1e-12)
    settled = Stabiliser(robot, cfg)
    for _ in range(200):  # 0.4 s at 0.5 m/s: the shift reaches its target
        settled.update(reading, plan)
    target = cfg.step_gain * (xi - cfg.step_deadband[0])
    np.testing.assert_allclose(settled.step_shift[0], [target, 0.0], atol=1e-12)
    np.testing.assert_array_equal(stab.step_shift[1], 0.0)  # the support foot stays
    p0, pitch0 = _sole_in_base(robot, "left", np.zeros_like(out))
    p1, pitch1 = _sole_in_base(robot, "left", out)
    assert p1[0] - p0[0] == pytest.approx(shift, rel=0.05)
    assert abs(p1[1] - p0[1]) < 0.01 * shift and abs(pitch1 - pitch0) < 1e-6
    reading.foot_force[0, 2] = 2 * cfg.contact_force  # landed: held
    stab.update(reading, plan)
    assert stab.step_shift[0, 0] == pytest.approx(shift, abs=1e-15)
    back = Stabiliser(robot, cfg)
    reading.foot_force[0, 2] = 0.0
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, -math.sin(delta / 2), 0.0)
    for _ in range(10):
        back.update(reading, plan)
    np.testing.assert_array_equal(back.step_shift, 0.0)
    # rolled left side down, the DCM error points left: the left foot steps outward
    # (+y), the leg turned about the hip roll axis; rolled the other way it never steps in
    for sign in (1.0, -1.0):
        side = Stabiliser(robot, cfg)
        reading.imu_quaternion[:] = (math.cos(delta / 2), -sign * math.sin(delta / 2), 0.0, 0.0)
        for _ in range(10):
            out = side.update(reading, plan).copy()
        if sign > 0:
            np.testing.assert_allclose(side.step_shift[0], [0.0, shift], atol=1e-12)
            p1, _ = _sole_in_base(robot, "left", out)
            assert p1[1] - p0[1] == pytest.approx(shift, rel=0.05)
            assert abs(p1[0] - p0[0]) < 0.01 * shift
            for _ in range(200):  # settled: k_s times the error beyond the deadband
                side.update(reading, plan)
            target = cfg.step_gain * (xi - cfg.step_deadband[1])
            np.testing.assert_allclose(side.step_shift[0], [0.0, target], atol=1e-12)
        else:
            np.testing.assert_array_equal(side.step_shift, 0.0)


def test_a_swing_foot_comes_down_early_when_the_dcm_error_points_outward_of_it(robot):
    """The left sole planned 2 cm up, the body rolled by -delta (its left side down): the
    DCM error h r_x points left, outward of the left foot, by e beyond the deadband; the
    foot comes down by min(k_l e, 1) of its height, which forward kinematics of the
    corrected pose confirms; rolled the other way (the error points inward, toward the
    support foot) it keeps its height, and there the right foot, swinging in the mirror
    case, comes down as the left did."""
    cfg = _swing_term_only(swing_clearance=0.0, step_gain=0.0)
    height = 0.02
    plan = _swinging_left(robot, (0.0, 0.35), height)
    reading = _loaded_reading(robot, 0.0)
    for delta, share in ((0.045, None), (0.1, 1.0)):
        stab = Stabiliser(robot, cfg)
        reading.imu_quaternion[:] = (math.cos(delta / 2), -math.sin(delta / 2), 0.0, 0.0)
        out = stab.update(reading, plan).copy()
        excess = 1.2 * 2.0 * math.sin(delta / 2) - cfg.step_deadband[1]
        expected = min(cfg.land_gain * excess, 1.0)
        if share is not None:
            assert expected == share  # saturated: the whole height
        else:
            assert 0.0 < expected < 1.0
        assert stab.swing_lift[0] == pytest.approx(-expected * height, rel=1e-12)
        p0, _ = _sole_in_base(robot, "left", np.zeros_like(out))
        p1, _ = _sole_in_base(robot, "left", out)
        # the lift map is linear at the nominal pose: 4 % short at 2 cm
        assert p1[2] - p0[2] == pytest.approx(-expected * height, rel=0.05)
        inward = Stabiliser(robot, cfg)
        reading.imu_quaternion[:] = (math.cos(delta / 2), math.sin(delta / 2), 0.0, 0.0)
        inward.update(reading, plan)
        assert inward.swing_lift[0] == 0.0
        # the mirror case: the right foot swinging, the body rolled right side down
        mirror = PlanTick.empty(len(robot.joint_names))
        mirror.contact[:] = (True, False)
        mirror.swing_offset[:] = (0.0, -0.35, height)
        right = Stabiliser(robot, cfg)
        right.update(reading, mirror)
        assert right.swing_lift[1] == pytest.approx(-expected * height, rel=1e-12)
        assert right.swing_lift[0] == 0.0


@pytest.fixture(scope="module")
def five_steps(robot):
    """The paper walk with 5 steady steps (robustness's short walk): walk, frames, IK."""
    walk = plan_walk(load_preset("paper"), 5)
    frames = walk.frames()
    return walk, frames, WholeBodyIK(robot).solve_frames(frames, walk.gait.gait.k_h)


@pytest.mark.parametrize(
    ("force", "without"),
    [
        ((700.0, 0.0), {"swing_clearance": 0.0, "step_gain": 0.0}),
        ((0.0, -650.0), {"land_gain": 0.0}),
    ],
    ids=["forward 70 N s, no clearance or step", "right 65 N s, no early landing"],
)
def test_the_swing_foot_terms_survive_a_push_the_loop_without_them_falls(
    robot, five_steps, force, without
):
    """A 0.1 s push in the middle of single support of the third steady step of the
    paper walk: forward, without clearance and step the swing foot strikes the ground
    early and the robot falls; to the right (the swing side), without the early landing
    it falls over; with the defaults it walks on (docs/method.md §16.5)."""
    from harmonic_gait.sim.robustness import push_times

    walk, frames, traj = five_steps
    t_mid = push_times(walk, frames).single_support
    fx, fy = force
    push = Perturbations(pushes=(Push(t=t_mid - 0.05, fx=fx, fy=fy, duration=0.1),))
    sim = Simulator(robot)
    fell = {}
    for name, table in {"on": {}, "off": without}.items():
        options = SimOptions(stabiliser=StabiliserConfig(**table), perturbations=push)
        fell[name] = sim.run(traj, frames=frames, walk=walk, options=options).fell
    assert fell == {"on": False, "off": True}


@pytest.mark.parametrize(
    ("table", "field", "value", "allowed"),
    [
        ({"dcm_gain": -1.0}, "stabiliser.dcm_gain", -1.0, "greater than or equal to 0"),
        (
            {"gain": 1.0},
            "stabiliser.gain",
            1.0,
            "valid keys: ['rate', 'contact_force', 'ankle_damping'",
        ),
        ({"ankle_damping": [0.0, 1.0]}, "stabiliser.ankle_damping", [0.0, 1.0], "> 0"),
        ({"cop_limit": [0.05, -0.01]}, "stabiliser.cop_limit", [0.05, -0.01], ">= 0 m"),
        ({"ankle_lean": 2.0, "attitude_bias_time": 0.0}, "stabiliser.ankle_lean", 2.0, "0 while"),
    ],
)
def test_a_bad_stabiliser_table_names_file_field_value_and_what_is_allowed(
    table, field, value, allowed
):
    with pytest.raises(ConfigError) as e:
        StabiliserConfig.from_table(table, "r.toml")
    err = e.value
    assert (err.source, err.field, err.value) == ("r.toml", field, value)
    assert allowed in err.allowed
    if allowed in ("> 0", ">= 0 m"):  # our own checks: the whole of what is allowed
        assert err.allowed == allowed
    assert str(err) == f"r.toml: {field} = {value!r}: {err.allowed}"
    assert "\n" not in str(err)


def test_the_table_accepts_the_edges_of_what_is_allowed():
    """Small positive dampings, zero limits and deadbands, and an explicit zero lean with
    the bias off are valid; a table read without a file name says where it came from."""
    edges = {
        "ankle_damping": [0.5, 0.25],
        "cop_shift_limit": [0.0, 0.0],
        "step_deadband": [0.0, 0.0],
        "ankle_lean": 0.0,
        "attitude_bias_time": 0.0,
    }
    cfg = StabiliserConfig.from_table(edges)
    assert cfg.ankle_damping == (0.5, 0.25) and cfg.cop_shift_limit == (0.0, 0.0)
    with pytest.raises(ConfigError) as e:
        StabiliserConfig.from_table({"dcm_gain": -1.0})
    assert e.value.source == "<robot file>"


def test_the_robot_files_stabiliser_table_is_read_and_its_errors_name_the_file(tmp_path):
    shipped = load_robot()
    text = lab_robot_text()
    good = tmp_path / "tuned.toml"
    good.write_text(text + "\n[stabiliser]\ndcm_gain = 2.5\nankle_leak = 0.7\n")
    cfg = stabiliser_config(load_robot(good))
    assert (cfg.dcm_gain, cfg.ankle_leak) == (2.5, 0.7)
    assert cfg.cop_limit == StabiliserConfig().cop_limit  # the rest: defaults
    assert stabiliser_config(shipped) == StabiliserConfig()  # no table: defaults
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[stabiliser]\ndcm_gain = -2.0\n")
    with pytest.raises(ConfigError) as e:
        stabiliser_config(load_robot(bad))
    assert (e.value.source, e.value.field, e.value.value) == (
        str(bad),
        "stabiliser.dcm_gain",
        -2.0,
    )


def test_a_robot_the_law_cannot_move_is_refused_by_a_one_line_error(tmp_path):
    """Legs straight in the nominal pose: hip pitch, knee and ankle pitch cannot lift the
    sole (their Jacobian is singular), and the error names the file, the leg and the key
    to set; two joint axes that span no horizontal plane are refused, named."""
    text = lab_robot_text()
    assert "\nknee = 1.0\n" in text
    straight = tmp_path / "straight.toml"
    straight.write_text(text.replace("\nknee = 1.0\n", "\nknee = 0.0\n"))
    with pytest.raises(RobotModelError) as e:
        Stabiliser(load_robot(straight))
    assert str(e.value) == (
        f"{straight}: left leg: hip pitch, knee and ankle pitch cannot lift the sole in the "
        "nominal pose (a straight knee? set [nominal].knee)"
    )
    parallel = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 1e-9]])
    with pytest.raises(RobotModelError) as e:
        _axis_map(parallel, np.eye(3), "r.toml: left ankle")
    assert str(e.value) == "r.toml: left ankle: the two joint axes span no horizontal plane"


def test_stabiliser_table_is_validated(robot):
    with pytest.raises(ConfigError, match=r"stabiliser\.ankle_damping"):
        StabiliserConfig.from_table({"ankle_damping": [0.0, 1.0]}, "r.toml")
    with pytest.raises(ConfigError, match=r"stabiliser\.ankle_lean.*attitude_bias_time > 0") as e:
        StabiliserConfig.from_table({"ankle_lean": 1.0, "attitude_bias_time": 0.0}, "r.toml")
    assert "\n" not in str(e.value)
    assert e.value.allowed == (  # what is allowed, and how to get the lean
        "0 while attitude_bias_time is 0 (the lean follows the attitude bias; "
        "set attitude_bias_time > 0 s, e.g. 5)"
    )
    # the default lean with the bias turned off is no lean, not an error
    assert StabiliserConfig.from_table({"attitude_bias_time": 0.0}, "r.toml").ankle_lean == 1.5
    with pytest.raises(ConfigError, match=r"stabiliser\.step_limit"):
        StabiliserConfig.from_table({"step_limit": [0.1, -0.1]}, "r.toml")
    with pytest.raises(ConfigError, match=r"stabiliser\.swing_clearance"):
        StabiliserConfig.from_table({"swing_clearance": -1.0}, "r.toml")


# -- sensors -----------------------------------------------------------------------------


def test_sensor_latency_delays_by_whole_ticks_and_noise_has_its_std():
    model = SensorModel(12, latency=2)
    r = SensorReading.empty(12)
    seen = []
    for k in range(5):
        r.t = float(k)
        seen.append(model.apply(r).t)
    assert seen == [0.0, 0.0, 0.0, 1.0, 2.0]
    noisy = SensorModel(12, noise=SensorNoise(force=5.0, angular_velocity=0.01), seed=3)
    f = np.array([noisy.apply(r).foot_force.copy() for _ in range(4000)])
    assert np.std(f) == pytest.approx(5.0, rel=0.05)
    assert abs(np.mean(f)) < 0.3


def test_every_channel_gets_its_own_noise_and_the_attitude_a_small_body_rotation():
    """Each channel's noise has its standard deviation and zero mean, and no other
    channel's; the attitude noise is a rotation in the base frame (q = q0 exp(n/2),
    checked with SciPy's rotations, not the model's product), with the quaternion kept
    unit."""
    from scipy.spatial.transform import Rotation

    sigma = SensorNoise(force=4.0, torque=0.7, attitude=0.003, angular_velocity=0.02, joints=2e-3)
    model = SensorModel(12, noise=sigma, seed=11)
    true = SensorReading.empty(12)
    q0 = Rotation.from_euler("xyz", [0.4, -0.3, 1.1])  # not the identity: order matters
    true.imu_quaternion[:] = q0.as_quat(scalar_first=True)
    true.foot_force[:] = [[1.0, 2.0, 900.0], [-3.0, 4.0, 700.0]]
    true.foot_torque[:] = [[5.0, -6.0, 0.5], [7.0, 8.0, -0.5]]
    true.imu_angular_velocity[:] = (0.1, -0.2, 0.3)
    true.joints[:] = np.linspace(-1.0, 1.0, 12)
    n = 4000
    rows = {k: [] for k in ("force", "torque", "rate", "joints", "rotvec", "norm")}
    for _ in range(n):
        out = model.apply(true)
        rows["force"].append(out.foot_force - true.foot_force)
        rows["torque"].append(out.foot_torque - true.foot_torque)
        rows["rate"].append(out.imu_angular_velocity - true.imu_angular_velocity)
        rows["joints"].append(out.joints - true.joints)
        q = out.imu_quaternion
        rows["norm"].append(float(np.linalg.norm(q)))
        rows["rotvec"].append((q0.inv() * Rotation.from_quat(q, scalar_first=True)).as_rotvec())
    for key, std in (
        ("force", sigma.force),
        ("torque", sigma.torque),
        ("rate", sigma.angular_velocity),
        ("joints", sigma.joints),
        ("rotvec", sigma.attitude),
    ):
        e = np.asarray(rows[key]).reshape(n, -1)
        np.testing.assert_allclose(e.std(axis=0), std, rtol=0.06, err_msg=key)
        assert np.all(np.abs(e.mean(axis=0)) < 5 * std / math.sqrt(n)), key
    np.testing.assert_allclose(rows["norm"], 1.0, atol=1e-12)
    # the channels' noises are independent of one another, and of the previous tick's
    first = np.stack(
        [np.asarray(rows[k]).reshape(n, -1)[:, 0] for k in ("force", "torque", "rate", "joints")]
        + [np.asarray(rows["rotvec"])[:, 0]]
    )
    same_tick = np.corrcoef(first)
    lagged = np.corrcoef(np.vstack([first[:, 1:], first[:, :-1]]))[:5, 5:]
    assert np.abs(same_tick - np.eye(5)).max() < 0.1
    assert np.abs(lagged).max() < 0.1
    # the true reading is left as it was (the model works on its own copy)
    assert true.foot_force[0, 2] == 900.0 and true.joints[0] == -1.0
    # a model without noise passes every channel through exactly, with no latency
    plain = SensorModel(12)
    plain.apply(true)
    true.t = 7.0
    exact = plain.apply(true)
    assert exact.t == 7.0
    for a, b in (
        (exact.foot_force, true.foot_force),
        (exact.foot_torque, true.foot_torque),
        (exact.imu_quaternion, true.imu_quaternion),
        (exact.imu_angular_velocity, true.imu_angular_velocity),
        (exact.joints, true.joints),
    ):
        np.testing.assert_array_equal(a, b)


def test_attitude_noise_is_the_plan_turned_by_a_normalised_small_rotation():
    """Attitude noise alone: tick k's quaternion is q0 (1, sigma n_k / 2), normalised, with
    n_k the generator's k-th normal triple (SciPy composes the rotations)."""
    from scipy.spatial.transform import Rotation

    sigma, seed = 0.01, 5
    model = SensorModel(12, noise=SensorNoise(attitude=sigma), seed=seed)
    true = SensorReading.empty(12)
    q0 = Rotation.from_euler("zyx", [0.9, 0.2, -0.4])
    true.imu_quaternion[:] = q0.as_quat(scalar_first=True)
    draws = np.random.default_rng(seed)
    for _ in range(20):
        got = model.apply(true).imu_quaternion
        v = 0.5 * sigma * draws.standard_normal(3)
        small = Rotation.from_quat([1.0, *v], scalar_first=True)  # normalised by SciPy
        want = (q0 * small).as_quat(scalar_first=True)
        np.testing.assert_allclose(got * np.sign(got[0]), want * np.sign(want[0]), atol=1e-14)


# -- the closed loop in the simulation ---------------------------------------------------


def test_readings_see_only_what_sensors_see(sim):
    """Moving the robot on the floor (a ground-truth change no sensor sees: the floor is
    a plane, the IMU measures attitude and rate) leaves the reading and the correction
    unchanged; the simulator's contact flags (its ground truth) do not enter the loop."""
    m, d = sim.model, sim.data
    traj = standing_trajectory(sim.robot, 0.1)
    state = sim.initial_state(traj, sim.controls(traj, traj.t[:1])[0][0])
    outs = []
    for shift in (0.0, 0.37):
        mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        d.qpos[sim.robot.base_qpos_adr : sim.robot.base_qpos_adr + 2] += shift
        mujoco.mj_forward(m, d)
        reading = sim.sensor_reading(SensorReading.empty(12), d.sensordata)
        stab = Stabiliser(sim.robot)
        outs.append((reading, stab.update(reading, PlanTick.empty(12)).copy()))
    (a, ca), (b, cb) = outs
    np.testing.assert_allclose(a.foot_force, b.foot_force, atol=1e-6)
    np.testing.assert_allclose(a.foot_torque, b.foot_torque, atol=1e-6)
    np.testing.assert_array_equal(a.imu_quaternion, b.imu_quaternion)
    np.testing.assert_allclose(ca, cb, atol=1e-12)
    assert np.abs(ca).max() > 0  # the standing robot's CoPs are off centre: a correction


def test_contact_threshold_of_the_measurements_does_not_enter_the_loop(sim):
    """``contact_threshold`` classifies the simulator's contact truth for the criteria;
    the stabiliser never reads it, so the closed-loop motion is the same bit for bit."""
    traj = standing_trajectory(sim.robot, 1.0)
    cfg = StabiliserConfig()
    runs = [
        sim.run(traj, options=SimOptions(stabiliser=cfg, contact_threshold=th))
        for th in (10.0, 2000.0)
    ]
    assert np.array_equal(runs[0].series.qpos, runs[1].series.qpos)
    assert not np.array_equal(runs[0].series.contact, runs[1].series.contact)


def test_zero_corrections_reproduce_the_open_loop_rollout_bit_for_bit(sim, short_walk):
    """The stepping path with every correction zero is the open-loop rollout, bit for bit
    (so a push on the open loop runs the paper's model); stabiliser None is the rollout."""
    walk, frames, traj = short_walk
    a = sim.run(traj, frames=frames, walk=walk)
    b = sim.run(traj, frames=frames, walk=walk, options=SimOptions(stabiliser=NO_CORRECTION))
    assert a.stabiliser is None and b.stabiliser is not None
    np.testing.assert_array_equal(a.series.qpos, b.series.qpos)
    np.testing.assert_array_equal(a.series.foot_moment, b.series.foot_moment)


def test_a_push_is_survived_only_with_the_stabiliser(sim, short_walk):
    """A 600 N push to the right for 0.1 s (60 N s) in the middle of the start module's
    single support: the open loop falls, the stabilised robot walks on."""
    walk, frames, traj = short_walk
    push = Perturbations(pushes=(Push(t=3.3, fx=0.0, fy=-600.0, duration=0.1),))
    results = {
        on: sim.run(
            traj,
            frames=frames,
            walk=walk,
            options=stabilised_options(sim.robot, stabiliser=on, perturbations=push),
        )
        for on in (False, True)
    }
    assert results[False].fell
    assert not results[True].fell


def test_the_ankle_lean_walks_up_a_slope_the_loop_without_it_falls_on(robot):
    """Up +3 deg (2 steady steps): without the lean and its bias (``ankle_lean`` and
    ``attitude_bias_time`` 0) the robot falls in the first steady step (the DCM term
    holds the CoP at the heel against the lean the slope needs); the defaults, which
    lean (docs/method.md §16.5), walk to the end."""
    slope = Perturbations(slope_deg=3.0)
    tables = {"defaults": {}, "no lean": {"attitude_bias_time": 0.0, "ankle_lean": 0.0}}
    fell = {}
    for name, table in tables.items():
        options = SimOptions(stabiliser=StabiliserConfig(**table), perturbations=slope)
        fell[name] = simulate_walk(load_preset("paper"), robot, steps=2, options=options).fell
    assert fell == {"defaults": False, "no lean": True}


def test_stabiliser_lowers_the_foot_moments_of_the_short_walk(sim, short_walk):
    walk, frames, traj = short_walk
    off = sim.run(traj, frames=frames, walk=walk)
    on = sim.run(traj, frames=frames, walk=walk, options=stabilised_options(sim.robot))
    assert not on.fell
    assert (
        on.criteria.whole_walk_single_support.rms
        < 0.7 * off.criteria.whole_walk_single_support.rms
    )


def test_imu_attitude_is_against_gravity_on_a_slope(robot):
    """A slope turns gravity (docs/method.md §17); an IMU's attitude is referenced to
    gravity, so the gravity it implies in the body frame, R_imu^T (0, 0, -1), is the
    model's gravity in the body frame, R_world^T g / |g| (what an accelerometer sees)."""
    sim = Simulator(robot, perturbations=Perturbations(slope_deg=3.0))
    m, d = sim.model, sim.data
    traj = standing_trajectory(robot, 0.1)
    state = sim.initial_state(traj, sim.controls(traj, traj.t[:1])[0][0])
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(m, d)
    reading = sim.sensor_reading(SensorReading.empty(12), d.sensordata)
    r_imu = np.empty(9)
    mujoco.mju_quat2Mat(r_imu, reading.imu_quaternion)
    r_world = d.xmat[robot.base_body_id].reshape(3, 3)
    g = m.opt.gravity / np.linalg.norm(m.opt.gravity)
    np.testing.assert_allclose(r_imu.reshape(3, 3).T @ (0.0, 0.0, -1.0), r_world.T @ g, atol=1e-12)
    tilt = math.degrees(math.acos(-g[2]))
    assert tilt == pytest.approx(3.0, abs=1e-9)  # the reading is not the world attitude


# -- the closed loop's stepping path against a plain reference loop ---------------------


def _reference_closed_loop(sim, trajectory, frames, options):
    """The closed loop written the plain way (docs/method.md §16.4): one physics step per
    iteration; at every tick the reading of the sensors MuJoCo reports after the last
    step, through the sensor model, and the plan of the step give the correction; every
    step's command is the planned one plus the held correction, limited to the flow
    limit at a tick and on every step after one the limit acted on. Returns the qpos
    before each step, the command of each step, the sensordata after each step and the
    steps where the limit acted, and the stabiliser's terms at each tick."""
    robot, m, d = sim.robot, sim.model, sim.data
    n, dt, cfg = len(robot.joint_names), sim.config.timestep, options.stabiliser
    duration = float(trajectory.t[-1] - trajectory.t[0])
    t_sim = trajectory.t[0] + dt * np.arange(math.floor(duration / dt + 1e-9) + 1)
    ctrl, _ = sim.controls(trajectory, t_sim)
    state, warm = sim.settled_state(trajectory, ctrl[0])
    control = ControlPlan.build(trajectory, frames, t_sim, ctrl[:, :n], m)
    wrench = base_wrench(options.perturbations.pushes, t_sim, dt)
    stab = Stabiliser(robot, cfg)
    sensors = SensorModel(
        n, noise=options.sensor_noise, latency=options.sensor_latency, seed=options.sensor_seed
    )
    every = round(1.0 / (cfg.rate * dt))
    du_max = sim.config.drive.velocity_limit * dt
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d.qacc_warmstart[:] = warm
    mujoco.mj_forward(m, d)
    d.ctrl[:] = ctrl[0]
    u, corr, limited, hits = ctrl[0, :n].copy(), np.zeros(n), False, 0
    qpos, command, sensordata, ticks = [], [], [], []
    for k in range(len(t_sim)):
        if k % every == 0:
            reading = sim.sensor_reading(SensorReading.empty(n), d.sensordata)
            tick = control.fill(PlanTick.empty(n), k)
            corr = stab.update(sensors.apply(reading), tick).copy()
            ticks.append(
                (
                    t_sim[k],
                    stab.dcm_estimate,
                    stab.cop_shift.copy(),
                    stab.desired_cop,
                    stab.ankle_rotation.copy(),
                    stab.swing_lift.copy(),
                    stab.step_shift.copy(),
                    corr,
                )
            )
        target = ctrl[k, :n] + corr
        if k % every == 0 or limited:
            step = target - u
            limited = bool(np.any(np.abs(step) > du_max))
            if limited:
                hits += 1
                target = u + np.clip(step, -du_max, du_max)
        u = target
        qpos.append(d.qpos.copy())
        command.append(u.copy())
        d.ctrl[:n] = u
        d.xfrc_applied[robot.base_body_id] = wrench[k]
        mujoco.mj_step(m, d)
        sensordata.append(d.sensordata.copy())
    d.xfrc_applied[:] = 0.0
    log = {
        name: np.array([row[i] for row in ticks], dtype=float)
        for i, name in enumerate(
            (
                "t",
                "dcm_error",
                "cop_shift",
                "desired_cop",
                "ankle_rotation",
                "swing_lift",
                "step_shift",
                "correction",
            )
        )
    }
    return np.array(qpos), np.array(command), np.array(sensordata), hits, log


@pytest.mark.parametrize(
    ("rate", "chunk_duration", "noise", "latency", "push"),
    [
        (500.0, 0.5, 1.0, 2, Push(t=2.5, fx=150.0, fy=-250.0, duration=0.1)),
        (1000.0 / 3.0, 0.037, 0.0, 0, None),  # 3 steps a tick; 37-step chunks split them
    ],
)
def test_stepping_loop_is_the_plain_reference_loop(
    robot, rate, chunk_duration, noise, latency, push
):
    """The closed loop of :meth:`Simulator.run` (stretches between ticks, chunked
    measurement) gives the series of the plain loop above on the first 3 s of the
    short walk (weight shift and the first lift-off), with a flow limit low enough to
    act at ticks and on the steps after them, sensor noise, latency and a push."""
    sim = Simulator(robot, simulation_config(robot).with_drive(velocity_limit=0.3))
    walk = plan_walk(load_preset("paper"), 0)
    frames = walk.frames()
    frames = frames.slice(frames.t <= 3.0)
    traj = WholeBodyIK(robot).solve_frames(frames, walk.gait.gait.k_h)
    options = SimOptions(
        stabiliser=StabiliserConfig(rate=rate),
        chunk_duration=chunk_duration,
        sensor_noise=TYPICAL_NOISE.scaled(noise) if noise else None,
        sensor_latency=latency,
        sensor_seed=7,
        perturbations=Perturbations(pushes=(push,) if push else ()),
    )
    result = sim.run(traj, frames=frames, options=options)
    qpos, command, sensordata, hits, ticks = _reference_closed_loop(sim, traj, frames, options)
    series = result.series
    assert not result.fell and len(series) == len(qpos) == 3001
    np.testing.assert_allclose(series.qpos, qpos, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(series.command, command, rtol=0.0, atol=1e-12)
    for key, i in (("ft_force", 0), ("ft_torque", 1)):
        cols = [sim.sensor_columns(sim.ft_sensor_names[side][i]) for side in SIDES]
        expected = np.stack([sensordata[:, c] for c in cols], axis=1)
        np.testing.assert_allclose(getattr(series, key), expected, rtol=0.0, atol=1e-6)
    assert result.velocity_limit_hits == hits > 10  # the limit acted, at ticks and after
    # the log (docs/method.md §16.10): the plain loop's stabiliser state at every tick
    log = result.stabiliser_log
    assert log is not None and len(log) == len(ticks["t"]) == -(-3001 // round(1000 / rate))
    for name, expected in ticks.items():
        np.testing.assert_allclose(getattr(log, name), expected, rtol=0.0, atol=1e-12)
    assert np.isfinite(log.desired_cop).any() and np.isnan(log.desired_cop).any()
    if not noise:
        # the measured CoP, from the feet's F/T sensors, against the series' CoP from the
        # contact forces of the step before the tick (the reading is one step old)
        every = round(1000 / rate)
        rows = np.arange(1, len(log)) * every - 1
        loaded = series.foot_force[rows, :, 2] > 300.0
        assert loaded.sum() > 0.8 * loaded.size
        got, want = log.measured_cop[1:][loaded], series.cop[rows][loaded]
        np.testing.assert_allclose(got, want, rtol=0.0, atol=2e-3)
        assert np.isnan(log.measured_cop[1:][series.foot_force[rows, :, 2] < 40.0]).all()


def test_the_recorder_keeps_the_ticks_it_was_given_and_measures_loaded_feet_only(robot):
    """A log of 2 ticks in room for 5 (a walk that fell), and of 3 ticks in blocks of 2 (a
    stream): one row a tick, each the stabiliser's state of its tick (copies, not views);
    a foot's CoP is -tau_y / F_z, tau_x / F_z above the contact force only (a foot at it
    exactly, or unloaded, is NaN, with no warning of a division by zero)."""
    cfg = StabiliserConfig(dcm_gain=1.0, attitude_bias_time=0.0)
    stab = Stabiliser(robot, cfg)
    empty = StabiliserRecorder(5, robot.joint_names, cfg.contact_force).log()
    n = len(robot.joint_names)
    shapes = {
        "t": (0,),
        "dcm_error": (0, 2),
        "cop_shift": (0, 2),
        "measured_cop": (0, 2, 2),
        "desired_cop": (0, 2, 2),
        "ankle_rotation": (0, 2, 2),
        "swing_lift": (0, 2),
        "step_shift": (0, 2, 2),
        "correction": (0, n),
    }
    assert {name: getattr(empty, name).shape for name in shapes} == shapes
    with pytest.raises(ConfigError) as error:
        StabiliserRecorder(0, robot.joint_names, cfg.contact_force)
    assert str(error.value) == "<library call>: block = 0: an integer >= 1"
    recorder = StabiliserRecorder(5, robot.joint_names, cfg.contact_force)
    blocks = StabiliserRecorder(2, robot.joint_names, cfg.contact_force)
    singles = StabiliserRecorder(1, robot.joint_names, cfg.contact_force)
    assert len(recorder) == len(blocks) == len(singles) == 0
    reading = _loaded_reading(robot, 0.0)
    reading.foot_force[:, 2] = (1000.0, cfg.contact_force)
    reading.foot_torque[0, :2] = (-10.0, -20.0)  # CoP (0.02, -0.01)
    reading.imu_quaternion[:] = (math.cos(0.005), 0.0, math.sin(0.005), 0.0)
    plan = PlanTick.empty(len(robot.joint_names))
    stab.update(reading, plan)
    first = (stab.dcm_estimate, stab.cop_shift.copy(), stab.correction.copy())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        recorder.record(0.25, stab, reading)
        blocks.record(0.25, stab, reading)
        singles.record(0.25, stab, reading)
        reading.foot_force[:, 2] = 0.0
        reading.foot_torque[0] = 0.0  # 0 / 0 on the left,
        reading.foot_torque[1] = 1.0  # 1 / 0 on the right (a sensor's offset)
        stab.update(reading, plan)
        recorder.record(0.252, stab, reading)
        blocks.record(0.252, stab, reading)
        blocks.record(0.254, stab, reading)
        singles.record(0.252, stab, reading)
        log, streamed = recorder.log(), blocks.log()
    assert (len(recorder), len(blocks), len(singles)) == (2, 3, 2)
    assert len(streamed) == 3 and len(blocks._blocks) == 2
    np.testing.assert_array_equal(singles.log().correction, log.correction)
    np.testing.assert_array_equal(streamed.t, [0.25, 0.252, 0.254])
    np.testing.assert_array_equal(streamed.correction[:2], log.correction)
    np.testing.assert_array_equal(streamed.measured_cop[:2], log.measured_cop)
    np.testing.assert_array_equal(streamed.desired_cop[2], log.desired_cop[1])
    assert len(log) == 2 and log.joint_names == robot.joint_names
    np.testing.assert_array_equal(log.t, [0.25, 0.252])
    np.testing.assert_array_equal(log.dcm_error[0], first[0])
    np.testing.assert_array_equal(log.cop_shift[0], first[1])
    np.testing.assert_array_equal(log.correction[0], first[2])
    np.testing.assert_array_equal(log.correction[1], stab.correction)
    assert log.measured_cop[0, 0] == pytest.approx((0.02, -0.01), rel=1e-12)
    assert np.isnan(log.measured_cop[0, 1]).all() and np.isnan(log.measured_cop[1]).all()
    assert np.isfinite(log.desired_cop[0, 0]).all() and np.isnan(log.desired_cop[1]).all()


def test_the_log_can_be_left_out_and_changes_nothing_of_the_walk(sim, short_walk, tmp_path):
    """``stabiliser_log=False`` (the searches' setting) records no log; the walk is the
    logged one, step for step (docs/method.md §16.10)."""
    walk, frames, _ = short_walk
    frames = frames.slice(frames.t <= 1.5)
    traj = WholeBodyIK(sim.robot).solve_frames(frames, walk.gait.gait.k_h)
    logged = sim.run(traj, frames=frames, options=stabilised_options(sim.robot))
    bare = sim.run(
        traj, frames=frames, options=stabilised_options(sim.robot, stabiliser_log=False)
    )
    assert bare.stabiliser_log is None and logged.stabiliser_log is not None
    assert len(logged.stabiliser_log) == 751  # 1.5 s at 500 Hz, both ends
    np.testing.assert_array_equal(bare.series.qpos, logged.series.qpos)
    np.testing.assert_array_equal(bare.series.command, logged.series.command)
    # stabiliser.csv: every term under its documented column name, to 7 digits
    log = logged.stabiliser_log
    path = log.save(tmp_path / "stabiliser.csv")
    table = np.genfromtxt(path, delimiter=",", names=True)
    expected = {
        "t": log.t,
        "dcm_error_x": log.dcm_error[:, 0],
        "dcm_error_y": log.dcm_error[:, 1],
        "cop_shift_x": log.cop_shift[:, 0],
        "cop_shift_y": log.cop_shift[:, 1],
    }
    for i, side in enumerate(SIDES):
        for k, axis in enumerate("xy"):
            expected[f"{side}_cop_{axis}"] = log.measured_cop[:, i, k]
        for k, axis in enumerate("xy"):
            expected[f"{side}_desired_cop_{axis}"] = log.desired_cop[:, i, k]
        expected[f"{side}_ankle_roll"] = log.ankle_rotation[:, i, 0]
        expected[f"{side}_ankle_pitch"] = log.ankle_rotation[:, i, 1]
        expected[f"{side}_swing_lift"] = log.swing_lift[:, i]
        expected[f"{side}_step_forward"] = log.step_shift[:, i, 0]
        expected[f"{side}_step_left"] = log.step_shift[:, i, 1]
    for j, name in enumerate(sim.robot.joint_names):
        expected[f"dq_{name}"] = log.correction[:, j]
    assert list(table.dtype.names) == list(expected) == log.columns()
    for name, values in expected.items():
        np.testing.assert_allclose(table[name], values, rtol=1e-6, atol=1e-12, err_msg=name)
    # written to 7 significant digits, as series.csv (an exponent in lower case)
    cells = [c for row in path.read_text().splitlines()[1:] for c in row.split(",")]
    digits = [len(re.sub(r"[^0-9]", "", c.split("e")[0]).lstrip("0")) for c in cells]
    assert max(digits) == 7 and not any("E" in c for c in cells)


# -- exact sole moves and the touchdown hold (docs/method.md §16.2) ------------------------


def _world_sole(robot, qpos: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    kin = robot.forward(qpos)
    return kin.sole_position(side) - kin.base_position, kin.sole_rotation(side)


@pytest.mark.parametrize(("yaw", "roll"), [(0.0, 0.0), (0.5, 0.0), (0.5, 0.1)])
def test_exact_moves_put_the_planned_sole_where_the_shift_and_lift_say(robot, yaw, roll):
    """The closed-form move of a swing leg: forward kinematics (a second method) of the
    planned pose plus the correction puts the sole at the planned one moved by the shift
    turned by the heading, R_z(psi) (s_x, s_y) + (0, 0, u), its attitude unchanged; the
    nominal-pose maps (exact_swing off) only to first order."""
    stab = Stabiliser(robot, _swing_term_only())
    assert stab._exact is not None  # the laboratory biped's legs have the closed form
    plan = _swinging_left(robot, (0.0, 0.35))
    base = robot.nominal_qpos.copy()
    a = robot.base_qpos_adr
    # R = R_z(yaw) R_x(roll): the heading is the yaw whatever the roll
    qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    qx = np.array([math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0])
    mujoco.mju_mulQuat(base[a + 3 : a + 7], qz, qx)
    plan.base_quaternion[:] = base[a + 3 : a + 7]
    sx, sy, lift = 0.12, 0.05, 0.03
    out = np.zeros(len(robot.joint_names))
    assert stab._exact.move(0, lift, sx, sy, plan, out)
    moved = base.copy()
    moved[robot.qpos_adr] += out
    p0, r0 = _world_sole(robot, base, "left")
    p1, r1 = _world_sole(robot, moved, "left")
    c, s = math.cos(yaw), math.sin(yaw)
    np.testing.assert_allclose(p1 - p0, [c * sx - s * sy, s * sx + c * sy, lift], atol=1e-9)
    np.testing.assert_allclose(r1, r0, atol=1e-9)
    assert np.all(out[6:] == 0.0)  # the other leg is not touched
    # out of reach (a metre down): refused; nothing to move: done. Either way the joints
    # the move sets (hip yaw, knee) go back to zero and those of parts 2 and 3 are kept
    kept = {*stab._legs[0].ankle, *stab._legs[0].hip}
    # a move adds its joints' change to what parts 2 and 3 set on those joints, and sets
    # the others (hip yaw, knee) to it; the other leg keeps its corrections
    added = np.full(12, 0.3)
    assert stab._exact.move(0, lift, sx, sy, plan, added)
    for j in range(12):
        want = out[j] + 0.3 if j in kept or j >= 6 else out[j]
        assert added[j] == pytest.approx(want, abs=1e-15), j
    for lift, done in ((-1.0, False), (0.0, True)):
        out[:] = 0.3
        assert stab._exact.move(0, lift, 0.0, 0.0, plan, out) is done
        for j in range(12):
            assert out[j] == (0.0 if j < 6 and j not in kept else 0.3)


def test_a_robot_without_the_closed_form_moves_its_soles_by_the_nominal_maps():
    g1 = load_robot(Path(harmonic_gait.__file__).parent / "robots" / "g1.toml")
    assert Stabiliser(g1)._exact is None


def test_an_early_landed_swing_foot_stays_where_it_touched_until_the_plan_lands(robot):
    """Pitched forward, the left foot steps toward a shift s_0; loaded while still planned
    in the air (down early), its sole stays where the first loaded tick commands it,
    d_1 + s_0 and h_1 + u_0: the shift becomes (d_1 + s_0) - d and the rise
    (h_1 + u_0) - h as the plan's swing offset d and height h go on, and its admittance
    acts; once the plan puts it down the hold ends and the shift is held. Without the
    hold the loaded foot keeps s_0 and the plan's height."""
    delta, height = 0.1, 0.02
    reading = _loaded_reading(robot, 0.0)
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, math.sin(delta / 2), 0.0)
    for hold in (True, False):
        cfg = _swing_term_only(swing_clearance=0.0, land_gain=0.0, touchdown_hold=hold)
        stab = Stabiliser(robot, cfg)
        reading.foot_force[0, 2] = 0.0
        reading.foot_torque[0] = 0.0
        for _ in range(10):
            stab.update(reading, _swinging_left(robot, (0.0, 0.35), height))
        s0 = float(stab.step_shift[0, 0])
        assert s0 > 0.005
        reading.foot_force[0, 2] = 2 * cfg.contact_force
        reading.foot_torque[0] = (0.0, 50.0, 0.0)
        for dx, h in ((0.05, 0.01), (0.08, 0.005)):
            stab.update(reading, _swinging_left(robot, (dx, 0.35), h))
            if hold:
                np.testing.assert_allclose(stab.step_shift[0], [s0 + 0.05 - dx, 0.0], atol=1e-12)
                assert stab.swing_lift[0] == pytest.approx(0.01 - h, abs=1e-12)
            else:
                np.testing.assert_allclose(stab.step_shift[0], [s0, 0.0], atol=1e-12)
                assert stab.swing_lift[0] == 0.0
        # the admittance of a landed foot: the pitch moment turns its ankle (no lean)
        turned = stab.ankle_rotation[0, 1]
        assert (turned > 0.0) if hold else (turned == 0.0)
        landed = _swinging_left(robot, (0.1, 0.35))
        landed.contact[:] = True
        held = stab.step_shift[0].copy()
        stab.update(reading, landed)
        assert stab._touchdown[0] is None
        np.testing.assert_array_equal(stab.step_shift[0], held)


def test_a_foot_that_touched_down_and_bounced_off_gets_no_clearance_rise(robot):
    """Pitched forward by delta, the left foot planned 0.3 m ahead in the air rises by the
    clearance, k_c (r_y d_x - deadband) (docs/method.md §16.2); loaded, it is held; off
    the ground again while still planned in the air (a bounce), it gets no rise until the
    plan has put it down; on its next swing the clearance acts again."""
    delta, dx = 0.1, 0.3
    cfg = _swing_term_only(swing_clearance=2.0, land_gain=0.0, step_gain=0.0, touchdown_hold=True)
    stab = Stabiliser(robot, cfg)
    reading = _loaded_reading(robot, 0.0)
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, math.sin(delta / 2), 0.0)
    rise = 2.0 * (2.0 * math.sin(delta / 2) * dx - cfg.clearance_deadband)
    assert 0.0 < rise < cfg.clearance_limit
    swinging = _swinging_left(robot, (dx, 0.35), 0.03)
    stab.update(reading, swinging)
    assert stab.swing_lift[0] == pytest.approx(rise, rel=1e-9)
    reading.foot_force[0, 2] = 2 * cfg.contact_force  # down early: held where it touched
    stab.update(reading, _swinging_left(robot, (dx, 0.35), 0.02))  # at 0.02 m + the rise
    stab.update(reading, _swinging_left(robot, (dx, 0.35), 0.015))
    assert stab.swing_lift[0] == pytest.approx(0.02 + rise - 0.015, rel=1e-9)
    reading.foot_force[0, 2] = cfg.contact_force  # bounced off: no clearance any more
    stab.update(reading, _swinging_left(robot, (dx, 0.35), 0.01))
    assert stab.swing_lift[0] == 0.0
    assert stab._touchdown[0] is not None  # the hold waits for the plan's landing
    landed = _swinging_left(robot, (dx, 0.35))
    landed.contact[:] = True
    stab.update(reading, landed)
    assert stab._touchdown[0] is None
    stab.update(reading, swinging)  # the next swing: the clearance is back
    assert stab.swing_lift[0] == pytest.approx(rise, rel=1e-9)


def test_without_stepping_a_shift_the_hold_left_goes_back_to_the_plan_next_swing(robot):
    """Stepping off (k_s = 0, as on G1) and the early landing on, the robot pitched
    forward by 0.1 rad (a DCM error beyond the deadband, but not outward: no early
    landing): the left foot, down early at d_x = 0.30 m while the plan carries it on to
    0.34 m, is held there, a shift of -0.04 m; the shift stays while the foot is planned
    on the ground, and its next swing takes it back to the plan at ``step_rate``
    (docs/method.md §16.2), as the foothold term does with k_s > 0 within the deadband."""
    delta = 0.1
    cfg = _swing_term_only(swing_clearance=0.0, step_gain=0.0, touchdown_hold=True)
    assert cfg.land_gain > 0.0 and cfg.com_height * delta > cfg.step_deadband[0]
    stab = Stabiliser(robot, cfg)
    reading = _loaded_reading(robot, 0.0)
    reading.foot_force[1, 2] = 600.0  # standing on the right foot
    reading.imu_quaternion[:] = (math.cos(delta / 2), 0.0, math.sin(delta / 2), 0.0)
    stab.update(reading, _swinging_left(robot, (0.28, 0.35), 0.02))
    assert stab.step_shift[0].tolist() == [0.0, 0.0]
    reading.foot_force[0, 2] = 2 * cfg.contact_force  # down early
    stab.update(reading, _swinging_left(robot, (0.30, 0.35), 0.01))
    stab.update(reading, _swinging_left(robot, (0.34, 0.35), 0.005))
    np.testing.assert_allclose(stab.step_shift[0], [-0.04, 0.0], atol=1e-12)
    landed = _swinging_left(robot, (0.34, 0.35))
    landed.contact[:] = True
    for _ in range(5):
        stab.update(reading, landed)
    np.testing.assert_allclose(stab.step_shift[0], [-0.04, 0.0], atol=1e-12)
    reading.foot_force[0, 2] = 0.0  # the next swing
    per_tick = cfg.step_rate / cfg.rate
    ticks = math.ceil(0.04 / per_tick)
    for k in range(1, ticks + 2):
        stab.update(reading, _swinging_left(robot, (-0.3, 0.35), 0.02))
        want = min(-0.04 + k * per_tick, 0.0)
        assert stab.step_shift[0, 0] == pytest.approx(want, abs=1e-12), k
    assert stab.step_shift[0].tolist() == [0.0, 0.0]


def test_the_touchdown_hold_is_the_feedforward_loops(robot):
    """Off on the planned angles, on with the feedforward (docs/method.md §16.9)."""
    cfg = StabiliserConfig()
    assert not cfg.touchdown_hold and cfg.with_feedforward().touchdown_hold
    assert (
        not cfg.model_copy(update={"feedforward_touchdown_hold": False})
        .with_feedforward()
        .touchdown_hold
    )


def test_the_closed_loop_survives_a_right_push_with_the_touchdown_hold_and_falls_without():
    """The whole closed loop (feedforward drives, the dynamics filter at 3 cm), an 85 N s
    push to the right at mid single support of the third steady step (5 steps): the
    right foot lands early under the robot and stays; without the hold it chatters on
    the ground as the plan's swing goes on, and the robot falls (docs/method.md §16.9)."""
    from harmonic_gait.sim import robustness as rb

    settings = rb.RobustnessSettings(steps=5, feedforward=True, cop_bound=0.03)
    case = rb._prepare(load_preset("paper"), None, settings)
    ux, uy = rb.direction_vector("right", case.times.heading_single)
    push = Push(t=case.times.single_support - 0.05, fx=850 * ux, fy=850 * uy, duration=0.1)
    perturbations = Perturbations(pushes=(push,))
    fell = {}
    for name, table in {"hold": {}, "no hold": {"feedforward_touchdown_hold": False}}.items():
        options = rb.mode_options("stabilised", perturbations, case.robot, feedforward=True)
        options = replace(options, stabiliser=options.stabiliser.model_copy(update=table))
        sim = case.simulators[Perturbations()]
        fell[name] = sim.run(
            case.trajectory, frames=case.frames, walk=case.walk, options=options
        ).fell
    assert fell == {"hold": False, "no hold": True}
