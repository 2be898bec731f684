"""The generator's commands as a user meets them: files written, headers, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.cli import main
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk

HEADER = (
    "t,module,swing_side,swing_x,swing_y,swing_z,swing_roll,swing_pitch,swing_yaw,"
    "com_x,com_y,body_roll,body_pitch,body_yaw"
)


def test_frames_csv_header_and_content(tmp_path: Path) -> None:
    out = tmp_path / "frames.csv"
    assert (
        main(["frames", "--preset", "paper", "--steps", "2", "--rate", "50", "-o", str(out)]) == 0
    )
    lines = out.read_text().splitlines()
    assert lines[0].startswith(HEADER + ",")
    assert lines[1].split(",")[:3] == ["0", "0", "left"]
    frames = Frames.load(out)
    walk = plan_walk(load_preset("paper"), steps=2)
    expected = walk.frames(50)
    assert len(frames) == len(expected) == int(walk.duration * 50) + 1
    np.testing.assert_allclose(frames.pose, expected.pose, atol=1e-9)
    np.testing.assert_array_equal(frames.module, expected.module)
    np.testing.assert_array_equal(frames.swing_side, expected.swing_side)
    assert set(frames.module) == set(range(4))


def test_frames_npz(tmp_path: Path) -> None:
    out = tmp_path / "frames.npz"
    assert main(["frames", "--steps", "1", "-o", str(out)]) == 0
    frames = Frames.load(out)
    expected = plan_walk(load_preset("paper"), steps=1).frames()
    np.testing.assert_array_equal(frames.pose, expected.pose)
    np.testing.assert_array_equal(frames.acceleration, expected.acceleration)


@pytest.mark.parametrize("fmt", ["png", "svg"])
def test_plot_writes_figures(tmp_path: Path, fmt: str) -> None:
    assert main(["plot", "--steps", "2", "--out", str(tmp_path), "--format", fmt]) == 0
    for name in ("walk", "timing", "footprints"):
        path = tmp_path / f"{name}.{fmt}"
        assert path.stat().st_size > 5000
        head = path.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if fmt == "png" else b"<?xml" in head
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_info_prints_requested_and_measured(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "--steps", "10"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("mean_speed"))
    requested, measured = (float(v) for v in row.split()[1:3])
    assert requested == 0.08 and measured == pytest.approx(0.08, rel=0.01)


def test_preset_prints_and_lists(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["preset", "--list"]) == 0
    assert "paper" in capsys.readouterr().out.split()
    assert main(["preset", "paper"]) == 0
    assert "Table 2" in capsys.readouterr().out


def test_main_job_writes_figures_and_summary(tmp_path: Path) -> None:
    import json

    assert main(["run", "--steps", "1", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["gait"]["steps"] == 1
    measured = summary["characteristics"]["measured"]
    assert measured["step_length"] == pytest.approx(0.4, rel=0.01)
    assert summary["ik"]["max_residual"] < 1e-8
    sim = summary["simulation"]
    assert sim["fell"] is False and sim["steps_completed"] == 3
    assert 50 < sim["peak_foot_moment_Nm"] < 1000
    for name in (
        "walk.png",
        "timing.png",
        "footprints.png",
        "joints.png",
        "frames.csv",
        "foot_loads.png",
        "zmp_top.png",
        "fig9_comparison.png",
        "simulation/series.npz",
    ):
        assert (tmp_path / name).stat().st_size > 1000


def test_ik_command_header(tmp_path: Path) -> None:
    out = tmp_path / "joints.csv"
    assert main(["ik", "--steps", "0", "--rate", "20", "-o", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[:8] == [
        "t", "base_x", "base_y", "base_z", "base_qw", "base_qx", "base_qy", "base_qz"
    ]  # fmt: skip
    legs = [f"{s}_{j}" for s in ("left", "right") for j in (
        "hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")]  # fmt: skip
    assert header[8:20] == legs


def test_output_piped_into_a_closed_reader_is_no_traceback() -> None:
    import subprocess
    import sys

    script = f"'{sys.executable}' -m harmonic_gait.cli info --steps 2 | head -1"
    proc = subprocess.run(script, shell=True, capture_output=True, text=True, timeout=120)
    assert proc.stdout.startswith("gait 'paper'")
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr
