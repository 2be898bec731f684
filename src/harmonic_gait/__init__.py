"""harmonic-gait: biped walking gaits by the method of piecewise harmonic functions.

The pipeline, one subpackage per stage (docs/method.md):

========================  =====================================================
:mod:`harmonic_gait.gait`  elements -> modules and walks -> frames (pose vector S)
:mod:`harmonic_gait.robot` robot files, body orientation, whole-body IK
:mod:`harmonic_gait.sim`   detailed model: drives, simulation, criteria
:mod:`harmonic_gait.viz`   figures and videos
:mod:`harmonic_gait.simplified`  linear inverted pendulum, harmonic fit, comparisons
:mod:`harmonic_gait.tune`  study files, optimisation
:mod:`harmonic_gait.realtime`  online generator, UDP streaming
========================  =====================================================

The names most used are re-exported here (``from harmonic_gait import plan_walk``); they
are imported on first use, so ``import harmonic_gait`` stays cheap.
"""

from __future__ import annotations

import importlib
import os as _os
from typing import TYPE_CHECKING, Any

# MuJoCo picks its OpenGL backend when first imported: headless rendering by default.
_os.environ.setdefault("MUJOCO_GL", "egl")

from harmonic_gait.exceptions import (
    ConfigError,
    GaitError,
    HarmonicGaitError,
    RobotModelError,
    UnreachablePoseError,
)

__version__ = "0.1.0"

_LAZY: dict[str, str] = {
    # gait
    "COMPONENTS": "harmonic_gait.gait.pose",
    "FootPose": "harmonic_gait.gait.pose",
    "Element": "harmonic_gait.gait.elements",
    "Gait": "harmonic_gait.gait.gaitfile",
    "load_gait": "harmonic_gait.gait.gaitfile",
    "load_preset": "harmonic_gait.gait.gaitfile",
    "preset_names": "harmonic_gait.gait.gaitfile",
    "Walk": "harmonic_gait.gait.walk",
    "plan_walk": "harmonic_gait.gait.walk",
    "Frames": "harmonic_gait.gait.frames",
    "measure": "harmonic_gait.gait.characteristics",
    # robot
    "Robot": "harmonic_gait.robot.robotfile",
    "load_robot": "harmonic_gait.robot.robotfile",
    "body_rotation": "harmonic_gait.robot.orientation",
    "WholeBodyIK": "harmonic_gait.robot.ik",
    "JointTrajectory": "harmonic_gait.robot.ik",
    # sim
    "Simulator": "harmonic_gait.sim.simulation",
    "SimOptions": "harmonic_gait.sim.simulation",
    "SimulationResult": "harmonic_gait.sim.simulation",
    "simulate_walk": "harmonic_gait.sim.simulation",
    "SimSeries": "harmonic_gait.sim.series",
    "compute_criteria": "harmonic_gait.sim.criteria",
    # simplified model
    "solve_periodic": "harmonic_gait.simplified.lipm",
    "solve_walk": "harmonic_gait.simplified.lipm",
    "fit_gait": "harmonic_gait.simplified.fit",
    "compare_gaits": "harmonic_gait.simplified.compare",
    # tune
    "load_study": "harmonic_gait.tune.study",
    "optimise": "harmonic_gait.tune.optimize",
    # realtime
    "OnlineGenerator": "harmonic_gait.realtime.online",
}

if TYPE_CHECKING:
    from harmonic_gait.gait.characteristics import measure
    from harmonic_gait.gait.elements import Element
    from harmonic_gait.gait.frames import Frames
    from harmonic_gait.gait.gaitfile import Gait, load_gait, load_preset, preset_names
    from harmonic_gait.gait.pose import COMPONENTS, FootPose
    from harmonic_gait.gait.walk import Walk, plan_walk
    from harmonic_gait.realtime.online import OnlineGenerator
    from harmonic_gait.robot.ik import JointTrajectory, WholeBodyIK
    from harmonic_gait.robot.orientation import body_rotation
    from harmonic_gait.robot.robotfile import Robot, load_robot
    from harmonic_gait.sim.criteria import compute_criteria
    from harmonic_gait.sim.series import SimSeries
    from harmonic_gait.sim.simulation import SimOptions, SimulationResult, Simulator, simulate_walk
    from harmonic_gait.simplified.compare import compare_gaits
    from harmonic_gait.simplified.fit import fit_gait
    from harmonic_gait.simplified.lipm import solve_periodic, solve_walk
    from harmonic_gait.tune.optimize import optimise
    from harmonic_gait.tune.study import load_study


def __getattr__(name: str) -> Any:
    """Import a re-exported name on first use (PEP 562)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'harmonic_gait' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "COMPONENTS",
    "ConfigError",
    "Element",
    "FootPose",
    "Frames",
    "Gait",
    "GaitError",
    "HarmonicGaitError",
    "JointTrajectory",
    "OnlineGenerator",
    "Robot",
    "RobotModelError",
    "SimOptions",
    "SimSeries",
    "SimulationResult",
    "Simulator",
    "UnreachablePoseError",
    "Walk",
    "WholeBodyIK",
    "__version__",
    "body_rotation",
    "compare_gaits",
    "compute_criteria",
    "fit_gait",
    "load_gait",
    "load_preset",
    "load_robot",
    "load_study",
    "measure",
    "optimise",
    "plan_walk",
    "preset_names",
    "simulate_walk",
    "solve_periodic",
    "solve_walk",
]
