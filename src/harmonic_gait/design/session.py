"""The designer's state: one good gait, edits, views, simulation, save and load.

:class:`DesignSession` is everything ``hgait design`` does, without a browser: it holds
the current *good* gait and what the page shows of it (:class:`DesignView`); an edit
(:meth:`DesignSession.apply`) is validated exactly as the CLI validates ``--set`` (the
same pydantic checks and :class:`~harmonic_gait.exceptions.GaitError` /
:class:`~harmonic_gait.exceptions.UnreachablePoseError` messages), then planned
(docs/method.md §3), evaluated, solved by whole-body IK (§6) for the 3-D replay and
measured (the Table-1 figures of §4). A failing edit raises and leaves the previous good
gait in place. The detailed model (§7) runs in a background thread
(:meth:`DesignSession.start_simulation`) with a progress fraction.

The planned ZMP drawn on the floor is the cart-table ZMP of the planned CoM (§9),

.. math::

    p_{xy} = c_{xy} - \\frac{c_z}{g}\\,\\ddot c_{xy},

with ``g`` the magnitude of the robot model's gravity.
"""

from __future__ import annotations

import math
import threading
import time
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import tomlkit
from numpy.typing import NDArray

from harmonic_gait.design.replay import solve_replay
from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.characteristics import Characteristics, format_table, measure, requested
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import (
    WINDOW_NAMES,
    ExtraElement,
    Gait,
    GaitParams,
    Timing,
    Window,
    load_gait,
    shipped_file,
)
from harmonic_gait.gait.walk import Module, Walk, plan_walk
from harmonic_gait.io import write_text_atomic
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import Robot, load_robot
from harmonic_gait.sim.simulation import SimOptions, SimulationResult, Simulator, simulate_walk
from harmonic_gait.viz.render import trajectory_qpos

GAIT_UNITS: dict[str, str] = {
    "step_length": "m",
    "speed": "m/s",
    "foot_spacing": "m",
    "lift_height": "m",
    "com_shift": "m",
    "com_height": "m",
    "com_lead": "m",
    "body_tilt": "rad",
    "k_h": "",
    "turn_per_step": "rad",
    "heading": "rad",
    "steps": "",
    "rate": "Hz",
    "foot_length": "m",
    "foot_width": "m",
}
"""Unit of every numeric ``[gait]`` key the page offers (the keys of :class:`GaitParams`)."""

REPLAY_RATE = 10.0
"""Frame rate of the 3-D replay (IK'd frames, module-aligned) in [Hz]; the plots use the
gait's rate."""

PLOT_POINTS = 2000
"""Largest number of samples per plotted curve (the plot rate is lowered to fit)."""


@dataclass(frozen=True)
class ParameterSpec:
    """A numeric control of the page: a gait-file key, its unit and allowed range.

    Attributes:
        key: dotted path of the gait file (``gait.step_length``, ``timing.lift.t_b``,
            ``element.0.H``), as ``hgait --set`` takes it.
        unit: unit of the value (``"m"``, ``"s"``, ``"rad"``, ... or ``""``).
        minimum, maximum: the allowed range (the gait file's validation bounds).
        exclusive_minimum: the minimum itself is not allowed (``> minimum``).
        integer: the value is a whole number.
    """

    key: str
    unit: str
    minimum: float
    maximum: float
    exclusive_minimum: bool = False
    integer: bool = False

    @property
    def label(self) -> str:
        """``"step_length [m]"``: the last part of the key with its unit."""
        name = self.key.split(".", 1)[1] if self.key.startswith("gait.") else self.key
        return f"{name} [{self.unit}]" if self.unit else name

    @property
    def allowed(self) -> str:
        """The range as text, e.g. ``"(0, 3] m"``."""
        lo = "(" if self.exclusive_minimum else "["
        unit = f" {self.unit}" if self.unit else ""
        return f"{lo}{self.minimum:g}, {self.maximum:g}]{unit}"

    @property
    def step(self) -> float:
        """Increment of a slider over the range: 1 for integers, else about 1/1000."""
        if self.integer:
            return 1.0
        return 10.0 ** math.floor(math.log10((self.maximum - self.minimum) / 1000.0))


