"""Benchmark of the stabiliser (docs/method.md §16).

Measures, on the laboratory biped:

* the cost of one :meth:`Stabiliser.update` call: median and p99 over the readings and
  plan ticks of a stabilised paper walk (recorded first, then replayed through a fresh
  stabiliser, so only the control law is timed);
* side by side, interleaved run by run so that a change of the machine's load hits all
  three alike, the real-time factor of

  - the stabilised simulation of the paper walk (10 steady steps by default,
    :meth:`Simulator.run` with the stabiliser in the loop, §16.4),
  - the open-loop simulation of the same walk (the C rollout, §7),
  - the bare stepping of the same run: a Python loop of ``mujoco.mj_step`` with the
    same commands, nothing read, recorded or measured (``bench_simulation.py``), the
    floor under any Python stepping loop;

  each as walk time over wall-clock time (settling included in the work, as in
  ``realtime_factor`` of the summary) and over the process's CPU time (what it would
  be on an idle core), with the load average before and after;
* where the stabilised walk's time goes (log off): ``update`` timed inside the walk,
  between the physics steps (median, mean, its share of the walk), and the same loop
  with the law replaced by a constant correction, the floor of a Python loop that
  calls a law every tick (docs/method.md §16.4).

Targets: median <= 20 us per tick, the stabilised simulation >= 30x real time.

Run: ``python benchmarks/bench_stabiliser.py [--steps N] [--ticks N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import time
from collections.abc import Callable, Iterator

import mujoco
import numpy as np

from bench_simulation import bare_stepping
from harmonic_gait.control.sensors import SensorReading
from harmonic_gait.control.stabiliser import PlanTick, Stabiliser
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.sim.simulation import ControlPlan, Simulator, stabilised_options


def update_cost(sim: Simulator, result_series_sd: np.ndarray, control: ControlPlan) -> np.ndarray:
    """Seconds of each ``update`` call over the recorded sensor rows and plan ticks."""
    stab = Stabiliser(sim.robot)
    n_legs = len(sim.robot.joint_names)
    reading, tick = SensorReading.empty(n_legs), PlanTick.empty(n_legs)
    cost = np.empty(result_series_sd.shape[0])
    clock = time.perf_counter
    for k in range(result_series_sd.shape[0]):
        sim.sensor_reading(reading, result_series_sd[k])
        control.fill(tick, k)
        t0 = clock()
        stab.update(reading, tick)
        cost[k] = clock() - t0
    return cost


@contextlib.contextmanager
def law_replaced(law: Callable[..., np.ndarray]) -> Iterator[None]:
    """``Stabiliser.update`` replaced by ``law(stabiliser, reading, plan)`` inside."""
    original = Stabiliser.update
    Stabiliser.update = law  # type: ignore[method-assign]
    try:
        yield
    finally:
        Stabiliser.update = original  # type: ignore[method-assign]


def where_the_time_goes(
    run: Callable[[], object], n_joints: int
) -> tuple[np.ndarray, float, float]:
    """Seconds of each ``update`` call inside the walk ``run``, and the wall seconds of
    ``run`` with the law timed and with it replaced by a constant (zero) correction."""
    original = Stabiliser.update
    cost: list[float] = []
    clock = time.perf_counter

    def timed_update(self: Stabiliser, reading: SensorReading, plan: PlanTick) -> np.ndarray:
        t0 = clock()
        out = original(self, reading, plan)
        cost.append(clock() - t0)
        return out

    with law_replaced(timed_update):
        wall_timed, _ = timed(run)
    zero = np.zeros(n_joints)
    with law_replaced(lambda self, reading, plan: zero):
        wall_constant, _ = timed(run)
    return np.array(cost), wall_timed, wall_constant


def timed(work: Callable[[], object]) -> tuple[float, float]:
    """Wall-clock and process CPU seconds of ``work()``."""
    wall, cpu = time.perf_counter(), time.process_time()
    work()
    return time.perf_counter() - wall, time.process_time() - cpu


def load() -> str:
    """The 1-, 5- and 15-minute load averages."""
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=10, help="steady steps of the paper walk")
    p.add_argument("--ticks", type=int, default=20000, help="update calls to time")
    p.add_argument("--repeat", type=int, default=2, help="best of R interleaved runs")
    args = p.parse_args()
    robot = load_robot()
    sim = Simulator(robot)
    gait = load_preset("paper")
    walk = plan_walk(gait, args.steps)
    frames = walk.frames()
    traj = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    stabilised = stabilised_options(robot)
    load_before = load()

    runs: dict[str, list[tuple[float, float]]] = {"stabilised": [], "open loop": [], "bare": []}
    closed = sim.run(traj, frames=frames, walk=walk, options=stabilised)
    for _ in range(max(1, args.repeat)):
        runs["stabilised"].append(
            timed(lambda: sim.run(traj, frames=frames, walk=walk, options=stabilised))
        )
        runs["open loop"].append(timed(lambda: sim.run(traj, frames=frames, walk=walk)))
        runs["bare"].append(timed(lambda: bare_stepping(sim, traj)))
    walk_time = closed.simulated_time

    # readings of a stabilised walk, rebuilt from a stepping of the scene, then timed
    dt = sim.config.timestep
    t_sim = float(traj.t[0]) + dt * np.arange(min(args.ticks, len(closed.series)))
    control = ControlPlan.build(
        traj, frames, t_sim, sim.controls(traj, t_sim)[0][:, :12], sim.model
    )
    m, d = sim.model, sim.data
    sd = np.empty((t_sim.shape[0], m.nsensordata))
    for k in range(t_sim.shape[0]):
        d.qpos[:] = closed.series.qpos[k]
        mujoco.mj_forward(m, d)
        sd[k] = d.sensordata
    cost = update_cost(sim, sd, control) * 1e6

    rate = closed.stabiliser.rate if closed.stabiliser else float("nan")
    print(
        f"walk: paper preset, {args.steps} steady steps, {walk_time:.1f} s walked, "
        f"dt = {dt * 1e3:g} ms, stabiliser at {rate:g} Hz"
    )
    print(
        f"stabiliser update: median {np.median(cost):.1f} us, p99 {np.percentile(cost, 99):.1f} us "
        f"over {cost.size} ticks (target: median <= 20 us)"
    )
    print(
        f"real-time factor, best of {len(runs['bare'])} interleaved runs "
        f"(load average {load_before} before, {load()} after):"
    )
    bare_wall = min(w for w, _ in runs["bare"])
    bare_cpu = min(c for _, c in runs["bare"])
    for name, label in (
        ("stabilised", "stabilised simulation (target >= 30x)"),
        ("open loop", "open-loop simulation (C rollout)"),
        ("bare", "bare mj_step loop (the floor)"),
    ):
        wall = min(w for w, _ in runs[name])
        cpu = min(c for _, c in runs[name])
        print(
            f"  {label:40s} {walk_time / wall:5.1f}x wall, {walk_time / cpu:5.1f}x CPU "
            f"({wall / bare_wall:.2f}x / {cpu / bare_cpu:.2f}x the bare loop's time)"
        )

    unlogged = dataclasses.replace(stabilised, stabiliser_log=False)
    inside, wall_timed, wall_constant = where_the_time_goes(
        lambda: sim.run(traj, frames=frames, walk=walk, options=unlogged),
        len(robot.joint_names),
    )
    inside *= 1e6
    print(
        f"inside the stabilised walk (log off; {walk_time / wall_timed:.1f}x wall with the law "
        f"timed): update median {np.median(inside):.1f} us, mean {inside.mean():.1f} us, "
        f"{inside.sum() * 1e-6:.2f} s of {wall_timed:.2f} s"
    )
    print(
        f"  the same loop with a constant correction instead of the law: "
        f"{walk_time / wall_constant:.1f}x wall (the floor of a law called from Python)"
    )


if __name__ == "__main__":
    main()
