"""harmonic-gait: biped walking gaits by the method of piecewise harmonic functions.

The pipeline (SPEC sections 1-10): elements -> gait (modules) -> frames (pose vector S)
-> body orientation and whole-body IK -> joint trajectories -> simulation -> criterion
-> optimisation.
"""

import os as _os

# MuJoCo picks its OpenGL backend when first imported: headless rendering by default.
_os.environ.setdefault("MUJOCO_GL", "egl")

from .exceptions import (
    ConfigError,
    GaitError,
    HarmonicGaitError,
    RobotModelError,
    UnreachablePoseError,
)
from .frames import Frames
from .pose import COMPONENTS, FootPose

__version__ = "0.1.0"

__all__ = [
    "COMPONENTS",
    "ConfigError",
    "FootPose",
    "Frames",
    "GaitError",
    "HarmonicGaitError",
    "RobotModelError",
    "UnreachablePoseError",
    "__version__",
]
