"""The ``g1-walk`` preset walks Unitree G1 (robots/g1.toml) on the detailed model
(docs/method.md §7.9, §11.1): no fall, the footholds and step time of the file, its speed;
G1's ``[stabiliser]`` table is the laboratory biped's scaled by dynamic similarity, and
with it the stabilised walk stands (docs/method.md §16.8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harmonic_gait.control.stabiliser import StabiliserConfig, stabiliser_config
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.robot.robotfile import ROBOTS_DIR, load_robot
from harmonic_gait.robot.robotinit import leg_length, sole_size
from harmonic_gait.sim.simulation import simulate_walk, stabilised_options

STEPS = 10
"""Steady steps simulated: the preset header's walk (G1 simulates in about 5 s)."""


@pytest.fixture(scope="module")
def walk():
    gait = load_preset("g1-walk")
    return gait, simulate_walk(gait, load_robot(ROBOTS_DIR / "g1.toml"), steps=STEPS)


def test_g1_walk_does_not_fall_and_keeps_the_zmp_on_the_soles(walk):
    _, result = walk
    summary = result.summary()
    assert not result.fell, str(result.fall)
    assert summary["steps_completed"] == STEPS + 2  # start, steady steps, stop
    assert summary["min_zmp_margin_m"] >= 0.0


def test_g1_walk_covers_at_least_0_1_m_s_within_5_percent_of_its_speed(walk):
    """The whole walk, start and stop modules included (issue 11's G1 target)."""
    gait, result = walk
    speed = result.summary()["mean_speed_mps"]
    assert speed >= 0.1
    assert speed == pytest.approx(gait.gait.speed, rel=0.05)


def test_g1_walk_lands_where_the_file_says(walk):
    """The start module and each steady step advance one step length, the stop module
    lands beside the support foot: both soles end (STEPS + 1) step lengths ahead (to
    within the 5 % issue 11 allows on the speed; the soles slip back a little at each
    step, docs/method.md §11.1), at +-foot_spacing / 2 (to 1 cm), as measured at the end
    of the simulation."""
    gait, result = walk
    p = gait.gait
    end = result.series.sole_position[-1]  # (left, right) x, y, z [m]
    np.testing.assert_allclose(end[:, 0], (STEPS + 1) * p.step_length, rtol=0.05)
    np.testing.assert_allclose(end[:, 1], [p.foot_spacing / 2, -p.foot_spacing / 2], atol=0.01)


def test_g1_walk_steps_at_the_file_s_step_time_and_speed(walk):
    """Each swing foot lands (its first contact after the middle of its planned single
    support) one step time L / v of the file after the previous one, and the CoM covers
    one step length per step time over the steady modules (Table-1 mean speed), to
    within 5 %."""
    gait, result = walk
    p = gait.gait
    step_time = p.step_length / p.speed
    s = result.series
    edges = np.flatnonzero(np.diff(s.single_support.astype(np.int8)))
    starts, ends = edges[::2] + 1, edges[1::2] + 1  # planned single-support runs
    landings = []
    for a, b in zip(starts, ends, strict=False):
        swing = 0 if s.swing_side[a] > 0 else 1
        middle = (a + b) // 2
        touch = middle + int(np.argmax(s.contact[middle:, swing]))
        landings.append(float(s.t[touch]))
    assert len(landings) == STEPS + 2
    np.testing.assert_allclose(np.diff(landings), step_time, rtol=0.05)
    assert result.summary()["steady_mean_speed_mps"] == pytest.approx(
        p.step_length / step_time, rel=0.05
    )


def test_g1_stabiliser_table_is_the_lab_defaults_scaled_by_dynamic_similarity():
    """Force by the mass ratio, CoP lengths by the sole's length (x) and width (y) ratios,
    time by the Froude ratio sqrt(l / l_lab), the ankle damping (a moment per rotation
    rate) by mass x sole dimension x time; the file rounds to 4 significant digits."""
    lab, g1 = load_robot(), load_robot(ROBOTS_DIR / "g1.toml")
    mass = g1.total_mass / lab.total_mass
    time = math.sqrt(leg_length(g1) / leg_length(lab))
    (a_lab, b_lab), (a, b) = sole_size(lab), sole_size(g1)
    sole = np.array([a / a_lab, b / b_lab])  # (x, y)
    ref, cfg = StabiliserConfig(), stabiliser_config(g1)
    assert cfg.contact_force == pytest.approx(ref.contact_force * mass, rel=1e-3)
    assert cfg.ankle_leak == pytest.approx(ref.ankle_leak * time, rel=1e-3)
    assert cfg.swing_leak == pytest.approx(ref.swing_leak * time, rel=1e-3)
    # roll resists a lateral CoP error (width), pitch a forward one (length)
    damping = np.array(ref.ankle_damping) * mass * sole[::-1] * time
    np.testing.assert_allclose(cfg.ankle_damping, damping, rtol=1e-3)
    np.testing.assert_allclose(
        cfg.cop_shift_limit, np.array(ref.cop_shift_limit) * sole, rtol=1e-3
    )
    np.testing.assert_allclose(cfg.cop_limit, np.array(ref.cop_limit) * sole, rtol=1e-3)
    # the swing foot: heights and foothold shifts with the legs, the DCM deadband with
    # the soles, the shift rate (a speed) with length / time
    length = leg_length(g1) / leg_length(lab)
    assert cfg.clearance_deadband == pytest.approx(ref.clearance_deadband * length, rel=1e-3)
    assert cfg.clearance_limit == pytest.approx(ref.clearance_limit * length, rel=1e-3)
    np.testing.assert_allclose(cfg.step_limit, np.array(ref.step_limit) * length, rtol=1e-3)
    np.testing.assert_allclose(cfg.step_deadband, np.array(ref.step_deadband) * sole, rtol=1e-3)
    assert cfg.step_rate == pytest.approx(ref.step_rate * length / time, rel=1e-3)
    assert cfg.swing_bias_time == pytest.approx(ref.swing_bias_time * time, rel=1e-3)
    assert cfg.land_gain == pytest.approx(ref.land_gain / length, rel=1e-3)  # per metre
    assert (cfg.swing_clearance, cfg.step_gain) == (0.0, 0.0)  # measured no help on G1
    # dimensionless: kept, but for the two gains tuned on G1
    assert (cfg.rate, cfg.ankle_limit, cfg.hip_limit) == (ref.rate, ref.ankle_limit, ref.hip_limit)
    assert cfg.dcm_gain < ref.dcm_gain and cfg.attitude_gain < ref.attitude_gain


def test_g1_walk_stands_with_the_stabiliser(walk):
    """With its ``[stabiliser]`` table G1 walks the same walk closed loop, and its steady
    speed stays within 5 % of the file's (the laboratory biped's gains make it fall,
    docs/method.md §16.8)."""
    gait, _ = walk
    g1 = load_robot(ROBOTS_DIR / "g1.toml")
    result = simulate_walk(gait, g1, steps=STEPS, options=stabilised_options(g1))
    assert not result.fell, str(result.fall)
    assert result.summary()["steady_mean_speed_mps"] == pytest.approx(gait.gait.speed, rel=0.05)
