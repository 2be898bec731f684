"""The main job: the paper's gait end to end on the shipped robot (README, first command).

:func:`run_paper_job` plans the walk (docs/method.md §1–4), writes its frames, figures and
measured Table-1 figures, solves the whole-body IK (sections 5, 6), replays the joint
trajectory on the detailed model (section 7) and reports the foot-moment criteria
(section 8), writing everything into one folder with a ``summary.json``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harmonic_gait.gait.characteristics import measure, requested
from harmonic_gait.gait.gaitfile import Gait, load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.io import check_output_folder, write_text_atomic
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import Robot, load_robot
from harmonic_gait.sim.dynamics_filter import default_cop_bound, filter_cop
from harmonic_gait.sim.simulation import Simulator, stabilised_options
from harmonic_gait.viz.plotting import plot_footprints, plot_joints, plot_timing, plot_walk
from harmonic_gait.viz.sim_plots import plot_walk_figures


@dataclass
class JobResult:
    """What the main job wrote.

    Attributes:
        out: the output folder.
        files: paths written, in order.
        summary: the content of ``summary.json``.
    """

    out: Path
    files: list[Path] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)


def run_paper_job(
    out: str | Path,
    *,
    gait: Gait | None = None,
    robot: Robot | str | Path | None = None,
    steps: int | None = None,
    log: Callable[[str], None] = print,
) -> JobResult:
    """Plan, evaluate and check a walk (default: the paper preset), writing into ``out``.

    The walk is simulated four times: open loop (the paper's detailed model,
    ``simulation``), open loop with the compliance feedforward (docs/method.md §7.10,
    ``simulation_feedforward``, figures ``*_feedforward.png``), with the robot file's
    stabiliser in the loop (docs/method.md §16, ``simulation_stabilised``, figures
    ``*_stabilised.png``), and the whole closed loop: the stabiliser on feedforward drives,
    on the plan of the dynamics filter with the bound of the gait's sole
    (:func:`~harmonic_gait.sim.dynamics_filter.default_cop_bound`, 3 cm) (§7.11, §16.9,
    ``simulation_closed_loop``, figures ``*_closed_loop.png``). Their figures in
    ``summary.json`` and on the console are
    :meth:`~harmonic_gait.sim.simulation.SimulationResult.summary`'s: the whole walk and
    its single support (docs/method.md §8).

    Raises:
        ConfigError: ``out`` cannot be created or written (checked first).
    """
    out = check_output_folder(out)
    gait = gait or load_preset("paper")
    result = JobResult(out=out)
    t0 = time.perf_counter()
    walk = plan_walk(gait, steps)
    frames = walk.frames()
    result.files.append(frames.save(out / "frames.csv"))
    result.files.append(plot_walk(walk, out / "walk.png", frames))
    result.files.append(plot_timing(walk, out / "timing.png"))
    result.files.append(plot_footprints(walk, out / "footprints.png", frames))
    c = measure(walk)
    result.summary["gait"] = {
        "name": gait.gait.name,
        "source": gait.source,
        "steps": len(walk.steady),
        "modules": len(walk.modules),
        "duration_s": walk.duration,
        "frames": len(frames),
        "rate_hz": gait.gait.rate,
    }
    result.summary["characteristics"] = {
        "requested": requested(walk),
        "measured": c.as_dict(),
    }
    log(f"walk: {len(walk.modules)} modules, {walk.duration:.1f} s, {len(frames)} frames")

    robot_model = robot if isinstance(robot, Robot) else load_robot(robot)
    t_ik = time.perf_counter()
    traj = WholeBodyIK(robot_model).solve_frames(frames, gait.gait.k_h)
    ik_s = time.perf_counter() - t_ik
    result.files.append(traj.save(out / "joints.csv"))
    result.files.append(plot_joints(traj, out / "joints.png", walk))
    lo, hi = robot_model.joint_range[:, 0], robot_model.joint_range[:, 1]
    margin = np.minimum(traj.joints - lo, hi - traj.joints).min(axis=0)
    result.summary["ik"] = {
        "robot": robot_model.name,
        "frames": len(traj),
        "max_residual": float(traj.residual.max()),
        "mean_iterations": float(traj.iterations.mean()),
        "us_per_frame": 1e6 * ik_s / len(traj),
        "knee_range_rad": [
            float(traj.joints[:, [3, 9]].min()),
            float(traj.joints[:, [3, 9]].max()),
        ],
        "min_joint_limit_margin_rad": dict(
            zip(traj.joint_names, (float(m) for m in margin), strict=True)
        ),
    }
    log(
        f"ik: {len(traj)} frames on {robot_model.name}, residual <= "
        f"{traj.residual.max():.1g}, {1e6 * ik_s / len(traj):.0f} us/frame"
    )

    sim = Simulator(robot_model)
    bound = default_cop_bound(gait)
    filtered = filter_cop(sim.nominal_model, robot_model, frames, traj, gait.gait.k_h, bound)
    for key, suffix, options, (plan_traj, plan_frames) in (
        ("simulation", "", stabilised_options(robot_model, stabiliser=False), (traj, frames)),
        (
            "simulation_feedforward",
            "_feedforward",
            stabilised_options(robot_model, stabiliser=False, feedforward=True),
            (traj, frames),
        ),
        (
            "simulation_stabilised",
            "_stabilised",
            stabilised_options(robot_model),
            (traj, frames),
        ),
        (
            "simulation_closed_loop",
            "_closed_loop",
            stabilised_options(robot_model, feedforward=True),
            (filtered.trajectory, filtered.frames),
        ),
    ):
        sim_result = sim.run(
            plan_traj,
            frames=plan_frames,
            walk=walk,
            options=options,
            gait_name=gait.gait.name,
            ik_seconds=ik_s,
        )
        result.files += sim_result.save(out / key)
        result.files += plot_walk_figures(sim_result, out, suffix=suffix)
        result.summary[key] = sim_result.summary()
        label = f"{key.replace('_', ' (', 1).replace('_', ' ')}{')' if suffix else ''}"
        first, *rest = sim_result.headline()
        log(f"{label}: {first}")
        for line in rest:
            log(f"{label}: {line}")
        log(f"{label}: {sim_result.realtime_factor:.0f}x real time")
    result.summary["elapsed_s"] = time.perf_counter() - t0
    summary_path = out / "summary.json"
    write_text_atomic(summary_path, json.dumps(result.summary, indent=2) + "\n")
    result.files.append(summary_path)
    return result
