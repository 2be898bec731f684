"""Tests of the detailed model (docs/method.md §7, 8, 11): simulation, measurements, criteria."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os

if "DISPLAY" not in os.environ:  # offscreen rendering for the video test
    os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from harmonic_gait.control.sensors import TYPICAL_NOISE, SensorModel, SensorNoise, SensorReading
from harmonic_gait.control.stabiliser import (
    PlanTick,
    Stabiliser,
    StabiliserConfig,
    stabiliser_config,
)
from harmonic_gait.exceptions import ConfigError, UnreachablePoseError
from harmonic_gait.gait.frames import LIFT_HEIGHT
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.robot.robotfile import ROBOTS_DIR, load_robot
from harmonic_gait.sim.drives import (
    ContactConfig,
    DriveConfig,
    SimulationConfig,
    hermite,
    slew_limit,
    slew_rows,
    slew_step,
)
from harmonic_gait.sim.perturbations import Perturbations, Push
from harmonic_gait.sim.simulation import (
    FLOOR,
    ControlPlan,
    FallEvent,
    SimOptions,
    Simulator,
    simulate_trajectory,
    simulate_walk,
    simulation_config,
    stabilised_options,
    standing_trajectory,
)
from robot_files import LAB_MODEL, lab_robot_text, lab_robot_variant

LAB_MODEL_PATH = ROBOTS_DIR / "lab_biped.xml"

G = 9.81


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def sim(robot):
    return Simulator(robot)


@pytest.fixture(scope="module")
def standing(sim):
    return sim.run(standing_trajectory(sim.robot, 1.0))


@pytest.fixture(scope="module")
def paper_walk(sim):
    return simulate_walk(load_preset("paper"), steps=10, simulator=sim)


# -- drive model -----------------------------------------------------------------------


def test_drives_are_compiled_as_lagged_position_servos(sim):
    m, d = sim.model, sim.config.drive
    assert m.nu == 12 and m.na == 12
    assert tuple(sim.actuated_joints) == sim.robot.joint_names
    assert np.all(m.actuator_dyntype == mujoco.mjtDyn.mjDYN_FILTEREXACT)
    np.testing.assert_allclose(m.actuator_dynprm[:, 0], 1.0 / (2 * math.pi * d.bandwidth))
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], d.kp)
    np.testing.assert_allclose(m.actuator_biasprm[:, 1:3], np.tile([-d.kp, -d.kv], (12, 1)))
    np.testing.assert_allclose(m.actuator_forcerange, np.tile([-3000.0, 3000.0], (12, 1)))
    assert m.opt.timestep == pytest.approx(0.001)


def test_hermite_reproduces_a_cubic_and_clamps():
    tf = np.linspace(0.0, 1.0, 11)
    f = lambda t: 2 * t**3 - t**2 + 0.5 * t  # noqa: E731
    df = lambda t: 6 * t**2 - 2 * t + 0.5  # noqa: E731
    t = np.linspace(-0.1, 1.1, 301)
    y = hermite(tf, f(tf)[:, None], df(tf)[:, None], t)[:, 0]
    inside = (t >= 0) & (t <= 1)
    np.testing.assert_allclose(y[inside], f(t[inside]), atol=1e-12)
    assert y[0] == pytest.approx(f(0.0)) and y[-1] == pytest.approx(f(1.0))


def test_hermite_follows_scipys_cubic_hermite_spline_on_every_interval():
    """On a non-cubic (where any interval's cubic would not do for another's) against
    SciPy's ``CubicHermiteSpline`` of the same values and slopes, uneven frames, times on
    the frames themselves and between; two frames make one cubic, one frame a constant."""
    from scipy.interpolate import CubicHermiteSpline

    tf = np.array([0.0, 0.1, 0.25, 0.3, 0.6, 1.0])
    y = np.stack([np.sin(3 * tf), np.exp(tf)], axis=1)
    dy = np.stack([3 * np.cos(3 * tf), np.exp(tf)], axis=1)
    t = np.sort(np.concatenate([tf, np.linspace(0.0, 1.0, 37)]))
    expected = CubicHermiteSpline(tf, y, dy)(t)
    np.testing.assert_allclose(hermite(tf, y, dy, t), expected, rtol=0, atol=1e-13)
    two = CubicHermiteSpline(tf[:2], y[:2], dy[:2])(t[t <= 0.1])
    np.testing.assert_allclose(hermite(tf[:2], y[:2], dy[:2], t[t <= 0.1]), two, atol=1e-13)
    one = hermite(tf[:1], y[:1], dy[:1], t)
    np.testing.assert_array_equal(one, np.repeat(y[:1], t.size, axis=0))


def test_slew_limit_bounds_the_command_rate():
    u = np.zeros((10, 2))
    u[3:, 0] = 1.0  # a step
    out, hits = slew_limit(u, 0.01, 10.0)  # 0.1 rad per step
    assert hits == 7  # steps 3..9 ramp at 0.1 rad each
    assert np.max(np.abs(np.diff(out, axis=0))) <= 0.1 + 1e-12
    np.testing.assert_allclose(out[-1], [0.7, 0.0])
    same, none = slew_limit(u * 0.05, 0.01, 10.0)
    assert none == 0 and same is not None


def test_one_slew_step_moves_each_joint_by_at_most_the_limit_both_ways():
    """By hand, steps of 0.25 rad (exact in binary): a joint 1 rad up and one 1 rad down
    move 0.25 each way, one within the limit reaches its target, and a step of exactly
    the limit is not a hit."""
    prev = np.array([0.0, 0.5, 2.0])
    assert slew_step(prev, np.array([1.0, 0.625, 1.0]), 0.25)
    np.testing.assert_array_equal(prev, [0.25, 0.625, 1.75])
    assert not slew_step(prev, np.array([0.5, 0.375, 1.5]), 0.25)  # each exactly 0.25
    np.testing.assert_array_equal(prev, [0.5, 0.375, 1.5])


@pytest.mark.parametrize("jump", [1.0, -1.0])
def test_a_stretch_is_limited_like_the_whole_command_array(jump):
    """``slew_rows`` (a stretch after the command ``prev``, the closed loop's path)
    against ``slew_limit`` of ``prev`` and the stretch as one array: a jump of ``jump``
    rad on one joint and ``-jump`` on another at the stretch's first row, rows that then
    move as a ramp within the limit; rows limited, the counts, and ``prev`` kept."""
    du = 0.25
    prev = np.array([0.0, 0.0, 0.5])
    ramp = 0.0625 * np.arange(5)[:, None] * np.array([jump, -jump, 0.0])  # away from prev
    for n_rows in (2, 5):  # the limit acts on every row, then on the first 4 only
        rows = (ramp + np.array([jump, -jump, 0.5]))[:n_rows].copy()
        whole, hits = slew_limit(np.vstack([prev, rows]), 1.0, du)
        prev_kept = prev.copy()
        n_hit, last_hit = slew_rows(rows, prev, du, np.zeros(3))
        np.testing.assert_allclose(rows, whole[1:], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(prev, prev_kept)
        # 1 rad at 0.25 a row against the ramp's 0.0625: rows 0-3 limited, row 4 exact
        assert hits == min(4, n_rows)
        assert (n_hit, last_hit) == (hits, n_rows == 2), n_rows
    calm = ramp + prev  # a stretch within the limit from its first row on
    assert slew_rows(calm, prev, du, np.zeros(3)) == (0, False)
    np.testing.assert_array_equal(calm, ramp + prev)
    edge = np.array([[du, -du, 0.5]])  # exactly the limit: kept
    assert slew_rows(edge, prev, du, np.zeros(3)) == (0, False)


# -- configuration ---------------------------------------------------------------------


def test_simulation_table_is_validated():
    with pytest.raises(ConfigError) as err:
        SimulationConfig.from_table({"drive": {"kp": -1.0}}, "robot.toml")
    assert (err.value.source, err.value.field, err.value.value) == (
        "robot.toml",
        "simulation.drive.kp",
        -1.0,
    )
    assert err.value.allowed == "Input should be greater than 0"
    for table, model, field in [
        ({"drive": {"stiffness": 1.0}}, DriveConfig, "simulation.drive.stiffness"),
        ({"contact": {"stiffness": 1.0}}, ContactConfig, "simulation.contact.stiffness"),
        ({"stiffness": 1.0}, SimulationConfig, "simulation.stiffness"),
    ]:
        with pytest.raises(ConfigError) as err:
            SimulationConfig.from_table(table, "robot.toml")
        assert (err.value.source, err.value.field, err.value.value) == ("robot.toml", field, 1.0)
        assert err.value.allowed == f"unknown key; valid keys: {list(model.model_fields)}"
    cfg = SimulationConfig.from_table({"contact": {"solref": [0.01, 0.8]}})
    assert cfg.contact.solref == (0.01, 0.8) and cfg.drive.kp == 3.0e4


def test_with_drive_changes_the_named_drive_parameters_only():
    cfg = SimulationConfig()
    fast = cfg.with_drive(kp=2.0e4, velocity_limit=0.5)
    assert (fast.drive.kp, fast.drive.velocity_limit) == (2.0e4, 0.5)
    rest = fast.drive.model_dump(exclude={"kp", "velocity_limit"})
    assert rest == cfg.drive.model_dump(exclude={"kp", "velocity_limit"})
    assert fast.contact == cfg.contact and cfg.drive.kp == 3.0e4
    for change, field in [
        ({"kp": -1.0}, "simulation.drive.kp"),
        ({"gain": 1.0}, "simulation.drive.gain"),
    ]:
        with pytest.raises(ConfigError) as err:
            cfg.with_drive(**change)
        assert (err.value.source, err.value.field) == ("<library call>", field)


def test_drive_armature_is_set_per_joint_role(robot):
    """``drive.armature`` replaces the model's armature (0.1 kg m^2 in the MJCF) on the
    leg joints of the roles it lists, both legs; the other roles keep the model's."""
    with pytest.raises(ConfigError, match=r"simulation\.drive\.armature.*elbow.*roles"):
        SimulationConfig.from_table({"drive": {"armature": {"elbow": 0.01}}}, "robot.toml")
    with pytest.raises(ConfigError, match=r"simulation\.drive\.armature\.knee"):
        SimulationConfig.from_table({"drive": {"armature": {"knee": -0.01}}}, "robot.toml")
    cfg = SimulationConfig.from_table({"drive": {"armature": {"knee": 0.025, "hip_roll": 0.01}}})
    m = Simulator(robot, cfg).model
    expected = {"knee": 0.025, "hip_roll": 0.01}
    for leg in robot.legs.values():
        for name, role in zip(leg.joints, leg.roles, strict=True):
            dof = m.jnt_dofadr[m.joint(name).id]
            assert m.dof_armature[dof] == pytest.approx(expected.get(role, 0.1)), name


def test_drive_armature_adds_to_the_joint_inertia(robot):
    """A torque step on the left knee accelerates the floating robot (unconstrained
    acceleration) by M'^-1 e_k dtau, with M' the mass matrix of the model without the
    setting plus (armature - 0.1) on both knees' diagonal entries (0.1: the MJCF's own
    armature)."""
    arm, dq = 0.4, 0.01
    table = {"drive": {"armature": {"knee": arm}, "bandwidth": 0}}
    sims = (
        Simulator(robot, SimulationConfig.from_table(table)),
        Simulator(robot, SimulationConfig.from_table({"drive": {"bandwidth": 0}})),
    )
    name = robot.legs["left"].joints[robot.legs["left"].roles.index("knee")]

    def accelerations(sim):
        m = sim.model
        d = mujoco.MjData(m)
        d.qpos[:] = robot.nominal_qpos
        d.qpos[2] += 1.0  # in the air: no contact
        hold = [d.qpos[m.jnt_qposadr[m.joint(j).id]] for j in sim.actuated_joints]
        out = []
        for extra in (0.0, dq):
            d.ctrl[:] = hold
            d.ctrl[sim.actuated_joints.index(name)] += extra
            mujoco.mj_forward(m, d)
            out.append(d.qacc.copy())
        return m, d, out[1] - out[0]

    m, _, dqacc = accelerations(sims[0])
    m0, d0, _ = accelerations(sims[1])
    full = np.zeros((m0.nv, m0.nv))
    mujoco.mj_fullM(m0, d0, full)
    for leg in robot.legs.values():  # both knees get the setting
        knee = m0.jnt_dofadr[m0.joint(leg.joints[leg.roles.index("knee")]).id]
        full[knee, knee] += arm - 0.1
    k = m0.jnt_dofadr[m0.joint(name).id]
    dtau = np.zeros(m0.nv)
    dtau[k] = sims[0].config.drive.kp * dq
    np.testing.assert_allclose(dqacc, np.linalg.solve(full, dtau), rtol=1e-6, atol=1e-9)
    assert m.dof_armature[k] == arm


def test_robot_file_carries_a_simulation_table(tmp_path, robot):
    text = lab_robot_text()
    text = text[: text.index("[simulation]")]  # replace the shipped table
    text += "\n[simulation]\ntimestep = 0.002\n[simulation.drive]\nkp = 2.0e4\nbandwidth = 0\n"
    path = tmp_path / "biped.toml"
    path.write_text(text, encoding="utf-8")
    other = load_robot(path)
    cfg = simulation_config(other)
    assert cfg.drive.kp == 2.0e4 and cfg.timestep == 0.002
    m = Simulator(other).model
    assert m.opt.timestep == 0.002 and m.na == 0  # no lag: no actuator state
    assert simulation_config(robot) == SimulationConfig()


# -- standing still --------------------------------------------------------------------


def test_standing_forces_carry_the_weight(standing, robot):
    s = standing.series
    assert not standing.fell
    weight = robot.total_mass * G
    fz = s.foot_force[:, :, 2].sum(axis=1)
    np.testing.assert_allclose(fz, weight, rtol=0.01)
    assert s.contact.all()
    np.testing.assert_allclose(s.foot_force[:, 0], s.foot_force[:, 1], atol=1e-6)  # symmetric


def test_standing_moments_match_the_com_offset(standing):
    """Static equilibrium: the ground wrench balances gravity through the measured CoM."""
    s = standing.series
    g = np.column_stack([s.com[:, :2], np.zeros(len(s))])  # CoM on the floor
    total = np.zeros((len(s), 3))
    for i in range(2):
        # feet are flat and yaw-free: foot frame == world axes
        total += s.foot_moment[:, i] + np.cross(s.sole_position[:, i] - g, s.foot_force[:, i])
    weight = s.foot_force[:, :, 2].sum(axis=1)
    assert np.max(np.abs(total[:, :2])) < 0.001 * weight.max()  # within a 1 mm lever
    # each foot: the CoP lies under the CoM in x
    for i in range(2):
        my_expected = -(s.com[:, 0] - s.sole_position[:, i, 0]) * s.foot_force[:, i, 2]
        np.testing.assert_allclose(s.foot_moment[:, i, 1], my_expected, atol=2.0)
    np.testing.assert_allclose(s.zmp, s.com[:, :2], atol=1e-3)
    assert abs(s.foot_moment[-1, 0, 1]) > 5.0  # the CoM really is off the sole centres


def test_ft_sensor_reads_minus_the_ground_reaction(standing, robot):
    """The lab biped's sole sensors (pad -> foot) read -F_grf plus the pad weight."""
    s = standing.series
    pad = 0.6 * G
    np.testing.assert_allclose(s.ft_force[:, :, 2], -(s.foot_force[:, :, 2] - pad), atol=0.5)
    np.testing.assert_allclose(s.ft_torque[:, :, :2], -s.foot_moment[:, :, :2], atol=0.5)


def test_contact_sensor_matches_plain_contact_force_loop(sim):
    """The compiled foot wrench equals a per-contact ``mj_contactForce`` sum (reference)."""
    robot = sim.robot
    gait = load_preset("paper")
    from harmonic_gait.gait.walk import plan_walk
    from harmonic_gait.robot.ik import WholeBodyIK

    walk = plan_walk(gait, 0)
    frames = walk.frames()
    traj = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    m, d = sim.model, sim.data
    t = np.arange(3300) * m.opt.timestep
    ctrl, _ = sim.controls(traj, t)
    mujoco.mj_setState(m, d, sim.initial_state(traj, ctrl[0]), mujoco.mjtState.mjSTATE_FULLPHYSICS)
    floor = m.geom(FLOOR).id
    checked = 0
    for k in range(t.size):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d)
        if k % 300 != 299:
            continue
        mujoco.mj_forward(m, d)
        fast = sim.foot_wrenches(d.sensordata.copy())
        for i, side in enumerate(("left", "right")):
            foot = robot.legs[side].foot_body_id
            site = robot.legs[side].sole_site_id
            c, R = d.site_xpos[site], d.site_xmat[site].reshape(3, 3)
            f_ref, m_ref = np.zeros(3), np.zeros(3)
            for j in range(d.ncon):
                con = d.contact[j]
                g1, g2 = int(con.geom1), int(con.geom2)
                other = g2 if g1 == floor else g1 if g2 == floor else -1
                if other < 0 or m.body_rootid[m.geom_bodyid[other]] != m.body_rootid[foot]:
                    continue
                b = int(m.geom_bodyid[other])
                while b not in (foot, 0):
                    b = int(m.body_parentid[b])
                if b != foot:
                    continue
                f6 = np.zeros(6)
                mujoco.mj_contactForce(m, d, j, f6)
                frame = con.frame.reshape(3, 3)
                sign = 1.0 if g1 == floor else -1.0  # force of geom1 on geom2, normal 1 -> 2
                fw = sign * frame.T @ f6[:3]
                tw = sign * frame.T @ f6[3:]
                f_ref += fw
                m_ref += tw + np.cross(con.pos - c, fw)
            np.testing.assert_allclose(fast["force"][0, i], R.T @ f_ref, atol=1e-6 * 2200)
            np.testing.assert_allclose(fast["moment"][0, i], R.T @ m_ref, atol=1e-6 * 2200)
            checked += f_ref[2] > 0
    assert checked >= 12  # both feet, including single support with a tilting foot


