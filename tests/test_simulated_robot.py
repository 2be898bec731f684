"""The robot side of the deployment path in process (docs/method.md §10.5): a
:class:`SimulatedRobot` run in a thread, the test playing the streamer over loopback.

Everything it sends back is checked against a second derivation: the sensor datagrams
against the recorded states and MuJoCo's own sensor rows, the drive commands against
the slew limit written out here, and the recording against a replay of its commands
through ``mj_step``."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import threading
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.realtime.asrobot import RobotPlayStats, SimulatedRobot
from harmonic_gait.realtime.protocol import SensorDatagram, decode_sensors, encode_frame
from harmonic_gait.sim.perturbations import Perturbations, Push
from harmonic_gait.sim.simulation import SimOptions, Simulator, standing_trajectory

SENSOR_RATE = 250.0  # a datagram every 4 steps of 1 ms
EVERY = 4
POSE = np.zeros(11)
WAIT = 60.0
"""Longest wait for a datagram the robot must send [s]: generous for a busy machine."""


@pytest.fixture
def sim(lab_simulator: Simulator) -> Simulator:
    """The session's laboratory biped (``tests/conftest.py``)."""
    return lab_simulator


class _Controller:
    """The streamer's side: a socket the robot's sensor datagrams come to, read by a
    thread of its own as they come (a loopback socket's buffer holds less than a second
    of them)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.received: list[SensorDatagram] = []
        self._arrived = threading.Condition()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                sample = decode_sensors(self.sock.recv(1024))
            except TimeoutError:
                continue
            with self._arrived:
                self.received.append(sample)
                self._arrived.notify_all()

    def send(self, address: tuple[str, int], data: bytes) -> None:
        self.out.sendto(data, address)

    def collect(self, until: Callable[[], bool], deadline_s: float = WAIT) -> None:
        """Wait until ``until()`` holds of the datagrams received (with a deadline)."""
        with self._arrived:
            assert self._arrived.wait_for(until, deadline_s), "the robot did not send it"

    def close(self) -> None:
        self._stop.set()
        self._reader.join(WAIT)
        self.sock.close()
        self.out.close()


def _player(sim: Simulator, sensor_port: int, **settings: Any) -> SimulatedRobot:
    """The standing robot on a free loopback port, sending to ``sensor_port`` at
    :data:`SENSOR_RATE`, waiting up to :data:`WAIT` for its first frame and for the
    next, unless ``settings`` say otherwise."""
    settings = {
        "listen": ("127.0.0.1", 0),
        "sensors_to": ("127.0.0.1", sensor_port),
        "sensor_rate": SENSOR_RATE,
        "first_frame_timeout": WAIT,
        "idle_timeout": WAIT,
        **settings,
    }
    return SimulatedRobot(sim, standing_trajectory(sim.robot, 0.1), **settings)


def _in_thread(work: Callable[[], Any]) -> tuple[threading.Thread, dict[str, Any]]:
    """``work()`` started in a thread; its result (or error) lands in the box."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["result"] = work()
        except BaseException as exc:  # re-raised by the test
            box["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, box


def _joined(thread: threading.Thread, box: dict[str, Any]) -> Any:
    thread.join(WAIT)
    assert not thread.is_alive(), "the robot's loop did not end"
    if "error" in box:
        raise box["error"]
    return box["result"]


def _before_each_step(recording: Any) -> np.ndarray:
    """The state before each step of ``recording`` (what its sensor rows read)."""
    return np.concatenate([recording.state0[None], recording.states[:-1]])


def _replay(
    sim: Simulator, recording: Any, start: float, pushed: Callable[[int], tuple[float, float]]
) -> np.ndarray:
    """The states of ``recording`` stepped again from its first state with its commands
    (and the force ``pushed(k)`` on the base during step k), settled as the robot was."""
    m = sim.model
    d = mujoco.MjData(m)
    _, warm = sim.settled_state(
        standing_trajectory(sim.robot, 0.1),
        sim.command(sim.robot.joints_of(sim.robot.nominal_qpos)),
    )
    state = recording.state0.copy()
    state[sim.time_slice] += start
    mujoco.mj_setState(m, d, state, sim.state_spec)
    if warm is not None:
        d.qacc_warmstart[:] = warm
    out = np.empty_like(recording.states)
    base = sim.robot.base_body_id
    for k, u in enumerate(recording.ctrl):
        d.ctrl[:] = u
        d.xfrc_applied[base, :2] = pushed(k)
        mujoco.mj_step(m, d)
        mujoco.mj_getState(m, d, out[k], sim.state_spec)
    out[:, sim.time_slice] -= start
    return out


def _assert_same_physics(sim: Simulator, replay: np.ndarray, states: np.ndarray) -> None:
    """Every state component but time bit for bit, time to 1e-9 s (shifted twice)."""
    time_col = sim.time_slice.start
    np.testing.assert_array_equal(
        np.delete(replay, time_col, axis=1), np.delete(states, time_col, axis=1)
    )
    np.testing.assert_allclose(replay[:, time_col], states[:, time_col], atol=1e-9)


def _slewed(
    start: np.ndarray, targets: list[np.ndarray], switch: list[int], n: int, du: float
) -> tuple[np.ndarray, int]:
    """Commands moved toward ``targets[i]`` from step ``switch[i]`` on, at most ``du`` per
    step and joint, and the number of steps where that limit acted."""
    c, rows, limited = start.copy(), np.empty((n, start.size)), 0
    for k in range(n):
        target = targets[sum(1 for s in switch if s <= k) - 1]
        limited += bool(np.any(np.abs(target - c) > du))
        c = c + np.clip(target - c, -du, du)
        rows[k] = c
    return rows, limited


def test_the_robot_applies_fresh_frames_and_reports_what_its_sensors_read(
    sim: Simulator, tmp_path: Path
) -> None:
    """Frames: the first is applied before the clock starts; a malformed datagram, one
    longer than a frame and a frame without joints are counted bad (the last one's
    message kept), a frame older by ``seq`` than one applied is ignored, a newer one
    becomes the target; silence ends the run. Sensors: one datagram every 4 steps, numbered from 0, stamped 4 ms apart,
    carrying the seq of the frame applied by then, and what the robot's sensors read
    before that step: its F/T sensors turned to the ground's reaction, its base attitude
    and body-frame rate, its leg angles."""
    robot = sim.robot
    standing = robot.joints_of(robot.nominal_qpos)
    a, b = standing.copy(), standing.copy()
    a[3] += 0.02  # the left knee bends 20 mrad
    b[2] -= 0.015  # then the left hip pitches back as well
    b[9] += 0.01
    ctl = _Controller()
    try:
        with _player(sim, ctl.port, idle_timeout=3.0) as player:
            address = player.address
            thread, box = _in_thread(player.run)
            ctl.send(address, encode_frame(0, 5.0, -1, 1, POSE, a))
            ctl.collect(lambda: len(ctl.received) >= 3)
            ctl.send(address, b"HGFX" + bytes(220))  # bad magic
            ctl.send(address, encode_frame(3, 5.1, -1, 1, POSE, b) + bytes(76))  # too long
            ctl.send(address, encode_frame(1, 5.1, -1, 1, POSE))  # no joints
            ctl.send(address, encode_frame(0, 5.1, -1, 1, POSE, b))  # old
            ctl.send(address, encode_frame(5, 5.2, 0, -1, POSE, b))
            ctl.collect(lambda: ctl.received[-1].frame_seq == 5)
            recording, stats = _joined(thread, box)
            ctl.collect(lambda: len(ctl.received) == stats.sensors_sent)
    finally:
        ctl.close()
    n = recording.ctrl.shape[0]
    assert stats.steps == n == recording.states.shape[0] == recording.sensordata.shape[0]
    assert (stats.frames_received, stats.frames_applied) == (6, 2)
    assert (stats.frames_bad, stats.frames_old) == (3, 1)
    assert player.realtime_active is False  # SCHED_FIFO only when asked
    assert stats.last_error == "frame seq 1 has no joints (stream --joints)"
    assert stats.walk_start_s == 5.2
    assert stats.sensors_sent == -(-n // EVERY) and stats.send_errors == 0
    assert 0 <= stats.late_steps <= n and stats.lateness_max_s >= 0.0
    # the commands: from the standing pose toward a, then toward b from one step on
    du = sim.config.drive.velocity_limit * sim.config.timestep
    legs = recording.ctrl[:, : len(standing)]
    toward_a, _ = _slewed(standing, [a], [0], n, du)
    switch = int(np.flatnonzero(np.any(np.abs(legs - toward_a) > 0, 1))[0])
    expected, limited = _slewed(standing, [a, b], [0, switch], n, du)
    np.testing.assert_array_equal(legs, expected)
    assert recording.velocity_limit_hits == limited >= 6 + 4  # 20, 15 mrad at 3 mrad a step
    np.testing.assert_array_equal(legs[-1], b)
    # the recording's clock is walk time: from -0.2 s (the first frame's 5.0 s) on
    t = recording.states[:, sim.time_slice][:, 0]
    assert recording.state0[sim.time_slice][0] == pytest.approx(-0.2, abs=1e-12)
    np.testing.assert_allclose(t, -0.2 + 1e-3 * np.arange(1, n + 1), atol=1e-9)
    before = _before_each_step(recording)
    clock = recording.sensordata[:, sim.sensor_columns("hg_clock")][:, 0]
    np.testing.assert_allclose(clock, before[:, sim.time_slice][:, 0], atol=1e-12)
    replay = _replay(sim, recording, 5.2, lambda k: (0.0, 0.0))
    _assert_same_physics(sim, replay, recording.states)
    # the sensor datagrams, against the state before each fourth step
    got = ctl.received
    assert [s.seq for s in got] == list(range(len(got)))
    stamps = np.array([s.robot_ns for s in got])
    np.testing.assert_array_equal(np.diff(stamps), EVERY * 1_000_000)
    assert [s.frame_seq for s in got] == [0 if EVERY * i < switch else 5 for i in range(len(got))]
    d = mujoco.MjData(sim.model)
    ft = sim.ft_sensor_names
    for i, s in enumerate(got):
        k = EVERY * i
        state = before[k].copy()
        state[sim.time_slice] += 5.2
        mujoco.mj_setState(sim.model, d, state, sim.state_spec)
        r = s.reading
        np.testing.assert_array_equal(r.joints, d.qpos[robot.qpos_adr])
        a0 = robot.base_qpos_adr
        np.testing.assert_allclose(r.imu_quaternion, d.qpos[a0 + 3 : a0 + 7], atol=1e-12)
        np.testing.assert_allclose(r.imu_angular_velocity, d.qvel[3:6], atol=1e-9)
        for f, side in enumerate(("left", "right")):
            force, torque = (sim.model.sensor(name) for name in ft[side])
            row = recording.sensordata[k]
            np.testing.assert_array_equal(r.foot_force[f], -row[force.adr[0] : force.adr[0] + 3])
            np.testing.assert_array_equal(
                r.foot_torque[f], -row[torque.adr[0] : torque.adr[0] + 3]
            )
    assert got[0].reading.foot_force[:, 2].sum() > 0.9 * 9.81 * sim.model.body_mass.sum()
    # the statistics as the command writes them
    saved = json.loads(stats.save(tmp_path / "as_robot.json").read_text())
    assert saved == dataclasses.asdict(stats)
    assert stats.summary() == (
        f"frames_received=6 frames_applied=2 frames_bad=3 frames_old=1 "
        f"sensors_sent={len(got)} send_errors=0 steps={n} late_steps={stats.late_steps} "
        f"lateness_max_us={stats.lateness_max_s * 1e6:.1f} walk_start_s=5.200 "
        f"last_error='frame seq 1 has no joints (stream --joints)'"
    )


def test_the_planned_duration_ends_the_run_and_pushes_act_on_the_walk_clock(
    sim: Simulator,
) -> None:
    """A first frame that walks (module 0) starts the walk clock with the robot's: the
    run ends once the planned 1.2 s are simulated (more than one block of the
    recording), the push acts on exactly the steps of its window of walk time, the
    progress is reported at its start and then 0.5 s after the last report, and the
    sensor model's latency delays the datagrams' contents."""
    robot = sim.robot
    standing = robot.joints_of(robot.nominal_qpos)
    push = Push(t=0.5, fx=400.0, fy=-300.0, duration=0.02)
    options = SimOptions(perturbations=Perturbations(pushes=(push,)), sensor_latency=2)
    calls: list[tuple[float, float]] = []
    ctl = _Controller()
    try:
        with _player(sim, ctl.port, duration=1.2, options=options) as player:
            thread, box = _in_thread(
                lambda: player.run(progress=lambda t, d: calls.append((t, d)))
            )
            ctl.send(player.address, encode_frame(0, 2.0, 0, 1, POSE, standing))
            recording, stats = _joined(thread, box)
            ctl.collect(lambda: len(ctl.received) == stats.sensors_sent)
    finally:
        ctl.close()
    dt, n = sim.config.timestep, stats.steps
    assert 1.2 - 1e-9 <= n * dt <= 1.2 + dt + 1e-9
    assert stats.walk_start_s == 2.0 and stats.frames_applied == 1
    assert [s.frame_seq for s in ctl.received] == [0] * stats.sensors_sent
    # two datagrams late: each carries the leg angles before the step of the one two
    # before it (the first ones the first's)
    before = _before_each_step(recording)
    d = mujoco.MjData(sim.model)
    for i, s in enumerate(ctl.received):
        mujoco.mj_setState(sim.model, d, before[EVERY * max(i - 2, 0)], sim.state_spec)
        np.testing.assert_array_equal(s.reading.joints, d.qpos[robot.qpos_adr])
    assert [d for _, d in calls] == [1.2] * 3
    times = [t for t, _ in calls]
    assert times[0] == 0.0  # then the first step at least 0.5 s after the last call
    assert all(0.5 - 1e-9 <= gap <= 0.5 + dt + 1e-9 for gap in np.diff(times))
    window = range(round(push.t / dt), round((push.t + push.duration) / dt))
    force = (push.fx, push.fy)
    replay = _replay(sim, recording, 2.0, lambda k: force if k in window else (0.0, 0.0))
    _assert_same_physics(sim, replay, recording.states)
    unpushed = _replay(sim, recording, 2.0, lambda k: (0.0, 0.0))
    assert np.abs(unpushed[-1] - recording.states[-1]).max() > 1e-3


def test_stats_of_a_run_without_walking_frames() -> None:
    """``walk_start_s`` is ``None`` (printed as such) when no frame walked."""
    stats = RobotPlayStats(3, 2, 1, 0, 7, 1, 40, 2, 1.5e-3, None, "bad magic")
    assert stats.summary() == (
        "frames_received=3 frames_applied=2 frames_bad=1 frames_old=0 sensors_sent=7 "
        "send_errors=1 steps=40 late_steps=2 lateness_max_us=1500.0 walk_start_s=None "
        "last_error='bad magic'"
    )


def test_sensor_datagrams_nobody_receives_are_counted_and_the_robot_plays_on(
    sim: Simulator,
) -> None:
    """With nothing listening on the sensor port, loopback answers the datagrams with
    ICMP "port unreachable", which fails the sends after them: each failure is counted
    in ``send_errors`` (and among ``sensors_sent``), and the run goes on to its end."""
    robot = sim.robot
    standing = robot.joints_of(robot.nominal_qpos)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        closed_port = int(probe.getsockname()[1])
    ctl = _Controller()
    try:
        with _player(sim, closed_port, duration=0.2) as player:
            thread, box = _in_thread(player.run)
            ctl.send(player.address, encode_frame(0, 0.0, 0, 1, POSE, standing))
            _, stats = _joined(thread, box)
    finally:
        ctl.close()
    assert stats.sensors_sent == -(-stats.steps // EVERY) > 10
    assert 1 <= stats.send_errors < stats.sensors_sent


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"sensor_rate": 0.0}, "sensor_rate = 0.0: in (0, 1000] Hz (one per time step)"),
        ({"sensor_rate": 1001.0}, "sensor_rate = 1001.0: in (0, 1000] Hz (one per time step)"),
        ({"sensor_rate": math.nan}, "sensor_rate = nan: in (0, 1000] Hz (one per time step)"),
        ({"first_frame_timeout": 0.0}, "first_frame_timeout = 0.0: a finite time > 0 s"),
        ({"idle_timeout": -1.0}, "idle_timeout = -1.0: a finite time > 0 s"),
        ({"duration": math.inf}, "duration = inf: a finite time > 0 s"),
        ({"listen": ("127.0.0.1", 70000)}, "listen = 70000: an integer port in 0-65535"),
        ({"sensors_to": ("127.0.0.1", 0)}, "sensors_to = 0: an integer port in 1-65535"),
        ({"listen": ("no.such.host.invalid", 0)}, "listen = 'no.such.host.invalid': not a known"),
        (
            {"sensors_to": ("no.such.host.invalid", 9)},
            "sensors_to = 'no.such.host.invalid': not a",
        ),
    ],
)
def test_bad_settings_name_their_field_value_and_what_is_allowed(
    sim: Simulator, settings: dict[str, Any], message: str
) -> None:
    """At 1 ms steps the sensors can send at most 1000 datagrams a second."""
    with pytest.raises(ConfigError) as caught:
        _player(sim, 9, **settings)
    assert str(caught.value).startswith(f"<library call>: {message}")


