"""The detailed model ("imitation model"): a walk replayed by a simulated robot (docs/method.md §7).

The floating-base robot stands on a flat floor (z = 0, gravity, time step of the robot
file's ``[simulation]`` table, see :mod:`harmonic_gait.sim.drives`) in a scene built with
:class:`mujoco.MjSpec` around the robot model. Every hinge joint gets an
electro-hydraulic servo drive (first-order lag on the command, stiff position loop,
torque limit, flow limit); the soles get compliant "rubber pad" contact. The leg drives
track the joint trajectory of IK (docs/method.md §6), interpolated from the frame rate to
the simulation rate; every other joint is held at its nominal angle.

Speed (docs/method.md §11): the control array of the whole walk is built before the run,
the run is :func:`mujoco.rollout.rollout` (a C loop) in chunks, and every measurement is
a MuJoCo sensor recorded by the rollout; falls are looked for between chunks, on every
step of the chunk. Nothing loops over contacts in Python.

Measurements (docs/method.md §7), per foot, from a ``contact`` sensor (``reduce=netforce``:
net force :math:`F` and torque :math:`T` of all contacts between the foot subtree and the
floor, about their force-weighted centroid :math:`p`, world frame). The ground reaction
on the foot is minus the reported wrench (checked by the standing test: the reported
force points into the floor). Its moment about the sole centre :math:`c`, in the foot
frame :math:`R_f`, is what a sole-level six-axis sensor reads:

.. math::

    F_{grf} = -F, \\qquad M_c = -T + (p - c) \\times F_{grf}, \\qquad
    F^f = R_f^T F_{grf}, \\quad M^f = R_f^T M_c, \\qquad
    \\mathrm{CoP} = (-M^f_y / F^f_z,\\; M^f_x / F^f_z).

The whole-robot ZMP on the floor follows from the total ground wrench about the world
origin :math:`M_O = \\sum_{feet} (-T + p \\times F_{grf})`:
:math:`x_{zmp} = -M_{O,y}/F_z`, :math:`y_{zmp} = M_{O,x}/F_z`.

The six-axis force-torque sensors of a real robot are MuJoCo ``force`` / ``torque``
sensors at a site inside the foot: the robot model's own, when it has them on a site of
the foot subtree (the laboratory biped: at the sole centre, between pad and foot), else
added at the sole-centre site (between foot and ankle). A MuJoCo force sensor reports the
force that the parent body exerts on the site's body, in the site frame; standing, the
laboratory biped's sole sensors read :math:`F_z \\approx -m g / 2` each (tested), so the
ground reaction is minus the reading, plus the pad's own weight (0.6 kg).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import mujoco
import mujoco.rollout
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from harmonic_gait.control.plan import in_support_frame, planned_support
from harmonic_gait.control.sensors import TYPICAL_NOISE, SensorModel, SensorNoise, SensorReading
from harmonic_gait.control.stabiliser import (
    PlanTick,
    Stabiliser,
    StabiliserConfig,
    stabiliser_config,
)
from harmonic_gait.control.telemetry import StabiliserLog, StabiliserRecorder
from harmonic_gait.exceptions import ConfigError, HarmonicGaitError, check_seconds
from harmonic_gait.gait.pose import INDEX, SIDES, rpy_from_rotation
from harmonic_gait.io import write_csv, write_npz, write_text_atomic
from harmonic_gait.robot.robotfile import Robot, load_robot
from harmonic_gait.sim.criteria import Criteria, ModulePlan, compute_criteria
from harmonic_gait.sim.drives import (
    SimulationConfig,
    add_drive,
    hermite,
    slew_limit,
    slew_rows,
)
from harmonic_gait.sim.dynamics_filter import filter_cop
from harmonic_gait.sim.feedforward import PlannedDynamics, compensated, planned_dynamics, sole_cops
from harmonic_gait.sim.perturbations import WRENCH_SIZE, Perturbations, base_wrench
from harmonic_gait.sim.series import SimSeries

if TYPE_CHECKING:
    from harmonic_gait.gait.frames import Frames
    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.gait.walk import Walk
    from harmonic_gait.robot.ik import JointTrajectory

FLOOR = "hg_floor"
"""Name of the floor geom of the scene (the plane z = 0)."""

_CONTACT_FIELDS = (
    (mujoco.mjtConDataField.mjCONDATA_FOUND, 1),
    (mujoco.mjtConDataField.mjCONDATA_FORCE, 3),
    (mujoco.mjtConDataField.mjCONDATA_TORQUE, 3),
    (mujoco.mjtConDataField.mjCONDATA_POS, 3),
)
"""Fields of a foot's ``contact`` sensor and their widths, in MuJoCo's output order."""
_CONTACT_DATA = sum(1 << int(f) for f, _ in _CONTACT_FIELDS)
_CONTACT_FOUND = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)


def _contact_columns() -> dict[Any, slice]:
    """Columns of each field in a foot's ``contact`` sensor row."""
    columns, start = {}, 0
    for data_field, width in _CONTACT_FIELDS:
        columns[data_field] = slice(start, start + width)
        start += width
    return columns


_CONTACT_COLUMNS = _contact_columns()
_REDUCE_NETFORCE = 3
"""Contact sensor ``reduce="netforce"`` (MuJoCo XML reference; the bindings have no enum)."""
_CONTACT_NUM = 1
"""Contacts a reduced contact sensor reports (the net one)."""
_SOLE_PRIORITY = 5
"""Contact priority of the soles: their pad parameters win over the floor's."""
_SOLE_BIT = 1
"""Collision bit of the soles (``contype``/``conaffinity``): floor and each other."""
_BODY_BIT = 2
"""Collision bit of every other robot geom: the floor only (a fall is seen)."""
_SOLE_CONDIM = 3
"""Sole contact dimension: normal force and tangential friction, no torsional friction."""
_FALL_CAUSES = ("base_drop", "tilt", "other_contact")
SETTLE_DAMPING = (5.0e3, 1.0e3)
"""Viscous damping of the free base against the world while settling: linear [N s/m],
angular [N m s/rad]; about critical for the laboratory biped on its pads."""


NO_CORRECTION = StabiliserConfig(
    ankle_limit=0.0,
    dcm_gain=0.0,
    hip_limit=0.0,
    swing_clearance=0.0,
    step_gain=0.0,
    land_gain=0.0,
)
"""A stabiliser whose every correction is zero: the open loop on the stepping path."""


@dataclass(frozen=True, kw_only=True)
class SimOptions:
    """How to run a simulation (the robot's physics lives in its ``[simulation]`` table).

    Attributes:
        config: physics parameters; ``None`` takes the robot file's ``[simulation]``
            table (defaults: the laboratory biped, :mod:`harmonic_gait.sim.drives`).
        rate: frame rate of IK in [Hz] (``None``: the gait's ``rate``).
        log_decimation: keep every n-th simulation step in the time series (1: all).
        chunk_duration: simulated time per rollout call in [s]; falls are checked
            between chunks (on every step of the chunk) and the run stops at the first.
        contact_threshold: normal force in [N] above which a foot counts as in contact.
        stop_on_fall: stop at the first fall (the time series end there).
        progress: called after each chunk with ``(simulated time, total time)`` in [s].
        stabiliser: close the loop with this stabiliser (docs/method.md §16); ``None``
            replays the joint trajectory open loop (the paper's detailed model, §7).
        sensor_noise: noise of the sensors the stabiliser reads (``None``: exact).
        sensor_latency: their delay in control ticks.
        sensor_seed: seed of the sensor noise.
        perturbations: pushes, slope and model errors (docs/method.md §17); the model
            part must be the :class:`Simulator`'s (it is built into the scene).
        feedforward: command the drives with the compliance feedforward of
            :mod:`~harmonic_gait.sim.feedforward` (the planned motion's torques over
            :math:`k_p`, from the nominal model, docs/method.md §7.10); ``False``: the
            planned joint angles, as the paper's detailed model does; ``None``: what the
            gait says (``gait.feedforward``) when :func:`simulate_walk` plans it, else
            ``False``.
        cop_bound: plan the CoM by the dynamics filter of
            :mod:`~harmonic_gait.sim.dynamics_filter` so that every loaded foot's planned
            CoP stays within this distance in [m] of its sole centre (docs/method.md
            §7.11); ``None``: the frames' CoM. Read by :func:`simulate_walk` when it plans
            (:meth:`Simulator.run` replays the trajectory it is given).
        stabiliser_log: in closed loop, record the stabiliser's terms at every tick
            (:attr:`SimulationResult.stabiliser_log`, docs/method.md §16.10); the
            searches that read only a walk's outcome (tuning, robustness) turn it off.
    """

    config: SimulationConfig | None = None
    rate: float | None = None
    log_decimation: int = 1
    chunk_duration: float = 0.5
    contact_threshold: float = 10.0
    stop_on_fall: bool = True
    progress: Callable[[float, float], None] | None = None
    stabiliser: StabiliserConfig | None = None
    sensor_noise: SensorNoise | None = None
    sensor_latency: int = 0
    sensor_seed: int = 0
    perturbations: Perturbations = field(default_factory=Perturbations)
    feedforward: bool | None = None
    cop_bound: float | None = None
    stabiliser_log: bool = True


@dataclass(frozen=True)
class FallEvent:
    """A detected fall.

    Attributes:
        time: time of the first failing step in [s] (walk time, t = 0 at the first frame).
        cause: ``"base_drop"``, ``"tilt"`` or ``"other_contact"``.
        detail: one line with the measured value and the threshold.
    """

    time: float
    cause: str
    detail: str

    def __str__(self) -> str:
        """``fell at t = 3.72 s (tilt: ...)``: the one line CLI, logs and trials show."""
        return f"fell at t = {self.time:.2f} s ({self.cause}: {self.detail})"


