"""Benchmark of the detailed model (docs/method.md §7, 11).

Measures, for the paper's walk on the laboratory biped (10 steady steps by default):

* the real-time factor of the simulation (simulated time / wall time of
  :meth:`Simulator.run`: control array, settling, chunked rollout, measurements, falls);
* the cost of the same simulated time stepped bare: a Python loop of ``mujoco.mj_step``
  on the same scene model with the same controls, nothing recorded.

Targets: >= 30x real time on one core, <= 1.5x the bare stepping cost.

Run: ``python benchmarks/bench_simulation.py [--steps N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco
import numpy as np

from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import JointTrajectory, WholeBodyIK
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.sim.simulation import Simulator


def bare_stepping(sim: Simulator, trajectory: JointTrajectory) -> float:
    """Wall seconds of the same run stepped bare: a Python loop of ``mj_step`` on the
    same scene (settling model, then the walk model) with the same controls, nothing
    recorded or checked."""
    m, d = sim.model, sim.data
    dt = m.opt.timestep
    n_walk = math.floor((trajectory.t[-1] - trajectory.t[0]) / dt + 1e-9) + 1
    n_settle = round(sim.config.settle_time / dt)
    ctrl, _ = sim.controls(trajectory, float(trajectory.t[0]) + dt * np.arange(n_walk))
    state = sim.initial_state(trajectory, ctrl[0])
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    settle = sim.settle_model
    t0 = time.perf_counter()
    d.ctrl[:] = ctrl[0]
    for _ in range(n_settle):
        mujoco.mj_step(settle, d)
    for k in range(n_walk):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10, help="steady steps of the walk")
    parser.add_argument("--repeat", type=int, default=3, help="best of R runs")
    args = parser.parse_args()

    robot = load_robot()
    gait = load_preset("paper")
    walk = plan_walk(gait, args.steps)
    frames = walk.frames()
    t0 = time.perf_counter()
    traj = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    ik_s = time.perf_counter() - t0
    sim = Simulator(robot)
    dt = sim.config.timestep
    n_walk = math.floor((traj.t[-1] - traj.t[0]) / dt + 1e-9) + 1
    n_settle = round(sim.config.settle_time / dt)

    sims, bares = [], []
    result = None
    for _ in range(args.repeat):  # interleaved, so that a load change hits both
        result = sim.run(traj, frames=frames, walk=walk)
        sims.append(result.wall_time["simulation"])
        bares.append(bare_stepping(sim, traj))
    assert result is not None
    best_sim, best_bare = min(sims), min(bares)
    ratio = float(np.median(np.array(sims) / np.array(bares)))
    simulated = (n_walk + n_settle) * dt
    print(
        f"walk: paper preset, {args.steps} steady steps, {result.duration:.1f} s "
        f"(+ {sim.config.settle_time:g} s settling), dt = {dt * 1e3:g} ms, "
        f"{f'fell at {result.fall.time:.2f} s' if result.fall else 'no fall'}"
    )
    print(f"IK:                 {ik_s:.3f} s for {len(frames)} frames")
    print(
        f"simulation:         {best_sim:.3f} s  -> {simulated / best_sim:.1f}x real time "
        "(target >= 30x)"
    )
    print(f"bare mj_step loop:  {best_bare:.3f} s  -> {simulated / best_bare:.1f}x real time")
    print(
        f"cost vs bare:       {best_sim / best_bare:.2f}x best/best, {ratio:.2f}x median of "
        f"paired runs (target <= 1.5x)"
    )
    print(f"with IK:            {simulated / (best_sim + ik_s):.1f}x real time")


if __name__ == "__main__":
    main()
