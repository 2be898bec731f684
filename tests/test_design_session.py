"""The designer's session, controls, replay and robot shapes, without a browser.

Expected values come from elsewhere than the designer: pydantic's own validation of the
gait file's tables (each control's range is where it accepts and refuses), the pose
components' names, the walk planned and solved again here, a hand-made MJCF with one
geom of every kind (its meshes checked against the solids' formulas: volumes, radii,
extents), and finite differences of the replayed joints.
"""

from __future__ import annotations

import errno
import math
import os
from pathlib import Path
from typing import Annotated

import mujoco
import numpy as np
import pydantic
import pytest
import trimesh

from harmonic_gait.design.replay import relative_targets, replay_times, solve_replay
from harmonic_gait.design.session import (
    PLOT_POINTS,
    DesignSession,
    SimulationJob,
    component_unit,
    element_parameters,
    get_path,
    timing_parameters,
)
from harmonic_gait.design.shapes import robot_shapes
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.characteristics import requested
from harmonic_gait.gait.gaitfile import WINDOW_NAMES, ExtraElement, Timing, Window, load_preset
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import load_robot


@pytest.fixture(scope="module")
def robot():  # type: ignore[no-untyped-def]
    return load_robot(None)


@pytest.fixture(scope="module")
def session(robot) -> DesignSession:  # type: ignore[no-untyped-def]
    return DesignSession(load_preset("paper", {"steps": 2}), robot)


# -- controls ------------------------------------------------------------------------------


def _accepts(model: type[pydantic.BaseModel], field: str, value: float) -> bool:
    """Whether pydantic's validation of ``model.field`` (its own constraints, the table's
    cross checks aside) takes ``value``."""
    adapter = pydantic.TypeAdapter(Annotated[float, model.model_fields[field]])
    try:
        adapter.validate_python(value)
    except pydantic.ValidationError:
        return False
    return True


def _check_range(spec, model: type[pydantic.BaseModel], field: str) -> None:  # type: ignore[no-untyped-def]
    """The control's range is where the gait file's validation accepts the value."""
    eps = 1e-9
    assert _accepts(model, field, spec.minimum) is not spec.exclusive_minimum, spec.key
    assert _accepts(model, field, spec.minimum + eps), spec.key
    assert not _accepts(model, field, spec.minimum - eps), spec.key
    assert _accepts(model, field, spec.maximum), spec.key
    assert not _accepts(model, field, spec.maximum + eps), spec.key


def test_timing_controls_are_the_windows_with_the_files_bounds_in_seconds() -> None:
    specs = timing_parameters()
    expected_keys = ["timing.module_duration", "timing.lower_fast_fraction"] + [
        f"timing.{name}.{part}" for name in WINDOW_NAMES for part in ("t_b", "T")
    ]
    assert [s.key for s in specs] == expected_keys
    assert [s.unit for s in specs] == ["s", ""] + ["s"] * (2 * len(WINDOW_NAMES))
    assert not any(s.integer for s in specs)
    _check_range(specs[0], Timing, "module_duration")
    _check_range(specs[1], Timing, "lower_fast_fraction")
    for spec in specs[2:]:
        _check_range(spec, Window, spec.key.rsplit(".", 1)[1])
    assert specs[0].allowed == "(0, 1000] s" and specs[1].allowed == "[0, 1]"
    assert specs[1].label == "timing.lower_fast_fraction"


def test_element_controls_carry_the_components_unit() -> None:
    angles = {"swing_roll", "swing_pitch", "swing_yaw", "body_roll", "body_pitch", "body_yaw"}
    for component in INDEX:
        assert component_unit(component) == ("rad" if component in angles else "m")
        specs = element_parameters(3, component)
        assert [s.key for s in specs] == ["element.3.t_b", "element.3.T", "element.3.H"]
        unit = "rad" if component in angles else "m"
        assert [s.unit for s in specs] == ["s", "s", unit]
        for spec in specs:
            _check_range(spec, ExtraElement, spec.key.rsplit(".", 1)[1])


