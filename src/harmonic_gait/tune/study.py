"""Study files (TOML): what an optimisation of a gait varies, keeps and minimises (docs/method.md §8).

A study file names the starting gait, the robot, the parameters that vary (any numeric
dotted path into the gait document, with bounds), the ones that must stay fixed, the
criterion, how many steps each evaluation simulates, the budget and the sampler::

    [study]
    name = "paper-foot-moments"      # the study's name in the Optuna storage
    gait = "paper"                   # a preset name, or a gait file relative to this file
    robot = "my_robot.toml"          # optional robot file, relative to this file
    steps = 4                        # steady steps simulated per trial
    trials = 200                     # budget: finished trials (complete or infeasible)
    sampler = "cmaes"                # cmaes | tpe | random | qmc | gp
    seed = 1
    fixed = ["gait.speed", "gait.step_length"]

    [criterion]
    measure = "peak"                 # peak | rms  of sqrt(M_x^2 + M_y^2)
    window = "single_support"        # single_support | steady | whole_walk
    weights = { drive_torque_peak = 0.1 }   # optional extra terms [N·m per unit]

    [vary]
    "timing.lift.t_b" = [2.0, 2.5]                       # [low, high]
    "gait.k_h" = { low = 0.3, high = 1.0 }               # or a table
    "timing.tilt.T" = { low = 0.2, high = 1.5, log = true }
    "element.0.H" = [-0.05, 0.05]                        # a corrective element below

    [[element]]        # optional: corrective elements layered on the starting gait
    name = "com_x_single_support"                        # (gait-file [[element]] syntax)
    component = "com_x"
    t_b = 2.5
    T = 1.0
    H = 0.0            # zero: the starting gait walks exactly as before

Extra ``[[element]]`` entries are appended to the starting gait's own elements (so their
paths are ``element.<n + k>`` with ``n`` the gait's own count). With ``H = 0`` they leave
the starting walk unchanged; the optimiser may then shape them. Elements on ``com_x`` and
``com_y`` are corrected by the next module (it moves the CoM to its target from wherever
it is); elements on other components hold their change, so pair them.

Parsing is :mod:`tomllib`, validation pydantic v2. Every error is one
:class:`~harmonic_gait.exceptions.ConfigError` line naming the file, the field, the value
and what is allowed (unknown parameter paths list the valid ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from harmonic_gait.exceptions import ConfigError, GaitError
from harmonic_gait.gait.gaitfile import (
    Gait,
    load_gait,
    load_preset,
    preset_names,
    pydantic_config_error,
    shipped_file,
    shipped_names,
)
from harmonic_gait.io import read_toml

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)

SamplerName = Literal["cmaes", "tpe", "random", "qmc", "gp"]
Measure = Literal["peak", "rms"]
Window = Literal["single_support", "steady", "whole_walk"]

WEIGHT_TERMS: dict[str, str] = {
    "drive_torque_peak": "largest absolute drive torque over the walk [N·m]",
    "drive_torque_rms": "RMS drive torque over the walk [N·m]",
    "other_window": "the same measure over the other window (steady <-> single support; "
    "whole walk -> its single support) [N·m]",
    "other_measure": "the other measure (peak <-> rms) over the same window [N·m]",
}
"""Extra criterion terms a study may weight, with what they measure."""

BUILTIN_OBJECTIVES: tuple[str, ...] = ("simulation", "zmp")
"""``simulation``: the detailed model (docs/method.md §7); ``zmp``: the cart-table estimate."""

_NOT_VARIABLE: frozenset[str] = frozenset({"gait.steps", "gait.rate", "timing.module_duration"})
"""Numeric keys that are not gait shape: the study sets steps; rate and the timing base scale."""


class _Study(BaseModel):
    model_config = _STRICT

    name: str = Field(min_length=1, max_length=200)
    gait: str = Field(min_length=1)
    robot: str | None = None
    steps: int = Field(default=4, ge=0, le=1000)
    trials: int = Field(default=100, ge=1, le=1_000_000)
    sampler: SamplerName = "cmaes"
    seed: int = Field(default=0, ge=0, le=2**31 - 1)
    sigma0: float | None = Field(default=None, gt=0.0, le=1.0)
    objective: str = "simulation"
    fixed: list[str] = []
    heartbeat: int = Field(default=10, ge=1, le=3600)
    stabiliser: bool = False
    feedforward: bool | None = None

    @field_validator("objective")
    @classmethod
    def _objective_form(cls, v: str) -> str:
        if v not in BUILTIN_OBJECTIVES and ":" not in v:
            raise ValueError(
                f"one of {', '.join(BUILTIN_OBJECTIVES)} or 'package.module:function'"
            )
        return v


class _Criterion(BaseModel):
    model_config = _STRICT

    measure: Measure = "peak"
    window: Window = "single_support"
    weights: dict[str, float] = {}

    @field_validator("weights")
    @classmethod
    def _known_terms(cls, v: dict[str, float]) -> dict[str, float]:
        for name, w in v.items():
            if name not in WEIGHT_TERMS:
                raise ValueError(f"unknown term {name!r}; valid: {', '.join(WEIGHT_TERMS)}")
            if not (math.isfinite(w) and w >= 0.0):
                raise ValueError(f"weight of {name} = {w!r}: must be a finite number >= 0")
        return v


class _Bounds(BaseModel):
    model_config = _STRICT

    low: float
    high: float
    log: bool = False
    step: float | None = Field(default=None, gt=0.0)


class _StudyFile(BaseModel):
    model_config = _STRICT

    study: _Study
    criterion: _Criterion = _Criterion()
    vary: dict[str, _Bounds | tuple[float, float]]
    element: list[dict[str, Any]] = []


@dataclass(frozen=True)
class ParameterSpec:
    """One varied parameter.

    Attributes:
        path: dotted path into the gait document (``timing.lift.t_b``, ``gait.k_h``).
        low: lower bound, in the parameter's unit ([s], [m], [rad] or 1).
        high: upper bound, same unit, ``> low``.
        log: sample on a log scale (``low > 0``).
        step: optional discretisation step, same unit.
        start: value in the starting gait.
    """

    path: str
    low: float
    high: float
    log: bool
    step: float | None
    start: float

    def normalised(self, value: float) -> float:
        """``value`` mapped to [0, 1] on the parameter's scale (log or linear)."""
        if self.log:
            return (math.log(value) - math.log(self.low)) / (
                math.log(self.high) - math.log(self.low)
            )
        return (value - self.low) / (self.high - self.low)


