"""``hgait stream`` to ``hgait listen`` on loopback, as a user runs them."""

from __future__ import annotations

import contextlib
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from harmonic_gait.cli import main
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.realtime.filter_shift import plan_filter_shifts
from harmonic_gait.realtime.streaming import Listener
from harmonic_gait.robot.robotfile import load_robot


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_stream_command_reaches_listener_with_joints(capsys: pytest.CaptureFixture[str]) -> None:
    listener = Listener(0)  # bound before the stream starts
    port = listener.address[1]
    box = {}

    def receive() -> None:  # 1 s at 200 Hz is 200 frames: they end the run, not a clock
        with listener:  # (a loaded machine may take a minute to load the robot first)
            box["stats"] = listener.run(max_frames=200, report_every=None)

    thread = threading.Thread(target=receive, daemon=True)
    thread.start()
    rc = main(
        [
            "stream",
            "--to",
            f"127.0.0.1:{port}",
            "--rate",
            "200",
            "--joints",
            "--duration",
            "1.0",
            "--command-port",
            "0",
        ]
    )
    thread.join(timeout=10)
    assert rc == 0
    stats = box["stats"]
    out = capsys.readouterr().out
    ticks = int(out.split("ticks=")[1].split()[0])
    assert ticks == pytest.approx(200, abs=2)
    assert stats.received == ticks and stats.lost == 0 and stats.bad == 0
    assert stats.joints_frames == stats.received


def test_stream_bad_address_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["stream", "--to", "localhost"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "HOST:PORT" in err


def test_stream_refuses_an_unreachable_step_and_keeps_streaming(
    capsys: pytest.CaptureFixture[str],
) -> None:
    listener = Listener(0)  # bound before the stream starts
    port, command_port = listener.address[1], _free_port()
    replies: list[str] = []
    box = {}

    def receive() -> None:  # 4 s at 200 Hz is 800 frames: they end the run, not a clock
        with listener:
            box["stats"] = listener.run(max_frames=800, report_every=None)

    streamed = threading.Event()  # set when the stream command has returned

    def command() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(0.2)
            # the command socket opens once the robot is loaded, which a machine whose
            # cores are taken may need a minute for: ping until it answers, or the stream
            # has ended without answering
            deadline = time.monotonic() + 600.0
            while True:
                s.sendto(b"ping", ("127.0.0.1", command_port))
                try:
                    if s.recv(4096) == b"ok pong\n":
                        break
                except OSError:  # no reply yet, or ICMP port unreachable
                    assert not streamed.is_set(), "the stream ended and never answered"
                    assert time.monotonic() < deadline, "the stream never answered"
            s.settimeout(30.0)
            for line in (b"step_length 1.2", b"speed 0.1", b"jump"):
                s.sendto(line, ("127.0.0.1", command_port))
                replies.append(s.recv(4096).decode().strip())

    threads = [threading.Thread(target=f, daemon=True) for f in (receive, command)]
    for th in threads:
        th.start()
    rc = main(
        [
            "stream",
            "--to",
            f"127.0.0.1:{port}",
            "--rate",
            "200",
            "--duration",
            "4.0",
            "--command-port",
            str(command_port),
        ]
    )
    streamed.set()
    for th in threads:
        th.join(timeout=10)
    assert rc == 0
    assert replies[0].startswith("error step_length refused") and "cannot reach" in replies[0]
    assert replies[1].startswith("ok speed 0.1")
    assert replies[2].startswith("error") and "unknown command" in replies[2]
    stats = box["stats"]
    assert stats.lost == 0 and stats.received == 800  # the stream never stopped
    capsys.readouterr()


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hgait: error: "), err
    return err.strip()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["stream", "--to", "nohost.invalid:9870", "--duration", "1"],
            "hgait: error: --to nohost.invalid:9870: host = 'nohost.invalid': not a known host",
        ),
        (
            ["stream", "--to", "127.0.0.1:99999"],
            "hgait: error: --to 127.0.0.1:99999: port = 99999: an integer port in 1-65535",
        ),
        (
            ["stream", "--to", "127.0.0.1:9870", "--command-port", "70000"],
            "hgait: error: --command-port: command_port = 70000: an integer port in 0-65535",
        ),
        (
            ["stream", "--to", "127.0.0.1:9870", "--rate", "0"],
            "hgait: error: --rate: rate = 0.0: a frame rate in (0, 10000] Hz",
        ),
        (
            ["stream", "--to", "127.0.0.1:9870", "--duration", "-1"],
            "hgait: error: --duration: duration = -1.0: a finite time > 0 s",
        ),
        (
            ["listen", "--port", "99999"],
            "hgait: error: --port: port = 99999: an integer port in 0-65535",
        ),
        (
            ["listen", "--port", "9870", "--host", "nohost.invalid"],
            "hgait: error: --host: host = 'nohost.invalid': not a known host",
        ),
        (
            ["command", "127.0.0.1:9871", "sped 0.1"],
            "hgait: error: COMMAND: command = 'sped 0.1': unknown command 'sped'; valid: speed",
        ),
        (
            ["command", "127.0.0.1", "speed 0.1"],
            "hgait: error: HOST:PORT: HOST:PORT = '127.0.0.1': expected e.g. 127.0.0.1:9870",
        ),
    ],
)
def test_bad_flags_are_one_line_errors_naming_the_flag(capsys, argv, expected) -> None:
    assert _one_line_error(capsys, argv).startswith(expected)


