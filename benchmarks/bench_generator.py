"""Generator benchmark: batch frames of a 100-step walk at 1 kHz, and one frame per call.

Run: ``python benchmarks/bench_generator.py``. Targets (issue 2, one core): at least
1,000,000 frames/s in batch; at most 20 us per single frame.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk


def main() -> None:
    gait = load_preset("paper")
    t0 = time.perf_counter()
    walk = plan_walk(gait, steps=100)
    plan_s = time.perf_counter() - t0
    times = walk.times(1000.0)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        frames = walk.evaluate(times)
        best = min(best, time.perf_counter() - t0)
    n = len(frames)
    print(f"walk: 100 steady steps, {len(walk.modules)} modules, {walk.duration:.1f} s")
    print(f"planning: {plan_s * 1e3:.2f} ms")
    print(f"batch: {n} frames at 1 kHz in {best * 1e3:.1f} ms = {n / best / 1e6:.2f} M frames/s")

    out = [0.0] * 11
    rng = np.random.default_rng(0)
    ts = rng.uniform(0, walk.duration, 20000).tolist()
    samples = []
    for _ in range(5):
        t0 = time.perf_counter()
        for t in ts:
            walk.pose_at(t, out)
        samples.append((time.perf_counter() - t0) / len(ts))
    per = statistics.median(samples)
    print(f"single frame (Walk.pose_at): {per * 1e6:.2f} us per frame (median of 5 x 20000)")


if __name__ == "__main__":
    main()
