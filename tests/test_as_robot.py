"""The deployment path over loopback: the streamer's stabiliser fed by sensor datagrams,
its hold-then-decay when they stop, and ``hgait simulate --as-robot`` playing the robot."""

from __future__ import annotations

import json
import math
import queue
import re
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.cli import main
from harmonic_gait.control.sensors import SensorReading
from harmonic_gait.control.stabiliser import PlanTick, Stabiliser, stabiliser_config
from harmonic_gait.control.telemetry import StabiliserRecorder
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
from harmonic_gait.realtime.protocol import SensorDatagram, encode_sensors
from harmonic_gait.realtime.sensing import StabilisedSource
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.robot.scaling import scale_gait

RATE = 500.0
HOLD, DECAY = 0.05, 0.2
AGE = 5.0
"""The sensor age limit of the loopback tests [s]: a datagram waits for the source's
next tick, which a busy machine can delay past the 20-ms default; these tests are not of
the age (tests/test_sensor_datagrams.py is), and a stale datagram here is one by its
sequence number."""
CORRECTION = np.linspace(-0.012, 0.011, 12)


class ConstantCorrector:
    """A stand-in stabiliser: always the same correction; keeps the forces it was given."""

    def __init__(self) -> None:
        self.forces: list[np.ndarray] = []
        self.plan_times: list[float] = []

    def update(self, reading: SensorReading, plan: PlanTick) -> np.ndarray:
        self.forces.append(reading.foot_force.copy())
        self.plan_times.append(plan.t)
        return CORRECTION


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _datagram(seq: int, fz: float, left_moment: tuple[float, float] = (0.0, 0.0)) -> bytes:
    """A sensor datagram stamped now: ``fz`` [N] on both feet, the left foot's moment
    ``(tau_x, tau_y)`` [N m]."""
    s = SensorDatagram.empty()
    s.seq, s.robot_ns = seq, time.monotonic_ns()
    s.reading.foot_force[:, 2] = fz
    s.reading.foot_torque[0, :2] = left_moment
    return encode_sensors(s)


def _expected_factor(t: float, t_good: float | None) -> float:
    """Hold for HOLD after the good reading, then exp(-late / DECAY) (docs/streaming.md)."""
    if t_good is None:
        return 0.0
    late = t - t_good - HOLD
    return 1.0 if late <= 1e-12 else math.exp(-late / DECAY)


def test_the_last_good_correction_is_held_then_decays_to_the_plan() -> None:
    robot = load_robot(None)
    gait = scale_gait(load_preset("paper"), robot).gait
    corrector = ConstantCorrector()
    # a twin generator with its own IK gives the planned joints, uncorrected
    twin = OnlineGenerator(gait, rate=RATE, solver=JointSolver(robot, gait.gait.k_h))
    gen = OnlineGenerator(gait, rate=RATE, solver=JointSolver(robot, gait.gait.k_h))
    with (
        StabilisedSource(
            gen, corrector, listen=("127.0.0.1", 0), max_age_s=AGE, hold_s=HOLD, decay_s=DECAY
        ) as source,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as robot_side,
    ):
        robot_side.connect(source.address)
        t_good: float | None = None

        def tick() -> tuple[float, np.ndarray]:
            t, _, _, _, joints = source.next_frame()
            planned = twin.next_frame()[4]
            assert planned is not None
            return t, joints - planned

        def wait_for_sensors() -> None:
            readable, _, _ = select.select([source], [], [], 30.0)
            assert readable, "the sensor datagram did not arrive"

        t, correction = tick()
        np.testing.assert_array_equal(correction, 0.0)  # no reading yet: the open-loop plan
        robot_side.send(_datagram(0, 1000.0))
        wait_for_sensors()
        t_good, correction = tick()
        first_good = t_good
        np.testing.assert_allclose(correction, CORRECTION, atol=1e-12)
        assert corrector.forces[0][:, 2].tolist() == [1000.0, 1000.0]  # what was sent
        quiet: list[float] = []
        for _ in range(200):  # 0.4 s without sensors: held 0.05 s, then the decay
            t, correction = tick()
            quiet.append(t)
            np.testing.assert_allclose(
                correction, CORRECTION * _expected_factor(t, t_good), atol=1e-12
            )
        assert _expected_factor(t, t_good) < 0.25
        # a malformed and a stale (old sequence) datagram change nothing: still decaying
        robot_side.send(b"HGS1 not a sensor datagram")
        robot_side.send(_datagram(0, 500.0))
        deadline = time.monotonic() + 30.0
        while source.stats().sensors.received < 3:
            assert time.monotonic() < deadline, "the datagrams did not arrive"
            wait_for_sensors()
            t, correction = tick()
            np.testing.assert_allclose(
                correction, CORRECTION * _expected_factor(t, t_good), atol=1e-12
            )
        robot_side.send(_datagram(1, 800.0))  # fresh again: the full correction at once
        wait_for_sensors()
        t_good, correction = tick()
        np.testing.assert_allclose(correction, CORRECTION, atol=1e-12)
        stats = source.stats()
    assert len(corrector.forces) == 2 and corrector.forces[1][0, 2] == 800.0
    assert corrector.plan_times == [first_good, t_good]  # the plan of the tick corrected
    sensors = stats.sensors
    assert (sensors.received, sensors.accepted, sensors.malformed, sensors.stale) == (4, 2, 1, 1)
    assert stats.corrected == 2
    assert stats.ticks == stats.corrected + stats.held + stats.decayed + stats.open_loop
    assert stats.held == sum(t - first_good - HOLD <= 0.0 for t in quiet)  # 25 ticks of 2 ms
    assert stats.held in (HOLD * RATE - 1, HOLD * RATE)
    assert stats.open_loop == 1
    # a recorder needs the stabiliser's terms: another corrector is refused, by name
    with pytest.raises(ConfigError, match=r"recorder.*ConstantCorrector.*Stabiliser") as e:
        StabilisedSource(
            gen,
            corrector,
            listen=("127.0.0.1", 0),
            recorder=StabiliserRecorder(10, robot.joint_names, 50.0),
        )
    assert (e.value.field, e.value.allowed) == ("recorder", "a Stabiliser as the corrector")