def test_a_busy_port_is_a_one_line_error_naming_the_flag(capsys) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        err = _one_line_error(capsys, ["listen", "--port", str(port), "--duration", "1"])
    assert err.startswith(f"hgait: error: --port: port = {port}: cannot bind 127.0.0.1:{port}")


@pytest.mark.parametrize(
    ("command", "expected"),
    [
        (
            "stream",
            [
                "walk online and stream one UDP frame per tick; take commands meanwhile",
                "--rate HZ tick rate [Hz] (default: 500)",
                "--command-port PORT UDP port for commands, 0: any free (default: 9871)",
                "--duration S stop streaming after S seconds (default: when the walk ends)",
                "--steps N stop after N steady steps (default: no limit)",
                "warns and goes on without the privilege (default: off)",
                "--cop-bound M|auto walk the CoM of the dynamics filter",
                "(docs/streaming.md §6.5): the dynamics filter moves the planned CoM",
            ],
        ),
        (
            "listen",
            [
                "receive, decode and check a frame stream",
                "--host HOST address to bind (default: 127.0.0.1)",
                "--duration S stop after S seconds (default: no limit)",
                "--idle-timeout S stop after S s of silence (default: wait for ever)",
            ],
        ),
        (
            "command",
            [
                "send one command to a running 'hgait stream' and print its reply",
                "e.g. 127.0.0.1:9871 (required)",
                "--timeout S how long to wait for the reply [s] (default: 2)",
            ],
        ),
    ],
)
def test_every_option_has_a_help_text_with_its_default(capsys, command, expected) -> None:
    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    for piece in expected:
        assert piece in text, piece


