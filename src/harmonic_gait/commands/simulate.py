"""``hgait simulate``: replay a walk on the detailed model and measure it (docs/method.md §7, 8),
perturbed by pushes, a slope and model errors (§17)."""

from __future__ import annotations

import os

if "DISPLAY" not in os.environ:  # headless offscreen rendering for --video
    os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harmonic_gait.commands.common import (
    add_cop_bound_argument,
    add_feedforward_argument,
    add_gait_arguments,
    add_output_folder,
    add_robot_argument,
    blame_flags,
    cop_bound_of,
    feedforward_flag,
    gait_from_args,
    gait_on_robot,
    host_port,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)
from harmonic_gait.commands.stream import SENSOR_PORT, realtime_warnings_to_stderr
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.io import check_output_folder
from harmonic_gait.realtime.sensing import FIRST_FRAME_TIMEOUT_S, IDLE_TIMEOUT_S, SENSOR_RATE_HZ
from harmonic_gait.sim.perturbations import MAX_SLOPE_DEG, Perturbations, Push, parse_field

if TYPE_CHECKING:
    from harmonic_gait.gait.walk import Walk
    from harmonic_gait.realtime.asrobot import RobotPlay
    from harmonic_gait.robot.robotfile import Robot
    from harmonic_gait.sim.simulation import SimOptions, SimulationResult, Simulator