def test_the_streamed_stabiliser_logs_each_tick_it_corrected_and_no_other() -> None:
    """With a recorder (blocks of 2 ticks), the stream's log has one row per tick the
    stabiliser corrected, across blocks: its plan time, the law's DCM estimate and
    correction of that tick, and each foot's CoP from the datagram's wrench,
    -tau_y / F_z, tau_x / F_z; the tick before any reading is not logged, and a source
    without a recorder has no log (docs/method.md §16.10)."""
    robot = load_robot(None)
    gait = scale_gait(load_preset("paper"), robot).gait
    gen = OnlineGenerator(gait, rate=RATE, solver=JointSolver(robot, gait.gait.k_h))
    stab = Stabiliser(robot)
    recorder = StabiliserRecorder(2, robot.joint_names, stab.config.contact_force)
    wrenches = [(800.0, 40.0, -16.0), (900.0, -27.0, 9.0), (700.0, 14.0, 21.0)]
    ticks: list[tuple[float, tuple[float, float], np.ndarray]] = []
    with (
        StabilisedSource(
            gen, stab, listen=("127.0.0.1", 0), max_age_s=AGE, recorder=recorder
        ) as source,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as robot_side,
    ):
        robot_side.connect(source.address)
        for _ in range(2):  # no reading yet: the open-loop plan, no row
            source.next_frame()
        for seq, (fz, tau_y, tau_x) in enumerate(wrenches):
            robot_side.send(_datagram(seq, fz, (tau_x, tau_y)))
            readable, _, _ = select.select([source], [], [], 30.0)
            assert readable, "the sensor datagram did not arrive"
            t = source.next_frame()[0]
            ticks.append((t, stab.dcm_estimate, stab.correction.copy()))
        log = source.stabiliser_log()
        stats = source.stats()
    assert log is not None and len(log) == stats.corrected == len(wrenches)
    assert stats.open_loop == 2
    np.testing.assert_array_equal(log.t, [t for t, _, _ in ticks])
    np.testing.assert_array_equal(log.dcm_error, [dcm for _, dcm, _ in ticks])
    np.testing.assert_array_equal(log.correction, [c for _, _, c in ticks])
    assert np.abs(log.correction).max() > 0.0
    want_left = [(-tau_y / fz, tau_x / fz) for fz, tau_y, tau_x in wrenches]
    np.testing.assert_allclose(log.measured_cop[:, 0], want_left, rtol=1e-12)
    np.testing.assert_array_equal(log.measured_cop[:, 1], 0.0)  # no moment on the right
    plain = StabilisedSource(gen, stab, listen=("127.0.0.1", 0))
    with plain:
        assert plain.stabiliser_log() is None


def _lines(stream: object, into: queue.Queue[str]) -> None:
    for line in stream:  # type: ignore[attr-defined]
        into.put(line)
    into.put("")


