"""``hgait ik``: frames -> joint trajectories for a robot (``docs/method.md`` §5, §6)."""

from __future__ import annotations

import argparse

from harmonic_gait.commands.common import (
    add_feedforward_argument,
    add_gait_arguments,
    add_output_file,
    add_robot_argument,
    feedforward_flag,
    robot_and_gait,
)
from harmonic_gait.io import FIGURE_SUFFIXES, TABLE_SUFFIXES


def add_parser(sub: argparse._SubParsersAction) -> None:
    summary = "joint trajectories of a walk for a robot (CSV or NPZ)"
    p = sub.add_parser("ik", help=summary, description=summary)
    add_gait_arguments(p)
    add_robot_argument(p)
    add_output_file(p, "joints file", TABLE_SUFFIXES, required=True)
    add_output_file(
        p, "also draw the joint angles", FIGURE_SUFFIXES, flags=("--plot",), default="none"
    )
    add_feedforward_argument(
        p,
        "write drive commands with the compliance feedforward instead of the planned "
        "angles: each joint plus its planned torque over the robot file's position gain",
    )
    p.set_defaults(func=run_ik)


def run_ik(args: argparse.Namespace) -> int:
    from harmonic_gait.gait.walk import plan_walk
    from harmonic_gait.robot.ik import WholeBodyIK
    from harmonic_gait.robot.roundtrip import fk_round_trip
    from harmonic_gait.viz.plotting import plot_joints

    robot, gait = robot_and_gait(args)
    walk = plan_walk(gait)
    frames = walk.frames()
    traj = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    flag = feedforward_flag(args)
    feedforward = bool(gait.gait.feedforward) if flag is None else flag
    written = traj
    if feedforward:
        from harmonic_gait.sim.simulation import Simulator

        sim = Simulator(robot)
        written, kp = sim.feedforward_commands(traj, frames)[0], sim.config.drive.kp
    written.save(args.output)
    print(
        f"wrote {args.output}: {len(traj)} frames x {len(traj.joint_names)} joints on "
        f"{robot.name}, max residual {traj.residual.max():.2g}"
    )
    if feedforward:
        print(
            "the joint columns are drive commands: planned angle + planned torque / kp "
            f"(kp {kp:g} N·m/rad, docs/method.md §7.10)"
        )
    print(fk_round_trip(robot, frames, traj).describe())
    if args.plot is not None:
        print(f"wrote {plot_joints(traj, args.plot, walk)}")
    return 0
