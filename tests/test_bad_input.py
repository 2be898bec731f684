"""Every subcommand against a table of a user's mistakes: one line, exit 2, no work done.

Each case names one mistake (an unresolvable host, an unwritable output, a missing input
file, an out-of-range value of a numeric flag, a wrong output suffix) and the text the
message must contain (the flag the user typed, or the value for a positional argument).
A case passes when ``hgait`` exits with code 2, prints exactly one line on stderr and
nothing on stdout (it was refused before any work started), prints no traceback, and
leaves its working folder empty (no output folder created before refusing).
"""

from __future__ import annotations

import argparse
import errno
import functools
import math
import os
import re
import shlex
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.cli import describe_os_error, main
from harmonic_gait.commands.common import (
    gait_value,
    host_name,
    host_port,
    port_number,
    port_or_any,
    positive_float,
    positive_int,
)
from harmonic_gait.exceptions import ConfigError, check_seconds
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.io import check_output_file, check_output_folder
from harmonic_gait.robot.robotfile import ROBOTS_DIR

UNWRITABLE = "/proc/forbidden"
"""Nothing can be created under ``/proc``, not even by root."""

LAB_XML = ROBOTS_DIR / "lab_biped.xml"
"""A model every robot case can start from (the shipped laboratory biped)."""

LAB_TOML = ROBOTS_DIR / "lab_biped.toml"
"""The shipped laboratory biped's robot file (a robot every ``--robot`` case can use)."""

NETWORK_COMMANDS = frozenset({"stream", "listen", "command", "design"})
"""Commands that would run until stopped if a bad value got through: run them in a
subprocess with a timeout instead of in the test process."""


@dataclass(frozen=True)
class Case:
    """One mistake: ``argv`` (``{missing}`` is a file that does not exist) and the text
    the one-line message must contain."""

    name: str
    argv: tuple[str, ...]
    names: str


def case(name: str, names: str, command_line: str) -> Case:
    """A case from its command line (shell words; ``{unwritable}`` is :data:`UNWRITABLE`)."""
    line = command_line.replace("{unwritable}", UNWRITABLE).replace("{lab_xml}", str(LAB_XML))
    line = line.replace("{lab_toml}", str(LAB_TOML))
    return Case(name, tuple(shlex.split(line)), names)


