"""Progress bars: drawn on a terminal, silent in a pipe or a log."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

# A stand-in for long work: 300 updates of a bar, as a long simulation makes.
SCRIPT = """
from harmonic_gait.viz.progress import progress_bar
with progress_bar(total=300, desc="work", unit="step", mininterval=0) as bar:
    for _ in range(300):
        bar.update(1)
print("done")
"""


def test_progress_bar_prints_nothing_into_a_pipe() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert proc.stdout == "done\n"
    assert proc.stderr.count("\r") == 0
    assert proc.stderr == ""


def _stderr_on_a_terminal(script: str) -> str:
    """Run ``script`` with stderr on a pseudo-terminal; return what it wrote there."""
    master, slave = pty.openpty()
    # a terminal 80 columns wide (a new pseudo-terminal is 0 x 0: tqdm would draw nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.DEVNULL, stderr=slave
    )
    os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(timeout=60) == 0
    return b"".join(chunks).decode()


def test_progress_bar_draws_on_a_terminal() -> None:
    text = _stderr_on_a_terminal(SCRIPT)
    assert text.count("\r") > 1  # redrawn in place
    assert "300/300" in text


def test_disabled_progress_bar_is_silent_on_a_terminal() -> None:
    script = SCRIPT.replace("mininterval=0", "mininterval=0, enabled=False")
    assert _stderr_on_a_terminal(script) == ""


def test_render_command_in_a_pipe_writes_no_bar(tmp_path: Path) -> None:
    """``hgait render`` (a bar per frame on a terminal) piped: stderr stays empty."""
    video = tmp_path / "walk.mp4"
    argv = ["render", "--steps", "0", "--fps", "4", "--size", "96x64", "-o", str(video)]
    proc = subprocess.run(
        [sys.executable, "-m", "harmonic_gait.cli", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("\r") == 0 and "frame" not in proc.stderr
    assert f"wrote {video}" in proc.stdout
