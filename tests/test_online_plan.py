"""The stabiliser's view of the plan in the streamer (docs/method.md §10.4): the per-frame
CoM acceleration against the vectorised one, the planned contacts and CoPs on a case
made by hand, and the online plan ticks against the simulation's batch plan."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harmonic_gait.control.plan import planned_support
from harmonic_gait.gait.frames import LIFT_HEIGHT
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
from harmonic_gait.realtime.sensing import OnlinePlan
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.robot.scaling import scale_gait
from harmonic_gait.sim.simulation import ControlPlan


def test_per_frame_com_acceleration_is_the_vectorised_one_on_a_turning_walk() -> None:
    walk = plan_walk(load_preset("paper", {"turn_per_step": 0.2}), 2)
    assert any(m.heading != 0.0 for m in walk.modules)
    for module in walk.modules:
        tau = np.linspace(0.0, module.duration, 157)
        _, _, acc = module.evaluate(tau)
        got = np.array([module.com_acceleration(float(x)) for x in tau])
        want = acc[:, [INDEX["com_x"], INDEX["com_y"]]]
        np.testing.assert_allclose(got, want, atol=1e-12)
        assert np.abs(want).max() > 1e-3  # the CoM does accelerate in every module


def test_planned_support_by_hand() -> None:
    """Support foot at (1, 2) turned 90 deg; CoM (1.1, 2.0) accelerating 0.5 m/s^2 in x at
    z_c = 1 m, g = 10 m/s^2: the ZMP is 0.05 m behind the CoM, (1.05, 2.0), i.e. 0.05 m
    to the support sole's right (its -y). Left swinging and lifted: the right supports."""
    contact, cop = planned_support(
        np.array([[1.1, 2.0], [1.1, 2.0]]),
        np.array([[0.5, 0.0], [0.5, 0.0]]),
        1.0,
        10.0,
        np.array([[1.0, 2.0, 0.0, 0.0, 0.0, math.pi / 2]] * 2),
        np.array([0.05, 0.0]),
        np.array([1, 1]),
    )
    assert contact.tolist() == [[False, True], [True, True]]
    np.testing.assert_allclose(cop[0], [[0.0, 0.0], [0.0, -0.05]], atol=1e-15)
    np.testing.assert_array_equal(cop[1], 0.0)  # double support: the sole centres
    # the right foot swings, just above the lift threshold, the left turned by 30 deg
    # supports; the ZMP (0.1, 0.05) from its centre, turned back by 30 deg
    contact, cop = planned_support(
        np.array([[0.3, 0.3]]),
        np.array([[1.0, -2.0]]),
        1.0,
        10.0,
        np.array([[0.1, 0.05, 0.0, 0.0, 0.0, math.pi / 6]]),
        np.array([np.nextafter(LIFT_HEIGHT, 1.0)]),
        np.array([-1]),
    )
    c, s = math.sqrt(3.0) / 2.0, 0.5
    dx, dy = 0.3 - 0.1 - 0.1, 0.3 + 0.2 - 0.05  # CoM - (z_c / g) acceleration - support
    assert contact.tolist() == [[True, False]]
    np.testing.assert_allclose(cop[0, 0], [c * dx + s * dy, -s * dx + c * dy], rtol=1e-12)
    np.testing.assert_array_equal(cop[0, 1], 0.0)
    at = planned_support(
        np.zeros((1, 2)),
        np.zeros((1, 2)),
        1.0,
        10.0,
        np.zeros((1, 6)),
        np.array([LIFT_HEIGHT]),
        np.array([-1]),
    )[0]
    assert at.tolist() == [[True, True]]  # at the threshold: still double support


def test_online_plan_ticks_are_the_batch_plan_of_the_simulation() -> None:
    """The streamer's plan ticks of the paper's start and stop modules at 100 Hz against
    the closed-loop simulation's plan (ControlPlan, from the batch frames and their IK).
    The online rate is the backward difference of the attitude, the batch one forward:
    online tick k has the batch rate of tick k - 1."""
    rate = 100.0
    robot = load_robot(None)
    gait = scale_gait(load_preset("paper", {"steps": 0}), robot).gait
    walk = plan_walk(gait)
    frames = walk.frames(rate)
    trajectory = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    batch = ControlPlan.build(trajectory, frames, frames.t, trajectory.joints, robot.model)
    gen = OnlineGenerator(gait, rate=rate, solver=JointSolver(robot, gait.gait.k_h), steps=0)
    gen.request("start")
    plan = OnlinePlan(gen)
    n = len(frames)
    contact = np.empty((n, 2), dtype=bool)
    cop, quat, omega = np.empty((n, 2, 2)), np.empty((n, 4)), np.empty((n, 3))
    offset, joints = np.empty((n, 3)), np.empty((n, len(robot.joint_names)))
    for k in range(n):
        tick = plan.fill(gen.tick())
        assert tick.t == frames.t[k]
        joints[k] = tick.joints
        contact[k], cop[k], quat[k], omega[k], offset[k] = (
            tick.contact,
            tick.cop,
            tick.base_quaternion,
            tick.base_angular_velocity,
            tick.swing_offset,
        )
    assert (~contact).any()  # single support is in the walk
    np.testing.assert_array_equal(contact, batch.contact)
    np.testing.assert_allclose(cop, batch.cop, atol=1e-9)
    single = ~contact.all(axis=1)  # where the stabiliser reads the swing sole's offset
    np.testing.assert_allclose(offset[single], batch.swing_offset[single], atol=1e-9)
    # the swing sole beside the support one (foot spacing) and a step ahead of it at the
    # end of the start module, from the gait file (a second source)
    spacing, step = gait.gait.foot_spacing, gait.gait.step_length
    assert np.abs(np.abs(offset[single, 1]) - spacing).max() < 0.05 * spacing
    assert offset[single, 0].max() > 0.4 * step
    # and as high above it as the lift the gait file gives
    assert offset[single, 2].max() == pytest.approx(gait.gait.lift_height, rel=0.05)
    np.testing.assert_allclose(quat, batch.base_quaternion, atol=1e-8)
    np.testing.assert_allclose(omega[1:], batch.base_angular_velocity[:-1], atol=1e-6)
    assert omega[0].tolist() == [0.0, 0.0, 0.0]  # no attitude before the first tick
    assert np.abs(omega).max() > 1e-3
    np.testing.assert_allclose(joints, batch.joints, atol=1e-8)  # the same IK, online


@pytest.mark.parametrize(
    "start", [(0.1, -0.2, 0.3), (2.6, 0.4, -1.0), (-0.3, 2.8, 0.5), (0.2, -0.5, -2.9)]
)
def test_the_rate_between_two_attitudes_is_the_body_rotation_per_tick(start) -> None:
    """q1 = q0 exp(omega / f) (SciPy composes them): the rate read back is omega in the
    base frame, for either sign of q1, from attitudes turned far about each axis."""
    from scipy.spatial.transform import Rotation

    from harmonic_gait.realtime.sensing import _rate_between

    rate = 500.0
    omega = np.array([0.7, -1.3, 2.1])
    r0 = Rotation.from_rotvec(start)
    r1 = r0 * Rotation.from_rotvec(omega / rate)

    q0, q1 = r0.as_quat(scalar_first=True), r1.as_quat(scalar_first=True)
    out = np.zeros(3)
    for sign in (1.0, -1.0):
        _rate_between(q0, sign * q1, rate, out)
        np.testing.assert_allclose(out, omega, rtol=1e-9)
    _rate_between(q0, q0, rate, out)
    np.testing.assert_allclose(out, 0.0, atol=1e-12)  # no turn: no rate
