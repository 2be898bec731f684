"""The compliance feedforward computed tick by tick for the stream (docs/streaming.md §6.4).

The expected torques come from a second method: the batch inverse dynamics of the same
walk (:func:`planned_dynamics`, other difference stencils, the whole plan at once); the
load split from hand-made soles and ZMPs; the streamed joints from a generator without
the feedforward, whose joints must differ by exactly the torques over the gain.
"""

from __future__ import annotations

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.realtime.compliance import FeedforwardSource, planned_left_share
from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
from harmonic_gait.sim.feedforward import (
    FrameDynamics,
    OnlineFeedforward,
    planned_dynamics,
    share_between,
    sole_cops,
)
from harmonic_gait.sim.simulation import plan_trajectory, simulation_config

RATE = 100.0  # the gait's own frame rate: the online ticks are the batch frames


@pytest.fixture(scope="module")
def lab(lab_simulator):
    return lab_simulator.robot


GAITS = {"straight": {}, "turning": {"turn_per_step": 0.15}}
"""The paper walk, and the same turning 0.15 rad a step (the soles' yaws turn the CoPs)."""


@pytest.fixture(scope="module", params=list(GAITS))
def gait(request):
    return load_preset("paper", GAITS[request.param])


@pytest.fixture(scope="module")
def online(lab, gait):
    """Torques, shares and times of a one-step walk streamed through the feedforward."""
    return _stream(lab, gait)


def _stream(lab, gait):
    gen = OnlineGenerator(gait, rate=RATE, solver=JointSolver(lab, gait.gait.k_h), steps=1)
    source = FeedforwardSource(gen, lab)
    gen.request("start")
    t, torques, shares, offsets, cops = [], [], [], [], []
    while not gen.finished:
        t.append(source.next_frame()[0])
        cops.append(source.compliance.cop.copy())
        torques.append(source.compliance.feedforward.torques.copy())
        offsets.append(source.compliance.offset.copy())
        shares.append(planned_left_share(gen.frame, gen, 9.81))
    source.cops = np.array(cops)
    return np.array(t), np.array(torques), np.array(shares), np.array(offsets), source


@pytest.fixture(scope="module")
def planned(lab, gait):
    return plan_trajectory(gait, lab, steps=1)


@pytest.fixture(scope="module")
def batch(lab, planned):
    return planned_dynamics(lab.model, lab, planned.trajectory, planned.frames)


def test_online_cops_are_the_batch_ones_one_tick_late(lab, gait, batch, planned):
    """The soles' planned CoPs the stabiliser aims at, against the batch's sole_cops (in
    each sole's heading: the turning walk turns them). Streamed here, not taken from the
    shared fixture, so that mutation testing sees this test call the code."""
    source = _stream(lab, gait)[4]
    expected = sole_cops(batch, planned.frames)[:-1]
    got = source.cops[1:]
    assert np.abs(expected).max() > 0.03  # the CoPs do move (6 cm at lift-off)
    # where both carry the foot (a foot barely loaded has an ill-defined CoP)
    loaded = batch.wrenches[:-1, :, 2] > 200.0
    unloaded = batch.wrenches[:-1, :, 2] <= 1.0  # the sole centre on a foot in the air
    assert unloaded.any() and np.all(got[unloaded] == 0.0)
    err = np.abs(got - expected)[loaded]
    # 1 mm almost everywhere; at a module boundary, where an element's acceleration
    # jumps, the stencils part by up to 7 mm (the torques' 3 %)
    assert np.percentile(err, 99) < 1e-3 and err.max() < 0.01


class _Probe:
    """A corrector that records the plan's CoPs and corrects by a fixed amount."""

    def __init__(self) -> None:
        self.cops: list[np.ndarray] = []

    def update(self, reading, plan):
        self.cops.append(plan.cop.copy())
        return np.full(12, 1e-3)


def test_the_stabilised_stream_aims_at_the_feedforwards_cops_and_sends_its_offset(lab):
    from harmonic_gait.control.sensors import SensorReading
    from harmonic_gait.realtime.compliance import TickFeedforward
    from harmonic_gait.realtime.sensing import StabilisedSource

    gait = load_preset("paper")
    gen = OnlineGenerator(gait, rate=RATE, solver=JointSolver(lab, gait.gait.k_h), steps=1)
    plain = OnlineGenerator(gait, rate=RATE, solver=JointSolver(lab, gait.gait.k_h), steps=1)
    probe, compliance = _Probe(), TickFeedforward(gen, lab)
    reading = type("Sample", (), {"reading": SensorReading.empty(12)})()
    with StabilisedSource(gen, probe, listen=("127.0.0.1", 0), feedforward=compliance) as source:
        source._newest_reading = lambda: reading  # a fresh reading every tick
        for g in (gen, plain):
            g.request("start")
        for _ in range(1200):  # into the first single support
            joints = plain.next_frame()[4].copy()
            streamed = source.next_frame()[4]
            np.testing.assert_allclose(streamed, joints + 1e-3 + compliance.offset, atol=1e-12)
            np.testing.assert_array_equal(probe.cops[-1], compliance.cop)
    assert np.abs(np.array(probe.cops)).max() > 0.01


