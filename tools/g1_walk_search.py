"""Search a walking gait for Unitree G1 on the detailed model; writes the ``g1-walk`` preset.

The open-loop replay of a harmonic gait on G1 falls for most parameter sets (docs/method.md
§11: the CoP of its 7 cm wide soles saturates at their edge and the robot rolls over it),
so an optimiser that only ranks feasible gaits has nothing to climb on. This search
(Optuna TPE, one process, seeded, so it is reproducible) scores every trial by how far it
got:

* a fall, IK failure or refused gait: the fraction of the planned walk survived
  (``fall time / duration``; ``-1`` when nothing could be simulated);
* a completed walk: ``2 + 0.1 min(margin, 1 cm) / 1 cm - |v / v_req - 1|`` with the
  whole-walk minimum ZMP margin and the steady part's mean speed (a short walk's
  whole-walk speed is mostly its start and stop modules), so that any completed walk
  ranks above any fall.

The gait is the paper's (``paper`` preset) with G1's dimensions and the searched keys:
foot spacing and the CoM's inset from the sole centre (``com_shift = foot_spacing - 2
inset``), step length, K_H, CoM height, body tilt, lift height, the CoM windows
(``com_sideways``, ``com_forward.T``) and the lift start. Speed and the foot size (G1's
soles, from its robot file) are fixed.

    python tools/g1_walk_search.py --speed 0.1 --steps 3 --trials 300 --seed 8 \\
        -o src/harmonic_gait/presets/g1-walk.toml
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import optuna

from harmonic_gait import load_preset, load_robot
from harmonic_gait.exceptions import HarmonicGaitError
from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.robot.robotfile import ROBOTS_DIR
from harmonic_gait.robot.robotinit import sole_size
from harmonic_gait.sim.simulation import Simulator, simulate_walk

G1 = ROBOTS_DIR / "g1.toml"
SPACE: dict[str, tuple[float, float]] = {
    "foot_spacing": (0.20, 0.25),  # [m]; G1's hips are 0.233 m apart
    "inset": (0.0, 0.02),  # [m] CoM inside the support sole centre
    "step_length": (0.22, 0.27),  # [m]; much longer steps leave the ankle pitch range
    "k_h": (0.5, 1.0),
    "com_height": (0.60, 0.64),  # [m]; the robot file's 0.623 in the middle
    "body_tilt": (0.0, 0.08),  # [rad]
    "lift_height": (0.02, 0.04),  # [m]
    "timing.com_sideways.t_b": (0.0, 0.4),  # [s] for a 5 s module
    "timing.com_sideways.T": (2.2, 3.0),
    "timing.com_forward.T": (2.0, 3.0),
    "timing.lift.t_b": (2.0, 2.5),
}
START: dict[str, float] = {  # by hand (docs/method.md §11.1): the paper's gait on G1's
    # soles, the CoM 5 mm inside the sole centre, moving sideways from touch-down into
    # single support (2.7 s of 5), the body tilted 0.04 rad
    "foot_spacing": 0.237,
    "inset": 0.005,
    "step_length": 0.25,
    "k_h": 1.0,
    "com_height": 0.623,
    "body_tilt": 0.04,
    "lift_height": 0.03,
    "timing.com_sideways.t_b": 0.1,
    "timing.com_sideways.T": 2.7,
    "timing.com_forward.T": 2.48,
    "timing.lift.t_b": 2.25,
}
MARGIN_SCALE = 0.01  # [m] a completed walk's ZMP margin counts up to this
CHECK_STEPS = 10  # steady steps of the check written into the header


def gait_of(params: dict[str, float], speed: float, foot: tuple[float, float], robot: str) -> Gait:
    """The paper's gait with G1's dimensions and ``params`` (keys of :data:`SPACE`),
    designed for the robot named ``robot`` (so that it is used there as written, §14)."""
    over: dict[str, Any] = {k: v for k, v in params.items() if k != "inset"}
    over["com_shift"] = params["foot_spacing"] - 2.0 * params["inset"]
    over.update(speed=speed, foot_length=foot[0], foot_width=foot[1], name="g1-walk", robot=robot)
    return load_preset("paper", over)


def score(gait: Gait, sim: Simulator, steps: int, speed: float) -> tuple[float, dict[str, Any]]:
    """The search's score of one gait (module docstring) and the run's summary."""
    try:
        result = simulate_walk(gait, steps=steps, simulator=sim)
    except HarmonicGaitError as exc:
        return -1.0, {"error": str(exc).splitlines()[0]}
    s = result.summary()
    if s["fell"]:
        return s["fall_time_s"] / result.duration, s
    margin = s["min_zmp_margin_m"] if s["min_zmp_margin_m"] is not None else -1.0
    v = s["steady_mean_speed_mps"] or 0.0
    return 2.0 + 0.1 * min(margin, MARGIN_SCALE) / MARGIN_SCALE - abs(v / speed - 1.0), s


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", type=Path, default=G1, help="robot file (default: G1's)")
    ap.add_argument("--speed", type=float, required=True, help="requested speed [m/s]")
    ap.add_argument("--steps", type=int, default=3, help="steady steps per trial")
    ap.add_argument("--trials", type=int, default=600)
    ap.add_argument("--seed", type=int, default=8)
    ap.add_argument("-o", "--output", type=Path, required=True, help="gait file to write")
    args = ap.parse_args()
    robot = load_robot(args.robot)
    sim = Simulator(robot)
    foot = sole_size(robot)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        direction="maximize", sampler=optuna.samplers.TPESampler(seed=args.seed)
    )
    study.enqueue_trial(_to_trial(START))
    t0 = time.perf_counter()

    def objective(trial: optuna.Trial) -> float:
        params = {k: trial.suggest_float(_name(k), lo, hi) for k, (lo, hi) in SPACE.items()}
        value, _ = score(
            gait_of(params, args.speed, foot, robot.name), sim, args.steps, args.speed
        )
        return value

    def report(st: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        if trial.value is not None and trial.value >= st.best_value:
            print(f"{time.perf_counter() - t0:7.0f} s  trial {trial.number}: {trial.value:.4f}")

    study.optimize(objective, n_trials=args.trials, callbacks=[report])
    wall = time.perf_counter() - t0
    best = {k: study.best_params[_name(k)] for k in SPACE}
    gait = gait_of(best, args.speed, foot, robot.name).as_written()
    check = simulate_walk(gait, steps=CHECK_STEPS, simulator=sim)
    command = " ".join(["python", "tools/g1_walk_search.py", *sys.argv[1:]])
    start = " (trial 0: the hand-made start, docs/method.md §11.1)"
    header = [
        "# g1-walk: a harmonic gait for Unitree G1 (robots/g1.toml), docs/method.md §7.9, §11.1.",
        "# Produced by",
        f"#     {command}",
        f"# ({args.trials} trials, best {study.best_trial.number}"
        f"{start if study.best_trial.number == 0 else ''}: score {study.best_value:.4f}; "
        f"{wall / 60:.1f} min wall on one core).",
        f"# {CHECK_STEPS} steady steps on the detailed model:",
        *(f"#   {line}" for line in check.headline()),
        f"# Check: hgait simulate --robot src/harmonic_gait/robots/g1.toml --preset g1-walk "
        f"--steps {CHECK_STEPS}",
        "",
    ]
    text = gait.to_toml()
    args.output.write_text("\n".join(header) + text, encoding="utf-8")
    print(
        f"wrote {args.output}: best trial {study.best_trial.number}, score {study.best_value:.4f}"
    )
    return 0


def _name(key: str) -> str:
    return key.replace(".", "_")


def _to_trial(params: dict[str, float]) -> dict[str, float]:
    return {_name(k): v for k, v in params.items()}


if __name__ == "__main__":
    sys.exit(main())