# -- runs ------------------------------------------------------------------------------


def test_runs_are_bit_for_bit_repeatable(sim):
    traj = standing_trajectory(sim.robot, 0.6)
    a = sim.run(traj).series
    b = simulate_trajectory(traj, sim.robot).series
    for name in ("foot_force", "foot_moment", "qpos", "torque", "com"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


def test_impossible_gait_is_reported_as_a_fall(sim):
    """CoM kept between the feet in single support: the robot topples toward the lifted foot."""
    gait = load_preset("paper", {"com_shift": 0.0})
    res = simulate_walk(gait, steps=1, simulator=sim)
    assert res.fell and res.status == "fell"
    assert 2.25 < res.fall.time < 5.0  # after lift-off (t = 2.25 s), within the start module
    assert res.fall.cause in ("tilt", "base_drop", "other_contact")
    assert res.fall.detail
    assert res.series.t[-1] == pytest.approx(res.fall.time)
    summary = res.summary()
    assert summary["fell"] is True and summary["fall_time_s"] == pytest.approx(res.fall.time)
    assert summary["steps_completed"] == 0


def test_unreachable_frame_raises(sim):
    with pytest.raises(UnreachablePoseError):
        simulate_walk(load_preset("paper", {"body_tilt": 0.4}), steps=1, simulator=sim)


def test_paper_walk_stands_and_keeps_its_speed(paper_walk):
    res = paper_walk
    c = res.criteria
    assert not res.fell, res.fall
    assert c.steps_completed == 12  # start, 10 steady, stop
    assert c.mean_speed == pytest.approx(0.08, rel=0.05)  # Table 1
    assert c.distance == pytest.approx(11 * 0.4, rel=0.05)
    assert c.torque_peak_max < 3000.0 and not c.velocity_limit_exceeded
    # the optimisation baseline on the reference machine (docs/method.md §11: ~290 / 170
    # N m with drives); a plain mean instead of the RMS gives 150, not 169
    assert c.single_support.peak == pytest.approx(310.1, rel=0.005)
    assert c.single_support.rms == pytest.approx(169.0, rel=0.005)
    assert c.peak_foot_moment == pytest.approx(312.0, rel=0.005)  # whole walk
    assert c.rms_foot_moment == pytest.approx(145.0, rel=0.005)
    assert c.mean_speed == pytest.approx(0.0813, rel=0.005)
    print(
        f"\npaper walk, 10 steps: whole walk peak {c.peak_foot_moment:.1f} N m, RMS "
        f"{c.rms_foot_moment:.1f} N m; steady single support peak {c.single_support.peak:.1f} "
        f"N m, RMS {c.single_support.rms:.1f} N m; speed {c.mean_speed:.4f} m/s; "
        f"{res.realtime_factor:.1f}x real time"
    )


def test_paper_walk_criteria_recomputed_from_the_raw_series(paper_walk):
    """Peak, RMS and ZMP margin from the raw foot wrenches with numpy, the windows from
    the planned modules' times and swing sides (not the criteria code)."""
    res, s, walk = paper_walk, paper_walk.series, paper_walk.walk
    c = res.criteria
    rows = np.arange(len(s))
    fz = s.foot_force[:, :, 2]
    contact = fz > SimOptions().contact_threshold
    m = np.sqrt(s.foot_moment[..., 0] ** 2 + s.foot_moment[..., 1] ** 2)
    steady = np.zeros(len(s), dtype=bool)
    support = np.zeros(len(s), dtype=int)
    for mod in walk.modules:
        inside = (s.t >= mod.t_start - 1e-9) & (s.t < mod.t_end - 1e-9)
        support[inside] = 1 if mod.swing_side > 0 else 0  # left swings: right supports
        steady |= inside & (mod.kind == "steady")
    single = s.single_support & steady & contact[rows, support]
    m_support = m[rows, support][single]
    assert c.single_support.samples == m_support.size == 22000  # 10 steps x 2.2 s at 1 kHz
    assert c.single_support.peak == pytest.approx(m_support.max(), rel=1e-12)
    assert c.single_support.rms == pytest.approx(np.sqrt(np.mean(m_support**2)), rel=1e-12)
    m_steady = m[contact & steady[:, None]]
    assert c.steady.rms == pytest.approx(np.sqrt(np.mean(m_steady**2)), rel=1e-12)
    lifted = np.flatnonzero(s.single_support)
    walking = (rows >= lifted[0]) & (rows <= lifted[-1])
    m_walk = m[contact & walking[:, None]]
    assert c.peak_foot_moment == pytest.approx(m_walk.max(), rel=1e-12)
    assert c.rms_foot_moment == pytest.approx(np.sqrt(np.mean(m_walk**2)), rel=1e-12)
    # ZMP margin: CoP of the support foot (-M_y / F_z, M_x / F_z) against the gait's sole
    f = s.foot_force[rows, support]
    mom = s.foot_moment[rows, support]
    cop_x, cop_y = -mom[:, 1] / f[:, 2], mom[:, 0] / f[:, 2]
    length, width = walk.gait.gait.foot_length, walk.gait.gait.foot_width
    margin = np.minimum(length / 2 - np.abs(cop_x), width / 2 - np.abs(cop_y))[single]
    assert c.zmp_margin_min == pytest.approx(margin.min(), rel=1e-9)
    assert 0.0 < c.zmp_margin_min < min(length, width) / 2  # inside the sole


def test_paper_walk_foot_forces_carry_the_robot(paper_walk, robot, sim):
    """Newton for the whole robot: the feet's normal forces are m (g + z''_com), in single
    and double support (feet flat to within a few mrad, so foot z ~ world z)."""
    s = paper_walk.series
    g = -float(sim.model.opt.gravity[2])
    weight = robot.total_mass * g
    com_zdd = np.gradient(np.gradient(s.com[:, 2], s.t), s.t)
    residual = s.foot_force[:, :, 2].sum(axis=1) - robot.total_mass * (g + com_zdd)
    assert np.sqrt(np.mean(residual**2)) < 0.005 * weight
    double = ~s.single_support
    fz_double = s.foot_force[double, :, 2]
    assert np.all(fz_double > SimOptions().contact_threshold)  # both feet carry


def test_summary_and_files(paper_walk, tmp_path):
    files = paper_walk.save(tmp_path, decimation=20)
    names = {p.name for p in files}
    assert names == {"summary.json", "series.npz", "series.csv"}
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in (
        "fell",
        "fall_time_s",
        "steps_completed",
        "distance_m",
        "mean_speed_mps",
        "peak_foot_moment_Nm",
        "rms_foot_moment_Nm",
        "realtime_factor",
    ):
        assert key in summary
    assert summary["fell"] is False and summary["fall_time_s"] is None
    c = paper_walk.criteria
    # one meaning: the whole walk, and its single support, beside it
    assert summary["peak_foot_moment_Nm"] == c.whole_walk.peak
    assert summary["rms_foot_moment_Nm"] == c.whole_walk.rms
    assert summary["single_support_peak_foot_moment_Nm"] == c.whole_walk_single_support.peak
    assert summary["single_support_rms_foot_moment_Nm"] == c.whole_walk_single_support.rms
    assert summary["min_zmp_margin_m"] == c.whole_walk_zmp_margin_min
    assert summary["distance_m"] == c.distance
    assert summary["mean_speed_mps"] == pytest.approx(
        c.distance / (summary["whole_walk_s"][1] - summary["whole_walk_s"][0]), rel=1e-12
    )
    assert summary["null_reasons"] == {
        **{k: "no fall" for k in ("fall_time_s", "fall_cause", "fall_detail")},
        "stabiliser": "open loop (no stabiliser)",
        "sensor_noise": "open loop (no sensors read)",
        "cop_bound_m": "no dynamics filter (the frames' CoM)",
    }
    header = (tmp_path / "series.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "module", "swing_side", "single_support"]
    assert "left_Mx" in header and "tau_right_knee" in header
    with np.load(tmp_path / "series.npz") as z:
        assert z["foot_moment"].shape[1:] == (2, 3)
        assert z["t"].shape[0] == len(paper_walk.series.t[::20])


def test_cli_writes_figures_and_summary(tmp_path):
    from harmonic_gait.commands import simulate

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    simulate.add_parser(sub)
    args = parser.parse_args(["simulate", "--steps", "0", "--out", str(tmp_path)])
    assert args.func(args) == 0
    for name in (
        "summary.json",
        "series.csv",
        "foot_loads.png",
        "zmp_top.png",
        "fig9_comparison.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    assert json.loads((tmp_path / "summary.json").read_text())["fell"] is False


@pytest.mark.parametrize("command", ["simulate", "run"])
@pytest.mark.parametrize("out", ["/proc/forbidden", "file/sub"])
def test_unwritable_output_folder_is_a_one_line_error_before_any_work(
    command, out, tmp_path, monkeypatch, capsys
):
    from harmonic_gait import pipeline
    from harmonic_gait.cli import main
    from harmonic_gait.gait import walk

    def no_work(*args, **kwargs):
        raise AssertionError("planned or simulated before checking --out")

    monkeypatch.setattr(walk, "plan_walk", no_work)  # read by the commands when they run
    monkeypatch.setattr(pipeline, "plan_walk", no_work)
    (tmp_path / "file").write_text("a file, not a folder")
    target = out if out.startswith("/") else str(tmp_path / out)
    assert main([command, "--steps", "1", "--out", target]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"hgait {command}: error: argument --out: '{target}': ")
    assert "cannot write in" in err[0] or "inside the file" in err[0]


def test_video(sim, standing, tmp_path):
    """An MP4 of the standing run read back with imageio-ffmpeg (a test dependency; the
    suite runs headless with MUJOCO_GL=egl): 320 x 240, one frame every 1/5 s from the
    first sample to the last (floor((t1 - t0) fps) + 1 frames), each a picture, not a
    flat colour."""
    import imageio_ffmpeg

    from harmonic_gait.viz.sim_plots import render_video

    path = render_video(sim.robot, standing, tmp_path / "stand.mp4", fps=5, width=320, height=240)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 240) and meta["fps"] == 5
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(240, 320, 3) for f in reader]
    t = standing.series.t
    assert len(frames) == math.floor((t[-1] - t[0]) * 5 + 1e-6) + 1 >= 5
    assert all(f.std() > 10.0 for f in frames)


def test_chunked_rollout_equals_one_rollout(sim):
    """Chunks (fall checks between them) do not change the run: the warm start carries."""
    gait = load_preset("paper")
    a = simulate_walk(gait, steps=0, simulator=sim, options=SimOptions(chunk_duration=0.25))
    b = simulate_walk(gait, steps=0, simulator=sim, options=SimOptions(chunk_duration=100.0))
    assert np.array_equal(a.series.qpos, b.series.qpos)
    assert np.array_equal(a.series.foot_moment, b.series.foot_moment)
    # a chunk must be a finite time: an infinite one is refused before anything runs
    for bad in (0.0, math.inf):
        with pytest.raises(ConfigError) as err:
            simulate_walk(gait, steps=0, simulator=sim, options=SimOptions(chunk_duration=bad))
        assert str(err.value) == f"<library call>: chunk_duration = {bad!r}: a finite time > 0 s"


def test_walk_whose_duration_is_no_multiple_of_the_frame_period_is_complete(sim):
    """0.09 m/s makes a 4.444 s module: the last frame (100 Hz) falls 2 ms short of the
    walk's end. The run is still complete: start and stop module counted, and the whole
    walk ends at the last planned touch-down, not at the last sample: where the stop
    module's slow lowering, h/2 (1 + cos(pi s / T)) from h = (1 - lower_fast_fraction)
    lift_height, comes down to the single-support threshold LIFT_HEIGHT (times scaled by
    T_m / 5 s), to within a frame."""
    gait = load_preset("paper", {"speed": 0.09})
    result = simulate_walk(gait, steps=0, simulator=sim)
    t_m = gait.gait.step_length / gait.gait.speed
    scale = t_m / gait.timing.module_duration
    slow = gait.timing.lower_slow
    h = (1.0 - gait.timing.lower_fast_fraction) * gait.gait.lift_height
    s = slow.T * scale / math.pi * math.acos(2.0 * LIFT_HEIGHT / h - 1.0)
    assert not result.fell
    assert result.criteria.steps_completed == 2
    assert t_m + slow.t_b * scale + s < result.duration  # the stop module's touch-down
    frame = 1.0 / gait.gait.rate  # the plan's single support is known per frame
    assert result.criteria.walk_end == pytest.approx(t_m + slow.t_b * scale + s, abs=frame)


def test_the_loop_is_described_in_one_line_with_what_it_ran_on(paper_walk):
    """``loop_description`` for each kind of run, written out: the open loop, its
    feedforward and filter, and the closed loop's rate, sensor noise (each channel with
    its unit) and latency (one tick, or several)."""

    run = paper_walk
    assert run.loop_description() == "open loop"
    assert dataclasses.replace(run, feedforward=True).loop_description() == (
        "open loop, compliance feedforward"
    )
    filtered = dataclasses.replace(run, cop_bound=0.0125)
    assert filtered.loop_description() == "open loop, CoP bound 12.5 mm"
    closed = dataclasses.replace(run, stabiliser=StabiliserConfig(rate=250.0))
    assert closed.loop_description() == "stabilised (250 Hz)"
    noise = SensorNoise(force=2.5, torque=0.5, attitude=0.01, angular_velocity=0.02, joints=1e-3)
    noisy = dataclasses.replace(
        closed, sensor_noise=noise, sensor_latency=3, feedforward=True, cop_bound=0.03
    )
    assert noisy.loop_description() == (
        "stabilised (250 Hz, sensor noise F/T 2.5 N 0.5 N·m, IMU 0.01 rad 0.02 rad/s, "
        "encoders 0.001 rad, latency 3 ticks), compliance feedforward, CoP bound 30 mm"
    )
    late = dataclasses.replace(closed, sensor_latency=1)
    assert late.loop_description() == "stabilised (250 Hz, latency 1 tick)"


def test_the_headline_gives_the_summary_s_figures_in_its_units(paper_walk):
    """The two console lines written out from the summary's own figures (the margin in
    mm), and a fallen run's first line starting with its fall."""

    s = paper_walk.summary()
    assert paper_walk.headline() == [
        f"no fall; {s['steps_completed']} steps; whole walk {s['distance_m']:.2f} m at "
        f"{s['mean_speed_mps']:.4f} m/s (steady part {s['steady_mean_speed_mps']:.4f} m/s)",
        f"foot moment peak/RMS: whole walk {s['peak_foot_moment_Nm']:.0f}/"
        f"{s['rms_foot_moment_Nm']:.0f} N·m, single support "
        f"{s['single_support_peak_foot_moment_Nm']:.0f}/"
        f"{s['single_support_rms_foot_moment_Nm']:.0f} N·m; min ZMP margin "
        f"{1000 * s['min_zmp_margin_m']:.1f} mm",
    ]
    assert s["steps_completed"] == 12 and abs(s["min_zmp_margin_m"]) < 0.01
    fall = FallEvent(time=1.25, cause="tilt", detail="base tilted 0.600 rad")
    fell = dataclasses.replace(paper_walk, status="fell", fall=fall)
    assert fell.headline()[0].startswith(
        "fell at t = 1.25 s (tilt: base tilted 0.600 rad); 12 steps; whole walk "
    )


def test_a_standing_trajectory_holds_the_nominal_pose_at_its_rate(robot):
    """Frames every 1 / rate s from 0 to the duration inclusive, even where the product
    of the two rounds below an integer (0.29 s x 100 Hz = 28.999999999999996): 30
    frames to 0.29 s; the nominal base pose and joints, no motion, no IK."""
    traj = standing_trajectory(robot, 0.29)
    assert len(traj) == 30
    np.testing.assert_allclose(traj.t, np.arange(30) / 100.0, rtol=0, atol=1e-15)
    assert traj.t[-1] == pytest.approx(0.29, abs=1e-12)
    q, a = robot.nominal_qpos, robot.base_qpos_adr
    np.testing.assert_array_equal(traj.base_position, np.tile(q[a : a + 3], (30, 1)))
    np.testing.assert_array_equal(traj.base_quaternion, np.tile(q[a + 3 : a + 7], (30, 1)))
    np.testing.assert_array_equal(traj.joints, np.tile(q[robot.qpos_adr], (30, 1)))
    np.testing.assert_array_equal(traj.joint_velocities, 0.0)
    assert traj.joint_velocities.shape == (30, 12)
    assert traj.joint_names == robot.joint_names and traj.robot == robot.name
    assert traj.iterations.dtype == np.int64 and not traj.iterations.any()
    np.testing.assert_array_equal(traj.residual, np.zeros(30))
    assert traj.method == ("nominal",) * 30
    assert len(standing_trajectory(robot, 1.0, rate=20.0)) == 21  # its rate, not 100 Hz


def test_simulate_trajectory_is_a_simulator_of_its_options_run_once(robot):
    """The one-call form against the simulator built by hand with the same physics
    (a 2-ms step) and perturbations (a heavier robot): the same series bit for bit,
    and the frames and walk handed on to the result."""
    from harmonic_gait.gait.walk import plan_walk

    config = simulation_config(robot).model_copy(update={"timestep": 0.002})
    heavy = Perturbations(mass_scale=1.2)
    opts = SimOptions(config=config, perturbations=heavy)
    walk = plan_walk(load_preset("paper"), steps=1)
    stand = standing_trajectory(robot, 0.2)
    frames = walk.frames(rate=100.0)
    frames = frames.slice(frames.t < 0.2 + 1e-9)  # one per trajectory sample
    got = simulate_trajectory(stand, robot, frames=frames, walk=walk, options=opts)
    ref = Simulator(robot, config, heavy).run(stand, frames=frames, walk=walk, options=opts)
    np.testing.assert_array_equal(got.series.t, ref.series.t)
    np.testing.assert_array_equal(got.series.foot_force, ref.series.foot_force)
    assert np.diff(got.series.t)[0] == pytest.approx(0.002)
    light = Simulator(robot, config).run(stand, options=SimOptions(config=config))
    assert got.series.foot_force[-1, :, 2].sum() > 1.1 * light.series.foot_force[-1, :, 2].sum()
    assert got.frames is frames and got.walk is walk
    assert got.perturbations.mass_scale == 1.2 and got.robot == robot.name


def test_simulate_trajectory_loads_the_robot_file_it_is_given(tmp_path, robot):
    """A robot file's path (here the laboratory biped under another name) is loaded; no
    robot is the laboratory biped."""
    twin = lab_robot_variant(tmp_path, 'name = "lab_biped"', 'name = "twin"', "twin.toml")
    stand = standing_trajectory(robot, 0.05)
    assert simulate_trajectory(stand, twin).robot == "twin"
    assert simulate_trajectory(stand).robot == "lab_biped"


def test_the_summary_has_every_key_and_what_each_run_put_there(paper_walk):
    """Every key of ``summary()`` by name, the run's own values in the plain ones, and a
    closed-loop, fallen variant: its fall, the stabiliser's and the noise's tables as
    dicts, the latency."""

    run = paper_walk
    s = run.summary()
    assert set(s) == {
        "robot", "gait", "status", "fell", "fall_time_s", "fall_cause", "fall_detail",
        "duration_s", "simulated_s", "steps_completed", "whole_walk_s", "distance_m",
        "mean_speed_mps", "peak_foot_moment_Nm", "rms_foot_moment_Nm",
        "single_support_peak_foot_moment_Nm", "single_support_rms_foot_moment_Nm",
        "min_zmp_margin_m", "steady_mean_speed_mps", "realtime_factor", "stabilised",
        "feedforward", "cop_bound_m", "wall_time_s", "velocity_limit_hits",
        "perturbations", "stabiliser", "sensor_noise", "sensor_latency_ticks",
        "null_reasons", "criteria", "simulation",
    }  # fmt: skip
    assert (s["robot"], s["gait"], s["status"]) == ("lab_biped", run.gait, "completed")
    assert run.gait == "paper"
    assert s["duration_s"] == run.duration and s["simulated_s"] == float(run.series.t[-1])
    assert s["wall_time_s"] == run.wall_time and s["wall_time_s"] is not run.wall_time
    assert s["velocity_limit_hits"] == run.velocity_limit_hits
    assert (s["stabilised"], s["feedforward"], s["sensor_latency_ticks"]) == (False, False, 0)
    assert s["stabiliser"] is None and s["sensor_noise"] is None
    cfg = StabiliserConfig(rate=250.0)
    noise = SensorNoise(force=2.0, joints=1e-3)
    fall = FallEvent(time=2.5, cause="base_drop", detail="base 0.300 m below")
    closed = dataclasses.replace(
        run,
        status="fell",
        fall=fall,
        stabiliser=cfg,
        sensor_noise=noise,
        sensor_latency=2,
        feedforward=True,
        velocity_limit_hits=7,
    )
    c = closed.summary()
    assert (c["fell"], c["fall_time_s"], c["fall_cause"], c["fall_detail"]) == (
        True, 2.5, "base_drop", "base 0.300 m below"
    )  # fmt: skip
    assert c["status"] == "fell" and c["stabilised"] and c["feedforward"]
    assert c["stabiliser"] == cfg.model_dump() and c["sensor_noise"] == noise.model_dump()
    assert c["sensor_latency_ticks"] == 2 and c["velocity_limit_hits"] == 7
    assert not {"fall_time_s", "stabiliser", "sensor_noise"} & set(c["null_reasons"])
    # a figure nobody measured: no wall time (an infinite factor), a duration not a number
    unmeasured = dataclasses.replace(run, wall_time={}, duration=math.nan).summary()
    assert unmeasured["realtime_factor"] is None and unmeasured["duration_s"] is None
    assert unmeasured["null_reasons"]["realtime_factor"] == "no wall time was measured"
    assert unmeasured["null_reasons"]["duration_s"] == "not computed"


def test_a_run_is_saved_whole_every_fifth_step_by_default(tmp_path, robot):
    """``save``: ``summary.json`` as the summary indented by 2, the series every 5th
    step unless told (a decimation below 1 keeps all), the joint names in the npz,
    floats to 7 significant digits in the csv, and in closed loop the stabiliser's
    log as its own save writes it."""
    run = simulate_trajectory(
        standing_trajectory(robot, 0.3), robot, options=stabilised_options(robot)
    )
    n = len(run.series)
    files = run.save(tmp_path / "a")
    assert [p.name for p in files] == [
        "summary.json",
        "series.npz",
        "series.csv",
        "stabiliser.csv",
    ]
    assert (tmp_path / "a" / "summary.json").read_text() == json.dumps(run.summary(), indent=2)
    with np.load(tmp_path / "a" / "series.npz") as z:
        kept = z["t"]
        assert tuple(z["joint_names"]) == robot.joint_names
    np.testing.assert_array_equal(kept, run.series.t[::5])
    assert len(kept) == -(-n // 5) and n > 100
    rows = (tmp_path / "a" / "series.csv").read_text().splitlines()
    assert len(rows) == 1 + len(kept)
    mantissas = [
        v.lstrip("-").split("e")[0].replace(".", "").lstrip("0") for v in rows[1].split(",")
    ]
    assert max(len(m) for m in mantissas) == 7  # %.7g: the forces carry 7 significant digits
    run.stabiliser_log.save(tmp_path / "log.csv")
    assert (tmp_path / "a" / "stabiliser.csv").read_text() == (tmp_path / "log.csv").read_text()
    run.save(tmp_path / "b", decimation=0)
    with np.load(tmp_path / "b" / "series.npz") as z:
        assert len(z["t"]) == n


def test_stabilised_options_read_the_robot_s_table_and_refuse_sensors_open_loop(robot):
    """The closed loop's options: the robot file's ``[stabiliser]`` table, the typical
    noise scaled, the latency and seed as given, other fields passed on; open loop none
    of it, and sensor settings there refused, as are a negative or non-finite noise and
    a negative latency, each in one line."""
    opts = stabilised_options(
        robot, sensor_noise=2.0, sensor_latency=3, sensor_seed=9, log_decimation=4
    )
    assert opts.stabiliser == stabiliser_config(robot)
    assert opts.sensor_noise == TYPICAL_NOISE.scaled(2.0)
    assert opts.sensor_noise.force == 2.0 * TYPICAL_NOISE.force > 0.0
    assert (opts.sensor_latency, opts.sensor_seed, opts.log_decimation) == (3, 9, 4)
    exact = stabilised_options(robot)
    assert exact.sensor_noise is None and (exact.sensor_latency, exact.sensor_seed) == (0, 0)
    open_loop = stabilised_options(robot, stabiliser=False, log_decimation=4)
    assert open_loop == SimOptions(log_decimation=4) and open_loop.stabiliser is None
    refusals = [
        ({"sensor_noise": -1.0}, "sensor_noise = -1.0: a finite number >= 0"),
        ({"sensor_noise": math.inf}, "sensor_noise = inf: a finite number >= 0"),
        ({"sensor_latency": -1}, "sensor_latency = -1: an integer >= 0"),
        (
            {"stabiliser": False, "sensor_noise": 0.5},
            "sensor_noise = 0.5: only with the stabiliser (the open loop reads no sensor)",
        ),
        (
            {"stabiliser": False, "sensor_latency": 2},
            "sensor_latency = 2: only with the stabiliser (the open loop reads no sensor)",
        ),
    ]
    for kwargs, message in refusals:
        with pytest.raises(ConfigError) as err:
            stabilised_options(robot, **kwargs)
        assert str(err.value) == f"<library call>: {message}", kwargs


def test_the_summary_is_plain_json_types_whatever_numpy_put_in(paper_walk):
    """NumPy integers, booleans and floats in a result come out of ``summary()`` as
    Python's own int, bool and float (a non-finite float as None)."""
    run = dataclasses.replace(
        paper_walk,
        velocity_limit_hits=np.int64(7),
        feedforward=np.bool_(True),
        duration=np.float64(36.5),
    )
    s = run.summary()
    assert type(s["velocity_limit_hits"]) is int and s["velocity_limit_hits"] == 7
    assert type(s["feedforward"]) is bool and s["feedforward"] is True
    assert type(s["duration_s"]) is float and s["duration_s"] == 36.5
    json.dumps(s, allow_nan=False)


def test_simulate_walk_hands_its_options_and_the_gait_s_on(robot):
    """The one call of §7 plans at the options' rate, steps with the options' physics,
    takes the drives' feedforward from the gait unless the options say, and reports the
    gait's name and the time IK took."""
    gait = load_preset("paper", {"feedforward": True})
    config = simulation_config(robot).model_copy(update={"timestep": 0.002})
    res = simulate_walk(gait, robot, steps=0, options=SimOptions(rate=40.0, config=config))
    np.testing.assert_allclose(np.diff(res.trajectory.t), 0.025, rtol=1e-9)
    np.testing.assert_allclose(np.diff(res.series.t), 0.002, rtol=1e-6)
    assert res.config.timestep == 0.002 and res.feedforward is True
    assert res.gait == gait.gait.name == "paper" and res.wall_time["ik"] > 0.0
    plain = simulate_walk(
        gait, robot, steps=0, options=SimOptions(rate=40.0, config=config, feedforward=False)
    )
    assert plain.feedforward is False
    assert not np.array_equal(plain.series.command, res.series.command)


@pytest.mark.parametrize("closed", [False, True])
def test_progress_is_reported_after_each_chunk_and_ends_at_the_whole_duration(robot, closed):
    """``progress(simulated, total)`` after every measured chunk: a 0.35-s stand whose
    trajectory starts at t = 0.5 s, in chunks of 0.1 s at 1 ms, reports the time of the
    chunk's last step from the start (0.099, 0.199, 0.299 s) and then the whole 0.35 s,
    always of a total of 0.35 s, open and closed loop alike."""

    stand = standing_trajectory(robot, 0.35)
    stand = dataclasses.replace(stand, t=stand.t + 0.5)
    calls: list[tuple[float, float]] = []
    opts = stabilised_options(
        robot, stabiliser=closed, chunk_duration=0.1, progress=lambda s, t: calls.append((s, t))
    )
    simulate_trajectory(stand, robot, options=opts)
    assert [total for _, total in calls] == pytest.approx([0.35] * 4, abs=1e-12)
    assert [done for done, _ in calls] == pytest.approx([0.099, 0.199, 0.299, 0.35], abs=1e-9)


def test_the_simulation_table_s_errors_name_the_robot_file(tmp_path):
    """A bad ``[simulation]`` value is refused with the robot file's path, the field and
    what is allowed; a robot file without the table gets the defaults."""
    toml = lab_robot_text()
    assert toml.count("timestep = 0.001 ") == 1
    (tmp_path / "bad.toml").write_text(toml.replace("timestep = 0.001 ", "timestep = -0.5 "))
    with pytest.raises(ConfigError) as err:
        simulation_config(load_robot(tmp_path / "bad.toml"))
    assert str(err.value) == (
        f"{tmp_path / 'bad.toml'}: simulation.timestep = -0.5: Input should be greater than 0"
    )
    bare = toml[: toml.index("[simulation]")]
    (tmp_path / "bare.toml").write_text(bare)
    assert simulation_config(load_robot(tmp_path / "bare.toml")) == SimulationConfig()


def test_a_perturbed_scene_keeps_the_nominal_model_beside_it(robot):
    """Model errors (docs/method.md §17.2) act on the simulated scene only: with the body
    mass scaled by 1.5, every body's mass and inertia in ``model`` is 1.5 times the
    unperturbed scene's, and ``nominal_model`` (what the feedforward plans with) is that
    unperturbed scene; without model errors the two are one model."""
    plain = Simulator(robot)
    assert plain.nominal_model is plain.model
    heavy = Simulator(robot, perturbations=Perturbations(mass_scale=1.5))
    assert heavy.nominal_model is not heavy.model
    np.testing.assert_array_equal(heavy.nominal_model.body_mass, plain.model.body_mass)
    np.testing.assert_allclose(heavy.model.body_mass, 1.5 * plain.model.body_mass, rtol=1e-12)
    np.testing.assert_allclose(
        heavy.model.body_inertia, 1.5 * plain.model.body_inertia, rtol=1e-12
    )
    assert heavy.model.body_mass[1:].sum() == pytest.approx(1.5 * robot.total_mass, rel=1e-9)


# -- the closed loop's own mechanics (docs/method.md §16.4) ----------------------------

PUSHED_STAND = Perturbations(pushes=(Push(t=0.3, fx=300.0, fy=-200.0, duration=0.2),))
"""A 1-s stand pushed for 0.2 s: readings that change from tick to tick."""


def _recording_law(seen: list[SensorReading]):
    """``Stabiliser.update`` that keeps a copy of every reading it is given and corrects
    nothing: the walk is then the open loop's, whatever the sensors say."""

    def law(self, reading, plan):
        kept = SensorReading.empty(len(reading.joints))
        kept.copy_from(reading)
        kept.t = reading.t
        seen.append(kept)
        return np.zeros(len(reading.joints))

    return law


def _closed_stand(robot, sim, monkeypatch, **options):
    """The pushed stand in closed loop through :func:`_recording_law`: the result and
    the readings its law was given, tick by tick."""
    seen: list[SensorReading] = []
    monkeypatch.setattr(Stabiliser, "update", _recording_law(seen))
    opts = SimOptions(stabiliser=stabiliser_config(robot), perturbations=PUSHED_STAND, **options)
    result = sim.run(standing_trajectory(robot, 1.0), options=opts)
    monkeypatch.undo()
    return result, seen


def _series_equal(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)


def test_a_closed_loop_whose_law_corrects_nothing_is_the_open_loop_bit_for_bit(
    robot, sim, monkeypatch
):
    """The closed loop steps the same physics as the open loop's C rollout: from the
    same settled state and warm start, with the same commands and the same push, every
    series is equal to the last bit. After the push the base body is pushed no more: an
    unpushed closed loop on the same simulator is a fresh simulator's open loop."""
    closed, seen = _closed_stand(robot, sim, monkeypatch)
    assert len(seen) == 501  # 1 s at 500 Hz, both ends
    stand = standing_trajectory(robot, 1.0)
    open_loop = sim.run(stand, options=SimOptions(perturbations=PUSHED_STAND))
    _series_equal(closed.series, open_loop.series)
    assert np.ptp(closed.series.base_position[:, 1]) > 0.005  # the push moved it
    seen.clear()
    monkeypatch.setattr(Stabiliser, "update", _recording_law(seen))
    unpushed = sim.run(stand, options=SimOptions(stabiliser=stabiliser_config(robot)))
    monkeypatch.undo()
    _series_equal(unpushed.series, Simulator(robot).run(stand).series)


def test_the_loop_reads_its_sensors_through_the_noise_and_latency_it_is_given(
    robot, sim, monkeypatch
):
    """The readings the law is given, against the exact ones of the same run (the law
    corrects nothing, so the walk is the same): with noise, the exact readings through
    a :class:`SensorModel` of the same noise and seed, built here; with a latency of 1 or
    2 ticks, the exact reading of 1 or 2 ticks before (the first one until then)."""
    _, exact = _closed_stand(robot, sim, monkeypatch)
    noise = SensorNoise(force=2.0, torque=0.5, attitude=1e-3, angular_velocity=3e-3)
    _, noisy = _closed_stand(robot, sim, monkeypatch, sensor_noise=noise, sensor_seed=7)
    model = SensorModel(12, noise=noise, seed=7)
    fields = ("foot_force", "foot_torque", "imu_quaternion", "imu_angular_velocity", "joints")
    assert len(noisy) == len(exact)
    for got, true in zip(noisy, exact, strict=True):
        want = model.apply(true)
        for name in fields:
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert np.abs(noisy[100].foot_force - exact[100].foot_force).max() > 0.1
    for latency in (1, 2):
        _, late = _closed_stand(robot, sim, monkeypatch, sensor_latency=latency)
        for k, got in enumerate(late):
            true = exact[max(k - latency, 0)]
            for name in fields:
                np.testing.assert_array_equal(getattr(got, name), getattr(true, name))
        assert not np.array_equal(exact[200].foot_force, exact[199].foot_force)


def test_the_stabiliser_rate_must_be_a_whole_number_of_time_steps(robot, sim):
    """At 1 ms a step, 1000 Hz ticks every step (its log has a tick per step); 300 Hz
    (3.33 steps) and 2000 Hz (half a step) are refused naming the robot file, the field,
    the rate and the time step."""
    stand = standing_trajectory(robot, 0.05)
    every_step = SimOptions(
        stabiliser=stabiliser_config(robot).model_copy(update={"rate": 1000.0})
    )
    result = sim.run(stand, options=every_step)
    assert len(result.stabiliser_log) == len(result.series) == 51
    for rate in (300.0, 2000.0):
        cfg = stabiliser_config(robot).model_copy(update={"rate": rate})
        with pytest.raises(ConfigError) as err:
            sim.run(stand, options=SimOptions(stabiliser=cfg))
        assert str(err.value) == (
            f"{robot.path}: stabiliser.rate = {rate}: a rate whose period is a whole number "
            "of time steps (0.001 s)"
        )


def test_the_control_plan_gives_the_stabiliser_its_row_of_every_field():
    """``fill(tick, k)`` writes row ``k`` of every array, and the time, into the tick."""
    rng = np.random.default_rng(3)
    n, j = 5, 12
    plan = ControlPlan(
        joints=rng.normal(size=(n, j)),
        base_quaternion=rng.normal(size=(n, 4)),
        base_angular_velocity=rng.normal(size=(n, 3)),
        contact=rng.random((n, 2)) > 0.5,
        cop=rng.normal(size=(n, 2, 2)),
        swing_offset=rng.normal(size=(n, 3)),
        t=np.arange(n) * 0.002 + 1.0,
    )
    tick = PlanTick.empty(j)
    for k in (3, 0, 4):
        assert plan.fill(tick, k) is tick
        assert tick.t == plan.t[k]
        for name in ("joints", "base_quaternion", "base_angular_velocity", "contact", "cop"):
            np.testing.assert_array_equal(getattr(tick, name), getattr(plan, name)[k])
        np.testing.assert_array_equal(tick.swing_offset, plan.swing_offset[k])


def _stood_state(robot, sim):
    """The full physics state of ``sim`` after a 0.3-s stand."""
    sim.run(standing_trajectory(robot, 0.3))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(sim.model, spec))
    mujoco.mj_getState(sim.model, sim.data, state, spec)
    return state


def _reading_in(sim, state):
    """What ``sim``'s sensors give the stabiliser in the full physics ``state``."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    mujoco.mj_setState(sim.model, sim.data, state, spec)
    mujoco.mj_forward(sim.model, sim.data)
    return sim.sensor_reading(SensorReading.empty(12), sim.data.sensordata)


def test_a_force_torque_sensor_mounted_turned_is_read_in_the_sole_frame(tmp_path, robot, sim):
    """The same biped with each foot's sensors on a site turned by 90 degrees about the
    sole's z (and the left one also 30 degrees about its x): MuJoCo reads the wrench in
    the turned frame, and the reading the stabiliser gets is turned back into the sole
    frame, equal to the plain biped's in the same state."""
    xml = LAB_MODEL_PATH.read_text(encoding="utf-8")
    for side, quat in (
        ("left", (0.6830127, 0.1830127, 0.1830127, 0.6830127)),  # Rz(90) Rx(30)
        ("right", (0.7071068, 0.0, 0.0, 0.7071068)),  # Rz(90)
    ):
        q = " ".join(f"{v:.7f}" for v in quat)
        xml = xml.replace(
            f'<site name="{side}_sole"/>',
            f'<site name="{side}_sole"/><site name="{side}_ft" quat="{q}"/>',
        )
        for kind in ("force", "torque"):
            xml = xml.replace(
                f'<{kind} name="{side}_foot_{kind}" site="{side}_sole"/>',
                f'<{kind} name="{side}_foot_{kind}" site="{side}_ft"/>',
            )
    assert xml.count('_ft"/>') == 4
    (tmp_path / "turned.xml").write_text(xml, encoding="utf-8")
    path = lab_robot_variant(
        tmp_path, f'model = "{LAB_MODEL}"', f'model = "{(tmp_path / "turned.xml").as_posix()}"'
    )
    turned = Simulator(load_robot(path))
    state = _stood_state(robot, sim)
    readings = []
    for s in (sim, turned):
        reading = _reading_in(s, state)
        raw = s.data.sensordata[s.sensor_columns(s.ft_sensor_names["left"][0], 1)]
        readings.append((reading, raw.copy()))
    (plain, plain_raw), (got, got_raw) = readings
    np.testing.assert_allclose(got.foot_force, plain.foot_force, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.foot_torque, plain.foot_torque, rtol=0, atol=1e-9)
    assert plain.foot_force[0, 2] > 500.0  # the left foot carries half the robot
    # MuJoCo's own reading is in the turned frame: the weight is no longer along its z
    assert abs(got_raw[2]) < 0.9 * abs(plain_raw[2])


def _base_trajectory(robot, t, base_position, base_quaternion):
    """A trajectory of the base alone at times ``t`` (the legs at zero): the plans read
    only its times and its base."""
    from harmonic_gait.robot.ik import JointTrajectory

    n = t.shape[0]
    return JointTrajectory(
        t=t,
        base_position=base_position,
        base_quaternion=base_quaternion,
        joints=np.zeros((n, 12)),
        joint_velocities=np.zeros((n, 12)),
        joint_names=robot.joint_names,
        iterations=np.zeros(n, dtype=np.int64),
        residual=np.zeros(n),
    )


def _rows_of(traj, rows: slice):
    """The frames ``rows`` of a trajectory, every per-frame field cut alike."""
    fields = ("t", "base_position", "base_quaternion", "joints", "joint_velocities")
    return dataclasses.replace(
        traj,
        **{f: getattr(traj, f)[rows] for f in (*fields, "iterations", "residual")},
    )


def _yaw_quaternions(yaw: np.ndarray) -> np.ndarray:
    return np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)])


