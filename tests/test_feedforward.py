"""The compliance feedforward (docs/method.md §7.10).

Expected values come from outside the inverse dynamics under test: the ground wrenches
must carry the robot's momentum, whose rates are finite differences of MuJoCo's own CoM
and angular momentum of the planned motion; the load split from a hand-made set of
frames; and the torques from the simulated servos themselves, which with the feedforward
must exert the planned torques and hold the planned angles at rest.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.pose import INDEX, N_COMPONENTS
from harmonic_gait.robot.robotfile import SOLE_SITE
from harmonic_gait.sim.drives import hermite
from harmonic_gait.sim.feedforward import compensated, left_share, planned_dynamics
from harmonic_gait.sim.simulation import SimOptions, plan_trajectory

G = 9.81


@pytest.fixture(scope="module")
def sim(lab_simulator):
    return lab_simulator


@pytest.fixture(scope="module")
def walk(paper_one_step):
    return paper_one_step


@pytest.fixture(scope="module")
def dynamics(sim, walk):
    return planned_dynamics(sim.model, sim.robot, walk.trajectory, walk.frames)


@pytest.fixture(scope="module")
def momentum(sim, walk):
    """CoM [m], centroidal angular momentum [kg m^2/s] and sole centres [m] of every
    planned frame, from MuJoCo's forward kinematics (``mj_subtreeVel``)."""
    m, robot, traj = sim.model, sim.robot, walk.trajectory
    data = mujoco.MjData(m)
    n, dt = len(traj), float(traj.t[1] - traj.t[0])
    com, angmom, soles = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 2, 3))
    sites = [m.site(SOLE_SITE[s]).id for s in ("left", "right")]
    for i in range(n):
        a, b = max(i - 1, 0), min(i + 1, n - 1)
        data.qpos[:] = traj.qpos(robot, i)
        mujoco.mj_differentiatePos(
            m, data.qvel, (b - a) * dt, traj.qpos(robot, a), traj.qpos(robot, b)
        )
        mujoco.mj_forward(m, data)
        mujoco.mj_subtreeVel(m, data)
        com[i] = data.subtree_com[robot.base_body_id]
        angmom[i] = data.subtree_angmom[robot.base_body_id]
        soles[i] = data.site_xpos[sites]
    return com, angmom, soles, dt


def test_ground_force_carries_the_weight_and_the_com_acceleration(sim, dynamics, momentum):
    """Newton: the two soles' forces add up to m (g + c''), the CoM's acceleration taken by
    finite differences of the model's CoM over the planned frames."""
    com, _, _, dt = momentum
    mass = float(sim.model.body_subtreemass[sim.robot.base_body_id])
    expected = mass * (
        np.gradient(np.gradient(com, dt, axis=0), dt, axis=0) + np.array([0.0, 0.0, G])
    )
    force = dynamics.wrenches[:, :, :3].sum(axis=1)
    inner = slice(2, -2)  # one-sided differences at the ends
    np.testing.assert_allclose(force[inner], expected[inner], atol=0.5)  # of 2158 N
    assert np.ptp(force[:, 0]) > 50.0  # the CoM does accelerate: the check has teeth


def test_ground_moment_carries_the_angular_momentum_rate(dynamics, momentum):
    """Euler: the soles' moments about the CoM add up to the rate of the centroidal angular
    momentum (finite differences of MuJoCo's ``subtree_angmom``)."""
    com, angmom, soles, dt = momentum
    w = dynamics.wrenches
    moment = sum(np.cross(soles[:, k] - com, w[:, k, :3]) + w[:, k, 3:] for k in range(2))
    expected = np.gradient(angmom, dt, axis=0)
    inner = slice(2, -2)
    np.testing.assert_allclose(moment[inner], expected[inner], atol=0.1)
    assert np.abs(moment).max() > 10.0


def test_single_support_loads_the_support_foot_only(walk, dynamics):
    single = walk.frames.single_support
    swing_left = walk.frames.swing_side > 0
    w = dynamics.wrenches
    assert single.sum() > 100
    assert np.all(w[single & swing_left, 0] == 0.0)
    assert np.all(w[single & ~swing_left, 1] == 0.0)
    assert np.all(w[single & swing_left, 1, 2] > 1000.0)
    np.testing.assert_array_equal(dynamics.left_share[single], (~swing_left[single]).astype(float))