def _bounds(model: type[Any], name: str) -> tuple[float, float, bool]:
    """``(minimum, maximum, exclusive_minimum)`` of a pydantic field's constraints."""
    lo, hi, exclusive = -math.inf, math.inf, False
    for constraint in model.model_fields[name].metadata:
        if getattr(constraint, "ge", None) is not None:
            lo = float(constraint.ge)
        if getattr(constraint, "gt", None) is not None:
            lo, exclusive = float(constraint.gt), True
        if getattr(constraint, "le", None) is not None:
            hi = float(constraint.le)
    return lo, hi, exclusive


def gait_parameters() -> tuple[ParameterSpec, ...]:
    """Controls of the numeric ``[gait]`` keys, in the order of :class:`GaitParams`."""
    specs = []
    for name, info in GaitParams.model_fields.items():
        if name not in GAIT_UNITS:
            continue
        lo, hi, exclusive = _bounds(GaitParams, name)
        specs.append(
            ParameterSpec(
                f"gait.{name}", GAIT_UNITS[name], lo, hi, exclusive, info.annotation is int
            )
        )
    return tuple(specs)


def timing_parameters() -> tuple[ParameterSpec, ...]:
    """Controls of ``[timing]``: the module duration, the fast-lowering share and every
    window's ``t_b`` and ``T`` (seconds for a module of ``module_duration``)."""
    specs = [
        ParameterSpec("timing.module_duration", "s", *_bounds(Timing, "module_duration")),
        ParameterSpec("timing.lower_fast_fraction", "", *_bounds(Timing, "lower_fast_fraction")),
    ]
    for name in WINDOW_NAMES:
        for part in ("t_b", "T"):
            specs.append(ParameterSpec(f"timing.{name}.{part}", "s", *_bounds(Window, part)))
    return tuple(specs)


def component_unit(component: str) -> str:
    """Unit of a pose component: ``"rad"`` for the angles, ``"m"`` for positions."""
    return "rad" if component.rsplit("_", 1)[-1] in ("roll", "pitch", "yaw") else "m"


def element_parameters(index: int, component: str) -> tuple[ParameterSpec, ...]:
    """Controls of ``[[element]]`` number ``index``: ``t_b``, ``T`` and ``H``."""
    unit = component_unit(component)
    return tuple(
        ParameterSpec(f"element.{index}.{part}", u, *_bounds(ExtraElement, part))
        for part, u in (("t_b", "s"), ("T", "s"), ("H", unit))
    )


def window_components(walk: Walk) -> dict[str, tuple[str, ...]]:
    """The components each ``[timing]`` window moves in ``walk`` (``()``: unused)."""
    found: dict[str, list[str]] = {name: [] for name in WINDOW_NAMES}
    for module in walk.modules:
        for e in module.elements:
            if e.name in found and e.component not in found[e.name]:
                found[e.name].append(e.component)
    return {name: tuple(components) for name, components in found.items()}


def get_path(gait: Gait, key: str) -> Any:
    """The value of a dotted gait-file key (a bare key means ``gait.<key>``)."""
    parts = key.split(".")
    node: Any = gait.to_dict()
    for part in parts if len(parts) > 1 else ["gait", *parts]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


# -- what the page shows -----------------------------------------------------------------


@dataclass(frozen=True)
class TimingBar:
    """One element of the timing diagram (paper Fig. 7) of one module.

    Attributes:
        name: element label (the ``[timing]`` window or the ``[[element]]`` name).
        component: the pose component it changes.
        t_b: start in [s] after the start of the module; ``T``: duration in [s].
        H: change of the component in [m] or [rad].
    """

    name: str
    component: str
    t_b: float
    T: float
    H: float