@pytest.mark.parametrize(("rate", "every"), [(1000.0, 1), (300.0, 3), (100.0, 10), (0.4, 2500)])
def test_a_sensor_rate_is_a_whole_number_of_steps(sim: Simulator, rate: float, every: int) -> None:
    with _player(sim, 9, sensor_rate=rate) as player:
        assert player.sensor_every == every
        assert player.duration is None and player.realtime is False


def test_play_robot_measures_what_the_streamer_made_it_walk(sim: Simulator, monkeypatch) -> None:
    """``play_robot`` (``hgait simulate --as-robot``): it plans the streamed walk, says
    where it listens once the robot stands, plays the frames the test sends (the plan's
    first 0.3 s, each sent once the robot has applied the one before), ends when they
    stop, and measures the run as a batch simulation does."""
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.realtime import asrobot
    from harmonic_gait.sim.simulation import plan_trajectory

    gait = load_preset("paper").with_overrides({"steps": 0})
    planned = plan_trajectory(gait, sim.robot)
    traj, frames = planned.trajectory, planned.frames
    where: list[tuple[str, int]] = []
    listening = threading.Event()

    def ready(address: tuple[str, int]) -> None:
        where.append(address)
        listening.set()

    ctl = _Controller()
    thread, box = _in_thread(
        lambda: asrobot.play_robot(
            gait,
            sim,
            listen=("127.0.0.1", 0),
            sensors_to=("127.0.0.1", ctl.port),
            sensor_rate=SENSOR_RATE,
            first_frame_timeout=WAIT,
            idle_timeout=0.5,
            ready=ready,
        )
    )
    try:
        assert listening.wait(WAIT), "play_robot never said where it listens"
        sent = 31  # 0.3 s of frames at the plan's 100 Hz
        for k in range(sent):
            module = int(frames.module[k])
            side = int(frames.swing_side[k])
            ctl.send(
                where[0], encode_frame(k, float(traj.t[k]), module, side, POSE, traj.joints[k])
            )
            ctl.collect(lambda k=k: bool(ctl.received) and ctl.received[-1].frame_seq == k)
        played = _joined(thread, box)
    finally:
        ctl.close()
    assert len(where) == 1 and where[0][0] == "127.0.0.1"
    np.testing.assert_array_equal(played.planned.trajectory.joints, traj.joints)
    stats, summary = played.stats, played.result.summary()
    assert (stats.frames_applied, stats.frames_bad, stats.walk_start_s) == (sent, 0, 0.0)
    assert summary["gait"] == "paper" and summary["fell"] is False
    assert summary["simulated_s"] == pytest.approx(stats.steps * sim.config.timestep, abs=0.01)
    assert len(played.result.series) == stats.steps
    # a bad sensor rate is refused before the walk is planned
    monkeypatch.setattr(asrobot, "plan_trajectory", lambda *a, **k: pytest.fail("planned"))
    with pytest.raises(ConfigError, match=r"sensor_rate = 5000\.0: in \(0, 1000\] Hz"):
        asrobot.play_robot(gait, sim, listen=("127.0.0.1", 0), sensors_to=("127.0.0.1", 9),
                           sensor_rate=5000.0)  # fmt: skip


