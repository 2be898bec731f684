"""Argument checks of the simplified-model functions: pydantic, like the gait files.

The arguments of each public function of :mod:`.lipm` and :mod:`.fit` are described by a
small pydantic model (a subclass of :class:`Arguments`) built of the field types below;
:func:`validated` checks them and turns the first failure into the package's one-line
:class:`~harmonic_gait.exceptions.ConfigError` through the gait file's own converter,
:func:`~harmonic_gait.gait.gaitfile.pydantic_config_error`::

    <library call>: lipm.speed = -0.1: expected a finite number greater than 0 [m/s]

The unit of a number is the ``description`` of its field type. Checks that relate two
arguments (an inset against the foot spacing, an end time against a start time) are
written where the arguments are used.

The fit's module names (:func:`fit_modules`) are checked here too, so that ``hgait fit``
checks ``--modules`` without importing the fit and its solver.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any, ClassVar, Final, Literal, TypeVar

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
)

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import pydantic_config_error
from harmonic_gait.gait.pose import LEFT, RIGHT

SOURCE: Final[str] = "<library call>"
"""The ``source`` of every argument error (the value came from a function call)."""


def _not_a_boolean(value: Any) -> Any:
    """Reject ``True`` / ``False`` where a number is expected."""
    if isinstance(value, bool):
        raise ValueError("expected a number, not a boolean")
    return value


def _whole_number(value: Any) -> Any:
    """An integer (Python or numpy), not a float or a boolean."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError("expected an integer")
    return int(value)


def _not_a_boolean_side(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError("expected 1 / 'left' or -1 / 'right', not a boolean")
    return value


def _side_number(value: Any) -> int:
    return LEFT if value in (LEFT, "left") else RIGHT


NUMBER: Final = BeforeValidator(_not_a_boolean)
"""A number, not a boolean (pydantic's lax mode would read ``True`` as 1)."""
WHOLE_NUMBER: Final = BeforeValidator(_whole_number)
"""An integer, Python or numpy; not a float with no fraction, not a boolean."""

Time = Annotated[float, NUMBER, Field(description="s", allow_inf_nan=False)]
Duration = Annotated[float, NUMBER, Field(gt=0.0, description="s", allow_inf_nan=False)]
Length = Annotated[float, NUMBER, Field(gt=0.0, description="m", allow_inf_nan=False)]
Height = Annotated[float, NUMBER, Field(ge=0.0, description="m", allow_inf_nan=False)]
Speed = Annotated[float, NUMBER, Field(gt=0.0, description="m/s", allow_inf_nan=False)]
Acceleration = Annotated[float, NUMBER, Field(gt=0.0, description="m/s^2", allow_inf_nan=False)]
ModuleShare = Annotated[
    float,
    NUMBER,
    Field(gt=0.0, lt=1.0, description="share of the module duration", allow_inf_nan=False),
]
Side = Annotated[
    Literal[1, -1, "left", "right"],
    BeforeValidator(_not_a_boolean_side),
    AfterValidator(_side_number),
]
"""A swing side: ``LEFT`` (+1) / ``"left"`` or ``RIGHT`` (-1) / ``"right"``; validated to +-1."""
Count = Annotated[int, WHOLE_NUMBER, Field(ge=0)]


class Arguments(BaseModel):
    """Base of the argument models: no unknown names; ``prefix`` starts the field names."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    prefix: ClassVar[str] = "lipm"


_A = TypeVar("_A", bound=Arguments)


def _allowed(message: str, unit: str | None, noun: str = "a finite number") -> str:
    """A pydantic message as the package's ``expected <noun> ... [unit]`` phrase."""
    for lead in ("Value error, ", "Input should be "):
        message = message.removeprefix(lead)
    if message.startswith(("greater", "less")):
        message = f"{noun} {message}"
    message = message if message.startswith("expected") else f"expected {message}"
    return f"{message} [{unit}]" if unit else message


def validated(model: type[_A], **arguments: Any) -> _A:
    """``model(**arguments)``, or its first error as one :class:`ConfigError` line.

    Raises:
        ConfigError: ``<library call>: <prefix>.<name> = <value>: expected ... [unit]``.
    """
    try:
        return model(**arguments)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        info = model.model_fields[str(err["loc"][0])]
        noun = "an integer" if info.annotation is int else "a finite number"
        err["loc"] = (*model.prefix.split("."), *err["loc"])
        allowed = _allowed(err["msg"], info.description, noun)
        raise pydantic_config_error(
            err, SOURCE, lambda _loc: list(model.model_fields), allowed
        ) from None


_POSITIVE: Final[TypeAdapter[float]] = TypeAdapter(
    Annotated[float, NUMBER, Field(gt=0.0, allow_inf_nan=False)]
)


def positive(field_name: str, value: Any, unit: str) -> float:
    """One number > 0 checked on its own, e.g. a sampling step ``lipm.dt`` in [s].

    Raises:
        ConfigError: ``<library call>: <field_name> = <value>: expected ... [unit]``.
    """
    try:
        return float(_POSITIVE.validate_python(value))
    except ValidationError as exc:
        allowed = _allowed(exc.errors(include_url=False)[0]["msg"], unit)
        raise ConfigError(SOURCE, field_name, value, allowed) from None


FIT_MODULES: Final[tuple[str, ...]] = ("start", "steady", "stop")
"""The modules the fit can cover (docs/method.md §9.5); ``steady`` is always fitted."""

FitModule = Literal["start", "steady", "stop"]


def fit_modules(modules: Sequence[str]) -> tuple[FitModule, ...]:
    """The modules of a fit in walk order (docs/method.md §9.5).

    Args:
        modules: names from :data:`FIT_MODULES`; ``"steady"`` must be one of them (the
            start and stop fits keep the steady fit's windows).

    Raises:
        ConfigError: on an unknown name, or without ``"steady"``.
    """
    names = [modules] if isinstance(modules, str) else list(modules)
    unknown = [m for m in names if m not in FIT_MODULES]
    if unknown or "steady" not in names:
        raise ConfigError(
            SOURCE,
            "fit.modules",
            ",".join(map(str, names)),
            f"expected a comma-separated subset of {', '.join(FIT_MODULES)} that includes steady",
        )
    return tuple(m for m in FIT_MODULES if m in names)  # type: ignore[misc]


__all__ = [
    "FIT_MODULES",
    "NUMBER",
    "SOURCE",
    "WHOLE_NUMBER",
    "Acceleration",
    "Arguments",
    "Count",
    "Duration",
    "FitModule",
    "Height",
    "Length",
    "ModuleShare",
    "Side",
    "Speed",
    "Time",
    "fit_modules",
    "positive",
    "validated",
]
