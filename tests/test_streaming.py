"""Tests of the real-time stream: wire format, commands, pacing, listener (loopback only)."""

from __future__ import annotations

import dataclasses
import errno
import gc
import itertools
import json
import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from unittest import mock

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError, UnreachablePoseError
from harmonic_gait.gait.pose import N_COMPONENTS
from harmonic_gait.realtime.protocol import (
    HEADER,
    MAGIC,
    SIZE_JOINTS,
    SIZE_NO_JOINTS,
    VERSION,
    Command,
    CommandError,
    FrameEncoder,
    ProtocolError,
    decode_frame,
    encode_frame,
    parse_command,
)
from harmonic_gait.realtime.streaming import (
    FrameSource,
    Listener,
    ListenStats,
    NsHistogram,
    StopReason,
    Streamer,
    StreamStats,
    frozen_heap,
    frozen_loops,
    listen,
    stream,
)

LOOPBACK = "127.0.0.1"


# -- a deterministic fake source ----------------------------------------------------------


def fake_pose(t: float, speed: float) -> np.ndarray:
    """Sinusoids of known phase; ``com_x`` (index 6) carries the current speed."""
    pose = 0.01 * np.sin(2.0 * math.pi * 0.5 * t + np.arange(N_COMPONENTS))
    pose[6] = speed
    return pose


def fake_joints(t: float) -> np.ndarray:
    return 0.1 * np.cos(2.0 * math.pi * 0.5 * t + np.arange(12))


class FakeSource:
    """Frames at ``rate`` from sinusoids; records commands; refuses negative values.

    ``stop`` makes it finish ``stop_after`` frames later (a stand-in for the stop
    module); ``stop_after=None`` ignores ``stop``.
    """

    def __init__(
        self,
        rate: float = 500.0,
        n_frames: int | None = None,
        joints: bool = True,
        stop_after: int | None = 25,
    ) -> None:
        self.dt = 1.0 / rate
        self.k = 0
        self.n_frames = n_frames
        self.joints = joints
        self.stop_after = stop_after
        self.commands: list[Command] = []
        self.speed = 0.08

    def next_frame(self):
        t = self.k * self.dt
        self.k += 1
        module = int(t // 1.0)
        side = 1 if module % 2 == 0 else -1
        joints = fake_joints(t) if self.joints else None
        return t, module, side, fake_pose(t, self.speed), joints

    def command(self, cmd: Command) -> None:
        if cmd.value is not None and cmd.value < 0:
            raise ConfigError("<command>", cmd.name, cmd.value, ">= 0")
        self.commands.append(cmd)
        if cmd.name == "speed":
            self.speed = cmd.value
        if cmd.name == "stop" and self.stop_after is not None:
            self.n_frames = self.k + self.stop_after

    @property
    def finished(self) -> bool:
        return self.n_frames is not None and self.k >= self.n_frames


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def test_fake_source_satisfies_the_protocol():
    assert isinstance(FakeSource(), FrameSource)


# -- wire format ---------------------------------------------------------------------------


def test_layout_matches_the_documented_offsets():
    pose = np.arange(11.0) + 0.5
    joints = -np.arange(12.0)
    data = encode_frame(2**40 + 7, 12.25, -3, -1, pose, joints, send_ns=123456789)
    assert len(data) == SIZE_JOINTS == 224
    assert HEADER.size == 40
    # Read each field at the offset docs/streaming.md gives, independently of the decoder.
    assert data[0:4] == b"HGF1"
    assert struct.unpack_from("<H", data, 4)[0] == 1
    assert struct.unpack_from("<H", data, 6)[0] == 1
    assert struct.unpack_from("<Q", data, 8)[0] == 2**40 + 7
    assert struct.unpack_from("<Q", data, 16)[0] == 123456789
    assert struct.unpack_from("<d", data, 24)[0] == 12.25
    assert struct.unpack_from("<i", data, 32)[0] == -3
    assert struct.unpack_from("<b", data, 36)[0] == -1
    assert data[37:40] == b"\0\0\0"
    assert struct.unpack_from("<11d", data, 40) == tuple(pose)
    assert struct.unpack_from("<12d", data, 128) == tuple(joints)
    short = encode_frame(0, 0.0, 0, 1, pose)
    assert len(short) == SIZE_NO_JOINTS == 128
    assert struct.unpack_from("<H", short, 6)[0] == 0


@pytest.mark.parametrize("with_joints", [True, False])
def test_round_trip(with_joints):
    pose = np.array([0.1, -0.2, 0.04, 0.0, 1e-9, -3.0, 0.4, -0.145, 0.05, 0.0, math.pi])
    joints = np.linspace(-1.0, 1.0, 12) if with_joints else None
    data = encode_frame(2**64 - 1, 1234.5678, 2**31 - 1, -1, pose, joints, send_ns=2**63)
    frame = decode_frame(data)
    assert (frame.seq, frame.send_ns, frame.t) == (2**64 - 1, 2**63, 1234.5678)
    assert (frame.module, frame.swing_side, frame.version) == (2**31 - 1, -1, VERSION)
    np.testing.assert_array_equal(frame.pose, pose)
    if with_joints:
        np.testing.assert_array_equal(frame.joints, joints)
    else:
        assert frame.joints is None


def test_encoder_reuses_its_buffer_and_stamp_patches_only_send_ns():
    enc = FrameEncoder()
    pose = fake_pose(0.3, 0.1)
    a = enc.encode(5, 0.3, 1, 1, pose, fake_joints(0.3))
    before = bytes(a)
    enc.stamp(987654321)
    after = bytes(a)
    assert after[16:24] == struct.pack("<Q", 987654321)
    assert before[:16] == after[:16] and before[24:] == after[24:]
    b = enc.encode(6, 0.4, 1, 1, pose, None)
    assert b.obj is a.obj  # same underlying bytearray, no per-tick buffer
    assert decode_frame(b).seq == 6 and decode_frame(b).joints is None


def _datagram(**fields):
    values = dict(magic=MAGIC, version=VERSION, flags=0, seq=1, send_ns=0, t=0.0, module=0, side=1)
    values.update(fields)
    head = HEADER.pack(*values.values())
    return head + bytes(8 * 11)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"", "shorter than the 40-byte header"),
        (b"HGF1" + bytes(20), "shorter than the 40-byte header"),
        (_datagram(magic=b"XXXX"), r"bad magic b'XXXX' \(expected b'HGF1'\)"),
        (_datagram(version=2), "unsupported version 2"),
        (_datagram(flags=0x0004), "unknown flag bits 0x0004"),
        (_datagram()[:-1], "datagram of 127 bytes, expected 128"),
        (_datagram() + b"\0", "datagram of 129 bytes, expected 128"),
        (_datagram(flags=1), "datagram of 128 bytes, expected 224 .with joints"),
        (_datagram(side=0), r"swing_side = 0, expected \+1"),
    ],
)
def test_decoder_rejects_bad_datagrams(data, match):
    with pytest.raises(ProtocolError, match=match):
        decode_frame(data)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(pose=np.zeros(10)), r"pose has shape \(10,\), expected \(11,\)"),
        (dict(pose=[0.0] * 11), "pose has shape list"),
        (dict(joints=np.zeros((2, 6))), r"joints has shape \(2, 6\)"),
        (dict(swing_side=0), "swing_side = 0"),
        (dict(module=2**31), "does not fit an int32"),
        (dict(seq=-1), "does not fit a uint64"),
    ],
)
def test_encoder_rejects_bad_frames(kwargs, match):
    args = dict(seq=0, t=0.0, module=0, swing_side=1, pose=np.zeros(11), joints=None)
    args.update(kwargs)
    with pytest.raises(ProtocolError, match=match):
        FrameEncoder().encode(**args)