def test_online_torques_are_the_batch_inverse_dynamics_one_tick_late(online, batch):
    t, torques, _, _, _ = online
    assert len(t) == len(batch.t)
    np.testing.assert_allclose(t, batch.t, atol=1e-9)
    # tick k carries the torque of tick k-1 (central differences need the tick after it)
    expected = batch.torques[:-1]
    err = np.abs(torques[1:] - expected)
    scale = np.abs(batch.torques).max()
    assert scale > 100.0  # the knees and hips carry a 220 kg robot
    # the stencils differ (3 points here, 5 in the batch): equal to 0.2 % almost everywhere,
    # within 5 % where an element starts with a jump in its acceleration
    assert np.percentile(err, 99) < 0.002 * scale
    assert err.max() < 0.05 * scale


def test_online_load_split_is_the_batch_one(online, batch):
    _, _, shares, _, _ = online
    np.testing.assert_allclose(shares, batch.left_share, atol=1e-9)


def test_offset_is_the_torque_over_the_robot_files_gain(online, lab):
    _, torques, _, offsets, source = online
    kp = simulation_config(lab).drive.kp
    assert source.compliance.feedforward.kp == kp
    np.testing.assert_allclose(offsets * kp, torques, rtol=1e-12, atol=1e-9)


def test_streamed_joints_are_the_plans_plus_the_offset(lab):
    gait = load_preset("paper")
    plain = OnlineGenerator(gait, rate=RATE, solver=JointSolver(lab, gait.gait.k_h), steps=1)
    gen = OnlineGenerator(gait, rate=RATE, solver=JointSolver(lab, gait.gait.k_h), steps=1)
    source = FeedforwardSource(gen, lab, kp=2000.0)
    for g in (plain, gen):
        g.request("start")
    for _ in range(300):  # standing, the start module's first 2 s
        joints = plain.next_frame()[4].copy()
        streamed = source.next_frame()[4]
        np.testing.assert_allclose(
            streamed - joints, source.compliance.feedforward.torques / 2000.0, atol=1e-12
        )
    assert np.abs(source.compliance.offset).max() > 1e-3  # the knees' load is there


def test_a_still_pose_gets_its_statics(lab):
    """Held still, the torques are those of mj_inverse at rest with that split."""
    ff = OnlineFeedforward(lab.model, lab, kp=1000.0, rate=500.0)
    q = lab.nominal_qpos.copy()
    dyn = FrameDynamics(lab.model, lab)
    expected, wrench = dyn.solve(q, np.zeros(lab.model.nv), np.zeros(lab.model.nv), 0.3)
    expected, wrench = expected.copy(), wrench.copy()
    for _ in range(3):  # from the first tick on: the first pose counts as held still
        ff.update(q, 0.3)
        np.testing.assert_allclose(ff.torques, expected, atol=1e-9)
        np.testing.assert_allclose(ff.wrenches, wrench, atol=1e-9)
    # the soles carry the weight, the left less than the right (a 30 % share)
    weight = float(lab.model.body_mass.sum()) * 9.81
    assert wrench[0, 2] + wrench[1, 2] == pytest.approx(weight, rel=1e-9)
    assert 0.25 * weight < wrench[0, 2] < 0.35 * weight


def test_single_support_loads_one_sole():
    left, right = (0.0, 0.1), (0.0, -0.1)
    assert share_between((0.0, 0.1), left, right) == pytest.approx(1.0)
    assert share_between((0.0, -0.1), left, right) == pytest.approx(0.0)
    assert share_between((0.05, 0.05), left, right) == pytest.approx(0.75)
    assert share_between((0.0, 0.4), left, right) == 1.0  # clipped to the segment
    assert share_between((0.0, -0.4), left, right) == 0.0


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [("kp", {"kp": 0.0}), ("rate", {"rate": -1.0}), ("kp", {"kp": float("inf")})],
)
def test_bad_gain_or_rate_is_refused(lab, field, kwargs):
    options = {"kp": 1000.0, "rate": 500.0} | kwargs
    with pytest.raises(ConfigError) as err:
        OnlineFeedforward(lab.model, lab, **options)
    assert (err.value.source, err.value.field) == ("<library call>", field)
    assert err.value.value == kwargs[field] and "finite number > 0" in err.value.allowed


def test_a_generator_without_joints_is_refused(lab):
    gen = OnlineGenerator(load_preset("paper"), rate=RATE)
    with pytest.raises(ConfigError, match="JointSolver") as err:
        FeedforwardSource(gen, lab)
    assert (err.value.source, err.value.field) == ("<library call>", "generator")
    assert err.value.value == "without joints" and "JointSolver" in err.value.allowed


