"""Invariants of the gait generator over random valid gaits, turning included
(docs/method.md §1-§4), with hypothesis.

The examples are derandomised and no example database is kept, so the suite runs the
same draws every time: no flakiness, and well under 30 s in all.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from harmonic_gait.exceptions import ConfigError, GaitError
from harmonic_gait.gait.elements import evaluate_element
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import Gait, load_gait, load_preset
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.gait.walk import Module, Walk, plan_walk
from test_walk import assert_derivatives_are_finite_differences

SETTINGS = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

MIRRORED = ("swing_y", "swing_roll", "swing_yaw", "com_y", "body_roll", "body_yaw")
"""Components that change sign in a mirror image about the walking direction."""


def _window(draw: Any, name: str, t_b: tuple[float, float], T: tuple[float, float]) -> Any:
    return {
        f"timing.{name}.t_b": draw(st.floats(*t_b)),
        f"timing.{name}.T": draw(st.floats(*T)),
    }


@st.composite
def gaits(draw: Any, *, turning: bool = True, extra: bool = True) -> Gait:
    """A valid gait: the paper's, with its parameters and timing windows drawn in the
    ranges where a walk exists (a draw the generator rightly refuses is rejected)."""
    step_length = draw(st.floats(0.1, 0.6))
    module_duration = draw(st.floats(1.5, 8.0))
    spacing = draw(st.floats(0.25, 0.45))
    over: dict[str, Any] = {
        "step_length": step_length,
        "speed": step_length / module_duration,
        "foot_spacing": spacing,
        "lift_height": draw(st.floats(0.0, 0.08)),
        "com_shift": draw(st.floats(0.0, 1.0)) * spacing,
        "com_lead": draw(st.floats(-0.05, 0.05)),
        "body_tilt": draw(st.floats(-0.1, 0.1)),
        "steps": draw(st.integers(0, 4)),
        "first_swing": draw(st.sampled_from(["left", "right"])),
        "timing.lower_fast_fraction": draw(st.floats(0.0, 1.0)),
    }
    over |= _window(draw, "com_forward", (0.0, 0.3), (1.8, 2.4))
    over |= _window(draw, "com_sideways", (0.2, 0.7), (1.4, 1.8))
    over |= _window(draw, "lift", (2.0, 2.4), (0.3, 0.6))
    over |= _window(draw, "transfer", (2.4, 2.8), (1.0, 1.6))
    over |= _window(draw, "turn", (2.4, 2.8), (1.0, 1.6))
    if turning:
        over["heading"] = draw(st.floats(-math.pi, math.pi))
        if draw(st.booleans()):
            over["turn_per_step"] = draw(st.floats(-0.4, 0.4))
        else:
            over["turns"] = draw(st.lists(st.floats(-0.4, 0.4), min_size=over["steps"],
                                          max_size=over["steps"]))  # fmt: skip
    gait = load_preset("paper", over)
    if extra and draw(st.booleans()):
        data = gait.to_dict()
        t_b = draw(st.floats(0.0, 3.0))
        data["element"] = [
            {
                "name": "extra",
                "component": draw(st.sampled_from(["body_pitch", "body_roll", "com_y"])),
                "t_b": t_b,
                "T": draw(st.floats(0.2, 5.0 - t_b)),
                "H": draw(st.floats(-0.02, 0.02)),
                "kind": draw(st.sampled_from(["harmonic", "linear"])),
                "modules": draw(st.sampled_from(["all", "steady"])),
            }
        ]
        gait = Gait.from_dict(data, source="hypothesis")
    return gait


def walk_of(gait: Gait) -> Walk:
    """The walk of ``gait``; a gait the generator refuses (feet crossing, a foot
    underground, an element past its module) is not an example."""
    try:
        return plan_walk(gait)
    except (GaitError, ConfigError):
        reject()


def feet_of(frames: Frames) -> tuple[np.ndarray, np.ndarray]:
    """Left and right sole poses (n, 6) from S's swing columns and the support pose."""
    left_swings = (frames.swing_side > 0)[:, None]
    swing, support = frames.pose[:, 0:6], frames.support
    return np.where(left_swings, swing, support), np.where(left_swings, support, swing)


