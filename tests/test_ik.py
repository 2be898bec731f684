"""Whole-body inverse kinematics (docs/method.md §6)."""

from __future__ import annotations

import dataclasses
import json
import logging
import math

import mujoco
import numpy as np
import pytest

from harmonic_gait.exceptions import UnreachablePoseError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.robot.ik import FrameTargets, JointTrajectory, WholeBodyIK
from harmonic_gait.robot.robotfile import ROBOTS_DIR, SOLE_SITE, load_robot

K_H = 0.5


def ramp(t: np.ndarray, t_b: float, T: float, H: float) -> np.ndarray:
    """A ``1 - cos`` element (docs/method.md §1)."""
    tau = np.clip((t - t_b) / T, 0.0, 1.0)
    return 0.5 * H * (1.0 - np.cos(np.pi * tau))


def synthetic_frames(
    *,
    half_width: float = 0.175,
    step: float = 0.4,
    lift: float = 0.04,
    shift: float = 0.145,
    com_z: float = 1.2,
    swing_yaw: float = 0.0,
    rate: float = 50.0,
    t: np.ndarray | None = None,
) -> Frames:
    """One left-swing module: right foot supporting at y = -half_width, left foot moving
    from ``-step`` to ``+step`` in a ``1 - cos`` arc, CoM forward and onto the support foot
    (at times ``t``, default every ``1 / rate`` s over 5 s)."""
    if t is None:
        t = np.arange(0.0, 5.0 + 0.5 / rate, 1.0 / rate)
    n = t.size
    pose = np.zeros((n, 11))
    pose[:, INDEX["swing_x"]] = -step + ramp(t, 2.5, 1.5, 2 * step)
    pose[:, INDEX["swing_y"]] = half_width
    pose[:, INDEX["swing_z"]] = ramp(t, 2.25, 0.5, lift) - ramp(t, 3.25, 1.25, lift)
    pose[:, INDEX["swing_yaw"]] = ramp(t, 2.5, 1.5, swing_yaw)
    pose[:, INDEX["com_x"]] = -0.5 * step + ramp(t, 0.0, 2.48, 0.5 * step)
    pose[:, INDEX["com_y"]] = half_width - ramp(t, 0.5, 2.0, 2 * shift)
    pose[:, INDEX["body_roll"]] = ramp(t, 2.25, 0.5, 0.05) - ramp(t, 3.25, 1.25, 0.05)
    support = np.zeros((n, 6))
    support[:, 1] = -half_width
    return Frames(
        t=t,
        module=np.zeros(n, dtype=np.int64),
        swing_side=np.ones(n, dtype=np.int64),
        pose=pose,
        velocity=np.gradient(pose, t, axis=0) if n > 1 else np.zeros((n, 11)),
        acceleration=np.zeros((n, 11)),
        support=support,
        com_z=com_z,
    )


@pytest.fixture(scope="module")
def lab():
    return load_robot()


@pytest.fixture(scope="module")
def frames():
    return synthetic_frames()


# -- references written here, independent of the package's own orientation and FK ----------


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def feet_of(frames: Frames, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Left and right sole poses [x, y, z, roll, pitch, yaw] of frame ``i``: the swing
    foot is S's swing_* columns, the other one the support pose."""
    swing, support = frames.pose[i, 0:6], frames.support[i]
    return (swing, support) if frames.swing_side[i] > 0 else (support, swing)


def expected_body_rotation(frames: Frames, i: int, k_h: float) -> np.ndarray:
    """R_b of docs/method.md section 5, written out for frame ``i``:
    r = R_nd^T (r_cm - p_nd), r' = (0, K_H r_y, r_z), z'_b = r'/|r'|, x'_b = (1, 0, 0),
    y'_b = z'_b x x'_b, R_b = R_nd Rz(body_yaw) Ry(body_pitch) Rx(body_roll) [x' y' z']."""
    left, right = feet_of(frames, i)
    # ND: yaw = the direction of the sum of the two foot unit vectors (circular mean)
    psi = math.atan2(
        math.sin(left[5]) + math.sin(right[5]), math.cos(left[5]) + math.cos(right[5])
    )
    p_nd = np.array([0.5 * (left[0] + right[0]), 0.5 * (left[1] + right[1]), 0.0])
    r_cm = np.array([frames.pose[i, INDEX["com_x"]], frames.pose[i, INDEX["com_y"]], frames.com_z])
    r_nd = rot_z(psi)
    r = r_nd.T @ (r_cm - p_nd)
    r_proj = np.array([0.0, k_h * r[1], r[2]])
    z_b = r_proj / np.linalg.norm(r_proj)
    x_b = np.array([1.0, 0.0, 0.0])
    y_b = np.cross(z_b, x_b)
    initial = np.column_stack([x_b, y_b, z_b])
    roll, pitch, yaw = (frames.pose[i, INDEX[c]] for c in ("body_roll", "body_pitch", "body_yaw"))
    return r_nd @ rot_z(yaw) @ rot_y(pitch) @ rot_x(roll) @ initial


def sole_rotation(foot: np.ndarray) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll) of a sole pose [x, y, z, roll, pitch, yaw]."""
    return rot_z(foot[5]) @ rot_y(foot[4]) @ rot_x(foot[3])


def replay_qpos(robot, traj: JointTrajectory, i: int) -> np.ndarray:
    """MuJoCo ``qpos`` of frame ``i`` assembled by joint name (not with Robot.qpos); the
    joints IK does not move (arms, torso) keep the robot file's nominal stance."""
    model = robot.model
    q = robot.nominal_qpos.copy()
    free = model.jnt_qposadr[model.body(robot.base_body).jntadr[0]]
    q[free : free + 3] = traj.base_position[i]
    q[free + 3 : free + 7] = traj.base_quaternion[i]
    for name, value in zip(traj.joint_names, traj.joints[i], strict=True):
        q[model.joint(name).qposadr[0]] = value
    return q