# -- command parsing -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("speed 0.1", Command("speed", 0.1)),
        ("  STEP_LENGTH   0.3 \n", Command("step_length", 0.3)),
        (b"lift_height 5e-2\r\n", Command("lift_height", 0.05)),
        ("turn -0.1", Command("turn", -0.1)),
        ("start", Command("start")),
        ("stop", Command("stop")),
        ("stats", Command("stats")),
        ("ping", Command("ping")),
        ('{"cmd": "speed", "value": 0.1}', Command("speed", 0.1)),
        ('{"cmd": "turn", "value": "0.2"}', Command("turn", 0.2)),
        ('{"cmd": "stop"}', Command("stop")),
    ],
)
def test_parse_command(line, expected):
    assert parse_command(line) == expected


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("", "empty command; valid: speed, step_length"),
        ("fly 3", "unknown command 'fly'; valid: speed"),
        ("speed", r"speed needs a value \(mean walking speed in \[m/s\]\)"),
        ("speed fast", "speed: value 'fast' is not a number"),
        ("speed nan", "is not a number"),
        ("speed 1_0", "is not a number"),
        ("speed 1e999", "is not finite"),
        ("speed infinity", "is not a number"),
        ("speed 0.1 0.2", "too many words"),
        ("stop now", "stop takes no value"),
        (b"\xff\xfe", "not UTF-8"),
        ("x" * 600, "at most 512"),
        ("{bad json", "bad JSON command"),
        ("[1, 2]", "unknown command"),
        ('{"value": 1}', 'string "cmd" field'),
        ('{"cmd": "speed", "value": true}', "is not a number"),
        ('{"cmd": "speed", "value": 1, "x": 2}', "unknown fields"),
        ('{"cmd": "ping", "value": 1}', "ping takes no value"),
    ],
)
def test_parse_command_rejects(line, match):
    with pytest.raises(CommandError, match=match):
        parse_command(line)


# -- statistics ----------------------------------------------------------------------------


def test_histogram_percentiles_match_numpy_reference():
    rng = np.random.default_rng(7)
    values = np.concatenate([rng.exponential(30_000.0, 5000), rng.uniform(0, 2e6, 50)]).astype(
        np.int64
    )
    hist = NsHistogram(resolution_ns=1_000)
    for v in values:
        hist.add(int(v))
    for q in (1, 50, 90, 99, 99.9, 100):
        ref = np.percentile(values, q, method="inverted_cdf")
        assert abs(hist.percentile(q) - ref) <= 1_000, q
    assert (hist.count, hist.min_ns, hist.max_ns) == (len(values), values.min(), values.max())
    assert hist.mean_ns == pytest.approx(values.mean())


def test_histogram_overflow_and_empty():
    hist = NsHistogram(resolution_ns=1_000, range_ns=10_000)
    assert hist.percentile(50) == 0.0
    for v in (1_000, 2_000, 5_000_000):
        hist.add(v)
    assert hist.percentile(100) == 5_000_000
    assert hist.percentile(50) == pytest.approx(2_500)


def test_stats_lines_print_every_field_in_its_unit() -> None:
    """The ``stats`` reply and the listener's summary, written out by hand: floats with
    three decimals, ``*_s`` fields in microseconds with one, enums by value, strings
    quoted, the streamer's miss threshold left out."""
    stats = StreamStats(
        rate_hz=500.0,
        ticks=7,
        duration_s=0.012,
        achieved_rate_hz=500.25,
        misses=1,
        miss_threshold_s=0.001,
        jitter_p50_s=2.5e-6,
        jitter_p99_s=1.25e-5,
        jitter_max_s=4e-5,
        source_mean_s=3e-6,
        source_max_s=9e-6,
        send_path_mean_s=1e-6,
        send_path_max_s=2e-6,
        send_errors=2,
        commands_ok=3,
        commands_refused=4,
        commands_malformed=5,
        realtime=True,
        stop_reason=StopReason.STOP_COMMAND,
    )
    assert stats.summary() == (
        "rate_hz=500.000 ticks=7 duration_us=12000.0 achieved_rate_hz=500.250 misses=1 "
        "jitter_p50_us=2.5 jitter_p99_us=12.5 jitter_max_us=40.0 source_mean_us=3.0 "
        "source_max_us=9.0 send_path_mean_us=1.0 send_path_max_us=2.0 send_errors=2 "
        "commands_ok=3 commands_refused=4 commands_malformed=5 realtime=True "
        "stop_reason=stop_command"
    )
    assert stats.miss_ratio == 1 / 7
    assert dataclasses.replace(stats, ticks=0).miss_ratio == 0.0
    heard = ListenStats(
        received=3,
        bad=1,
        lost=0,
        reordered=0,
        duplicates=0,
        restarts=0,
        joints_frames=3,
        first_seq=0,
        last_seq=2,
        duration_s=0.004,
        rate_hz=500.0,
        latency_p50_s=5e-5,
        latency_p99_s=6e-5,
        latency_max_s=7e-5,
        interarrival_mean_s=0.002,
        interarrival_std_s=1e-7,
        jitter_s=3e-7,
        last_error="frame too short",
    )
    assert heard.summary() == (
        "received=3 bad=1 lost=0 reordered=0 duplicates=0 restarts=0 joints_frames=3 "
        "first_seq=0 last_seq=2 duration_us=4000.0 rate_hz=500.000 latency_p50_us=50.0 "
        "latency_p99_us=60.0 latency_max_us=70.0 interarrival_mean_us=2000.0 "
        "interarrival_std_us=0.1 jitter_us=0.3 last_error='frame too short'"
    )


# -- listener accounting -------------------------------------------------------------------


def _run_listener_in_thread(listener: Listener, **kwargs):
    box: dict[str, ListenStats] = {}
    thread = threading.Thread(target=lambda: box.setdefault("stats", listener.run(**kwargs)))
    thread.start()
    return thread, box


def test_listener_counts_loss_reordering_duplicates_and_bad_datagrams():
    pose = fake_pose(0.0, 0.1)
    frames = []
    with Listener(0) as listener, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        thread, box = _run_listener_in_thread(
            listener,
            duration=5.0,
            idle_timeout=0.5,
            expect_joints=True,
            report_every=None,
            on_frame=lambda f, _: frames.append(f.seq),
        )
        for seq in (0, 1, 3, 2, 2, 6):
            tx.sendto(
                encode_frame(seq, seq * 0.002, 0, 1, pose, fake_joints(0.0)), listener.address
            )
        tx.sendto(b"HGF1 garbage", listener.address)
        tx.sendto(encode_frame(7, 0.014, 0, 1, pose, None), listener.address)  # no joints
        tx.sendto(encode_frame(0, 0.0, 0, 1, pose, fake_joints(0.0)), listener.address)
        thread.join(timeout=10.0)
    assert not thread.is_alive()
    st = box["stats"]
    assert frames == [0, 1, 3, 2, 2, 6, 0]
    assert (st.received, st.lost, st.reordered, st.duplicates) == (7, 2, 1, 1)  # 4, 5 lost
    assert (st.bad, st.restarts, st.first_seq, st.last_seq) == (2, 1, 0, 0)
    assert "has no joints" in st.last_error


def test_listen_prints_periodic_and_final_summaries():
    lines: list[str] = []
    st = listen(free_udp_port(), duration=0.35, report_every=0.1, out=lines.append)
    assert st.received == 0
    assert len(lines) >= 3
    assert lines[-1].startswith("listen: final: received=0 bad=0 lost=0")


# -- streaming -----------------------------------------------------------------------------

_LISTENER_PROCESS = """
import dataclasses, json, sys
from harmonic_gait.realtime.streaming import Listener
with Listener(0, host="127.0.0.1") as listener:
    print(listener.address[1], flush=True)
    stats = listener.run(duration=float(sys.argv[1]), idle_timeout=1.0, expect_joints=True,
                         report_every=None)
print(json.dumps(dataclasses.asdict(stats)), flush=True)
"""


