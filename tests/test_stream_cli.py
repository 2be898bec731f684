"""``hgait stream`` to ``hgait listen`` on loopback, as a user runs them."""

from __future__ import annotations

import socket
import threading

import pytest

from harmonic_gait.cli import main
from harmonic_gait.streaming import listen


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