CASES: list[Case] = [
    # preset
    case("preset-suffix", "-o", "preset paper -o paper.txt"),
    case("preset-unwritable", "-o", "preset paper -o {unwritable}/paper.toml"),
    case("preset-no-folder", "-o", "preset paper -o no/such/dir/paper.toml"),
    case("preset-unknown", "banana", "preset banana"),
    case("preset-robot-unknown", "banana", "preset banana --robot {lab_toml} -o g.toml"),
    case("preset-robot-missing", "--robot", "preset paper --robot {missing} -o g.toml"),
    case("preset-robot-not-toml", "/proc/version", "preset paper --robot /proc/version -o g.toml"),
    case("preset-robot-suffix", "-o", "preset paper --robot {lab_toml} -o g.txt"),
    case("preset-robot-no-folder", "-o", "preset paper --robot {lab_toml} -o no/dir/g.toml"),
    case(
        "preset-robot-unwritable", "-o", "preset paper --robot {lab_toml} -o {unwritable}/g.toml"
    ),
    case("preset-robot-no-name", "NAME", "preset --robot {lab_toml}"),
    case("preset-set-bad", "--set", "preset paper --robot {lab_toml} --set speed=-1"),
    # info
    case("info-missing-gait", "--gait", "info --gait {missing}"),
    case("info-unknown-preset", "--preset", "info --preset banana"),
    case("info-steps-negative", "--steps", "info --steps -1"),
    case("info-steps-fraction", "--steps", "info --steps 1.5"),
    case("info-rate-negative", "--rate", "info --rate -200"),
    case("info-rate-zero", "--rate", "info --rate 0"),
    case("info-rate-nan", "--rate", "info --rate nan"),
    # frames
    case("frames-suffix", "-o", "frames -o f.xlsx"),
    case("frames-no-folder", "-o", "frames -o nonexistent/dir/f.csv"),
    case("frames-unwritable", "-o", "frames -o {unwritable}/f.csv"),
    case("frames-output-is-folder", "-o", "frames -o /tmp"),
    case("frames-rate-negative", "--rate", "frames --rate -200 -o f.csv"),
    case("frames-steps-negative", "--steps", "frames --steps -1 -o f.csv"),
    case("frames-missing-gait", "--gait", "frames --gait {missing} -o f.csv"),
    # plot
    case("plot-unwritable", "--out", "plot --out {unwritable}"),
    case("plot-out-is-file", "--out", "plot --out /proc/version"),
    case("plot-module-negative", "--module", "plot --module -1 --out figs"),
    case("plot-module-too-large", "--module", "plot --module 99 --out figs"),
    case("plot-format", "--format", "plot --format gif --out figs"),
    case("plot-missing-robot", "--robot", "plot --robot {missing} --out figs"),
    case("plot-rate-zero", "--rate", "plot --rate 0 --out figs"),
    # ik
    case("ik-suffix", "-o", "ik -o joints.txt"),
    case("ik-plot-suffix", "--plot", "ik -o joints.csv --plot joints.pdf"),
    case("ik-unwritable", "-o", "ik -o {unwritable}/joints.csv"),
    case("ik-missing-robot", "--robot", "ik --robot {missing} -o joints.csv"),
    case("ik-steps-negative", "--steps", "ik --steps -2 -o joints.csv"),
    case("ik-rate-zero", "--rate", "ik --rate 0 -o joints.csv"),
    # render
    case("render-suffix", "-o", "render -o x.gif"),
    case("render-unwritable", "-o", "render -o {unwritable}/walk.mp4"),
    case("render-fps-zero", "--fps", "render --fps 0 -o walk.mp4"),
    case("render-size-zero", "--size", "render --size 0x480 -o walk.mp4"),
    case("render-size-odd", "--size", "render --size 641x480 -o walk.mp4"),
    case("render-size-huge", "--size", "render --size 100000x480 -o walk.mp4"),
    case("render-still-negative", "--still", "render --still -1 -o walk.mp4"),
    case("render-still-after-walk", "--still", "render --still 1e6 -o walk.mp4"),
    case("render-still-out", "--still-out", "render --still 1 --still-out {unwritable}"),
    case("render-camera", "--camera", "render --camera side,distance=-1 -o w.mp4"),
    case("render-steps-negative", "--steps", "render --steps -1 -o walk.mp4"),
    case("render-missing-robot", "--robot", "render --robot {missing} -o w.mp4"),
    # simulate
    case("simulate-unwritable", "--out", "simulate --steps 1 --out {unwritable}"),
    case("simulate-decimation", "--decimation", "simulate --steps 0 --decimation 0 --out s"),
    case("simulate-steps-negative", "--steps", "simulate --steps -1 --out s"),
    case("simulate-rate-zero", "--rate", "simulate --rate 0 --out s"),
    case("simulate-format", "--format", "simulate --format gif --out s"),
    case("simulate-missing-robot", "--robot", "simulate --robot {missing} --out s"),
    case("simulate-as-robot", "--as-robot", "simulate --as-robot 127.0.0.1 --out s"),
    case("simulate-as-robot-host", "--as-robot", "simulate --as-robot nohost:9870 --out s"),
    case(
        "simulate-sensors-to", "--sensors-to", "simulate --as-robot 127.0.0.1:9 --sensors-to x:0"
    ),
    case(
        "simulate-sensor-rate", "--sensor-rate", "simulate --as-robot 127.0.0.1:9 --sensor-rate 0"
    ),
    case(
        "simulate-sensor-rate-high",
        "--sensor-rate",
        "simulate --as-robot 127.0.0.1:9 --sensor-rate 5000 --out s",
    ),
    case(
        "simulate-first-frame-timeout",
        "--first-frame-timeout",
        "simulate --as-robot 127.0.0.1:9 --first-frame-timeout 0 --out s",
    ),
    case(
        "simulate-idle-timeout",
        "--idle-timeout",
        "simulate --as-robot 127.0.0.1:9 --idle-timeout -1 --out s",
    ),
    case("simulate-push-key", "--push", "simulate --push t=1,fx=2,fy=0,fz=3 --out s"),
    case("simulate-push-missing", "--push", "simulate --push t=1,fx=2 --out s"),
    case("simulate-push-number", "--push", "simulate --push t=1,fx=lots,fy=0 --out s"),
    case("simulate-push-duration", "--push", "simulate --push t=1,fx=2,fy=0,duration=0 --out s"),
    case("simulate-push-time", "--push", "simulate --push t=-1,fx=2,fy=0 --out s"),
    case("simulate-slope-wall", "--slope", "simulate --slope 90 --out s"),
    case("simulate-slope-nan", "--slope", "simulate --slope nan --out s"),
    case("simulate-mass-scale", "--mass-scale", "simulate --mass-scale 0 --out s"),
    case("simulate-com-offset", "--com-offset", "simulate --com-offset 0.1 --out s"),
    case("simulate-com-offset-inf", "--com-offset", "simulate --com-offset 0,inf --out s"),
    case("simulate-drive-scale", "--drive-scale", "simulate --drive-scale -1 --out s"),
    case("simulate-stabiliser-word", "--stabiliser", "simulate --stabiliser yes --out s"),
    case(
        "simulate-noise-negative",
        "--sensor-noise",
        "simulate --stabiliser on --sensor-noise -1 --out s",
    ),
    case(
        "simulate-noise-nan",
        "--sensor-noise",
        "simulate --stabiliser on --sensor-noise nan --out s",
    ),
    case(
        "simulate-latency-negative",
        "--sensor-latency",
        "simulate --stabiliser on --sensor-latency -2 --out s",
    ),
    case(
        "simulate-latency-fraction",
        "--sensor-latency",
        "simulate --stabiliser on --sensor-latency 1.5 --out s",
    ),
    case("simulate-noise-open-loop", "--sensor-noise", "simulate --sensor-noise 1 --out s"),
    case(
        "simulate-latency-open-loop",
        "--sensor-latency",
        "simulate --stabiliser off --sensor-latency 3 --out s",
    ),
    case(
        "simulate-as-robot-stabiliser",
        "--stabiliser",
        "simulate --as-robot 127.0.0.1:9 --stabiliser on --out s",
    ),
    case(
        "simulate-as-robot-feedforward",
        "--feedforward",
        "simulate --as-robot 127.0.0.1:9 --feedforward on --out s",
    ),
    case("simulate-feedforward-choice", "--feedforward", "simulate --feedforward maybe --out s"),
    # robustness
    case("robustness-unwritable", "--out", "robustness --out {unwritable}"),
    case("robustness-steps", "--steps", "robustness --steps 2 --out r"),
    case("robustness-jobs", "--jobs", "robustness --jobs 0 --out r"),
    case("robustness-feedforward", "--feedforward", "robustness --feedforward 1 --out r"),
    case("ik-feedforward", "--feedforward", "ik --feedforward yes -o j.csv"),
    case("simulate-cop-bound-zero", "--cop-bound", "simulate --cop-bound 0 --out s"),
    case("simulate-cop-bound-text", "--cop-bound", "simulate --cop-bound wide --out s"),
    case("robustness-cop-bound-text", "--cop-bound", "robustness --cop-bound automatic --out r"),
    case("robustness-cop-bound", "--cop-bound", "robustness --cop-bound -0.01 --out r"),
    case(
        "simulate-as-robot-cop-bound",
        "--cop-bound",
        "simulate --as-robot 127.0.0.1:9 --cop-bound 0.03 --out s",
    ),
    case("robustness-impulse-max", "--impulse-max", "robustness --impulse-max 0 --out r"),
    case("robustness-impulse-tol", "--impulse-tol", "robustness --impulse-tol -1 --out r"),
    case("robustness-slope-max", "--slope-max", "robustness --slope-max 90 --out r"),
    case("robustness-slope-tol", "--slope-tol", "robustness --slope-tol 0 --out r"),
    case("robustness-scale-min", "--scale-min", "robustness --scale-min 2 --out r"),
    case("robustness-scale-max", "--scale-max", "robustness --scale-max 0.5 --out r"),
    case("robustness-scale-tol", "--scale-tol", "robustness --scale-tol 0 --out r"),
    case("robustness-duration", "--push-duration", "robustness --push-duration 0 --out r"),
    case("robustness-missing-robot", "--robot", "robustness --robot {missing} --out r"),
    case("robustness-format", "--format", "robustness --format gif --out r"),
    case("robustness-mode", "--mode", "robustness --mode closed --out r"),
    case("robustness-limits", "--limits", "robustness --limits push slopes --out r"),
    # run
    case("run-unwritable", "--out", "run --out {unwritable}"),
    case("run-steps-negative", "--steps", "run --steps -1 --out r"),
    case("run-rate-zero", "--rate", "run --rate 0 --out r"),
    case("run-missing-gait", "--gait", "run --gait {missing} --out r"),
    # fit
    case("fit-suffix", "-o", "fit -o gait.txt"),
    case("fit-no-folder", "-o", "fit -o no/dir/gait.toml"),
    case("fit-plot-suffix", "--plot", "fit -o g.toml --plot fit.pdf"),
    case("fit-json-suffix", "--json", "fit -o g.toml --json fit.txt"),
    case("fit-layers-large", "--layers", "fit -o g.toml --layers 5"),
    case("fit-layers-negative", "--layers", "fit -o g.toml --layers -1"),
    case("fit-zmp-inset-nan", "--zmp-inset", "fit -o g.toml --zmp-inset nan"),
    case("fit-missing-robot", "--robot", "fit -o g.toml --robot {missing}"),
    case("fit-modules-unknown", "--modules", "fit -o g.toml --modules start,stedy"),
    case("fit-modules-no-steady", "--modules", "fit -o g.toml --modules start,stop"),
    case("fit-modules-empty", "--modules", "fit -o g.toml --modules ''"),
    # compare
    case("compare-unknown-gait", "banana", "compare paper banana --steps 0"),
    case("compare-missing-gait", "{missing}", "compare paper {missing} --steps 0"),
    case("compare-steps-negative", "--steps", "compare paper --steps -1"),
    case("compare-unwritable", "--out", "compare paper --steps 0 --out {unwritable}"),
    # lipm
    case("lipm-suffix", "-o", "lipm -o lipm.pdf"),
    case("lipm-unwritable", "-o", "lipm -o {unwritable}/lipm.png"),
    case("lipm-rate-zero", "--rate", "lipm --rate 0 -o lipm.png"),
    case("lipm-steps-negative", "--steps", "lipm --steps -1 -o lipm.png"),
    # optimize
    case("optimize-trials-zero", "--trials", "optimize paper --trials 0 --out o0"),
    case("optimize-jobs-zero", "--jobs", "optimize paper --jobs 0 --out o0"),
    case("optimize-unwritable", "--out", "optimize paper --out {unwritable}"),
    case("optimize-missing-study", "{missing}", "optimize {missing} --out o0"),
    # tune (the robot is the shipped biped's file: {lab_toml})
    case("tune-missing-robot", "--robot", "tune --robot {missing} --speed 0.1 --out o0"),
    case("tune-speed-zero", "--speed", "tune --robot {lab_toml} --speed 0 --out o0"),
    case("tune-speed-negative", "--speed", "tune --robot {lab_toml} --speed -0.1 --out o0"),
    case("tune-speed-nan", "--speed", "tune --robot {lab_toml} --speed nan --out o0"),
    case("tune-speed-missing", "--speed", "tune --robot {lab_toml} --out o0"),
    case(
        "tune-step-zero",
        "--step-length",
        "tune --robot {lab_toml} --speed 0.1 --step-length 0 --out o0",
    ),
    case(
        "tune-step-text",
        "--step-length",
        "tune --robot {lab_toml} --speed 0.1 --step-length x --out o0",
    ),
    case(
        "tune-trials-zero", "--trials", "tune --robot {lab_toml} --speed 0.1 --trials 0 --out o0"
    ),
    case(
        "tune-trials-fraction",
        "--trials",
        "tune --robot {lab_toml} --speed 0.1 --trials 2.5 --out o0",
    ),
    case(
        "tune-minutes-zero",
        "--minutes",
        "tune --robot {lab_toml} --speed 0.1 --minutes 0 --out o0",
    ),
    case(
        "tune-trials-and-minutes",
        "--minutes",
        "tune --robot {lab_toml} --speed 0.1 --trials 5 --minutes 1 --out o0",
    ),
    case("tune-jobs-zero", "--jobs", "tune --robot {lab_toml} --speed 0.1 --jobs 0 --out o0"),
    case("tune-steps-zero", "--steps", "tune --robot {lab_toml} --speed 0.1 --steps 0 --out o0"),
    case("tune-seed-negative", "--seed", "tune --robot {lab_toml} --speed 0.1 --seed -1 --out o0"),
    case(
        "tune-stabiliser-word",
        "--stabiliser",
        "tune --robot {lab_toml} --speed 0.1 --stabiliser yes --out o0",
    ),
    case("tune-name-empty", "--name", "tune --robot {lab_toml} --speed 0.1 --name '' --out o0"),
    case("tune-unwritable", "--out", "tune --robot {lab_toml} --speed 0.1 --out {unwritable}"),
    case("tune-out-missing", "--out", "tune --robot {lab_toml} --speed 0.1"),
    case(
        "tune-storage",
        "--storage",
        "tune --robot {lab_toml} --speed 0.1 --storage redis://x --out o0",
    ),
    # stream
    case(
        "stream-log-open-loop",
        "--stabiliser-log",
        "stream --to 127.0.0.1:9 --joints --stabiliser-log s.csv --duration 0.5 --command-port 0",
    ),
    case(
        "stream-log-suffix",
        "--stabiliser-log",
        "stream --to 127.0.0.1:9 --joints --stabiliser on --stabiliser-log s.txt --duration 0.5",
    ),
    case(
        "stream-log-no-folder",
        "--stabiliser-log",
        "stream --to 127.0.0.1:9 --joints --stabiliser on --stabiliser-log no/dir/s.csv",
    ),
    case("stream-cop-bound-zero", "--cop-bound", "stream --to 127.0.0.1:9 --cop-bound 0"),
    case("stream-cop-bound-text", "--cop-bound", "stream --to 127.0.0.1:9 --cop-bound wide"),
    case("stream-unresolvable", "--to", "stream --to nohost:9870 --duration 0.5 --command-port 0"),
    case(
        "stream-refilter-without-bound",
        "--refilter",
        "stream --to 127.0.0.1:9 --refilter on --duration 0.5 --command-port 0",
    ),
    case(
        "stream-refilter-value",
        "--refilter",
        "stream --to 127.0.0.1:9 --cop-bound auto --refilter yes --duration 0.5 --command-port 0",
    ),
    case("stream-port", "--to", "stream --to 127.0.0.1:99999 --duration 0.5 --command-port 0"),
    case(
        "stream-rate-zero",
        "--rate",
        "stream --to 127.0.0.1:9 --rate 0 --duration 0.5 --command-port 0",
    ),
    case(
        "stream-rate-negative",
        "--rate",
        "stream --to 127.0.0.1:9 --rate -500 --duration 0.5 --command-port 0",
    ),
    case(
        "stream-command-port",
        "--command-port",
        "stream --to 127.0.0.1:9 --duration 0.5 --command-port 70000",
    ),
    case(
        "stream-duration-zero",
        "--duration",
        "stream --to 127.0.0.1:9 --command-port 0 --duration 0",
    ),
    case(
        "stream-steps-negative",
        "--steps",
        "stream --to 127.0.0.1:9 --steps -1 --duration 0.5 --command-port 0",
    ),
    case(
        "stream-missing-gait",
        "--gait",
        "stream --to 127.0.0.1:9 --gait {missing} --duration 0.5 --command-port 0",
    ),
    case(
        "stream-stabiliser-value",
        "--stabiliser",
        "stream --to 127.0.0.1:9 --stabiliser maybe --duration 0.5 --command-port 0",
    ),
    case(
        "stream-stabiliser-without-joints",
        "--stabiliser",
        "stream --to 127.0.0.1:9 --stabiliser on --duration 0.5 --command-port 0",
    ),
    case(
        "stream-feedforward-without-joints",
        "--feedforward",
        "stream --to 127.0.0.1:9 --feedforward on --duration 0.5 --command-port 0",
    ),
    case(
        "stream-feedforward-value",
        "--feedforward",
        "stream --to 127.0.0.1:9 --joints --feedforward yes --duration 0.5 --command-port 0",
    ),
    case(
        "stream-sensor-port",
        "--sensor-port",
        "stream --to 127.0.0.1:9 --joints --stabiliser on --sensor-port 70000 --duration 0.5 "
        "--command-port 0",
    ),
    case(
        "stream-sensor-host",
        "--sensor-host",
        "stream --to 127.0.0.1:9 --joints --stabiliser on --sensor-host nohost --duration 0.5 "
        "--command-port 0",
    ),
    case(
        "stream-sensor-max-age",
        "--sensor-max-age",
        "stream --to 127.0.0.1:9 --sensor-max-age 0 --duration 0.5 --command-port 0",
    ),
    case(
        "stream-sensor-hold",
        "--sensor-hold",
        "stream --to 127.0.0.1:9 --sensor-hold -1 --duration 0.5 --command-port 0",
    ),
    case(
        "stream-sensor-decay",
        "--sensor-decay",
        "stream --to 127.0.0.1:9 --sensor-decay nan --duration 0.5 --command-port 0",
    ),
    # listen
    case("listen-port", "--port", "listen --port 99999 --duration 0.5"),
    case("listen-unresolvable", "--host", "listen --port 9 --host nohost"),
    case("listen-duration-zero", "--duration", "listen --port 9 --duration 0"),
    case(
        "listen-idle-timeout", "--idle-timeout", "listen --port 9 --duration 0.5 --idle-timeout -1"
    ),
    # robot init
    case("robot-missing-model", "MODEL", "robot init {missing} -o r.toml"),
    case("robot-suffix", "-o", "robot init src/harmonic_gait/robots/lab_biped.xml -o r.txt"),
    case(
        "robot-unwritable",
        "-o",
        "robot init src/harmonic_gait/robots/lab_biped.xml -o {unwritable}/r.toml",
    ),
    case(
        "robot-package-dir",
        "--package-dir",
        "robot init src/harmonic_gait/robots/lab_biped.xml --package-dir /nonexistent -o r.toml",
    ),
    case(
        "robot-package-dist",
        "--package-dir",
        "robot init src/harmonic_gait/robots/lab_biped.xml --package-dir python:no-such-dist "
        "-o r.toml",
    ),
    case(
        "robot-feet",
        "--feet",
        "robot init {lab_xml} --feet a b -o r.toml",
    ),
    case(
        "robot-armature-role", "--armature", "robot init {lab_xml} --armature elbow=0.1 -o r.toml"
    ),
    case(
        "robot-armature-value", "--armature", "robot init {lab_xml} --armature knee=-1 -o r.toml"
    ),
    case("robot-armature-text", "--armature", "robot init {lab_xml} --armature knee -o r.toml"),
    case("robot-armature-nan", "--armature", "robot init {lab_xml} --armature knee=nan -o r.toml"),
    # design (refused before the server starts)
    case("design-port", "--port", "design --port 99999"),
    case("design-host", "--host", "design --host nohost"),
    case("design-missing-gait", "--gait", "design --gait {missing}"),
    case("design-file-suffix", "--file", "design --file x.txt"),
    case("design-file-unwritable", "--file", "design --file {unwritable}/x.toml"),
    case("design-steps", "--steps", "design --steps -1"),
    # command
    case("command-unresolvable", "nohost", "command nohost:9871 stop"),
    case("command-port", "99999", "command 127.0.0.1:99999 stop"),
    case("command-timeout", "--timeout", "command 127.0.0.1:9 stop --timeout 0"),
]