def _stream_to_listener_process(rate: float, duration: float):
    proc = subprocess.Popen(
        [sys.executable, "-c", _LISTENER_PROCESS, str(duration + 10.0)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        port = int(proc.stdout.readline())
        stats = stream(FakeSource(rate), LOOPBACK, port, rate, duration=duration, realtime=True)
        out, _ = proc.communicate(timeout=20.0)
    finally:
        proc.kill()
        proc.wait()
    return stats, ListenStats(**json.loads(out.strip().splitlines()[-1]))


def test_500hz_stream_with_joints_loses_nothing():
    """Issue 7 at 500 Hz with joints, to a listener in another process: every frame
    arrives once, in order, as one stream. The timing targets (misses, p99 jitter)
    depend on the machine's load: they are measured by benchmarks/bench_stream.py."""
    rate, duration = 500.0, 3.0
    stats, heard = _stream_to_listener_process(rate, duration)
    assert stats.stop_reason is StopReason.DURATION
    assert stats.ticks == 1500 and stats.send_errors == 0  # ceil(duration * rate)
    assert heard.received == stats.ticks, heard.summary()
    assert (heard.lost, heard.reordered, heard.duplicates, heard.bad) == (0, 0, 0, 0)
    assert (heard.restarts, heard.first_seq, heard.last_seq) == (0, 0, stats.ticks - 1)
    assert heard.joints_frames == heard.received


def _command_client(address):
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(30.0)  # a deadline for each reply, not a wait

    def ask(payload: bytes | str, n_replies: int = 1) -> list[str]:
        client.sendto(payload.encode() if isinstance(payload, str) else payload, address)
        return [client.recv(4096).decode().rstrip("\n") for _ in range(n_replies)]

    return client, ask


def test_commands_reach_the_source_bad_ones_are_answered_and_stop_ends_the_stream():
    rate = 200.0
    source = FakeSource(rate)
    received: list[tuple[int, float]] = []
    with (
        Listener(0) as listener,
        Streamer(source, LOOPBACK, listener.address[1], rate, command_port=0) as streamer,
    ):
        l_thread, l_box = _run_listener_in_thread(
            listener,
            duration=15.0,
            idle_timeout=1.0,
            report_every=None,
            on_frame=lambda f, _: received.append((f.seq, f.pose[6])),
        )
        s_box = {}
        s_thread = threading.Thread(
            target=lambda: s_box.setdefault("stats", streamer.run(duration=10.0))
        )
        s_thread.start()
        client, ask = _command_client(streamer.command_address)
        with client:
            assert ask("ping") == ["ok pong"]
            assert ask("speed 0.25") == ["ok speed 0.25"]
            assert ask('{"cmd": "turn", "value": 0.1}') == ["ok turn 0.1"]
            assert ask("step_length 0.3\nlift_height 0.05\n", 2) == [
                "ok step_length 0.3",
                "ok lift_height 0.05",
            ]
            assert ask("speed fast")[0].startswith("error speed: value 'fast' is not a number")
            assert ask("jump")[0].startswith("error unknown command 'jump'; valid:")
            assert ask(b"\xff\x00garbage")[0] == "error command is not UTF-8 text"
            assert ask("{not json")[0].startswith("error bad JSON command")
            refused = ask("step_length -1")[0]
            assert refused == "error step_length refused: <command>: step_length = -1.0: >= 0"
            stats_reply = ask("stats")[0]
            assert stats_reply.startswith("ok stats rate_hz=200.000 ticks=")
            assert "commands_malformed=4" in stats_reply and "commands_refused=1" in stats_reply
            n_before_stop = len(received)
            deadline = time.monotonic() + 30.0
            while len(received) < n_before_stop + 20:  # the stream goes on after them
                assert time.monotonic() < deadline, "the stream stopped after bad commands"
                time.sleep(0.005)
            stop_reply = ask("stop")[0]
            assert stop_reply == "ok stop when the source finishes; send stop again to end now"
            s_thread.join(timeout=3.0)
        assert not s_thread.is_alive()
        l_thread.join(timeout=5.0)
        assert not l_thread.is_alive()

    stats = s_box["stats"]
    assert stats.stop_reason is StopReason.STOP_COMMAND
    assert (stats.commands_ok, stats.commands_refused, stats.commands_malformed) == (7, 1, 4)
    assert source.commands == [
        Command("speed", 0.25),
        Command("turn", 0.1),
        Command("step_length", 0.3),
        Command("lift_height", 0.05),
        Command("stop"),
    ]
    assert stats.ticks == source.n_frames  # streamed until the source finished its stop
    heard = l_box["stats"]
    assert heard.received == stats.ticks and heard.lost == 0
    assert heard.last_seq == stats.ticks - 1
    speeds = [speed for _, speed in received]
    assert speeds[0] == 0.08 and speeds[-1] == 0.25  # the command changed what was sent
    assert speeds == sorted(speeds)  # one switch, never back


def _streamer_in_thread(streamer: Streamer, duration: float = 10.0):
    box = {}
    thread = threading.Thread(
        target=lambda: box.setdefault("stats", streamer.run(duration=duration))
    )
    thread.start()
    return thread, box


@pytest.mark.parametrize("graceful", [True, False])
def test_second_stop_or_non_graceful_stop_ends_the_stream_at_once(graceful):
    source = FakeSource(500.0, stop_after=None)  # keeps walking after "stop"
    with Streamer(
        source, LOOPBACK, free_udp_port(), 500.0, command_port=0, graceful_stop=graceful
    ) as streamer:
        thread, box = _streamer_in_thread(streamer)
        client, ask = _command_client(streamer.command_address)
        with client:
            if graceful:
                assert ask("stop")[0].startswith("ok stop when the source finishes")
                k_stopped, deadline = source.k, time.monotonic() + 30.0
                while source.k < k_stopped + 25:  # the walk goes on: 50 ms more of ticks
                    assert time.monotonic() < deadline, "the stream ended at the first stop"
                    time.sleep(0.001)
                assert thread.is_alive()
            reply = ask("stop")[0]
        thread.join(timeout=3.0)
    assert not thread.is_alive()
    assert reply.startswith("ok stop after seq ")
    stats = box["stats"]
    assert stats.stop_reason is StopReason.STOP_COMMAND
    assert stats.ticks == int(reply.split()[-1]) + 1
    assert source.commands == [Command("stop")]


def test_online_generator_is_a_frame_source_and_acks_reach_the_client():
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.realtime.online import OnlineGenerator

    gen = OnlineGenerator(load_preset("paper"), rate=500.0)
    assert isinstance(gen, FrameSource)
    gen.request("start")
    with Streamer(gen, LOOPBACK, free_udp_port(), 500.0, command_port=0) as streamer, gen:
        thread, box = _streamer_in_thread(streamer)
        client, ask = _command_client(streamer.command_address)
        with client:
            ok = ask("speed 0.1")[0]
            bad = ask("turn 2")[0]
            streamer.request_stop()
        thread.join(timeout=10.0)
    assert ok == "ok speed 0.1: speed = 0.1 from the next module"
    assert bad.startswith("error turn refused:")
    assert "gait.turn_per_step = 2.0: Input should be less than or equal to 1" in bad
    stats = box["stats"]
    assert (stats.commands_ok, stats.commands_refused) == (1, 1)
    assert gen.time == pytest.approx(stats.ticks / 500.0)  # one tick per frame sent
    # the accepted speed walks from the next module on; the refused turn never
    while gen.tick().module < 1:
        pass
    assert gen.modules[0].duration < 5.0 + 1e-9 and stats.ticks < 5.0 * 500
    assert gen.modules[1].duration == pytest.approx(0.4 / 0.1)  # L / v
    assert gen.modules[1].heading == 0.0


# The frame header as docs/streaming.md section 1 lays it out, written here independently
# of harmonic_gait.realtime.protocol: magic, version, flags, seq, send_ns, t, module,
# swing_side, 3 padding bytes.
DOCUMENTED_HEADER = "<4sHHQQdib3x"


def _receive_raw(rx: socket.socket, n: int) -> list[bytes]:
    """``n`` datagrams from ``rx`` (its timeout is the deadline of each one)."""
    return [rx.recv(512) for _ in range(n)]


def test_sequence_numbers_count_up_and_the_listener_agrees_with_an_independent_receiver():
    rate = 500.0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        rx.bind((LOOPBACK, 0))
        rx.settimeout(10.0)
        datagrams = []
        for _ in range(2):  # two streams one after the other: one restart
            stats = stream(FakeSource(rate, n_frames=300), LOOPBACK, rx.getsockname()[1], rate)
            assert (stats.ticks, stats.send_errors) == (300, 0)
            datagrams += _receive_raw(rx, stats.ticks)
    seqs = [struct.unpack_from(DOCUMENTED_HEADER, d)[3] for d in datagrams]
    times = [struct.unpack_from(DOCUMENTED_HEADER, d)[5] for d in datagrams]
    assert seqs == list(range(300)) * 2  # 0, 1, 2, ... per stream
    np.testing.assert_allclose(times, [k / rate for k in range(300)] * 2, rtol=0, atol=1e-12)
    restarts = sum(1 for a, b in itertools.pairwise(seqs) if b == 0 and a != 0)
    assert restarts == 1

    with Listener(0) as listener, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        thread, box = _run_listener_in_thread(
            listener, duration=30.0, max_frames=len(datagrams), report_every=None
        )
        for d in datagrams:
            tx.sendto(d, listener.address)
        thread.join(timeout=30.0)
    assert not thread.is_alive()
    heard = box["stats"]
    assert heard.received == len(datagrams) == 600
    assert heard.restarts == restarts
    assert (heard.lost, heard.reordered, heard.duplicates, heard.bad) == (0, 0, 0, 0)
    assert (heard.first_seq, heard.last_seq) == (0, seqs[-1])


def test_a_slow_check_never_makes_a_tick_late_and_its_reply_comes_later():
    """A source whose verdict comes from another thread: the streamer ticks on and
    answers when the verdict is known (docs/streaming.md section 3)."""
    from concurrent.futures import Future

    class DeferredSource(FakeSource):
        def __init__(self) -> None:
            super().__init__(500.0, stop_after=None)
            self.verdicts: list[Future] = []

        def command(self, cmd: Command):
            verdict: Future = Future()
            self.verdicts.append(verdict)
            return verdict

    source = DeferredSource()
    with Streamer(source, LOOPBACK, free_udp_port(), 500.0, command_port=0) as streamer:
        thread, box = _streamer_in_thread(streamer)
        client, ask = _command_client(streamer.command_address)
        with client:
            client.sendto(b"speed 0.1\nturn 0.3\n", streamer.command_address)
            deadline = time.monotonic() + 30.0
            while len(source.verdicts) < 2:
                assert time.monotonic() < deadline
                time.sleep(0.001)
            k_asked = source.k
            assert ask("ping") == ["ok pong"]  # answered while the verdicts are pending
            while source.k < k_asked + 100:  # 0.2 s of ticks with the verdicts pending
                assert time.monotonic() < deadline
                time.sleep(0.001)
            source.verdicts[1].set_exception(ConfigError("<command>", "turn", 0.3, "no"))
            source.verdicts[0].set_result("from the next module")
            replies = [client.recv(4096).decode().rstrip("\n") for _ in range(2)]
            streamer.request_stop()
        thread.join(timeout=10.0)
    assert sorted(replies) == [
        "error turn refused: <command>: turn = 0.3: no",
        "ok speed 0.1: from the next module",
    ]
    stats = box["stats"]
    assert (stats.commands_ok, stats.commands_refused) == (2, 1)  # ping, speed; turn


def test_stream_ends_when_the_source_is_finished_even_without_a_listener():
    source = FakeSource(1000.0, n_frames=50, joints=False)
    with Streamer(source, LOOPBACK, free_udp_port(), 1000.0) as streamer:
        stats = streamer.run(duration=5.0)
    assert stats.stop_reason is StopReason.FINISHED
    assert stats.ticks == 50  # ICMP "port unreachable" only counts as send errors
    assert stats.send_errors <= stats.ticks


def _tracked(obj) -> bool:
    """``obj`` is among the objects a collection scans (not frozen)."""
    return any(o is obj for o in gc.get_objects())


def test_frozen_heap_keeps_the_collector_off_the_setup_and_still_collects_the_loops_cycles(
    no_frozen_loop,
):
    """Inside: an object of the set-up is out of every collection's scan (frozen), one
    made inside is scanned, and a reference cycle made inside is still collected; nested,
    the inner exit keeps the freeze; after the outer exit the set-up is scanned again."""
    setup = {"made": ["before the loop"]}
    assert _tracked(setup)
    with frozen_heap():
        assert not _tracked(setup) and frozen_loops() == 1
        inside = {"made": ["in the loop"]}
        assert _tracked(inside)
        with frozen_heap():
            assert not _tracked(inside)  # a nested loop freezes its own set-up
        assert not _tracked(setup)  # the inner loop's end keeps the outer's freeze
        cycle: list[object] = []
        cycle.append(cycle)
        del cycle
        assert gc.collect() >= 1  # the loop's own garbage is collected
    assert _tracked(setup) and _tracked(inside) and frozen_loops() == 0


def test_the_stream_loop_runs_with_the_setup_frozen(no_frozen_loop):
    """Seen from the source, every tick runs inside :func:`frozen_heap`; the heap is
    unfrozen after the run."""
    counts = []

    class Recording(FakeSource):
        def next_frame(self):
            counts.append(gc.get_freeze_count())
            return super().next_frame()

    with Streamer(
        Recording(1000.0, n_frames=20, joints=False), LOOPBACK, free_udp_port(), 1000.0
    ) as streamer:
        stats = streamer.run(duration=5.0)
    assert stats.ticks == 20 and len(counts) == 20
    assert min(counts) > 0
    assert frozen_loops() == 0 and gc.get_freeze_count() == 0


def test_request_stop_from_another_thread_and_progress():
    # another thread asks the stream to stop once the progress callback has reported three
    # snapshots (a condition, not a clock): the stream ends with that reason, long before
    # its 10 s, and after every tick the snapshots counted
    snapshots = []
    seen_three = threading.Event()

    def progress(snapshot):
        snapshots.append(snapshot)
        if len(snapshots) == 3:
            seen_three.set()

    with Streamer(
        FakeSource(500.0),
        LOOPBACK,
        free_udp_port(),
        500.0,
        progress=progress,
        progress_every=0.05,
    ) as streamer:

        def stop_after_three_snapshots():
            if seen_three.wait(timeout=60.0):
                streamer.request_stop()

        stopper = threading.Thread(target=stop_after_three_snapshots)
        stopper.start()
        stats = streamer.run(duration=10.0)
        stopper.join()
    assert seen_three.is_set()
    assert stats.stop_reason is StopReason.STOP_REQUESTED
    assert snapshots[2].ticks <= stats.ticks < 10.0 * 500
    assert all(s.stop_reason is None for s in snapshots)
    assert [s.ticks for s in snapshots] == sorted(s.ticks for s in snapshots)
    assert snapshots[-1].ticks <= stats.ticks


def test_source_errors_end_the_stream_with_the_error():
    class Unreachable(FakeSource):
        def next_frame(self):
            if self.k == 10:
                raise UnreachablePoseError(0.02, "swing foot", 0.3)
            return super().next_frame()

    class WrongShape(FakeSource):
        def next_frame(self):
            return 0.0, 0, 1, np.zeros(10), None

    with (
        Streamer(Unreachable(), LOOPBACK, free_udp_port(), 1000.0) as streamer,
        pytest.raises(UnreachablePoseError, match="cannot reach swing foot"),
    ):
        streamer.run(duration=1.0)
    with (
        Streamer(WrongShape(), LOOPBACK, free_udp_port(), 1000.0) as streamer,
        pytest.raises(ProtocolError, match="pose has shape"),
    ):
        streamer.run(duration=1.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(rate=0.0), "rate = 0.0: a frame rate in (0, 10000] Hz"),
        (dict(rate=-5.0), "rate = -5.0: a frame rate in (0, 10000] Hz"),
        (dict(rate=math.inf), "rate = inf: a frame rate in (0, 10000] Hz"),
        (dict(rate=1e6), "rate = 1000000.0: a frame rate in (0, 10000] Hz"),
        (dict(rate="fast"), "rate = 'fast': a frame rate in (0, 10000] Hz"),
        (dict(port=0), "port = 0: an integer port in 1-65535"),
        (dict(port=70000), "port = 70000: an integer port in 1-65535"),
        (dict(port=True), "port = True: an integer port in 1-65535"),
        (dict(port=80.0), "port = 80.0: an integer port in 1-65535"),
        (dict(command_port=-1), "command_port = -1: an integer port in 0-65535"),
        (dict(command_port=65536), "command_port = 65536: an integer port in 0-65535"),
        (dict(spin_s=0.01), "spin_s = 0.01: in [0, period = 0.002 s)"),
        (dict(spin_s=0.002), "spin_s = 0.002: in [0, period = 0.002 s)"),
        (dict(spin_s=-1e-6), "spin_s = -1e-06: in [0, period = 0.002 s)"),
        (dict(spin_s=math.nan), "spin_s = nan: in [0, period = 0.002 s)"),
        (dict(miss_fraction=0.0), "miss_fraction = 0.0: > 0"),
        (dict(miss_fraction=math.inf), "miss_fraction = inf: > 0"),
        (dict(realtime_priority=0), "realtime_priority = 0: an integer in [1, 99]"),
        (dict(realtime_priority=100), "realtime_priority = 100: an integer in [1, 99]"),
        (dict(realtime_priority=5.0), "realtime_priority = 5.0: an integer in [1, 99]"),
        (dict(progress_every=0.0), "progress_every = 0.0: a finite time > 0 s"),
        (dict(host="nohost.invalid"), "host = 'nohost.invalid': not a known host"),
        (dict(command_port=0, command_host="nohost.invalid"), "host = 'nohost.invalid': "),
    ],
)
def test_streamer_rejects_bad_options(kwargs, message):
    args = dict(source=FakeSource(), host=LOOPBACK, port=9, rate=500.0)
    args.update(kwargs)
    with pytest.raises(ConfigError) as err:
        Streamer(**args)
    assert str(err.value).startswith(f"<library call>: {message}")