def test_a_reset_feedforward_starts_again_from_a_still_pose(lab):
    ff = OnlineFeedforward(lab.model, lab, kp=1000.0, rate=500.0)
    q = lab.nominal_qpos.copy()
    ff.update(q, 0.5)
    still = ff.torques.copy()
    moved = q.copy()
    moved[lab.qpos_adr[3]] += 0.05  # the left knee
    ff.update(moved, 0.5)
    assert ff.ticks == 2 and not np.allclose(ff.torques, still)
    ff.reset()
    assert ff.ticks == 0
    ff.update(q, 0.5)  # no history: held still again
    np.testing.assert_allclose(ff.torques, still, atol=1e-9)


def test_the_rates_are_central_differences_of_the_last_three_ticks(lab):
    """Three poses 2 ms apart, the left knee at 0, +0.01 and +0.03 rad from the nominal
    pose: the torque of the middle one is the inverse dynamics with the knee's rate
    (0.03 - 0) / (2 dt) and acceleration (0.02 - 0.01) / dt^2, by hand."""
    dt = 1.0 / 500.0
    ff = OnlineFeedforward(lab.model, lab, kp=1000.0, rate=500.0)
    knee = lab.qpos_adr[lab.joint_names.index("left_knee")]
    dof = lab.model.jnt_dofadr[lab.model.joint("left_knee").id]
    poses = []
    for angle in (0.0, 0.01, 0.03):
        q = lab.nominal_qpos.copy()
        q[knee] += angle
        poses.append(q)
        ff.update(q, 0.4)
    qvel, qacc = np.zeros(lab.model.nv), np.zeros(lab.model.nv)
    qvel[dof] = 0.03 / (2 * dt)
    qacc[dof] = (0.02 - 0.01) / dt**2
    dyn = FrameDynamics(lab.model, lab)
    expected, _ = dyn.solve(poses[1], qvel, qacc, 0.4)
    np.testing.assert_allclose(ff.torques, expected, atol=1e-9)
    assert abs(expected[lab.joint_names.index("left_knee")]) > 1.0  # the motion shows
    np.testing.assert_allclose(ff.offset, expected / 1000.0, atol=1e-12)


def test_the_feedforward_leaves_the_robots_model_as_it_was(lab):
    flags = lab.model.opt.disableflags
    OnlineFeedforward(lab.model, lab, kp=0.5, rate=0.5)  # small, valid gain and rate
    assert lab.model.opt.disableflags == flags


class _Generator:
    """A walking generator whose planned CoM accelerates by a fixed (x, y) [m/s^2], or
    (``None``) one standing."""

    def __init__(self, acc):
        self.module = None if acc is None else object()
        self.acc = acc
        self.gait = load_preset("paper")  # com_height 1.2 m

    def com_acceleration(self):
        return (0.0, 0.0) if self.acc is None else self.acc


def _frame(swing_side, swing, support, com):
    from harmonic_gait.realtime.online import OnlineFrame

    pose = np.zeros(11)
    pose[0:3] = swing
    pose[6:8] = com
    return OnlineFrame(0.0, 1, swing_side, pose, np.array([*support, 0.0, 0.0, 0.0]))


def test_the_planned_share_by_hand_on_raised_ground():
    """Soles on ground 0.1 m up: the left (swinging) sole 2 cm above its support is single
    support on the right (share 0), mirrored the right swinging gives 1; both down, the
    share is the cart-table ZMP's place between the soles, c - (z_c/g) a; standing, the
    CoM's."""
    g = 9.81
    gen = _Generator((0.5, -0.4))
    left, right = (0.0, 0.1, 0.1), (0.0, -0.1, 0.1)
    up = (0.0, 0.1, 0.12)
    assert planned_left_share(_frame(+1, up, right, (0.0, 0.0)), gen, g) == 0.0
    assert planned_left_share(_frame(-1, (0.0, -0.1, 0.12), left, (0.0, 0.0)), gen, g) == 1.0
    zmp_y = 0.05 - (1.2 / g) * -0.4  # the ZMP of a CoM 5 cm left, accelerating right
    expected = (zmp_y + 0.1) / 0.2
    assert 0.0 < expected < 1.0
    both = planned_left_share(_frame(+1, left, right, (0.0, 0.05)), gen, g)
    assert both == pytest.approx(expected, abs=1e-12)
    mirrored = planned_left_share(_frame(-1, right, left, (0.0, 0.05)), gen, g)
    assert mirrored == pytest.approx(expected, abs=1e-12)
    standing = planned_left_share(_frame(+1, left, right, (0.0, 0.05)), _Generator(None), g)
    assert standing == pytest.approx(0.75, abs=1e-12)
