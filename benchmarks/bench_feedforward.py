"""Benchmark of the compliance feedforward and the dynamics filter (docs/method.md §7.10, §7.11).

Measures, on the laboratory biped and the paper walk (10 steady steps by default):

* the cost of :func:`~harmonic_gait.sim.feedforward.planned_dynamics` per frame (the
  inverse dynamics of the whole IK trajectory, computed once before a run), median of
  ``--repeat`` runs, wall and CPU time;
* the real-time factor of the open-loop simulation with and without the feedforward
  (``SimulationResult.realtime_factor``: the feedforward's inverse dynamics is part of
  the simulation's wall time), interleaved run by run;
* the dynamics filter (:func:`~harmonic_gait.sim.dynamics_filter.filter_cop`, ``--bound``,
  3 cm by default) of the whole walk: its passes and wall time, median of ``--repeat``;
* the stream's start-up with the filter
  (:func:`~harmonic_gait.realtime.filter_shift.plan_filter_shifts`, docs/streaming.md
  §6.5: the two short walks filtered before the stream starts), wall time, median of
  ``--repeat``;
* the stream's feedforward, tick by tick
  (:class:`~harmonic_gait.realtime.compliance.TickFeedforward`, docs/streaming.md §6.4):
  the online generator's tick at 500 Hz with its IK, without and with the feedforward's
  :meth:`update`, median per tick over the start of the walk, and the update alone.

No target is set by an issue; the figure to watch is the inverse dynamics' share of a
run (it is computed once per walk, not per step).

Run: ``python benchmarks/bench_feedforward.py [--steps N] [--repeat R] [--bound M]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.realtime.filter_shift import SHORT_WALKS, plan_filter_shifts
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.sim.dynamics_filter import filter_cop
from harmonic_gait.sim.feedforward import planned_dynamics
from harmonic_gait.sim.simulation import SimOptions, Simulator, plan_trajectory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10, help="steady steps (default: 10)")
    parser.add_argument("--repeat", type=int, default=5, help="runs per figure (default: 5)")
    parser.add_argument(
        "--bound", type=float, default=0.03, help="the filter's CoP bound in m (default: 0.03)"
    )
    args = parser.parse_args()

    robot = load_robot()
    sim = Simulator(robot)
    planned = plan_trajectory(load_preset("paper"), robot, steps=args.steps)
    n = len(planned.trajectory)
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    wall, cpu = [], []
    for _ in range(args.repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        planned_dynamics(sim.nominal_model, robot, planned.trajectory, planned.frames)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    print(
        f"planned_dynamics: {n} frames, median {1e6 * np.median(wall) / n:.1f} us/frame wall "
        f"({np.median(wall):.3f} s), {1e6 * np.median(cpu) / n:.1f} us/frame CPU"
    )
    factors: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(args.repeat):
        for ff in (False, True):
            res = sim.run(
                planned.trajectory,
                frames=planned.frames,
                walk=planned.walk,
                options=SimOptions(feedforward=ff),
            )
            factors[ff].append(res.realtime_factor)
    for ff, label in ((False, "planned angles"), (True, "compliance feedforward")):
        print(f"open-loop simulation, {label}: median {np.median(factors[ff]):.1f}x real time")
    filter_wall = []
    for _ in range(args.repeat):
        w0 = time.perf_counter()
        filtered = filter_cop(
            sim.nominal_model,
            robot,
            planned.frames,
            planned.trajectory,
            planned.walk.gait.gait.k_h,
            args.bound,
        )
        filter_wall.append(time.perf_counter() - w0)
    print(
        f"dynamics filter at {1000 * args.bound:g} mm: {filtered.passes} passes, median "
        f"{np.median(filter_wall):.2f} s wall for the walk's {n} frames"
    )
    shifts_wall = []
    for _ in range(args.repeat):
        shifts = plan_filter_shifts(robot, load_preset("paper"), args.bound, 500.0)
        shifts_wall.append(shifts.seconds)
    print(
        f"the stream's filter (two short walks, {SHORT_WALKS} steady steps): median "
        f"{np.median(shifts_wall):.2f} s wall before the stream starts"
    )
    tick_costs(robot, args.repeat)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def tick_costs(robot: object, repeat: int, ticks: int = 3000) -> None:
    """Median cost per tick of the online generator (with IK) and of the feedforward."""
    from harmonic_gait.realtime.compliance import TickFeedforward
    from harmonic_gait.realtime.online import JointSolver, OnlineGenerator

    gait = load_preset("paper")
    per_tick: dict[str, list[float]] = {"generator": [], "with feedforward": [], "update": []}
    for _ in range(repeat):
        for ff in (False, True):
            gen = OnlineGenerator(gait, rate=500.0, solver=JointSolver(robot, gait.gait.k_h))
            compliance = TickFeedforward(gen, robot) if ff else None
            gen.request("start")
            spent = 0.0
            w0 = time.perf_counter()
            for _ in range(ticks):
                gen.tick()
                if compliance is not None:
                    u0 = time.perf_counter()
                    compliance.update()
                    spent += time.perf_counter() - u0
            wall = time.perf_counter() - w0
            per_tick["with feedforward" if ff else "generator"].append(wall / ticks)
            if ff:
                per_tick["update"].append(spent / ticks)
    g, f, u = (1e6 * float(np.median(per_tick[k])) for k in per_tick)
    print(
        f"stream tick at 500 Hz: generator + IK {g:.0f} us, with the feedforward {f:.0f} us "
        f"(TickFeedforward.update {u:.0f} us), median of {repeat} x {ticks} ticks"
    )


if __name__ == "__main__":
    main()