def _frames(com_xy, com_acc_xy, left_xy, right_xy, swing_z, swing_side, com_z=1.2):
    """Hand-made frames: the swing foot on the side ``swing_side`` (+1 left)."""
    n = len(com_xy)
    pose = np.zeros((n, N_COMPONENTS))
    acc = np.zeros((n, N_COMPONENTS))
    support = np.zeros((n, 6))
    side = np.asarray(swing_side)
    for i in range(n):
        swing, sup = (left_xy[i], right_xy[i]) if side[i] > 0 else (right_xy[i], left_xy[i])
        pose[i, [INDEX["swing_x"], INDEX["swing_y"]]] = swing
        pose[i, INDEX["swing_z"]] = swing_z[i]
        support[i, :2] = sup
    pose[:, [INDEX["com_x"], INDEX["com_y"]]] = com_xy
    acc[:, [INDEX["com_x"], INDEX["com_y"]]] = com_acc_xy
    return Frames(
        t=np.arange(n) * 0.01,
        module=np.zeros(n, dtype=np.int64),
        swing_side=side.astype(np.int64),
        pose=pose,
        velocity=np.zeros_like(pose),
        acceleration=acc,
        support=support,
        com_z=com_z,
    )


def test_left_share_is_where_the_zmp_lies_between_the_soles():
    left, right = [0.2, 0.1], [0.0, -0.1]
    # ZMP = CoM - (z/g) acc: at 1/4 of the way from right to left; past the left sole;
    # behind the right one; and two single supports
    zmp_quarter = [0.05, -0.05]
    acc = [0.5 * G / 1.2, -0.25 * G / 1.2]  # shifts the ZMP by (-0.5, 0.25) m
    frames = _frames(
        com_xy=[
            zmp_quarter,
            [0.3, 0.2],
            [-0.2, -0.1],
            [0.1, 0.0],
            [0.1, 0.0],
            [zmp_quarter[0] + 0.5, zmp_quarter[1] - 0.25],
        ],
        com_acc_xy=[[0, 0], [0, 0], [0, 0], [0, 0], [0, 0], acc],
        left_xy=[left] * 6,
        right_xy=[right] * 6,
        swing_z=[0.0, 0.0, 0.0, 0.05, 0.05, 0.0],
        swing_side=[1, 1, -1, 1, -1, -1],
    )
    np.testing.assert_allclose(left_share(frames, G), [0.25, 1.0, 0.0, 0.0, 1.0, 0.25], atol=1e-12)


def test_servos_exert_the_planned_torques_and_hold_the_planned_pose(sim, walk, dynamics):
    """The simulated drives, with the feedforward, exert the inverse-dynamics torques of
    the plan (RMS within 10 N m; without it they miss by 60) and, settled at the first
    frame, stand exactly in the planned pose (the plain servos sag by about 0.01 rad)."""
    traj = walk.trajectory
    figures = {}
    for ff in (False, True):
        res = sim.run(traj, frames=walk.frames, walk=walk.walk, options=SimOptions(feedforward=ff))
        assert not res.fell
        s = res.series
        planned_torque = np.stack(
            [np.interp(s.t, traj.t, dynamics.torques[:, j]) for j in range(12)], axis=1
        )
        q_plan = hermite(traj.t, traj.joints, traj.joint_velocities, s.t[:1])[0]
        figures[ff] = (
            np.sqrt(np.mean((s.torque[:, :12] - planned_torque) ** 2)),
            np.abs(s.joints[0] - q_plan).max(),
        )
        assert res.feedforward is ff and res.summary()["feedforward"] is ff
    assert figures[False][0] > 40.0 and figures[False][1] > 5e-3
    assert figures[True][0] < 10.0
    assert figures[True][1] < 1e-6