def _params() -> list[object]:
    return [pytest.param(c, id=c.name) for c in CASES]


@functools.cache
def _subcommands() -> frozenset[str]:
    """The subcommands ``hgait --help`` lists."""
    proc_out = _run_in_process(["--help"])
    assert proc_out[0] == 0
    lines = proc_out[1].splitlines()
    start = lines.index("  COMMAND") + 1
    names = set()
    for line in lines[start:]:
        if not line.startswith("    "):
            break
        if not line.startswith("     "):
            names.add(line.split()[0])
    return frozenset(names)


def _run_in_process(argv: list[str]) -> tuple[int, str, str]:
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _run_in_subprocess(argv: list[str], cwd: Path) -> tuple[int, str, str]:
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "harmonic_gait.cli", *argv],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=120,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"hgait {' '.join(argv)} still running after 120 s: nothing refused it")
    return proc.returncode, proc.stdout, proc.stderr


def _names(message: str, text: str) -> bool:
    """``text`` appears in ``message`` as a whole flag or word (``-o`` is not ``--out``)."""
    return re.search(rf"(?<![\w-]){re.escape(text)}(?![\w-])", message) is not None


def test_table_covers_every_subcommand() -> None:
    in_table = {c.argv[0] for c in CASES}
    assert _subcommands() == in_table


