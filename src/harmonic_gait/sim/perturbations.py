"""Perturbations of the detailed model: pushes, a slope and model errors (docs/method.md §17).

A :class:`Perturbations` rides in :class:`~harmonic_gait.sim.simulation.SimOptions`. What
changes the model is applied when the :class:`~harmonic_gait.sim.simulation.Simulator`
builds its scene, so the open-loop replay and the stabilised run both see it:

- ``slope_deg`` :math:`\\theta`: the ground pitched along the walking direction (world
  :math:`x`, the walk's start heading), positive uphill. The floor stays the plane
  :math:`z = 0` the gait plans its footholds on, and gravity is turned instead, about the
  lateral axis :math:`y`:

  .. math:: g_\\theta = R_y(\\theta)\\, g = |g|\\,(-\\sin\\theta,\\; 0,\\; -\\cos\\theta)

  (for the model's :math:`g = (0, 0, -|g|)`). In the frame of a slope rising at
  :math:`\\theta` along :math:`x` that is exactly the gravity a robot walking up it
  feels, so the two are the same physics; the floor frame is the slope's frame.
- ``mass_scale`` :math:`s_m`: every body's mass and rotational inertia times
  :math:`s_m` (the whole robot :math:`s_m` times heavier, shape unchanged).
- ``com_offset`` :math:`(\\Delta x, \\Delta y)`: the base body's centre of mass moved by
  that much in the base body's frame (its inertia about the CoM kept).
- ``drive_scale`` :math:`s_d`: every drive's :math:`k_p` and :math:`k_v` times :math:`s_d`
  (lag, torque and flow limits kept).

A :class:`Push` is a horizontal force on the base body, world frame, held over a window;
:func:`base_wrench` turns the list into the per-step wrench array that the run applies at
the base body's centre of mass (MuJoCo ``xfrc_applied``).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

    from harmonic_gait.sim.drives import DriveConfig

LIBRARY = "<library call>"
"""Source named by a validation error raised for a library call."""

MAX_SLOPE_DEG = 90.0
"""A slope must lie strictly between minus and plus this [deg] (a wall is no slope)."""

WRENCH_SIZE = 6
"""Columns of a body wrench: force (3) [N], then torque (3) [N m], world frame."""

PUSH_KEYS = ("t", "fx", "fy", "duration")
"""The keys of a push written as text, ``t=...,fx=...,fy=...,duration=...``."""


def _iterable(value: Any) -> bool:
    """``value`` can be iterated (a tuple, list, array...)."""
    try:
        iter(value)
    except TypeError:
        return False
    return True


def _finite(source: str, name: str, value: Any, allowed: str = "a finite number") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(source, name, value, allowed) from None
    if not math.isfinite(v):
        raise ConfigError(source, name, value, allowed)
    return v


@dataclass(frozen=True)
class Push:
    """A horizontal push on the base body (docs/method.md §17).

    Attributes:
        t: walk time the push starts in [s] (t = 0 at the first frame).
        fx: force along world :math:`x` in [N].
        fy: force along world :math:`y` in [N].
        duration: how long the force is held in [s]; its impulse is
            :math:`J = (f_x, f_y)\\,\\Delta t` [N s].
    """

    t: float
    fx: float
    fy: float
    duration: float = 0.1

    def __post_init__(self) -> None:
        self.check()

    def check(self, source: str = LIBRARY, name: str = "push") -> None:
        """Raise :class:`ConfigError` naming ``name.<field>`` for a value out of range."""
        if not _finite(source, f"{name}.t", self.t, "a finite time >= 0 s") >= 0.0:
            raise ConfigError(source, f"{name}.t", self.t, "a finite time >= 0 s")
        _finite(source, f"{name}.fx", self.fx, "a finite force in N")
        _finite(source, f"{name}.fy", self.fy, "a finite force in N")
        if not _finite(source, f"{name}.duration", self.duration, "a finite time > 0 s") > 0.0:
            raise ConfigError(source, f"{name}.duration", self.duration, "a finite time > 0 s")

    @property
    def impulse(self) -> tuple[float, float]:
        """:math:`(J_x, J_y) = (f_x, f_y)\\,\\Delta t` in [N s]."""
        return self.fx * self.duration, self.fy * self.duration

    @classmethod
    def parse(cls, text: str, source: str = "--push") -> Push:
        """A push from ``t=2.5,fx=300,fy=0,duration=0.1`` (``duration`` may be left out:
        0.1 s).

        Raises:
            ConfigError: a missing, unknown or repeated key, or a value out of range.
        """
        values: dict[str, float] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, raw = (s.strip() for s in part.partition("="))
            if not sep or key not in PUSH_KEYS:
                raise ConfigError(source, "push", text, f"KEY=VALUE pairs with keys {PUSH_KEYS}")
            if key in values:
                raise ConfigError(source, f"push.{key}", text, "each key once")
            values[key] = _finite(source, f"push.{key}", raw)
        missing = [k for k in PUSH_KEYS[:3] if k not in values]
        if missing:
            raise ConfigError(
                source,
                f"push.{missing[0]}",
                text,
                "t, fx and fy are required, e.g. t=2.5,fx=300,fy=0,duration=0.1",
            )
        try:
            return cls(**values)
        except ConfigError as exc:
            raise ConfigError(source, exc.field, exc.value, exc.allowed) from None


@dataclass(frozen=True)
class Perturbations:
    """What is changed in a simulated walk (docs/method.md §17; module docstring).

    Attributes:
        pushes: pushes on the base body (world frame).
        slope_deg: ground pitch along the walking direction in [deg], positive uphill,
            strictly between ∓:data:`MAX_SLOPE_DEG`.
        mass_scale: factor on every body's mass and inertia, > 0.
        com_offset: shift of the base body's CoM in its own frame, (x, y) in [m].
        drive_scale: factor on every drive's kp and kv, > 0.
    """

    pushes: tuple[Push, ...] = ()
    slope_deg: float = 0.0
    mass_scale: float = 1.0
    com_offset: tuple[float, float] = (0.0, 0.0)
    drive_scale: float = 1.0

    def __post_init__(self) -> None:
        src = LIBRARY
        if not _iterable(self.pushes):
            raise ConfigError(src, "pushes", self.pushes, "a sequence of Push")
        if not _iterable(self.com_offset):
            raise ConfigError(src, "com_offset", self.com_offset, "two values X,Y in m")
        pushes, offset = tuple(self.pushes), tuple(self.com_offset)
        object.__setattr__(self, "pushes", pushes)
        for i, push in enumerate(self.pushes):
            if not isinstance(push, Push):
                raise ConfigError(src, f"pushes[{i}]", push, "a Push(t, fx, fy, duration)")
        slope = _finite(src, "slope_deg", self.slope_deg)
        if not abs(slope) < MAX_SLOPE_DEG:
            raise ConfigError(
                src, "slope_deg", self.slope_deg, f"-{MAX_SLOPE_DEG:g} < deg < {MAX_SLOPE_DEG:g}"
            )
        for name in ("mass_scale", "drive_scale"):
            value = getattr(self, name)
            if not _finite(src, name, value, "a finite factor > 0") > 0.0:
                raise ConfigError(src, name, value, "a finite factor > 0")
        if len(offset) != 2:
            raise ConfigError(src, "com_offset", self.com_offset, "two values X,Y in m")
        object.__setattr__(
            self,
            "com_offset",
            tuple(
                _finite(src, f"com_offset.{axis}", value, "a finite offset in m")
                for axis, value in zip("xy", offset, strict=True)
            ),
        )

    @property
    def changes_model(self) -> bool:
        """Anything but pushes differs from the nominal model."""
        return self.model_part() != Perturbations()

    def model_part(self) -> Perturbations:
        """These perturbations without the pushes (what the scene is built with)."""
        return Perturbations(
            slope_deg=self.slope_deg,
            mass_scale=self.mass_scale,
            com_offset=self.com_offset,
            drive_scale=self.drive_scale,
        )

    def with_pushes(self, *pushes: Push) -> Perturbations:
        """A copy with ``pushes`` instead of this one's."""
        return Perturbations(**{**self._fields(), "pushes": tuple(pushes)})

    def _fields(self) -> dict[str, Any]:
        return {
            "pushes": self.pushes,
            "slope_deg": self.slope_deg,
            "mass_scale": self.mass_scale,
            "com_offset": self.com_offset,
            "drive_scale": self.drive_scale,
        }

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the ``perturbations`` of ``summary.json`` (pushes with their
        impulse in [N s])."""
        out = self._fields()
        out["pushes"] = [{**asdict(p), "impulse_Ns": list(p.impulse)} for p in self.pushes]
        out["com_offset"] = list(self.com_offset)
        return out

    # -- applying them ------------------------------------------------------------------

    def slope_rotation(self) -> Rotation:
        """:math:`R_y(\\theta)`: from the level (gravity-aligned) frame to the floor frame."""
        from scipy.spatial.transform import Rotation  # not at import: the CLI parses fast

        return Rotation.from_euler("y", math.radians(self.slope_deg))

    def gravity(self, gravity: NDArray[np.float64]) -> NDArray[np.float64]:
        """The floor-frame gravity on a slope, :math:`R_y(\\theta)\\,g` [m/s²], from the
        model's level ``gravity``."""
        return np.asarray(self.slope_rotation().apply(np.asarray(gravity, dtype=float)))

    def drive(self, drive: DriveConfig) -> DriveConfig:
        """``drive`` with :math:`k_p, k_v` times ``drive_scale``."""
        if self.drive_scale == 1.0:
            return drive
        return drive.model_copy(
            update={"kp": drive.kp * self.drive_scale, "kv": drive.kv * self.drive_scale}
        )

    def apply_to_model(self, model: Any, base_body: int, robot_bodies: NDArray[np.int64]) -> None:
        """Turn gravity, scale the masses and move the base CoM of a compiled scene in
        place, then recompute MuJoCo's constants (:func:`mujoco.mj_setConst`).

        Args:
            model: the compiled :class:`mujoco.MjModel` of the scene.
            base_body: id of the base body (its CoM moves by ``com_offset``).
            robot_bodies: ids of the robot's bodies (their masses scale).
        """
        import mujoco

        if not self.changes_model:
            return
        model.opt.gravity[:] = self.gravity(model.opt.gravity)
        model.body_mass[robot_bodies] *= self.mass_scale
        model.body_inertia[robot_bodies] *= self.mass_scale
        model.body_ipos[base_body, :2] += np.asarray(self.com_offset)
        mujoco.mj_setConst(model, mujoco.MjData(model))


