"""The generator's commands as a user meets them: files written, headers, figures."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.cli import main
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from robot_files import lab_robot_variant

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


FIGURE_LABELS: dict[str, tuple[str, ...]] = {
    "walk": ("x [m]", "y [m]", "z [m]", "angle [rad]", "t [s]"),
    "timing": ("time in module [s]",),
    "footprints": ("x [m]", "y [m]"),
    "joints": ("hip_yaw [rad]", "knee [rad]", "ankle_roll [rad]", "t [s]"),
}
"""The figures of ``hgait plot`` and axis labels each must carry (paper Figs. 7, 9)."""

FIGURE_DPI = 120
"""Resolution of the package's PNG figures, in [pixel / inch]."""


def read_svg(path: Path) -> tuple[float, float, list[str]]:
    """Width and height in [pt] and the texts of an SVG drawn by matplotlib.

    matplotlib draws text as paths and keeps each text in a comment before its glyphs.
    """
    import xml.etree.ElementTree as ET

    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(path, parser=parser).getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    width, height = (float(root.attrib[k].removesuffix("pt")) for k in ("width", "height"))
    texts = [str(el.text).strip() for el in root.iter() if el.tag is ET.Comment]
    return width, height, texts


def test_plot_writes_figures(tmp_path: Path) -> None:
    from matplotlib.colors import to_rgb
    from PIL import Image

    for fmt in ("png", "svg"):
        argv = ["plot", "--steps", "2", "--rate", "20", "--out", str(tmp_path / fmt)]
        assert main([*argv, "--format", fmt]) == 0
    for name, labels in FIGURE_LABELS.items():
        width_pt, height_pt, texts = read_svg(tmp_path / "svg" / f"{name}.svg")
        assert set(labels) <= set(texts), f"{name}.svg lacks {set(labels) - set(texts)}"
        with Image.open(tmp_path / "png" / f"{name}.png") as image:
            assert image.format == "PNG"
            rgb = np.asarray(image.convert("RGB"), dtype=int)
        # the same figure by two backends: PNG pixels = SVG points / 72 * dpi (text metrics
        # differ a little between the two, so the tight crop differs by a few pixels)
        height_px, width_px = rgb.shape[:2]
        assert width_px == pytest.approx(width_pt / 72 * FIGURE_DPI, rel=0.01)
        assert height_px == pytest.approx(height_pt / 72 * FIGURE_DPI, rel=0.01)
        # not blank: the left leg drawn in blue and the right in red, beside grey axes
        chromatic = rgb.max(axis=-1) - rgb.min(axis=-1) > 60
        blue, red = (np.argmax(to_rgb(c)) for c in ("tab:blue", "tab:red"))
        assert (chromatic & (rgb.argmax(axis=-1) == blue)).sum() > 500, name
        assert (chromatic & (rgb.argmax(axis=-1) == red)).sum() > 500, name
    assert not list(tmp_path.glob("*/.*"))  # no temporary files left behind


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

    from harmonic_gait.sim.simulation import SimOptions

    assert main(["run", "--steps", "1", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["gait"]["steps"] == 1
    measured = summary["characteristics"]["measured"]
    assert measured["step_length"] == pytest.approx(0.4, rel=0.01)
    assert summary["ik"]["max_residual"] < 1e-8
    sim = summary["simulation"]
    assert sim["fell"] is False and sim["steps_completed"] == 3
    # both loops: the open loop of the paper and the stabilised walk (docs/method.md §16)
    assert sim["stabilised"] is False and sim["stabiliser"] is None
    closed = summary["simulation_stabilised"]
    assert closed["stabilised"] is True and closed["fell"] is False
    assert closed["stabiliser"]["rate"] == 500.0
    assert closed["single_support_rms_foot_moment_Nm"] < sim["single_support_rms_foot_moment_Nm"]
    # and open loop with the compliance feedforward (docs/method.md §7.10)
    fed = summary["simulation_feedforward"]
    assert fed["feedforward"] is True and fed["stabilised"] is False and fed["fell"] is False
    assert sim["feedforward"] is False and closed["feedforward"] is False
    assert fed["peak_foot_moment_Nm"] < 0.5 * sim["peak_foot_moment_Nm"]
    # the summary's whole-walk figures, recomputed from the series the job wrote (every
    # 5th step of 1 ms: a subset of the samples the summary read)
    with np.load(tmp_path / "simulation" / "series.npz") as z:
        t, single, swing_side = z["t"], z["single_support"], z["swing_side"]
        force, moment, com = z["foot_force"], z["foot_moment"], z["com"]
    step = float(np.median(np.diff(t)))
    contact = force[:, :, 2] > SimOptions().contact_threshold
    lifted = np.flatnonzero(single)
    walking = (np.arange(t.size) >= lifted[0]) & (np.arange(t.size) <= lifted[-1])
    start, end = sim["whole_walk_s"]
    assert t[lifted[0]] - step < start <= t[lifted[0]] + 1e-9
    assert t[lifted[-1]] - 1e-9 <= end < t[lifted[-1]] + step
    m = np.hypot(moment[..., 0], moment[..., 1])[contact & walking[:, None]]
    assert m.max() <= sim["peak_foot_moment_Nm"] + 1e-9  # a subset cannot exceed the peak
    assert sim["peak_foot_moment_Nm"] == pytest.approx(m.max(), rel=0.01)
    assert sim["rms_foot_moment_Nm"] == pytest.approx(np.sqrt(np.mean(m**2)), rel=0.005)
    rows = np.arange(t.size)
    support = np.where(swing_side > 0, 1, 0)  # left swings: the right foot supports
    on_support = single & contact[rows, support]
    m_single = np.hypot(moment[rows, support, 0], moment[rows, support, 1])[on_support]
    assert m_single.max() <= sim["single_support_peak_foot_moment_Nm"] + 1e-9
    assert sim["single_support_rms_foot_moment_Nm"] == pytest.approx(
        np.sqrt(np.mean(m_single**2)), rel=0.005
    )
    i, j = lifted[0], lifted[-1]
    distance = np.hypot(*(com[j, :2] - com[i, :2]))
    assert sim["distance_m"] == pytest.approx(distance, abs=0.002)
    assert sim["mean_speed_mps"] == pytest.approx(sim["distance_m"] / (end - start), rel=1e-12)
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
        "foot_loads_stabilised.png",
        "simulation_stabilised/series.npz",
        "foot_loads_feedforward.png",
        "simulation_feedforward/series.npz",
        "stabiliser_stabilised.png",
        "stabiliser_closed_loop.png",
    ):
        assert (tmp_path / name).stat().st_size > 1000
    # the closed loops' stabiliser logs (docs/method.md §16.10): a row a tick, 500 Hz
    for key in ("simulation_stabilised", "simulation_closed_loop"):
        lines = (tmp_path / key / "stabiliser.csv").read_text().splitlines()
        assert lines[0].split(",")[:3] == ["t", "dcm_error_x", "dcm_error_y"]
        t = np.array([float(row.split(",", 1)[0]) for row in lines[1:]])
        assert (
            np.allclose(np.diff(t), 0.002)
            and len(t) == round(summary[key]["duration_s"] * 500) + 1
        )
    assert not (tmp_path / "simulation" / "stabiliser.csv").exists()
    assert not (tmp_path / "stabiliser.png").exists()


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


def test_child_processes_run_the_package_the_tests_import() -> None:
    """The tests' ``hgait`` and helper processes import the same files as the tests
    (``tests/conftest.py``): under mutmut, its mutated copy, not the editable
    install's tree, so that a test whose check runs in a child can kill a mutant."""
    import subprocess
    import sys

    import harmonic_gait

    done = subprocess.run(
        [sys.executable, "-c", "import harmonic_gait; print(harmonic_gait.__file__)"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert Path(done.stdout.strip()).resolve() == Path(harmonic_gait.__file__).resolve()


HEAVY_PACKAGES = ("mujoco", "scipy", "matplotlib", "optuna", "viser", "trimesh", "OpenGL")
"""What a command imports for its work, never for parsing its command line."""


def test_parsing_a_command_line_imports_no_simulator_solver_or_plotter(tmp_path: Path) -> None:
    """Every ``hgait`` call builds the parser of every subcommand, so a heavy import at
    the top of one command module slows every call, a refused flag's one line too (it
    took 1.8 s where it now takes 0.6). In a fresh interpreter: the whole parser built,
    ``--help`` and a refused flag of each subcommand, and none of
    :data:`HEAVY_PACKAGES` loaded; then ``hgait ik`` on a robot file with a wrong value,
    to show the check sees a package that a command's work does load (reading a robot
    file loads ``mujoco``)."""
    import subprocess
    import sys

    robot, out = tmp_path / "robot.toml", tmp_path / "joints.csv"
    script = (
        "import contextlib, io, sys\n"
        "from harmonic_gait.cli import main\n"
        "codes = []\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
        "    codes.append(main(['--help']))\n"
        "    for command in sys.argv[1:]:\n"
        "        codes.append(main([command, '--no-such-flag']))\n"
        f"    heavy = sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY_PACKAGES!r}))\n"
        f"    codes.append(main(['ik', '--robot', {str(robot)!r}, '-o', {str(out)!r}]))\n"
        "after = sorted({m.split('.')[0] for m in sys.modules} & {'mujoco'})\n"
        "print(codes, heavy, after)\n"
    )
    commands = _subcommands()
    robot.write_text("[robot]\nmodel = 3\n")
    done = subprocess.run(
        [sys.executable, "-c", script, *commands],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    codes = [0] + [2] * len(commands) + [2]
    assert done.stdout.strip() == f"{codes} [] ['mujoco']", done.stdout + done.stderr


def _help(argv: list[str]) -> str:
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    return out.getvalue()


def _subcommands() -> list[str]:
    """The subcommands ``hgait --help`` lists under COMMAND."""
    lines = _help(["--help"]).splitlines()
    start = lines.index("  COMMAND") + 1
    names = []
    for line in lines[start:]:
        if not line.startswith("    "):
            break
        if not line.startswith("     "):
            names.append(line.split()[0])
    return names


def _help_entries(text: str) -> list[tuple[str, str]]:
    """``(invocation, help)`` of every argument of an argparse help text."""
    entries: list[tuple[str, str]] = []
    for line in text.splitlines():
        if line.startswith("  ") and not line.startswith("   "):
            invocation, _, help_text = line[2:].partition("  ")
            entries.append((invocation.strip(), help_text.strip()))
        elif line.startswith("   ") and entries:
            invocation, help_text = entries[-1]
            entries[-1] = (invocation, f"{help_text} {line.strip()}".strip())
    return entries


def _optional_in_usage(usage: str, flag: str) -> bool:
    """``flag`` stands inside ``[...]`` in the usage line."""
    found = re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", usage)
    assert found is not None, f"{flag} not in {usage!r}"
    before = usage[: found.start()]
    return before.count("[") > before.count("]")


def test_every_subcommand_is_listed() -> None:
    expected = {"preset", "info", "frames", "plot", "ik", "render", "simulate", "run"}
    expected |= {"fit", "compare", "lipm", "optimize", "stream", "listen"}
    assert expected <= set(_subcommands())


@pytest.mark.parametrize("command", _subcommands())
def test_help_has_a_description_and_every_default(
    command: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``hgait CMD --help``: a description; each option a help text, with its default."""
    monkeypatch.setenv("COLUMNS", "300")  # one line per entry where argparse allows
    usage, _, body = _help([command, "--help"]).partition("\n\n")
    description = body.split("\n\n")[0]
    assert not description.endswith(":"), f"hgait {command} has no description"
    for invocation, help_text in _help_entries(body.split("\n\n", 1)[1]):
        if invocation == "-h, --help":
            continue
        assert help_text, f"hgait {command}: {invocation} has no help text"
        flags = [part.split()[0] for part in invocation.split(", ")]
        takes_value = " " in invocation.split(", ")[0]
        if flags[0].startswith("-") and takes_value and _optional_in_usage(usage, flags[0]):
            assert "(default: " in help_text, f"hgait {command}: {invocation}: no default"


def test_output_flags_follow_one_rule(monkeypatch: pytest.MonkeyPatch) -> None:
    """``-o`` always names a FILE, ``--out`` always a DIR."""
    monkeypatch.setenv("COLUMNS", "300")
    seen = set()
    for command in _subcommands():
        for invocation, _ in _help_entries(_help([command, "--help"])):
            for part in invocation.split(", "):
                flag, _, metavar = part.partition(" ")
                if flag in ("-o", "--output", "--out"):
                    assert metavar == ("DIR" if flag == "--out" else "FILE"), (command, part)
                    seen.add(flag)
    assert seen == {"-o", "--output", "--out"}


def test_a_robot_files_com_height_is_used_unless_the_user_sets_one(tmp_path) -> None:
    """``--robot`` brings its ``com_height`` to the gait; ``--set`` or a gait file wins."""
    import argparse

    from harmonic_gait.commands.common import gait_on_robot
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.robot.robotfile import load_robot

    robot_file = lab_robot_variant(
        tmp_path, "com_height = 1.20", "com_height = 1.15", "lower.toml"
    )
    robot = load_robot(robot_file)
    paper = load_preset("paper")
    assert paper.gait.com_height == 1.20 and robot.com_height == 1.15

    def args(overrides: list[str], gait: str | None = None) -> argparse.Namespace:
        return argparse.Namespace(overrides=overrides, gait=gait)

    assert gait_on_robot(args([]), paper, robot).gait.com_height == 1.15
    kept = load_preset("paper", {"com_height": 1.1})
    assert gait_on_robot(args(["com_height=1.1"]), kept, robot).gait.com_height == 1.1
    assert gait_on_robot(args(["gait.com_height=1.1"]), kept, robot).gait.com_height == 1.1
    assert gait_on_robot(args([], gait="mine.toml"), paper, robot).gait.com_height == 1.20
    # other overrides do not keep the gait's height
    assert gait_on_robot(args(["speed=0.1"]), paper, robot).gait.com_height == 1.15
