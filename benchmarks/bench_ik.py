"""Benchmark of the whole-body IK (docs/method.md §6, 10).

Run ``python benchmarks/bench_ik.py``: times warm-started IK frame by frame along a
walk on the laboratory biped (the paper's walk when the gait generator is available,
otherwise a synthetic module), for the closed-form fast path and the general Newton
solver, and prints the median and 99th percentile time per frame and the frames per
second of a whole walk.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import load_robot


def paper_frames(rate: float, steps: int) -> tuple[Frames, str]:
    """The paper's walk (docs/method.md §4)."""
    return plan_walk(load_preset("paper"), steps=steps).frames(rate=rate), "paper walk"


def bench(ik: WholeBodyIK, frames: Frames, k_h: float) -> dict[str, float]:
    targets = ik.targets_of(frames, k_h)
    ik.reset()
    times = np.empty(len(targets))
    iters = np.empty(len(targets))
    clock = time.perf_counter
    for i, tg in enumerate(targets):
        t0 = clock()
        sol = ik.solve_frame(float(frames.t[i]), tg)
        times[i] = clock() - t0
        iters[i] = sol.iterations
    t0 = clock()
    traj = ik.solve_frames(frames, k_h)
    whole = clock() - t0
    return {
        "median_us": float(np.median(times) * 1e6),
        "p99_us": float(np.percentile(times, 99) * 1e6),
        "max_us": float(times.max() * 1e6),
        "mean_iterations": float(iters.mean()),
        "max_iterations": float(iters.max()),
        "fps": len(frames) / whole,
        "max_residual": float(traj.residual.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=500.0, help="frame rate in [Hz]")
    parser.add_argument("--steps", type=int, default=10, help="steps of the paper walk")
    parser.add_argument(
        "--k-h", type=float, default=load_preset("paper").gait.k_h, help="K_H (paper preset's)"
    )
    args = parser.parse_args()
    robot = load_robot()
    frames, what = paper_frames(args.rate, args.steps)
    print(f"{robot!r}")
    print(
        f"{what}: {len(frames)} frames at {args.rate:g} Hz ({frames.t[-1]:.1f} s), "
        f"k_h = {args.k_h}"
    )
    for method in ("analytic", "newton"):
        ik = WholeBodyIK(robot, method=method)  # type: ignore[arg-type]
        r = bench(ik, frames, args.k_h)
        print(
            f"  {method:8s}: median {r['median_us']:6.1f} us, p99 {r['p99_us']:6.1f} us, "
            f"max {r['max_us']:7.1f} us per frame; iterations mean {r['mean_iterations']:.2f} "
            f"max {r['max_iterations']:.0f}; whole walk {r['fps']:8.0f} frames/s "
            f"({r['fps'] / args.rate:.1f}x real time); max residual {r['max_residual']:.1e}"
        )


if __name__ == "__main__":
    main()