def test_the_control_plan_holds_each_frame_s_support_and_interpolates_the_attitude(robot, sim):
    """The plan at step times from before the first frame to after the last, on the
    paper walk's frames at 20 Hz and a base that yaws at 0.3 rad/s for 5 s, then 0.1:
    the attitude is the yaw at the (clipped) time, the rate that of the frame interval
    the time lies in (the first one before the walk, the last one at and after its end),
    and the planned support, CoP and swing offset those of the last frame at or before
    the time (held), the swing height measured from the support sole (the same on
    ground 0.1 m up); given CoPs replace the planned ones. Between two frames the
    attitude is interpolated too; a one-frame trajectory holds its attitude without
    rate, and without frames every foot is planned on the ground at its sole centre."""
    from harmonic_gait.control.plan import in_support_frame, planned_support
    from harmonic_gait.gait.walk import plan_walk

    frames = plan_walk(load_preset("paper"), 0).frames(20.0)
    tf = frames.t
    yaw_of = lambda t: np.where(t < 5.0, 0.3 * t, 1.5 + 0.1 * (t - 5.0))  # noqa: E731
    n_f = tf.shape[0]
    traj = _base_trajectory(robot, tf, np.zeros((n_f, 3)), _yaw_quaternions(yaw_of(tf)))
    t = np.array([-0.5, 0.0, 0.013, 4.99, 5.0, 5.01, 7.777, tf[-1], tf[-1] + 1.0])
    joints = np.random.default_rng(1).normal(size=(t.shape[0], 12))
    plan = ControlPlan.build(traj, frames, t, joints, sim.model)
    clipped = np.clip(t, tf[0], tf[-1])
    q = plan.base_quaternion * np.sign(plan.base_quaternion[:, :1])
    np.testing.assert_allclose(q, _yaw_quaternions(yaw_of(clipped)), atol=1e-12)
    np.testing.assert_allclose(plan.base_angular_velocity[:, :2], 0.0, atol=1e-12)
    rates = [0.3, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1, 0.1, 0.1]
    np.testing.assert_allclose(plan.base_angular_velocity[:, 2], rates, atol=1e-9)
    assert plan.joints is joints and plan.t is t
    i = np.array([0, 0, 0, 99, 100, 100, 155, n_f - 1, n_f - 1])  # the frame at or before
    assert np.all(tf[i] <= clipped + 1e-9) and np.all(i < n_f)
    acc = frames.acceleration[:, [6, 7]]
    lift = frames.swing_foot[:, 2] - frames.support[:, 2]
    contact, cop = planned_support(
        frames.com[:, :2], acc, frames.com_z, 9.81, frames.support, lift, frames.swing_side
    )
    np.testing.assert_array_equal(plan.contact, contact[i])
    np.testing.assert_allclose(plan.cop, cop[i], atol=1e-12)
    offset = in_support_frame(frames.support, frames.swing_foot[:, :2])
    np.testing.assert_allclose(plan.swing_offset[:, :2], offset[i], atol=1e-12)
    np.testing.assert_allclose(plan.swing_offset[:, 2], lift[i], atol=1e-12)
    assert lift.max() > 0.03 and not contact.all()  # the walk swings its feet
    given = np.random.default_rng(2).normal(size=(n_f, 2, 2))
    np.testing.assert_array_equal(
        ControlPlan.build(traj, frames, t, joints, sim.model, planned_cop=given).cop, given[i]
    )
    one = _rows_of(traj, slice(3, 4))
    two = _rows_of(traj, slice(3, 5))
    between = ControlPlan.build(two, None, tf[3:5].mean(keepdims=True), joints[:1], sim.model)
    np.testing.assert_allclose(
        between.base_quaternion, _yaw_quaternions(yaw_of(tf[3:5].mean(keepdims=True))), atol=1e-12
    )
    np.testing.assert_allclose(between.base_angular_velocity, [[0.0, 0.0, 0.3]], atol=1e-9)
    # the ground 0.1 m up: the swing offset's height is still the lift above the support
    raised_pose, raised_support = frames.pose.copy(), frames.support.copy()
    raised_pose[:, 2] += 0.1  # swing_z
    raised_support[:, 2] += 0.1
    raised = dataclasses.replace(frames, pose=raised_pose, support=raised_support)
    up = ControlPlan.build(traj, raised, t, joints, sim.model)
    np.testing.assert_allclose(up.swing_offset, plan.swing_offset, atol=1e-12)
    still = ControlPlan.build(one, None, t, joints, sim.model)
    np.testing.assert_allclose(still.base_quaternion, np.tile(traj.base_quaternion[3], (9, 1)))
    np.testing.assert_array_equal(still.base_angular_velocity, np.zeros((9, 3)))
    assert still.contact.dtype == bool and still.contact.all()
    np.testing.assert_array_equal(still.cop, np.zeros((9, 2, 2)))
    np.testing.assert_array_equal(still.swing_offset, np.zeros((9, 3)))


