"""The camera of a rendered walk: where it looks from, and its named views.

:class:`CameraSpec` is what ``hgait render --camera`` and the renderer
(:mod:`harmonic_gait.viz.render`) read; it is plain geometry, apart from the renderer so
that the command line can name the views without importing MuJoCo.

Camera geometry (MuJoCo's free camera): the camera looks at the point ``lookat`` from

.. math::

    p_{cam} = p_{lookat} - d \\begin{bmatrix} \\cos e \\cos a \\\\ \\cos e \\sin a \\\\
    \\sin e \\end{bmatrix}

with azimuth ``a``, elevation ``e`` (negative: looking down) and distance ``d``. So
azimuth 90 deg is a side view of the robot's right side (walking direction +x to the
right of the image), 180 deg looks at its front, 0 deg at its back. The tracked point is
the whole-robot CoM (the centre of mass of the subtree of the floating base); in a video
it is smoothed by a centred moving average so that the camera does not sway with the
robot.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from harmonic_gait.exceptions import ConfigError

_SOURCE: Final = "<library call>"


@dataclass(frozen=True)
class CameraSpec:
    """A camera that follows the robot (module docstring: geometry).

    Attributes:
        azimuth: horizontal viewing direction in [deg] (90: side view, 180: front view).
        elevation: vertical viewing angle in [deg], -90 (from above) to 90; negative
            looks down.
        distance: distance from the camera to the tracked point in [m].
        track: follow the robot (its CoM); ``False`` keeps the camera on ``lookat``.
        lookat: offset in [m] (world frame) added to the tracked point, or the fixed
            point looked at when ``track`` is false.
        follow_z: follow the tracked point's height too; by default the camera keeps the
            height of the tracked point at the first frame (a steadier picture).
        smoothing: width in [s] of the centred moving average applied to the tracked point
            in a video (0: none).
        fovy: vertical field of view in [deg].
        shadows: render shadows (slow on a CPU renderer).
        reflections: render floor reflections (slow on a CPU renderer).
        skybox: draw the sky texture (when the scene has one).
    """

    azimuth: float = 135.0
    elevation: float = -12.0
    distance: float = 4.0
    track: bool = True
    lookat: tuple[float, float, float] = (0.0, 0.0, 0.0)
    follow_z: bool = False
    smoothing: float = 1.0
    fovy: float = 45.0
    shadows: bool = False
    reflections: bool = False
    skybox: bool = True

    def __post_init__(self) -> None:
        checks: list[tuple[str, float, bool, str]] = [
            ("azimuth", self.azimuth, math.isfinite(self.azimuth), "a finite angle [deg]"),
            (
                "elevation",
                self.elevation,
                math.isfinite(self.elevation) and -90.0 <= self.elevation <= 90.0,
                "in [-90, 90] deg",
            ),
            (
                "distance",
                self.distance,
                math.isfinite(self.distance) and self.distance > 0.0,
                "> 0 m",
            ),
            (
                "smoothing",
                self.smoothing,
                math.isfinite(self.smoothing) and self.smoothing >= 0.0,
                ">= 0 s",
            ),
            (
                "fovy",
                self.fovy,
                math.isfinite(self.fovy) and 1.0 <= self.fovy <= 160.0,
                "in [1, 160] deg",
            ),
        ]
        for name, value, ok, allowed in checks:
            if not ok:
                raise ConfigError(_SOURCE, f"camera.{name}", value, allowed)
        try:
            lookat = tuple(float(v) for v in np.asarray(self.lookat, dtype=float).reshape(-1))
        except (TypeError, ValueError):
            lookat = ()
        if len(lookat) != 3 or not all(math.isfinite(v) for v in lookat):
            raise ConfigError(_SOURCE, "camera.lookat", self.lookat, "three finite numbers [m]")
        object.__setattr__(self, "lookat", lookat)

    @classmethod
    def preset(cls, name: str, **options: Any) -> CameraSpec:
        """A named view (:data:`CAMERA_PRESETS`) with some options changed.

        Raises:
            ConfigError: unknown preset name or option.
        """
        if name not in CAMERA_PRESETS:
            raise ConfigError(_SOURCE, "camera", name, f"one of {', '.join(CAMERA_PRESETS)}")
        return cls.from_options({**CAMERA_PRESETS[name], **options})

    @classmethod
    def from_options(cls, options: Mapping[str, Any]) -> CameraSpec:
        """A camera from a mapping of field names to values.

        Raises:
            ConfigError: an unknown option (the message lists the valid ones) or a bad value.
        """
        names = [f.name for f in dataclasses.fields(cls)]
        for key in options:
            if key not in names:
                raise ConfigError(
                    _SOURCE, f"camera.{key}", options[key], f"unknown option; valid: {names}"
                )
        return cls(**options)

    @classmethod
    def parse(cls, text: str) -> CameraSpec:
        """A camera from a command-line text: ``PRESET``, ``KEY=VALUE,...`` or both,
        e.g. ``side``, ``side,distance=6`` or ``azimuth=120,elevation=-20``.

        Booleans are ``true``/``false``; ``lookat`` is three numbers separated by ``:``.

        Raises:
            ConfigError: unknown preset or option, or a value that does not parse.
        """
        parts = [p.strip() for p in text.split(",") if p.strip()]
        base: dict[str, Any] = {}
        options: dict[str, Any] = {}
        kinds = {f.name: f.type for f in dataclasses.fields(cls)}
        for k, part in enumerate(parts):
            if "=" not in part:
                if k != 0:
                    raise ConfigError(
                        "--camera", "camera", part, "a preset name comes first, then KEY=VALUE"
                    )
                if part not in CAMERA_PRESETS:
                    raise ConfigError(
                        "--camera", "camera", part, f"one of {', '.join(CAMERA_PRESETS)}"
                    )
                base = dict(CAMERA_PRESETS[part])
                continue
            key, _, raw = (s.strip() for s in part.partition("="))
            if key not in kinds:
                raise ConfigError(
                    "--camera", f"camera.{key}", raw, f"unknown option; valid: {list(kinds)}"
                )
            kind = str(kinds[key])
            try:
                if kind == "bool":
                    if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                        raise ValueError(raw)
                    options[key] = raw.lower() in ("true", "1", "yes")
                elif key == "lookat":
                    options[key] = tuple(float(v) for v in raw.split(":"))
                else:
                    options[key] = float(raw)
            except ValueError:
                allowed = (
                    "true or false"
                    if kind == "bool"
                    else "X:Y:Z in [m]"
                    if key == "lookat"
                    else "a number"
                )
                raise ConfigError("--camera", f"camera.{key}", raw, allowed) from None
        return cls.from_options({**base, **options})


CAMERA_PRESETS: Final[dict[str, dict[str, Any]]] = {
    "three_quarter": {"azimuth": 135.0, "elevation": -12.0, "distance": 4.0},
    "side": {"azimuth": 90.0, "elevation": -8.0, "distance": 4.0},
    "front": {"azimuth": 180.0, "elevation": -8.0, "distance": 4.0},
    "back": {"azimuth": 0.0, "elevation": -12.0, "distance": 4.0},
    "top": {"azimuth": 90.0, "elevation": -89.0, "distance": 6.0},
}
"""Named views for :meth:`CameraSpec.preset` and ``hgait render --camera``."""
