"""``hgait ik``: frames -> joint trajectories for a robot (SPEC sections 5, 6)."""

from __future__ import annotations

import argparse
from pathlib import Path

from harmonic_gait.commands.common import add_gait_arguments, add_robot_argument, gait_from_args
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.viz.plotting import plot_joints


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ik", help="joint trajectories of a walk for a robot (CSV or NPZ)")
    add_gait_arguments(p)
    add_robot_argument(p)
    p.add_argument("-o", "--output", type=Path, required=True, help="joints.csv or joints.npz")
    p.add_argument("--plot", type=Path, metavar="FILE", help="also draw the joint angles")
    p.set_defaults(func=run_ik)


def run_ik(args: argparse.Namespace) -> int:
    gait = gait_from_args(args)
    robot = load_robot(args.robot)
    walk = plan_walk(gait)
    frames = walk.frames()
    traj = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    traj.save(args.output)
    print(
        f"wrote {args.output}: {len(traj)} frames x {len(traj.joint_names)} joints on "
        f"{robot.name}, max residual {traj.residual.max():.2g}"
    )
    if args.plot is not None:
        print(f"wrote {plot_joints(traj, args.plot, walk)}")
    return 0