@pytest.mark.parametrize("removed", ["all", "torque"])
def test_a_robot_without_both_foot_sensors_gets_its_own_at_the_soles(
    tmp_path, robot, sim, removed
):
    """The biped's MJCF without its foot sensors, or with the force sensors only: the
    simulation adds a force and a torque sensor at each sole (a foot needs both of its
    own to keep them), on the foot body, where they read what the biped's own (on the
    pad below the foot) read in the same state less the foot body's weight: at rest,
    its force m g along the world's up in the sole frame, and that force's moment about
    the sole centre from the foot's centre of mass."""
    xml = LAB_MODEL_PATH.read_text(encoding="utf-8")
    for side in ("left", "right"):
        kinds = ("force", "torque") if removed == "all" else ("torque",)
        for kind in kinds:
            line = f'<{kind} name="{side}_foot_{kind}" site="{side}_sole"/>'
            assert line in xml
            xml = xml.replace(line, "")
    if removed == "all":
        xml = xml.replace("<sensor>", "").replace("</sensor>", "")
    (tmp_path / "bare.xml").write_text(xml, encoding="utf-8")
    path = lab_robot_variant(
        tmp_path, f'model = "{LAB_MODEL}"', f'model = "{(tmp_path / "bare.xml").as_posix()}"'
    )
    bare = Simulator(load_robot(path))
    assert sim.ft_sensor_names == {
        "left": ("left_foot_force", "left_foot_torque"),
        "right": ("right_foot_force", "right_foot_torque"),
    }
    assert bare.ft_sensor_names == {
        side: (f"hg_{side}_ft_force", f"hg_{side}_ft_torque") for side in ("left", "right")
    }
    state = _stood_state(robot, sim)
    plain, got = _reading_in(sim, state), _reading_in(bare, state)
    d, m = bare.data, bare.model
    for i, side in enumerate(("left", "right")):
        leg = bare.robot.legs[side]
        foot = m.body(leg.foot_body).id
        sole = d.site_xmat[leg.sole_site_id].reshape(3, 3)
        weight = sole.T @ np.array([0.0, 0.0, m.body_mass[foot] * G])  # sole frame
        arm = sole.T @ (d.xipos[foot] - d.site_xpos[leg.sole_site_id])
        # (to 1 mN: after a stand the foot is not quite at rest)
        np.testing.assert_allclose(plain.foot_force[i] - got.foot_force[i], weight, atol=1e-3)
        np.testing.assert_allclose(
            plain.foot_torque[i] - got.foot_torque[i], np.cross(arm, weight), atol=1e-3
        )
    assert m.body_mass[m.body("left_foot").id] == 6.4
    assert plain.foot_force[:, 2].min() > 500.0 and np.abs(plain.foot_torque).max() > 0.1