def module_state(m: Module, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S, left foot and right foot of module ``m`` at module time ``tau``."""
    pose = m.evaluate(np.array([tau]))[0][0]
    swing, support = pose[0:6], m.support.as_array()
    return (pose, swing, support) if m.swing_side > 0 else (pose, support, swing)


@SETTINGS
@given(gaits())
def test_s_and_the_feet_are_continuous(gait: Gait) -> None:
    walk = walk_of(gait)
    for prev, m in zip(walk.modules, walk.modules[1:], strict=False):
        assert m.swing_side == -prev.swing_side
        pose_end, left_end, right_end = module_state(prev, prev.duration)
        pose_start, left_start, right_start = module_state(m, 0.0)
        # the components that do not switch feet carry on
        np.testing.assert_allclose(pose_start[6:], pose_end[6:], rtol=0, atol=1e-12)
        # the swing foot lands where the next module's support foot stands, and back
        np.testing.assert_allclose(left_start, left_end, rtol=0, atol=1e-12)
        np.testing.assert_allclose(right_start, right_end, rtol=0, atol=1e-12)
    # within modules: no step between frames 1 ms apart bigger than the speed allows
    dt = 1e-3
    frames = walk.evaluate(np.arange(0.0, walk.duration, dt))
    speed = np.abs(frames.velocity).max(axis=0)
    for foot in feet_of(frames):
        jump = np.abs(np.diff(foot, axis=0)).max(axis=0)
        limit = 1.01 * np.concatenate([speed[0:6], speed[0:6]]).reshape(2, 6).max(axis=0)
        assert np.all(jump <= limit * dt + 1e-12), (jump, limit * dt)


@SETTINGS
@given(gaits())
def test_velocity_and_acceleration_are_finite_differences(gait: Gait) -> None:
    assert_derivatives_are_finite_differences(walk_of(gait), n=401)


@SETTINGS
@given(gaits())
def test_every_element_holds_its_change_after_its_window(gait: Gait) -> None:
    walk = walk_of(gait)
    for m in walk.modules:
        total = np.zeros(11)
        for e in m.elements:
            after = e.t_end + np.array([0.0, 1e-9, 0.5, 10.0, 1e6])
            pos, vel, acc = evaluate_element(e.kind, e.t_b, e.T, e.H, after)
            np.testing.assert_array_equal(pos, e.H)
            np.testing.assert_array_equal(vel, 0.0)
            np.testing.assert_array_equal(acc, 0.0)
            total[e.index] += e.H
        # S at the module's end: its start plus every change, the horizontal ones turned
        # from the module frame by the heading
        c, s = math.cos(m.heading), math.sin(m.heading)
        for ix, iy in ((INDEX["swing_x"], INDEX["swing_y"]), (INDEX["com_x"], INDEX["com_y"])):
            total[ix], total[iy] = c * total[ix] - s * total[iy], s * total[ix] + c * total[iy]
        end = m.evaluate(np.array([m.duration, m.duration + 1.0]))[0]
        np.testing.assert_allclose(end, np.tile(m.start + total, (2, 1)), rtol=0, atol=1e-12)


@SETTINGS
@given(gait=gaits())
def test_a_gait_written_and_read_back_gives_the_same_frames(
    gait: Gait, tmp_path_factory: Any
) -> None:
    walk = walk_of(gait)
    path: Path = tmp_path_factory.mktemp("gait") / "gait.toml"
    back = load_gait(gait.save(path))
    try:
        back_walk = plan_walk(back)
    except (GaitError, ConfigError):
        reject()  # a draw within 1e-6 of a limit
    t = walk.times(50.0)
    a, b = walk.evaluate(t), back_walk.evaluate(t)
    # every float moved by at most 5e-7 [s, m, rad] in the file. Lengths and angles move
    # S by about that; times move it by the speed times the time shift, and the shift
    # grows along the walk when the module duration (step_length / speed) changed.
    # (S's swing columns change feet at a boundary, which a shift may move across a
    # frame: compare the feet.)
    drift = abs(back_walk.duration / walk.duration - 1.0) * walk.duration + 2e-6
    speed = np.abs(a.velocity).max()
    bound = 2.0 * (speed * drift + 2e-6)
    for foot_a, foot_b in zip(feet_of(a), feet_of(b), strict=True):
        np.testing.assert_allclose(foot_b[:, :5], foot_a[:, :5], rtol=0, atol=bound)
        # a yaw is an angle: a heading just past pi reads back wrapped to just past -pi
        yaw_error = np.angle(np.exp(1j * (foot_b[:, 5] - foot_a[:, 5])))
        np.testing.assert_allclose(yaw_error, 0.0, rtol=0, atol=bound)
    np.testing.assert_allclose(b.pose[:, 6:], a.pose[:, 6:], rtol=0, atol=bound)
    # and exactly the frames of the gait as written
    exact = plan_walk(gait.as_written()).evaluate(t)
    np.testing.assert_array_equal(b.pose, exact.pose)


def mirror(frames: Frames) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S, left foot and right foot of the mirror image about the x axis: y and the
    lateral angles change sign, the feet swap sides."""
    pose = frames.pose.copy()
    pose[:, [INDEX[c] for c in MIRRORED]] *= -1.0
    left, right = feet_of(frames)
    flip = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])  # x, y, z, roll, pitch, yaw
    return pose, right * flip, left * flip


@SETTINGS
@given(gaits(turning=False))
def test_left_and_right_are_mirror_images_on_a_straight_walk(gait: Gait) -> None:
    other = "right" if gait.gait.first_swing == "left" else "left"
    walk = walk_of(gait)
    mirrored = walk_of(gait.with_overrides({"first_swing": other}))
    a, b = walk.frames(50.0), mirrored.frames(50.0)
    pose, left, right = mirror(a)
    np.testing.assert_array_equal(b.swing_side, -a.swing_side)
    np.testing.assert_allclose(b.pose, pose, rtol=0, atol=1e-12)
    b_left, b_right = feet_of(b)
    np.testing.assert_allclose(b_left, left, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b_right, right, rtol=0, atol=1e-12)


@SETTINGS
@given(gaits())
def test_the_per_frame_path_equals_the_batch_path(gait: Gait) -> None:
    """Walk.pose_at (scalar, allocation-light) against Walk.evaluate (the reference)."""
    walk = walk_of(gait)
    t = np.concatenate([np.linspace(-1.0, walk.duration + 1.0, 301), walk.knots()])
    out = [0.0] * 11
    single = np.array([list(walk.pose_at(float(x), out)) for x in t])
    np.testing.assert_allclose(single, walk.evaluate(t).pose, rtol=0, atol=1e-12)