def geodesic(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle of Ra Rb^T in [rad], from its trace."""
    return math.acos(min(1.0, max(-1.0, (np.trace(Ra @ Rb.T) - 1.0) / 2.0)))


def check_round_trip(robot, frames: Frames, traj: JointTrajectory, k_h: float) -> None:
    """A plain-MuJoCo forward-kinematics replay of the solved joints puts the soles, the
    whole-robot CoM and the base body on the targets of every frame, the base body on
    the orientation of method section 5 computed here; joints in range."""
    model = robot.model
    data = mujoco.MjData(model)
    soles = [model.site(SOLE_SITE[side]).id for side in ("left", "right")]
    base = model.body(robot.base_body).id
    for name, q in zip(traj.joint_names, traj.joints.T, strict=True):
        lo, hi = model.jnt_range[model.joint(name).id]
        assert lo <= q.min() and q.max() <= hi, name
    for i in range(len(frames)):
        data.qpos[:] = replay_qpos(robot, traj, i)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for site, foot in zip(soles, feet_of(frames, i), strict=True):
            np.testing.assert_allclose(data.site_xpos[site], foot[:3], atol=1e-6)
            assert geodesic(data.site_xmat[site].reshape(3, 3), sole_rotation(foot)) < 1e-6
        com = [frames.pose[i, INDEX["com_x"]], frames.pose[i, INDEX["com_y"]], frames.com_z]
        np.testing.assert_allclose(data.subtree_com[0], com, atol=1e-6)
        rb = expected_body_rotation(frames, i, k_h)
        assert geodesic(data.xmat[base].reshape(3, 3), rb) < 1e-6, i


@pytest.mark.parametrize("method", ["newton", "analytic"])
def test_round_trip_synthetic(lab, frames, method):
    traj = WholeBodyIK(lab, method=method).solve_frames(frames, K_H)
    check_round_trip(lab, frames, traj, K_H)
    assert traj.iterations.max() <= 6
    assert traj.residual.max() < 1e-9
    assert set(traj.method) == {method}
    # knees stay bent (docs/method.md §11)
    assert traj.joints[:, 3].min() > 0.3 and traj.joints[:, 9].min() > 0.3


def test_round_trip_turning_step(lab):
    f = synthetic_frames(swing_yaw=0.2)
    traj = WholeBodyIK(lab).solve_frames(f, 1.0)
    check_round_trip(lab, f, traj, 1.0)


def test_analytic_fast_path_matches_newton(lab, frames):
    a = WholeBodyIK(lab, method="analytic").solve_frames(frames, K_H)
    b = WholeBodyIK(lab, method="newton").solve_frames(frames, K_H)
    np.testing.assert_allclose(a.joints, b.joints, atol=1e-7)
    np.testing.assert_allclose(a.base_position, b.base_position, atol=1e-8)
    np.testing.assert_allclose(
        np.abs(np.sum(a.base_quaternion * b.base_quaternion, axis=1)), 1.0, atol=1e-12
    )


def test_paper_walk_round_trip(lab):
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.gait.walk import plan_walk

    frames = plan_walk(load_preset("paper"), steps=10).frames()  # every frame at 100 Hz
    traj = WholeBodyIK(lab).solve_frames(frames, K_H)
    check_round_trip(lab, frames, traj, K_H)
    knees = traj.joints[:, [3, 9]]
    assert knees.min() > 0.4 and knees.max() < 1.3


def test_jacobian_matches_finite_differences(lab):
    ik = WholeBodyIK(lab, method="newton")
    rng = np.random.default_rng(3)
    q = lab.nominal_qpos.copy()
    q[lab.qpos_adr] += rng.uniform(-0.2, 0.2, 12)
    a = lab.base_qpos_adr
    q[a + 3 : a + 7] = [0.98, 0.05, -0.1, 0.12]
    q[a + 3 : a + 7] /= np.linalg.norm(q[a + 3 : a + 7])
    targets = _targets_of_pose(lab, q)
    J = ik.jacobian(q)
    h = 1e-6
    fd = np.empty((18, 18))
    for k, col in enumerate(ik.columns):
        dq = np.zeros(lab.model.nv)
        dq[col] = h
        qp, qm = q.copy(), q.copy()
        mujoco.mj_integratePos(lab.model, qp, dq, 1.0)
        mujoco.mj_integratePos(lab.model, qm, dq, -1.0)
        fd[:, k] = (ik.residual(qp, targets) - ik.residual(qm, targets)) / (2 * h)
    # at e(q) = 0 the derivative of the task error is exactly -J
    np.testing.assert_allclose(-fd, J, atol=1e-6)
    assert np.linalg.matrix_rank(J) == 18


def test_unreachable_swing_foot_raises(lab, frames):
    f = synthetic_frames()
    f.pose[120:, INDEX["swing_x"]] += 2.0  # swing foot 2 m away
    for method in ("newton", "auto"):
        with pytest.raises(UnreachablePoseError) as exc:
            WholeBodyIK(lab, method=method).solve_frames(f, K_H)
        err = exc.value
        assert err.time == pytest.approx(f.t[120])
        assert err.residual > 1e-3
        msg = str(err)
        assert "\n" not in msg and "t = 2.4000 s" in msg and "left sole" in msg


def test_the_fast_path_alone_says_which_sole_is_out_of_reach(lab):
    """``method="analytic"`` has no Newton to fall back on: a swing foot 2 m away is
    refused at its first frame, naming the leg whose closed form has no solution."""
    f = synthetic_frames()
    f.pose[120:, INDEX["swing_x"]] += 2.0  # the left foot swings
    with pytest.raises(UnreachablePoseError) as exc:
        WholeBodyIK(lab, method="analytic").solve_frames(f, K_H)
    assert exc.value.time == pytest.approx(f.t[120])
    assert str(exc.value).endswith(": analytic legs: left sole out of the leg's reach")


def test_the_fast_path_gets_exactly_max_iterations(lab):
    """As Newton's: a frame whose CoM the fast path meets in k iterations from the nominal
    stance is solved with ``max_iterations = k`` and, with the fast path alone, refused
    with k - 1, the error giving the CoM error left and the count; ``auto`` then tries
    Newton."""
    targets = _targets_of_pose(lab, _bent_pose(lab))
    k = WholeBodyIK(lab, method="analytic").solve_frame(0.0, targets).iterations
    assert k >= 2
    sol = WholeBodyIK(lab, method="analytic", max_iterations=k).solve_frame(0.0, targets)
    assert sol.iterations == k and sol.residual < 1e-10 and sol.method == "analytic"
    with pytest.raises(UnreachablePoseError) as err:
        WholeBodyIK(lab, method="analytic", max_iterations=k - 1).solve_frame(0.75, targets)
    assert err.value.time == 0.75 and 1e-10 < err.value.residual < 1e-2
    assert err.value.target == targets.describe()
    assert str(err.value).endswith(
        f": analytic legs: the CoM did not converge in {k - 1} iterations (tol 1e-10)"
    )
    # "auto" falls back on Newton, which needs more than k - 1 iterations from the stance
    with pytest.raises(UnreachablePoseError, match=f"Newton IK did not converge in {k - 1} "):
        WholeBodyIK(lab, method="auto", max_iterations=k - 1).solve_frame(0.75, targets)


@pytest.mark.parametrize("rate", [50.0, 100.0])
def test_the_fast_path_converges_in_three_iterations_with_broyden_updates(lab, rate):
    """The fast path solves c(p) = c* for the base position p with Broyden's method: the
    inverse Jacobian from central differences at the walk's start, then a secant update
    every iteration, carried from frame to frame. From a start extrapolated to O(h^2),
    the update's superlinear convergence reaches 1e-10 in at most three iterations on the
    synthetic step; with the Jacobian frozen (no update, or a wrong one) convergence is
    linear and frames take four or five."""
    traj = WholeBodyIK(lab, method="analytic").solve_frames(synthetic_frames(rate=rate), K_H)
    assert set(traj.method) == {"analytic"}
    assert traj.iterations.max() <= 3
    assert (traj.iterations >= 2).mean() > 0.5  # most frames move: the test has teeth


@pytest.mark.parametrize("method", ["auto", "newton"])
def test_a_joint_out_of_range_is_named_with_the_frame_its_value_and_its_range(
    tmp_path, frames, method
):
    """The right knee's range cut to [0.95, 2.3] rad (the nominal stance's 1 rad inside
    it; the step starts with the knee at 0.935 rad): the first frame is refused, naming the right knee (the tenth column, not the first), the
    value that a solver with the limits relaxed finds there, the range and the frame's
    targets and residual; the solver then starts again from the stance."""
    robot = _lab_with(
        tmp_path,
        '<joint name="right_knee" axis="0 1 0" range="0 2.3"/>',
        '<joint name="right_knee" axis="0 1 0" range="0.95 2.3"/>',
    )
    few = frames.slice(frames.t < 0.1)
    relaxed = WholeBodyIK(robot, limit_tolerance=10.0, method=method).solve_frames(few, K_H)
    knee = relaxed.joints[0, 9]
    assert knee < 0.95 and relaxed.method[0] == ("analytic" if method == "auto" else method)
    ik = WholeBodyIK(robot, method=method)
    with pytest.raises(UnreachablePoseError) as err:
        ik.solve_frames(few, K_H)
    assert err.value.time == few.t[0]
    assert err.value.target == ik.targets_of(few, K_H)[0].describe()
    assert err.value.residual == relaxed.residual[0]
    assert str(err.value).endswith(
        f": joint right_knee = {knee:.4f} rad is outside its range [0.9500, 2.3000] rad"
    )
    np.testing.assert_array_equal(ik.qpos, robot.nominal_qpos)


def test_an_unknown_method_is_a_one_line_error():
    from harmonic_gait.exceptions import ConfigError

    with pytest.raises(ConfigError) as err:
        WholeBodyIK(load_robot(), method="exact")  # type: ignore[arg-type]
    assert str(err.value) == ("<library call>: method = 'exact': 'auto', 'newton' or 'analytic'")


def test_joint_limit_violation_raises(lab):
    f = synthetic_frames(swing_yaw=1.4)  # hip yaw 0.7 rad, beyond its range of 0.6 rad
    with pytest.raises(UnreachablePoseError, match=r"left_hip_yaw = .* outside its range"):
        WholeBodyIK(lab).solve_frames(f, K_H)


def test_solver_recovers_after_an_error(lab, frames):
    ik = WholeBodyIK(lab)
    bad = synthetic_frames()
    bad.pose[:, INDEX["com_x"]] += 3.0
    with pytest.raises(UnreachablePoseError):
        ik.solve_frames(bad, K_H)
    traj = ik.solve_frames(frames, K_H)
    assert traj.residual.max() < 1e-9


def test_joint_velocities_are_the_derivative_of_the_ik_solution(lab):
    """The trajectory's joint velocities equal a central difference of the IK solved
    afresh at t +- h (an independent derivative, not the same gradient call)."""
    rate = 200.0
    frames = synthetic_frames(rate=rate)
    traj = WholeBodyIK(lab).solve_frames(frames, K_H)
    h = 1e-4
    ahead = WholeBodyIK(lab).solve_frames(synthetic_frames(t=frames.t + h), K_H)
    behind = WholeBodyIK(lab).solve_frames(synthetic_frames(t=frames.t - h), K_H)
    derivative = (ahead.joints - behind.joints) / (2 * h)
    assert np.abs(derivative).max() > 0.5  # the legs really move
    # second-order differences over 1/rate: error ~ (1/rate)^2 / 3 x third derivative
    # (< 100 rad/s^3 on this module), ~1e-3 rad/s; a wrong time step is off by its factor.
    # Next to a window edge of synthetic_frames the acceleration jumps: leave those out.
    edges = np.array([0.0, 0.5, 2.25, 2.48, 2.5, 2.75, 3.25, 4.0, 4.5])
    smooth = np.min(np.abs(frames.t[:, None] - edges), axis=1) > 1.01 / rate
    np.testing.assert_allclose(
        traj.joint_velocities[smooth], derivative[smooth], rtol=0, atol=2e-3
    )
    # at the edges themselves the error is first order, ~ jump x (1/rate) / 4
    np.testing.assert_allclose(traj.joint_velocities, derivative, rtol=0, atol=2e-2)


def test_batches_of_one_two_and_three_frames_and_what_a_trajectory_records(lab):
    """Joint velocities of short batches by hand: zero for one frame, the forward
    difference for two, the second-order one-sided differences at both ends of three
    (numpy's ``edge_order=2``: (-3 q0 + 4 q1 - q2) / 2h and its mirror); the trajectory
    keeps the frames' times, the robot's name and joint roles, ``k_h`` and the solve time."""
    frames = synthetic_frames(t=np.array([2.5, 2.6, 2.7]))
    solved = [
        WholeBodyIK(lab).solve_frames(frames.slice(np.arange(3) < n), K_H) for n in (1, 2, 3)
    ]
    q = solved[2].joints
    for n, traj in zip((1, 2, 3), solved, strict=True):
        assert len(traj) == n and traj.joints.shape == (n, 12)
        np.testing.assert_allclose(traj.joints, q[:n], atol=1e-12)  # warm starts alike
        np.testing.assert_array_equal(traj.t, frames.t[:n])
        assert traj.robot == lab.name and traj.joint_roles == lab.joint_roles
        assert traj.joint_names == lab.joint_names
        assert traj.meta["k_h"] == K_H and 0.0 < traj.meta["solve_seconds"] < 60.0
    assert solved[0].joint_velocities.shape == (1, 12)
    np.testing.assert_array_equal(solved[0].joint_velocities, 0.0)
    h = 0.1
    forward = (q[1] - q[0]) / h
    np.testing.assert_allclose(solved[1].joint_velocities, [forward, forward], atol=1e-9)
    first = (-3 * q[0] + 4 * q[1] - q[2]) / (2 * h)
    last = (q[0] - 4 * q[1] + 3 * q[2]) / (2 * h)
    middle = (q[2] - q[0]) / (2 * h)
    np.testing.assert_allclose(solved[2].joint_velocities, [first, middle, last], atol=1e-9)
    assert np.abs(middle).max() > 0.1  # the legs move between these frames


def test_a_frame_s_full_qpos_is_the_one_assembled_by_joint_name(lab, frames):
    """``JointTrajectory.qpos`` against ``replay_qpos`` of this file (the free joint's
    address and each joint's own address looked up by name), on three frames."""
    traj = WholeBodyIK(lab).solve_frames(frames.slice(np.arange(len(frames)) % 100 == 0), K_H)
    for i in range(len(traj)):
        np.testing.assert_array_equal(traj.qpos(lab, i), replay_qpos(lab, traj, i))
    assert not np.array_equal(traj.qpos(lab, 0), traj.qpos(lab, 2))


def test_soles_tilted_in_roll_and_pitch_are_met(lab):
    """Sole targets with roll and pitch (a support foot on a slope, a swing foot toeing
    down) of distinct sizes, so that no angle can stand in for another: the replayed
    soles meet Rz(yaw) Ry(pitch) Rx(roll), written in this file."""
    f = synthetic_frames(rate=10, swing_yaw=0.2)
    f.support[:, 3], f.support[:, 4] = 0.05, -0.08
    f.pose[:, INDEX["swing_roll"]] = 0.03
    f.pose[:, INDEX["swing_pitch"]] = 0.11
    for method in ("newton", "analytic"):
        traj = WholeBodyIK(lab, method=method).solve_frames(f, K_H)
        check_round_trip(lab, f, traj, K_H)


def test_each_batch_starts_from_the_stance_unless_told_to_go_on(lab, frames):
    """``solve_frames`` resets the warm start by default: a second batch on the same
    solver is solved as by a fresh one, iteration for iteration; with ``reset=False`` it
    starts from the first batch's last solution. ``method`` overrides the solver's own
    for that call only."""
    first = frames.slice(frames.t < 1.0)
    second = frames.slice(frames.t >= 3.0)
    ik = WholeBodyIK(lab)
    ik.solve_frames(first, K_H)
    again = ik.solve_frames(second, K_H)
    fresh = WholeBodyIK(lab).solve_frames(second, K_H)
    np.testing.assert_array_equal(again.iterations, fresh.iterations)
    np.testing.assert_array_equal(again.joints, fresh.joints)
    ik.solve_frames(first, K_H)
    going_on = ik.solve_frames(second, K_H, reset=False)
    # reset(qpos) starts from the pose given, reset() from the stance
    ik.reset(going_on.qpos(lab, 0))
    np.testing.assert_array_equal(ik.qpos, going_on.qpos(lab, 0))
    assert ik.solve_frame(0.0, ik.targets_of(second, K_H)[0]).iterations == 0
    ik.reset()
    np.testing.assert_array_equal(ik.qpos, lab.nominal_qpos)
    assert going_on.iterations[0] != fresh.iterations[0]
    np.testing.assert_allclose(going_on.joints, fresh.joints, atol=1e-8)
    newton = ik.solve_frames(second, K_H, method="newton")
    assert set(newton.method) == {"newton"} and set(fresh.method) == {"analytic"}
    assert set(ik.solve_frames(second, K_H).method) == {"analytic"}
    assert fresh.iterations.dtype == np.int64


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_save_and_load_round_trip_field_by_field(lab, frames, tmp_path, suffix):
    traj = WholeBodyIK(lab).solve_frames(frames.slice(np.arange(len(frames)) < 20), K_H)
    path = traj.save(tmp_path / f"traj{suffix}")
    back = JointTrajectory.load(path)
    # 10 significant digits in CSV, exact in NPZ
    tol = {"rtol": 1e-9, "atol": 1e-12} if suffix == ".csv" else {"rtol": 0, "atol": 0}
    for name in ("t", "base_position", "base_quaternion", "joints", "joint_velocities"):
        np.testing.assert_allclose(getattr(back, name), getattr(traj, name), **tol, err_msg=name)
    np.testing.assert_allclose(back.residual, traj.residual, rtol=1e-9, atol=0)
    np.testing.assert_array_equal(back.iterations, traj.iterations)
    assert back.joint_names == traj.joint_names == lab.joint_names
    assert back.method == traj.method and len(back.method) == 20
    if suffix == ".npz":  # NPZ keeps everything; CSV keeps the per-frame fields only
        assert back.robot == traj.robot == "lab_biped"
        assert back.meta == traj.meta and back.meta["k_h"] == K_H
        assert back.joint_roles == traj.joint_roles == lab.joint_roles
        chain = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
        assert lab.joint_roles == chain + chain
    else:
        header = path.read_text().splitlines()[0].split(",")
        base = ["base_x", "base_y", "base_z", "base_qw", "base_qx", "base_qy", "base_qz"]
        assert header[:8] == ["t", *base]
        assert header[8:20] == list(lab.joint_names)
        assert header[20:32] == [f"d_{name}" for name in lab.joint_names]
        assert header[32:] == ["iterations", "residual", "method"]


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_a_trajectory_without_methods_or_roles_round_trips_without_them(
    lab, frames, tmp_path, suffix
):
    """A trajectory built without per-frame methods (and an NPZ of a version without
    joint roles) loads with none, not with empty strings; ``meta`` values JSON cannot
    hold are kept as their text."""
    import dataclasses

    traj = WholeBodyIK(lab).solve_frames(frames.slice(np.arange(len(frames)) < 5), K_H)
    bare = dataclasses.replace(traj, method=(), meta={"source": tmp_path / "g.toml"})
    back = JointTrajectory.load(bare.save(tmp_path / f"bare{suffix}"))
    assert back.method == () and len(back) == 5
    if suffix == ".npz":
        assert back.meta == {"source": str(tmp_path / "g.toml")}
        with np.load(tmp_path / "bare.npz") as z:
            older = {k: z[k] for k in z.files if k != "joint_roles"}
        np.savez(tmp_path / "older.npz", **older)
        old = JointTrajectory.load(tmp_path / "older.npz")
        assert old.joint_roles == () and old.joint_names == lab.joint_names


def test_loading_a_csv_without_the_diagnostics_names_the_file(lab, frames, tmp_path):
    from harmonic_gait.exceptions import ConfigError

    allowed = (
        "a joint trajectory CSV written by hgait ik: t, 7 base columns, 12 joints, "
        "12 joint velocities, iterations, residual, method"
    )
    traj = WholeBodyIK(lab).solve_frames(frames.slice(np.arange(len(frames)) < 3), K_H)
    good = traj.save(tmp_path / "good.csv").read_text()
    renamed = good.replace(",residual,", ",res,", 1)  # as many columns, one misnamed
    header = good.splitlines()[0].split(",")
    short = ",".join(header[:28] + header[32:]) + "\n"  # the diagnostics, 4 columns short
    for name, text, value in [
        ("old.csv", "t,base_x\n0.0,1.0\n", "t,base_x,..."),
        ("empty.csv", "", "(empty file)"),
        ("renamed.csv", renamed, "t,base_x,base_y,..."),
        ("short.csv", short, "t,base_x,base_y,..."),
    ]:
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(ConfigError) as err:
            JointTrajectory.load(path)
        got = (err.value.source, err.value.field, err.value.value, err.value.allowed)
        assert got == (str(path), "header", value, allowed), name


def _lab_with(tmp_path, old: str, new: str, *, robot_file: tuple[str, str] | None = None):
    """The laboratory biped with one line of its MJCF replaced (and, given, one text of
    its robot file)."""
    xml = (ROBOTS_DIR / "lab_biped.xml").read_text()
    assert xml.count(old) == 1
    (tmp_path / "changed.xml").write_text(xml.replace(old, new))
    toml = (ROBOTS_DIR / "lab_biped.toml").read_text().replace('"lab_biped.xml"', '"changed.xml"')
    if robot_file is not None:
        assert robot_file[0] in toml
        toml = toml.replace(*robot_file)
    (tmp_path / "changed.toml").write_text(toml)
    return load_robot(tmp_path / "changed.toml")


def mirrored_knee_robot(tmp_path):
    """The lab biped with its right knee axis mirrored (-y, range [-2.3, 0]) and a
    nominal stance bending that knee the same way (negative angle)."""
    return _lab_with(
        tmp_path,
        '<joint name="right_knee" axis="0 1 0" range="0 2.3"/>',
        '<joint name="right_knee" axis="0 -1 0" range="-2.3 0"/>',
        robot_file=(
            'foot_body = "right_foot"',
            'foot_body = "right_foot"\nnominal = [0.0, 0.0, -0.5, -1.0, -0.5, 0.0]',
        ),
    )


def test_fast_path_on_a_robot_with_a_mirrored_right_knee(lab, frames, tmp_path):
    robot = mirrored_knee_robot(tmp_path)
    fast = WholeBodyIK(robot, method="analytic")
    assert fast.analytic is not None and fast.analytic_unfit == ""
    a = fast.solve_frames(frames, K_H)
    b = WholeBodyIK(robot, method="newton").solve_frames(frames, K_H)
    assert set(a.method) == {"analytic"}
    np.testing.assert_allclose(a.joints, b.joints, atol=1e-7)
    np.testing.assert_allclose(a.base_position, b.base_position, atol=1e-8)
    check_round_trip(robot, frames, a, K_H)
    # the mirrored knee bends the same way as the original one: the opposite angle
    original = WholeBodyIK(lab, method="newton").solve_frames(frames, K_H)
    np.testing.assert_allclose(a.joints[:, 9], -original.joints[:, 9], atol=1e-7)
    assert a.joints[:, 9].max() < -0.3


def test_a_leg_the_closed_form_does_not_fit_says_why(tmp_path, caplog):
    from harmonic_gait.exceptions import ConfigError
    from harmonic_gait.robot.ik import AnalyticLegs

    # the skewed knee axis is nearest to z: its role is given, not derived from the axis
    roles = '["hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll"]'
    robot = _lab_with(
        tmp_path,
        '<joint name="right_knee" axis="0 1 0"',
        '<joint name="right_knee" axis="0 0.6 0.8"',
        robot_file=("[legs.right]\n", f"[legs.right]\nroles = {roles}\n"),
    )
    legs, reason = AnalyticLegs.build(robot)
    assert legs is None and reason.startswith("right leg: joint axes")
    with caplog.at_level(logging.INFO, logger="harmonic_gait.robot.ik"):
        assert AnalyticLegs.from_robot(robot) is None
    assert [r.getMessage() for r in caplog.records] == [
        f"{robot.name}: no analytic fast path: {reason}"
    ]
    # from_robot hands its tolerance and sample count to build: a tolerance of 1 m lets
    # the skewed axis through to the random configurations, which catch it; none of
    # them, and the skewed leg passes
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="harmonic_gait.robot.ik"):
        assert AnalyticLegs.from_robot(robot, tol=1.0) is None
    (record,) = caplog.records
    head = f"{robot.name}: no analytic fast path: right leg: the closed form does not give "
    assert record.getMessage().startswith(head + "back the joints [")
    assert record.getMessage().endswith("] rad")
    caplog.clear()
    legs = AnalyticLegs.from_robot(robot, tol=1.0, samples=0)
    assert legs is not None
    assert not caplog.records  # a fit is not logged
    # the joints the message gives are a real counterexample: six angles to 4 decimals,
    # inside the right leg's ranges, the knee bent; put on the robot (base at rest),
    # the closed form does not give them back
    joints = json.loads(record.getMessage()[len(head + "back the joints ") : -len(" rad")])
    assert len(joints) == 6 and joints == [round(v, 4) for v in joints]
    lo, hi = robot.joint_range[6:].T
    assert np.all(lo - 1e-4 <= joints) and np.all(np.asarray(joints) <= hi + 1e-4)
    assert joints[3] >= 0.2
    q = robot.nominal_qpos.copy()
    q[robot.qpos_adr[6:]] = joints
    d = mujoco.MjData(robot.model)
    d.qpos[:] = q
    mujoco.mj_kinematics(robot.model, d)
    sole = robot.sole_site_ids[1]
    back = legs.leg(
        1,
        d.xpos[robot.base_body_id],
        d.xmat[robot.base_body_id].reshape(3, 3),
        d.site_xpos[sole],
        d.site_xmat[sole].reshape(3, 3),
    )
    assert back is None or not np.allclose(back, joints, atol=1e-3)
    with pytest.raises(ConfigError) as err:
        WholeBodyIK(robot, method="analytic")
    assert str(err.value) == (
        f"{robot.path}: legs = 'analytic': the analytic fast path needs intersecting hip "
        "and ankle axes on a straight leg (yaw, roll, pitch, knee, pitch, roll) "
        f"({reason}); use method='newton'"
    )
    assert WholeBodyIK(robot).analytic_unfit == reason
    newton = WholeBodyIK(load_robot(), method="newton")
    assert newton.analytic is None and newton.analytic_unfit == "not tried (method='newton')"


def _zero_pose_points(robot, side: str):
    """Hip point, ankle point, sole centre and sole frame of one leg at zero joint angles,
    base at the origin, from MuJoCo's joint anchors and site (not the package's geometry)."""
    m = robot.model
    d = mujoco.MjData(m)
    q = robot.nominal_qpos.copy()
    a = robot.base_qpos_adr
    q[a : a + 7] = (0, 0, 0, 1, 0, 0, 0)
    q[robot.qpos_adr] = 0.0
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    hip = d.xanchor[m.joint(f"{side}_hip_yaw").id].copy()
    ankle = d.xanchor[m.joint(f"{side}_ankle_pitch").id].copy()
    site = m.site(SOLE_SITE[side]).id
    return hip, ankle, d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()


def test_the_closed_form_leg_reaches_to_the_leg_length_and_no_further(lab):
    """The left ankle put straight below the hip, the sole level: the laboratory biped's
    thigh and shank are 0.5 m each, so the closed form has a solution up to 1 m, which
    forward kinematics puts back on the target, and none beyond (cos q4 > 1: the law
    of cosines has no angle), also where cos q4 would be below 2."""
    from harmonic_gait.robot.ik import AnalyticLegs

    legs = AnalyticLegs.from_robot(lab)
    hip, ankle, sole, sole_rotation = _zero_pose_points(lab, "left")
    base = np.zeros(3), np.eye(3)
    for length in (0.6, 0.9, 0.999):
        target = hip + (0.0, 0.0, -length) + (sole - ankle)
        joints = legs.leg(0, *base, target, sole_rotation)
        assert joints is not None
        q = lab.nominal_qpos.copy()
        a = lab.base_qpos_adr
        q[a : a + 7] = (0, 0, 0, 1, 0, 0, 0)
        q[lab.qpos_adr[:6]] = joints
        kin = lab.forward(q)
        np.testing.assert_allclose(kin.left_sole_position, target, atol=1e-9)
        cos_knee = (length**2 - 0.5) / 0.5  # |r|^2 - A^2 - B^2 over 2AB, A = B = 0.5
        assert joints[3] == pytest.approx(math.acos(cos_knee), abs=1e-9)
    for length in (1.001, 1.05, 1.2):  # cos q4 = 1.004, 1.205, 1.88
        assert (
            legs.leg(0, *base, hip + (0.0, 0.0, -length) + (sole - ankle), sole_rotation) is None
        )


@pytest.mark.parametrize("roll", [1.2, -1.2, 0.3])
def test_the_closed_form_gives_back_ankle_rolls_past_sixty_degrees(lab, roll):
    """The ankle roll comes from atan2(r_y, r_z), wrapped into (-pi/2, pi/2]: forward
    kinematics of a pose with the ankle rolled 1.2 rad either way (past its range; the
    closed form does not know ranges) and every other joint bent is given back."""
    from harmonic_gait.robot.ik import AnalyticLegs

    legs = AnalyticLegs.from_robot(lab)
    q = lab.nominal_qpos.copy()
    want = np.array([0.2, -0.1, -0.6, 1.1, -0.3, roll])
    q[lab.qpos_adr[6:]] = want
    d = mujoco.MjData(lab.model)
    d.qpos[:] = q
    mujoco.mj_kinematics(lab.model, d)
    b, sole = lab.base_body_id, lab.model.site(SOLE_SITE["right"]).id
    got = legs.leg(
        1,
        d.xpos[b],
        d.xmat[b].reshape(3, 3),
        d.site_xpos[sole],
        d.site_xmat[sole].reshape(3, 3),
    )
    np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize(
    ("old", "new", "why"),
    [
        (  # the ankle roll axis 2 cm below the pitch axis: the ankle axes do not meet
            '<joint name="right_ankle_roll" axis="1 0 0"',
            '<joint name="right_ankle_roll" axis="1 0 0" pos="0 0 -0.02"',
            "right leg: hip or ankle axes do not intersect, or the knee is not between them",
        ),
        (  # the knee 3 cm off the line from hip to ankle (and the ankle with it)
            '<body name="right_shank" pos="0 0 -0.5">',
            '<body name="right_shank" pos="0.03 0 -0.5">',
            "right leg: hip or ankle axes do not intersect, or the knee is not between them",
        ),
        (  # the knee axis moved up to the hip: no thigh
            '<joint name="right_knee" axis="0 1 0" range="0 2.3"/>',
            '<joint name="right_knee" axis="0 1 0" range="0 2.3" pos="0 0 0.5"/>',
            "right leg: the knee is not below the hip and above the ankle at zero angles",
        ),
    ],
)
def test_a_leg_whose_axes_do_not_fit_the_closed_form_says_how(tmp_path, old, new, why):
    """Each geometric condition of the closed form (class docstring), broken on the right
    leg alone: the reason names it, and ``auto`` solves with Newton."""
    from harmonic_gait.robot.ik import AnalyticLegs

    robot = _lab_with(tmp_path, old, new)
    assert AnalyticLegs.build(robot) == (None, why)
    ik = WholeBodyIK(robot)
    assert ik.analytic is None and ik.analytic_unfit == why


# -- bring your own robot: Talos ----------------------------------------------------------


@pytest.fixture(scope="module")
def talos():
    # example-robot-data is a test dependency (pyproject [test]): missing, this fails
    return load_robot(ROBOTS_DIR / "talos.toml")


def talos_frames(robot) -> Frames:
    """The synthetic module scaled to Talos: hips 0.17 m apart, smaller step."""
    half = 0.5 * (
        robot.forward(robot.nominal_qpos).left_sole_position[1]
        - robot.forward(robot.nominal_qpos).right_sole_position[1]
    )
    return synthetic_frames(
        half_width=half, step=0.15, lift=0.03, shift=0.07, com_z=robot.com_height, rate=25
    )


@pytest.mark.parametrize("method", ["newton", "auto"])
def test_talos_round_trip(talos, method):
    f = talos_frames(talos)
    ik = WholeBodyIK(talos, method=method)
    traj = ik.solve_frames(f, K_H)
    check_round_trip(talos, f, traj, K_H)
    if method == "auto":
        assert ik.analytic is not None  # Talos' legs fit the closed form too
    assert traj.joints[:, 3].min() > 0.2


def test_talos_unreachable(talos):
    f = talos_frames(talos)
    f.pose[60:, INDEX["swing_z"]] += 1.0
    with pytest.raises(UnreachablePoseError, match=r"t = 2\.4000 s"):
        WholeBodyIK(talos).solve_frames(f, K_H)


def test_talos_round_trip_on_a_generated_walk_scaled_to_it(talos):
    """The gait generator's walk with the paper's shape, scaled to Talos (0.85 m CoM,
    0.15 m steps, its own hip spacing), through IK and back by forward kinematics."""
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.gait.walk import plan_walk

    nominal = talos.forward(talos.nominal_qpos)
    spacing = float(nominal.left_sole_position[1] - nominal.right_sole_position[1])
    gait = load_preset(
        "paper",
        {
            "com_height": talos.com_height,
            "step_length": 0.15,
            "foot_spacing": spacing,
            "com_shift": spacing - 0.06,
            "lift_height": 0.03,
            "speed": 0.05,
            "foot_width": 0.1,
        },
    )
    frames = plan_walk(gait, steps=3).frames(rate=25)
    traj = WholeBodyIK(talos).solve_frames(frames, gait.gait.k_h)
    check_round_trip(talos, frames, traj, gait.gait.k_h)


def _targets_of_pose(robot, q: np.ndarray, shift=(0.0, 0.0, 0.0)) -> FrameTargets:
    """The targets that the pose ``q`` (full qpos) meets, moved by ``shift`` [m]."""
    kin = robot.forward(q)
    d = np.asarray(shift)
    return FrameTargets(
        left_position=kin.left_sole_position + d,
        left_rotation=kin.left_sole_rotation,
        right_position=kin.right_sole_position + d,
        right_rotation=kin.right_sole_rotation,
        com=kin.com + d,
        body_rotation=kin.base_rotation,
    )


def _bent_pose(lab) -> np.ndarray:
    q = lab.nominal_qpos.copy()
    q[lab.qpos_adr] += np.random.default_rng(5).uniform(-0.15, 0.15, 12)
    return q


def test_newton_warm_start_moves_the_base_with_the_com_target(lab):
    """Newton from the last solution, its base moved by the CoM target's change: the same
    frame again, and then that frame translated as a whole, start on their exact
    solutions and take no iteration; from the nominal stance the frame takes several."""
    targets = _targets_of_pose(lab, _bent_pose(lab))
    ik = WholeBodyIK(lab, method="newton")
    first = ik.solve_frame(0.0, targets)
    assert first.iterations >= 3
    assert ik.solve_frame(0.01, targets).iterations == 0
    q_before = ik.qpos.copy()
    moved = ik.solve_frame(0.02, _targets_of_pose(lab, q_before, (0.1, -0.05, 0.02)))
    assert moved.iterations == 0 and moved.residual < ik.tol
    a = lab.base_qpos_adr
    np.testing.assert_allclose(ik.qpos[a : a + 3] - q_before[a : a + 3], [0.1, -0.05, 0.02])


def test_newton_gets_exactly_max_iterations(lab):
    """A frame that needs k Newton iterations from the nominal stance converges with
    ``max_iterations = k`` and is refused with k - 1, the error naming the frame's time,
    its targets and the count."""
    targets = _targets_of_pose(lab, _bent_pose(lab))
    k = WholeBodyIK(lab, method="newton").solve_frame(0.0, targets).iterations
    assert k >= 3
    sol = WholeBodyIK(lab, method="newton", max_iterations=k).solve_frame(0.0, targets)
    assert sol.iterations == k and sol.residual < 1e-10
    short = WholeBodyIK(lab, method="newton", max_iterations=k - 1)
    with pytest.raises(UnreachablePoseError) as err:
        short.solve_frame(1.25, targets)
    assert err.value.time == 1.25 and err.value.target == targets.describe()
    assert err.value.residual > 1e-10
    assert str(err.value).endswith(
        f": Newton IK did not converge in {k - 1} iterations (tol 1e-10)"
    )
    # the failed solve left no warm start behind: the next call starts from the stance
    np.testing.assert_array_equal(short.qpos, lab.nominal_qpos)


def test_targets_are_described_coordinate_by_coordinate():
    targets = FrameTargets(
        left_position=np.array([0.1, 0.2, 0.3]),
        left_rotation=np.eye(3),
        right_position=np.array([-0.4, -0.5, -0.6]),
        right_rotation=np.eye(3),
        com=np.array([0.7, 0.8, 1.2345]),
        body_rotation=np.eye(3),
    )
    assert targets.describe() == (
        "left sole (0.100, 0.200, 0.300) m, right sole (-0.400, -0.500, -0.600) m, "
        "CoM (0.700, 0.800, 1.234) m"
    )


def test_rotation_angle_is_the_geodesic_distance_scipy_gives():
    """Batched over (n, 3, 3): the angle of R_a R_b^T against SciPy's rotation
    magnitude, on random pairs, a pair at 0, one at 3 rad and one half a turn apart."""
    from scipy.spatial.transform import Rotation

    from harmonic_gait.robot.ik import rotation_angle

    rng = np.random.default_rng(11)
    rb = Rotation.random(6, random_state=rng)
    axes = rng.normal(size=(6, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = np.array([0.3, 1.0, 2.0, 0.0, 3.0, math.pi])
    ra = Rotation.from_rotvec(axes * angles[:, None]) * rb
    got = rotation_angle(ra.as_matrix(), rb.as_matrix())
    assert got.shape == (6,)
    np.testing.assert_allclose(got, angles, atol=1e-7)
    np.testing.assert_allclose(got, (ra * rb.inv()).magnitude(), atol=1e-7)
    assert rotation_angle(np.eye(3), np.eye(3)) == 0.0


def test_solve_ik_is_the_solver_in_one_call(lab, frames):
    from harmonic_gait.robot.ik import solve_ik

    few = frames.slice(np.arange(len(frames)) < 4)
    one = solve_ik(lab, few, K_H, method="newton")
    ref = WholeBodyIK(lab, method="newton").solve_frames(few, K_H)
    np.testing.assert_array_equal(one.joints, ref.joints)
    assert one.method == ("newton",) * 4


@pytest.mark.parametrize(("spread", "limited"), [(0.02, False), (0.5, True)])
def test_a_newton_step_is_the_jacobian_step_cut_to_max_step(lab, spread, limited):
    """One Newton iteration against the same step built by hand from the public residual
    and Jacobian at the start (the nominal stance turned to the body target): the step
    J^-1 e, scaled so that no unknown moves more than ``max_step`` when one would; the
    refused solve reports the residual after it."""
    q = lab.nominal_qpos.copy()
    q[lab.qpos_adr] += np.random.default_rng(8).uniform(-spread, spread, 12)
    targets = _targets_of_pose(lab, q, (0.03, -0.02, 0.01))
    ref = WholeBodyIK(lab, method="newton")
    q0 = lab.nominal_qpos.copy()
    a = lab.base_qpos_adr
    mujoco.mju_mat2Quat(q0[a + 3 : a + 7], targets.body_rotation.reshape(-1))
    step = np.linalg.solve(ref.jacobian(q0), ref.residual(q0, targets))
    big = np.max(np.abs(step))
    assert (big > ref.max_step) == limited
    dq = np.zeros(lab.model.nv)
    dq[ref.columns] = step * min(1.0, ref.max_step / big)
    q1 = q0.copy()
    mujoco.mj_integratePos(lab.model, q1, dq, 1.0)
    expected = np.max(np.abs(ref.residual(q1, targets)))
    with pytest.raises(UnreachablePoseError) as err:
        WholeBodyIK(lab, method="newton", max_iterations=1).solve_frame(0.0, targets)
    assert err.value.residual == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("method", ["newton", "analytic"])
def test_a_walk_translated_as_a_whole_is_predicted_exactly_after_its_first_frame(lab, method):
    """Every target moving with one constant velocity (the synthetic step's pose at 1 s,
    carried along at (0.3, -0.1) m/s): the warm start -- the base moved with the CoM
    target (Newton), the base-to-CoM offset extrapolated linearly (the fast path) -- is
    then the exact solution, so every frame after the first takes no iteration, the
    base moves with the targets and the joints stay."""
    t = np.arange(0.0, 0.4, 0.02)
    # the frame at 1 s, repeated (an index array picks it again and again), then carried
    still = synthetic_frames(t=np.array([1.0])).slice(np.zeros(t.size, dtype=np.int64))
    velocity = np.array([0.3, -0.1])
    pose, support = still.pose.copy(), still.support.copy()
    for x, y in (("swing_x", "swing_y"), ("com_x", "com_y")):
        pose[:, INDEX[x]] += velocity[0] * t
        pose[:, INDEX[y]] += velocity[1] * t
    support[:, :2] += velocity * t[:, None]
    frames = dataclasses.replace(still, t=t, pose=pose, support=support)
    traj = WholeBodyIK(lab, method=method).solve_frames(frames, K_H)
    assert set(traj.method) == {method}
    assert traj.iterations[0] >= 2
    np.testing.assert_array_equal(traj.iterations[1:], 0)
    moved = traj.base_position - traj.base_position[0]
    np.testing.assert_allclose(moved[:, :2], velocity * t[:, None], atol=1e-9)
    np.testing.assert_allclose(moved[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(traj.joints - traj.joints[0], 0.0, atol=1e-9)
    check_round_trip(lab, frames, traj, K_H)


@pytest.mark.parametrize("rate", [50.0, 100.0])
def test_newton_converges_in_two_iterations_from_its_extrapolated_start(lab, rate):
    """On the synthetic step at 50 and 100 Hz the Newton warm start -- the base moved with
    the CoM target, the leg joints extrapolated linearly from the two frames before --
    is off by O(h^2), about 1e-4 at these rates, so two quadratically convergent
    iterations reach the 1e-10 tolerance (1e-4 -> 1e-8 -> 1e-16); a start off by O(h)
    (the joints not extrapolated, or extrapolated backwards) needs three. Only the first
    frame starts from the nominal stance."""
    traj = WholeBodyIK(lab, method="newton").solve_frames(synthetic_frames(rate=rate), K_H)
    assert traj.iterations[0] > 2
    assert traj.iterations[1:].max() == 2
    assert (traj.iterations[1:] == 2).mean() > 0.4  # most frames move: the test has teeth


def test_a_singular_jacobian_is_an_unreachable_pose_not_a_linalg_error(lab, monkeypatch):
    """Where the Newton step cannot be solved (numpy's LinAlgError), the frame is refused
    as unreachable with the iteration count, and the solver starts the next frame from
    the nominal stance; the fast path is not tried with ``method="newton"``."""
    targets = _targets_of_pose(lab, _bent_pose(lab))
    ik = WholeBodyIK(lab, method="newton")

    def singular(a, b):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(np.linalg, "solve", singular)
    with pytest.raises(UnreachablePoseError) as err:
        ik.solve_frame(0.5, targets)
    assert err.value.time == 0.5 and err.value.residual > 1e-10
    assert str(err.value).endswith(": Newton IK did not converge in 30 iterations (tol 1e-10)")
    np.testing.assert_array_equal(ik.qpos, lab.nominal_qpos)
    monkeypatch.undo()
    assert ik.solve_frame(0.5, targets).residual < ik.tol


def test_a_legs_per_frame_constants_are_the_rotations_and_points_of_the_closed_form(lab):
    """``AnalyticLegs.prepare`` (Python floats) against its docstring's formulas in NumPy,
    on random base and sole attitudes: :math:`R_7 = R^*_{sole} R_{s0}^T`, the ankle
    :math:`a = p^*_{sole} + R_7 (a_0 - s_0)`, :math:`c_0 = R_7^T (R_{base} h - a)` and
    :math:`R_{base}^T R_7`; the leg's lengths and joint signs as the geometry has them.
    On the laboratory biped's legs and on legs of a made-up geometry whose sole frame is
    turned against the base and whose ankle is off the sole centre in all three axes (the
    lab biped's are neither, so a term of those would pass unseen there)."""
    from scipy.spatial.transform import Rotation

    from harmonic_gait.robot.ik import AnalyticLegs, _LegGeometry

    rng = np.random.default_rng(7)
    lab_legs = WholeBodyIK(lab).analytic
    made_up = AnalyticLegs(
        lab,
        tuple(
            _LegGeometry(
                hip=rng.normal(size=3),
                thigh=0.4,
                shank=0.35,
                ankle_from_sole=rng.normal(size=3),
                sole_rotation0=Rotation.random(random_state=rng).as_matrix(),
                signs=np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0]),
            )
            for _ in range(2)
        ),
    )
    for fast in (lab_legs, made_up):
        for i in (0, 1):
            g = fast.legs[i]
            for _ in range(20):
                base, sole = Rotation.random(2, random_state=rng).as_matrix()
                p = rng.normal(size=3)
                T, c0, rb7, A, B, signs = fast.prepare(i, base, p, sole)
                R7 = sole @ g.R_s0.T
                ankle = p + R7 @ g.ankle_from_sole
                np.testing.assert_allclose(np.reshape(T, (3, 3)), R7.T, rtol=0, atol=1e-14)
                expected_c0 = R7.T @ (base @ g.hip - ankle)
                np.testing.assert_allclose(c0, expected_c0, rtol=0, atol=1e-13)
                np.testing.assert_allclose(
                    np.reshape(rb7, (3, 3)), base.T @ R7, rtol=0, atol=1e-14
                )
                assert (A, B, signs) == (g.A, g.B, tuple(g.signs))
                assert all(type(x) is float for x in (*T, *c0, *rb7, *signs))


def test_consecutive_indices_become_the_slice_they_are():
    """The leg joints' ``qpos`` addresses as a slice when they are consecutive (a view,
    the cheaper assignment), else as they are; the slice covers exactly them."""
    from harmonic_gait.robot.ik import _as_slice

    assert _as_slice(np.arange(7, 19)) == slice(7, 19)
    assert _as_slice(np.array([3])) == slice(3, 4)
    for index in ([7, 8, 10], [8, 7], [0, 2, 4]):
        got = _as_slice(np.array(index))
        assert isinstance(got, np.ndarray) and got.tolist() == index
    assert isinstance(_as_slice(np.array([], dtype=np.intp)), np.ndarray)
    q = np.arange(30.0)
    np.testing.assert_array_equal(q[_as_slice(np.arange(7, 19))], q[np.arange(7, 19)])


def test_the_fast_paths_com_is_on_target_in_every_coordinate(lab, frames):
    """Every frame the closed form solves puts the robot's CoM, by MuJoCo's own forward
    kinematics (``subtree_com``, not the solver's sum), within the tolerance of its target
    in x, y and z, and both soles on theirs."""
    ik = WholeBodyIK(lab, method="analytic", tol=1e-10)
    traj = ik.solve_frames(frames, K_H)
    targets = ik.targets_of(frames, K_H)
    worst_com = worst_sole = 0.0
    for i, tg in enumerate(targets):
        kin = lab.forward(traj.qpos(lab, i))
        worst_com = max(worst_com, float(np.abs(kin.com - tg.com).max()))
        worst_sole = max(
            worst_sole,
            float(np.abs(kin.left_sole_position - tg.left_position).max()),
            float(np.abs(kin.right_sole_position - tg.right_position).max()),
        )
    assert worst_com <= 1e-10 + 1e-13 and worst_sole < 1e-9


def test_the_fast_path_names_the_right_sole_out_of_reach(lab):
    """The mirror of the left case: the support (right) foot 2 m away is refused at its
    first frame, naming the right leg."""
    f = synthetic_frames()
    f.support[120:, 0] += 2.0
    with pytest.raises(UnreachablePoseError) as exc:
        WholeBodyIK(lab, method="analytic").solve_frames(f, K_H)
    assert exc.value.time == pytest.approx(f.t[120])
    assert str(exc.value).endswith(": analytic legs: right sole out of the leg's reach")


def test_a_closed_form_that_misses_a_sole_is_caught_and_newton_decides(lab, frames):
    """The fast path's safety net: a closed form whose angles are 1e-6 rad off (a bug
    this test plants) puts a sole micrometres off its target; ``method="analytic"``
    refuses the frame saying so, and ``"auto"`` falls back to Newton, which solves it."""
    ik = WholeBodyIK(lab, method="analytic")
    exact = ik.analytic.leg_prepared
    ik.analytic.leg_prepared = lambda pre, px, py, pz: [  # type: ignore[method-assign]
        x + 1e-6 for x in exact(pre, px, py, pz)
    ]
    one = frames.slice(frames.t < 0.03)
    with pytest.raises(UnreachablePoseError, match="the closed form missed a sole target"):
        ik.solve_frames(one, K_H)
    auto = WholeBodyIK(lab)
    auto.analytic.leg_prepared = ik.analytic.leg_prepared  # type: ignore[method-assign]
    assert set(auto.solve_frames(one, K_H).method) == {"newton"}


def test_broydens_update_meets_the_secant_equation_and_keeps_a_vanishing_step():
    """The updated inverse Jacobian maps the last change of the residual onto the last
    step, :math:`J_{new}^{-1} y = s`, and differs from the old one by a rank-one term
    along :math:`s - J^{-1} y` (the "good" update); a step that makes the denominator
    vanish leaves it as it was."""
    from harmonic_gait.robot.ik import _broyden_update

    rng = np.random.default_rng(3)
    for _ in range(20):
        Jinv = rng.normal(size=(3, 3))
        p_old, p = rng.normal(size=3), rng.normal(size=3)
        f_old, f = rng.normal(size=3), rng.normal(size=3)
        s, y = p - p_old, f - f_old
        new = np.reshape(
            _broyden_update(tuple(Jinv.ravel()), tuple(p), tuple(f), (*p_old, *f_old)), (3, 3)
        )
        np.testing.assert_allclose(new @ y, s, rtol=0, atol=1e-9 * (1 + np.abs(s).max()))
        expected = Jinv + np.outer(s - Jinv @ y, s @ Jinv) / (s @ Jinv @ y)
        np.testing.assert_allclose(new, expected, rtol=1e-10, atol=1e-12)
    same = tuple(np.eye(3).ravel())
    assert (
        _broyden_update(same, (1.0, 2.0, 3.0), (0.5, 0.5, 0.5), (1.0, 2.0, 3.0, 0.0, 0.0, 0.0))
        == same
    )


def test_the_newton_residuals_rotation_error_is_vex_and_trace_of_the_product():
    """The per-iteration rotation error in Python floats against NumPy: vex and trace of
    :math:`E = R^* R^T` for random rotations; a rotation by 0.3 rad about z against none
    gives :math:`(0, 0, \\sin 0.3)` and the trace :math:`1 + 2 \\cos 0.3`."""
    from scipy.spatial.transform import Rotation

    from harmonic_gait.robot.ik import _rotation_error, _vex_skew

    rng = np.random.default_rng(11)
    for _ in range(20):
        target, actual = Rotation.random(2, random_state=rng).as_matrix()
        E = target @ actual.T
        *vex, trace = _rotation_error(target, actual)
        np.testing.assert_allclose(vex, _vex_skew(E[None])[0], rtol=0, atol=1e-15)
        assert trace == pytest.approx(np.trace(E), abs=1e-15)
    turned = Rotation.from_rotvec([0.0, 0.0, 0.3]).as_matrix()
    *vex, trace = _rotation_error(turned, np.eye(3))
    np.testing.assert_allclose(vex, [0.0, 0.0, math.sin(0.3)], atol=1e-15)
    assert trace == pytest.approx(1.0 + 2.0 * math.cos(0.3), abs=1e-15)


def test_the_largest_error_is_nan_when_any_error_is_nan():
    """A NaN anywhere among the errors makes their largest magnitude NaN, so no frame
    with one is taken as converged (Python's ``max`` alone would skip a NaN that is not
    first); otherwise it is the largest absolute value."""
    from harmonic_gait.robot.ik import _max_abs

    assert _max_abs((0.5, -2.0, 1.0)) == 2.0
    for values in ((math.nan, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, math.nan)):
        assert math.isnan(_max_abs(values))


def test_a_newton_residual_flags_a_rotation_error_past_ninety_degrees(lab):
    """vex of :math:`R^* R^T` is zero for a half turn as for no turn, so the residual also
    checks each rotation's trace: at a state whose soles and body are exactly on their
    targets it is fine; with one target turned by 80 degrees (trace 1.35) still fine, and
    with any one of the three turned by a half turn (zero vex, trace -1) not."""
    from scipy.spatial.transform import Rotation

    ik = WholeBodyIK(lab, method="newton")
    q = lab.nominal_qpos.copy()
    kin = lab.forward(q)
    exact = FrameTargets(
        left_position=kin.left_sole_position,
        left_rotation=kin.left_sole_rotation,
        right_position=kin.right_sole_position,
        right_rotation=kin.right_sole_rotation,
        com=kin.com,
        body_rotation=kin.base_rotation,
    )
    np.testing.assert_allclose(ik.residual(q, exact), 0.0, atol=1e-12)
    assert ik._trace_ok
    for name in ("left_rotation", "right_rotation", "body_rotation"):
        for angle, fine in ((np.radians(80.0), True), (np.pi, False)):
            turn = Rotation.from_rotvec([angle, 0.0, 0.0]).as_matrix()
            turned = dataclasses.replace(exact, **{name: getattr(exact, name) @ turn})
            e = ik.residual(q, turned)
            assert ik._trace_ok is fine, (name, angle)
            if not fine:  # the half turn is invisible to vex
                np.testing.assert_allclose(e, 0.0, atol=1e-12)