def test_the_settling_scene_damps_the_free_base_and_nothing_else(sim):
    """Settling (docs/method.md §7) adds viscous damping to the base's free joint only:
    5000 N s/m on its three translations, 1000 N m s/rad on its three rotations; the
    scene the walk runs in keeps its own."""
    settle = sim._settle_model()
    b = sim.robot.base_dof_adr
    added = settle.dof_damping - sim.model.dof_damping
    expected = np.zeros(sim.model.nv)
    expected[b : b + 3] = 5.0e3
    expected[b + 3 : b + 6] = 1.0e3
    np.testing.assert_array_equal(added, expected)
    assert settle is not sim.model


def test_the_stabiliser_s_reading_is_what_each_sensor_measures(robot, sim):
    """In a stood state set moving (a base turning at (0.1, -0.2, 0.3) rad/s, joints
    at 0.05 rad/s) at t = 1.234 s, the reading the stabiliser gets holds, each from
    MuJoCo's own quantities: minus each foot sensor's force and torque (the ground on
    the foot), the base's attitude, its angular velocity in its own frame, every leg
    joint's angle by name (each moved apart a little), and the time. (A simulator of
    its own: the reading's layout is built with it.)"""
    state = _stood_state(robot, sim)
    sim = Simulator(robot)
    m, d = sim.model, sim.data
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    b = robot.base_dof_adr
    d.qvel[b + 3 : b + 6] = (0.1, -0.2, 0.3)
    d.qvel[b + 6 :] = 0.05
    for k, name in enumerate(robot.joint_names):  # every joint a little apart
        d.qpos[m.joint(name).qposadr[0]] += 0.001 * (k + 1)
    d.time = 1.234
    mujoco.mj_forward(m, d)
    reading = sim.sensor_reading(SensorReading.empty(12), d.sensordata)
    for i, side in enumerate(("left", "right")):
        force, torque = sim.ft_sensor_names[side]
        np.testing.assert_array_equal(reading.foot_force[i], -d.sensor(force).data)
        np.testing.assert_array_equal(reading.foot_torque[i], -d.sensor(torque).data)
    base = robot.base_body_id
    np.testing.assert_allclose(reading.imu_quaternion, d.xquat[base], atol=1e-12)
    velocity = np.empty(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, base, velocity, 1)
    np.testing.assert_allclose(reading.imu_angular_velocity, velocity[:3], atol=1e-12)
    np.testing.assert_allclose(reading.imu_angular_velocity, (0.1, -0.2, 0.3), atol=1e-12)
    angles = [d.qpos[m.joint(name).qposadr[0]] for name in robot.joint_names]
    np.testing.assert_array_equal(reading.joints, angles)
    assert len(set(np.round(angles, 6))) == 12  # the joints are told apart
    assert reading.t == pytest.approx(1.234, abs=1e-12)


