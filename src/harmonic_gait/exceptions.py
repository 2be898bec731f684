"""One exception hierarchy for the package.

Every error a *user* can cause (a wrong gait file, an unreachable pose, a robot
model without the expected joints) is a :class:`HarmonicGaitError`. Its message
is one line that names where the problem is (file, field), the offending value
and what is allowed; the CLI prints it and exits with code 2, no traceback.
"""

from __future__ import annotations

import math
from typing import Any


class HarmonicGaitError(Exception):
    """Base class of every error raised on purpose by harmonic-gait."""


class ConfigError(HarmonicGaitError, ValueError):
    """A gait, robot or study file (or a ``--set`` override) is invalid.

    Args:
        source: file name (or ``"--set"``, ``"<library call>"``) the value came from.
        field: dotted path of the offending field, e.g. ``"gait.speed"``.
        value: the value received.
        allowed: what would have been accepted, e.g. ``"> 0"``.
    """

    def __init__(self, source: str, field: str, value: Any, allowed: str) -> None:
        self.source = source
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{source}: {field} = {value!r}: {allowed}")


def check_seconds(
    field: str,
    value: float | None,
    *,
    source: str = "<library call>",
    allow_zero: bool = False,
) -> None:
    """Raise a :class:`ConfigError` naming ``source`` and ``field`` unless ``value`` is
    ``None`` (not set) or a finite time in [s], > 0 (``>= 0`` with ``allow_zero``)."""
    if value is None:
        return
    try:
        ok = math.isfinite(value)
    except TypeError:  # not a number
        ok = False
    if not (ok and (value >= 0 if allow_zero else value > 0)):
        bound = ">= 0 s" if allow_zero else "> 0 s"
        raise ConfigError(source, field, value, f"a finite time {bound}")


class GaitError(HarmonicGaitError, ValueError):
    """A gait is well-formed but physically impossible (feet cross, foot underground)."""


class RobotModelError(HarmonicGaitError):
    """A robot model or robot file does not fit what harmonic-gait needs."""


class UnreachablePoseError(HarmonicGaitError):
    """Inverse kinematics cannot reach a frame (docs/method.md §6).

    Args:
        time: time of the frame in [s].
        target: short description of the target that is out of reach.
        residual: norm of the remaining task error.
    """

    def __init__(self, time: float, target: str, residual: float, detail: str = "") -> None:
        self.time = time
        self.target = target
        self.residual = residual
        msg = f"t = {time:.4f} s: cannot reach {target} (residual {residual:.3g})"
        if detail:
            msg += f": {detail}"
        super().__init__(msg)