@dataclass(frozen=True)
class Criterion:
    """What a trial minimises (docs/method.md §8).

    ``value = measure(|M_h|, window) + sum_k weights[k] * term_k`` with
    ``|M_h| = sqrt(M_x^2 + M_y^2)`` the horizontal moment of each foot in contact [N·m].

    Attributes:
        measure: ``"peak"`` (L-infinity) or ``"rms"``.
        window: ``"single_support"`` (of the steady modules), ``"steady"`` (the steady
            modules) or ``"whole_walk"`` (first planned lift-off to last planned
            touch-down: start, steady and stop modules, single and double support;
            its ZMP margin decides feasibility, docs/method.md §8.6).
        weights: extra terms of :data:`WEIGHT_TERMS` with their weights.
    """

    measure: Measure = "peak"
    window: Window = "single_support"
    weights: dict[str, float] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """Short text, e.g. ``peak single-support |M_h| [N·m]``."""
        extra = " + weighted terms" if any(self.weights.values()) else ""
        return f"{self.measure} {self.window.replace('_', '-')} |M_h| [N·m]{extra}"


@dataclass(frozen=True)
class StudySpec:
    """A validated study file (see the module docstring).

    Attributes:
        name: study name in the storage.
        source: the study file (or ``"preset paper"``), for messages.
        base_dir: folder relative paths are resolved against.
        gait_ref: the ``gait`` entry as written (preset name or path).
        start: the starting gait.
        robot: robot file, or ``None`` for the shipped laboratory biped.
        steps: steady steps simulated per trial.
        trials: budget of finished trials.
        sampler: Optuna sampler name.
        seed: sampler seed.
        sigma0: initial CMA-ES step as a fraction of each range (``None``: Optuna's 1/6).
        objective: ``simulation``, ``zmp`` or ``package.module:function``.
        fixed: dotted paths that must keep their starting values.
        criterion: what is minimised.
        parameters: the varied parameters, in file order.
        heartbeat: trial heartbeat interval in [s] (stale running trials fail after 3x).
        gait_steps: ``gait.steps`` of the starting gait as written (``start`` walks
            ``steps``); the best gait file gets it back.
        stabiliser: simulate every trial with the robot file's ``[stabiliser]`` in the
            loop (docs/method.md §16); ``False``: open loop, the paper's method.
        feedforward: command the drives of every trial with the compliance feedforward
            (docs/method.md §7.10); ``False``: the planned joint angles, as the paper.
            Unset in the file, the starting gait's ``gait.feedforward``; set, the starting
            gait (and so every trial's and the best gait file) carries it.
    """

    name: str
    source: str
    base_dir: Path
    gait_ref: str
    start: Gait
    robot: Path | None
    steps: int
    trials: int
    sampler: SamplerName
    seed: int
    sigma0: float | None
    objective: str
    fixed: tuple[str, ...]
    criterion: Criterion
    parameters: tuple[ParameterSpec, ...]
    heartbeat: int = 10
    gait_steps: int | None = None
    stabiliser: bool = False
    feedforward: bool = False

    @property
    def x0(self) -> dict[str, float]:
        """Starting values of the varied parameters (Optuna parameter names = paths)."""
        return {p.path: p.start for p in self.parameters}

    def gait_of(self, params: dict[str, Any], *, name: str | None = None) -> Gait:
        """The starting gait with ``params`` (path -> value) applied and validated.

        Raises:
            ConfigError: a value the gait model refuses.
        """
        gait = self.start.with_overrides(dict(params), source=f"study {self.name}")
        if name is not None:
            gait = gait.with_overrides({"gait.name": name})
        # evaluated exactly as best_gait.toml will read back (rounded to the file's precision)
        return gait.as_written()