def test_a_run_keeps_every_nth_step_and_lasts_its_trajectory_s_span(robot, sim):
    """A 0.35-s stand whose trajectory starts at t = 0.5 s: it lasts 0.35 s, and with
    ``log_decimation`` 5 its series holds every fifth step of the whole run's (from
    the first), the same rows."""
    stand = standing_trajectory(robot, 0.35)
    stand = dataclasses.replace(stand, t=stand.t + 0.5)
    whole = sim.run(stand)
    fifth = sim.run(stand, options=SimOptions(log_decimation=5))
    assert whole.duration == fifth.duration == pytest.approx(0.35, abs=1e-12)
    assert len(whole.series) == 351 and len(fifth.series) == 71
    _series_equal(fifth.series, whole.series.every(5))
    np.testing.assert_allclose(fifth.series.t, 0.5 + 0.005 * np.arange(71), atol=1e-9)
    with pytest.raises(ConfigError) as err:
        sim.run(stand, options=SimOptions(log_decimation=0))
    assert str(err.value) == "<library call>: log_decimation = 0: >= 1"


def test_the_feedforward_without_the_walk_s_frames_is_refused(robot, sim):
    with pytest.raises(ConfigError) as err:
        sim.run(standing_trajectory(robot, 0.1), options=SimOptions(feedforward=True))
    assert str(err.value) == (
        "<library call>: frames = None: the walk's frames with feedforward (the planned "
        "contacts split the load)"
    )