def test_hgait_command_sends_prints_the_reply_and_exits_2_on_an_error_reply(capsys) -> None:
    from harmonic_gait.realtime.streaming import Streamer
    from test_streaming import FakeSource

    source = FakeSource(500.0, stop_after=None)
    with Streamer(source, "127.0.0.1", _free_port(), 500.0, command_port=0) as streamer:
        box = {}
        thread = threading.Thread(target=lambda: box.setdefault("s", streamer.run(duration=60)))
        thread.start()
        address = f"127.0.0.1:{streamer.command_address[1]}"
        try:
            assert main(["command", address, "speed 0.1"]) == 0
            assert capsys.readouterr().out == "ok speed 0.1\n"
            assert main(["command", address, "speed -1"]) == 2  # FakeSource refuses < 0
            assert capsys.readouterr().out.startswith("error speed refused: ")
            # as a user runs it: the console script, in another process
            done = subprocess.run(
                [sys.executable, "-m", "harmonic_gait.cli", "command", address, "ping"],
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert (done.returncode, done.stdout, done.stderr) == (0, "ok pong\n", "")
        finally:
            streamer.request_stop()
            thread.join(timeout=10)
    assert source.commands[0].value == 0.1


def test_hgait_command_without_a_stream_is_a_one_line_error(capsys) -> None:
    port = _free_port()
    err = _one_line_error(capsys, ["command", f"127.0.0.1:{port}", "ping", "--timeout", "0.5"])
    assert f"127.0.0.1:{port}" in err and "hgait stream --command-port" in err


def test_the_stream_command_sends_the_filtered_com(capsys) -> None:
    """``hgait stream --cop-bound 0.03`` at 100 Hz for 2.2 s (its first 200 frames read):
    it says what it filtered (and that a commanded gait would walk unfiltered),
    and every frame's CoM is the unfiltered plan's plus the library's shift
    (docs/streaming.md §6.5)."""
    shifts = plan_filter_shifts(load_robot(), load_preset("paper"), 0.03, 100.0)
    listener = Listener(0)
    frames = []

    def receive() -> None:
        with listener:
            listener.run(max_frames=200, report_every=None, on_frame=lambda f, _: frames.append(f))

    thread = threading.Thread(target=receive, daemon=True)
    thread.start()
    argv = ["stream", "--to", f"127.0.0.1:{listener.address[1]}", "--rate", "100"]
    argv += ["--duration", "2.2", "--command-port", "0", "--cop-bound", "0.03"]
    assert main(argv) == 0
    thread.join(timeout=30)
    out = capsys.readouterr().out
    assert out.startswith(
        "dynamics filter: the CoM shifts of 'paper' within 3 cm of the soles (planned CoP "
        f"at most {shifts.cop_radius * 100:.2f} cm off), filtered in "
    )
    assert out.splitlines()[0].endswith(" s; a commanded gait walks unfiltered (--refilter on)")
    assert "commanded gaits filtered" not in out  # nothing filtered in the background
    assert len(frames) == 200
    t = np.array([f.t for f in frames])
    com = np.array([f.pose[[6, 7]] for f in frames])
    plain = plan_walk(load_preset("paper"), 2).evaluate(t).pose[:, [6, 7]]
    table = shifts.table(plan_walk(load_preset("paper"), 2).modules[0])
    expected = table[np.rint(t * 100.0).astype(int), :2]
    np.testing.assert_allclose(com - plain, expected, rtol=0, atol=1e-12)  # float64 on the wire
    assert np.abs(expected).max() > 1e-5  # 20 µm by 2 s: the start leaves rest slowly


CLI = [sys.executable, "-m", "harmonic_gait.cli"]
"""``hgait`` as a user runs it, in a process of its own."""


@contextlib.contextmanager
def _bound_port(argv: list[str], first_line: str) -> Iterator[tuple[subprocess.Popen[str], int]]:
    """``hgait ARGV`` in a process of its own, and the port its first line names (the
    regular expression ``first_line``, the port its one group); killed on the way out if
    it still runs. Reading the line waits for it (or for the end of the process)."""
    proc = subprocess.Popen(
        [*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        found = re.fullmatch(first_line, first.rstrip("\n"))
        assert found is not None and int(found.group(1)) > 0, first
        yield proc, int(found.group(1))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_stream_on_command_port_0_names_the_port_it_bound_and_answers_there() -> None:
    """``--command-port 0`` (any free port): the stream's first line names the port the
    system gave it, not 0, and ``hgait command`` on that port reaches the stream (two
    ``stop``: the first lets the walk finish, the second ends it now). As a user runs it:
    both in processes of their own."""
    argv = ["stream", "--to", "127.0.0.1:9", "--rate", "100", "--duration", "600"]
    with _bound_port([*argv, "--command-port", "0"], r".*; commands on UDP (\d+)") as (
        proc,
        port,
    ):
        replies = []
        for _ in range(2):
            done = subprocess.run(
                [*CLI, "command", f"127.0.0.1:{port}", "stop"],
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert (done.returncode, done.stderr) == (0, ""), done
            replies.append(done.stdout)
        assert replies[0].startswith("ok stop when the source finishes")
        assert replies[1].startswith("ok stop after seq ")
        assert proc.wait(timeout=120) == 0
        assert proc.stdout is not None and "stop_reason=stop_command" in proc.stdout.read()


def test_a_listener_on_port_0_names_the_port_it_bound_and_counts_what_arrives_there() -> None:
    """``hgait listen --port 0``, as a user runs it: its first line names the port the
    system gave it; five frames sent there (and one datagram that is no frame) are what
    its final line counts, once Ctrl-C has ended it."""
    import signal

    from harmonic_gait.realtime.protocol import encode_frame

    with _bound_port(["listen", "--port", "0"], r"listening on UDP 127\.0\.0\.1:(\d+)") as (
        proc,
        port,
    ):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for seq in range(5):
                s.sendto(encode_frame(seq, 0.01 * seq, 0, 1, np.zeros(11)), ("127.0.0.1", port))
            s.sendto(b"not a frame", ("127.0.0.1", port))
        # the listener has them once its periodic line (every second) counts them
        assert proc.stdout is not None
        deadline = time.monotonic() + 120.0
        line = ""
        while "received=5 bad=1" not in line:
            assert time.monotonic() < deadline, f"the listener never counted them: {line!r}"
            line = proc.stdout.readline()
            assert line, "the listener ended early"
        proc.send_signal(signal.SIGINT)
        rest = proc.stdout.read()
        assert proc.wait(timeout=60) == 1  # a bad datagram: exit 1 (docs/streaming.md §4)
        assert "listen: final: received=5 bad=1 lost=0" in rest
