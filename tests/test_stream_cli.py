"""``hgait stream`` to ``hgait listen`` on loopback, as a user runs them."""

from __future__ import annotations

import socket
import threading

import pytest

from harmonic_gait.cli import main
from harmonic_gait.realtime.streaming import listen


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_stream_command_reaches_listener_with_joints(capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    box = {}

    def receive() -> None:
        box["stats"] = listen(port, duration=4.0, idle_timeout=1.5, report_every=None)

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
    port, command_port = _free_port(), _free_port()
    replies: list[str] = []
    box = {}

    def receive() -> None:
        box["stats"] = listen(port, duration=5.0, idle_timeout=1.5, report_every=None)

    def command() -> None:
        import time

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2.0)
            time.sleep(0.8)  # the streamer binds its command socket after loading the robot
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
            "2.0",
            "--command-port",
            str(command_port),
        ]
    )
    for th in threads:
        th.join(timeout=10)
    assert rc == 0
    assert replies[0].startswith("error step_length refused") and "cannot reach" in replies[0]
    assert replies[1].startswith("ok speed 0.1")
    assert replies[2].startswith("error") and "unknown command" in replies[2]
    stats = box["stats"]
    assert stats.lost == 0 and stats.received >= 395  # the stream never stopped
    capsys.readouterr()
