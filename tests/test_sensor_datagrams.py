"""Sensor datagrams (robot -> streamer) against the layout written here by hand from
docs/streaming.md section 6: ``<4sHHQQq`` header (magic, version, flags, seq, robot_ns,
frame_seq), 31 little-endian doubles (left force, left torque, right force, right torque,
IMU quaternion w x y z, IMU angular rate, 12 encoders), then the CRC-32 of everything
before it as a ``<I``; 284 bytes. Then the freshness rules of the gate and the hold-then-
decay of the correction, with times made by hand."""

from __future__ import annotations

import math
import re
import struct
import zlib

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.realtime.protocol import (
    ProtocolError,
    SensorDatagram,
    SensorDecoder,
    decode_sensors,
    encode_sensors,
)
from harmonic_gait.realtime.sensing import CorrectionHold, SensorGate

HEADER = struct.Struct("<4sHHQQq")
FLOATS = struct.Struct("<31d")
CRC = struct.Struct("<I")
SIZE = HEADER.size + FLOATS.size + CRC.size  # 32 + 248 + 4

FORCE = ((1.0, 2.0, 900.0), (-3.0, 4.0, 1200.0))
TORQUE = ((5.0, -6.0, 0.5), (7.0, 8.0, -0.25))
QUAT = (math.cos(0.05), 0.0, math.sin(0.05), 0.0)  # 0.1 rad about y
RATE = (0.01, -0.02, 0.03)
JOINTS = tuple(0.1 * (k + 1) for k in range(12))


def by_hand(
    seq: int = 7,
    robot_ns: int = 123_456_789,
    frame_seq: int = 41,
    *,
    magic: bytes = b"HGS1",
    version: int = 1,
    flags: int = 0,
    floats: tuple[float, ...] | None = None,
    crc: int | None = None,
) -> bytes:
    """A sensor datagram packed with ``struct`` alone, as a C robot controller would."""
    values = floats or (*FORCE[0], *TORQUE[0], *FORCE[1], *TORQUE[1], *QUAT, *RATE, *JOINTS)
    body = HEADER.pack(magic, version, flags, seq, robot_ns, frame_seq) + FLOATS.pack(*values)
    return body + CRC.pack(zlib.crc32(body) if crc is None else crc)


def sample(seq: int = 7, robot_ns: int = 123_456_789, frame_seq: int = 41) -> SensorDatagram:
    s = SensorDatagram.empty()
    s.seq, s.robot_ns, s.frame_seq = seq, robot_ns, frame_seq
    r = s.reading
    r.foot_force[:] = FORCE
    r.foot_torque[:] = TORQUE
    r.imu_quaternion[:] = QUAT
    r.imu_angular_velocity[:] = RATE
    r.joints[:] = JOINTS
    return s


def test_encoder_writes_the_documented_bytes_and_decoder_reads_them() -> None:
    assert SIZE == 284
    assert encode_sensors(sample()) == by_hand()
    got = decode_sensors(by_hand())
    assert (got.seq, got.robot_ns, got.frame_seq) == (7, 123_456_789, 41)
    r = got.reading
    assert r.t == pytest.approx(0.123456789)
    np.testing.assert_array_equal(r.foot_force, FORCE)
    np.testing.assert_array_equal(r.foot_torque, TORQUE)
    np.testing.assert_array_equal(r.imu_quaternion, QUAT)
    np.testing.assert_array_equal(r.imu_angular_velocity, RATE)
    np.testing.assert_array_equal(r.joints, JOINTS)
    assert decode_sensors(by_hand(frame_seq=-1)).frame_seq == -1  # no frame applied yet


def _nan_at(index: int) -> tuple[float, ...]:
    values = [*FORCE[0], *TORQUE[0], *FORCE[1], *TORQUE[1], *QUAT, *RATE, *JOINTS]
    values[index] = math.nan
    return tuple(values)