@dataclass(frozen=True)
class Replay:
    """The IK'd walk the 3-D view replays (docs/method.md §6).

    Attributes:
        t: frame times in [s], shape (n,).
        qpos: full MuJoCo ``qpos`` of each frame, shape (n, nq).
        max_residual: largest IK task error over the frames ([m], [rad]).
    """

    t: NDArray[np.float64]
    qpos: NDArray[np.float64]
    max_residual: float


@dataclass(frozen=True)
class DesignView:
    """Everything the page shows of one good gait.

    Attributes:
        gait: the validated gait.
        walk: its planned walk.
        frames: frames at the plot rate (the gait's rate, lowered to at most
            :data:`PLOT_POINTS` samples), for the pose-component plots (paper Fig. 9).
        figures: the measured Table-1 figures (as ``hgait info``).
        requested: the figures the gait asks for.
        table: the Table-1 text exactly as ``hgait info`` prints it.
        timing: the elements of the first steady module (else the start module), the
            timing diagram (paper Fig. 7); ``timing_module``: that module.
        replay: the IK'd frames of the 3-D replay.
        footholds: rows ``[side, x, y, yaw]`` of every foothold, shape (k, 4).
        com_path: planned CoM ground path ``(x, y)`` in [m], shape (n, 2).
        zmp_path: planned cart-table ZMP ``(x, y)`` in [m], shape (n, 2).
        seconds: wall time of the update in [s]: ``kinematics`` (plan, frames, IK, plot
            data) and ``figures`` (the Table-1 measurement at 1 kHz).
    """

    gait: Gait
    walk: Walk
    frames: Frames
    figures: Characteristics
    requested: dict[str, float]
    table: str
    timing: tuple[TimingBar, ...]
    timing_module: Module
    replay: Replay
    footholds: NDArray[np.float64]
    com_path: NDArray[np.float64]
    zmp_path: NDArray[np.float64]
    seconds: dict[str, float] = field(default_factory=dict)

    def series(self, name: str) -> NDArray[np.float64]:
        """A plotted curve: a pose component (``swing_x``) or ``t``."""
        return self.frames.t if name == "t" else self.frames[name]


def planned_zmp(frames: Frames, gravity: float) -> NDArray[np.float64]:
    """Cart-table ZMP of the planned CoM (module docstring), shape (n, 2), in [m].

    Args:
        frames: the planned frames (CoM position and acceleration).
        gravity: magnitude of the gravitational acceleration in [m/s^2].
    """
    return frames.zmp(gravity)


# -- the simulation job ------------------------------------------------------------------