def test_compensated_commands_add_torque_over_gain():
    """A hand-made case: torques linear in time give offsets tau/kp and a rate offset of
    slope/kp exactly."""
    from harmonic_gait.robot.ik import JointTrajectory

    t = np.linspace(0.0, 1.0, 11)
    joints = np.tile(np.linspace(-0.3, 0.3, 12), (11, 1))
    traj = JointTrajectory(
        t=t,
        base_position=np.zeros((11, 3)),
        base_quaternion=np.tile([1.0, 0.0, 0.0, 0.0], (11, 1)),
        joints=joints,
        joint_velocities=np.full((11, 12), 0.1),
        joint_names=tuple(f"j{k}" for k in range(12)),
        iterations=np.zeros(11, dtype=np.int64),
        residual=np.zeros(11),
    )
    slope = np.arange(12) * 10.0  # [N m/s]
    torques = 50.0 + t[:, None] * slope
    out = compensated(traj, torques, kp=2.0e4)
    np.testing.assert_allclose(out.joints, joints + torques / 2.0e4, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        out.joint_velocities, 0.1 + slope / 2.0e4 + 0 * t[:, None], atol=1e-12
    )
    np.testing.assert_array_equal(traj.joints, joints)  # the input is left alone


def test_feedforward_needs_the_frames(sim, walk):
    with pytest.raises(ConfigError, match="frames"):
        sim.run(walk.trajectory, options=SimOptions(feedforward=True))
    short = walk.frames.slice(np.arange(len(walk.frames)) < 10)
    with pytest.raises(ConfigError) as info:
        planned_dynamics(sim.model, sim.robot, walk.trajectory, short)
    err = info.value
    assert (err.source, err.field, err.value) == ("<library call>", "frames", 10)
    assert err.allowed == f"the trajectory's {len(walk.trajectory)} frames (at least 3)"


def test_the_dynamics_keep_the_plans_times_and_shares_and_ignore_its_clock(sim, walk, dynamics):
    """The result carries the frame times and the shares of :func:`left_share`; a walk
    whose clock starts 5 s later has the same torques and wrenches."""
    from dataclasses import replace

    np.testing.assert_array_equal(dynamics.t, walk.trajectory.t)
    np.testing.assert_array_equal(dynamics.left_share, left_share(walk.frames, G))
    later = replace(walk.trajectory, t=walk.trajectory.t + 5.0)
    frames = replace(walk.frames, t=walk.frames.t + 5.0)
    shifted = planned_dynamics(sim.model, sim.robot, later, frames)
    np.testing.assert_allclose(shifted.torques, dynamics.torques, atol=1e-6)
    np.testing.assert_allclose(shifted.wrenches, dynamics.wrenches, atol=1e-6)
    np.testing.assert_array_equal(shifted.t, later.t)


def _study(**study: object) -> dict:
    return {
        "study": {"name": "s", "gait": "paper", "steps": 0, "trials": 1, **study},
        "vary": {"gait.k_h": [0.5, 1.0]},
    }


def test_a_study_with_the_feedforward_simulates_its_trials_with_it(sim):
    """``feedforward = true`` in [study]: a trial's walk is the walk with the feedforward
    (an independent run through simulate_walk gives the same peak); a stored study
    without the key keeps its fingerprint, and one with it is another study."""
    from harmonic_gait.sim.simulation import simulate_walk
    from harmonic_gait.tune.objective import simulate_study_walk
    from harmonic_gait.tune.optimize import study_fingerprint
    from harmonic_gait.tune.study import study_from_dict

    fed_study, plain_study = study_from_dict(_study(feedforward=True)), study_from_dict(_study())
    assert fed_study.feedforward and not plain_study.feedforward
    fed = simulate_study_walk(fed_study.start, fed_study)
    assert fed.feedforward and fed.stabiliser is None
    reference = simulate_walk(
        fed_study.start, sim.robot, steps=0, options=SimOptions(feedforward=True)
    )
    assert fed.criteria.whole_walk.peak == pytest.approx(reference.criteria.whole_walk.peak)
    plain = simulate_study_walk(plain_study.start, plain_study)
    assert not plain.feedforward
    assert plain.criteria.whole_walk.peak > 1.5 * fed.criteria.whole_walk.peak
    # the starting gait (and so every trial's and the best gait file) carries the flag
    assert fed_study.start.gait.feedforward is True
    assert plain_study.start.gait.feedforward is None
    opened = study_fingerprint(plain_study)
    assert "feedforward" not in opened
    start = {**opened["start"], "gait": {**opened["start"]["gait"], "feedforward": True}}
    assert study_fingerprint(fed_study) == {**opened, "start": start, "feedforward": True}
    with pytest.raises(ConfigError) as info:
        study_from_dict(_study(feedforward="maybe"))
    assert "study.feedforward" in str(info.value) and "\n" not in str(info.value)


