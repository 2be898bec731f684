"""What a robustness search searches (docs/method.md §17): the parts of
``robustness.json`` and their keys, the families of limits, and the bisections' settings
(:class:`RobustnessSettings`, the flags of ``hgait robustness``).

Apart from the search itself (:mod:`harmonic_gait.sim.robustness`, which re-exports every
name here) so that the command line can check its flags without importing the simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from harmonic_gait.exceptions import ConfigError

LIBRARY = "<library call>"

MODES = ("open_loop", "stabilised")
"""The parts of a robustness report: the open-loop replay and the stabilised walk."""

DIRECTIONS = ("forward", "backward", "left", "right")
"""Push directions, relative to the walking direction at the push."""

PUSHED_STEP = 3
"""The steady step (counted from 1) whose single and double support are pushed."""

PARTS: dict[str, tuple[str, ...]] = {
    "push_impulse_Ns": DIRECTIONS,
    "push_impulse_double_support_Ns": DIRECTIONS,
    "slope_deg": ("up", "down"),
    "mass_scale": ("min", "max"),
    "drive_scale": ("min", "max"),
}
"""The keys of each part of ``robustness.json`` and their sub-keys."""

LIMITS: dict[str, tuple[str, ...]] = {
    "push": ("push_impulse_Ns", "push_impulse_double_support_Ns"),
    "slope": ("slope_deg",),
    "mass": ("mass_scale",),
    "drive": ("drive_scale",),
}
"""The families of limits a search may be restricted to (``hgait robustness --limits``),
each with the keys of :data:`PARTS` it fills."""


@dataclass(frozen=True, kw_only=True)
class RobustnessSettings:
    """Bounds and tolerances of the bisections (the flags of ``hgait robustness``).

    Attributes:
        steps: steady steps of the short walk, >= :data:`PUSHED_STEP`.
        push_duration: how long each push lasts in [s].
        impulse_max: the largest push impulse tried in [N s].
        impulse_tolerance: bisection tolerance of the impulse in [N s].
        slope_max: the steepest slope tried, up and down, in [deg].
        slope_tolerance: bisection tolerance of the slope in [deg].
        scale_min, scale_max: the smallest and largest mass and drive factors tried.
        scale_tolerance: bisection tolerance of the factors.
        limits: the families of :data:`LIMITS` to search (default all); the keys of the
            others are ``null`` in ``robustness.json``.
        feedforward: command the drives of both modes with the compliance feedforward
            (docs/method.md §7.10); ``None``: what the gait says (``gait.feedforward``).
        cop_bound: plan the walk of both modes through the dynamics filter with this
            bound in [m] (docs/method.md §7.11); ``None``: the frames' CoM.
    """

    steps: int = 5
    push_duration: float = 0.1
    impulse_max: float = 150.0
    impulse_tolerance: float = 2.0
    slope_max: float = 15.0
    slope_tolerance: float = 0.25
    scale_min: float = 0.25
    scale_max: float = 4.0
    scale_tolerance: float = 0.02
    limits: tuple[str, ...] = tuple(LIMITS)
    feedforward: bool | None = None
    cop_bound: float | None = None

    def __post_init__(self) -> None:
        unknown = [name for name in self.limits if name not in LIMITS]
        if unknown or not self.limits:
            raise ConfigError(
                LIBRARY,
                "limits",
                unknown[0] if unknown else list(self.limits),
                f"one or more of {list(LIMITS)}",
            )
        if self.steps < PUSHED_STEP:
            raise ConfigError(
                LIBRARY, "steps", self.steps, f">= {PUSHED_STEP} (the pushed steady step)"
            )
        for name in (
            "push_duration",
            "impulse_max",
            "impulse_tolerance",
            "slope_max",
            "slope_tolerance",
            "scale_tolerance",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(LIBRARY, name, value, "a finite number > 0")
        if not 0.0 < self.scale_min < 1.0:
            raise ConfigError(LIBRARY, "scale_min", self.scale_min, "0 < factor < 1")
        if not (self.scale_max > 1.0 and math.isfinite(self.scale_max)):
            raise ConfigError(LIBRARY, "scale_max", self.scale_max, "a finite factor > 1")
        if not self.slope_max < 90.0:
            raise ConfigError(LIBRARY, "slope_max", self.slope_max, "< 90 deg")
