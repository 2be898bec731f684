"""Online generator (SPEC section 10): frames equal the batch generator's; commands act
at module boundaries; impossible commands are refused before they take effect."""

from __future__ import annotations

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import WalkState, plan_module, plan_walk
from harmonic_gait.realtime.online import OnlineGenerator


def _run(gen: OnlineGenerator, on_tick=None, limit: int = 200_000) -> np.ndarray:
    rows = []
    for _ in range(limit):
        if gen.finished:
            break
        f = gen.tick()
        rows.append([f.t, f.module, f.swing_side, *f.pose, *f.support])
        if on_tick is not None:
            on_tick(gen, f)
    return np.asarray(rows)


@pytest.mark.parametrize("steps", [0, 3])
def test_frames_equal_batch_for_same_command_sequence(steps: int) -> None:
    gait = load_preset("paper")
    gen = OnlineGenerator(gait, rate=100)
    gen.request("start")

    def stop_after(g: OnlineGenerator, f) -> None:
        if f.module == steps:
            g.request("stop")

    rows = _run(gen, stop_after)
    walk = plan_walk(gait, steps=steps)
    walking = rows[:, 0] < walk.duration
    batch = walk.evaluate(rows[walking, 0])
    np.testing.assert_allclose(rows[walking, 3:14], batch.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[walking, 14:20], batch.support, rtol=0, atol=0)
    np.testing.assert_array_equal(rows[walking, 1], batch.module)
    np.testing.assert_array_equal(rows[walking, 2], batch.swing_side)
    assert len(gen.modules) == steps + 2
    # after the stop module it stands: feet side by side, module -1
    assert rows[-1, 1] == -1


def test_standing_until_started() -> None:
    gen = OnlineGenerator(load_preset("paper"), rate=50)
    first = [gen.tick().pose.copy() for _ in range(10)]
    assert all(np.array_equal(first[0], p) for p in first)
    gen.request("start")
    f = gen.tick()
    assert f.module == 0
    assert gen.modules[0].t_start == pytest.approx(10 / 50)


def test_speed_change_takes_effect_at_next_module_boundary() -> None:
    gait = load_preset("paper")
    gen = OnlineGenerator(gait, rate=100)
    gen.request("start")
    changed = {}

    def on_tick(g: OnlineGenerator, f) -> None:
        if f.module == 1 and "t" not in changed and f.t > g.modules[1].t_start + 1.0:
            g.request("speed", 0.1)
            changed["t"] = f.t
        if f.module == 3:
            g.request("stop")

    _run(gen, on_tick)
    mods = gen.modules
    assert mods[1].duration == pytest.approx(5.0)  # module running when asked: unchanged
    assert mods[2].duration == pytest.approx(4.0)  # next one: L / v = 0.4 / 0.1
    # the same chain planned by hand gives the same modules
    fast = gait.with_overrides({"speed": 0.1})
    state = WalkState.standing(gait)
    expected = []
    for g, kind in [(gait, "start"), (gait, "steady"), (fast, "steady"), (fast, "steady")]:
        m = plan_module(g, state, kind)
        expected.append(m)
        state = m.end_state()
    for a, b in zip(mods[:4], expected, strict=True):
        assert a.t_start == pytest.approx(b.t_start, abs=1e-12)
        assert a.elements == b.elements


def test_impossible_command_is_refused_and_walk_goes_on() -> None:
    gen = OnlineGenerator(load_preset("paper"), rate=20)
    gen.request("start")
    for _ in range(10):
        gen.tick()
    with pytest.raises(ConfigError, match="feet cross"):
        gen.request("turn", 0.8)
    with pytest.raises(ConfigError, match="greater than 0"):
        gen.request("speed", -0.1)
    with pytest.raises(ConfigError, match="unknown command"):
        gen.request("jump", 1.0)
    with pytest.raises(ConfigError, match="needs a number"):
        gen.request("speed", "fast")
    # still walking with the old parameters
    while gen.tick().module < 2:
        pass
    assert gen.modules[1].duration == pytest.approx(5.0)
    assert gen.modules[1].heading == 0.0


def test_refusal_by_checker_keeps_last_good_parameters() -> None:
    def checker(module, gait) -> None:
        if gait.gait.step_length > 0.5:
            raise ConfigError("ik", "step_length", gait.gait.step_length, "beyond the legs")

    gen = OnlineGenerator(load_preset("paper"), rate=20, checker=checker)
    gen.request("start")
    gen.request("step_length", 0.3)
    with pytest.raises(ConfigError, match="beyond the legs"):
        gen.request("step_length", 0.7)
    while gen.tick().module < 1:
        pass
    assert gen.gait.gait.step_length == 0.3


def test_steps_option_stops_by_itself_like_the_batch_walk() -> None:
    gait = load_preset("paper")
    gen = OnlineGenerator(gait, rate=50, steps=2)
    gen.request("start")
    rows = _run(gen)
    walk = plan_walk(gait, steps=2)
    walking = rows[:, 0] < walk.duration
    np.testing.assert_allclose(
        rows[walking, 3:14], walk.evaluate(rows[walking, 0]).pose, atol=1e-12
    )
    assert [m.kind for m in gen.modules] == ["start", "steady", "steady", "stop"]


def test_joint_solver_matches_batch_ik_and_refuses_unreachable_step() -> None:
    from harmonic_gait.realtime.online import JointSolver
    from harmonic_gait.robot.ik import WholeBodyIK
    from harmonic_gait.robot.robotfile import load_robot

    gait = load_preset("paper")
    robot = load_robot()
    js = JointSolver(robot, gait.gait.k_h)
    gen = OnlineGenerator(gait, rate=50, solver=js, checker=js.check, steps=1)
    gen.request("start")
    times, joints = [], []
    while not gen.finished:
        f = gen.tick()
        times.append(f.t)
        joints.append(f.joints.copy())
    t = np.asarray(times)
    walk = plan_walk(gait, steps=1)
    keep = t < walk.duration
    batch = WholeBodyIK(robot).solve_frames(walk.evaluate(t[keep]), gait.gait.k_h)
    np.testing.assert_allclose(np.asarray(joints)[keep], batch.joints, atol=1e-9)
    # a step the legs cannot make is refused when asked, not when it would be walked
    gen2 = OnlineGenerator(gait, rate=50, solver=js, checker=js.check)
    with pytest.raises(ConfigError, match="cannot reach"):
        gen2.request("step_length", 1.2)
    assert gen2.gait.gait.step_length == 0.4