def test_a_gait_tuned_with_the_feedforward_is_simulated_with_it(sim):
    """``gait.feedforward = true``: simulate_walk uses the feedforward unless the options
    say otherwise, and the flag survives the gait file."""
    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.sim.simulation import simulate_walk

    gait = load_preset("paper").with_overrides({"gait.feedforward": True})
    assert Gait.from_dict(gait.to_dict()).gait.feedforward is True
    assert "feedforward" not in load_preset("paper").to_dict()["gait"]  # unset: not written
    default = simulate_walk(gait, sim.robot, steps=0, simulator=sim)
    plain = simulate_walk(
        gait, sim.robot, steps=0, simulator=sim, options=SimOptions(feedforward=False)
    )
    fed = simulate_walk(
        load_preset("paper"),
        sim.robot,
        steps=0,
        simulator=sim,
        options=SimOptions(feedforward=True),
    )
    assert default.feedforward and not plain.feedforward
    assert default.criteria.whole_walk.peak == fed.criteria.whole_walk.peak
    assert plain.criteria.whole_walk.peak > 1.5 * default.criteria.whole_walk.peak


def test_standing_joint_torques_are_the_statics_of_the_distal_bodies(sim, walk, dynamics):
    """At the first frame the robot stands still: each leg joint's torque balances, about
    its axis, the weight of every body beyond it and the ground wrench on its sole
    (summed by hand from MuJoCo's body positions and masses, no Jacobian)."""
    m, robot = sim.model, sim.robot
    data = mujoco.MjData(m)
    data.qpos[:] = walk.trajectory.qpos(robot, 0)
    mujoco.mj_forward(m, data)
    gravity = m.opt.gravity
    for k, side in enumerate(("left", "right")):
        sole = data.site_xpos[m.site(SOLE_SITE[side]).id]
        force, moment = dynamics.wrenches[0, k, :3], dynamics.wrenches[0, k, 3:]
        for name in robot.legs[side].joints:
            jid = m.joint(name).id
            anchor, axis = data.xanchor[jid], data.xaxis[jid]
            distal = [b for b in range(m.nbody) if _descends(m, b, int(m.jnt_bodyid[jid]))]
            external = np.cross(sole - anchor, force) + moment
            for b in distal:
                external += np.cross(data.xipos[b] - anchor, m.body_mass[b] * gravity)
            expected = -float(external @ axis)
            j = robot.joint_names.index(name)
            assert dynamics.torques[0, j] == pytest.approx(expected, abs=0.05), name
    assert np.abs(dynamics.torques[0]).max() > 100.0