def test_the_drive_command_is_the_command_through_the_drives_lag(tmp_path, robot, sim):
    """On the paper walk's start and stop, the command inside each drive follows the
    command by the exact first-order lag of the 20-Hz drives, step by step:
    :math:`a_{k+1} = a_k + (u_k - a_k)(1 - e^{-\\Delta t/\\tau})`, :math:`\\tau = 1/(2\\pi
    \\cdot 20)`; drives without a lag (bandwidth 0) hold the command itself."""
    gait = load_preset("paper")
    walk = simulate_walk(gait, steps=0, simulator=sim, options=SimOptions(feedforward=False))
    u, a = walk.series.command, walk.series.drive_command
    dt, tau = sim.config.timestep, 1.0 / (2 * math.pi * 20.0)
    step = a[:-1] + (u[:-1] - a[:-1]) * (1.0 - math.exp(-dt / tau))
    np.testing.assert_allclose(a[1:], step, rtol=0, atol=1e-12)
    assert np.abs(a - u).max() > 1e-3  # the lag is seen
    path = lab_robot_variant(tmp_path, "bandwidth = 20.0", "bandwidth = 0.0")
    direct = Simulator(load_robot(path))
    assert direct.model.na == 0
    res = simulate_walk(gait, steps=0, simulator=direct, options=SimOptions(feedforward=False))
    np.testing.assert_array_equal(res.series.drive_command, res.series.command)


def test_a_result_says_what_its_loop_read_and_planned_with(robot, sim):
    """The result carries the sensors' noise and latency of a closed loop (none open
    loop, which reads no sensor, whatever its options say), the dynamics filter's bound
    its trajectory was planned with, and its status."""
    stand = standing_trajectory(robot, 0.05)
    noise = SensorNoise(force=1.0)
    closed = sim.run(
        stand,
        options=SimOptions(
            stabiliser=stabiliser_config(robot), sensor_noise=noise, sensor_latency=2
        ),
    )
    assert closed.sensor_noise == noise and closed.sensor_latency == 2
    assert closed.status == "completed" and closed.cop_bound is None
    filtered = dataclasses.replace(stand, meta={**stand.meta, "cop_bound": 0.025})
    plain = sim.run(filtered, options=SimOptions(sensor_noise=noise, sensor_latency=2))
    assert plain.sensor_noise is None and plain.sensor_latency == 0
    assert plain.cop_bound == 0.025 and plain.status == "completed"


def test_the_first_fall_is_the_first_step_past_a_limit_with_its_cause(sim, standing):
    """Six steps of a stand measured against a plan, by hand: nothing past a limit is no
    fall; the base more than 0.3 m below its planned height, tilted more than 0.5 rad
    from its planned up axis, or another body on the floor is one, at the first step
    where any is (each limit strict), with the first cause in that order and a detail
    that gives the figure and the limit; a robot file that allows other contacts has
    none of the third kind."""
    import copy

    from harmonic_gait.sim.drives import FallConfig
    from harmonic_gait.sim.simulation import _Plan

    s = standing.series.rows(np.arange(6))  # a copy
    s.base_position[0, 2] = 0.0  # a drop of exactly 0.3 m at step 0, when planned at 0.3
    up = _quat_to_up(s.base_quaternion)
    n = len(s)

    def first(drop=(), tilt=(), contacts=(), simulator=sim, flip=()):
        base_z = s.base_position[:, 2].copy()
        base_up = up.copy()
        for k in flip:
            base_up[k] = -up[k] * (1.0 + 1e-12)
        for k, metres in drop:
            base_z[k] += metres
        for k, angle in tilt:  # the plan's up turned by `angle` about the world x
            c, si = math.cos(angle), math.sin(angle)
            x, y, z = up[k]
            base_up[k] = (x, c * y - si * z, si * y + c * z)
        other = np.zeros(n)
        for k, count in contacts:
            other[k] = count
        plan = _Plan(
            t=s.t, module=np.zeros(n, int), swing_side=np.ones(n, int),
            single_support=np.zeros(n, bool), base_z=base_z, base_up=base_up,
        )  # fmt: skip
        return simulator._first_fall(s, other, plan, slice(0, n))

    assert first() is None
    assert first(drop=[(2, 0.29)], tilt=[(3, 0.49)]) is None
    at_limit = first(drop=[(0, 0.3)])  # planned 0.3 m up, measured at 0: 0.3 m exactly
    assert at_limit is None
    # upside down, the plan's up a rounding longer than a unit vector: still a tilt of pi
    flipped = first(flip=[2])
    assert flipped.cause == "tilt" and flipped.detail.startswith("base tilted 3.142 rad")
    fall = first(drop=[(3, 0.31)])
    assert (fall.time, fall.cause) == (s.t[3], "base_drop")
    assert fall.detail == "base 0.310 m below its planned height (limit 0.3 m)"
    fall = first(tilt=[(2, 0.52)], drop=[(4, 0.4)])
    assert (fall.time, fall.cause) == (s.t[2], "tilt")
    assert fall.detail == "base tilted 0.520 rad from its planned attitude (limit 0.5 rad)"
    fall = first(contacts=[(1, 2)], drop=[(5, 0.4)])
    assert (fall.time, fall.cause) == (s.t[1], "other_contact")
    assert fall.detail == "2 contact(s) between the floor and a body other than a foot"
    assert first(drop=[(4, 0.5)], tilt=[(4, 0.6)], contacts=[(4, 1)]).cause == "base_drop"
    assert first(tilt=[(4, 0.6)], contacts=[(4, 1)]).cause == "tilt"
    assert first(contacts=[(2, 1)]).time == s.t[2]  # one contact is enough
    allowed = copy.copy(sim)
    allowed.config = sim.config.model_copy(update={"fall": FallConfig(other_contact=False)})
    assert first(contacts=[(1, 3)], simulator=allowed) is None
    assert first(contacts=[(1, 3)], tilt=[(5, 0.6)], simulator=allowed).time == s.t[5]