# ---------------------------------------------------------------------------------------
# paths into the gait document
# ---------------------------------------------------------------------------------------


def canonical_path(key: str) -> str:
    """A bare key (``k_h``) means ``gait.k_h``, as in :func:`~harmonic_gait.gait.gaitfile.set_path`."""
    return key if "." in key else f"gait.{key}"


def numeric_paths(gait: Gait) -> dict[str, float]:
    """Every numeric leaf of the gait document, by dotted path (what a study may vary).

    Integer-valued fields (``gait.steps``), booleans, names and lists other than
    ``element`` are not parameters; nor are ``gait.rate`` and ``timing.module_duration``.
    """
    out: dict[str, float] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{prefix}.{k}" if prefix else str(k))
        elif isinstance(node, list) and prefix == "element":
            for i, v in enumerate(node):
                walk(v, f"{prefix}.{i}")
        elif isinstance(node, float) and prefix not in _NOT_VARIABLE:
            out[prefix] = node

    walk(gait.to_dict(), "")
    # fields left at defaults that are None in the document are not reachable: fine
    return out


def get_path(gait: Gait, path: str) -> Any:
    """Value at a dotted ``path`` of the gait document (``KeyError`` if absent)."""
    node: Any = gait.to_dict()
    for part in canonical_path(path).split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


# ---------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------


def load_study(path: str | Path, *, overrides: dict[str, Any] | None = None) -> StudySpec:
    """Read and validate a study file.

    Args:
        path: the study file (TOML).
        overrides: values replacing ``[study]`` entries (``trials``, ``steps``, ...).

    Raises:
        ConfigError: the file is missing, not TOML, or an entry is invalid (one line).
    """
    path = Path(path)
    data = read_toml(path, what="study file")
    return study_from_dict(data, source=str(path), base_dir=path.parent, overrides=overrides)


def study_preset_names() -> list[str]:
    """The shipped studies, ``presets/<name>-study.toml``, by name."""
    return shipped_names("-study.toml")