def _perturbation_type(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse ``type=`` from a perturbation parser: a bad value is one line naming
    the field, the value and what is allowed (argparse adds the flag)."""

    def check(text: str) -> Any:
        try:
            return parse(text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(
                f"{exc.field} = {exc.value!r}: {exc.allowed}"
            ) from None

    return check


def add_perturbation_arguments(parser: argparse.ArgumentParser) -> None:
    """``--push ... --slope DEG --mass-scale F --com-offset X,Y --drive-scale F``
    (docs/method.md §17)."""
    g = parser.add_argument_group("perturbations (docs/method.md §17)")
    g.add_argument(
        "--push",
        type=_perturbation_type(Push.parse),
        action="append",
        default=[],
        metavar="t=S,fx=N,fy=N,duration=S",
        help="a force on the base body, world frame: start time [s], force [N], how long "
        "[s] (duration defaults to 0.1); repeatable (default: no push)",
    )
    g.add_argument(
        "--slope",
        type=_perturbation_type(lambda text: parse_field("slope_deg", text)),
        default=0.0,
        metavar="DEG",
        help="ground pitch along the walking direction, positive uphill, "
        f"-{MAX_SLOPE_DEG:g} < DEG < {MAX_SLOPE_DEG:g}; gravity is turned (default: 0)",
    )
    g.add_argument(
        "--mass-scale",
        type=_perturbation_type(lambda text: parse_field("mass_scale", text)),
        default=1.0,
        metavar="F",
        help="factor > 0 on every body's mass and inertia (default: 1)",
    )
    g.add_argument(
        "--com-offset",
        type=_perturbation_type(lambda text: parse_field("com_offset", text)),
        default=(0.0, 0.0),
        metavar="X,Y",
        help="shift of the base body's centre of mass in its frame [m] (default: 0,0)",
    )
    g.add_argument(
        "--drive-scale",
        type=_perturbation_type(lambda text: parse_field("drive_scale", text)),
        default=1.0,
        metavar="F",
        help="factor > 0 on every drive's kp and kv (default: 1)",
    )


def perturbations_from_args(args: argparse.Namespace) -> Perturbations:
    """The :class:`Perturbations` the flags of :func:`add_perturbation_arguments` name."""
    return Perturbations(
        pushes=tuple(args.push),
        slope_deg=args.slope,
        mass_scale=args.mass_scale,
        com_offset=args.com_offset,
        drive_scale=args.drive_scale,
    )


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate a walk on the detailed model: foot moments, ZMP, falls, criteria",
        description="Simulate a walk on the detailed model: foot moments, ZMP, falls, criteria.",
    )
    add_gait_arguments(p)
    add_robot_argument(p)
    add_output_folder(p, default="simulation")
    add_perturbation_arguments(p)
    p.add_argument("--video", action="store_true", help="also write walk.mp4 (needs imageio)")
    p.add_argument(
        "--decimation",
        type=positive_int,
        default=5,
        metavar="N",
        help="write every N-th simulation step to series.npz/.csv; the criteria use every "
        "step (default: 5)",
    )
    p.add_argument(
        "--format", choices=("png", "svg"), default="png", help="figure format (default: png)"
    )
    add_stabiliser_arguments(p)
    add_feedforward_argument(
        p,
        "command the drives with the compliance feedforward: the planned motion's joint "
        "torques (inverse dynamics) over the position gain, so that the loaded servos hold "
        "the planned angles; open loop either way; off: the planned angles, the paper's "
        "detailed model",
    )
    add_cop_bound_argument(p, "plan the walk's CoM through the dynamics filter")
    add_as_robot_arguments(p)
    p.set_defaults(func=run)


def add_as_robot_arguments(p: argparse.ArgumentParser) -> None:
    """``--as-robot HOST:PORT`` and its options (docs/streaming.md section 7)."""
    g = p.add_argument_group(
        "the simulation playing the robot over UDP (docs/streaming.md section 7)"
    )
    g.add_argument(
        "--as-robot",
        type=host_port,
        metavar="HOST:PORT",
        help="play the robot in real time: receive joint frames on HOST:PORT (hgait stream "
        "--joints --to HOST:PORT), send sensor datagrams back (default: batch simulation)",
    )
    g.add_argument(
        "--sensors-to",
        type=host_port,
        default=("127.0.0.1", SENSOR_PORT),
        metavar="HOST:PORT",
        help=f"where the sensor datagrams go (default: 127.0.0.1:{SENSOR_PORT}, hgait stream's "
        "--sensor-port)",
    )
    g.add_argument(
        "--sensor-rate",
        type=positive_float,
        default=SENSOR_RATE_HZ,
        metavar="HZ",
        help=f"sensor datagrams per second, at most one per time step (default: {SENSOR_RATE_HZ:g})",
    )
    g.add_argument(
        "--first-frame-timeout",
        type=positive_float,
        default=FIRST_FRAME_TIMEOUT_S,
        metavar="S",
        help=f"wait this long for the first frame [s] (default: {FIRST_FRAME_TIMEOUT_S:g})",
    )
    g.add_argument(
        "--realtime",
        action="store_true",
        help="with --as-robot: run the real-time loop under SCHED_FIFO; warns and goes on "
        "without the privilege (default: off)",
    )
    g.add_argument(
        "--idle-timeout",
        type=positive_float,
        default=IDLE_TIMEOUT_S,
        metavar="S",
        help=f"end after this long without frames [s] (default: {IDLE_TIMEOUT_S:g})",
    )


def add_stabiliser_arguments(p: argparse.ArgumentParser) -> None:
    """``--stabiliser on|off``, ``--sensor-noise F``, ``--sensor-latency N`` (docs/method.md §16)."""
    p.add_argument(
        "--stabiliser",
        choices=("on", "off"),
        default="off",
        help="close the loop with the robot file's [stabiliser] on the foot force-torque "
        "sensors and the IMU (docs/method.md §16); off replays the joints open loop, as the "
        "paper's figures and the optimiser's studies do (default: off)",
    )
    p.add_argument(
        "--sensor-noise",
        type=nonnegative_float,
        default=0.0,
        metavar="F",
        help="sensor noise the stabiliser sees, as a multiple of a large biped's typical "
        "sensors (F/T 5 N, 0.5 N·m; IMU 0.002 rad, 0.005 rad/s; encoders 1e-4 rad); "
        "needs --stabiliser on (default: 0)",
    )
    p.add_argument(
        "--sensor-latency",
        type=nonnegative_int,
        default=0,
        metavar="N",
        help="sensor delay in control ticks (2 ms at 500 Hz), on top of the one simulation "
        "step every reading has; needs --stabiliser on (default: 0)",
    )


def stabiliser_options(args: argparse.Namespace, robot: Robot, **options: Any) -> SimOptions:
    """The run options of the stabiliser flags (one-line error for noise or latency
    without ``--stabiliser on``)."""
    from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
    from harmonic_gait.sim.simulation import stabilised_options

    try:
        return stabilised_options(
            robot,
            stabiliser=args.stabiliser == "on",
            sensor_noise=args.sensor_noise,
            sensor_latency=args.sensor_latency,
            **options,
        )
    except ConfigError as exc:
        if exc.source != "<library call>":
            raise
        flag = "--" + exc.field.replace("_", "-")
        raise HarmonicGaitError(
            f"{flag} {exc.value}: needs --stabiliser on (the open loop reads no sensor)"
        ) from None


def run(args: argparse.Namespace) -> int:
    from harmonic_gait.gait.walk import plan_walk
    from harmonic_gait.robot.robotfile import load_robot
    from harmonic_gait.sim.simulation import Simulator, simulate_walk
    from harmonic_gait.viz.progress import progress_bar

    if args.as_robot is not None and args.stabiliser == "on":
        raise ConfigError(
            "--stabiliser",
            "stabiliser",
            "on",
            "not with --as-robot: the robot's stabiliser runs in the streamer "
            "(hgait stream --stabiliser on)",
        )
    if args.as_robot is not None and args.feedforward == "on":
        raise ConfigError(
            "--feedforward",
            "feedforward",
            "on",
            "not with --as-robot: the robot is commanded by the streamer's frames",
        )
    if args.as_robot is not None and args.cop_bound is not None:
        raise ConfigError(
            "--cop-bound",
            "cop_bound",
            args.cop_bound,
            "not with --as-robot: the robot is commanded by the streamer's frames "
            "(hgait stream --cop-bound)",
        )
    robot = load_robot(args.robot)
    options = stabiliser_options(args, robot, feedforward=feedforward_flag(args))
    out = check_output_folder(args.out, source="--out")
    gait = gait_on_robot(args, gait_from_args(args), robot)
    options = replace(options, cop_bound=cop_bound_of(args.cop_bound, gait))
    walk = plan_walk(gait)
    perturbations = perturbations_from_args(args)
    sim = Simulator(robot, perturbations=perturbations)
    bar = progress_bar(total=round(walk.duration, 3), unit="s sim", desc="simulate", leave=False)

    def progress(done: float, total: float) -> None:
        bar.n = round(min(done, total), 3)
        bar.refresh()

    options = replace(options, progress=progress, perturbations=perturbations)
    try:
        play = None
        if args.as_robot is None:
            result = simulate_walk(walk, simulator=sim, options=options)
            loop = result.loop_description()
        else:
            play = play_the_robot(args, walk, sim, options)
            result = play.result
            loop = "played the robot over UDP (the streamer closes the loop, if at all)"
    finally:
        bar.close()
    written = write_outputs(args, result, walk, sim, out)
    if play is not None:
        written.append(play.stats.save(out / "as_robot.json"))
    first, *rest = result.headline()
    print(f"{robot.name}, gait '{gait.gait.name}': {loop}; {first}")
    for line in rest:
        print(line)
    print(
        f"simulated {result.simulated_time:.1f} s at {result.realtime_factor:.1f}x real time "
        f"(IK {result.wall_time['ik']:.2f} s)"
    )
    for path in written:
        print(f"wrote {path}")
    return 0


def play_the_robot(
    args: argparse.Namespace, walk: Walk, sim: Simulator, options: SimOptions
) -> RobotPlay:
    """``--as-robot``: the simulation plays the robot for a streamer, in real time."""
    from harmonic_gait.realtime.asrobot import play_robot

    def ready(address: tuple[str, int]) -> None:
        host, port = address
        print(
            f"robot: standing, listening for joint frames on {host}:{port}; sensor datagrams "
            f"to {args.sensors_to[0]}:{args.sensors_to[1]}",
            flush=True,
        )

    with blame_flags(AS_ROBOT_FLAGS), realtime_warnings_to_stderr():
        play = play_robot(
            walk,
            sim,
            listen=args.as_robot,
            sensors_to=args.sensors_to,
            sensor_rate=args.sensor_rate,
            first_frame_timeout=args.first_frame_timeout,
            idle_timeout=args.idle_timeout,
            options=options,
            ready=ready,
            realtime=args.realtime,
        )
    print(f"robot: {play.stats.summary()}", flush=True)
    return play


AS_ROBOT_FLAGS = {
    "listen": "--as-robot",
    "sensors_to": "--sensors-to",
    "sensor_rate": "--sensor-rate",
}
"""Library fields of the simulated robot and the flags that set them."""


def write_outputs(
    args: argparse.Namespace, result: SimulationResult, walk: Walk, sim: Simulator, out: Path
) -> list[Path]:
    """``summary.json``, the series, the figures (in closed loop also the stabiliser's log
    and figure) and (``--video``) the video, into ``out``."""
    from harmonic_gait.viz.progress import progress_bar
    from harmonic_gait.viz.sim_plots import plot_walk_figures, render_video

    written = result.save(out, decimation=args.decimation)
    written += plot_walk_figures(result, out, ext=args.format)
    if args.video:
        vbar = progress_bar(unit="frame", desc="video", leave=False)

        def vprogress(k: int, n: int) -> None:
            vbar.total = n
            vbar.update(k - vbar.n)

        gait = walk.gait.gait
        try:
            written.append(
                render_video(
                    sim.robot,
                    result,
                    out / "walk.mp4",
                    footprints=walk.footholds(),
                    footprint_size=(gait.foot_length, gait.foot_width),
                    progress=vprogress,
                )
            )
        finally:
            vbar.close()
    return written