@dataclass
class SimulationResult:
    """Outcome of a simulated walk.

    Attributes:
        status: ``"completed"`` (the whole trajectory ran) or ``"fell"``.
        fall: the fall, or ``None``.
        series: the measured time series, up to the fall.
        criteria: the docs/method.md §8 criteria.
        config: the physics parameters used.
        duration: planned duration of the trajectory in [s].
        wall_time: wall-clock seconds of the simulation proper (build, controls, rollout,
            measurements), and ``ik``: of IK (0 when the trajectory was given).
        robot: robot name; ``gait``: gait name (empty when unknown).
        trajectory: the joint trajectory that was replayed.
        walk, frames: the planned walk (a :class:`~harmonic_gait.gait.walk.Walk`, or another
            :class:`~harmonic_gait.sim.criteria.ModulePlan`) and its frames when known.
        velocity_limit_hits: simulation steps where the command rate was limited.
        stabiliser: the stabiliser's configuration when the loop was closed, else ``None``;
            ``sensor_noise``, ``sensor_latency``: its sensors' noise and delay [ticks].
        perturbations: what was perturbed (docs/method.md §17).
        feedforward: the drives were commanded with the compliance feedforward
            (docs/method.md §7.10).
        cop_bound: the bound in [m] of the dynamics filter the trajectory was planned
            with (docs/method.md §7.11), ``None`` when it was not.
        stabiliser_log: the stabiliser's terms at every tick up to the fall
            (docs/method.md §16.10), ``None`` open loop.
    """

    status: Literal["completed", "fell"]
    fall: FallEvent | None
    series: SimSeries
    criteria: Criteria
    config: SimulationConfig
    duration: float
    wall_time: dict[str, float]
    robot: str
    gait: str = ""
    trajectory: JointTrajectory | None = None
    walk: ModulePlan | None = None
    frames: Frames | None = None
    velocity_limit_hits: int = 0
    stabiliser: StabiliserConfig | None = None
    sensor_noise: SensorNoise | None = None
    sensor_latency: int = 0
    perturbations: Perturbations = field(default_factory=Perturbations)
    feedforward: bool = False
    cop_bound: float | None = None
    stabiliser_log: StabiliserLog | None = None

    def loop_description(self) -> str:
        """``open loop`` or ``stabilised (500 Hz, sensor noise ..., latency 2 ticks)``, with
        ``, compliance feedforward`` when the drives had it and ``, CoP bound 30 mm`` when
        the plan was filtered."""
        ff = ", compliance feedforward" if self.feedforward else ""
        if self.cop_bound is not None:
            ff += f", CoP bound {1000 * self.cop_bound:g} mm"
        if self.stabiliser is None:
            return "open loop" + ff
        parts = [f"{self.stabiliser.rate:g} Hz"]
        if self.sensor_noise is not None:
            nz = self.sensor_noise
            parts.append(
                f"sensor noise F/T {nz.force:g} N {nz.torque:g} N·m, IMU {nz.attitude:g} rad "
                f"{nz.angular_velocity:g} rad/s, encoders {nz.joints:g} rad"
            )
        if self.sensor_latency:
            parts.append(f"latency {_count(self.sensor_latency, 'tick')}")
        return f"stabilised ({', '.join(parts)})" + ff

    @property
    def fell(self) -> bool:
        """The robot fell."""
        return self.fall is not None

    @property
    def simulated_time(self) -> float:
        """Walk time covered by the run in [s]."""
        return float(self.series.t[-1]) if len(self.series) else 0.0

    @property
    def realtime_factor(self) -> float:
        """Simulated time per wall-clock second of the simulation (IK excluded)."""
        wall = self.wall_time.get("simulation", 0.0)
        return self.simulated_time / wall if wall > 0 else math.inf

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (``summary.json`` of ``hgait simulate``, ``simulation`` in the
        main job's): the one summary of a run for the CLI, the main job and the optimiser.

        The top-level figures (``distance_m``, ``mean_speed_mps``, ``peak_foot_moment_Nm``,
        ``rms_foot_moment_Nm``, ``single_support_peak_foot_moment_Nm``,
        ``single_support_rms_foot_moment_Nm``, ``min_zmp_margin_m``) cover **the whole
        walk**, from the first planned lift-off to the last planned touch-down, double
        support included (``whole_walk_s``; :mod:`harmonic_gait.sim.criteria`);
        ``steady_mean_speed_mps`` is the steady part's speed (Table 1), ``criteria`` holds
        every window, ``perturbations`` what was perturbed (docs/method.md §17). A figure that cannot be computed is ``null``, and ``null_reasons``
        says why under the same key (one line each).
        """
        c = self.criteria
        out: dict[str, Any] = {
            "robot": self.robot,
            "gait": self.gait,
            "status": self.status,
            "fell": self.fell,
            "fall_time_s": self.fall.time if self.fall else None,
            "fall_cause": self.fall.cause if self.fall else None,
            "fall_detail": self.fall.detail if self.fall else None,
            "duration_s": self.duration,
            "simulated_s": self.simulated_time,
            "steps_completed": c.steps_completed,
            "whole_walk_s": [c.walk_start, c.walk_end],
            "distance_m": c.distance,
            "mean_speed_mps": c.walk_speed,
            "peak_foot_moment_Nm": c.peak_foot_moment,
            "rms_foot_moment_Nm": c.rms_foot_moment,
            "single_support_peak_foot_moment_Nm": c.whole_walk_single_support.peak,
            "single_support_rms_foot_moment_Nm": c.whole_walk_single_support.rms,
            "min_zmp_margin_m": c.whole_walk_zmp_margin_min,
            "steady_mean_speed_mps": c.mean_speed,
            "realtime_factor": self.realtime_factor,
            "stabilised": self.stabiliser is not None,
            "feedforward": self.feedforward,
            "cop_bound_m": self.cop_bound,
            "wall_time_s": dict(self.wall_time),
            "velocity_limit_hits": self.velocity_limit_hits,
            "perturbations": self.perturbations.as_dict(),
        }
        out = _json_clean(out)
        out["stabiliser"] = self.stabiliser.model_dump() if self.stabiliser else None
        out["sensor_noise"] = self.sensor_noise.model_dump() if self.sensor_noise else None
        out["sensor_latency_ticks"] = self.sensor_latency
        out["null_reasons"] = {
            key: self._null_reason(key) for key, value in out.items() if value is None
        }
        out["criteria"] = _json_clean(c.as_dict())
        out["simulation"] = self.config.model_dump()
        return out

    def _null_reason(self, key: str) -> str:
        """Why the summary figure ``key`` is ``null``."""
        if key.startswith("fall_"):
            return "no fall"
        if key == "realtime_factor":
            return "no wall time was measured"
        if key == "stabiliser":
            return "open loop (no stabiliser)"
        if key == "sensor_noise":
            return "open loop (no sensors read)"
        if key == "cop_bound_m":
            return "no dynamics filter (the frames' CoM)"
        return self.criteria.null_reasons.get(_SUMMARY_SOURCES.get(key, key), "not computed")

    def headline(self) -> list[str]:
        """The console lines of ``hgait simulate`` and ``hgait run``: the fall, the travel
        and the foot moments of both windows, ``n/a (reason)`` where not computable."""
        s = self.summary()

        def figure(key: str, spec: str, unit: str, scale: float = 1.0) -> str:
            v = s[key]
            return f"n/a ({s['null_reasons'][key]})" if v is None else f"{scale * v:{spec}}{unit}"

        def moments(peak: str, rms: str) -> str:
            missing = [k for k in (peak, rms) if s[k] is None]
            if missing:
                return f"n/a ({s['null_reasons'][missing[0]]})"
            return f"{s[peak]:.0f}/{s[rms]:.0f} N·m"

        status = str(self.fall) if self.fall else "no fall"
        return [
            f"{status}; {_count(s['steps_completed'], 'step')}; whole walk "
            f"{figure('distance_m', '.2f', ' m')} at {figure('mean_speed_mps', '.4f', ' m/s')}"
            f" (steady part {figure('steady_mean_speed_mps', '.4f', ' m/s')})",
            "foot moment peak/RMS: whole walk "
            f"{moments('peak_foot_moment_Nm', 'rms_foot_moment_Nm')}, single support "
            f"{moments('single_support_peak_foot_moment_Nm', 'single_support_rms_foot_moment_Nm')}"
            f"; min ZMP margin {figure('min_zmp_margin_m', '.1f', ' mm', 1e3)}",
        ]

    def save(self, out: str | Path, *, decimation: int = 5) -> list[Path]:
        """Write ``summary.json`` and the time series (``series.npz``, ``series.csv``,
        every ``decimation``-th logged step) into ``out``, and in closed loop the
        stabiliser's log of every tick (``stabiliser.csv``, docs/method.md §16.10); each
        file whole or not at all.

        The criteria in the summary are computed from every logged step, not the files.
        """
        out = Path(out)
        kept = self.series.every(max(1, int(decimation)))
        written = [write_text_atomic(out / "summary.json", json.dumps(self.summary(), indent=2))]
        written.append(
            write_npz(out / "series.npz", **kept.arrays(), joint_names=np.array(kept.joint_names))
        )
        written.append(
            write_csv(out / "series.csv", kept.columns(), kept.to_table().T, float_format="%.7g")
        )
        if self.stabiliser_log is not None:
            written.append(self.stabiliser_log.save(out / "stabiliser.csv"))
        return written


_SUMMARY_SOURCES = {
    "distance_m": "distance",
    "mean_speed_mps": "walk_speed",
    "peak_foot_moment_Nm": "peak_foot_moment",
    "rms_foot_moment_Nm": "rms_foot_moment",
    "single_support_peak_foot_moment_Nm": "whole_walk_single_support",
    "single_support_rms_foot_moment_Nm": "whole_walk_single_support",
    "min_zmp_margin_m": "whole_walk_zmp_margin_min",
    "steady_mean_speed_mps": "mean_speed",
}
"""The :class:`~harmonic_gait.sim.criteria.Criteria` attribute behind each summary figure
(for its null reason)."""


def _count(n: int, noun: str) -> str:
    """``1 step``, ``12 steps``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _json_clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


# ---------------------------------------------------------------------------------------
# the scene
# ---------------------------------------------------------------------------------------


def simulation_config(robot: Robot) -> SimulationConfig:
    """The validated ``[simulation]`` table of ``robot``'s file (defaults when absent).

    Raises:
        ConfigError: unknown key or invalid value in the table.
    """
    table = getattr(robot.config, "simulation", None) or {}
    return SimulationConfig.from_table(dict(table), str(robot.path))


_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
"""The state the rollout carries (time, qpos, qvel, act, ...)."""
_PUSHED_CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
"""The rollout's control vector when the base is pushed: the drive commands, then the
wrench on every body (``xfrc_applied``)."""


def _state_slice(
    model: mujoco.MjModel, component: mujoco.mjtState, within: int = int(_STATE)
) -> slice:
    """Where ``component`` lies in a ``within`` vector of ``model`` (default :data:`_STATE`;
    components are stored in the order of their bits)."""
    below = int(within) & (int(component) - 1)
    start = mujoco.mj_stateSize(model, below)
    return slice(start, start + mujoco.mj_stateSize(model, component))


def _add_floor_look(spec: mujoco.MjSpec, floor: Any) -> None:
    """Looks only: a checker texture on ``floor`` and the scene's lights."""
    tex = spec.add_texture()
    tex.name, tex.type = "hg_grid", mujoco.mjtTexture.mjTEXTURE_2D
    tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_CHECKER
    tex.rgb1, tex.rgb2 = [0.82, 0.82, 0.80], [0.66, 0.66, 0.64]
    tex.width = tex.height = 512
    mat = spec.add_material()
    mat.name, mat.texrepeat = "hg_floor", [0.5, 0.5]
    mat.texuniform = True
    textures = list(mat.textures)
    textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "hg_grid"
    mat.textures = textures
    floor.material = "hg_floor"
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
    light = spec.worldbody.add_light()
    light.name = "hg_light"
    light.pos = [0.0, -2.0, 5.0]
    light.dir = [0.0, 0.3, -1.0]
    light.castshadow = False
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL


def _in_subtree(body: Any, root: str) -> bool:
    b = body
    while b is not None and b.name != "world":
        if b.name == root:
            return True
        b = b.parent
    return False


class Simulator:
    """The robot on a floor with servo drives and sensors, compiled once, run many times.

    Args:
        robot: the loaded robot (its model is not modified; the scene is a copy).
        config: physics parameters (default: the robot file's ``[simulation]`` table).
        perturbations: the model changes of docs/method.md §17 (slope, masses, base CoM,
            drive gains) built into the scene; their pushes are ignored here (a run's
            pushes come with its :class:`SimOptions`).

    Attributes:
        model: the compiled scene; ``data``: its working :class:`mujoco.MjData`.
        nominal_model: the scene without the model perturbations (what the compliance
            feedforward knows of the robot, docs/method.md §7.10).
        settle_model: the scene with its free base damped against the world (used for
            the settling phase only, :data:`SETTLE_DAMPING`).
        actuated_joints: joints with a drive, the leg joints first (actuator order).
        perturbations: the model changes built into the scene (no pushes).
    """

    def __init__(
        self,
        robot: Robot,
        config: SimulationConfig | None = None,
        perturbations: Perturbations | None = None,
    ) -> None:
        self.robot = robot
        self.config = simulation_config(robot) if config is None else config
        self.perturbations = (perturbations or Perturbations()).model_part()
        spec = self._physics_spec()
        self._set_contacts(spec)
        _add_floor_look(spec, self._add_floor(spec))
        self.actuated_joints, self._hold = self._add_drives(spec)
        self.ft_sensor_names = self._add_sensors(spec)
        self.spec = spec
        self.model = self._compile(spec)
        self.nominal_model = (
            self.model if self.perturbations == Perturbations() else copy.copy(self.model)
        )
        self.perturbations.apply_to_model(
            self.model,
            self.model.body(robot.base_body).id,
            np.arange(1, self.model.nbody),  # every body but the world
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._sens = {
            m.sensor(i).name: (int(m.sensor_adr[i]), int(m.sensor_dim[i]))
            for i in range(m.nsensor)
        }
        self._nstate = mujoco.mj_stateSize(m, _STATE)
        self._time_slice = _state_slice(m, mujoco.mjtState.mjSTATE_TIME)
        self._qpos_slice = _state_slice(m, mujoco.mjtState.mjSTATE_QPOS)
        self._act_slice = _state_slice(m, mujoco.mjtState.mjSTATE_ACT)
        self.settle_model = self._settle_model()
        self._ft_to_sole = self._sensor_to_sole()
        self._gather = _SensorGather(self)

    # -- building ----------------------------------------------------------------------

    def _physics_spec(self) -> mujoco.MjSpec:
        """A copy of the robot's spec without its actuators, at the configured time step
        (gravity: the robot model's own)."""
        spec = self.robot.spec.copy()
        for act in list(spec.actuators):
            spec.delete(act)
        spec.option.timestep = self.config.timestep
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        return spec

    def _set_contacts(self, spec: mujoco.MjSpec) -> None:
        """Soles collide with the floor (and each other) with the pads' compliance; every
        other robot geom collides with the floor only, so that a fall is seen
        (``FallConfig.other_contact``)."""
        foot_bodies = {self.robot.legs[s].foot_body for s in SIDES}
        c = self.config.contact
        for g in spec.geoms:
            if any(_in_subtree(g.parent, f) for f in foot_bodies):
                if g.contype or g.conaffinity:
                    g.contype, g.conaffinity = _SOLE_BIT, _SOLE_BIT
                    g.solref = list(c.solref)
                    g.solimp = list(c.solimp)
                    g.friction = list(c.friction)
                    g.priority = _SOLE_PRIORITY
                    g.condim = _SOLE_CONDIM
            else:
                g.contype, g.conaffinity = _BODY_BIT, 0

    def _add_floor(self, spec: mujoco.MjSpec) -> Any:
        """The floor plane z = 0 (:data:`FLOOR`), colliding with every robot geom."""
        floor = spec.worldbody.add_geom()
        floor.name = FLOOR
        floor.type = mujoco.mjtGeom.mjGEOM_PLANE
        floor.size = [50.0, 50.0, 0.05]
        floor.contype = floor.conaffinity = _SOLE_BIT | _BODY_BIT
        floor.friction = list(self.config.contact.friction)
        return floor

    def _add_drives(self, spec: mujoco.MjSpec) -> tuple[tuple[str, ...], NDArray[np.float64]]:
        """Add servo drives: leg joints first, then every other hinge joint, held at its
        nominal angle; set the leg joints' armature from ``drive.armature`` (by role).
        Returns the actuated joints and the held angles [rad]."""
        m0 = self.robot.model
        legs = list(self.robot.joint_names)
        others = [
            m0.joint(j).name
            for j in range(m0.njnt)
            if m0.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and m0.joint(j).name not in legs
        ]
        actuated = tuple(legs + others)
        drive = self.perturbations.drive(self.config.drive)
        for name in actuated:
            add_drive(spec, name, drive)
        armature = drive.armature
        for leg in self.robot.legs.values():
            for name, role in zip(leg.joints, leg.roles, strict=True):
                if role in armature:
                    spec.joint(name).armature = armature[role]
        nominal = self.robot.nominal_qpos
        hold = np.array([nominal[m0.jnt_qposadr[m0.joint(j).id]] for j in others], dtype=float)
        return actuated, hold

    def _compile(self, spec: mujoco.MjSpec) -> mujoco.MjModel:
        try:
            return spec.compile()
        except Exception as exc:
            raise HarmonicGaitError(
                f"{self.robot.path}: cannot build the simulation scene: {exc}"
            ) from None

    def _settle_model(self) -> mujoco.MjModel:
        """The scene with viscous damping of its free base against the world, so that it
        comes to rest in its static equilibrium on the pads (damping does not move the
        equilibrium)."""
        settle = copy.copy(self.model)
        b = self.robot.base_dof_adr
        settle.dof_damping[b : b + 3] += SETTLE_DAMPING[0]
        settle.dof_damping[b + 3 : b + 6] += SETTLE_DAMPING[1]
        return settle

    def _add_sensors(self, spec: mujoco.MjSpec) -> dict[str, tuple[str, str]]:
        """Add the measurement sensors (module docstring); returns the names of each
        foot's force and torque sensors (the robot's own where it has them)."""
        robot = self.robot
        OBJ = mujoco.mjtObj
        SENS = mujoco.mjtSensor

        def add(
            name: str,
            typ: Any,
            objtype: Any = OBJ.mjOBJ_UNKNOWN,
            objname: str = "",
            reftype: Any = OBJ.mjOBJ_UNKNOWN,
            refname: str = "",
            intprm: tuple[int, ...] = (),
        ) -> None:
            s = spec.add_sensor()
            s.name, s.type, s.objtype, s.objname = name, typ, objtype, objname
            s.reftype, s.refname = reftype, refname
            if intprm:
                prm = np.zeros(len(s.intprm), dtype=np.int32)
                prm[: len(intprm)] = intprm
                s.intprm = prm

        # the robot's own foot force/torque sensors, if any (kept as they are)
        ft_sensor_names: dict[str, tuple[str, str]] = {}
        own: dict[str, dict[Any, str]] = {side: {} for side in SIDES}
        for s in spec.sensors:
            if s.type in (SENS.mjSENS_FORCE, SENS.mjSENS_TORQUE) and s.objtype == OBJ.mjOBJ_SITE:
                site = spec.site(s.objname)
                for side in SIDES:
                    if site is not None and _in_subtree(site.parent, robot.legs[side].foot_body):
                        own[side].setdefault(s.type, s.name)
        add("hg_clock", SENS.mjSENS_CLOCK)
        for side in SIDES:
            leg = robot.legs[side]
            site = f"hg_{side}_sole"
            add(
                f"hg_{side}_contact",
                SENS.mjSENS_CONTACT,
                OBJ.mjOBJ_XBODY,
                leg.foot_body,
                OBJ.mjOBJ_GEOM,
                FLOOR,
                (_CONTACT_DATA, _REDUCE_NETFORCE, _CONTACT_NUM),
            )
            add(f"hg_{side}_sole_pos", SENS.mjSENS_FRAMEPOS, OBJ.mjOBJ_SITE, site)
            add(f"hg_{side}_sole_quat", SENS.mjSENS_FRAMEQUAT, OBJ.mjOBJ_SITE, site)
            if SENS.mjSENS_FORCE in own[side] and SENS.mjSENS_TORQUE in own[side]:
                names = (own[side][SENS.mjSENS_FORCE], own[side][SENS.mjSENS_TORQUE])
            else:
                names = (f"hg_{side}_ft_force", f"hg_{side}_ft_torque")
                add(names[0], SENS.mjSENS_FORCE, OBJ.mjOBJ_SITE, site)
                add(names[1], SENS.mjSENS_TORQUE, OBJ.mjOBJ_SITE, site)
            ft_sensor_names[side] = names
        add(
            "hg_all_contact",
            SENS.mjSENS_CONTACT,
            OBJ.mjOBJ_XBODY,
            robot.base_body,
            OBJ.mjOBJ_GEOM,
            FLOOR,
            (_CONTACT_FOUND, _REDUCE_NETFORCE, _CONTACT_NUM),
        )
        add("hg_imu_rate", SENS.mjSENS_FRAMEANGVEL, OBJ.mjOBJ_XBODY, robot.base_body)
        add("hg_base_pos", SENS.mjSENS_FRAMEPOS, OBJ.mjOBJ_XBODY, robot.base_body)
        add("hg_base_quat", SENS.mjSENS_FRAMEQUAT, OBJ.mjOBJ_XBODY, robot.base_body)
        add("hg_com", SENS.mjSENS_SUBTREECOM, OBJ.mjOBJ_BODY, robot.base_body)
        for j in robot.joint_names:
            add(f"hg_q_{j}", SENS.mjSENS_JOINTPOS, OBJ.mjOBJ_JOINT, j)
        for j in robot.joint_names:
            add(f"hg_dq_{j}", SENS.mjSENS_JOINTVEL, OBJ.mjOBJ_JOINT, j)
        for j in robot.joint_names:
            add(f"hg_tau_{j}", SENS.mjSENS_ACTUATORFRC, OBJ.mjOBJ_ACTUATOR, j)
        return ft_sensor_names

    def sensor_columns(self, name: str, count: int = 1) -> slice:
        """Where sensor ``name`` (and the ``count - 1`` sensors after it) lies in a row of
        ``sensordata``."""
        adr, dim = self._sens[name]
        return slice(adr, adr + dim * count)

    def _block(self, sd: NDArray[np.float64], name: str, count: int = 1) -> NDArray[np.float64]:
        """Columns of sensor ``name`` (and the ``count - 1`` sensors after it)."""
        return sd[:, self.sensor_columns(name, count)]

    @property
    def state_size(self) -> int:
        """Length of the full physics state vector (``mujoco.mjtState.mjSTATE_FULLPHYSICS``)."""
        return self._nstate

    @property
    def time_slice(self) -> slice:
        """Where the time [s] lies in a state vector of :attr:`state_spec`."""
        return self._time_slice

    @property
    def state_spec(self) -> mujoco.mjtState:
        """The state components a run carries (for :func:`mujoco.mj_getState`)."""
        return _STATE

    def command(self, legs: NDArray[np.float64]) -> NDArray[np.float64]:
        """The drive command vector, shape (nu,): the leg angles ``legs`` [rad] (robot
        joint order) followed by the held nominal angles of every other joint."""
        return np.concatenate([legs, self._hold])

    # -- running -----------------------------------------------------------------------

    def controls(
        self, trajectory: JointTrajectory, t: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], int]:
        """Drive commands at the simulation times ``t`` [s], shape (len(t), nu), and the
        number of steps where the flow (velocity) limit acted (:func:`~.drives.slew_limit`)."""
        legs = hermite(trajectory.t, trajectory.joints, trajectory.joint_velocities, t)
        legs, hits = slew_limit(legs, self.config.timestep, self.config.drive.velocity_limit)
        if self._hold.size:
            hold = np.broadcast_to(self._hold, (t.shape[0], self._hold.size))
            return np.hstack([legs, hold]), hits
        return np.ascontiguousarray(legs), hits

    def initial_state(
        self, trajectory: JointTrajectory, u0: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Full physics state at the first frame: IK pose, at rest, drives at the command."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = trajectory.qpos(self.robot, 0)
        d.qvel[:] = 0.0
        if m.na:
            d.act[:] = u0
        d.ctrl[:] = u0
        mujoco.mj_forward(m, d)
        state = np.empty(self._nstate)
        mujoco.mj_getState(m, d, state, _STATE)
        return state

    def run(
        self,
        trajectory: JointTrajectory,
        *,
        frames: Frames | None = None,
        walk: ModulePlan | None = None,
        options: SimOptions | None = None,
        gait_name: str = "",
        ik_seconds: float = 0.0,
    ) -> SimulationResult:
        """Replay ``trajectory`` (settle, then walk) and measure it.

        Args:
            trajectory: joint trajectory of IK (docs/method.md §6).
            frames: the frames it was solved from (module, swing side, single support of
                each step); without them every step counts as steady double support.
            walk: the walk (module kinds and sole size, for the criteria).
            options: run options.
            gait_name: the gait's name for the result.
            ik_seconds: wall-clock seconds IK took, for the result.

        Raises:
            ConfigError: ``options.log_decimation`` < 1 or ``options.chunk_duration`` <= 0,
                or ``options.perturbations`` change the model otherwise than this scene.
        """
        opts = options or SimOptions()
        _check_options(opts)
        if opts.perturbations.model_part() != self.perturbations:
            raise ConfigError(
                "<library call>",
                "perturbations",
                opts.perturbations.model_part(),
                f"the simulator's {self.perturbations} (they are built into the scene: "
                "Simulator(robot, config, perturbations))",
            )
        t_wall = time.perf_counter()
        dt = self.config.timestep
        t0 = float(trajectory.t[0])
        duration = float(trajectory.t[-1] - trajectory.t[0])
        t_sim = t0 + dt * np.arange(math.floor(duration / dt + 1e-9) + 1, dtype=np.float64)
        commanded, dynamics = self._commanded(trajectory, frames, opts)
        ctrl, hits = self.controls(commanded, t_sim)
        plan = _Plan.build(trajectory, frames, t_sim)
        state, warm = self.settled_state(trajectory, ctrl[0])
        wrench = base_wrench(opts.perturbations.pushes, t_sim, dt)
        log = None
        if opts.stabiliser is None:
            series, fall = self._walk(state, warm, ctrl, plan, opts, duration, wrench)
        else:
            cfg = opts.stabiliser
            if opts.feedforward:  # the loop's gains on feedforward drives (§16.9)
                cfg = cfg.with_feedforward()
                opts = replace(opts, stabiliser=cfg)
            every = self._steps_per_tick(cfg)
            control = ControlPlan.build(  # the plan at the ticks only: steps 0, every, ...
                trajectory,
                frames,
                t_sim[::every],
                ctrl[::every, : len(self.robot.joint_names)],
                self.model,
                planned_cop=None
                if dynamics is None or frames is None
                else sole_cops(dynamics, frames),
            )
            series, fall, hits, log = self._walk_closed_loop(
                state, warm, ctrl, plan, control, cfg, opts, duration, wrench
            )
        return self._result(
            series,
            fall,
            opts,
            trajectory=trajectory,
            frames=frames,
            walk=walk,
            wall_time={"simulation": time.perf_counter() - t_wall, "ik": ik_seconds},
            gait_name=gait_name,
            velocity_limit_hits=hits,
            stabiliser_log=log,
        )

    def _commanded(
        self, trajectory: JointTrajectory, frames: Frames | None, opts: SimOptions
    ) -> tuple[JointTrajectory, PlannedDynamics | None]:
        """What the drives are commanded: the planned joints, or with ``opts.feedforward``
        the compliance-compensated commands (docs/method.md §7.10; nominal model and gain);
        and the planned motion's inverse dynamics when it was computed (``None``
        without the feedforward).

        Raises:
            ConfigError: feedforward without the frames (it needs the planned contacts).
        """
        if not opts.feedforward:
            return trajectory, None
        if frames is None:
            raise ConfigError(
                "<library call>",
                "frames",
                None,
                "the walk's frames with feedforward (the planned contacts split the load)",
            )
        return self.feedforward_commands(trajectory, frames)

    def feedforward_commands(
        self, trajectory: JointTrajectory, frames: Frames
    ) -> tuple[JointTrajectory, PlannedDynamics]:
        """The drive commands of ``trajectory`` with the compliance feedforward
        (docs/method.md §7.10): the planned motion's torques from :attr:`nominal_model`
        over the robot file's :math:`k_p`; and that inverse dynamics."""
        dynamics = planned_dynamics(self.nominal_model, self.robot, trajectory, frames)
        return compensated(trajectory, dynamics.torques, self.config.drive.kp), dynamics

    def settled_state(
        self, trajectory: JointTrajectory, u0: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """The state a walk starts from: the first frame's IK pose at rest, settled on the
        pads under the command ``u0`` (shape (nu,)), its clock at the trajectory's first
        time; and the contact solver's warm start (``None`` without settling)."""
        state, warm = self._settle(self.initial_state(trajectory, u0), u0)
        state[self._time_slice] = float(trajectory.t[0])
        return state, warm

    def _result(
        self,
        series: SimSeries,
        fall: FallEvent | None,
        opts: SimOptions,
        *,
        trajectory: JointTrajectory,
        frames: Frames | None,
        walk: ModulePlan | None,
        wall_time: dict[str, float],
        gait_name: str,
        velocity_limit_hits: int,
        stabiliser_log: StabiliserLog | None = None,
    ) -> SimulationResult:
        """The result of a walk measured as ``series`` (criteria of docs/method.md §8)."""
        duration = float(trajectory.t[-1] - trajectory.t[0])
        series = series.every(opts.log_decimation)
        # (a walk's frames end on its last pose, Walk.times, so a completed run covers it)
        end_time = fall.time if fall else duration
        crit = compute_criteria(
            series,
            walk=walk,
            end_time=end_time,
            torque_limit=self.config.drive.torque_limit,
            velocity_limit=self.config.drive.velocity_limit,
        )
        return SimulationResult(
            status="fell" if fall else "completed",
            fall=fall,
            series=series,
            criteria=crit,
            config=self.config,
            duration=duration,
            wall_time=wall_time,
            robot=self.robot.name,
            gait=gait_name,
            trajectory=trajectory,
            walk=walk,
            frames=frames,
            velocity_limit_hits=velocity_limit_hits,
            stabiliser=opts.stabiliser,
            sensor_noise=opts.sensor_noise if opts.stabiliser else None,
            sensor_latency=opts.sensor_latency if opts.stabiliser else 0,
            perturbations=opts.perturbations,
            feedforward=bool(opts.feedforward),
            cop_bound=_cop_bound_of(trajectory),
            stabiliser_log=stabiliser_log,
        )

    def measure_recording(
        self,
        recording: Recording,
        *,
        trajectory: JointTrajectory,
        frames: Frames | None = None,
        walk: ModulePlan | None = None,
        options: SimOptions | None = None,
        gait_name: str = "",
        ik_seconds: float = 0.0,
    ) -> SimulationResult:
        """Measure a run stepped outside :meth:`run` (the simulation playing the robot in
        real time, :mod:`harmonic_gait.realtime.asrobot`) exactly as :meth:`run` measures
        its rollout: same series, falls, criteria and summary.

        Args:
            recording: the steps, their sensors and commands.
            trajectory: the planned joint trajectory (the plan of the criteria, the
                planned base height and attitude of the fall checks).
            frames, walk, options, gait_name, ik_seconds: as :meth:`run`.
        """
        opts = options or SimOptions()
        _check_options(opts)
        t_sim = recording.sensordata[:, self.sensor_columns("hg_clock")][:, 0]
        plan = _Plan.build(trajectory, frames, t_sim)
        chunk = max(1, round(opts.chunk_duration / self.config.timestep))
        measured = _Measured()
        state0 = recording.state0
        for k in range(0, len(t_sim), chunk):
            rows = slice(k, k + chunk)
            st = recording.states[rows]
            part = self._measure(
                st, recording.sensordata[rows], state0, recording.ctrl[rows], plan, k, opts
            )
            if measured.take(*part, opts):
                break
            state0 = st[-1]
        return self._result(
            measured.series(self.robot.joint_names),
            measured.fall,
            opts,
            trajectory=trajectory,
            frames=frames,
            walk=walk,
            wall_time={"simulation": recording.wall_time, "ik": ik_seconds},
            gait_name=gait_name,
            velocity_limit_hits=recording.velocity_limit_hits,
        )

    def _settle(
        self, state: NDArray[np.float64], u0: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Hold the command ``u0`` for the settle time on :attr:`settle_model`; returns the
        settled state and the solver's warm start (``None`` without settling)."""
        n_settle = round(self.config.settle_time / self.config.timestep)
        if not n_settle:
            return state, None
        st, _ = mujoco.rollout.rollout(
            self.settle_model,
            self.data,
            state,
            np.broadcast_to(u0, (1, n_settle, self.model.nu)),
            nstep=n_settle,
        )
        return st[0, -1].copy(), self.data.qacc_warmstart.copy()

    def _walk(
        self,
        state: NDArray[np.float64],
        warm: NDArray[np.float64] | None,
        ctrl: NDArray[np.float64],
        plan: _Plan,
        opts: SimOptions,
        duration: float,
        base_wrench: NDArray[np.float64],
    ) -> tuple[SimSeries, FallEvent | None]:
        """Roll the controls ``ctrl`` out from ``state`` in chunks of
        ``opts.chunk_duration``, measuring each; the series (up to the first fall if
        ``opts.stop_on_fall``) and the first fall. ``duration`` [s] is for the progress.

        ``base_wrench`` (n_steps, 6) is the push on the base body at each step, world
        frame [N, N m] (:func:`~.perturbations.base_wrench`); when it is not all zero
        the rollout's control vector carries ``xfrc_applied`` too."""
        n_walk = ctrl.shape[0]
        control, control_spec = self._pushed_controls(ctrl, base_wrench)
        chunk = max(1, round(opts.chunk_duration / self.config.timestep))
        measured = _Measured()
        k = 0
        while k < n_walk:
            n = min(chunk, n_walk - k)
            st, sd = mujoco.rollout.rollout(
                self.model,
                self.data,
                state,
                control[None, k : k + n],
                control_spec=control_spec,
                nstep=n,
                initial_warmstart=warm,
            )
            part = self._measure(st[0], sd[0], state, ctrl[k : k + n], plan, k, opts)
            state = st[0, -1].copy()
            warm = self.data.qacc_warmstart.copy()
            if measured.take(*part, opts):
                break
            k += n
            if opts.progress is not None:
                opts.progress(float(plan.t[min(k, n_walk) - 1] - plan.t[0]), duration)
        return measured.series(self.robot.joint_names), measured.fall

    def _steps_per_tick(self, cfg: StabiliserConfig) -> int:
        """Time steps per control period of ``cfg``.

        Raises:
            ConfigError: the period is not a whole number of time steps.
        """
        dt = self.config.timestep
        every = round(1.0 / (cfg.rate * dt))
        if every < 1 or abs(every * cfg.rate * dt - 1.0) > 1e-9:
            raise ConfigError(
                str(self.robot.path),
                "stabiliser.rate",
                cfg.rate,
                f"a rate whose period is a whole number of time steps ({dt} s)",
            )
        return every

    def _walk_closed_loop(
        self,
        state: NDArray[np.float64],
        warm: NDArray[np.float64] | None,
        ctrl: NDArray[np.float64],
        plan: _Plan,
        control: ControlPlan,
        cfg: StabiliserConfig,
        opts: SimOptions,
        duration: float,
        wrench: NDArray[np.float64],
    ) -> tuple[SimSeries, FallEvent | None, int, StabiliserLog | None]:
        """The walk with the stabiliser ``cfg`` in the loop (docs/method.md §16.4).

        Every ``1 / rate`` (a tick, every ``e`` time steps) the stabiliser reads the
        sensors (:meth:`sensor_reading`, through the
        :class:`~harmonic_gait.control.sensors.SensorModel`) and the plan of that step
        (row ``k / e`` of ``control``, the plan at the ticks); its correction
        :math:`\\Delta q` is held until the next tick. The stretch of steps from a tick
        to the next is then stepped with one command array, the planned leg commands
        plus the held correction,

        .. math:: u_k = q^{plan}_k + \\Delta q, \\qquad k = i e, \\dots, (i + 1) e - 1,

        limited to the flow limit (§7.3, :func:`~.drives.slew_rows`) at the tick and on
        the steps after it as long as the limit acts (the plan itself is limited
        already). The physics steps one ``mj_step`` at a time. The sensors MuJoCo
        reports after a step are those of the state before it, so a reading is one time
        step old, as a real robot's bus delivers it. Row ``k`` of ``wrench`` (n, 6),
        world frame [N], [N m], is applied to the base body during step ``k``. Every
        step is recorded as the open-loop rollout records it (into buffers of one
        measured chunk), and measured and checked for falls every
        ``opts.chunk_duration`` by the same code. Returns the series, the first fall,
        the steps where the flow limit acted and the stabiliser's log of every tick up
        to the fall (§16.10; ``None`` when ``opts.stabiliser_log`` is off).
        """
        m, d = self.model, self.data
        dt = self.config.timestep
        # the stabiliser runs every `every` steps; its time step is 1 / rate
        every = self._steps_per_tick(cfg)
        stab = Stabiliser(self.robot, cfg)
        n_legs = len(self.robot.joint_names)
        sensors = SensorModel(
            n_legs, noise=opts.sensor_noise, latency=opts.sensor_latency, seed=opts.sensor_seed
        )
        tick = PlanTick.empty(n_legs)
        recorder = (
            StabiliserRecorder(
                -(-ctrl.shape[0] // every), self.robot.joint_names, cfg.contact_force
            )
            if opts.stabiliser_log
            else None
        )
        noisy = opts.sensor_noise is not None or opts.sensor_latency > 0
        n_walk = ctrl.shape[0]
        chunk = max(1, round(opts.chunk_duration / dt))
        # one measured chunk of steps, recorded in buffers reused chunk after chunk
        # (the measured series are copies): rows stay in cache, no walk-long arrays
        sd_log = np.empty((chunk, m.nsensordata))
        st_log = np.empty((chunk, self._nstate))
        commands = np.empty((chunk, n_legs))
        mujoco.mj_setState(m, d, state, _STATE)
        if warm is not None:
            d.qacc_warmstart[:] = warm
        mujoco.mj_forward(m, d)  # the sensors of the first state
        du_max = self.config.drive.velocity_limit * dt
        u_prev = ctrl[0, :n_legs].copy()
        work = np.empty(n_legs)
        corr = np.zeros(n_legs)
        legs = ctrl[:, :n_legs]
        base = self.robot.base_body_id
        pushed = bool(wrench.any())
        sensordata, d_ctrl, push_row = d.sensordata, d.ctrl, d.xfrc_applied[base]
        d_ctrl[:] = ctrl[0]  # the held joints keep their command
        drive = d_ctrl[:n_legs]
        step, get_state, gather = mujoco.mj_step, mujoco.mj_getState, self._gather
        lagging = False
        measured = _Measured()
        hits, k0 = 0, 0
        state0 = state.copy()
        k = 0
        while k < n_walk:
            # a stretch: from step k to the next tick or the end of the measured chunk
            end = min(k + every - k % every, k0 + chunk, n_walk)
            tick_now = k % every == 0
            if tick_now:
                reading = gather.read(sensordata)
                control.fill(tick, k // every)
                seen = sensors.apply(reading) if noisy else reading
                corr = stab.update(seen, tick)
                if recorder is not None:
                    recorder.record(tick.t, stab, seen)
            # the plan moves every step, the correction is held between ticks
            rows = commands[k - k0 : end - k0]
            np.add(legs[k:end], corr, out=rows)
            if tick_now or lagging:  # only a tick can jump: limit it to the flow (§7.3)
                n_hit, lagging = slew_rows(rows, u_prev, du_max, work)
                hits += n_hit
            for j in range(k - k0, end - k0):
                drive[:] = commands[j]
                if pushed:
                    push_row[:] = wrench[k0 + j]
                step(m, d)
                sd_log[j] = sensordata
                get_state(m, d, st_log[j], _STATE)
            u_prev[:] = rows[-1]
            k = end
            if k - k0 == chunk or k == n_walk:
                n = k - k0
                part = self._measure(st_log[:n], sd_log[:n], state0, commands[:n], plan, k0, opts)
                state0 = st_log[n - 1].copy()
                if measured.take(*part, opts):
                    break
                k0 = k
                if opts.progress is not None:
                    opts.progress(float(plan.t[k - 1] - plan.t[0]), duration)
        if pushed:
            push_row[:] = 0.0
        log = None if recorder is None else recorder.log()
        return measured.series(self.robot.joint_names), measured.fall, hits, log

    def _sensor_to_sole(self) -> NDArray[np.float64] | None:
        """Rotation of each foot's force-torque sensor frame into its sole frame, (2, 3, 3)
        (``None`` when they coincide, as on the laboratory biped): the fixed mounting
        rotation a robot's sensor driver applies."""
        d = mujoco.MjData(self.model)
        d.qpos[:] = self.robot.nominal_qpos
        mujoco.mj_kinematics(self.model, d)
        out = np.empty((2, 3, 3))
        for i, side in enumerate(SIDES):
            sensor = self.model.sensor(self.ft_sensor_names[side][0])
            site = int(sensor.objid[0])
            sole = self.robot.legs[side].sole_site_id
            out[i] = d.site_xmat[sole].reshape(3, 3).T @ d.site_xmat[site].reshape(3, 3)
        return None if np.allclose(out, np.eye(3), atol=1e-12) else out

    def sensor_reading(
        self, reading: SensorReading, sensordata: NDArray[np.float64]
    ) -> SensorReading:
        """Fill ``reading`` with what the robot's sensors report in ``sensordata`` (one row
        of ``data.sensordata``): the foot force-torque sensors as the ground reaction on
        the foot in the sole frame (minus MuJoCo's reading, §7.6), the IMU (the base
        body's attitude against gravity — the level frame, which is the world's unless a
        slope turned gravity (docs/method.md §17) — and its gyro) and the leg encoders.
        Nothing else of the simulator reaches the stabiliser."""
        fast = self._gather.read(sensordata)
        if reading is not fast:
            reading.copy_from(fast)
        return reading

    def _pushed_controls(
        self, ctrl: NDArray[np.float64], wrench: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], int]:
        """The rollout's control array and its ``control_spec``: the drive commands alone
        when nothing pushes, else the commands and every body's ``xfrc_applied`` (zero but
        on the base body's row)."""
        if not wrench.any():
            return ctrl, int(mujoco.mjtState.mjSTATE_CTRL)
        m = self.model
        spec = int(_PUSHED_CONTROL)
        xfrc = _state_slice(m, mujoco.mjtState.mjSTATE_XFRC_APPLIED, spec)
        control = np.zeros((ctrl.shape[0], mujoco.mj_stateSize(m, spec)))
        control[:, _state_slice(m, mujoco.mjtState.mjSTATE_CTRL, spec)] = ctrl
        base = xfrc.start + WRENCH_SIZE * m.body(self.robot.base_body).id
        control[:, base : base + WRENCH_SIZE] = wrench
        return control, spec

    def foot_wrenches(self, sensordata: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Ground reaction on each foot from rows of ``sensordata`` (module docstring).

        Returns a dict of arrays (feet index 0 = left, 1 = right): ``force`` and ``moment``
        about the sole centre in the foot frame [N], [N m], shape (n, 2, 3); ``found``:
        number of foot-floor contacts, (n, 2); ``sole_position`` (n, 2, 3) and
        ``sole_rotation`` (n, 2, 3, 3) of the sole frames; ``total_force`` and
        ``total_moment``: the ground wrench on the robot about the world origin, (n, 3).
        """
        CON = mujoco.mjtConDataField
        sd = np.atleast_2d(sensordata)
        n = sd.shape[0]
        out = {
            "force": np.empty((n, 2, 3)),
            "moment": np.empty((n, 2, 3)),
            "found": np.empty((n, 2)),
            "sole_position": np.empty((n, 2, 3)),
            "sole_rotation": np.empty((n, 2, 3, 3)),
            "total_force": np.zeros((n, 3)),
            "total_moment": np.zeros((n, 3)),
        }
        for i, side in enumerate(SIDES):
            cs = self._block(sd, f"hg_{side}_contact")
            found = cs[:, _CONTACT_COLUMNS[CON.mjCONDATA_FOUND]][:, 0]
            has = (found > 0)[:, None]
            fw = np.where(
                has, -cs[:, _CONTACT_COLUMNS[CON.mjCONDATA_FORCE]], 0.0
            )  # ground on foot
            tw = np.where(has, -cs[:, _CONTACT_COLUMNS[CON.mjCONDATA_TORQUE]], 0.0)
            p = np.where(has, cs[:, _CONTACT_COLUMNS[CON.mjCONDATA_POS]], 0.0)
            c = self._block(sd, f"hg_{side}_sole_pos")
            R = _quat_to_mat(self._block(sd, f"hg_{side}_sole_quat"))
            mc = tw + np.cross(p - c, fw)
            out["force"][:, i] = np.einsum("nji,nj->ni", R, fw)
            out["moment"][:, i] = np.einsum("nji,nj->ni", R, mc)
            out["found"][:, i] = found
            out["sole_position"][:, i] = c
            out["sole_rotation"][:, i] = R
            out["total_force"] += fw
            out["total_moment"] += tw + np.cross(p, fw)
        return out

    def _measure(
        self,
        st: NDArray[np.float64],
        sd: NDArray[np.float64],
        state0: NDArray[np.float64],
        ctrl: NDArray[np.float64],
        plan: _Plan,
        k0: int,
        opts: SimOptions,
    ) -> tuple[SimSeries, FallEvent | None]:
        """Derived measurements of one chunk and the first fall in it (module docstring).

        Sensor row ``i`` is computed by ``mj_step`` before it integrates, i.e. at the state
        *before* step ``i`` (its clock reads that time); state row ``i`` is after it.
        """
        wrenches = self.foot_wrenches(sd)
        rows = slice(k0, k0 + sd.shape[0])
        n_legs = len(self.robot.joint_names)
        series = SimSeries(
            t=self._block(sd, "hg_clock")[:, 0].copy(),
            module=plan.module[rows],
            swing_side=plan.swing_side[rows],
            single_support=plan.single_support[rows],
            **_foot_measurements(wrenches, opts.contact_threshold),
            **self._body_measurements(sd),
            command=ctrl[:, :n_legs].copy(),
            drive_command=self._drive_commands(st, state0, ctrl),
            qpos=self._before_each_step(st, state0, self._qpos_slice),
            joint_names=self.robot.joint_names,
        )
        other = self._block(sd, "hg_all_contact")[:, 0] - wrenches["found"].sum(axis=1)
        return series, self._first_fall(series, other, plan, rows)

    def _body_measurements(self, sd: NDArray[np.float64]) -> dict[str, NDArray[Any]]:
        """Force-torque sensors, base, CoM and leg-joint series from sensor rows ``sd``."""
        first, n_legs = self.robot.joint_names[0], len(self.robot.joint_names)
        base_q = self._block(sd, "hg_base_quat").copy()
        ft = {
            key: np.stack([self._block(sd, self.ft_sensor_names[s][i]) for s in SIDES], axis=1)
            for i, key in enumerate(("ft_force", "ft_torque"))
        }
        return {
            **ft,
            "base_position": self._block(sd, "hg_base_pos").copy(),
            "base_quaternion": base_q,
            "base_rpy": _quat_to_rpy(base_q),
            "com": self._block(sd, "hg_com").copy(),
            "joints": self._block(sd, f"hg_q_{first}", n_legs).copy(),
            "joint_velocities": self._block(sd, f"hg_dq_{first}", n_legs).copy(),
            "torque": self._block(sd, f"hg_tau_{first}", n_legs).copy(),
        }

    def _before_each_step(
        self, st: NDArray[np.float64], state0: NDArray[np.float64], part: slice
    ) -> NDArray[np.float64]:
        """``part`` of the state before each step of a chunk that started at ``state0``
        (the time of each sensor row)."""
        return np.vstack([state0[None, part], st[:-1, part]])

    def _drive_commands(
        self, st: NDArray[np.float64], state0: NDArray[np.float64], ctrl: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The lagged leg commands inside the drives at the time of each sensor row (the
        command itself for drives without a lag)."""
        n_legs = len(self.robot.joint_names)
        if not self.model.na:
            return ctrl[:, :n_legs].copy()
        legs = slice(self._act_slice.start, self._act_slice.start + n_legs)
        return self._before_each_step(st, state0, legs)

    def _first_fall(
        self, series: SimSeries, other_contacts: NDArray[np.float64], plan: _Plan, rows: slice
    ) -> FallEvent | None:
        """The first step of a chunk where the base dropped, tilted or touched the floor
        with a body other than a foot (``other_contacts`` per step), by the fall limits."""
        fc = self.config.fall
        drop = plan.base_z[rows] - series.base_position[:, 2]
        up = _quat_to_mat(series.base_quaternion)[:, :, 2]
        tilt = np.arccos(np.clip(np.einsum("ni,ni->n", up, plan.base_up[rows]), -1.0, 1.0))
        bad = np.stack(
            [drop > fc.base_drop, tilt > fc.tilt, (other_contacts > 0) & fc.other_contact], axis=1
        )
        failing = np.flatnonzero(bad.any(axis=1))
        if not failing.size:
            return None
        r = int(failing[0])
        cause = _FALL_CAUSES[int(np.argmax(bad[r]))]
        if cause == "base_drop":
            detail = f"base {drop[r]:.3f} m below its planned height (limit {fc.base_drop} m)"
        elif cause == "tilt":
            detail = (
                f"base tilted {tilt[r]:.3f} rad from its planned attitude (limit {fc.tilt} rad)"
            )
        else:
            detail = f"{int(other_contacts[r])} contact(s) between the floor and a body other than a foot"
        return FallEvent(time=float(series.t[r]), cause=cause, detail=detail)


@dataclass
class Recording:
    """A run stepped one :func:`mujoco.mj_step` at a time (by a caller that decides each
    command on the spot), for :meth:`Simulator.measure_recording`.

    Row ``i`` of every array belongs to step ``i``, as in a rollout: ``sensordata`` is
    what that step's sensors read (the state before it integrates; its ``hg_clock``
    column is the walk time in [s]), ``states`` the full physics state after it
    (:attr:`Simulator.state_spec`), ``ctrl`` the command it ran with (nu,).

    Attributes:
        state0: the state before the first step.
        states: (n, state_size).
        sensordata: (n, nsensordata).
        ctrl: (n, nu).
        wall_time: wall-clock seconds the run took.
        velocity_limit_hits: steps where the command's rate was limited.
    """

    state0: NDArray[np.float64]
    states: NDArray[np.float64]
    sensordata: NDArray[np.float64]
    ctrl: NDArray[np.float64]
    wall_time: float
    velocity_limit_hits: int = 0


class _Measured:
    """The measured chunks of a run and its first fall (up to which it is kept)."""

    def __init__(self) -> None:
        self.parts: list[SimSeries] = []
        self.fall: FallEvent | None = None

    def take(self, series: SimSeries, event: FallEvent | None, opts: SimOptions) -> bool:
        """Keep a chunk; ``True`` when the run ends here (a fall with ``stop_on_fall``)."""
        if self.fall is None:
            self.fall = event
        if self.fall is not None and opts.stop_on_fall:
            end = int(np.searchsorted(series.t, self.fall.time, side="right"))
            self.parts.append(series.head(end))
            return True
        self.parts.append(series)
        return False

    def series(self, joint_names: tuple[str, ...]) -> SimSeries:
        return SimSeries.concatenate(self.parts, joint_names)


def _foot_measurements(
    wrenches: dict[str, NDArray[np.float64]], contact_threshold: float
) -> dict[str, NDArray[Any]]:
    """Foot series of :class:`SimSeries` from :meth:`Simulator.foot_wrenches`: forces,
    moments, contact (normal force above ``contact_threshold`` [N]), centres of pressure
    (foot and world frame, NaN out of contact) and the whole-robot ZMP (NaN when the
    normal force is below the threshold), module docstring."""
    force, moment = wrenches["force"], wrenches["moment"]
    sole, R = wrenches["sole_position"], wrenches["sole_rotation"]
    n = force.shape[0]
    contact = force[:, :, 2] > contact_threshold
    with np.errstate(divide="ignore", invalid="ignore"):
        cop = np.stack([-moment[:, :, 1], moment[:, :, 0]], axis=-1) / force[:, :, 2:3]
        cop[~contact] = np.nan
        fz = wrenches["total_force"][:, 2]
        total_moment = wrenches["total_moment"]
        zmp = np.stack([-total_moment[:, 1], total_moment[:, 0]], axis=-1)
        zmp /= fz[:, None]
        zmp[fz <= contact_threshold] = np.nan
    cop3 = np.concatenate([np.nan_to_num(cop), np.zeros((n, 2, 1))], axis=-1)
    cop_world = (sole + np.einsum("nfij,nfj->nfi", R, cop3))[:, :, :2]
    cop_world[~contact] = np.nan
    return {
        "foot_force": force,
        "foot_moment": moment,
        "cop": cop,
        "cop_world": cop_world,
        "sole_position": sole.copy(),
        "contact": contact,
        "zmp": zmp,
    }


def _check_options(opts: SimOptions) -> None:
    """Raise :class:`ConfigError` for run options out of range."""
    if opts.log_decimation < 1:
        raise ConfigError("<library call>", "log_decimation", opts.log_decimation, ">= 1")
    check_seconds("chunk_duration", opts.chunk_duration)


@dataclass
class _Plan:
    """Planned quantities at every simulation step (times ``t`` in [s])."""

    t: NDArray[np.float64]
    module: NDArray[np.int64]
    swing_side: NDArray[np.int64]
    single_support: NDArray[np.bool_]
    base_z: NDArray[np.float64]
    base_up: NDArray[np.float64]

    @classmethod
    def build(
        cls, trajectory: JointTrajectory, frames: Frames | None, t: NDArray[np.float64]
    ) -> _Plan:
        tf = trajectory.t
        i = np.clip(np.searchsorted(tf, t + 1e-9, side="right") - 1, 0, len(tf) - 1)
        base_z = np.interp(t, tf, trajectory.base_position[:, 2])
        up_f = _quat_to_mat(trajectory.base_quaternion)[:, :, 2]
        up = np.stack([np.interp(t, tf, up_f[:, k]) for k in range(3)], axis=1)
        up /= np.linalg.norm(up, axis=1, keepdims=True)
        n = t.shape[0]
        if frames is None:
            module = np.zeros(n, dtype=np.int64)
            side = np.ones(n, dtype=np.int64)
            single = np.zeros(n, dtype=bool)
        else:
            if len(frames) != len(tf):
                raise ConfigError(
                    "<library call>",
                    "frames",
                    len(frames),
                    f"{len(tf)} frames (one per trajectory sample)",
                )
            module = frames.module[i].astype(np.int64)
            side = frames.swing_side[i].astype(np.int64)
            single = frames.single_support[i]
        return cls(
            t=t, module=module, swing_side=side, single_support=single, base_z=base_z, base_up=up
        )


@dataclass
class ControlPlan:
    """What the stabiliser reads of the plan at every simulation step (docs/method.md §16).

    Attributes:
        joints: planned leg commands [rad], (n, j).
        base_quaternion: planned base attitude (w, x, y, z), (n, 4).
        base_angular_velocity: its rate in the base frame [rad/s], (n, 3).
        contact: feet planned on the ground, (n, 2).
        cop: planned CoP of each foot in its sole frame [m], (n, 2, 2): in single support
            the cart-table ZMP of the planned CoM (§9.1) under the support foot, in double
            support the sole centres; or, given ``planned_cop`` (with the compliance
            feedforward, the CoPs of its inverse dynamics, §7.10), those.
        swing_offset: planned swing-sole centre in the support sole's frame (x, y) and its
            height above the support sole (z) [m], (n, 3).
    """

    joints: NDArray[np.float64]
    base_quaternion: NDArray[np.float64]
    base_angular_velocity: NDArray[np.float64]
    contact: NDArray[np.bool_]
    cop: NDArray[np.float64]
    swing_offset: NDArray[np.float64]
    t: NDArray[np.float64]

    @classmethod
    def build(
        cls,
        trajectory: JointTrajectory,
        frames: Frames | None,
        t: NDArray[np.float64],
        joints: NDArray[np.float64],
        model: mujoco.MjModel,
        planned_cop: NDArray[np.float64] | None = None,
    ) -> ControlPlan:
        from scipy.spatial.transform import Slerp

        tf = trajectory.t
        rot = Rotation.from_quat(trajectory.base_quaternion, scalar_first=True)
        tc = np.clip(t, tf[0], tf[-1])
        if len(tf) > 1:
            att = Slerp(tf, rot)(tc)
            rate_f = (rot[:-1].inv() * rot[1:]).as_rotvec() / np.diff(tf)[:, None]
            rate_f = np.vstack([rate_f, rate_f[-1:]])
        else:
            att = Rotation.concatenate([rot[0]] * len(t))
            rate_f = np.zeros((1, 3))
        i = np.clip(np.searchsorted(tf, t + 1e-9, side="right") - 1, 0, len(tf) - 1)
        quat = att.as_quat(scalar_first=True)
        n = t.shape[0]
        contact = np.ones((n, 2), dtype=bool)
        cop = np.zeros((n, 2, 2))
        offset = np.zeros((n, 3))
        if frames is not None:
            acc = frames.acceleration
            lift = frames.swing_foot[:, 2] - frames.support[:, 2]
            contact_f, cop_f = planned_support(
                frames.com[:, :2],
                np.stack([acc[:, INDEX["com_x"]], acc[:, INDEX["com_y"]]], axis=1),
                float(frames.com_z),
                float(np.linalg.norm(model.opt.gravity)),
                frames.support,
                lift,
                frames.swing_side,
            )
            if planned_cop is not None:
                cop_f = planned_cop
            contact, cop = contact_f[i], cop_f[i]
            offset = np.column_stack(
                [in_support_frame(frames.support, frames.swing_foot[:, :2]), lift]
            )[i]
        return cls(
            joints=joints,
            base_quaternion=quat,
            base_angular_velocity=rate_f[i],
            contact=contact,
            cop=cop,
            swing_offset=offset,
            t=t,
        )

    def fill(self, tick: PlanTick, k: int) -> PlanTick:
        """Write step ``k`` of the plan into ``tick``."""
        tick.t = float(self.t[k])
        tick.joints[...] = self.joints[k]
        tick.base_quaternion[...] = self.base_quaternion[k]
        tick.base_angular_velocity[...] = self.base_angular_velocity[k]
        tick.contact[...] = self.contact[k]
        tick.cop[...] = self.cop[k]
        tick.swing_offset[...] = self.swing_offset[k]
        return tick


class _SensorGather:
    """The robot's sensors out of a ``sensordata`` row in a few C calls (the closed loop's
    per-tick path): one gather into a flat buffer whose slices are the arrays of
    :attr:`reading` (:meth:`Simulator.sensor_reading`)."""

    def __init__(self, sim: Simulator) -> None:
        sens, n_legs = sim._sens, len(sim.robot.joint_names)

        def cols(name: str, n: int) -> list[int]:
            return list(range(sens[name][0], sens[name][0] + n))

        ft = sim.ft_sensor_names
        idx = [c for side in SIDES for c in cols(ft[side][0], 3)]
        idx += [c for side in SIDES for c in cols(ft[side][1], 3)]
        idx += cols("hg_base_quat", 4) + cols("hg_imu_rate", 3)
        idx += cols(f"hg_q_{sim.robot.joint_names[0]}", n_legs) + cols("hg_clock", 1)
        self.idx = np.array(idx, dtype=np.intp)
        self.buf = np.zeros(len(idx))
        b = self.buf
        self.ft = b[0:12]
        self.q_world, self.rate_world = b[12:16], b[16:19]
        self.clock = 19 + n_legs
        self.to_sole = sim._ft_to_sole
        self.level = _level_frame(sim.model.opt.gravity)
        self.reading = SensorReading(
            foot_force=b[0:6].reshape(2, 3),
            foot_torque=b[6:12].reshape(2, 3),
            # on level ground the IMU's attitude is the base's: the gathered one itself
            imu_quaternion=self.q_world if self.level is None else np.array([1.0, 0, 0, 0]),
            imu_angular_velocity=np.zeros(3),
            joints=b[19 : 19 + n_legs],
        )
        self.conj = np.zeros(4)

    def read(self, sensordata: NDArray[np.float64]) -> SensorReading:
        """The reading of ``sensordata`` (the same object every call)."""
        r, b, ft = self.reading, self.buf, self.ft
        sensordata.take(self.idx, out=b)
        np.negative(ft, out=ft)  # minus MuJoCo's reading: ground on the foot
        if self.to_sole is not None:
            r.foot_force[...] = np.einsum("fij,fj->fi", self.to_sole, r.foot_force)
            r.foot_torque[...] = np.einsum("fij,fj->fi", self.to_sole, r.foot_torque)
        mujoco.mju_negQuat(self.conj, self.q_world)  # world rate -> base frame, as a gyro
        mujoco.mju_rotVecQuat(r.imu_angular_velocity, self.rate_world, self.conj)
        if self.level is not None:  # an IMU's attitude is against gravity: the level frame
            mujoco.mju_mulQuat(r.imu_quaternion, self.level, self.q_world)
        r.t = float(b[self.clock])
        return r


def _level_frame(gravity: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The quaternion that turns world vectors into the level frame (z against
    ``gravity``), or ``None`` when gravity points along -z (the level frame is the world)."""
    down = np.asarray(gravity, dtype=float) / np.linalg.norm(gravity)
    if np.allclose(down, (0.0, 0.0, -1.0), atol=1e-12):
        return None
    q = np.empty(4)
    mujoco.mju_quatZ2Vec(q, -down)  # level -> world: the level z is the world's `up`
    mujoco.mju_negQuat(q, q)
    return q


def _quat_to_mat(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices of quaternions (w, x, y, z), shape (n, 4) -> (n, 3, 3)."""
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


def _quat_to_rpy(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Roll, pitch, yaw (``R = Rz Ry Rx``, method Conventions) of quaternions, (n, 4) -> (n, 3)."""
    return rpy_from_rotation(_quat_to_mat(q))


# ---------------------------------------------------------------------------------------
# one call
# ---------------------------------------------------------------------------------------


def standing_trajectory(robot: Robot, duration: float, rate: float = 100.0) -> JointTrajectory:
    """The nominal standing pose held for ``duration`` [s] (frames at ``rate`` [Hz])."""
    from harmonic_gait.robot.ik import JointTrajectory

    n = math.floor(duration * rate + 1e-9) + 1
    q = robot.nominal_qpos
    a = robot.base_qpos_adr
    return JointTrajectory(
        t=np.arange(n) / rate,
        base_position=np.tile(q[a : a + 3], (n, 1)),
        base_quaternion=np.tile(q[a + 3 : a + 7], (n, 1)),
        joints=np.tile(robot.joints_of(q), (n, 1)),
        joint_velocities=np.zeros((n, len(robot.joint_names))),
        joint_names=robot.joint_names,
        iterations=np.zeros(n, dtype=np.int64),
        residual=np.zeros(n),
        method=("nominal",) * n,
        robot=robot.name,
    )


def _as_robot(robot: Robot | str | Path | None) -> Robot:
    return robot if isinstance(robot, Robot) else load_robot(robot)


def simulate_trajectory(
    trajectory: JointTrajectory,
    robot: Robot | str | Path | None = None,
    *,
    frames: Frames | None = None,
    walk: ModulePlan | None = None,
    options: SimOptions | None = None,
) -> SimulationResult:
    """Replay a joint trajectory on the detailed model (see :class:`Simulator`)."""
    opts = options or SimOptions()
    sim = Simulator(_as_robot(robot), opts.config, opts.perturbations)
    return sim.run(trajectory, frames=frames, walk=walk, options=opts)


def stabilised_options(
    robot: Robot,
    *,
    stabiliser: bool = True,
    sensor_noise: float = 0.0,
    sensor_latency: int = 0,
    sensor_seed: int = 0,
    **options: Any,
) -> SimOptions:
    """Run options with the robot file's ``[stabiliser]`` table in the loop (docs/method.md
    §16), or open loop when ``stabiliser`` is false: what ``hgait simulate --stabiliser``
    and the main job use.

    Args:
        robot: the robot whose ``[stabiliser]`` table to use.
        stabiliser: close the loop.
        sensor_noise: noise of the sensors as a multiple of
            :data:`~harmonic_gait.control.sensors.TYPICAL_NOISE` (0: exact).
        sensor_latency: delay of the sensors in control ticks.
        sensor_seed: seed of the noise.
        **options: any other :class:`SimOptions` field.

    Raises:
        ConfigError: an invalid ``[stabiliser]`` table, noise or latency below 0, or
            noise or latency asked for open loop (it reads no sensor).
    """
    if not (math.isfinite(sensor_noise) and sensor_noise >= 0.0):
        raise ConfigError("<library call>", "sensor_noise", sensor_noise, "a finite number >= 0")
    if sensor_latency < 0:
        raise ConfigError("<library call>", "sensor_latency", sensor_latency, "an integer >= 0")
    if not stabiliser:
        if sensor_noise or sensor_latency:
            raise ConfigError(
                "<library call>",
                "sensor_noise" if sensor_noise else "sensor_latency",
                sensor_noise or sensor_latency,
                "only with the stabiliser (the open loop reads no sensor)",
            )
        return SimOptions(**options)
    return SimOptions(
        stabiliser=stabiliser_config(robot),
        sensor_noise=TYPICAL_NOISE.scaled(sensor_noise) if sensor_noise else None,
        sensor_latency=sensor_latency,
        sensor_seed=sensor_seed,
        **options,
    )


def simulate_walk(
    gait_or_walk: Gait | Walk,
    robot: Robot | str | Path | None = None,
    *,
    steps: int | None = None,
    options: SimOptions | None = None,
    simulator: Simulator | None = None,
) -> SimulationResult:
    """Plan (if given a gait), solve IK and simulate a walk: the one call of docs/method.md §7.

    Args:
        gait_or_walk: a validated gait (planned with ``steps`` steady steps) or a walk.
        robot: a loaded robot, a robot file, or ``None`` for the laboratory biped.
        steps: steady steps when planning from a gait (default: the gait's).
        options: run options (physics from the robot file unless ``options.config``;
            the gait's ``feedforward`` unless ``options.feedforward`` is set; the CoM
            planned through the dynamics filter when ``options.cop_bound`` is set).
        simulator: a prebuilt :class:`Simulator` to reuse in a loop (its robot and
            config win over ``robot`` and ``options.config``; its model perturbations must
            be ``options.perturbations`` without the pushes).

    Raises:
        UnreachablePoseError: IK cannot reach a frame (the trial is infeasible).
        ConfigError, GaitError: the gait cannot be planned.
    """
    opts = options or SimOptions()
    sim = simulator or Simulator(_as_robot(robot), opts.config, opts.perturbations)
    planned = plan_trajectory(
        gait_or_walk,
        sim.robot,
        steps=steps,
        rate=opts.rate,
        cop_bound=opts.cop_bound,
        model=sim.nominal_model,
    )
    if opts.feedforward is None:
        opts = replace(opts, feedforward=bool(planned.walk.gait.gait.feedforward))
    return sim.run(
        planned.trajectory,
        frames=planned.frames,
        walk=planned.walk,
        options=opts,
        gait_name=planned.walk.gait.gait.name,
        ik_seconds=planned.ik_seconds,
    )


@dataclass(frozen=True)
class PlannedWalk:
    """A walk, its frames and its joint trajectory: what a simulation replays.

    Attributes:
        walk: the planned walk.
        frames: its frames at the simulation's frame rate.
        trajectory: the whole-body IK of the frames (docs/method.md §6).
        ik_seconds: wall-clock seconds IK took.
    """

    walk: Walk
    frames: Frames
    trajectory: JointTrajectory
    ik_seconds: float


def plan_trajectory(
    gait_or_walk: Gait | Walk,
    robot: Robot,
    *,
    steps: int | None = None,
    rate: float | None = None,
    cop_bound: float | None = None,
    model: mujoco.MjModel | None = None,
) -> PlannedWalk:
    """Plan (if given a gait) and solve IK of a walk on ``robot`` (docs/method.md §6).

    Args:
        gait_or_walk: a validated gait (planned with ``steps`` steady steps) or a walk.
        robot: the loaded robot.
        steps: steady steps when planning from a gait (default: the gait's).
        rate: frame rate in [Hz] (default: the gait's).
        cop_bound: run the dynamics filter with this bound in [m] (docs/method.md §7.11):
            the frames and trajectory returned are the filtered ones.
        model: the model of the filter's inverse dynamics (default: the robot's own; a
            :class:`Simulator`'s ``nominal_model`` to match its feedforward).

    Raises:
        UnreachablePoseError: IK cannot reach a frame.
        ConfigError, GaitError: the gait cannot be planned; ``cop_bound`` not > 0.
    """
    from harmonic_gait.gait.walk import Walk, plan_walk
    from harmonic_gait.robot.ik import WholeBodyIK

    walk = gait_or_walk if isinstance(gait_or_walk, Walk) else plan_walk(gait_or_walk, steps)
    frames = walk.frames(rate)
    t_ik = time.perf_counter()
    k_h = walk.gait.gait.k_h
    trajectory = WholeBodyIK(robot).solve_frames(frames, k_h)
    if cop_bound is not None:
        filtered = filter_cop(
            robot.model if model is None else model, robot, frames, trajectory, k_h, cop_bound
        )
        frames, trajectory = filtered.frames, filtered.trajectory
    return PlannedWalk(walk, frames, trajectory, time.perf_counter() - t_ik)


def _cop_bound_of(trajectory: JointTrajectory) -> float | None:
    """The dynamics filter's bound a trajectory was planned with, [m] (``None``: none)."""
    bound = trajectory.meta.get("cop_bound")
    return float(bound) if isinstance(bound, float | int) else None


__all__ = [
    "FLOOR",
    "FallEvent",
    "PlannedWalk",
    "Recording",
    "SimOptions",
    "SimSeries",
    "SimulationResult",
    "Simulator",
    "plan_trajectory",
    "simulate_trajectory",
    "simulate_walk",
    "simulation_config",
    "stabilised_options",
    "standing_trajectory",
]