def _descends(m, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(m.body_parentid[body])
    return False


def test_ik_writes_drive_commands_with_the_feedforward(tmp_path, sim):
    """``hgait ik --feedforward on``: the joint columns are the planned angles plus the
    planned torques over kp (about 0.01 rad at the knees standing), the plain file's
    angles otherwise unchanged."""
    from harmonic_gait.cli import main
    from harmonic_gait.robot.ik import JointTrajectory

    plain_path, fed_path = tmp_path / "plain.npz", tmp_path / "fed.npz"
    assert main(["ik", "--steps", "0", "-o", str(plain_path)]) == 0
    assert main(["ik", "--steps", "0", "-o", str(fed_path), "--feedforward", "on"]) == 0
    plain, fed = JointTrajectory.load(plain_path), JointTrajectory.load(fed_path)
    frames = plan_trajectory(load_preset("paper"), sim.robot, steps=0).frames
    torques = planned_dynamics(sim.nominal_model, sim.robot, plain, frames).torques
    kp = sim.config.drive.kp
    np.testing.assert_allclose(fed.joints - plain.joints, torques / kp, atol=1e-12)
    knee = sim.robot.joint_names.index("left_knee")
    assert 5e-3 < abs(fed.joints[0, knee] - plain.joints[0, knee]) < 0.03


def test_sole_cops_turn_the_wrench_into_each_soles_heading():
    """A hand-made wrench: the left sole turned 30 degrees, its CoP 5 cm ahead and 2 cm to
    the right in its own frame; the right foot unloaded (its CoP: the sole centre)."""
    from harmonic_gait.sim.feedforward import PlannedDynamics, sole_cops

    yaw, fz, cop = np.deg2rad(30.0), 1000.0, np.array([0.05, -0.02])
    moment_sole = np.array([fz * cop[1], -fz * cop[0], 0.0])  # about the sole centre
    c, s = np.cos(yaw), np.sin(yaw)
    moment_world = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ moment_sole
    wrenches = np.zeros((1, 2, 6))
    wrenches[0, 0, 2], wrenches[0, 0, 3:] = fz, moment_world
    wrenches[0, 1, 2] = 1.0  # 1 N is no load (the threshold): its moment means nothing
    wrenches[0, 1, 3:] = [5.0, 5.0, 0.0]
    frames = _frames([[0.0, 0.0]], [[0.0, 0.0]], [[0.0, 0.1]], [[0.0, -0.1]], [0.05], [-1])
    frames.pose[:, INDEX["swing_yaw"]] = 0.0
    frames.support[:, 5] = yaw  # the right swings: the left supports, turned by yaw
    dyn = PlannedDynamics(frames.t, np.zeros((1, 12)), wrenches, np.ones(1))
    out = sole_cops(dyn, frames)
    np.testing.assert_allclose(out[0, 0], cop, atol=1e-12)
    np.testing.assert_array_equal(out[0, 1], [0.0, 0.0])
    wrenches[0, 1, 2] = 1.5  # just above the threshold: loaded
    out = sole_cops(PlannedDynamics(frames.t, np.zeros((1, 12)), wrenches, np.ones(1)), frames)
    np.testing.assert_allclose(out[0, 1], [-5.0 / 1.5, 5.0 / 1.5], atol=1e-12)


def test_the_stabiliser_with_the_feedforward_aims_at_the_planned_motions_cops(sim, walk):
    """Closed loop with the feedforward, the stabiliser's planned CoPs are those of the
    inverse dynamics (docs/method.md §7.10): the start and stop modules walk with a lower
    peak than the stabiliser on the planned angles (measured 114 against 175 N m)."""
    from harmonic_gait.sim.simulation import simulate_walk, stabilised_options

    peaks = {}
    for ff in (False, True):
        res = simulate_walk(
            load_preset("paper"), steps=0, simulator=sim,
            options=stabilised_options(sim.robot, feedforward=ff),
        )  # fmt: skip
        assert not res.fell and res.feedforward is ff and res.stabiliser is not None
        peaks[ff] = res.criteria.whole_walk.peak
    assert peaks[True] < 0.75 * peaks[False]


def test_robustness_runs_both_modes_with_the_feedforward_it_is_given(sim):
    """``hgait robustness --feedforward``: both modes' runs take it; unset, the gait's."""
    from harmonic_gait.sim.perturbations import Perturbations
    from harmonic_gait.sim.robustness import RobustnessSettings, _prepare, mode_options

    for mode in ("open_loop", "stabilised"):
        for ff in (False, True):
            opts = mode_options(mode, Perturbations(), sim.robot, feedforward=ff)
            assert opts.feedforward is ff and (opts.stabiliser is not None) is (
                mode != "open_loop"
            )
    flagged = load_preset("paper").with_overrides({"gait.feedforward": True})
    assert _prepare(flagged, None, RobustnessSettings()).feedforward is True
    assert _prepare(flagged, None, RobustnessSettings(feedforward=False)).feedforward is False
    assert _prepare(load_preset("paper"), None, RobustnessSettings()).feedforward is False
    case = _prepare(load_preset("paper"), None, RobustnessSettings(feedforward=True))
    assert case.simulate("open_loop", Perturbations()).survived


def test_a_gain_case_with_the_feedforward_scores_its_stabilised_walk_with_it(sim):
    """``GainCase(feedforward=True)``: the stabilised walk of a gain trial has the
    feedforward (its peak is an independent simulate_walk's), the open-loop reference
    stays the planned angles'."""
    from harmonic_gait.control.stabiliser import stabiliser_config
    from harmonic_gait.sim.simulation import simulate_walk, stabilised_options
    from harmonic_gait.tune.gains import GainCase, score_gains

    paper = load_preset("paper")
    case = GainCase("paper", paper, 0, feedforward=True)
    case.prepare(sim.robot)
    plain = simulate_walk(paper, steps=0, simulator=sim)
    assert case.open_whole_walk == pytest.approx(plain.criteria.whole_walk.peak)
    # the searched DCM gain and CoP weight are those of the feedforward loop (§16.9): a
    # table whose plain keys equal its feedforward keys scores the default loop
    config = stabiliser_config(sim.robot).with_feedforward()
    score = score_gains(config, [case])
    fed = simulate_walk(
        paper, steps=0, simulator=sim, options=stabilised_options(sim.robot, feedforward=True)
    )
    assert score.figures["paper"]["whole_walk"] == pytest.approx(fed.criteria.whole_walk.peak)
    # ... and another searched DCM gain does change the scored walk
    other = score_gains(config.model_copy(update={"dcm_gain": 4.0}), [case])
    assert abs(other.figures["paper"]["whole_walk"] - fed.criteria.whole_walk.peak) > 1.0


def test_a_tune_with_the_feedforward_writes_it_into_its_studies_and_gaits(tmp_path):
    """``hgait tune --feedforward on``: both stages' study files say ``feedforward =
    true``, the request in tune.json records it (so a plain tune of that folder is
    refused), and the gaits it writes carry the flag."""
    import json
    import tomllib

    from harmonic_gait.gait.gaitfile import load_gait
    from harmonic_gait.tune.tuning import tune_gait

    out = tmp_path / "tune"
    kwargs = dict(out=out, trials=1, steps=2, seed=1, initial=load_preset("paper"), progress=False)
    tune_gait(None, 0.08, feedforward=True, **kwargs)  # the paper's walk is feasible at once
    for name in ("study-feasibility.toml", "study.toml"):
        assert tomllib.loads((out / name).read_text())["study"]["feedforward"] is True
    assert json.loads((out / "tune.json").read_text())["feedforward"] is True
    assert load_gait(out / "feasibility" / "feasible_gait.toml").gait.feedforward is True
    assert load_gait(out / "gait.toml").gait.feedforward is True
    with pytest.raises(ConfigError):
        tune_gait(None, 0.08, **kwargs)  # the same folder, another request


def test_the_loop_on_feedforward_drives_runs_the_feedforward_gains(sim):
    """Closed loop with the feedforward, the DCM gain and CoP weight are the table's
    ``feedforward_`` keys (§16.9): two tables that differ only in their plain keys walk
    the same, bit for bit, and the result records the gains that ran; without the
    feedforward the plain keys are those that run, and the two tables walk apart."""
    from harmonic_gait.control.stabiliser import stabiliser_config

    base = stabiliser_config(sim.robot)
    other = base.model_copy(update={"dcm_gain": 0.5, "planned_cop_weight": 0.0})
    paper = load_preset("paper")

    def run(config, feedforward):
        opts = SimOptions(stabiliser=config, feedforward=feedforward)
        trajectory, plan = _short(sim, paper)
        return sim.run(trajectory, **plan, options=opts)

    a, b = run(base, True), run(other, True)
    np.testing.assert_array_equal(a.series.foot_moment, b.series.foot_moment)
    assert a.stabiliser.dcm_gain == base.feedforward_dcm_gain
    assert a.stabiliser.planned_cop_weight == base.feedforward_cop_weight
    c, d = run(base, False), run(other, False)
    assert c.stabiliser.dcm_gain == base.dcm_gain
    n = min(len(c.series), len(d.series))  # (the weak table may fall)
    assert np.abs(c.series.foot_moment[:n] - d.series.foot_moment[:n]).max() > 1.0


def _short(sim, gait):
    """The trajectory of ``gait`` with no steady step, and its frames and walk."""
    planned = plan_trajectory(gait, sim.robot, steps=0)
    return planned.trajectory, {"frames": planned.frames, "walk": planned.walk}