@pytest.mark.parametrize("bad", _params())
def test_mistake_is_one_line_before_any_work(
    bad: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    missing = str(tmp_path / "missing.toml")
    argv = [a.replace("{missing}", missing) for a in bad.argv]
    names = bad.names.replace("{missing}", missing)
    # a subcommand that does not exist would pass every check below (argparse refuses it)
    assert bad.argv[0] in _subcommands(), f"hgait {bad.argv[0]} is not a subcommand"
    if bad.argv[0] in NETWORK_COMMANDS:
        code, out, err = _run_in_subprocess(argv, work)
    else:
        monkeypatch.chdir(work)
        code, out, err = _run_in_process(argv)
    assert "Traceback" not in out + err
    lines = err.splitlines()
    assert (code, len(lines), out) == (2, 1, ""), (code, err, out)
    assert lines[0].startswith("hgait") and ": error: " in lines[0]
    assert _names(lines[0], names), f"{lines[0]!r} does not name {names!r}"
    assert not list(work.iterdir()), "something was created before the refusal"


ISSUE_CASES = [
    # the issue's command lines; the stream bounded, on a free command port
    case(
        "issue-stream-nohost",
        "--to",
        "stream --preset paper --to nohost:9870 --duration 1 --command-port 0",
    ),
    case("issue-simulate-proc", "--out", "simulate --preset paper --steps 1 --out {unwritable}"),
    case("issue-frames-rate", "--rate", "frames --rate -200 -o f.csv"),
]


@pytest.mark.parametrize(
    "bad",
    [pytest.param(c, id=c.name) for c in ISSUE_CASES],
)
def test_issue_cases_in_a_real_process(bad: Case, tmp_path: Path) -> None:
    """The measured cases of issue 10, run as a user runs them: stderr of the process."""
    code, out, err = _run_in_subprocess(list(bad.argv), tmp_path)
    assert "Traceback" not in out + err
    assert (code, len(err.splitlines()), out) == (2, 1, ""), (code, err, out)
    assert _names(err, bad.names), err
    assert not list(tmp_path.iterdir())


def test_parser_error_is_one_line_without_usage() -> None:
    code, out, err = _run_in_process(["frames", "--steps"])  # value missing: argparse's own
    assert code == 2 and out == ""
    assert err == "hgait frames: error: argument --steps: expected one argument\n"
    code, out, err = _run_in_process([])
    assert (code, out) == (2, "")
    assert err == "hgait: error: the following arguments are required: COMMAND\n"


def test_os_error_is_described_in_one_line() -> None:
    denied = OSError(errno.EACCES, os.strerror(errno.EACCES), "/srv/out/f.csv")
    assert describe_os_error(denied) == "/srv/out/f.csv: Permission denied"
    unresolved = socket.gaierror(socket.EAI_NONAME, "Name or service not known")
    assert describe_os_error(unresolved) == "Name or service not known (gaierror)"


def test_rate_flag_has_the_gait_files_limits() -> None:
    """``--rate`` and ``--set rate=`` refuse the same values for the same reason."""
    for value in ("0", "-200", "100001"):
        code, _, via_flag = _run_in_process(["info", "--rate", value])
        assert code == 2
        with pytest.raises(ConfigError) as via_file:
            load_preset("paper", {"rate": float(value)})
        assert via_flag.rstrip().endswith(via_file.value.allowed)
    assert gait_value("rate")("100000") == 100000.0  # the upper end is allowed


def test_number_types_at_their_bounds() -> None:
    assert port_number("1") == 1 and port_number("65535") == 65535
    assert port_or_any("0") == 0 and port_or_any("65535") == 65535
    with pytest.raises(argparse.ArgumentTypeError):
        port_or_any("65536")
    for text in ("0", "65536", "-1", "80.5", "http"):
        with pytest.raises(argparse.ArgumentTypeError):
            port_number(text)
    assert positive_int("1") == 1
    with pytest.raises(argparse.ArgumentTypeError, match="greater than or equal to 1"):
        positive_int("0")
    assert positive_float("1e-9") == 1e-9
    for text in ("0", "-1", "nan", "inf", "fast"):
        with pytest.raises(argparse.ArgumentTypeError):
            positive_float(text)


def test_a_time_must_be_finite_and_positive_and_says_so() -> None:
    for value in (1e-9, 2, 0.5, np.float32(0.25), None):
        check_seconds("t", value, source="f.toml")  # None: not set
    check_seconds("t", 0.0, source="f.toml", allow_zero=True)
    for value, allow_zero, allowed in [
        (0.0, False, "a finite time > 0 s"),
        (-1.0, False, "a finite time > 0 s"),
        (math.inf, False, "a finite time > 0 s"),
        (math.nan, True, "a finite time >= 0 s"),
        (-1e-12, True, "a finite time >= 0 s"),
        (math.inf, True, "a finite time >= 0 s"),
        ("soon", False, "a finite time > 0 s"),
    ]:
        with pytest.raises(ConfigError) as err:
            check_seconds("t", value, source="f.toml", allow_zero=allow_zero)
        assert str(err.value) == f"f.toml: t = {value!r}: {allowed}"


def test_host_port_is_parsed_and_resolved() -> None:
    assert host_port("127.0.0.1:9870") == ("127.0.0.1", 9870)
    assert host_port("[::1]:9870") == ("::1", 9870)
    assert host_port("localhost:1") == ("localhost", 1)
    assert host_name("localhost") == "localhost"
    with pytest.raises(argparse.ArgumentTypeError, match="'nohost': cannot resolve the host"):
        host_name("nohost")
    for text, reason in (
        ("127.0.0.1", "expected HOST:PORT"),
        (":9870", "expected HOST:PORT"),
        ("127.0.0.1:0", "port"),
        ("nohost:9870", "cannot resolve the host"),
    ):
        with pytest.raises(argparse.ArgumentTypeError, match=reason):
            host_port(text)


def test_output_file_checks(tmp_path: Path) -> None:
    suffixes = (".csv", ".npz")
    assert check_output_file(tmp_path / "f.CSV", suffixes) == tmp_path / "f.CSV"
    for path, reason in (
        (tmp_path / "f.xlsx", "must end in .csv or .npz"),
        (tmp_path / "f", "must end in .csv or .npz"),
        (tmp_path / "no" / "f.csv", f"folder {tmp_path / 'no'} does not exist"),
        (Path(UNWRITABLE) / "f.csv", "does not exist"),
        (Path("/proc/f.csv"), "cannot write in folder /proc"),
    ):
        with pytest.raises(ConfigError, match=re.escape(reason)):
            check_output_file(path, suffixes, source="-o")
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(ConfigError, match="is a folder"):
        check_output_file(tmp_path / "d.csv", suffixes)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv"]  # no probe left behind


def test_output_folder_checks_create_nothing(tmp_path: Path) -> None:
    deep = tmp_path / "a" / "b" / "c"
    assert check_output_folder(deep) == deep
    assert not (tmp_path / "a").exists()
    (tmp_path / "file").write_text("x")
    for path, reason in (
        (tmp_path / "file", "is a file"),
        (tmp_path / "file" / "sub", f"is inside the file {tmp_path / 'file'}"),
        (Path(UNWRITABLE), "cannot write in folder /proc"),
    ):
        with pytest.raises(ConfigError, match=re.escape(reason)):
            check_output_folder(path, source="--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
