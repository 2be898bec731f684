"""Designer benchmark: from an edit to the updated frames, IK and plot data (paper walk).

Run: ``python benchmarks/bench_design.py``. Target (issue 13, one core): at most 200 ms
from an edit of ``step_length`` to the page's kinematic data -- the planned walk, the
plotted pose components, the IK'd frames of the 3-D replay (10 Hz, each distinct module
solved once), the footprints, CoM and ZMP paths. The Table-1 figures (measured at
1 kHz, as ``hgait info``) are timed apart, and the whole update with them.
"""

from __future__ import annotations

import statistics
import time

from harmonic_gait.design.session import DesignSession
from harmonic_gait.gait.gaitfile import load_preset


def main(repeats: int = 20) -> None:
    session = DesignSession(load_preset("paper"))
    kinematics, figures, total = [], [], []
    for k in range(repeats):
        t0 = time.perf_counter()
        view = session.apply({"step_length": 0.38 + 0.002 * (k % 10)})
        total.append(time.perf_counter() - t0)
        kinematics.append(view.seconds["kinematics"])
        figures.append(view.seconds["figures"])
    n = len(view.replay.t)
    print(
        f"paper walk: {len(view.walk.modules)} modules, {view.walk.duration:.1f} s, "
        f"{len(view.frames)} plotted frames, {n} IK'd replay frames"
    )
    for name, samples in (
        ("edit -> frames, IK, plot data", kinematics),
        ("Table-1 figures (1 kHz)", figures),
        ("whole update", total),
    ):
        ms = sorted(1e3 * s for s in samples)
        print(
            f"{name:<30} median {statistics.median(ms):6.1f} ms, "
            f"p90 {ms[int(0.9 * (len(ms) - 1))]:6.1f} ms, best {ms[0]:6.1f} ms"
        )


if __name__ == "__main__":
    main()
