"""``hgait render``: a video (and stills) of a walk, replayed kinematically (issue 3, item 6).

Plans the walk, solves whole-body IK and renders the kinematic replay: the IK base pose
drives the free joint directly, no physics.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Final, cast

from harmonic_gait.commands.common import (
    add_gait_arguments,
    add_output_file,
    add_output_folder,
    add_robot_argument,
    blame_flags,
    nonnegative_float,
    positive_float,
    positive_int,
    robot_and_gait,
)
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.io import VIDEO_SUFFIXES, check_output_file
from harmonic_gait.viz.camera import CAMERA_PRESETS, CameraSpec


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; an argparse ``type=`` for ``--size``.

    Raises:
        argparse.ArgumentTypeError: not ``WIDTHxHEIGHT`` with positive integers.
    """
    parts = text.lower().split("x")
    try:
        width, height = (positive_int(p) for p in parts)
    except (ValueError, argparse.ArgumentTypeError):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected WIDTHxHEIGHT in pixels, e.g. 640x480"
        ) from None
    return width, height


SIZE_FLAGS: Final[dict[str, str]] = {
    "size": "--size",
    "width": "--size",
    "height": "--size",
    "fps": "--fps",
}
"""Fields of the renderer's errors and the flags that set them."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="render a video (and stills) of a walk: IK replayed kinematically, no physics",
        description=(
            "Render a video (and stills) of a walk: plan it, solve whole-body IK and render "
            "the kinematic replay offscreen (MUJOCO_GL, default egl) to an H.264 MP4 and/or "
            "PNG stills; no physics."
        ),
    )
    add_gait_arguments(p)
    add_robot_argument(p)
    add_output_file(
        p, "video file", VIDEO_SUFFIXES, default="walk.mp4, or none if only --still is given"
    )
    p.add_argument(
        "--fps",
        type=positive_float,
        default=30.0,
        metavar="HZ",
        help="video frame rate [Hz] (default: 30)",
    )
    p.add_argument(
        "--size",
        type=parse_size,
        default="640x480",
        metavar="WxH",
        help="image size WIDTHxHEIGHT in pixels (default: 640x480)",
    )
    p.add_argument(
        "--camera",
        default="three_quarter",
        metavar="SPEC",
        help=(
            f"a view ({', '.join(CAMERA_PRESETS)}) and/or KEY=VALUE options, e.g. "
            "'side,distance=5' or 'azimuth=120,elevation=-20' (default: three_quarter)"
        ),
    )
    p.add_argument("--no-footprints", action="store_true", help="do not draw the footholds")
    p.add_argument("--com", action="store_true", help="draw the CoM and its ground projection")
    p.add_argument(
        "--still",
        type=nonnegative_float,
        nargs="+",
        metavar="T",
        help="also write PNG stills at times T [s] (default: no stills)",
    )
    add_output_folder(
        p, "folder of the stills", flag="--still-out", default_help="the video's folder, or ."
    )
    p.add_argument("--sheet", action="store_true", help="write the stills as one contact sheet")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_render)


def run_render(args: argparse.Namespace) -> int:
    with blame_flags({**SIZE_FLAGS, "camera": "--camera"}):
        return _render(args)


def _render(args: argparse.Namespace) -> int:
    from harmonic_gait.gait.walk import plan_walk
    from harmonic_gait.viz.render import (
        Markers,
        check_video_output,
        kinematic_replay,
        render_stills,
        render_video,
        video_times,
    )

    width, height = args.size
    camera = CameraSpec.parse(args.camera)
    output: Path | None = args.output
    if output is None and not args.still:
        output = check_output_file("walk.mp4", VIDEO_SUFFIXES, source="-o")
    if output is not None:
        with blame_flags({"path": "-o"}):
            check_video_output(output, width, height, args.fps)
    robot, gait = robot_and_gait(args)
    walk = plan_walk(gait)
    for t in args.still or ():
        if not 0.0 <= t <= walk.duration:
            raise ConfigError(
                "--still", "T", t, f"a time within the walk [0, {walk.duration:g}] s"
            )
    # IK at the video rate unless --rate asks for another one (the video resamples)
    replay = kinematic_replay(walk, robot, rate=args.fps if args.rate is None else None)
    markers = Markers(
        footprints=None if args.no_footprints else replay.footprints,
        footprint_size=(gait.gait.foot_length, gait.gait.foot_width),
        com=args.com,
    )
    # JointTrajectory.meta is a free-form dict; IK stores "solve_seconds" as a float
    solve_seconds = cast(float, replay.trajectory.meta.get("solve_seconds", 0.0))
    print(
        f"walk: {len(walk.modules)} modules, {walk.duration:.2f} s; IK: {len(replay.times)} "
        f"frames in {float(solve_seconds):.2f} s"
    )
    if args.still:  # first: cheap, and it checks the times before a long video render
        folder = args.still_out or (output.parent if output is not None else Path("."))
        target = folder / ("contact_sheet.png" if args.sheet else "still_{i:02d}_t{t:07.3f}s.png")
        written = render_stills(
            robot,
            replay.qpos,
            replay.times,
            args.still,
            target,
            sheet=args.sheet,
            width=width,
            height=height,
            camera=camera,
            markers=markers,
        )
        for path in written:
            print(f"wrote {path}")
    if output is not None:
        from harmonic_gait.viz.progress import progress_bar

        total = len(video_times(replay.times, args.fps))
        with progress_bar(total=total, unit="frame", desc="render", enabled=not args.quiet) as bar:
            t0 = time.perf_counter()
            render_video(
                robot,
                replay.qpos,
                replay.times,
                output,
                fps=args.fps,
                width=width,
                height=height,
                camera=camera,
                markers=markers,
                progress=lambda done, _total: bar.update(done - bar.n),
            )
            elapsed = time.perf_counter() - t0
        print(
            f"wrote {output}: {total} frames, {width}x{height} at {args.fps:g} fps "
            f"({1000.0 * elapsed / total:.1f} ms per frame)"
        )
    return 0
