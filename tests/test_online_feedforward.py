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


@pytest.fixture(scope="module")
def online(lab):
    """Torques, shares and times of a one-step walk streamed through the feedforward."""
    gait = load_preset("paper")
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
def planned(lab):
    return plan_trajectory(load_preset("paper"), lab, steps=1)


@pytest.fixture(scope="module")
def batch(lab, planned):
    return planned_dynamics(lab.model, lab, planned.trajectory, planned.frames)


def test_online_cops_are_the_batch_ones_one_tick_late(online, batch, planned):
    """The soles' planned CoPs the stabiliser aims at, against the batch's sole_cops."""
    source = online[4]
    expected = sole_cops(batch, planned.frames)[:-1]
    got = source.cops[1:]
    assert np.abs(expected).max() > 0.03  # the CoPs do move (6 cm at lift-off)
    # where both carry the foot (a foot barely loaded has an ill-defined CoP)
    loaded = batch.wrenches[:-1, :, 2] > 200.0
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
    for _ in range(3):
        ff.update(q, 0.3)
    dyn = FrameDynamics(lab.model, lab)
    with dyn.without_contacts():
        expected, wrench = dyn.solve(q, np.zeros(lab.model.nv), np.zeros(lab.model.nv), 0.3)
    np.testing.assert_allclose(ff.torques, expected, atol=1e-9)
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


@pytest.mark.parametrize(("field", "kwargs"), [("kp", {"kp": 0.0}), ("rate", {"rate": -1.0})])
def test_bad_gain_or_rate_is_refused(lab, field, kwargs):
    options = {"kp": 1000.0, "rate": 500.0} | kwargs
    with pytest.raises(ConfigError, match=field):
        OnlineFeedforward(lab.model, lab, **options)


def test_a_generator_without_joints_is_refused(lab):
    gen = OnlineGenerator(load_preset("paper"), rate=RATE)
    with pytest.raises(ConfigError, match="JointSolver"):
        FeedforwardSource(gen, lab)