def test_streamer_keeps_its_settings_and_resolves_its_addresses() -> None:
    with Streamer(
        FakeSource(), "localhost", 9, 250.0, command_port=0, command_host="localhost",
        spin_s=0.001, miss_fraction=0.3, progress_every=2.5, realtime_priority=20,
    ) as streamer:  # fmt: skip
        assert streamer.destination == (LOOPBACK, 9)
        assert streamer.command_address[0] == LOOPBACK and streamer.command_address[1] > 0
        assert (streamer.rate, streamer.period_ns, streamer.spin_ns) == (250.0, 4e6, 1_000_000)
        assert streamer.miss_ns == pytest.approx(0.3 * 4e6)
        assert streamer.stats().miss_threshold_s == pytest.approx(0.0012)
        assert (streamer.progress_every_ns, streamer.realtime_priority) == (2_500_000_000, 20)
        assert streamer.realtime is False and streamer.graceful_stop is True
        assert streamer.stats() == StreamStats(
            rate_hz=250.0, ticks=0, duration_s=0.0, achieved_rate_hz=0.0, misses=0,
            miss_threshold_s=streamer.miss_ns / 1e9, jitter_p50_s=0.0, jitter_p99_s=0.0,
            jitter_max_s=0.0, source_mean_s=0.0, source_max_s=0.0, send_path_mean_s=0.0,
            send_path_max_s=0.0, send_errors=0, commands_ok=0, commands_refused=0,
            commands_malformed=0, realtime=False, stop_reason=None,
        )  # fmt: skip
    with Streamer(FakeSource(), LOOPBACK, 9, 500.0) as plain:
        assert plain.command_address is None and plain.spin_ns == 500_000