def _quat_to_up(q):
    """The up axis (third column of the rotation) of quaternions (w, x, y, z), (n, 3)."""
    w, x, y, z = q.T
    return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def test_the_zmp_is_the_com_at_rest_and_the_load_weighted_centre_of_the_feet_s_cops(standing, sim):
    """A second way to the whole robot's ZMP: standing still it lies under the CoM (to
    0.5 mm; the biped's CoM is 1.6 cm ahead of its ankles), and on a walk it is the
    mean of the feet's world CoPs weighted by their normal forces (to 2 mm: the soles
    are not level at all times)."""
    s = standing.series
    rest = s.t > 0.5
    np.testing.assert_allclose(s.zmp[rest], s.com[rest, :2], rtol=0, atol=5e-4)
    assert s.com[-1, 0] > 0.01
    w = simulate_walk(load_preset("paper"), steps=0, simulator=sim).series
    fz = w.foot_force[:, :, 2]
    weighted = (fz[:, :, None] * np.nan_to_num(w.cop_world)).sum(axis=1) / fz.sum(axis=1)[:, None]
    loaded = ~np.isnan(w.zmp[:, 0])
    assert loaded.mean() > 0.99
    np.testing.assert_allclose(w.zmp[loaded], weighted[loaded], rtol=0, atol=2e-3)
    assert np.ptp(w.zmp[loaded], axis=0).min() > 0.2  # it travels with the walk


def test_a_run_stops_stepping_at_its_first_fall(sim):
    """With ``stop_on_fall`` (the default) the run ends with the chunk where it fell:
    no progress is reported past it, and the series ends at the fall."""
    calls: list[float] = []
    res = simulate_walk(
        load_preset("paper", {"com_shift": 0.0}),
        steps=1,
        simulator=sim,
        options=SimOptions(progress=lambda done, total: calls.append(done)),
    )
    assert res.fell
    assert calls[-1] < res.fall.time + 0.5  # the fall's chunk is the last one stepped
    assert res.series.t[-1] == pytest.approx(res.fall.time)


def test_the_run_s_plan_holds_each_frame_s_module_and_interpolates_the_base(robot):
    """The plan the fall check and the series read at step times, on the paper walk's
    frames at 20 Hz and a base that rolls by 0.4 rad a frame and rises by 1 mm a frame:
    its height and up axis interpolated linearly between the frames (the up axis
    renormalised), and the module, swing side and single support of the last frame at
    or before the time (held; the first before the walk, the last after it). Without
    frames it is one module, the left foot swinging, no single support; frames that are
    not one per trajectory sample are refused."""
    from harmonic_gait.gait.walk import plan_walk
    from harmonic_gait.sim.simulation import _Plan

    frames = plan_walk(load_preset("paper"), 0).frames(20.0)
    tf = frames.t
    n_f = tf.shape[0]
    roll = 0.4 * np.arange(n_f)
    traj = _base_trajectory(
        robot,
        tf,
        np.column_stack([0 * tf, 0 * tf, 1.0 + 0.001 * np.arange(n_f)]),
        np.column_stack([np.cos(roll / 2), np.sin(roll / 2), 0 * tf, 0 * tf]),
    )
    t = np.array([-0.5, 0.0, 0.013, 2.5, 2.525, 7.777, tf[-1], tf[-1] + 1.0])
    plan = _Plan.build(traj, frames, t)
    frame = np.clip(t, tf[0], tf[-1]) * 20.0  # in frames
    k = np.minimum(np.floor(frame + 1e-6).astype(int), n_f - 1)
    np.testing.assert_allclose(plan.base_z, 1.0 + 0.001 * frame, atol=1e-12)
    # between frames k and k + 1 the up axis (0, -sin r, cos r) is interpolated
    up = np.column_stack([0 * roll, -np.sin(roll), np.cos(roll)])
    share = (frame - k)[:, None]
    lerp = up[k] + share * (up[np.minimum(k + 1, n_f - 1)] - up[k])
    np.testing.assert_allclose(
        plan.base_up, lerp / np.linalg.norm(lerp, axis=1)[:, None], atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.norm(plan.base_up, axis=1), 1.0, atol=1e-12)
    assert np.linalg.norm(lerp[2]) < 0.99  # a 0.4-rad chord, a quarter of the way
    held = np.array([0, 0, 0, 50, 50, 155, n_f - 1, n_f - 1])
    np.testing.assert_array_equal(plan.module, frames.module[held])
    np.testing.assert_array_equal(plan.swing_side, frames.swing_side[held])
    np.testing.assert_array_equal(plan.single_support, frames.single_support[held])
    assert plan.module.dtype == np.int64 and len(set(plan.module)) > 1
    assert frames.single_support[held].any() and not frames.single_support[held].all()
    bare = _Plan.build(traj, None, t)
    np.testing.assert_array_equal(bare.module, np.zeros(8, dtype=np.int64))
    np.testing.assert_array_equal(bare.swing_side, np.ones(8, dtype=np.int64))
    np.testing.assert_array_equal(bare.single_support, np.zeros(8, dtype=bool))
    with pytest.raises(ConfigError) as err:
        _Plan.build(traj, frames.slice(np.arange(n_f) > 0), t)
    assert str(err.value) == (
        f"<library call>: frames = {n_f - 1}: {n_f} frames (one per trajectory sample)"
    )


def test_a_bare_run_names_no_gait_and_spends_nothing_on_ik(robot, sim):
    """Run without a gait's name or IK time: the result names no gait, its wall time has
    the simulation's seconds and no IK seconds; given them, it carries them."""
    stand = standing_trajectory(robot, 0.05)
    bare = sim.run(stand)
    assert bare.gait == "" and set(bare.wall_time) == {"simulation", "ik"}
    assert bare.wall_time["ik"] == 0.0 and bare.wall_time["simulation"] > 0.0
    named = sim.run(stand, gait_name="stand", ik_seconds=1.5)
    assert named.gait == "stand" and named.wall_time["ik"] == 1.5


def test_a_run_asking_other_model_changes_than_its_scene_is_refused(robot, sim):
    """The model part of the perturbations is built into the scene: a run that asks for
    another (20 % more mass on an unperturbed simulator) is refused, naming both."""
    heavier = Perturbations(mass_scale=1.2)
    with pytest.raises(ConfigError) as err:
        sim.run(standing_trajectory(robot, 0.05), options=SimOptions(perturbations=heavier))
    assert str(err.value) == (
        f"<library call>: perturbations = {heavier.model_part()!r}: the simulator's "
        f"{Perturbations()} (they are built into the scene: Simulator(robot, config, "
        "perturbations))"
    )


def test_the_closed_loop_on_feedforward_drives_runs_its_feedforward_gains_and_cops(
    robot, sim, monkeypatch
):
    """With the compliance feedforward the stabiliser runs the feedforward gains (the
    result says which) and aims at the planned motion's CoPs: every tick's planned CoP
    is that of the inverse dynamics of the walk, at the last frame at or before it."""
    from harmonic_gait.sim.feedforward import sole_cops
    from harmonic_gait.sim.simulation import plan_trajectory

    planned = plan_trajectory(load_preset("paper"), robot, steps=0)
    ticks: list[tuple[float, np.ndarray]] = []

    def law(self, reading, plan):
        ticks.append((plan.t, plan.cop.copy()))
        return np.zeros(12)

    monkeypatch.setattr(Stabiliser, "update", law)
    opts = SimOptions(stabiliser=stabiliser_config(robot), feedforward=True)
    res = sim.run(planned.trajectory, frames=planned.frames, walk=planned.walk, options=opts)
    monkeypatch.undo()
    assert res.feedforward and res.stabiliser == stabiliser_config(robot).with_feedforward()
    assert res.stabiliser != stabiliser_config(robot)
    _, dynamics = sim.feedforward_commands(planned.trajectory, planned.frames)
    cops = sole_cops(dynamics, planned.frames)
    t = np.array([tick for tick, _ in ticks])
    frame = np.clip(np.searchsorted(planned.frames.t, t + 1e-9, side="right") - 1, 0, None)
    np.testing.assert_array_equal(np.array([cop for _, cop in ticks]), cops[frame])
    assert np.abs(cops).max() > 0.01  # not the sole centres


def test_a_robot_that_topples_onto_its_body_falls_by_another_contact(robot):
    """The impossible gait with the drop and tilt limits out of reach: the robot topples
    until a body other than a foot touches the floor, and that is the fall, counted as
    the floor's contacts less the feet's."""
    from harmonic_gait.sim.drives import FallConfig

    config = simulation_config(robot).model_copy(
        update={"fall": FallConfig(base_drop=5.0, tilt=math.pi)}
    )
    res = simulate_walk(
        load_preset("paper", {"com_shift": 0.0}),
        robot,
        steps=1,
        simulator=Simulator(robot, config),
    )
    assert res.fell and res.fall.cause == "other_contact"
    count = int(res.fall.detail.split()[0])
    assert count >= 1
    assert res.fall.detail == f"{count} contact(s) between the floor and a body other than a foot"
    assert 2.25 < res.fall.time < 8.0  # after lift-off
