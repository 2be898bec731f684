"""The ``[simulation]`` table of a robot file: servo drives, soles, falls (docs/method.md §7, 11).

Every assumption of the detailed model is a parameter here, with defaults for the
laboratory biped (docs/method.md §11). A robot file may carry (all keys optional)::

    [simulation]
    timestep = 0.001          # [s]
    settle_time = 1.0         # [s] the first command is held this long before t = 0

    [simulation.drive]        # electro-hydraulic position servo, one per hinge joint
    kp = 3.0e4                # position gain [N m/rad]
    kv = 600.0                # velocity gain [N m s/rad]
    bandwidth = 20.0          # -3 dB bandwidth of the command lag [Hz]
    torque_limit = 3000.0     # [N m]
    velocity_limit = 3.0      # flow limit as a joint speed [rad/s]
    armature = {}             # reflected rotor inertia per leg-joint role [kg m^2]

    [simulation.contact]      # rubber pads: compliant contact on the soles
    solref = [0.008, 1.0]     # time constant [s], damping ratio
    solimp = [0.9, 0.95, 0.001, 0.5, 2.0]
    friction = [1.0, 0.005, 0.0001]

    [simulation.fall]
    base_drop = 0.30          # [m] below the planned base height
    tilt = 0.50               # [rad] between measured and planned base up-axes
    other_contact = true      # any body but a foot touching the ground is a fall

The drive (docs/method.md §7: a first-order lag on the command plus a stiff position
loop) is compiled into MuJoCo as a ``general`` actuator per joint:

.. math::

    \\dot a = \\frac{u - a}{\\tau}, \\quad \\tau = \\frac{1}{2\\pi f_b}, \\qquad
    \\tau_{drive} = \\operatorname{clip}\\big(k_p (a - q) - k_v \\dot q,\\; \\pm\\tau_{max}\\big)

(``dyntype=filterexact``: the lag is integrated exactly over a step; ``gaintype=fixed``
:math:`k_p`; ``biastype=affine`` :math:`(0, -k_p, -k_v)`; ``forcerange`` the torque
limit). With the ``implicitfast`` integrator the :math:`k_v` term is integrated
implicitly, so the stiff loop is stable at 1 ms. The flow limit of the servo valve
bounds the piston speed; it is modelled as a slew-rate limit on the command
:math:`|\\dot u| \\le \\dot q_{max}` (applied when the command array is built), and the
measured joint speeds are checked against it and reported.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.robot.robotfile import LEG_JOINT_ROLES

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class DriveConfig(BaseModel):
    """Electro-hydraulic servo drive, the same on every hinge joint (docs/method.md §7, 11).

    Attributes:
        kp: position-loop gain in [N m/rad]. docs/method.md §11: the paper's walk stands
            only with stiff drives (3e4 walked; 2e4 fell at 6 s, 1e4 at 10 s).
        kv: velocity-loop gain (damping) in [N m s/rad].
        bandwidth: -3 dB bandwidth of the first-order lag on the command in [Hz]
            (servo valve plus actuator; 20 Hz is a conservative figure for a large
            electro-hydraulic joint drive). ``0`` or ``inf`` disables the lag.
        torque_limit: peak drive torque in [N m] (pressure times piston area times lever).
        velocity_limit: flow limit expressed as a joint speed in [rad/s]; the command is
            slew-rate limited to it.
        armature: the rotor inertia of the drive's motor reflected through its gear
            train, :math:`I_{rotor} N^2`, in [kg m^2], per leg-joint role
            (``hip_yaw`` ... ``ankle_roll``, :data:`~harmonic_gait.robot.robotfile.LEG_JOINT_ROLES`).
            A role listed here sets the MuJoCo armature of both legs' joints of that
            role, replacing the model's own; a role not listed keeps the model's value
            (the laboratory biped's MJCF has its own, 0.1 kg m^2). A URDF cannot carry
            it, so a geared electric robot loaded from one needs this table
            (docs/method.md §7.3).
    """

    model_config = _STRICT

    kp: float = Field(default=3.0e4, gt=0.0)
    kv: float = Field(default=600.0, ge=0.0)
    bandwidth: float = Field(default=20.0, ge=0.0)
    torque_limit: float = Field(default=3000.0, gt=0.0)
    velocity_limit: float = Field(default=3.0, gt=0.0)
    armature: dict[str, Annotated[float, Field(ge=0.0)]] = Field(default_factory=dict)

    @field_validator("armature")
    @classmethod
    def _known_roles(cls, value: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(value) - set(LEG_JOINT_ROLES))
        if unknown:
            raise ValueError(f"unknown joint role {unknown[0]!r}; roles: {list(LEG_JOINT_ROLES)}")
        return value

    @property
    def time_constant(self) -> float:
        """Lag time constant :math:`\\tau = 1/(2\\pi f_b)` in [s] (0: no lag)."""
        if self.bandwidth == 0.0 or math.isinf(self.bandwidth):
            return 0.0
        return 1.0 / (2.0 * math.pi * self.bandwidth)


class ContactConfig(BaseModel):
    """Rubber pads: MuJoCo contact parameters of the sole geoms (docs/method.md §7, 11).

    They are set on every colliding geom of the feet with priority over the floor.

    Attributes:
        solref: ``(time constant [s], damping ratio)`` of the contact spring-damper.
            0.008 s, critically damped (docs/method.md §11): a pad that sinks 1-2 mm under
            the robot weight and does not bounce.
        solimp: MuJoCo impedance ``(d0, dwidth, width [m], midpoint, power)``; the
            penetration over which the impedance rises from 0.9 to 0.95 is 1 mm.
        friction: ``(sliding, torsional, rolling)`` coefficients; rubber on a floor.
    """

    model_config = _STRICT

    solref: tuple[float, float] = (0.008, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)


class FallConfig(BaseModel):
    """When a run counts as a fall (checked at every simulation step).

    Attributes:
        base_drop: the base origin more than this below its planned height, [m].
        tilt: the angle between the measured and the planned base up-axis above this, [rad].
        other_contact: a body other than a foot touching the ground is a fall.
    """

    model_config = _STRICT

    base_drop: float = Field(default=0.30, gt=0.0)
    tilt: float = Field(default=0.50, gt=0.0, le=math.pi)
    other_contact: bool = True


class SimulationConfig(BaseModel):
    """The ``[simulation]`` table of a robot file (see the module docstring).

    Attributes:
        timestep: simulation time step in [s].
        settle_time: time in [s] the first command is held, feet on the ground, before
            the walk starts at t = 0 (the robot settles into its pads).
        drive: the servo drives.
        contact: the sole contact.
        fall: the fall thresholds.
    """

    model_config = _STRICT

    timestep: float = Field(default=0.001, gt=0.0, le=0.01)
    settle_time: float = Field(default=1.0, ge=0.0)
    drive: DriveConfig = Field(default_factory=DriveConfig)
    contact: ContactConfig = Field(default_factory=ContactConfig)
    fall: FallConfig = Field(default_factory=FallConfig)

    @classmethod
    def from_table(cls, table: dict[str, Any], source: str = "<robot file>") -> SimulationConfig:
        """Validate a ``[simulation]`` table; errors name ``simulation.<field>``.

        Raises:
            ConfigError: unknown key, wrong type or value out of range.
        """
        try:
            return cls.model_validate(table)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in ("simulation", *err["loc"]))
            if err["type"] == "extra_forbidden":
                parent = _model_at(cls, tuple(err["loc"][:-1]))
                keys = list(parent.model_fields) if parent is not None else []
                raise ConfigError(
                    source, loc, err.get("input"), f"unknown key; valid keys: {keys}"
                ) from None
            raise ConfigError(source, loc, err.get("input"), err["msg"]) from None

    def with_drive(self, **changes: float) -> SimulationConfig:
        """A copy with drive parameters changed, e.g. ``cfg.with_drive(kp=2e4)``.

        Raises:
            ConfigError: an unknown parameter or a value out of range (source
                ``<library call>``, field ``simulation.drive.<name>``).
        """
        table = self.model_dump()
        table["drive"] = {**table["drive"], **changes}
        return type(self).from_table(table, "<library call>")


def _model_at(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    cur: type[BaseModel] | None = model
    for part in loc:
        if cur is None or part not in cur.model_fields:
            return None
        ann = cur.model_fields[part].annotation
        cur = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return cur


def add_drive(spec: mujoco.MjSpec, joint: str, drive: DriveConfig) -> Any:
    """Add the servo drive of ``joint`` to ``spec`` as a ``general`` actuator named like it.

    The control is the commanded joint angle in [rad]; the actuator state ``act`` is the
    lagged command; the force is the drive torque in [N m] (module docstring).
    """
    act = spec.add_actuator()
    act.name = joint
    act.target = joint
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    tau = drive.time_constant
    if tau > 0.0:
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        dynprm = np.zeros(len(act.dynprm))
        dynprm[0] = tau
        act.dynprm = dynprm
    else:
        act.dyntype = mujoco.mjtDyn.mjDYN_NONE
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    gain = np.zeros(len(act.gainprm))
    gain[0] = drive.kp
    act.gainprm = gain
    act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    bias = np.zeros(len(act.biasprm))
    bias[1] = -drive.kp
    bias[2] = -drive.kv
    act.biasprm = bias
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-drive.torque_limit, drive.torque_limit]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return act


def slew_limit(
    u: NDArray[np.float64], dt: float, rate_limit: float
) -> tuple[NDArray[np.float64], int]:
    """Limit the rate of a command array ``u`` (steps x joints) to ``rate_limit`` [rad/s].

    .. math:: u'_{k} = u'_{k-1} + \\operatorname{clip}(u_k - u'_{k-1}, \\pm \\dot q_{max} \\Delta t)

    Returns the limited array and the number of steps where the limit acted. When no
    step exceeds the limit the input is returned unchanged (the usual case).
    """
    du = rate_limit * dt
    if u.shape[0] < 2 or np.all(np.abs(np.diff(u, axis=0)) <= du):
        return u, 0
    out = u.copy()
    hits = 0
    prev = out[0].copy()
    for k in range(1, out.shape[0]):
        hits += slew_step(prev, out[k], du)
        out[k] = prev
    return out, hits


def slew_step(prev: NDArray[np.float64], target: NDArray[np.float64], max_step: float) -> bool:
    """One step of :func:`slew_limit`, in place: move ``prev`` toward ``target`` by at most
    ``max_step`` [rad] per joint (:math:`\\dot q_{max} \\Delta t`); ``True`` when the limit
    acted. The real-time path (a command per step, not known ahead) uses it directly."""
    step = target - prev
    hit = bool(np.any(np.abs(step) > max_step))
    if hit:
        np.clip(step, -max_step, max_step, out=step)
    prev += step
    return hit


def slew_rows(
    rows: NDArray[np.float64],
    prev: NDArray[np.float64],
    max_step: float,
    work: NDArray[np.float64],
) -> tuple[int, bool]:
    """Limit, in place, a stretch of commands ``rows`` (steps x joints) that follows the
    command ``prev`` (joints,), where only the first row can jump: the rest move as
    the plan, which :func:`slew_limit` has limited already (the closed loop's stretch
    between two stabiliser ticks, docs/method.md §16.4).

    .. math:: u'_{k} = u'_{k-1} + \\operatorname{clip}(u_k - u'_{k-1}, \\pm \\dot q_{max} \\Delta t)

    is applied from the first row on as long as a row exceeds ``max_step`` [rad]
    (:math:`\\dot q_{max} \\Delta t`); the first row within the limit and every row
    after it are kept as they are. ``work`` (joints,) is scratch space. Returns the rows
    where the limit acted and whether it acted on the last one (the next row must then
    be checked too). ``prev`` is left unchanged.
    """
    last = prev
    for i in range(rows.shape[0]):
        row = rows[i]
        np.subtract(row, last, out=work)
        if not np.maximum.reduce(np.abs(work, out=work)) > max_step:
            return i, False
        np.subtract(row, last, out=work)  # the signed step again
        np.clip(work, -max_step, max_step, out=work)
        np.add(last, work, out=row)
        last = row
    return rows.shape[0], True


def hermite(
    t_frames: NDArray[np.float64],
    y: NDArray[np.float64],
    dy: NDArray[np.float64],
    t: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Cubic Hermite interpolation of frames ``y`` (n, k) with slopes ``dy`` at times ``t``.

    The drives get their command at the simulation rate, interpolated between the
    frames (docs/method.md §10) with continuous value and slope; times outside the frames
    clamp to the first / last frame.
    """
    n = t_frames.shape[0]
    if n == 1:
        return np.repeat(y[:1], t.shape[0], axis=0)
    tc = np.clip(t, t_frames[0], t_frames[-1])
    i = np.clip(np.searchsorted(t_frames, tc, side="right") - 1, 0, n - 2)
    h = (t_frames[i + 1] - t_frames[i])[:, None]
    s = (tc - t_frames[i])[:, None] / h
    s2, s3 = s * s, s * s * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    return h00 * y[i] + h10 * h * dy[i] + h01 * y[i + 1] + h11 * h * dy[i + 1]


__all__ = [
    "ContactConfig",
    "DriveConfig",
    "FallConfig",
    "SimulationConfig",
    "add_drive",
    "hermite",
    "slew_limit",
    "slew_rows",
]