def test_a_closed_robot_cannot_run(sim: Simulator) -> None:
    player = _player(sim, 9)
    player.close()
    player.close()  # idempotent
    with pytest.raises(HarmonicGaitError) as caught:
        player.run()
    assert str(caught.value) == "SimulatedRobot.run() after close(): create a new one"
    with pytest.raises(HarmonicGaitError, match="SimulatedRobot is closed"):
        _ = player.address


@pytest.mark.skipif(not hasattr(os, "SCHED_FIFO"), reason="SCHED_FIFO is POSIX's")
def test_a_realtime_robot_plays_under_sched_fifo_where_allowed_and_restores_the_policy(
    sim: Simulator, monkeypatch
) -> None:
    """With ``realtime`` the loop runs under ``SCHED_FIFO`` at priority 10 where the
    process may switch to it (root, ``CAP_SYS_NICE``); elsewhere it warns and plays at
    normal priority. Either way the thread's own policy is back once the run ends."""
    from harmonic_gait.realtime import asrobot

    allowed: list[bool] = []

    def probe() -> None:  # may a thread of this process switch to SCHED_FIFO?
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except OSError:
            allowed.append(False)
        else:
            allowed.append(True)
            os.sched_setscheduler(0, *before)

    prober = threading.Thread(target=probe)
    prober.start()
    prober.join(WAIT)
    policies: list[tuple[int, int]] = []
    play = asrobot._PlayLoop.run

    def probed(self, progress):  # the policy the loop runs under
        policies.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
        return play(self, progress)

    monkeypatch.setattr(asrobot._PlayLoop, "run", probed)
    standing = sim.robot.joints_of(sim.robot.nominal_qpos)
    seen: dict[str, Any] = {}
    ctl = _Controller()
    try:
        with _player(sim, ctl.port, duration=0.05, realtime=True) as player:

            def run() -> Any:
                own = os.sched_getscheduler(0)
                try:
                    with warnings.catch_warnings(record=True) as caught:
                        warnings.simplefilter("always")
                        return player.run()
                finally:
                    seen["restored"] = os.sched_getscheduler(0) == own
                    seen["warnings"] = [str(w.message) for w in caught]

            thread, box = _in_thread(run)
            ctl.send(player.address, encode_frame(0, 0.0, 0, 1, POSE, standing))
            _joined(thread, box)
            active = player.realtime_active
    finally:
        ctl.close()
    assert seen["restored"] is True
    if allowed == [True]:
        assert policies == [(os.SCHED_FIFO, asrobot.REALTIME_PRIORITY)] and active is True
        assert not [w for w in seen["warnings"] if "SCHED_FIFO" in w]
    else:
        assert policies[0][0] != os.SCHED_FIFO and active is False
        assert any("SCHED_FIFO refused" in w for w in seen["warnings"])