def test_sockets_are_closed_by_the_context_manager():
    with Streamer(FakeSource(), LOOPBACK, 9, 500.0, command_port=0) as streamer:
        address = streamer.command_address
    assert streamer.command_address is None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(address)  # the port is free again


_UNPRIVILEGED_STREAM = """
import os, resource, warnings
import numpy as np
from harmonic_gait.realtime.streaming import Streamer

class Three:
    k = 0
    def next_frame(self):
        self.k += 1
        return self.k / 500, 0, 1, np.zeros(11), None
    def command(self, cmd):
        return None
    @property
    def finished(self):
        return self.k >= 3

with Streamer(Three(), "127.0.0.1", 9, 500.0, realtime=True) as streamer:
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))  # no rtprio allowance
    if os.geteuid() == 0:  # root may always use SCHED_FIFO: become nobody
        os.setgid(65534)
        os.setuid(65534)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stats = streamer.run()
print(stats.realtime, stats.ticks)
for w in caught:
    print(w.category.__name__, w.message)
"""


def test_realtime_without_the_privilege_warns_and_streams_at_normal_priority():
    done = subprocess.run(
        [sys.executable, "-c", _UNPRIVILEGED_STREAM], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "False 3"  # streamed all its frames, without SCHED_FIFO
    assert lines[1].startswith(
        "RealtimeUnavailableWarning realtime: SCHED_FIFO refused (Operation not permitted); "
        "streaming at normal priority"
    )
    assert len(lines) == 2


# -- statistics against a second derivation ----------------------------------------------


def _frame(seq: int, send_ns: int, joints: bool = True) -> memoryview:
    pose = fake_pose(0.01 * seq, 0.08)
    data = encode_frame(seq, 0.01 * seq, 0, 1, pose, fake_joints(0.0) if joints else None, send_ns)
    return memoryview(data)


def test_listener_arrival_statistics_are_welford_and_rfc3550_written_out() -> None:
    from harmonic_gait.realtime.streaming import _ListenCounts

    rng = np.random.default_rng(3)
    n = 200
    send = np.cumsum(rng.integers(1_900_000, 2_100_000, n))  # ~2 ms apart
    recv = send + rng.integers(20_000, 400_000, n)  # 20-400 us on the way
    seen: list[tuple[int, int]] = []
    counts = _ListenCounts(None, lambda f, r: seen.append((f.seq, r)))
    for k in range(n):
        counts.add(_frame(k, int(send[k]), joints=k % 3 != 0), int(recv[k]))
    counts.add(memoryview(b"HG"), int(recv[-1]) + 5)  # malformed: counted, not timed
    stats = counts.result()
    interval = np.diff(recv).astype(float)
    jitter = 0.0
    for k in range(1, n):  # RFC 3550, section 6.4.1
        d = abs((recv[k] - recv[k - 1]) - (send[k] - send[k - 1]))
        jitter += (d - jitter) / 16.0
    latency = (recv - send).astype(float)
    assert (stats.received, stats.bad, stats.lost, stats.first_seq, stats.last_seq) == (
        n, 1, 0, 0, n - 1
    )  # fmt: skip
    assert stats.joints_frames == sum(k % 3 != 0 for k in range(n))
    assert stats.last_error.startswith("datagram of 2 bytes")
    assert stats.duration_s == (recv[-1] - recv[0]) / 1e9
    assert stats.rate_hz == pytest.approx((n - 1) / ((recv[-1] - recv[0]) / 1e9), rel=1e-12)
    assert stats.interarrival_mean_s == pytest.approx(interval.mean() / 1e9, rel=1e-12)
    assert stats.interarrival_std_s == pytest.approx(interval.std(ddof=1) / 1e9, rel=1e-9)
    assert stats.jitter_s == pytest.approx(jitter / 1e9, rel=1e-12)
    assert stats.latency_max_s == latency.max() / 1e9
    for q, got in ((50, stats.latency_p50_s), (99, stats.latency_p99_s)):
        ref = np.percentile(latency, q, method="inverted_cdf")
        assert abs(got * 1e9 - ref) <= 1_000  # the histogram's 1-us bins
    assert seen == [(k, int(recv[k])) for k in range(n)]
    # two and three frames: one interval (no spread yet), then two
    for m, std in ((2, 0.0), (3, abs(interval[0] - interval[1]) / math.sqrt(2))):
        few = _ListenCounts(None, None)
        for k in range(m):
            few.add(_frame(k, int(send[k])), int(recv[k]))
        got = few.result()
        assert got.duration_s == (recv[m - 1] - recv[0]) / 1e9
        assert got.rate_hz == pytest.approx((m - 1) / got.duration_s, rel=1e-12)
        assert got.interarrival_std_s == pytest.approx(std / 1e9, rel=1e-9, abs=0.0)


def test_a_restarted_stream_has_no_interarrival_across_the_gap() -> None:
    from harmonic_gait.realtime.streaming import _ListenCounts

    counts = _ListenCounts(True, None)
    times = [(0, 1_000), (1, 3_000), (2, 5_000), (0, 900_000), (1, 902_500)]
    for seq, t in times:
        counts.add(_frame(seq, t - 100), t)
    stats = counts.result()
    assert stats.restarts == 1 and stats.received == 5 and stats.last_seq == 1
    # intervals 2000, 2000 and (after the restart) 2500 ns; the gap is not one
    assert stats.interarrival_mean_s == pytest.approx(6_500 / 3 / 1e9, rel=1e-12)
    assert stats.interarrival_std_s == pytest.approx(np.std([2e3, 2e3, 2.5e3], ddof=1) / 1e9)
    counts.add(_frame(2, 903_000, joints=False), 904_000)  # expect_joints refuses it
    assert counts.result().bad == 1
    assert counts.result().last_error == (
        "frame seq 2 has no joints (listening with expect_joints=True)"
    )
    empty = _ListenCounts(None, None).result()
    assert (empty.received, empty.duration_s, empty.rate_hz, empty.interarrival_std_s) == (
        0, 0.0, 0.0, 0.0
    )  # fmt: skip
    assert (empty.first_seq, empty.last_seq, empty.latency_p50_s) == (-1, -1, 0.0)
    assert empty.last_error == "" and empty.bad == 0
    no_joints = _ListenCounts(False, None)
    no_joints.add(_frame(0, 1), 2)
    assert no_joints.result().last_error == (
        "frame seq 0 has joints (listening with expect_joints=False)"
    )


class _SlowSource(FakeSource):
    """A :class:`FakeSource` whose every frame takes at least ``cost`` seconds."""

    def __init__(self, cost: float, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(**kwargs)
        self.cost = cost

    def next_frame(self):  # type: ignore[no-untyped-def]
        end = time.perf_counter() + self.cost
        while time.perf_counter() < end:
            pass
        return super().next_frame()


def test_stream_statistics_agree_with_the_send_stamps_the_receiver_reads() -> None:
    rate, n = 500.0, 60
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        rx.bind((LOOPBACK, 0))
        source = _SlowSource(200e-6, rate=rate, n_frames=n)
        with Streamer(source, LOOPBACK, rx.getsockname()[1], rate, miss_fraction=0.25) as st:
            stats = st.run()
        rx.settimeout(5.0)
        stamps = [decode_frame(rx.recv(2048)).send_ns for _ in range(n)]
    assert stats.ticks == n and stats.stop_reason is StopReason.FINISHED
    assert stats.duration_s == (stamps[-1] - stamps[0]) / 1e9  # the stamps are the sends
    assert stats.achieved_rate_hz == (n - 1) / stats.duration_s
    assert stats.rate_hz == rate and stats.miss_threshold_s == 0.25 / rate
    assert 0.0 <= stats.jitter_p50_s <= stats.jitter_p99_s <= stats.jitter_max_s < 1.0
    assert 200e-6 <= stats.source_mean_s <= stats.source_max_s < 1.0
    assert 0.0 < stats.send_path_mean_s <= stats.send_path_max_s < 1.0
    assert 0 <= stats.misses <= n and stats.send_errors == 0 and not stats.realtime
    # a stream of one frame has no duration and no rate; one of none, nothing at all
    one = stream(FakeSource(rate, n_frames=1), LOOPBACK, free_udp_port(), rate)
    assert (one.ticks, one.duration_s, one.achieved_rate_hz) == (1, 0.0, 0.0)
    assert not one.realtime  # stream() asks for SCHED_FIFO only when told to
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind((LOOPBACK, 0))
        two = stream(FakeSource(rate, n_frames=2), LOOPBACK, rx.getsockname()[1], rate)
        rx.settimeout(5.0)
        sent = [decode_frame(rx.recv(2048)).send_ns for _ in range(2)]
    assert two.duration_s == (sent[1] - sent[0]) / 1e9 > 0.0
    assert two.achieved_rate_hz == 1.0 / two.duration_s
    assert one.source_mean_s == one.source_max_s > 0.0
    none = stream(FakeSource(rate, n_frames=0), LOOPBACK, free_udp_port(), rate)
    assert none.ticks == 0 and none.stop_reason is StopReason.FINISHED
    zeros = (none.duration_s, none.achieved_rate_hz, none.source_mean_s, none.send_path_mean_s)
    assert zeros == (0.0, 0.0, 0.0, 0.0) and none.jitter_max_s == 0.0


# -- the command client --------------------------------------------------------------------


def test_send_command_returns_the_reply_line_and_names_what_failed() -> None:
    from harmonic_gait.realtime.streaming import NoReplyError, send_command

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server:
        server.bind((LOOPBACK, 0))
        port = server.getsockname()[1]
        got: list[bytes] = []

        def answer() -> None:
            data, addr = server.recvfrom(4096)
            got.append(data)
            server.sendto(b"ok speed 0.1 \xff\n", addr)

        thread = threading.Thread(target=answer)
        thread.start()
        assert send_command("localhost", port, "speed 0.1") == "ok speed 0.1 \ufffd"
        thread.join(timeout=10.0)
        assert got == [b"speed 0.1"]  # sent once, as typed
        with pytest.raises(NoReplyError) as err:
            send_command(LOOPBACK, port, "ping", timeout=0.05)  # nobody answers now
        assert str(err.value) == (
            f"no reply from {LOOPBACK}:{port} within 0.05 s "
            f"(is 'hgait stream --command-port {port}' running there?)"
        )
    closed = free_udp_port()
    with pytest.raises(NoReplyError) as err:
        send_command(LOOPBACK, closed, "ping", timeout=5.0)
    assert str(err.value) == (
        f"nothing listens on {LOOPBACK}:{closed} "
        f"(start 'hgait stream --command-port {closed}' first)"
    )
    for kwargs, message in [
        ({"port": 0}, "<library call>: port = 0: an integer port in 1-65535"),
        ({"timeout": 0.0}, "<library call>: timeout = 0.0: a finite time > 0 s"),
    ]:
        with pytest.raises(ConfigError) as cfg:
            send_command(LOOPBACK, **{"port": 9871, "line": "ping", **kwargs})
        assert str(cfg.value) == message


# -- SCHED_FIFO ----------------------------------------------------------------------------

_WARNED_FROM = __file__ if "MUTANT_UNDER_TEST" not in os.environ else mock.ANY
"""Where a realtime warning must point: the test's own line. Under mutmut (its
trampolines add stack frames between a test and the code) that is not checked."""


def test_enter_realtime_switches_the_policy_and_says_why_it_cannot(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import os
    import warnings

    from harmonic_gait.realtime.streaming import RealtimeUnavailableWarning, enter_realtime

    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        previous = enter_realtime(7, "testing")
        if previous is not None:
            assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == (
                os.SCHED_FIFO, 7
            )  # fmt: skip
            assert (previous[0], previous[1].sched_priority) == before
    finally:
        os.sched_setscheduler(0, before[0], os.sched_param(before[1]))

    def refuse(*args):  # type: ignore[no-untyped-def]
        raise PermissionError(1, "Operation not permitted")

    expected = (
        "realtime: SCHED_FIFO refused ({}); testing at normal priority, so ticks can be "
        "late by milliseconds on a loaded machine. Grant CAP_SYS_NICE (sudo setcap "
        "cap_sys_nice+ep <python>) or an rtprio limit"
    )
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert enter_realtime(7, "testing") is None
    assert [(w.category, str(w.message)) for w in caught] == [
        (RealtimeUnavailableWarning, expected.format("Operation not permitted"))
    ]
    monkeypatch.delattr(os, "sched_setscheduler")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert enter_realtime(7, "testing") is None
    assert [str(w.message) for w in caught] == [expected.format("not available on this OS")]
    assert caught[0].filename == _WARNED_FROM  # stacklevel 2: the caller's line


# -- the streamer's edges ------------------------------------------------------------------


class _StopSource(FakeSource):
    """A :class:`FakeSource` whose ``stop`` answers with ``reply`` (a value, a future or
    an error to raise)."""

    def __init__(self, reply, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(**kwargs)
        self.reply = reply

    def command(self, cmd: Command):  # type: ignore[no-untyped-def]
        self.commands.append(cmd)
        if isinstance(self.reply, Exception):
            raise self.reply
        return self.reply


def test_stop_replies_carry_the_sources_answer_or_its_refusal() -> None:
    from concurrent.futures import Future

    done: Future[str] = Future()
    done.set_result("stopping in 2 steps")
    cases = [
        (done, "ok stop when the source finishes: stopping in 2 steps; send stop again to end now"),
        (Future(), "ok stop when the source finishes; send stop again to end now"),
        ("at the next boundary", "ok stop when the source finishes: at the next boundary; "
         "send stop again to end now"),
        (ConfigError("<command>", "stop", None, "not now"),
         "ok stop after seq 0 (source refused a graceful stop: <command>: stop = None: not now)"),
    ]  # fmt: skip
    for reply, expected in cases:
        source = _StopSource(reply)
        with Streamer(source, LOOPBACK, free_udp_port(), 100.0) as streamer:
            assert streamer.handle_line("stop") == expected
            graceful = not isinstance(reply, Exception)
            assert streamer._stopping is graceful and streamer._stop_command is (not graceful)
            second = streamer.handle_line("stop")
            if graceful:  # the second stop: now, the source told once
                assert second == "ok stop after seq 0"
                assert source.commands == [Command("stop")]
            else:  # refused: asked again, refused again
                assert second == expected
                assert source.commands == [Command("stop")] * 2
            assert streamer.stats().commands_ok == 2
    # not graceful: the source is told, and its refusal does not stop the stop
    source = _StopSource(ConfigError("<command>", "stop", None, "no"))
    with Streamer(source, LOOPBACK, free_udp_port(), 100.0, graceful_stop=False) as streamer:
        assert streamer.handle_line("stop") == "ok stop after seq 0"
        assert source.commands == [Command("stop")] and streamer._stop_command


def test_handle_line_waits_for_a_deferred_verdict() -> None:
    from concurrent.futures import Future

    refused: Future[str] = Future()
    refused.set_exception(ConfigError("<command>", "speed", 9.0, "<= 2"))
    broken: Future[str] = Future()
    broken.set_exception(RuntimeError("worker died"))
    accepted: Future[str] = Future()
    threading.Timer(0.05, lambda: accepted.set_result("from module 3")).start()
    for reply, expected in [
        (accepted, "ok speed 0.2: from module 3"),
        (refused, "error speed refused: <command>: speed = 9.0: <= 2"),
        (broken, "error speed refused: its check failed: RuntimeError('worker died')"),
    ]:
        with Streamer(_StopSource(reply), LOOPBACK, free_udp_port(), 100.0) as streamer:
            assert streamer.handle_line("speed 0.2") == expected
    with Streamer(_StopSource("from the next module"), LOOPBACK, free_udp_port(), 100.0) as plain:
        assert plain.handle_line("speed 0.2") == "ok speed 0.2: from the next module"
    with Streamer(FakeSource(), LOOPBACK, free_udp_port(), 100.0) as streamer:
        assert streamer.handle_line("ping") == "ok pong"
        assert streamer.handle_line("ping") == "ok pong"
        for _ in range(2):
            assert streamer.handle_line(b"speed -1") == (
                "error speed refused: <command>: speed = -1.0: >= 0"
            )
        assert streamer.handle_line("hop").startswith("error unknown command 'hop'")
        s = streamer.stats()
        assert (s.commands_ok, s.commands_refused, s.commands_malformed) == (2, 2, 1)


def test_an_oversized_command_datagram_is_answered_and_counted() -> None:
    from harmonic_gait.realtime.streaming import MAX_COMMAND_DATAGRAM

    with Streamer(FakeSource(), LOOPBACK, free_udp_port(), 100.0, command_port=0) as streamer:
        client, ask = _command_client(streamer.command_address)
        with client:
            thread, box = _streamer_in_thread(streamer, duration=30.0)
            too_long = b"ping" + b" " * (MAX_COMMAND_DATAGRAM - 3)
            for _ in range(2):
                assert ask(too_long) == [
                    f"error command datagram longer than {MAX_COMMAND_DATAGRAM} bytes"
                ]
            at_limit = b"\n" * (MAX_COMMAND_DATAGRAM - 4) + b"ping"  # blank lines skipped
            assert ask(at_limit) == ["ok pong"]
            assert ask("stop") == ["ok stop when the source finishes; send stop again to end now"]
            thread.join(timeout=10.0)
    assert not thread.is_alive()
    stats = box["stats"]
    assert stats.commands_malformed == 2 and stats.stop_reason is StopReason.STOP_COMMAND


def test_run_refuses_a_bad_duration_and_a_closed_streamer_and_ends_on_ctrl_c() -> None:
    class Interrupted(FakeSource):
        def next_frame(self):  # type: ignore[no-untyped-def]
            if self.k == 3:
                raise KeyboardInterrupt
            return super().next_frame()

    streamer = Streamer(Interrupted(), LOOPBACK, free_udp_port(), 200.0)
    with streamer:
        for bad in (0.0, -1.0, math.inf):
            with pytest.raises(ConfigError) as err:
                streamer.run(duration=bad)
            assert str(err.value) == f"<library call>: duration = {bad!r}: a finite time > 0 s"
        stats = streamer.run()
        assert stats.stop_reason is StopReason.INTERRUPTED and stats.ticks == 3
    with pytest.raises(HarmonicGaitError) as closed:
        streamer.run()
    assert str(closed.value) == "Streamer.run() after close(): create a new Streamer"
    with pytest.raises(ConfigError) as err:
        stream(FakeSource(), LOOPBACK, 9, 100.0, duration=-2.0)  # before any socket
    assert str(err.value) == "<library call>: duration = -2.0: a finite time > 0 s"


def test_a_busy_command_port_is_named() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind((LOOPBACK, 0))
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError) as err:
            Streamer(FakeSource(), LOOPBACK, free_udp_port(), 100.0, command_port=port)
    assert str(err.value) == (
        f"<library call>: command_port = {port}: cannot bind {LOOPBACK}:{port}: "
        f"{os.strerror(errno.EADDRINUSE)}"
    )


def test_a_realtime_stream_runs_under_sched_fifo_or_warns_from_the_callers_line(
    monkeypatch,
) -> None:  # type: ignore[no-untyped-def]
    import warnings

    from harmonic_gait.realtime.streaming import RealtimeUnavailableWarning

    policy = os.sched_getscheduler(0)
    seen: list[int] = []

    class Watching(FakeSource):
        def next_frame(self):  # type: ignore[no-untyped-def]
            seen.append(os.sched_getscheduler(0))
            return super().next_frame()

    port = free_udp_port()
    if os.geteuid() == 0:  # root may: the loop runs under SCHED_FIFO, then it is undone
        stats = stream(Watching(n_frames=3), LOOPBACK, port, 200.0, realtime=True)
        assert stats.realtime and seen == [os.SCHED_FIFO] * 3
        assert os.sched_getscheduler(0) == policy

    def refuse(*args):  # type: ignore[no-untyped-def]
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    seen.clear()
    with (
        warnings.catch_warnings(record=True) as caught,
        Streamer(Watching(n_frames=3), LOOPBACK, port, 200.0, realtime=True) as streamer,
    ):
        warnings.simplefilter("always")
        stats = streamer.run()
    assert not stats.realtime and stats.ticks == 3 and seen == [policy] * 3
    assert [w.category for w in caught] == [RealtimeUnavailableWarning]
    assert "; streaming at normal priority" in str(caught[0].message)
    assert caught[0].filename == _WARNED_FROM  # the line that called run()


def test_sequence_accounting_by_hand() -> None:
    from harmonic_gait.realtime.streaming import REORDER_WINDOW, _SequenceTracker

    seqs = _SequenceTracker()
    for s in (5, 6, 9, 7, 7, 10, 8, 12):
        seqs.add(s)
    # 5 first; 9 skips 7 and 8; 7 comes late, then again; 8 late; 12 skips 11
    assert (seqs.first, seqs.highest) == (5, 12)
    assert (seqs.lost, seqs.reordered, seqs.duplicates, seqs.restarts) == (1, 2, 1, 0)
    seqs.add(0)  # a new stream
    assert (seqs.restarts, seqs.highest, seqs.lost) == (1, 0, 1)
    seqs.add(11)  # not missing any more after the restart: a loss of 1..10 instead
    assert (seqs.highest, seqs.lost) == (11, 11)
    seqs.add(11)  # the newest again: a duplicate, no loss
    seqs.add(11)
    assert (seqs.duplicates, seqs.lost, seqs.highest) == (3, 11, 11)
    seqs.add(0)
    assert seqs.restarts == 2
    far = _SequenceTracker()
    far.add(0)
    far.add(REORDER_WINDOW + 10)  # a gap wider than the window
    assert far.lost == REORDER_WINDOW + 9
    far.add(10)  # the oldest still in the window: a late frame
    assert (far.reordered, far.lost) == (1, REORDER_WINDOW + 8)
    far.add(9)  # forgotten by the window: older than it, so a new stream
    assert (far.restarts, far.highest, far.reordered, far.duplicates) == (1, 9, 1, 0)


def test_listen_clock_by_hand(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from harmonic_gait.realtime.streaming import _ListenClock

    start = 5_000_000_000
    with monkeypatch.context() as m:
        m.setattr(time, "monotonic_ns", lambda: start)
        clock = _ListenClock(duration=2.0, idle_timeout=0.5, report_every=0.25)
        quiet = _ListenClock(duration=None, idle_timeout=None, report_every=0)
    assert (clock.end, clock.idle_ns, clock.report_ns) == (
        start + 2 * 10**9,
        5 * 10**8,
        25 * 10**7,
    )
    assert clock.next_report == start + 25 * 10**7 and clock.last_activity == start
    # reports: due from the interval's end, once each
    assert not clock.report_due(start + 25 * 10**7 - 1)
    assert clock.report_due(start + 25 * 10**7)
    assert not clock.report_due(start + 25 * 10**7)
    assert clock.next_report == start + 5 * 10**8
    assert not quiet.report_due(start + 10**12) and quiet.next_report is None
    with monkeypatch.context() as m:
        m.setattr(time, "monotonic_ns", lambda: 0)
        odd = _ListenClock(duration=3.0, idle_timeout=7.0, report_every=9.0)
    assert (odd.end, odd.idle_ns, odd.report_ns) == (3 * 10**9, 7 * 10**9, 9 * 10**9)
    # the end: idle from the last datagram, or the duration
    assert not clock.expired(start + 5 * 10**8 - 1) and clock.expired(start + 5 * 10**8)
    clock.last_activity = start + 17 * 10**8
    assert not clock.expired(start + 2 * 10**9 - 1) and clock.expired(start + 2 * 10**9)
    assert not quiet.expired(start + 10**15)
    # a receive waits until the nearest of them, at most 0.1 s, at least 1 us
    now = start + 45 * 10**7
    assert clock.timeout_s(now) == 0.05  # the next report, at 0.5 s
    assert clock.timeout_s(start + 6 * 10**8) == 1e-6  # a report overdue: at once
    assert quiet.timeout_s(now) == 0.1
    clock.next_report = None
    assert not clock.report_due(start + 10**12)  # no report planned
    assert clock.timeout_s(start + 19 * 10**8 + 95 * 10**6) == 0.005  # 5 ms before the end
    assert clock.timeout_s(start + 3 * 10**9) == 1e-6
    clock.end = None
    assert clock.timeout_s(start + 21 * 10**8 + 50 * 10**6) == 0.05  # idle ends at 2.2 s
    assert clock.timeout_s(start + 19 * 10**8) == 0.1  # at most 0.1 s


def test_listener_errors_and_lines_are_whole() -> None:
    with pytest.raises(ConfigError) as err:
        Listener(70000)
    assert str(err.value) == "<library call>: port = 70000: an integer port in 0-65535"
    lines: list[str] = []
    with Listener(0) as listener:
        port = listener.address[1]
        for kwargs, message in [
            ({"duration": 0.0}, "<library call>: duration = 0.0: a finite time > 0 s"),
            ({"idle_timeout": -1.0}, "<library call>: idle_timeout = -1.0: a finite time > 0 s"),
        ]:
            with pytest.raises(ConfigError) as err:
                listener.run(**kwargs)
            assert str(err.value) == message
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for k in range(3):
                tx.sendto(encode_frame(k, 0.0, 0, 1, fake_pose(0.0, 0.08)), (LOOPBACK, port))
            stats = listener.run(max_frames=3, out=lines.append, report_every=60.0)
        assert stats.received == 3
        assert lines == ["listen: final: " + stats.summary()]
        periodic: list[str] = []
        listener.run(duration=0.2, out=periodic.append, report_every=0.05)
        assert len(periodic) >= 2 and periodic[-1].startswith("listen: final: received=0 ")
        assert all(line.startswith("listen: received=0 ") for line in periodic[:-1])
        quiet: list[str] = []
        listener.run(duration=0.01, out=quiet.append, report_every=None)
        assert quiet == []  # no summary asked for
    with pytest.raises(HarmonicGaitError) as closed:
        listener.run()
    assert str(closed.value) == "Listener.run() after close(): create a new Listener"
    listener.close()  # twice: nothing more to do
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as again:
        again.bind((LOOPBACK, port))  # the port is free: the socket was closed


def test_bind_udp_names_the_flag_that_asked_for_the_port() -> None:
    from harmonic_gait.realtime.streaming import bind_udp

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind((LOOPBACK, 0))
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError) as err:
            bind_udp(LOOPBACK, port, field="sensor_port", source="--sensor-port")
    assert str(err.value) == (
        f"--sensor-port: sensor_port = {port}: cannot bind {LOOPBACK}:{port}: "
        f"{os.strerror(errno.EADDRINUSE)}"
    )
    with bind_udp(LOOPBACK, 0, field="p") as sock:
        assert sock.getblocking() is False


def test_a_second_run_counts_afresh() -> None:
    source = FakeSource(500.0, n_frames=5)
    with Streamer(source, LOOPBACK, free_udp_port(), 500.0) as streamer:
        first = streamer.run()
        assert streamer.handle_line("ping") == "ok pong"
        assert streamer.handle_line("jump").startswith("error unknown command")
        source.n_frames = source.k + 3
        second = streamer.run()
    assert (first.ticks, first.stop_reason) == (5, StopReason.FINISHED)
    assert (second.ticks, second.commands_ok, second.commands_malformed) == (3, 0, 0)
    assert second.stop_reason is StopReason.FINISHED and second.misses <= 3
    assert second.duration_s < first.duration_s + 0.5  # not measured from the first run


def test_commands_still_under_check_when_the_stream_ends_are_answered() -> None:
    from concurrent.futures import Future

    class Deferring(FakeSource):
        """Commands wait for verdicts the test settles (or never does)."""

        def __init__(self) -> None:
            super().__init__(500.0, n_frames=None)
            self.verdicts: list[Future[str]] = []

        def command(self, cmd: Command):  # type: ignore[no-untyped-def]
            self.commands.append(cmd)
            self.verdicts.append(Future())
            return self.verdicts[-1]

    source = Deferring()
    with Streamer(source, LOOPBACK, free_udp_port(), 500.0, command_port=0) as streamer:
        client, _ = _command_client(streamer.command_address)
        with client:
            thread, box = _streamer_in_thread(streamer, duration=60.0)
            client.sendto(b"speed 0.1\nturn 0.2\n", streamer.command_address)
            deadline = time.monotonic() + 30.0
            while len(source.verdicts) < 2:  # both are under check
                assert time.monotonic() < deadline, "the commands never reached the source"
                time.sleep(0.001)
            source.verdicts[0].set_result("")  # settled, not yet answered ...
            streamer.request_stop()  # ... when the stream ends
            thread.join(timeout=10.0)
            replies = [client.recv(4096).decode().rstrip("\n") for _ in range(2)]
    assert not thread.is_alive()
    assert sorted(replies) == ["error turn not applied: the stream ended first", "ok speed 0.1"]
    stats = box["stats"]
    assert (stats.commands_ok, stats.commands_refused) == (1, 1)
    assert stats.stop_reason is StopReason.STOP_REQUESTED


def test_stream_reports_progress_and_counts_sends_nobody_takes() -> None:
    snapshots: list[StreamStats] = []
    stats = stream(FakeSource(500.0, n_frames=700), LOOPBACK, free_udp_port(), 500.0,
                   progress=snapshots.append)  # fmt: skip
    # 1.4 s at 500 Hz: a snapshot about every second, taken while it ran
    assert len(snapshots) >= 1 and all(s.stop_reason is None for s in snapshots)
    assert all(0 < s.ticks < stats.ticks for s in snapshots)
    # nobody listens: loopback's ICMP makes some sends fail, never more than were sent
    assert 1 <= stats.send_errors <= stats.ticks


def test_listen_takes_the_frames_it_is_told_to_expect() -> None:
    from harmonic_gait.realtime.streaming import listen

    port = free_udp_port()
    box: dict[str, ListenStats] = {}
    lines: list[str] = []
    thread = threading.Thread(
        target=lambda: box.setdefault(
            "stats",
            listen(
                port,
                duration=30.0,
                expect_joints=False,
                max_frames=1,
                out=lines.append,
                report_every=0.01,
            ),
        )
    )
    thread.start()
    deadline = time.monotonic() + 30.0
    while not lines:  # its first periodic line: it listens
        assert time.monotonic() < deadline, "the listener never reported"
        time.sleep(0.005)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(_frame(0, 1, joints=True), (LOOPBACK, port))  # refused: it has joints
        tx.sendto(_frame(1, 2, joints=False), (LOOPBACK, port))
    thread.join(timeout=30.0)
    assert not thread.is_alive()
    stats = box["stats"]
    assert (stats.received, stats.bad, stats.joints_frames) == (1, 1, 0)
    assert lines[-1] == "listen: final: " + stats.summary()