MALFORMED = [
    pytest.param(by_hand()[:-1], "283 bytes, expected 284", id="short"),
    pytest.param(by_hand() + b"\0", "285 bytes, expected 284", id="long"),
    pytest.param(by_hand(magic=b"HGF1"), "bad magic b'HGF1'", id="magic"),
    pytest.param(by_hand(version=2), "unsupported sensor version 2", id="version"),
    pytest.param(by_hand(flags=1), "unknown flag bits 0x0001", id="flags"),
    pytest.param(by_hand(crc=zlib.crc32(b"other")), "CRC-32", id="crc"),
    pytest.param(
        by_hand()[:100] + bytes([by_hand()[100] ^ 0x01]) + by_hand()[101:],
        "CRC-32",
        id="bit-flip",
    ),
    pytest.param(by_hand(floats=_nan_at(2)), "non-finite value nan at float 2", id="nan-force"),
    pytest.param(by_hand(floats=_nan_at(30)), "at float 30 (byte 272)", id="nan-encoder"),
    pytest.param(
        by_hand(
            floats=(*FORCE[0], *TORQUE[0], *FORCE[1], *TORQUE[1], 0.5, 0, 0, 0, *RATE, *JOINTS)
        ),
        "quaternion norm 0.5",
        id="quaternion",
    ),
    pytest.param(by_hand(frame_seq=-2), "frame_seq = -2", id="frame-seq"),
]


@pytest.mark.parametrize(("data", "message"), MALFORMED)
def test_malformed_datagrams_are_rejected_and_counted(data: bytes, message: str) -> None:
    decoder = SensorDecoder()
    decoder.decode(by_hand(seq=3))
    with pytest.raises(ProtocolError, match=re.escape(message)):
        decoder.decode(data)
    assert decoder.sample.seq == 3  # a rejected datagram changes nothing of the last one
    gate = SensorGate()
    assert gate.offer(data, 0) is None
    stats = gate.stats()
    assert (stats.received, stats.accepted, stats.malformed, stats.stale) == (1, 0, 1, 0)
    assert message.split(" (")[0] in stats.last_error