def load_study_preset(
    name: str = "paper", *, overrides: dict[str, Any] | None = None
) -> StudySpec:
    """A shipped study, ``presets/<name>-study.toml`` (``paper``: the paper's gait)."""
    from importlib import resources

    names = study_preset_names()
    if name not in names:
        raise ConfigError(
            "--preset-study", "preset", name, f"unknown study; shipped: {', '.join(names)}"
        )
    with resources.as_file(shipped_file(f"{name}-study.toml")) as file:
        return load_study(file, overrides=overrides)


def study_from_dict(
    data: dict[str, Any],
    *,
    source: str = "<study>",
    base_dir: str | Path = ".",
    overrides: dict[str, Any] | None = None,
) -> StudySpec:
    """Validate a parsed study document (see :func:`load_study`)."""
    base_dir = Path(base_dir)
    if overrides:
        data = {**data, "study": {**data.get("study", {}), **overrides}}
    try:
        doc = _StudyFile.model_validate(data)
    except ValidationError as exc:
        raise _config_error(exc, source) from None
    s = doc.study
    start = _load_start(s.gait, base_dir, source)
    gait_steps = start.gait.steps
    if doc.element:
        n = len(start.element)
        merged = {
            **start.to_dict(),
            "element": [*start.to_dict().get("element", []), *doc.element],
        }
        try:
            start = Gait.from_dict(merged, source=source).model_copy(
                update={"source": start.source}
            )
        except ConfigError as exc:
            # element.<n+k>.field of the merged gait -> element.<k>.field of the study
            field_name = exc.field
            parts = field_name.split(".")
            if len(parts) >= 2 and parts[0] == "element" and parts[1].isdigit():
                parts[1] = str(int(parts[1]) - n)
                field_name = ".".join(parts)
            raise ConfigError(source, field_name, exc.value, exc.allowed) from None
    start_overrides: dict[str, Any] = {"gait.steps": s.steps}
    if s.feedforward is not None:
        start_overrides["gait.feedforward"] = s.feedforward
    start = start.with_overrides(start_overrides, source=source)
    feedforward = bool(start.gait.feedforward)
    robot = _resolve_robot(s.robot, base_dir, source)

    valid = numeric_paths(start)
    fixed: list[str] = []
    for i, key in enumerate(s.fixed):
        p = canonical_path(key)
        if p not in valid:
            raise ConfigError(source, f"study.fixed.{i}", key, _unknown_path_hint(valid))
        fixed.append(p)

    if not doc.vary:
        raise ConfigError(
            source, "vary", "{}", 'vary at least one parameter, e.g. "gait.k_h" = [0.5, 1.0]'
        )
    params: list[ParameterSpec] = []
    for key, raw in doc.vary.items():
        params.append(_parameter(key, raw, start, valid, fixed, source))
    if len({p.path for p in params}) != len(params):
        dup = next(p.path for p in params if sum(q.path == p.path for q in params) > 1)
        raise ConfigError(source, f"vary.{dup}", dup, "varied twice (bare and dotted key)")

    # the starting gait must itself be a walk the generator accepts
    try:
        from harmonic_gait.gait.walk import plan_walk

        plan_walk(start, 0)
    except (ConfigError, GaitError) as exc:
        raise ConfigError(
            source, "study.gait", s.gait, f"the starting gait is refused: {exc}"
        ) from None

    c = doc.criterion
    return StudySpec(
        name=s.name,
        source=source,
        base_dir=base_dir,
        gait_ref=s.gait,
        start=start,
        robot=robot,
        steps=s.steps,
        trials=s.trials,
        sampler=s.sampler,
        seed=s.seed,
        sigma0=s.sigma0,
        objective=s.objective,
        fixed=tuple(fixed),
        criterion=Criterion(c.measure, c.window, dict(c.weights)),
        parameters=tuple(params),
        heartbeat=s.heartbeat,
        gait_steps=gait_steps,
        stabiliser=s.stabiliser,
        feedforward=feedforward,
    )


