"""Per-tick cost of the online generator: frame, and frame + warm-started IK.

Run: ``python benchmarks/bench_online.py [--rate 500] [--steps 4]``. Target (issue 7):
frame + IK at most 10 % of the tick budget at 500 Hz (200 us) on one core.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
from harmonic_gait.robot.robotfile import load_robot


def measure(rate: float, steps: int, joints: bool) -> np.ndarray:
    gait = load_preset("paper")
    solver = JointSolver(load_robot(), gait.gait.k_h) if joints else None
    gen = OnlineGenerator(gait, rate=rate, solver=solver, steps=steps)
    gen.request("start")
    costs = []
    while not gen.finished:
        t0 = time.perf_counter_ns()
        gen.tick()
        costs.append(time.perf_counter_ns() - t0)
    return np.asarray(costs) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rate", type=float, default=500.0)
    parser.add_argument("--steps", type=int, default=4)
    args = parser.parse_args()
    budget = 1e6 / args.rate
    for joints in (False, True):
        us = measure(args.rate, args.steps, joints)
        label = "frame + IK" if joints else "frame only"
        print(
            f"{label:>11}: {len(us)} ticks at {args.rate:g} Hz: median {np.median(us):.1f} us, "
            f"p99 {np.percentile(us, 99):.1f} us, max {us.max():.0f} us "
            f"= {100 * np.median(us) / budget:.1f} % (median) / "
            f"{100 * np.percentile(us, 99) / budget:.1f} % (p99) of the {budget:.0f} us tick"
        )


if __name__ == "__main__":
    main()