def base_wrench(
    pushes: tuple[Push, ...] | list[Push], t: NDArray[np.float64], dt: float
) -> NDArray[np.float64]:
    """The wrench on the base body at each simulation step, shape (len(t), 6), world
    frame [N, N m] (force then torque, :data:`WRENCH_SIZE`).

    Step ``k`` (starting at time ``t[k]``, lasting ``dt`` [s]) carries the force of every
    push with :math:`t_p \\le t_k < t_p + \\Delta t_p` (to a millionth of a step), so a push
    whose window spans :math:`n` whole steps delivers exactly :math:`f\\, n\\, dt`.
    """
    wrench = np.zeros((t.shape[0], WRENCH_SIZE))
    eps = 1e-6 * dt
    for push in pushes:
        on = (t >= push.t - eps) & (t < push.t + push.duration - eps)
        wrench[on, 0] += push.fx
        wrench[on, 1] += push.fy
    return wrench


def push_force(pushes: tuple[Push, ...], t: float, dt: float) -> tuple[float, float]:
    """The horizontal force (x, y) [N] on the base during the step that starts at walk
    time ``t`` [s] and lasts ``dt`` [s]: the rule of :func:`base_wrench`, one step at a
    time, for a loop that cannot tabulate its steps ahead (the robot played over UDP)."""
    eps = 1e-6 * dt
    fx = fy = 0.0
    for push in pushes:
        if push.t - eps <= t < push.t + push.duration - eps:
            fx += push.fx
            fy += push.fy
    return fx, fy


def parse_field(name: str, text: str) -> Any:
    """The value of the :class:`Perturbations` field ``name`` from text (``com_offset``:
    ``X,Y``), validated as the field is.

    Raises:
        ConfigError: not a number, or out of the field's range (source ``<library call>``).
    """
    value: Any = (
        parse_pair(text, LIBRARY, name) if name == "com_offset" else _finite(LIBRARY, name, text)
    )
    Perturbations(**{name: value})
    return value


def parse_pair(text: str, source: str, name: str) -> tuple[float, float]:
    """``X,Y`` (two finite numbers) as a pair.

    Raises:
        ConfigError: not two comma-separated finite numbers.
    """
    parts = [p for p in re.split(r"\s*,\s*", text.strip()) if p]
    if len(parts) != 2:
        raise ConfigError(source, name, text, "two numbers X,Y in m, e.g. 0.02,-0.01")
    x, y = (_finite(source, name, p, "two finite numbers X,Y in m") for p in parts)
    return x, y


__all__ = [
    "MAX_SLOPE_DEG",
    "PUSH_KEYS",
    "WRENCH_SIZE",
    "Perturbations",
    "Push",
    "base_wrench",
    "parse_field",
    "parse_pair",
]