def _load_start(ref: str, base_dir: Path, source: str) -> Gait:
    """The starting gait: a preset name, else a gait file relative to the study file."""
    candidate = base_dir / ref
    if ref in preset_names() and not candidate.is_file():
        return load_preset(ref)
    if not candidate.is_file():
        raise ConfigError(
            source,
            "study.gait",
            ref,
            f"neither a preset ({', '.join(preset_names())}) nor a gait file "
            f"(looked for {candidate})",
        )
    return load_gait(candidate)


def _resolve_robot(ref: str | None, base_dir: Path, source: str) -> Path | None:
    if ref is None or ref == "":
        return None
    path = (base_dir / ref).resolve()
    if not path.is_file():
        raise ConfigError(
            source, "study.robot", ref, f"an existing robot file (looked for {path})"
        )
    from harmonic_gait.robot.robotfile import load_robot_config  # MuJoCo: not at import

    load_robot_config(path)  # errors name the robot file
    return path


def _unknown_path_hint(valid: dict[str, float]) -> str:
    return "unknown gait parameter; valid: " + ", ".join(sorted(valid))


def _parameter(
    key: str,
    raw: _Bounds | tuple[float, float],
    start: Gait,
    valid: dict[str, float],
    fixed: list[str],
    source: str,
) -> ParameterSpec:
    path = canonical_path(key)
    field_name = f"vary.{key}"
    if path not in valid:
        raise ConfigError(source, field_name, key, _unknown_path_hint(valid))
    if path in fixed:
        raise ConfigError(
            source, field_name, key, "declared fixed in study.fixed; vary it or unfix it"
        )
    b = raw if isinstance(raw, _Bounds) else _Bounds(low=raw[0], high=raw[1])
    bounds = [b.low, b.high]
    if not b.low < b.high:
        raise ConfigError(source, field_name, bounds, "empty bounds: need low < high")
    if b.log and b.low <= 0.0:
        raise ConfigError(source, field_name, bounds, "log scale needs low > 0")
    if b.log and b.step is not None:
        raise ConfigError(source, field_name, b.step, "step and log scale cannot be combined")
    if b.step is not None and b.step > b.high - b.low:
        raise ConfigError(
            source, f"{field_name}.step", b.step, f"<= high - low = {b.high - b.low:g}"
        )
    x0 = float(valid[path])
    if not b.low <= x0 <= b.high:
        raise ConfigError(
            source,
            field_name,
            bounds,
            f"the starting gait has {path} = {x0:g}, outside the bounds; widen them to include it",
        )
    for bound in (b.low, b.high):
        try:
            start.with_overrides({path: bound}, source=source)
        except ConfigError as exc:
            raise ConfigError(
                source,
                field_name,
                bounds,
                f"bound {bound:g} is refused by the gait model: {exc.allowed}",
            ) from None
    return ParameterSpec(path=path, low=b.low, high=b.high, log=b.log, step=b.step, start=x0)


def _config_error(exc: ValidationError, source: str) -> ConfigError:
    """First pydantic error -> one line naming the field, the value and what is allowed."""
    err = exc.errors(include_url=False)[0]
    loc = [str(p) for p in err["loc"]]
    # a [vary] entry failed both forms: report the table form's error, simply
    if loc and loc[0] == "vary" and len(loc) >= 2:
        value = err.get("input")
        return ConfigError(
            source,
            f"vary.{loc[1]}",
            "{...}" if isinstance(value, dict) else value,
            "bounds as [low, high] or { low = ..., high = ..., log = false, step = ... }",
        )
    return pydantic_config_error(err, source, _keys_at)


def _keys_at(loc: list[str]) -> list[str]:
    models: dict[str, type[BaseModel]] = {"study": _Study, "criterion": _Criterion}
    if not loc:
        return list(_StudyFile.model_fields)
    model = models.get(loc[0])
    return list(model.model_fields) if model is not None else []


__all__ = [
    "BUILTIN_OBJECTIVES",
    "WEIGHT_TERMS",
    "Criterion",
    "ParameterSpec",
    "StudySpec",
    "canonical_path",
    "get_path",
    "load_study",
    "load_study_preset",
    "numeric_paths",
    "study_from_dict",
]