def test_get_path_reads_every_kind_of_key(session: DesignSession) -> None:
    gait = session.gait
    assert get_path(gait, "step_length") == gait.gait.step_length  # a bare key: [gait]
    assert get_path(gait, "gait.speed") == gait.gait.speed
    assert get_path(gait, "timing.lift.t_b") == gait.timing.lift.t_b
    assert get_path(gait, "timing.module_duration") == gait.timing.module_duration
    with_element = gait.model_copy(
        update={"element": [ExtraElement(name="e", component="com_x", t_b=1.0, T=2.0, H=0.03)]}
    )
    assert get_path(with_element, "element.0.H") == 0.03
    assert get_path(with_element, "element.0.component") == "com_x"


# -- the session ---------------------------------------------------------------------------


def test_a_session_refuses_a_replay_rate_that_is_not_positive(robot) -> None:  # type: ignore[no-untyped-def]
    gait = load_preset("paper", {"steps": 1})
    for bad in (0.0, -10.0, math.nan):
        with pytest.raises(ConfigError) as err:
            DesignSession(gait, robot, replay_rate=bad)
        assert str(err.value) == f"<library call>: replay_rate = {bad!r}: must be > 0 Hz"
    assert DesignSession(gait).robot.name == robot.name  # the shipped biped by default


def test_the_view_is_the_walk_planned_solved_and_measured_again(robot) -> None:  # type: ignore[no-untyped-def]
    # built here, not by the module's fixture: mutmut maps a function only a fixture
    # calls to the first test that uses the fixture
    session = DesignSession(load_preset("paper", {"steps": 2}), robot, replay_rate=0.5)
    assert session.robot is robot and session.replay_rate == 0.5
    view = session.view
    walk = plan_walk(session.gait)
    rate = min(session.gait.gait.rate, PLOT_POINTS / walk.duration)
    frames = walk.frames(rate)
    np.testing.assert_array_equal(view.frames.t, frames.t)
    np.testing.assert_array_equal(view.series("t"), frames.t)
    np.testing.assert_array_equal(view.series("com_y"), frames["com_y"])
    assert view.com_path.shape == (len(frames), 2) and view.zmp_path.shape == (len(frames), 2)
    np.testing.assert_array_equal(view.com_path, frames.com[:, :2])
    np.testing.assert_allclose(view.zmp_path, frames.zmp(9.81), atol=1e-12)
    assert view.requested == requested(walk)
    module = walk.steady[0]
    assert view.timing_module.index == module.index
    assert [(b.name, b.component, b.t_b, b.T, b.H) for b in view.timing] == [
        (e.name, e.component, e.t_b, e.T, e.H) for e in module.elements
    ]
    replay = solve_replay(WholeBodyIK(robot), walk, session.replay_rate, session.gait.gait.k_h)
    assert view.replay.max_residual == pytest.approx(float(replay.residual.max()), abs=1e-12)
    np.testing.assert_array_equal(view.replay.t, replay.t)
    assert set(view.seconds) == {"kinematics", "figures"}
    assert all(0.0 < s < 60.0 for s in view.seconds.values())
    # a walk without steady steps shows its start module's timing
    short = DesignSession(load_preset("paper", {"steps": 0}), robot).view
    assert short.timing_module.index == 0 and not short.walk.steady
    assert [b.name for b in short.timing] == [e.name for e in short.walk.modules[0].elements]


def test_a_walk_of_many_frames_is_plotted_at_a_lower_rate(robot) -> None:  # type: ignore[no-untyped-def]
    long = DesignSession(load_preset("paper", {"steps": 40}), robot, replay_rate=2.0)
    duration = long.view.walk.duration
    assert long.gait.gait.rate > PLOT_POINTS / duration  # the plot rate is lowered
    dt = np.diff(long.view.frames.t)
    np.testing.assert_allclose(dt, duration / PLOT_POINTS, rtol=1e-9)


