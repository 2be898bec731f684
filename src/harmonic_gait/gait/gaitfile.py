"""Gait files (TOML): the few dozen parameters of a walk (docs/method.md §3, 4).

A gait file has three parts:

``[gait]``
    high-level parameters (step length, speed, foot spacing, lift height, CoM shift,
    CoM height, body tilt, K_H, turn per step, steps, ...), from which the motion
    modules are built (:mod:`harmonic_gait.gait.walk`).
``[timing]``
    the window ``{t_b, T}`` of every generated element, in seconds for a module of
    ``timing.module_duration``. Changing ``speed`` at a fixed ``step_length`` changes
    the module duration ``T_m = step_length / speed`` and scales every window with it.
``[[element]]``
    extra elements layered on any component (the paper's layering of corrective
    motions), with the same timing scale.

Parsing is :mod:`tomllib`; validation is pydantic. Every validation failure becomes one
:class:`~harmonic_gait.exceptions.ConfigError` line naming the file, the field, the value
and what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.pose import COMPONENTS
from harmonic_gait.io import read_toml, write_text_atomic

if TYPE_CHECKING:
    from pydantic_core import ErrorDetails

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, validate_assignment=True)

Component = Literal[COMPONENTS]  # type: ignore[valid-type]
"""A pose component name (docs/method.md §2)."""


class GaitParams(BaseModel):
    """The ``[gait]`` table: high-level gait parameters (docs/method.md §3, 4, 5).

    Attributes:
        name: label of the gait.
        step_length: distance between successive footholds along the walk L in [m].
        speed: mean walking speed in [m/s]; the module lasts ``step_length / speed``.
        foot_spacing: lateral distance between the sole centres in [m].
        lift_height: swing-foot lift in [m].
        com_shift: CoM lateral shift per steady step in [m] (from over one foot to over
            the other); the start and stop modules shift by half of it.
        com_height: whole-robot CoM height ``com_z`` in [m] (a gait constant).
        com_lead: how far ahead of the support sole centre, along the walk, the CoM
            stands in single support, in [m] (0: over it, the paper's gait; the linear
            inverted pendulum leads by a few cm, docs/method.md §9).
        body_tilt: extra frontal-plane body tilt in [rad]; positive leans the top of the
            body toward the support foot (the paper's sign, docs/method.md §11).
        k_h: under-rotation coefficient K_H of docs/method.md §5, in [0, 1].
        turn_per_step: heading change per steady step in [rad], positive to the left.
        turns: optional heading change of every steady step in [rad] (a path of
            headings); overrides ``turn_per_step`` and must have ``steps`` entries.
        heading: initial walking direction (yaw) in [rad]; any finite angle, wrapped into
            [-pi, pi] (so a value rounded to the file's 1e-6 just past pi reads back).
        steps: number of steady modules between the start and the stop module.
        first_swing: the side that swings in the start module.
        rate: frame rate in [Hz].
        foot_length: sole length in [m], used to check that the feet never collide.
        foot_width: sole width in [m], used likewise.
        robot: name of the robot the gait was designed for (its robot file's ``name``;
            default: the laboratory biped). Used on another robot, a gait designed for
            the laboratory biped is scaled to it (docs/method.md §14); on its own robot
            a gait is used as written.
        feedforward: the drive command the gait was tuned for: ``true``, the compliance
            feedforward (docs/method.md §7.10), which a simulation then uses unless told
            otherwise; unset (or ``false``), the planned joint angles, as the paper.
    """

    model_config = _STRICT

    name: str = "custom"
    step_length: float = Field(gt=0.0, le=3.0)
    speed: float = Field(gt=0.0, le=5.0)
    foot_spacing: float = Field(gt=0.0, le=2.0)
    lift_height: float = Field(ge=0.0, le=1.0)
    com_shift: float = Field(ge=0.0, le=2.0)
    com_height: float = Field(gt=0.0, le=5.0)
    com_lead: float = Field(default=0.0, ge=-0.5, le=0.5)
    body_tilt: float = Field(default=0.0, ge=-1.0, le=1.0)
    k_h: float = Field(default=1.0, ge=0.0, le=1.0)
    turn_per_step: float = Field(default=0.0, ge=-1.0, le=1.0)
    turns: list[float] | None = None
    heading: float = Field(default=0.0, ge=-math.pi, le=math.pi)
    steps: int = Field(default=10, ge=0, le=100_000)
    first_swing: Literal["left", "right"] = "left"
    rate: float = Field(default=100.0, gt=0.0, le=100_000.0)
    foot_length: float = Field(default=0.32, gt=0.0, le=1.0)
    foot_width: float = Field(default=0.18, gt=0.0, le=1.0)
    robot: str = Field(default="lab_biped", min_length=1)
    feedforward: bool | None = None

    @field_validator("heading", mode="before")
    @classmethod
    def _wrap_heading(cls, value: Any) -> Any:
        """An angle: wrapped into [-pi, pi] before the range check (a number only)."""
        if isinstance(value, int | float) and not isinstance(value, bool):
            return math.remainder(float(value), 2.0 * math.pi)
        return value

    @field_validator("turns")
    @classmethod
    def _turns_in_range(cls, v: list[float] | None) -> list[float] | None:
        if v is not None:
            for i, x in enumerate(v):
                if not (math.isfinite(x) and -1.0 <= x <= 1.0):
                    raise ValueError(f"turns[{i}] = {x!r}: each turn must be in [-1, 1] rad")
        return v

    @property
    def module_duration(self) -> float:
        """``T_m = step_length / speed`` in [s] (docs/method.md §4)."""
        return self.step_length / self.speed


class Window(BaseModel):
    """Timing window of a generated element: start ``t_b`` >= 0 and duration ``T`` > 0 in [s]."""

    model_config = _STRICT

    t_b: float = Field(ge=0.0, le=1000.0)
    T: float = Field(gt=0.0, le=1000.0)


class Timing(BaseModel):
    """The ``[timing]`` table: windows of the generated elements (docs/method.md §4, Table 2).

    Times are in [s] for a module of ``module_duration``; the walk scales them by
    ``T_m / module_duration``.
    """

    model_config = _STRICT

    module_duration: float = Field(default=5.0, gt=0.0, le=1000.0)
    com_forward: Window = Window(t_b=0.0, T=2.48)
    com_sideways: Window = Window(t_b=0.5, T=2.0)
    lift: Window = Window(t_b=2.25, T=0.5)
    transfer: Window = Window(t_b=2.5, T=1.5)
    lower_fast: Window = Window(t_b=3.25, T=0.75)
    lower_slow: Window = Window(t_b=4.0, T=0.5)
    lower_fast_fraction: float = Field(default=0.8, ge=0.0, le=1.0)
    tilt: Window = Window(t_b=2.25, T=0.5)
    tilt_return: Window = Window(t_b=3.25, T=1.25)
    turn: Window = Window(t_b=2.5, T=1.5)
    com_return: Window = Window(t_b=4.5, T=2.0)


WINDOW_NAMES: tuple[str, ...] = tuple(
    name for name, f in Timing.model_fields.items() if f.annotation is Window
)
"""Names of the generated elements' windows (``timing.<name>.t_b`` / ``.T``)."""


class ExtraElement(BaseModel):
    """An ``[[element]]`` entry: an extra element layered on the generated ones.

    Attributes:
        name: label (figures, optimisation parameter paths).
        component: the pose component it changes.
        t_b: start in [s] after the start of its module (scaled like ``[timing]``).
        T: duration in [s] (scaled likewise), > 0.
        H: change of the component in [m] or [rad] for a left-swing module.
        kind: ``"harmonic"``, ``"linear"`` or ``"bump"``: out and back, a harmonic
            element of ``H`` over the window's first half and one of ``-H`` over its
            second, ``H sin²(π τ / T)``, which leaves no change behind
            (docs/method.md §3.8).
        modules: the modules it is added to: ``"all"``, ``"start"``, ``"steady"``,
            ``"stop"``, a list of those kinds (``["steady", "stop"]``) or a list of
            module indices (0 = start module).
        mirror: flip the sign of ``H`` in right-swing modules for lateral components.
    """

    model_config = _STRICT

    name: str = ""
    component: Component
    t_b: float = Field(ge=0.0, le=1000.0)
    T: float = Field(gt=0.0, le=1000.0)
    H: float = Field(ge=-10.0, le=10.0)
    kind: Literal["harmonic", "linear", "bump"] = "harmonic"
    modules: (
        Literal["all", "start", "steady", "stop"]
        | list[Literal["start", "steady", "stop"]]
        | list[int]
    ) = "steady"
    mirror: bool = True


FILE_DECIMALS: int = 6
"""Decimals kept for every float in a written gait file (1e-6 s, m, rad)."""

FILE_HEADER: str = (
    "# harmonic-gait gait file (docs/method.md §3, §4): times [s], lengths [m], angles "
    f"[rad], rounded to 1e-{FILE_DECIMALS}.\n"
)
"""First line of every gait file :meth:`Gait.to_toml` writes."""


def _rounded(value: Any) -> Any:
    """``value`` with every float rounded to :data:`FILE_DECIMALS` decimals (dicts and
    lists walked; ``-0.0`` and anything that rounds to zero become ``0.0``).

    A window ``{t_b, T}`` is rounded by its ends: ``t_b`` and ``t_b + T`` each go to the
    grid, so that a window ending with its module still does after rounding.
    """
    if isinstance(value, dict):
        out = {key: _rounded(v) for key, v in value.items()}
        t_b, T = value.get("t_b"), value.get("T")
        if isinstance(t_b, float) and isinstance(T, float):
            end = _rounded(t_b + T)
            out["T"] = max(_rounded(end - out["t_b"]), 10.0**-FILE_DECIMALS)
        return out
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    if isinstance(value, float):
        return round(value, FILE_DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
    return value


class Gait(BaseModel):
    """A whole gait file: ``[gait]``, ``[timing]`` and ``[[element]]`` (see module docstring).

    ``source`` names the file it came from, for error messages.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    gait: GaitParams
    timing: Timing = Timing()
    element: list[ExtraElement] = []
    source: str = Field(default="<gait>", exclude=True)

    # -- construction ------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<gait>") -> Gait:
        """Validate a parsed gait document; errors name ``source``."""
        try:
            return cls.model_validate({**data, "source": source})
        except ValidationError as exc:
            raise _config_error(exc, source, cls) from None

    def to_dict(self) -> dict[str, Any]:
        """The gait as a plain TOML-ready document (``None`` entries dropped)."""
        return self.model_dump(exclude_none=True, exclude={"source"})

    def to_toml(self) -> str:
        """The gait as TOML text for people: the one writer of gait files (``fit``,
        ``optimize``'s ``best_gait.toml``, :meth:`save`).

        Every float -- times in [s], lengths in [m], angles in [rad], speed, rate -- is
        rounded to :data:`FILE_DECIMALS` decimals (1e-6 in SI units, far below what a
        walk can feel) and written in its shortest form, so that a file never shows float
        noise (``3.4999999999999996``) or a denormal (``1.5e-323``); ``-0.0`` is written
        ``0.0``. Reading the file back gives the gait to within that rounding.
        """
        return FILE_HEADER + tomli_w.dumps(_rounded(self.to_dict()))

    def as_written(self) -> Gait:
        """The gait as :meth:`save` writes it and :func:`load_gait` reads it back: every
        float on the 1e-6 grid of :meth:`to_toml`. Evaluate this one when the file must
        reproduce the evaluation exactly (an optimiser's best trial)."""
        return Gait.from_dict(tomllib.loads(self.to_toml()), source=self.source)

    def save(self, path: str | Path) -> Path:
        """Write the gait file (see :meth:`to_toml`) whole or not at all."""
        return write_text_atomic(path, self.to_toml())

    def with_overrides(self, overrides: dict[str, Any], source: str = "--set") -> Gait:
        """A copy with dotted-path overrides applied and validated.

        A bare key (``speed``) means ``gait.speed``; ``timing.lift.t_b`` and
        ``element.0.H`` address the other tables.
        """
        data = self.to_dict()
        for key, value in overrides.items():
            set_path(data, key, value, source=source)
        gait = Gait.from_dict(data, source=f"{self.source} ({source})" if overrides else source)
        return gait.model_copy(update={"source": self.source})

    @property
    def params(self) -> GaitParams:
        """Shorthand for ``self.gait``."""
        return self.gait

    @property
    def time_scale(self) -> float:
        """Factor applied to every window: ``T_m / timing.module_duration``."""
        return self.gait.module_duration / self.timing.module_duration


def set_path(data: dict[str, Any], key: str, value: Any, *, source: str = "--set") -> None:
    """Set ``data[a][b]...`` from a dotted ``key``; a bare key goes to ``[gait]``."""
    parts = key.split(".")
    if len(parts) == 1:
        parts = ["gait", *parts]
    if parts[0] not in ("gait", "timing", "element"):
        raise ConfigError(source, key, value, "key must be in [gait], [timing] or [element]")
    node: Any = data
    for depth, part in enumerate(parts):
        if not isinstance(node, dict | list):
            inside = ".".join(parts[:depth])
            raise ConfigError(source, key, value, f"{inside} is a value, not a table")
        if depth == len(parts) - 1:
            break
        if isinstance(node, list):
            try:
                node = node[int(part)]
            except (ValueError, IndexError):
                raise ConfigError(
                    source, key, value, f"no element {part!r}; there are {len(node)}"
                ) from None
        else:
            node = node.setdefault(part, {})
    if isinstance(node, list):
        raise ConfigError(source, key, value, "address an element's field, e.g. element.0.H")
    node[parts[-1]] = value


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``KEY=VALUE`` from the command line; VALUE is read as a TOML value."""
    if "=" not in text:
        raise ConfigError("--set", text, text, "expected KEY=VALUE, e.g. --set speed=0.1")
    key, raw = (s.strip() for s in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def load_gait(path: str | Path, overrides: dict[str, Any] | None = None) -> Gait:
    """Read and validate a gait file.

    Raises:
        ConfigError: the file is missing, is not TOML, or a field is invalid.
    """
    path = Path(path)
    gait = Gait.from_dict(read_toml(path, what="gait file"), source=str(path))
    return gait.with_overrides(overrides) if overrides else gait


def _shipped_folder() -> Traversable:
    """The shipped presets folder, ``harmonic_gait/presets``."""
    return resources.files("harmonic_gait") / "presets"


def shipped_file(filename: str) -> Traversable:
    """A file of the shipped presets folder, ``harmonic_gait/presets/<filename>``."""
    return _shipped_folder() / filename


def shipped_names(suffix: str) -> list[str]:
    """The names ``<name>`` of the shipped files ``presets/<name><suffix>``, sorted."""
    files = _shipped_folder().iterdir()
    return sorted(p.name[: -len(suffix)] for p in files if p.name.endswith(suffix))


def preset_names() -> list[str]:
    """Names of the shipped presets (``paper``, ...)."""
    return [n for n in shipped_names(".toml") if not n.endswith("-study")]


def preset_text(name: str) -> str:
    """The shipped preset file's text (with its comments)."""
    if name not in preset_names():
        raise ConfigError(
            "--preset", "preset", name, f"unknown preset; available: {', '.join(preset_names())}"
        )
    return shipped_file(f"{name}.toml").read_text("utf-8")


def load_preset(name: str = "paper", overrides: dict[str, Any] | None = None) -> Gait:
    """A shipped preset, validated, with optional overrides (see :meth:`Gait.with_overrides`)."""
    gait = Gait.from_dict(tomllib.loads(preset_text(name)), source=f"preset {name}")
    return gait.with_overrides(overrides) if overrides else gait


def _config_error(exc: ValidationError, source: str, model: type[BaseModel]) -> ConfigError:
    """First pydantic error -> one-line ConfigError naming file, field, value, allowed."""
    err = exc.errors(include_url=False)[0]
    loc = [str(p) for p in err["loc"]]
    allowed = None
    if err["type"] == "literal_error" and loc and loc[-1] == "component":
        allowed = f"unknown component; valid: {', '.join(COMPONENTS)}"
    return pydantic_config_error(err, source, lambda at: _valid_keys(model, at), allowed)


def pydantic_config_error(
    err: ErrorDetails,
    source: str,
    valid_keys: Callable[[list[str]], list[str]],
    allowed: str | None = None,
) -> ConfigError:
    """One pydantic error -> one-line ConfigError naming file, field, value, allowed.

    Shared by the gait and the study files.

    Args:
        err: one entry of ``ValidationError.errors(include_url=False)``.
        source: file name the document came from.
        valid_keys: field names allowed at a location (the parent of an unknown key).
        allowed: what is allowed, when the caller already knows (overrides the message
            derived from the error type).

    Returns:
        The error; tables and lists are shown as ``{...}`` / ``[...]``.
    """
    loc = [str(p) for p in err["loc"]]
    field = ".".join(loc) or "<root>"
    value = err.get("input")
    if allowed is None:
        if err["type"] == "extra_forbidden":
            allowed = f"unknown key; valid keys here: {', '.join(valid_keys(loc[:-1]))}"
        elif err["type"] == "missing":
            value = None
            allowed = "required key is missing"
        else:
            allowed = err["msg"]
            if allowed.startswith("Value error, "):
                allowed = allowed[len("Value error, ") :]
    if isinstance(value, dict | list):
        value = "{...}" if isinstance(value, dict) else "[...]"
    return ConfigError(source, field, value, allowed)


def _valid_keys(model: type[BaseModel], loc: list[str]) -> list[str]:
    """Field names of the sub-model at ``loc`` (for 'unknown key' messages)."""
    current: Any = model
    for part in loc:
        if part.isdigit():
            continue
        fields = getattr(current, "model_fields", {})
        if part not in fields:
            break
        ann = fields[part].annotation
        args = getattr(ann, "__args__", ())
        current = next((a for a in (ann, *args) if hasattr(a, "model_fields")), None)
        if current is None:
            return []
    names = list(getattr(current, "model_fields", {}).keys())
    return [n for n in names if n != "source"]