def _wait_for(lines: queue.Queue[str], text: str, seen: list[str], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not any(text in line for line in seen):
        left = deadline - time.monotonic()
        assert left > 0, f"no {text!r} from the robot within {timeout} s: {seen}"
        line = lines.get(timeout=left)
        assert line, f"the robot ended before {text!r}: {seen}"
        seen.append(line)


def test_stabilised_stream_to_the_simulation_playing_the_robot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """4 s of the paper walk (its first single support from 2.27 s) over loopback: the
    robot stands, walks and does not fall, and the stream's stabiliser corrected its
    joints from the robot's sensor datagrams. At 100 Hz, and with an age limit of 0.5 s,
    so that a machine whose other jobs hold both cores still keeps up (the 500-Hz run
    of the paper walk is measured in docs/streaming.md section 8)."""
    robot_port, sensor_port = _free_port(), _free_port()
    out = tmp_path / "robot"
    gait = ["--preset", "paper", "--steps", "0"]
    robot = subprocess.Popen(
        [
            sys.executable, "-m", "harmonic_gait.cli", "simulate", *gait,
            "--as-robot", f"127.0.0.1:{robot_port}",
            "--sensors-to", f"127.0.0.1:{sensor_port}", "--sensor-rate", "100",
            "--first-frame-timeout", "120", "--out", str(out),
            "--push", f"t={PUSH_T},fx={PUSH_FX},fy=0,duration=0.1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=_lines, args=(robot.stdout, lines), daemon=True).start()
    seen: list[str] = []
    try:
        _wait_for(lines, "listening for joint frames", seen, 120.0)
        rc = main(
            [
                "stream", *gait, "--joints", "--rate", "100", "--duration", "4",
                "--to", f"127.0.0.1:{robot_port}", "--command-port", "0",
                "--stabiliser", "on", "--sensor-port", str(sensor_port),
                "--sensor-max-age", "0.5", "--stabiliser-log", str(tmp_path / "stabiliser.csv"),
            ]
        )  # fmt: skip
        assert robot.wait(timeout=120) == 0
    finally:
        robot.kill()
        robot.wait()
    _wait_for(lines, "wrote", seen, 10.0)
    assert rc == 0
    printed = capsys.readouterr().out
    ticks = int(re.search(r"^rate_hz=\S+ ticks=(\d+)", printed, re.M).group(1))  # type: ignore[union-attr]
    assert ticks == 400
    stab = dict(re.findall(r"(\w+)=(-?\d+)\b", printed.split("stabiliser: ")[1]))
    assert int(stab["accepted"]) > 100 and int(stab["corrected"]) > 10, printed
    # the stabiliser's log (docs/method.md §16.10): a row for each tick it corrected, on
    # the plan's 100-Hz clock, a measured CoP on the sole of each loaded foot
    log = np.genfromtxt(tmp_path / "stabiliser.csv", delimiter=",", names=True)
    assert f"wrote {tmp_path / 'stabiliser.csv'} ({int(stab['corrected'])} ticks)" in printed
    assert log.shape == (int(stab["corrected"]),)
    steps = np.diff(log["t"]) / 0.01
    assert np.all(steps >= 0.999) and np.allclose(steps, np.round(steps), atol=1e-6)
    cops = np.stack([log[f"{side}_cop_{a}"] for side in ("left", "right") for a in "xy"])
    assert np.isfinite(cops).any(axis=1).all()  # each foot loaded at some tick
    assert np.isfinite(log["dq_left_knee"]).all()
    played = json.loads((out / "as_robot.json").read_text())
    robot_line = next(line for line in seen if line.startswith("robot: frames_received"))
    assert f"frames_applied={played['frames_applied']} " in robot_line
    assert played["frames_applied"] > 0.9 * ticks and played["frames_bad"] == 0
    assert played["sensors_sent"] >= int(stab["received"]) > 0
    assert played["walk_start_s"] == 0.0  # the stream walks from its first frame
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fell"] is False
    assert summary["simulated_s"] > 3.5
    _check_push_momentum(out / "series.npz")
    _check_logged_cops_were_measured(cops.T.reshape(-1, 2, 2), log["t"], out / "series.npz")
    for figure in ("foot_loads.png", "zmp_top.png", "fig9_comparison.png"):
        assert (out / figure).is_file()


PUSH_T, PUSH_FX = 1.0, 300.0
"""The push on the robot played over UDP: 300 N forward for 0.1 s at 1 s (double support
of the start module), 30 N s."""


def _check_push_momentum(series_file: Path) -> None:
    """The push reached the robot: over a window around it, the CoM momentum gained is
    the push's impulse plus the ground's (the feet's horizontal forces, as measured),
    m Δv_x = J + ∫ ΣF_x dt; a window without the push balances with J = 0."""
    from harmonic_gait.robot.robotfile import load_robot

    z = np.load(series_file)
    t, com_x, fx = z["t"], z["com"][:, 0], z["foot_force"][:, :, 0].sum(axis=1)
    mass = float(load_robot().model.body_mass.sum())
    v = np.gradient(com_x, t)

    def balance(t0: float, t1: float) -> float:
        inside = (t >= t0) & (t <= t1)
        ground = float(np.sum(fx[inside][:-1] * np.diff(t[inside])))
        return mass * float(v[inside][-1] - v[inside][0]) - ground

    impulse = PUSH_FX * 0.1
    assert balance(PUSH_T - 0.05, PUSH_T + 0.15) == pytest.approx(impulse, rel=0.1)
    assert abs(balance(PUSH_T + 0.5, PUSH_T + 0.7)) < 0.1 * impulse


def _check_logged_cops_were_measured(
    logged: np.ndarray, log_t: np.ndarray, series_file: Path
) -> None:
    """Each CoP the stream's stabiliser logged (shape (n, 2, 2), NaN for an unloaded
    foot) is the CoP of a sensor reading the robot took, to the CSV's 7 digits:
    -tau_y / F_z, tau_x / F_z of its feet's six-axis sensors (whose frame is the sole's
    on the laboratory biped) at one of its logged steps. Those steps are in time order,
    and within the age limit (0.5 s) of the tick, give or take 0.1 s for the offset of
    the two clocks (the robot's starts when the first frame reaches it, and either side
    may run late on a busy machine)."""
    z = np.load(series_file)
    t, force, torque = z["t"], -z["ft_force"], -z["ft_torque"]  # ground on the foot
    fz = force[:, :, 2]
    contact_force = stabiliser_config(load_robot(None)).contact_force
    with np.errstate(divide="ignore", invalid="ignore"):
        ft_cop = np.stack([-torque[:, :, 1] / fz, torque[:, :, 0] / fz], axis=-1)
    ft_cop[~(fz > contact_force)] = np.nan
    previous = -np.inf
    for cop, when in zip(logged, log_t, strict=True):
        same = np.isclose(ft_cop, cop, rtol=1e-6, atol=1e-9, equal_nan=True).all(axis=(1, 2))
        rows = np.flatnonzero(same & (t >= previous) & (np.abs(t - when) <= 0.6))
        assert rows.size, f"the CoP logged at {when:.2f} s, {cop.tolist()}, was not measured"
        previous = t[rows[0]]


def test_a_port_in_use_names_the_socket_and_a_silent_streamer_ends_the_wait(
    monkeypatch, no_frozen_loop
) -> None:
    """...and the robot's loop runs with the set-up's heap frozen (docs/streaming.md §2),
    unfrozen again when it ends, here by the error."""
    import gc

    from harmonic_gait.realtime import asrobot
    from harmonic_gait.realtime.asrobot import NoFramesError, SimulatedRobot
    from harmonic_gait.realtime.streaming import frozen_loops

    frozen_in_loop = []
    play = asrobot._PlayLoop.run

    def probed(self, progress):
        frozen_in_loop.append(gc.get_freeze_count())
        return play(self, progress)

    monkeypatch.setattr(asrobot._PlayLoop, "run", probed)
    from harmonic_gait.sim.simulation import Simulator, standing_trajectory

    robot = load_robot(None)
    gait = scale_gait(load_preset("paper"), robot).gait
    gen = OnlineGenerator(gait, rate=RATE, solver=JointSolver(robot, gait.gait.k_h))
    sim = Simulator(robot)
    trajectory = standing_trajectory(robot, 0.1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"sensor_port = {port}: cannot bind"):
            StabilisedSource(gen, ConstantCorrector(), listen=("127.0.0.1", port))
        with pytest.raises(ConfigError, match=f"listen = {port}: cannot bind"):
            SimulatedRobot(
                sim, trajectory, listen=("127.0.0.1", port), sensors_to=("127.0.0.1", 9)
            )
    with (
        SimulatedRobot(
            sim, trajectory, listen=("127.0.0.1", 0), sensors_to=("127.0.0.1", 9),
            first_frame_timeout=0.2,
        ) as robot_side,
        pytest.raises(NoFramesError, match=r"no joint frame on 127\.0\.0\.1:\d+ within 0\.2 s"),
    ):  # fmt: skip
        robot_side.run()
    assert len(frozen_in_loop) == 1 and frozen_in_loop[0] > 0
    assert frozen_loops() == 0 and gc.get_freeze_count() == 0