def test_added_elements_are_named_and_placed_and_a_missing_one_is_named(
    robot,
) -> None:  # type: ignore[no-untyped-def]
    session = DesignSession(load_preset("paper", {"steps": 1}), robot)
    tm = session.gait.timing.module_duration
    source = session.gait.source
    session.add_element("com_x", H=0.01)
    view = session.add_element("body_yaw", H=-0.02)
    assert [(e.name, e.component, e.t_b, e.T, e.H) for e in view.gait.element] == [
        ("com_x_0", "com_x", 0.25 * tm, 0.25 * tm, 0.01),
        ("body_yaw_1", "body_yaw", 0.25 * tm, 0.25 * tm, -0.02),
    ]
    assert view.gait.source == source  # still the gait it came from
    assert session.add_element("swing_z").gait.element[-1].H == 0.0  # no change by default
    session.remove_element(2)
    for bad in (2, -1):
        with pytest.raises(ConfigError) as err:
            session.remove_element(bad)
        assert str(err.value) == f"page: element = {bad}: no element {bad}; there are 2"
    view = session.remove_element(0)
    assert [e.name for e in view.gait.element] == ["body_yaw_1"]


def test_a_gait_that_cannot_be_written_names_the_file_and_the_reason(
    session: DesignSession, tmp_path: Path
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    target = blocker / "gait.toml"
    with pytest.raises(ConfigError) as err:
        session.save(target)
    prefix = f"{target}: <file> = '{target}': cannot write gait file: "
    message = str(err.value)
    assert message.startswith(prefix) and "\n" not in message
    assert message[len(prefix) :] in {os.strerror(errno.ENOTDIR), os.strerror(errno.EEXIST)}


def test_a_simulation_job_waits_for_its_end_and_says_how_far_it_is() -> None:
    job = SimulationJob(gait=load_preset("paper", {"steps": 1}))
    assert job.wait(0.0) is False
    assert job.status == "ik: 0 %"
    job.phase, job.progress = "simulation", 0.426
    assert job.status == "simulation: 43 %"
    job.error = ConfigError("f", "x", 1, "> 2")
    assert job.status == "error: f: x = 1: > 2"
    job.finished.set()
    assert job.wait(0.0) is True


def test_a_failed_simulation_is_reported_and_a_running_one_is_not_started_twice(
    robot, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    import threading

    import harmonic_gait.design.session as session_module
    from harmonic_gait.sim.simulation import Simulator

    gate = threading.Event()
    calls: list[tuple[object, object]] = []
    during: list[tuple[str, float, bool]] = []

    def failing(gait, *, steps, options, simulator):  # type: ignore[no-untyped-def]
        calls.append((steps, simulator))
        job = session.job
        options.progress(0.0, 0.0)  # nothing to simulate: done
        during.append((job.phase, job.progress, threading.current_thread().daemon))
        options.progress(1.0, 4.0)  # a quarter of the walk
        during.append((job.phase, job.progress, threading.current_thread().daemon))
        gate.wait(30.0)
        raise ConfigError("g.toml", "gait.speed", 9.0, "<= 2 m/s")

    monkeypatch.setattr(session_module, "simulate_walk", failing)
    session = DesignSession(load_preset("paper", {"steps": 1}), robot)
    job = session.start_simulation(steps=3)
    assert session.start_simulation() is job  # still running: the same job
    gate.set()
    assert job.wait(30.0)
    assert job.phase == "done" and job.result is None and job.progress == 0.25
    assert job.status == "error: g.toml: gait.speed = 9.0: <= 2 m/s"
    assert during[:2] == [("simulation", 1.0, True), ("simulation", 0.25, True)]
    assert calls[0][0] == 3 and calls[0][1] is session._simulator
    assert isinstance(session._simulator, Simulator)
    again = session.start_simulation()  # the last one ended: a new job
    assert again is not job
    assert again.wait(30.0)
    assert calls[1][1] is calls[0][1]  # the scene is compiled once


# -- the replay ----------------------------------------------------------------------------


def test_replay_times_are_each_modules_grid_and_the_walks_end(robot) -> None:  # type: ignore[no-untyped-def]
    # 0.08 m/s: 3.75-s modules, a whole number of 0.25-s frames: no time is a module's end
    walk = plan_walk(load_preset("paper", {"steps": 2}))
    rate = 4.0
    times = replay_times(walk, rate)
    assert len(times) == len(walk.modules)
    for m, t in zip(walk.modules, times, strict=True):
        k = np.arange(round(m.duration * rate))
        grid = m.t_start + k / rate
        if m is walk.modules[-1]:
            grid = np.append(grid, walk.duration)
        np.testing.assert_allclose(t, grid, atol=1e-12)
    whole = np.concatenate(times)
    assert np.all(np.diff(whole) > 0)  # no time twice


def test_relative_targets_are_seen_from_the_support_foot() -> None:
    walk = plan_walk(load_preset("paper", {"steps": 2, "turn_per_step": 0.2}))
    module = walk.modules[2]
    frames = walk.evaluate(module.t_start + np.array([0.0, 1.0, 2.5]))
    rel = relative_targets(frames, module)
    assert rel.shape == (3, 17)
    s = module.support
    c, si = math.cos(s.yaw), math.sin(s.yaw)
    for k in range(3):
        for col, foot in ((0, frames.left_foot[k]), (6, frames.right_foot[k])):
            dx, dy = foot[0] - s.x, foot[1] - s.y
            np.testing.assert_allclose(
                rel[k, col : col + 2], [c * dx + si * dy, -si * dx + c * dy]
            )
            np.testing.assert_allclose(rel[k, col + 2 : col + 5], foot[2:5])
            yaw = (foot[5] - s.yaw + math.pi) % (2 * math.pi) - math.pi
            assert rel[k, col + 5] == pytest.approx(yaw, abs=1e-12)
        dx, dy = frames.com[k, 0] - s.x, frames.com[k, 1] - s.y
        np.testing.assert_allclose(rel[k, 12:14], [c * dx + si * dy, -si * dx + c * dy])
        np.testing.assert_allclose(rel[k, 14:17], frames.body_angles[k])


def test_the_replayed_trajectory_says_what_it_is(robot) -> None:  # type: ignore[no-untyped-def]
    walk = plan_walk(load_preset("paper", {"steps": 3}))
    replay = solve_replay(WholeBodyIK(robot), walk, 10.0, 0.9)
    assert replay.joint_names == robot.joint_names and replay.robot == robot.name
    assert replay.meta == {"k_h": 0.9, "solved_modules": (0, 1, 2, 4)}
    reused = np.array([m == "reused" for m in replay.method])
    assert reused.any() and np.all(replay.iterations[reused] == 0)
    assert replay.iterations[~reused].sum() > 0
    # central differences inside, one-sided at the ends (uneven only at the walk's end)
    q, t = replay.joints, replay.t
    inner = (q[2:] - q[:-2]) / (t[2:] - t[:-2])[:, None]
    uneven = np.isclose(np.diff(t)[1:], np.diff(t)[:-1])
    np.testing.assert_allclose(replay.joint_velocities[1:-1][uneven], inner[uneven], atol=1e-9)
    np.testing.assert_allclose(replay.joint_velocities[0], (q[1] - q[0]) / (t[1] - t[0]))


# -- the robot's shapes --------------------------------------------------------------------

_EVERY_GEOM = """
<mujoco>
  <asset>
    <mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/>
    <material name="red" rgba="1 0 0 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="fixed">
      <geom name="ground" type="plane" size="1 1 0.1"/>
      <geom name="post" type="box" size="0.01 0.01 0.5"/>
    </body>
    <body name="moving">
      <freejoint/>
      <geom name="box" type="box" size="0.1 0.2 0.3" pos="1 2 3" quat="1 0 0 1"
            rgba="0 0.5 1 1"/>
      <geom name="ball" type="sphere" size="0.05" material="red" rgba="0 1 0 1"/>
      <geom name="pill" type="capsule" size="0.04 0.2"/>
      <geom name="can" type="cylinder" size="0.03 0.1"/>
      <geom name="egg" type="ellipsoid" size="0.1 0.2 0.3"/>
      <geom type="mesh" mesh="tet"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_every_solid_geom_is_meshed_at_its_mujoco_size() -> None:
    model = mujoco.MjModel.from_xml_string(_EVERY_GEOM)
    shapes = robot_shapes(model)
    unnamed = f"geom{model.ngeom - 1}"
    assert [s.name for s in shapes] == ["post", "box", "ball", "pill", "can", "egg", unnamed]
    moving = model.body("moving").id
    assert shapes[0].body == model.body("fixed").id  # a static body's solid is drawn
    assert all(s.body == moving for s in shapes[1:])  # the planes are skipped
    by = {s.name: s for s in shapes}
    for s in shapes:
        mesh = trimesh.Trimesh(s.vertices, s.faces, process=False)
        assert mesh.is_watertight, s.name
        assert s.faces.dtype == np.int64 and s.faces.max() < len(s.vertices)
    volume = {s.name: trimesh.Trimesh(s.vertices, s.faces).volume for s in shapes}
    box = by["box"]
    np.testing.assert_allclose(np.ptp(box.vertices, axis=0), [0.2, 0.4, 0.6], atol=1e-12)
    assert volume["box"] == pytest.approx(0.2 * 0.4 * 0.6, rel=1e-9)
    np.testing.assert_allclose(box.position, [1, 2, 3])
    np.testing.assert_allclose(box.quaternion, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
    assert box.rgb == (0, 128, 255)
    np.testing.assert_allclose(np.linalg.norm(by["ball"].vertices, axis=1), 0.05)
    assert volume["ball"] == pytest.approx(
        4 / 3 * math.pi * 0.05**3, rel=0.05
    )  # icosphere: 96.6 %
    assert by["ball"].rgb == (255, 0, 0)  # the material's colour over the geom's
    pill = by["pill"].vertices
    along = np.clip(pill[:, 2], -0.2, 0.2)  # nearest point of the axis segment
    radial = np.linalg.norm(pill - np.column_stack([0 * along, 0 * along, along]), axis=1)
    np.testing.assert_allclose(radial, 0.04, atol=1e-12)
    assert np.ptp(pill[:, 2]) == pytest.approx(0.48)
    can = by["can"].vertices
    assert set(np.round(can[:, 2], 12)) <= {-0.1, 0.0, 0.1}
    rim = np.isclose(np.abs(can[:, 2]), 0.1)
    assert rim.sum() >= 48  # 24 sections top and bottom
    np.testing.assert_allclose(np.linalg.norm(can[rim, :2], axis=1).max(), 0.03)
    assert volume["can"] == pytest.approx(math.pi * 0.03**2 * 0.2, rel=0.02)
    egg = by["egg"].vertices
    np.testing.assert_allclose(np.sum((egg / [0.1, 0.2, 0.3]) ** 2, axis=1), 1.0)
    assert volume["egg"] == pytest.approx(4 / 3 * math.pi * 0.1 * 0.2 * 0.3, rel=0.05)
    tet = by[unnamed]
    assert tet.vertices.shape == (4, 3) and tet.faces.shape == (4, 3)
    assert all(x.vertices.dtype == np.float64 for x in shapes)  # MuJoCo's float32 widened
    assert volume[unnamed] == pytest.approx(1 / 6, rel=1e-6)  # MuJoCo keeps float32


def test_a_written_gait_says_what_it_is_and_an_edit_names_its_source(
    session: DesignSession,
) -> None:
    from harmonic_gait.design.session import gait_file_text

    gait = load_preset("paper", {"name": "mine", "steps": 3})
    text = gait_file_text(gait)
    assert text.startswith(f"# Gait 'mine', written by hgait design (from {gait.source}).\n")
    with pytest.raises(ConfigError) as err:
        session.apply({"step_length": -1.0}, source="page")
    assert str(err.value) == (
        "preset paper (page): gait.step_length = -1.0: Input should be greater than 0"
    )
