"""Whole-body inverse kinematics (SPEC section 6)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from harmonic_gait.exceptions import UnreachablePoseError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.pose import INDEX, rotation_rpy_batch
from harmonic_gait.robot.ik import FrameTargets, JointTrajectory, WholeBodyIK, rotation_angle
from harmonic_gait.robot.orientation import body_rotation
from harmonic_gait.robot.robotfile import ROBOTS_DIR, load_robot

K_H = 0.5


def ramp(t: np.ndarray, t_b: float, T: float, H: float) -> np.ndarray:
    """A ``1 - cos`` element (SPEC section 1)."""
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
) -> Frames:
    """One left-swing module: right foot supporting at y = -half_width, left foot moving
    from ``-step`` to ``+step`` in a ``1 - cos`` arc, CoM forward and onto the support foot."""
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
        velocity=np.gradient(pose, t, axis=0),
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


def check_round_trip(robot, frames: Frames, traj: JointTrajectory, k_h: float) -> None:
    """FK of the IK output reproduces every target at every frame; joints in range."""
    lf, rf = frames.left_foot, frames.right_foot
    Rl = rotation_rpy_batch(lf[:, 3], lf[:, 4], lf[:, 5])
    Rr = rotation_rpy_batch(rf[:, 3], rf[:, 4], rf[:, 5])
    Rb = body_rotation(frames, k_h)
    lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
    assert np.all(traj.joints >= lo) and np.all(traj.joints <= hi)
    for i in range(len(frames)):
        kin = robot.forward(traj.qpos(robot, i))
        np.testing.assert_allclose(kin.left_sole_position, lf[i, :3], atol=1e-6)
        np.testing.assert_allclose(kin.right_sole_position, rf[i, :3], atol=1e-6)
        np.testing.assert_allclose(kin.com, frames.com[i], atol=1e-6)
        angles = rotation_angle(
            np.stack([kin.left_sole_rotation, kin.right_sole_rotation, kin.base_rotation]),
            np.stack([Rl[i], Rr[i], Rb[i]]),
        )
        assert np.all(angles < 1e-6), (i, angles)


@pytest.mark.parametrize("method", ["newton", "analytic"])
def test_round_trip_synthetic(lab, frames, method):
    traj = WholeBodyIK(lab, method=method).solve_frames(frames, K_H)
    check_round_trip(lab, frames, traj, K_H)
    assert traj.iterations.max() <= 6
    assert traj.residual.max() < 1e-9
    assert set(traj.method) == {method}
    # knees stay bent (SPEC section 11)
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
    kin = lab.forward(q)
    targets = FrameTargets(
        left_position=kin.left_sole_position,
        left_rotation=kin.left_sole_rotation,
        right_position=kin.right_sole_position,
        right_rotation=kin.right_sole_rotation,
        com=kin.com,
        body_rotation=kin.base_rotation,
    )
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


def test_joint_velocities(lab, frames):
    traj = WholeBodyIK(lab).solve_frames(frames, K_H)
    expected = np.gradient(traj.joints, traj.t, axis=0, edge_order=2)
    np.testing.assert_allclose(traj.joint_velocities, expected)
    assert np.abs(traj.joint_velocities).max() < 5.0


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_save_and_load(lab, frames, tmp_path, suffix):
    traj = WholeBodyIK(lab).solve_frames(frames.slice(np.arange(len(frames)) < 20), K_H)
    path = traj.save(tmp_path / f"traj{suffix}")
    if suffix == ".csv":
        header = path.read_text().splitlines()[0].split(",")
        assert header[:8] == [
            "t",
            "base_x",
            "base_y",
            "base_z",
            "base_qw",
            "base_qx",
            "base_qy",
            "base_qz",
        ]
        assert header[8:20] == list(lab.joint_names)
        assert header[20] == "d_left_hip_yaw" and len(header) == 32
    back = JointTrajectory.load(path)
    np.testing.assert_allclose(back.joints, traj.joints, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(back.base_quaternion, traj.base_quaternion, atol=1e-9)
    assert back.joint_names == traj.joint_names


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
