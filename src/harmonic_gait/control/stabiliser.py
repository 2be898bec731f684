"""The stabiliser: closing the loop on the foot sensors and the IMU (docs/method.md §16).

Each control tick it reads a :class:`~harmonic_gait.control.sensors.SensorReading` (the
feet's force-torque sensors, the IMU, the encoders) and the plan of that tick
(:class:`PlanTick`: planned joints, base attitude and rate, which feet are planned on the
ground and where their centres of pressure are planned), and returns corrections of the
leg-joint commands. It never reads simulator state, so the same object runs in the
simulation (:mod:`harmonic_gait.sim.simulation`) and on the robot (the streamer).

The law, five parts (docs/method.md §16; Kajita et al. 2010, Caron et al. 2019):

1. **DCM feedback through the CoP.** The IMU's attitude error against the plan,
   :math:`R_{err} = R_{plan}^T R_{imu}` (small rotation :math:`r`), and the rate error
   :math:`w = \\omega_{imu} - \\omega_{plan}` estimate the displacement of the divergent
   component of motion of a robot tipping about its feet, in the base frame,

   .. math::

       \\Delta\\xi = h \\,(r_y + w_y/\\omega_0,\\; -(r_x + w_x/\\omega_0)), \\qquad
       \\omega_0 = \\sqrt{g/h},

   and the desired CoP of every loaded foot moves by
   :math:`\\Delta p = \\operatorname{clip}(k_\\xi \\Delta\\xi)` from the (weighted)
   planned one, :math:`p^{des} = \\operatorname{clip}(w_p p^{plan} + \\Delta p, \\pm p_{max})`.

2. **Foot admittance (ankle damping control)** toward that CoP, per foot loaded
   (:math:`F_z >` ``contact_force``) and planned on the ground: with the desired moment
   about the sole centre :math:`M^{des} = (F_z p^{des}_y, -F_z p^{des}_x)`,

   .. math::

       \\dot\\theta = \\frac{M - M^{des}}{D} - \\frac{\\theta - \\lambda b}{T}, \\qquad
       |\\theta| \\le \\theta_{max},

   a rotation :math:`\\theta` of the foot against its shank (sole frame, x = roll,
   y = pitch), mapped to the ankle joints through their axes. It leaks toward the plan,
   or with ``ankle_lean`` :math:`\\lambda > 0` toward the slowly tracked attitude-error
   bias :math:`b` (a lean into a slope). A foot off the ground returns to the plan with
   the time constant :math:`T_{swing}`.

3. **Body attitude (hip strategy).** The base rotation
   :math:`-(K_r r + K_\\omega w)` (roll and pitch) relative to the thighs, through the
   hip roll and pitch joints of both legs (the swing leg keeps its attitude in space).

4. **Swing-foot clearance.** A robot turned by the attitude error about its support foot
   lowers the swing sole (planned at :math:`d` from the support sole) by
   :math:`r_y d_x - r_x d_y`; the swing leg shortens (hip pitch, knee, ankle pitch, by
   the inverse of their Jacobian at the nominal pose) by :math:`k_c` times that beyond a
   deadband, so that a pushed robot does not strike the ground with its swing foot.

5. **Stepping.** A swing foot's foothold moves forward or outward (never backward or
   across) by :math:`k_s` times the DCM error beyond a deadband, rate-limited; the leg
   turns about the hip and the ankle turns the foot back level. The shift is held once
   the foot is loaded, until its next swing. A DCM error outward of the swing foot
   also brings it down early, by :math:`\\min(k_l e, 1)` of its planned height. Where
   the legs have the closed-form IK the sole moves exactly (the planned sole, moved,
   solved again); a swing foot loaded before its time can be held where it touched
   (``touchdown_hold``), and once it has touched it gets no clearance rise (part 4)
   until the plan puts it down.

Every array is preallocated; :meth:`Stabiliser.update` allocates no array per tick (the
law is scalar arithmetic on the buffers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from harmonic_gait.control.sensors import SensorReading
from harmonic_gait.exceptions import ConfigError, RobotModelError
from harmonic_gait.gait.pose import SIDES
from harmonic_gait.robot.robotfile import Robot

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class StabiliserConfig(BaseModel):
    """The ``[stabiliser]`` table of a robot file: gains and limits (docs/method.md §16).

    The defaults are tuned for the laboratory biped on the paper walk (§16).

    Attributes:
        rate: control rate in [Hz]; the simulation's time step must divide its period.
        contact_force: normal force in [N] above which a foot's admittance acts.
        ankle_damping: admittance damping :math:`D` (roll, pitch) in [N m s/rad]:
            1/D is the foot's rotation speed per unit of moment error.
        ankle_leak: time constant :math:`T` in [s] with which a loaded foot's correction
            returns to the plan.
        swing_leak: the same for a foot off the ground, [s].
        ankle_limit: largest ankle correction :math:`\\theta_{max}` in [rad].
        dcm_gain: :math:`k_\\xi`, CoP shift per unit of DCM error [-].
        cop_shift_limit: largest CoP shift :math:`\\Delta p` (x, y) in [m].
        cop_limit: desired CoPs stay within this box around the sole centre (x, y), [m].
        attitude_gain: :math:`K_r`, hip correction per radian of attitude error [-].
        attitude_rate_gain: :math:`K_\\omega`, per rad/s of rate error, [s].
        hip_limit: largest hip correction in [rad].
        com_height: CoM height :math:`h` in [m] of the DCM estimate (``None``: the
            robot file's ``com_height``).
        planned_cop_weight: :math:`w_p`, how much of the planned CoP the feet aim at
            (1: the plan's cart-table ZMP; 0: the sole centres, the feet moment-free).
        attitude_bias_time: time constant :math:`T_b` in [s] of the attitude-error bias
            the DCM estimate removes (a slope, a lean the robot needs; it starts at the
            first reading's error); 0 keeps the raw error (and so turns the lean off).
        ankle_lean: :math:`\\lambda` [-]: a loaded foot's admittance leaks toward
            :math:`\\lambda\\,b` (the bias above, so it needs ``attitude_bias_time > 0``)
            instead of the plan, so that the robot leans about its ankles into a steady
            attitude error (a slope); 0 leaks to the plan. Set above 0 in a table whose
            ``attitude_bias_time`` is 0 it is an error; the default 1.5 there is no
            lean (the bias stays 0).
        swing_clearance: :math:`k_c` [-]: a swing foot rises by :math:`k_c` times the
            height the attitude error has lowered it by (beyond ``clearance_deadband``);
            0 turns the term off.
        clearance_deadband: lowering in [m] the clearance ignores.
        clearance_limit: largest clearance rise in [m].
        step_gain: :math:`k_s` [-]: a swing foot lands :math:`k_s` times the DCM error
            beyond ``step_deadband`` forward or outward of its planned foothold (never
            backward or across); 0 keeps the planned footholds.
        step_deadband: DCM error (x, y) in [m] the stepping ignores.
        step_limit: largest foothold shift (forward, outward) in [m].
        step_rate: fastest change of a swing foot's foothold shift in [m/s].
        land_gain: :math:`k_l` in [1/m]: a swing foot whose outward DCM error exceeds
            ``step_deadband`` by :math:`e` comes down by :math:`\\min(k_l e, 1)` of its
            planned height (it lands early, under the falling robot); 0 keeps the
            planned height.
        swing_bias_time: time constant :math:`T_c` in [s] of the slowly tracked attitude
            error the swing-foot terms leave out (a slope, a sagging heavy body: not a
            push); 0 uses the DCM term's error (less ``attitude_bias_time``'s bias).
        feedforward_dcm_gain, feedforward_cop_weight: :math:`k_\\xi` and :math:`w_p` when
            the drives have the compliance feedforward (docs/method.md §16.9,
            :meth:`with_feedforward`): the planned CoPs are then those of the planned
            motion's inverse dynamics, which the robot does stand on, and the feet aim
            at them in full.
        exact_swing: move the swing foot (rise, early landing, foothold shift) by the
            closed-form leg IK where the robot's legs have one (docs/method.md §16.2);
            otherwise, or off, by the nominal-pose maps.
        touchdown_hold: a swing foot loaded while still planned in the air stays where
            it touched, in place and height, with its admittance on, until the plan puts
            it down; if it bounces off meanwhile, its swing terms act again but for the
            clearance rise (docs/method.md §16.2).
        feedforward_touchdown_hold: ``touchdown_hold`` when the drives have the
            compliance feedforward (:meth:`with_feedforward`).
    """

    model_config = _STRICT

    rate: float = Field(default=500.0, gt=0.0)
    contact_force: float = Field(default=50.0, ge=0.0)
    ankle_damping: tuple[float, float] = (1000.0, 1000.0)
    ankle_leak: float = Field(default=0.5, gt=0.0)
    swing_leak: float = Field(default=0.1, gt=0.0)
    ankle_limit: float = Field(default=0.15, ge=0.0)
    dcm_gain: float = Field(default=3.0, ge=0.0)
    cop_shift_limit: tuple[float, float] = (0.10, 0.05)
    cop_limit: tuple[float, float] = (0.12, 0.07)
    attitude_gain: float = Field(default=0.5, ge=0.0)
    attitude_rate_gain: float = Field(default=0.0, ge=0.0)
    hip_limit: float = Field(default=0.1, ge=0.0)
    com_height: float | None = Field(default=None, gt=0.0)
    planned_cop_weight: float = Field(default=0.5, ge=0.0, le=1.0)
    attitude_bias_time: float = Field(default=5.0, ge=0.0)
    ankle_lean: float = Field(default=1.5, ge=0.0)
    swing_clearance: float = Field(default=2.0, ge=0.0)
    clearance_deadband: float = Field(default=0.004, ge=0.0)
    clearance_limit: float = Field(default=0.08, ge=0.0)
    step_gain: float = Field(default=1.0, ge=0.0)
    step_deadband: tuple[float, float] = (0.05, 0.05)
    step_limit: tuple[float, float] = (0.15, 0.10)
    step_rate: float = Field(default=0.5, gt=0.0)
    swing_bias_time: float = Field(default=5.0, ge=0.0)
    land_gain: float = Field(default=15.0, ge=0.0)
    feedforward_dcm_gain: float = Field(default=1.5, ge=0.0)
    feedforward_cop_weight: float = Field(default=1.0, ge=0.0, le=1.0)
    exact_swing: bool = True
    touchdown_hold: bool = False
    feedforward_touchdown_hold: bool = True

    def with_feedforward(self) -> StabiliserConfig:
        """The gains of a loop whose drives have the compliance feedforward: ``dcm_gain``,
        ``planned_cop_weight`` and ``touchdown_hold`` replaced by ``feedforward_dcm_gain``,
        ``feedforward_cop_weight`` and ``feedforward_touchdown_hold`` (docs/method.md
        §16.9)."""
        return self.model_copy(
            update={
                "dcm_gain": self.feedforward_dcm_gain,
                "planned_cop_weight": self.feedforward_cop_weight,
                "touchdown_hold": self.feedforward_touchdown_hold,
            }
        )

    @classmethod
    def from_table(cls, table: dict[str, Any], source: str = "<robot file>") -> StabiliserConfig:
        """Validate a ``[stabiliser]`` table; errors name ``stabiliser.<field>``.

        Raises:
            ConfigError: unknown key, wrong type or value out of range.
        """
        try:
            cfg = cls.model_validate(table)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in ("stabiliser", *err["loc"]))
            if err["type"] == "extra_forbidden":
                raise ConfigError(
                    source,
                    loc,
                    err.get("input"),
                    f"unknown key; valid keys: {list(cls.model_fields)}",
                ) from None
            raise ConfigError(source, loc, err.get("input"), err["msg"]) from None
        for name in ("ankle_damping",):
            if min(getattr(cfg, name)) <= 0.0:
                raise ConfigError(source, f"stabiliser.{name}", list(getattr(cfg, name)), "> 0")
        for name in ("cop_shift_limit", "cop_limit", "step_deadband", "step_limit"):
            if min(getattr(cfg, name)) < 0.0:
                raise ConfigError(source, f"stabiliser.{name}", list(getattr(cfg, name)), ">= 0 m")
        if "ankle_lean" in table and cfg.ankle_lean > 0.0 and cfg.attitude_bias_time == 0.0:
            raise ConfigError(
                source,
                "stabiliser.ankle_lean",
                cfg.ankle_lean,
                "0 while attitude_bias_time is 0 (the lean follows the attitude bias; "
                "set attitude_bias_time > 0 s, e.g. 5)",
            )
        return cfg


def stabiliser_config(robot: Robot) -> StabiliserConfig:
    """The validated ``[stabiliser]`` table of ``robot``'s file (defaults when absent).

    Raises:
        ConfigError: unknown key or invalid value in the table.
    """
    table = getattr(robot.config, "stabiliser", None) or {}
    return StabiliserConfig.from_table(dict(table), str(robot.path))


@dataclass
class PlanTick:
    """The plan at one control tick, as the stabiliser needs it (buffers reused).

    Feet index 0 = left, 1 = right.

    Attributes:
        t: planned time in [s].
        joints: planned leg-joint commands [rad] (the robot's ``joint_names`` order).
        base_quaternion: planned base attitude (w, x, y, z), world frame.
        base_angular_velocity: planned base angular rate, base frame, [rad/s], (3,).
        contact: each foot planned on the ground, shape (2,).
        cop: planned centre of pressure of each foot, sole frame (x, y), [m], (2, 2).
        swing_offset: planned centre of the module's swing sole relative to the support
            sole's centre, support sole frame (x, y, z), [m], (3,).
    """

    t: float = 0.0
    joints: NDArray[np.float64] = field(default_factory=lambda: np.zeros(12))
    base_quaternion: NDArray[np.float64] = field(
        default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0])
    )
    base_angular_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    contact: NDArray[np.bool_] = field(default_factory=lambda: np.ones(2, dtype=bool))
    cop: NDArray[np.float64] = field(default_factory=lambda: np.zeros((2, 2)))
    swing_offset: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def empty(cls, n_joints: int) -> PlanTick:
        """A plan tick with buffers for ``n_joints`` leg joints (standing, CoPs centred)."""
        return cls(joints=np.zeros(n_joints))


@dataclass(frozen=True)
class _LegMap:
    """Where a leg's corrections go: joint indices and the inverse axis maps."""

    ankle: tuple[int, int]
    """Indices of the two ankle joints (pitch, roll) in the leg-joint vector."""
    ankle_inverse: tuple[tuple[float, float], tuple[float, float]]
    """Foot rotation (x, y) in the sole frame -> the two ankle angles."""
    hip: tuple[int, int]
    """Indices of hip pitch and hip roll."""
    hip_inverse: tuple[tuple[float, float], tuple[float, float]]
    """Thigh rotation (x, y) in the base frame -> the two hip angles."""
    length: float
    """Height of the hip-pitch axis above the ankle-pitch axis in [m]: the stepping
    lever (the leg turns about the hip, the foot turns back level about the ankle)."""
    lift: tuple[tuple[int, int, int], tuple[float, float, float]]
    """Indices of hip pitch, knee and ankle pitch, and their angles [rad] per metre the
    sole rises toward the hip (its forward position and pitch kept)."""


def _lift_map(
    robot: Robot, side: str, offset: int
) -> tuple[tuple[int, int, int], tuple[float, float, float]]:
    """Hip pitch, knee and ankle pitch per metre of sole rise in the base frame at the
    nominal pose: the inverse of their 3x3 Jacobian (sole x, sole z, sole pitch), by
    central differences of the model's kinematics."""
    leg = robot.legs[side]
    roles = (leg.index("hip_pitch"), leg.index("knee"), leg.index("ankle_pitch"))
    q0 = robot.nominal_qpos

    def features(q: NDArray[np.float64]) -> NDArray[np.float64]:
        kin = robot.forward(q)
        base = kin.base_rotation
        p = base.T @ (kin.sole_position(side) - kin.base_position)
        r = base.T @ kin.sole_rotation(side)
        return np.array([p[0], p[2], math.atan2(r[0, 2], r[2, 2])])

    jac = np.zeros((3, 3))
    eps = 1e-6
    for k, j in enumerate(roles):
        adr = robot.qpos_adr[offset + j]
        q = q0.copy()
        q[adr] += eps
        up = features(q)
        q[adr] -= 2 * eps
        jac[:, k] = (up - features(q)) / (2 * eps)
    if abs(np.linalg.det(jac)) < 1e-9:
        raise RobotModelError(
            f"{robot.path}: {side} leg: hip pitch, knee and ankle pitch cannot lift the sole "
            "in the nominal pose (a straight knee? set [nominal].knee)"
        )
    per_metre = np.linalg.solve(jac, [0.0, 1.0, 0.0])
    return (
        (offset + roles[0], offset + roles[1], offset + roles[2]),
        (float(per_metre[0]), float(per_metre[1]), float(per_metre[2])),
    )


def _axis_map(
    axes_world: NDArray[np.float64], frame: NDArray[np.float64], what: str
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Inverse of the 2x2 map from two joint angles to the (x, y) rotation they cause in
    ``frame`` (world rotation matrix), from the joints' world axes (rows)."""
    a = (frame.T @ axes_world.T)[:2, :]  # columns: each joint's axis, (x, y) in the frame
    if abs(np.linalg.det(a)) < 1e-6:
        raise RobotModelError(f"{what}: the two joint axes span no horizontal plane")
    inv = np.linalg.inv(a)
    return (float(inv[0, 0]), float(inv[0, 1])), (float(inv[1, 0]), float(inv[1, 1]))


class Stabiliser:
    """The per-tick control law of docs/method.md §16 (module docstring).

    Args:
        robot: the robot (joint order, roles and axes, CoM height, gravity).
        config: gains and limits (default: the robot file's ``[stabiliser]`` table).

    Attributes:
        correction: the last corrections of the leg-joint commands [rad] (the array
            :meth:`update` returns; overwritten by the next call).
        ankle_rotation: each foot's admittance rotation (x, y) in [rad], (2, 2).
        cop_shift: the last DCM shift of the desired CoP (x, y) in [m].
        dcm_estimate: the last DCM error the DCM term read, :math:`\\Delta\\xi` (x, y) of
            part 1 in [m] before its gain and limit, a tuple of floats.
        desired_cop: the last desired CoP of each foot (sole frame, x, y) in [m], a
            tuple of two ``(x, y)`` tuples; ``(nan, nan)`` for a foot whose admittance
            was off (unloaded, or planned in the air).
        attitude_bias, swing_bias: the slowly tracked attitude errors :math:`b` and
            :math:`b_c` (x, y) in [rad], Python floats (the per-tick path reads and
            writes them as floats).
    """

    def __init__(self, robot: Robot, config: StabiliserConfig | None = None) -> None:
        self.config = stabiliser_config(robot) if config is None else config
        cfg = self.config
        self.n_joints = len(robot.joint_names)
        self.dt = 1.0 / cfg.rate
        gravity = float(np.linalg.norm(robot.model.opt.gravity))
        self.com_height = cfg.com_height if cfg.com_height is not None else robot.com_height
        self.omega = math.sqrt(gravity / self.com_height)
        d = robot.make_data()
        base_rot = d.xmat[robot.base_body_id].reshape(3, 3)
        maps = []
        offset = 0
        for side in SIDES:
            leg = robot.legs[side]
            sole_rot = d.site_xmat[leg.sole_site_id].reshape(3, 3)
            ankle = (leg.index("ankle_pitch"), leg.index("ankle_roll"))
            hip = (leg.index("hip_pitch"), leg.index("hip_roll"))
            ankle_axes = np.array([d.xaxis[leg.joint_ids[i]] for i in ankle])
            hip_axes = np.array([d.xaxis[leg.joint_ids[i]] for i in hip])
            hip_above_ankle = base_rot.T @ (
                d.xanchor[leg.joint_ids[hip[0]]] - d.xanchor[leg.joint_ids[ankle[0]]]
            )
            maps.append(
                _LegMap(
                    ankle=(offset + ankle[0], offset + ankle[1]),
                    ankle_inverse=_axis_map(ankle_axes, sole_rot, f"{robot.path}: {side} ankle"),
                    hip=(offset + hip[0], offset + hip[1]),
                    hip_inverse=_axis_map(hip_axes, base_rot, f"{robot.path}: {side} hip"),
                    length=float(hip_above_ankle[2]),
                    lift=_lift_map(robot, side, offset),
                )
            )
            offset += len(leg.joints)
        self._legs = tuple(maps)
        self._exact = _ExactLegs.of(robot, tuple(maps)) if cfg.exact_swing else None
        self.correction = np.zeros(self.n_joints)
        self.ankle_rotation = np.zeros((2, 2))
        self.cop_shift = np.zeros(2)
        self.dcm_estimate = (0.0, 0.0)
        self.desired_cop = (_NO_COP, _NO_COP)
        self.attitude_bias = [0.0, 0.0]
        self.swing_lift = np.zeros(2)
        self.step_shift = np.zeros((2, 2))
        self.swing_bias = [0.0, 0.0]
        self._swing_idle = True
        self._started = False
        self._touchdown: list[tuple[float, float, float] | None] = [None, None]

    def reset(self) -> None:
        """Zero the integrated corrections (a new walk)."""
        self.correction[:] = 0.0
        self.ankle_rotation[:] = 0.0
        self.cop_shift[:] = 0.0
        self.dcm_estimate = (0.0, 0.0)
        self.desired_cop = (_NO_COP, _NO_COP)
        self.attitude_bias[:] = (0.0, 0.0)
        self.swing_lift[:] = 0.0
        self.step_shift[:] = 0.0
        self.swing_bias[:] = (0.0, 0.0)
        self._swing_idle = True
        self._started = False
        self._touchdown = [None, None]

    def update(self, reading: SensorReading, plan: PlanTick) -> NDArray[np.float64]:
        """One control tick: corrections of the leg-joint commands in [rad].

        Reads only ``reading`` and ``plan``; returns :attr:`correction` (the same array
        every call, valid until the next). The law is evaluated on Python floats (each
        input array is read once with ``tolist``; scalar arithmetic on NumPy scalars
        costs several times more), in the order of the module docstring.
        """
        cfg = self.config
        dt = self.dt
        # attitude error r (base frame, small angle) of q_err = conj(q_plan) q_imu
        pw, px, py, pz = plan.base_quaternion.tolist()
        mw, mx, my, mz = reading.imu_quaternion.tolist()
        ew = pw * mw + px * mx + py * my + pz * mz
        ex = pw * mx - px * mw - py * mz + pz * my
        ey = pw * my + px * mz - py * mw - pz * mx
        s = 2.0 if ew >= 0.0 else -2.0
        rx, ry = s * ex, s * ey
        gx, gy, _ = reading.imu_angular_velocity.tolist()
        ox, oy, _ = plan.base_angular_velocity.tolist()
        wx = gx - ox
        wy = gy - oy
        # 1. DCM feedback: shift of the desired CoP, from the attitude error less its bias
        first = not self._started
        self._started = True
        if cfg.attitude_bias_time > 0.0:
            bx0, by0 = _follow(self.attitude_bias, rx, ry, dt / cfg.attitude_bias_time, first)
        else:
            bx0, by0 = 0.0, 0.0  # the bias stays at zero
        h, w0, k = self.com_height, self.omega, cfg.dcm_gain
        lim_x, lim_y = cfg.cop_shift_limit
        tx, ty = _tipping(rx - bx0, ry - by0, wx, wy, w0)
        self.dcm_estimate = (h * tx, h * ty)
        dpx = _clip(k * h * tx, lim_x)
        dpy = _clip(k * h * ty, lim_y)
        self.cop_shift[0] = dpx
        self.cop_shift[1] = dpy
        # 2. foot admittance toward the desired CoP
        cx, cy = cfg.cop_limit
        d_roll, d_pitch = cfg.ankle_damping
        leak, swing_leak, th_max = cfg.ankle_leak, cfg.swing_leak, cfg.ankle_limit
        contact_force, wc = cfg.contact_force, cfg.planned_cop_weight
        lean_x, lean_y = cfg.ankle_lean * bx0, cfg.ankle_lean * by0
        out = self.correction
        force, torque = reading.foot_force.tolist(), reading.foot_torque.tolist()
        cop, contact = plan.cop.tolist(), plan.contact.tolist()
        th = self.ankle_rotation.tolist()
        desired = [_NO_COP, _NO_COP]
        for i, leg in enumerate(self._legs):
            tx, ty = th[i]
            fz = force[i][2]
            landed = self._touchdown[i] is not None  # a swing foot down early (part 5)
            if (contact[i] or landed) and fz > contact_force:
                px_des = _clip(wc * cop[i][0] + dpx, cx)
                py_des = _clip(wc * cop[i][1] + dpy, cy)
                desired[i] = (px_des, py_des)
                e_roll = torque[i][0] - fz * py_des
                e_pitch = torque[i][1] + fz * px_des
                tx += dt * (e_roll / d_roll - (tx - lean_x) / leak)
                ty += dt * (e_pitch / d_pitch - (ty - lean_y) / leak)
            else:
                tx -= dt * tx / swing_leak
                ty -= dt * ty / swing_leak
            tx, ty = _clip(tx, th_max), _clip(ty, th_max)
            th[i] = [tx, ty]
            (a00, a01), (a10, a11) = leg.ankle_inverse
            out[leg.ankle[0]] = a00 * tx + a01 * ty
            out[leg.ankle[1]] = a10 * tx + a11 * ty
        self.ankle_rotation[...] = th
        self.desired_cop = (desired[0], desired[1])
        # 3. body attitude through the hips (thigh rotation = -body rotation wanted)
        ka, kw, hip_max = cfg.attitude_gain, cfg.attitude_rate_gain, cfg.hip_limit
        bx = ka * rx + kw * wx
        by = ka * ry + kw * wy
        for leg in self._legs:
            (b00, b01), (b10, b11) = leg.hip_inverse
            out[leg.hip[0]] = _clip(b00 * bx + b01 * by, hip_max)
            out[leg.hip[1]] = _clip(b10 * bx + b11 * by, hip_max)
        # 4. the swing foot: clearance against the tilt, early landing, stepping
        if cfg.swing_clearance > 0.0 or cfg.step_gain > 0.0 or cfg.land_gain > 0.0:
            # a push is a fast error: the swing terms act on r less its slow part
            if cfg.swing_bias_time > 0.0:
                sbx, sby = _follow(self.swing_bias, rx, ry, dt / cfg.swing_bias_time, first)
            else:
                sbx, sby = bx0, by0
            self._swing_foot(rx - sbx, ry - sby, wx, wy, plan, force, contact)
        return out

    def _swing_foot(
        self,
        rx: float,
        ry: float,
        wx: float,
        wy: float,
        plan: PlanTick,
        force: list[list[float]],
        contact: list[bool],
    ) -> None:
        """Parts 4 and 5 of the law on the leg(s) planned off the ground (docs/method.md
        §16.2): the sole rises by the height the attitude error (less its bias) has
        lowered it by about the support foot, comes down early when the DCM error points
        outward of it, and lands forward or outward of its foothold by the DCM error
        beyond a deadband; a loaded foot keeps its shift, a foot planned on the ground
        lets its rise (or drop) leak away."""
        cfg, dt, out = self.config, self.dt, self.correction
        dx, dy, dz = plan.swing_offset.tolist()
        drop = ry * dx - rx * dy  # the swing sole's fall, robot turned about the support
        rise = _clip(
            cfg.swing_clearance * max(drop - cfg.clearance_deadband, 0.0), cfg.clearance_limit
        )
        h = self.com_height
        tx, ty = _tipping(rx, ry, wx, wy, self.omega)
        xi_x, xi_y = h * tx, h * ty
        db_x, db_y = cfg.step_deadband
        ks, kl = cfg.step_gain, cfg.land_gain
        beyond = (ks > 0.0 or kl > 0.0) and (xi_x > db_x or xi_y > db_y or -xi_y > db_y)
        for i in range(2):
            if contact[i]:
                self._touchdown[i] = None  # planned down: the hold ends
        if self._swing_idle and rise == 0.0 and not beyond:
            return  # nothing to correct, nothing held (the usual tick)
        lim_x, lim_y = cfg.step_limit
        slew = cfg.step_rate * dt
        lifts, shifts = self.swing_lift.tolist(), self.step_shift.tolist()
        for i, leg in enumerate(self._legs):
            sx, sy = shifts[i]
            if contact[i]:
                lifts[i] -= dt * lifts[i] / cfg.swing_leak
                if abs(lifts[i]) < _NEGLIGIBLE:
                    lifts[i] = 0.0
            else:
                # the DCM error outward of this swing foot: +y for the left (0), -y right
                out_y = xi_y if i == 0 else -xi_y
                # pushed outward, the foot lands early: down by a share of its height; a
                # foot that has touched down (the hold) gets no clearance rise any more
                up = rise if self._touchdown[i] is None else 0.0
                lifts[i] = up - min(kl * max(out_y - db_y, 0.0), 1.0) * dz
                loaded = force[i][2] > cfg.contact_force
                if loaded and cfg.touchdown_hold:
                    # down before its time: the sole stays where it touched, in height and
                    # in place, while the plan's swing goes on (planned offset + correction)
                    touched = self._touchdown[i]
                    if touched is None:
                        touched = (dx + sx, dy + sy, dz + float(self.swing_lift[i]))
                        self._touchdown[i] = touched
                    hx, hy, hz = touched
                    lifts[i] = hz - dz
                    shifts[i] = [hx - dx, hy - dy]
                elif not loaded:
                    # the foothold: forward, and outward (with k_s = 0 a shift the hold
                    # left goes back to the plan on the next swing)
                    tx = min(max(ks * (xi_x - db_x), 0.0), lim_x)
                    ty = min(max(ks * (out_y - db_y), 0.0), lim_y)
                    ty = ty if i == 0 else -ty
                    sx += _clip(tx - sx, slew)
                    sy += _clip(ty - sy, slew)
                    shifts[i] = [sx, sy]
            if self._exact is not None and self._exact.move(
                i, lifts[i], shifts[i][0], shifts[i][1], plan, out
            ):
                continue  # the closed form moved the sole; else the nominal-pose maps
            # the leg's lift map: hip pitch, knee, ankle pitch per metre of rise
            (j_hip, j_knee, j_ankle), (g_hip, g_knee, g_ankle) = leg.lift
            u = lifts[i]
            out[j_hip] += g_hip * u
            out[j_knee] = g_knee * u
            out[j_ankle] += g_ankle * u
            # the foothold shift: the thigh turns by (sy, -sx) / l, the ankle turns back
            ax, ay = sy / leg.length, -sx / leg.length
            (b00, b01), (b10, b11) = leg.hip_inverse
            out[leg.hip[0]] += b00 * ax + b01 * ay
            out[leg.hip[1]] += b10 * ax + b11 * ay
            (a00, a01), (a10, a11) = leg.ankle_inverse
            out[leg.ankle[0]] -= a00 * ax + a01 * ay
            out[leg.ankle[1]] -= a10 * ax + a11 * ay
        self.swing_lift[...] = lifts
        self.step_shift[...] = shifts
        self._swing_idle = lifts == [0.0, 0.0] and shifts == [[0.0, 0.0], [0.0, 0.0]]


class _ExactLegs:
    """Part 5's sole displacements by the closed-form leg IK (docs/method.md §16.2): the
    planned sole of a leg, moved by a shift along the heading and a rise, and its joints
    again, on robots whose legs have the closed form
    (:class:`~harmonic_gait.robot.ik.AnalyticLegs`)."""

    def __init__(self, robot: Robot, legs: Any, maps: tuple[_LegMap, ...]) -> None:
        self.robot = robot
        self.legs = legs
        self.data = robot.make_data()
        self.base = robot.base_qpos_adr
        self.data.qpos[self.base : self.base + 3] = 0.0  # the base at the origin
        self.qpos_adr = np.asarray(robot.qpos_adr)
        self.base_body = robot.base_body_id
        self.sites = robot.sole_site_ids
        self.origin = np.zeros(3)
        self.target = np.zeros(3)
        spans, kept = [], []
        offset = 0
        for side, leg in zip(SIDES, maps, strict=True):
            n = len(robot.legs[side].joints)
            spans.append(range(offset, offset + n))
            kept.append(frozenset((*leg.ankle, *leg.hip)))
            offset += n
        self.spans = tuple(spans)
        self.kept = tuple(kept)
        """Per leg, the joints parts 2 and 3 have set this tick (the move adds to them;
        it sets the others)."""

    @classmethod
    def of(cls, robot: Robot, maps: tuple[_LegMap, ...]) -> _ExactLegs | None:
        """The exact moves of ``robot``, or ``None`` when its legs have no closed form."""
        from harmonic_gait.robot.ik import AnalyticLegs

        legs = AnalyticLegs.from_robot(robot)
        return None if legs is None else cls(robot, legs, maps)

    def move(
        self,
        i: int,
        lift: float,
        sx: float,
        sy: float,
        plan: PlanTick,
        out: NDArray[np.float64],
    ) -> bool:
        """Write into ``out`` the correction of leg ``i`` that moves its planned sole by
        ``sx`` forward and ``sy`` left along the planned heading and ``lift`` up [m], its
        planned attitude kept; False if that is out of the leg's reach (then only the
        joints the move sets, not those parts 2 and 3 set, are zeroed in ``out``).

        .. math::

            q_i = \\mathrm{IK}_i\\big(p_i(q^{plan}) + R_z(\\psi)(s_x, s_y, 0) + (0, 0, u),\\;
            R_i(q^{plan})\\big), \\qquad \\Delta q_i = q_i - q^{plan}_i
        """
        span, kept = self.spans[i], self.kept[i]
        if lift == 0.0 and sx == 0.0 and sy == 0.0:
            for j in span:
                if j not in kept:
                    out[j] = 0.0
            return True
        d = self.data
        d.qpos[self.base + 3 : self.base + 7] = plan.base_quaternion
        d.qpos[self.qpos_adr] = plan.joints
        mujoco.mj_kinematics(self.robot.model, d)
        w, x, y, z = plan.base_quaternion.tolist()
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        c, s = math.cos(yaw), math.sin(yaw)
        target = self.target
        target[:] = d.site_xpos[self.sites[i]]
        target[0] += c * sx - s * sy
        target[1] += s * sx + c * sy
        target[2] += lift
        q = self.legs.leg(
            i,
            self.origin,
            d.xmat[self.base_body].reshape(3, 3),
            target,
            d.site_xmat[self.sites[i]].reshape(3, 3),
        )
        if q is None:  # the maps take over: what the move set must not linger
            for j in span:
                if j not in kept:
                    out[j] = 0.0
            return False
        planned = plan.joints.tolist()
        for k, j in enumerate(span):
            dq = q[k] - planned[j]
            out[j] = out[j] + dq if j in kept else dq
        return True


def _tipping(rx: float, ry: float, wx: float, wy: float, omega: float) -> tuple[float, float]:
    """The DCM error per metre of CoM height, (x, y) in the body frame, of a robot tipping
    about its feet by the attitude error ``(rx, ry)`` [rad] at the rate error
    ``(wx, wy)`` [rad/s] (docs/method.md §16.2):
    :math:`\\Delta\\xi / h = (r_y + w_y/\\omega_0,\\ -(r_x + w_x/\\omega_0))`, ``omega`` =
    :math:`\\omega_0 = \\sqrt{g/h}`. The DCM term and the swing-foot terms both read it."""
    return ry + wy / omega, -(rx + wx / omega)


def _follow(
    bias: list[float], rx: float, ry: float, share: float, first: bool
) -> tuple[float, float]:
    """A slowly tracked attitude error (x, y) in ``bias``, in place: the first reading's
    error, then :math:`b \\mathrel{+}= (\\Delta t / T)(r - b)` (``share`` =
    :math:`\\Delta t / T`) per tick. Returns the new bias."""
    if first:
        bx, by = rx, ry
    else:
        bx, by = bias
        bx += share * (rx - bx)
        by += share * (ry - by)
    bias[0] = bx
    bias[1] = by
    return bx, by


_NO_COP = (math.nan, math.nan)
"""The desired CoP of a foot whose admittance is off this tick."""

_NEGLIGIBLE = 1e-9
"""A swing-foot rise in [m] below which it counts as gone (it leaks away exponentially)."""


def _clip(x: float, limit: float) -> float:
    """``x`` clipped to ``[-limit, limit]``."""
    return limit if x > limit else -limit if x < -limit else x


__all__ = ["PlanTick", "Stabiliser", "StabiliserConfig", "stabiliser_config"]
