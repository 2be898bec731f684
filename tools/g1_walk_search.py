"""Search a walking gait for Unitree G1 on the detailed model; writes the ``g1-walk`` preset.

The open-loop replay of a harmonic gait on G1 falls for most parameter sets (docs/method.md
§11: the CoP of its 7 cm wide soles saturates at their edge and the robot rolls over it),
so an optimiser that only ranks feasible gaits has nothing to climb on. This search
(Optuna TPE, one process, seeded, so it is reproducible) scores every trial by how far it
got:

* a fall, IK failure or refused gait: the fraction of the planned walk survived
  (``fall time / duration``; ``-1`` when nothing could be simulated);
* a completed walk: ``2 + 0.1 min(margin, 1 cm) / 1 cm - |v / v_req - 1| - |y|`` with the
  whole-walk minimum ZMP margin, the whole walk's mean speed (issue 11 asks it of the
  whole walk, start and stop modules included, so ask a little more than the speed to
  reach: those modules are slower) and ``y`` [m] the mean sideways offset of the two
  soles at the end (a walk that drifts sideways ranks below one that goes straight), so
  that any completed walk ranks above any fall; minus 1 when the plan draws a warning on
  the robot (the CoM target outside the support sole, docs/method.md §14.3).

The gait is the paper's (``paper`` preset) with G1's dimensions and the searched keys:
foot spacing and the CoM's inset from the sole centre (``com_shift = foot_spacing - 2
inset``), step length, K_H, body tilt, lift height, the CoM windows
(``com_sideways``, ``com_forward.T``), the lift start, the transfer window and a yaw trim
(``turn_per_step``, against the yaw the support foot's twist adds at every step,
docs/method.md §11.1). Speed, the foot size and the CoM height (G1's soles and
``com_height``, from its robot file, so that the preset is used there as written) are
fixed. Trial 0 is :data:`START`.

    python tools/g1_walk_search.py --speed 0.103 --steps 10 --trials 120 --seed 3 \\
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
from harmonic_gait.robot.robotfile import ROBOTS_DIR, Robot
from harmonic_gait.robot.robotinit import sole_size
from harmonic_gait.robot.scaling import check_gait_on_robot
from harmonic_gait.sim.simulation import Simulator, simulate_walk

G1 = ROBOTS_DIR / "g1.toml"
SPACE: dict[str, tuple[float, float]] = {
    "foot_spacing": (0.20, 0.25),  # [m]; G1's hips are 0.233 m apart
    "inset": (0.0, 0.02),  # [m] CoM inside the support sole centre
    "step_length": (0.22, 0.27),  # [m]; much longer steps leave the ankle pitch range
    "k_h": (0.5, 1.0),
    "body_tilt": (0.0, 0.08),  # [rad]
    "lift_height": (0.02, 0.04),  # [m]
    "timing.com_sideways.t_b": (0.0, 0.4),  # [s] for a 5 s module
    "timing.com_sideways.T": (2.2, 3.0),
    "timing.com_forward.T": (2.0, 3.0),
    "timing.lift.t_b": (2.0, 2.5),
    "timing.transfer.t_b": (2.3, 2.6),  # the paper's 2.5, 1.5: over before touch-down
    "timing.transfer.T": (1.1, 1.6),
    "turn_per_step": (-0.01, 0.0),  # [rad] the yaw trim
}
START: dict[str, float] = {  # docs/method.md §11.1: the best walk of the earlier 0.1-m/s
    # search (``--speed 0.1 --steps 3 --trials 300 --seed 8``, trial 224, over the first
    # eleven keys, from the hand-made gait on G1's soles), with the transfer ended earlier
    # by hand so that it is complete before the foot can touch, and a yaw trim
    "foot_spacing": 0.243,
    "inset": (0.243 - 0.218344) / 2,  # com_shift 0.218344
    "step_length": 0.250659,
    "k_h": 0.945108,
    "body_tilt": 0.031942,
    "lift_height": 0.023271,
    "timing.com_sideways.t_b": 0.018943,
    "timing.com_sideways.T": 2.842331,
    "timing.com_forward.T": 2.358041,
    "timing.lift.t_b": 2.333709,
    "timing.transfer.t_b": 2.4,
    "timing.transfer.T": 1.3,
    "turn_per_step": -0.005,
}
MARGIN_SCALE = 0.01  # [m] a completed walk's ZMP margin counts up to this
CHECK_STEPS = 10  # steady steps of the check written into the header


def gait_of(params: dict[str, float], speed: float, robot: Robot) -> Gait:
    """The paper's gait with ``robot``'s soles and CoM height and ``params`` (keys of
    :data:`SPACE`), designed for ``robot`` (so that it is used there as written, §14)."""
    over: dict[str, Any] = {k: v for k, v in params.items() if k != "inset"}
    over["com_shift"] = params["foot_spacing"] - 2.0 * params["inset"]
    foot_length, foot_width = sole_size(robot)
    over.update(
        speed=speed,
        foot_length=foot_length,
        foot_width=foot_width,
        com_height=robot.com_height,
        name="g1-walk",
        robot=robot.name,
    )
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
    v = s["mean_speed_mps"] or 0.0
    drift = abs(float(result.series.sole_position[-1, :, 1].mean()))
    quality = 0.1 * min(margin, MARGIN_SCALE) / MARGIN_SCALE - abs(v / speed - 1.0) - drift
    # a completed walk whose plan draws a warning (§14.3) ranks below every clean one
    warned = 1.0 if check_gait_on_robot(gait, sim.robot) else 0.0
    return 2.0 + quality - warned, s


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
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        direction="maximize", sampler=optuna.samplers.TPESampler(seed=args.seed)
    )
    study.enqueue_trial(_to_trial(START))
    t0 = time.perf_counter()

    def objective(trial: optuna.Trial) -> float:
        params = {k: trial.suggest_float(_name(k), lo, hi) for k, (lo, hi) in SPACE.items()}
        value, _ = score(gait_of(params, args.speed, robot), sim, args.steps, args.speed)
        return value

    def report(st: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        if trial.value is not None and trial.value >= st.best_value:
            print(f"{time.perf_counter() - t0:7.0f} s  trial {trial.number}: {trial.value:.4f}")

    study.optimize(objective, n_trials=args.trials, callbacks=[report])
    wall = time.perf_counter() - t0
    best = {k: study.best_params[_name(k)] for k in SPACE}
    gait = gait_of(best, args.speed, robot).as_written()
    check = simulate_walk(gait, steps=CHECK_STEPS, simulator=sim)
    command = " ".join(["python", "tools/g1_walk_search.py", *sys.argv[1:]])
    start = " (trial 0: the start, docs/method.md §11.1)"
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