@dataclass
class SimulationJob:
    """A detailed-model run of one gait in a background thread (docs/method.md §7).

    Attributes:
        gait: the gait being simulated.
        progress: fraction done, 0..1 (IK first, then the simulated time).
        phase: ``"ik"``, ``"simulation"`` or ``"done"``.
        result: the result once done; ``error``: the user-facing error if it failed.
    """

    gait: Gait
    progress: float = 0.0
    phase: str = "ik"
    result: SimulationResult | None = None
    error: HarmonicGaitError | None = None
    finished: threading.Event = field(default_factory=threading.Event)

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the run is over (or ``timeout`` [s]); True when it is."""
        return self.finished.wait(timeout)

    @property
    def status(self) -> str:
        """One line for the page: progress, the fall (as the CLI prints it) or no fall."""
        if self.error is not None:
            return f"error: {self.error}"
        if self.result is None:
            return f"{self.phase}: {100 * self.progress:.0f} %"
        r = self.result
        fall = str(r.fall) if r.fall else "no fall"
        c = r.criteria
        return (
            f"{fall}; {c.steps_completed} steps, mean speed {c.mean_speed:.4f} m/s, "
            f"single-support foot moment peak {c.single_support.peak:.0f} N m, "
            f"RMS {c.single_support.rms:.0f} N m"
        )


# -- the session -------------------------------------------------------------------------


class DesignSession:
    """The designer's state: the current good gait and its view (module docstring).

    Args:
        gait: the starting gait.
        robot: the robot (default: the shipped laboratory biped).
        replay_rate: frame rate of the IK'd 3-D replay in [Hz].
    """

    def __init__(
        self, gait: Gait, robot: Robot | None = None, *, replay_rate: float = REPLAY_RATE
    ) -> None:
        if not replay_rate > 0:
            raise ConfigError("<library call>", "replay_rate", replay_rate, "must be > 0 Hz")
        self.robot = robot if robot is not None else load_robot(None)
        self.replay_rate = float(replay_rate)
        self.gravity = float(np.linalg.norm(self.robot.model.opt.gravity))
        self._ik = WholeBodyIK(self.robot)
        self._simulator: Simulator | None = None
        self._lock = threading.Lock()
        self.view = self._build(gait)
        self.job: SimulationJob | None = None

    @property
    def gait(self) -> Gait:
        """The current good gait."""
        return self.view.gait

    # -- edits ---------------------------------------------------------------------------

    def apply(self, changes: Mapping[str, Any], source: str = "--set") -> DesignView:
        """Apply dotted-path changes (``{"step_length": 0.35, "timing.lift.t_b": 2.0}``).

        ``source`` names the edit in messages; ``"--set"`` makes them those of
        ``hgait ... --set KEY=VALUE``.

        Raises:
            HarmonicGaitError: the changed gait is invalid (the CLI's message); the
                current gait and view stay as they were.
        """
        return self.replace(self.gait.with_overrides(dict(changes), source=source))

    def add_element(self, component: str, *, H: float = 0.0) -> DesignView:
        """Layer a new ``[[element]]`` on ``component`` (a window mid-module, change ``H``)."""
        tm = self.gait.timing.module_duration
        data = self.gait.to_dict()
        data.setdefault("element", []).append(
            {
                "name": f"{component}_{len(data.get('element', []))}",
                "component": component,
                "t_b": 0.25 * tm,
                "T": 0.25 * tm,
                "H": H,
            }
        )
        return self.replace(Gait.from_dict(data, source=self.gait.source))

    def remove_element(self, index: int) -> DesignView:
        """Remove ``[[element]]`` number ``index``."""
        elements = list(self.gait.element)
        if not 0 <= index < len(elements):
            raise ConfigError(
                "page", "element", index, f"no element {index}; there are {len(elements)}"
            )
        del elements[index]
        return self.replace(self.gait.model_copy(update={"element": elements}))

    def replace(self, gait: Gait) -> DesignView:
        """Make ``gait`` the current one if it plans, solves and measures; else raise."""
        with self._lock:
            view = self._build(gait)
            self.view = view
            return view

    def _build(self, gait: Gait) -> DesignView:
        """Plan, evaluate, solve and measure ``gait`` (raises on an invalid gait)."""
        t0 = time.perf_counter()
        walk = plan_walk(gait)
        rate = min(gait.gait.rate, PLOT_POINTS / walk.duration) if walk.duration > 0 else 1.0
        frames = walk.frames(rate)
        replay = solve_replay(self._ik, walk, self.replay_rate, gait.gait.k_h)
        qpos = trajectory_qpos(self.robot, replay)
        module = walk.steady[0] if walk.steady else walk.modules[0]
        com_path, zmp_path = frames.com[:, :2].copy(), planned_zmp(frames, self.gravity)
        t1 = time.perf_counter()
        figures = measure(walk)
        wanted = requested(walk)
        t2 = time.perf_counter()
        return DesignView(
            gait=gait,
            walk=walk,
            frames=frames,
            figures=figures,
            requested=wanted,
            table=format_table(figures, wanted),
            timing=tuple(TimingBar(e.name, e.component, e.t_b, e.T, e.H) for e in module.elements),
            timing_module=module,
            replay=Replay(t=replay.t, qpos=qpos, max_residual=float(replay.residual.max())),
            footholds=walk.footholds(),
            com_path=com_path,
            zmp_path=zmp_path,
            seconds={"kinematics": t1 - t0, "figures": t2 - t1},
        )

    # -- files ---------------------------------------------------------------------------

    def load(self, path: str | Path) -> DesignView:
        """Read a gait file and make it current (the previous gait stays on error)."""
        return self.replace(load_gait(path))

    def gait_text(self) -> str:
        """The current gait as a gait file, in the layout of ``hgait preset``."""
        return gait_file_text(self.gait)

    def save(self, path: str | Path) -> Path:
        """Write the current gait file whole or not at all.

        Raises:
            ConfigError: the file cannot be written (naming it and the reason).
        """
        path = Path(path)
        try:
            return write_text_atomic(path, self.gait_text())
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            raise ConfigError(
                str(path), "<file>", str(path), f"cannot write gait file: {reason}"
            ) from None

    # -- simulation ----------------------------------------------------------------------

    def start_simulation(self, *, steps: int | None = None) -> SimulationJob:
        """Simulate the current gait on the detailed model in a background thread.

        Args:
            steps: steady steps to simulate (default: the gait's).

        Returns:
            The job (already running); a job still running is returned as it is.
        """
        if self.job is not None and not self.job.finished.is_set():
            return self.job
        job = SimulationJob(gait=self.gait)
        self.job = job
        threading.Thread(target=self._simulate, args=(job, steps), daemon=True).start()
        return job

    def _simulate(self, job: SimulationJob, steps: int | None) -> None:
        def progress(done: float, total: float) -> None:
            job.phase = "simulation"
            job.progress = done / total if total > 0 else 1.0

        try:
            if self._simulator is None:
                self._simulator = Simulator(self.robot)
            job.result = simulate_walk(
                job.gait,
                steps=steps,
                options=SimOptions(progress=progress),
                simulator=self._simulator,
            )
            job.progress = 1.0
        except HarmonicGaitError as exc:
            job.error = exc
        finally:
            job.phase = "done"
            job.finished.set()


# -- gait files in the preset's layout -----------------------------------------------------

_HEADER = (
    "# Gait '{name}', written by hgait design (from {source}).\n"
    "# The layout and the comments are those of `hgait preset paper`; the comments\n"
    "# quote the paper's values. Every command accepts this file with --gait FILE.\n"
)


def gait_file_text(gait: Gait) -> str:
    """``gait`` as a gait file in the layout of ``hgait preset`` (its tables, inline
    windows and comments), with the gait's values.

    The shipped ``paper`` preset is the template: every key it has keeps its line and
    comment; keys it lacks are appended to their table; ``[[element]]`` entries follow.
    """
    template = shipped_file("paper.toml").read_text("utf-8")
    body = template[template.index("[gait]") :]
    doc = tomlkit.parse(body)
    data = gait.to_dict()
    defaults = {"gait": GaitParams.model_fields, "timing": Timing.model_fields}
    for table in ("gait", "timing"):
        target = doc[table]
        present = set(target.keys())
        for key in list(present - set(data[table])):
            del target[key]
        for key, value in data[table].items():
            if key not in present and value == defaults[table][key].get_default():
                continue  # a default the preset does not spell out
            if isinstance(value, dict) and key in present:
                for part, number in value.items():
                    if target[key].get(part) != number:
                        target[key][part] = number
            elif key not in present or target[key] != value:
                target[key] = value
    if data.get("element"):
        elements = tomlkit.aot()
        for entry in data["element"]:
            element = tomlkit.table()
            element.update(entry)
            elements.append(element)
        doc["element"] = elements
    text = _HEADER.format(name=gait.gait.name, source=gait.source) + "\n" + tomlkit.dumps(doc)
    if Gait.from_dict(tomllib.loads(text)).to_dict() != data:  # the layout changes no value
        raise HarmonicGaitError("internal: the gait file text does not read back as the gait")
    return text


def body_poses(
    model: mujoco.MjModel, data: mujoco.MjData, qpos: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World position (nbody, 3) [m] and orientation quaternion (w, x, y, z) (nbody, 4)
    of every body at ``qpos`` (forward kinematics)."""
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data.xpos.copy(), data.xquat.copy()