def test_stale_datagrams_old_sequence_or_older_than_the_age_limit() -> None:
    ms = 1_000_000
    gate = SensorGate(max_age_s=0.020, drift=0.0)
    # the robot's clock is 5 s behind the streamer's; one-way delays 1 ms, 31 ms, 1.5 ms
    clock_offset = 5_000 * ms
    assert gate.offer(by_hand(seq=0, robot_ns=10 * ms), 10 * ms + clock_offset + ms) is not None
    late = gate.offer(by_hand(seq=1, robot_ns=12 * ms), 12 * ms + clock_offset + 31 * ms)
    assert late is None  # 30 ms older than the fastest sample
    assert "is 30.000 ms old (limit 20 ms)" in gate.stats().last_error
    fresh = gate.offer(by_hand(seq=2, robot_ns=14 * ms), 14 * ms + clock_offset + ms + ms // 2)
    assert fresh is not None and fresh.seq == 2  # 0.5 ms older: accepted
    for seq in (2, 1):  # a duplicate, then one overtaken by a newer one
        assert gate.offer(by_hand(seq=seq, robot_ns=16 * ms), 16 * ms + clock_offset + ms) is None
        assert f"sensor seq {seq} not newer than 2" in gate.stats().last_error
    stats = gate.stats()
    assert (stats.received, stats.accepted, stats.malformed, stats.stale) == (5, 2, 0, 3)
    assert stats.age_max_s == pytest.approx(0.0005)


def test_the_age_follows_a_drifting_robot_clock_within_the_allowance() -> None:
    """A robot clock 50 ppm slow: after 1000 s its samples look 50 ms older than the first.
    With the 100 ppm allowance the base offset creeps after them (age 0); without, stale."""
    s = 1_000_000_000
    slow = 50e-6
    times = range(0, 1001, 10)  # one sample every 10 s
    for drift in (1e-4, 0.0):
        gate = SensorGate(max_age_s=0.020, drift=drift)
        accepted = {
            t: gate.offer(by_hand(seq=t, robot_ns=round(t * s * (1.0 - slow))), t * s) is not None
            for t in times
        }
        if drift:
            assert all(accepted.values())
        else:  # the age 50 ppm x t passes 20 ms at t = 400 s
            assert all(accepted[t] for t in times if t < 400)
            assert not any(accepted[t] for t in times if t > 400)


def test_hold_then_decay_formula() -> None:
    hold = CorrectionHold(hold_s=0.05, decay_s=0.2, n=3)
    assert hold.factor(0.0) == 0.0  # before any good correction: open loop
    c = np.array([0.01, -0.02, 0.03])
    np.testing.assert_array_equal(hold.fresh(c, 1.0), c)
    for t in (1.0, 1.02, 1.05):  # (at 1.05 both branches give c, to rounding)
        np.testing.assert_allclose(hold.held(t), c, rtol=1e-12)
    for t in (1.06, 1.25, 2.0):
        np.testing.assert_allclose(hold.held(t), c * math.exp(-(t - 1.05) / 0.2), rtol=1e-12)
    np.testing.assert_array_equal(hold.fresh(2 * c, 3.0), 2 * c)  # a new reading: no decay
    np.testing.assert_array_equal(hold.held(3.04), 2 * c)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"hold_s": -0.1}, "hold_s"),
        ({"decay_s": 0.0}, "decay_s"),
        ({"decay_s": math.inf}, "decay_s"),
    ],
)
def test_hold_options_are_checked(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as e:
        CorrectionHold(**kwargs)
    allowed = "a finite time >= 0 s" if field == "hold_s" else "a finite time > 0 s"
    value = next(iter(kwargs.values()))
    assert (e.value.source, e.value.field, e.value.value, e.value.allowed) == (
        "<library call>",
        field,
        value,
        allowed,
    )


def test_a_zero_hold_time_is_allowed_and_decays_at_once() -> None:
    hold = CorrectionHold(hold_s=0.0, decay_s=0.1, n=1)
    hold.fresh(np.array([1.0]), 2.0)
    assert hold.factor(2.0) == 1.0
    assert hold.factor(2.1) == pytest.approx(math.exp(-1.0), rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field", "value", "allowed"),
    [
        ({"max_age_s": 0.0}, "max_age_s", 0.0, "a finite time > 0 s"),
        ({"max_age_s": math.nan}, "max_age_s", math.nan, "a finite time > 0 s"),
        ({"drift": -1e-4}, "drift", -1e-4, ">= 0 s/s"),
        ({"drift": math.inf}, "drift", math.inf, ">= 0 s/s"),
    ],
)
def test_gate_options_are_checked(kwargs, field, value, allowed) -> None:
    with pytest.raises(ConfigError) as e:
        SensorGate(**kwargs)
    err = e.value
    assert (err.source, err.field, err.allowed) == ("<library call>", field, allowed)
    assert err.value == value or (math.isnan(value) and math.isnan(err.value))
    assert "\n" not in str(err)


def test_the_gate_counts_every_rejection_and_ages_at_the_limit() -> None:
    """Counters count (not flags); a datagram exactly at the age limit is accepted, one
    nanosecond older is stale; a restart after seq 1 is a restart; the base offset creeps
    by the drift allowance times the time since the previous datagram's receipt."""
    ms = 1_000_000
    gate = SensorGate(max_age_s=0.020, drift=0.0)
    for _ in range(2):
        assert gate.offer(b"junk", 0) is None
    assert gate.offer(by_hand(seq=0, robot_ns=0), 1 * ms) is not None
    assert gate.offer(by_hand(seq=1, robot_ns=2 * ms), 23 * ms) is not None  # 20 ms: the limit
    assert gate.offer(by_hand(seq=2, robot_ns=4 * ms), 25 * ms + 1) is None  # 20 ms + 1 ns
    assert gate.stats().age_max_s == pytest.approx(0.020)
    for _ in range(2):  # two restarts, each after seq 1
        assert gate.offer(by_hand(seq=0, robot_ns=0), 30 * ms) is not None
        assert gate.offer(by_hand(seq=1, robot_ns=1 * ms), 31 * ms) is not None
    stats = gate.stats()
    assert (stats.received, stats.accepted, stats.malformed, stats.stale, stats.restarts) == (
        9,
        6,
        2,
        1,
        2,
    )
    s = 1_000_000_000
    creep = SensorGate(max_age_s=0.020, drift=1e-6)
    assert creep.offer(by_hand(seq=0, robot_ns=0), 100 * s) is not None
    # 1 s later a sample 5 us older than the base, which crept by 1 us: 4 us old
    assert creep.offer(by_hand(seq=1, robot_ns=1 * s - 5_000), 101 * s) is not None
    assert creep.stats().age_max_s == pytest.approx(4e-6, rel=1e-9)


def test_encoder_refuses_what_does_not_fit_the_layout() -> None:
    for change, message in (
        (lambda s: setattr(s.reading, "joints", np.zeros(11)), "joints has shape (11,)"),
        (lambda s: setattr(s.reading, "foot_force", np.zeros(3)), "foot_force has shape (3,)"),
        (lambda s: setattr(s, "seq", -1), "seq = -1 does not fit a uint64"),
        (lambda s: setattr(s, "seq", 2**64), "does not fit a uint64"),
        (lambda s: setattr(s, "robot_ns", -5), "robot_ns = -5 does not fit a uint64"),
        (lambda s: setattr(s, "frame_seq", -2), "frame_seq = -2"),
    ):
        s = sample()
        change(s)
        with pytest.raises(ProtocolError, match=re.escape(message)):
            encode_sensors(s)
    edge = sample(seq=2**64 - 1, robot_ns=2**64 - 1, frame_seq=2**63 - 1)
    got = decode_sensors(encode_sensors(edge))
    assert (got.seq, got.robot_ns, got.frame_seq) == (2**64 - 1, 2**64 - 1, 2**63 - 1)


def test_a_restarted_robot_is_a_new_sensor_stream() -> None:
    """``seq`` 0 after a higher one: the robot restarted (its clock too, here 1000 s back);
    accepted, counted, and the age is measured from it afresh. A second seq 0 is stale."""
    ms = 1_000_000
    gate = SensorGate(max_age_s=0.020, drift=0.0)
    for seq in range(3):
        assert gate.offer(by_hand(seq=seq, robot_ns=(10 + seq) * ms), (11 + seq) * ms) is not None
    restart = 1_000_000 * ms  # the robot's clock starts again near 0
    assert gate.offer(by_hand(seq=0, robot_ns=5 * ms), restart + 6 * ms) is not None
    assert gate.offer(by_hand(seq=0, robot_ns=5 * ms), restart + 6 * ms) is None  # duplicate
    assert gate.offer(by_hand(seq=1, robot_ns=7 * ms), restart + 8 * ms + ms // 2) is not None
    late = gate.offer(by_hand(seq=2, robot_ns=9 * ms), restart + 10 * ms + 25 * ms)
    assert late is None and "is 25.000 ms old" in gate.stats().last_error
    stats = gate.stats()
    assert (stats.accepted, stats.stale, stats.restarts) == (5, 2, 1)
    assert stats.age_max_s == pytest.approx(0.0005)


def test_the_stabilised_source_checks_its_socket_and_passes_its_options_on() -> None:
    """In process, no robot: a bad port or a port in use is a one-line error naming
    ``sensor_port``; the gate and hold get the source's options; a generator without a
    joint solver has no plan for the stabiliser."""
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
    from harmonic_gait.realtime.sensing import OnlinePlan, StabilisedSource
    from harmonic_gait.robot.robotfile import load_robot
    from harmonic_gait.robot.scaling import scale_gait

    robot = load_robot(None)
    gait = scale_gait(load_preset("paper"), robot).gait
    gen = OnlineGenerator(gait, rate=500.0, solver=JointSolver(robot, gait.gait.k_h))
    never = None  # the corrector is not called before a sensor datagram arrives
    with pytest.raises(ConfigError) as e:
        StabilisedSource(gen, never, listen=("127.0.0.1", 70000))
    assert (e.value.field, e.value.value) == ("sensor_port", 70000)
    with StabilisedSource(
        gen, never, listen=("127.0.0.1", 0), max_age_s=0.5, drift=2e-4, hold_s=0.3, decay_s=0.7
    ) as source:
        assert (source.gate.max_age_ns, source.gate.drift) == (0.5e9, 2e-4)
        assert (source.hold.hold_s, source.hold.decay_s) == (0.3, 0.7)
        with pytest.raises(ConfigError) as e:
            StabilisedSource(gen, never, listen=source.address)
        assert e.value.field == "sensor_port" and "\n" not in str(e.value)
    source.close()  # a second close does nothing
    with pytest.raises(ConfigError) as e:
        source.fileno()
    assert (e.value.source, e.value.field, e.value.value, e.value.allowed) == (
        "<library call>",
        "sensor socket",
        "closed",
        "an open StabilisedSource",
    )
    bare = OnlineGenerator(gait, rate=500.0)
    with pytest.raises(ConfigError) as e:
        OnlinePlan(bare)
    assert (e.value.source, e.value.field, e.value.value, e.value.allowed) == (
        "<library call>",
        "generator",
        "without joints",
        "a generator with a JointSolver",
    )


def test_the_gate_summary_line() -> None:
    gate = SensorGate(max_age_s=0.020, drift=0.0)
    gate.offer(by_hand(seq=0, robot_ns=0), 1_000_000)
    gate.offer(by_hand(seq=1, robot_ns=1_000_000), 2_001_500)  # 1.5 us older
    gate.offer(b"x", 0)
    assert gate.stats().summary() == (
        "received=3 accepted=2 malformed=1 stale=0 restarts=0 age_max_us=1.5 "
        f"last_error={gate.stats().last_error!r}"
    )
    assert gate.stats().last_error != ""
