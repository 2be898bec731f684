"""Scaling a gait to another robot, and checking a gait on a robot (docs/method.md §14).

A gait designed for the laboratory biped (the presets) is moved to another biped by
:func:`scale_gait`; the reference robot's numbers are read from its robot file
(``robots/lab_biped.toml``) and model, the target robot's from its own. With the leg
lengths :math:`l` (hip to sole, legs straight), sole spacings :math:`s` (nominal
stance), sole sizes :math:`a \\times b` (length along the walk, width across it) and
gravity :math:`g`, and :math:`\\lambda = l / l_{ref}`:

.. math::

    L = \\lambda L_{ref}, \\quad h = \\lambda h_{ref}, \\quad
    w = s \\, \\frac{w_{ref}}{s_{ref}}, \\quad
    v = v_{ref} \\sqrt{\\frac{g\\, l}{g_{ref}\\, l_{ref}}}, \\quad
    T_m = \\frac{L}{v} = T_{m,ref} \\sqrt{\\lambda}\\ (\\text{same } g),

so the Froude number :math:`v^2 / (g l)` is kept. ``com_height`` is the robot file's;
``foot_length`` / ``foot_width`` are the robot's soles. The CoM target of single
support stands :math:`d = (w - c)/2` inside the support sole centre (``c`` the CoM
shift, docs/method.md §3.3); the rule keeps :math:`d` the same fraction of the sole
width and, at most, :data:`COM_SOLE_FRACTION` of the half sole from its centre:

.. math::

    d = \\operatorname{clip}\\Big(d_{ref} \\frac{b}{b_{ref}},\\;
        \\pm \\phi \\frac{b}{2}\\Big), \\quad c = w - 2d, \\qquad
    \\ell = \\operatorname{clip}\\Big(\\ell_{ref} \\frac{a}{a_{ref}},\\;
        \\pm \\phi \\frac{a}{2}\\Big)

(:math:`\\ell` the ``com_lead``, :math:`\\phi` = :data:`COM_SOLE_FRACTION`). Extra
elements on a length component scale their amplitude by :math:`\\lambda`; angles and
the ``[timing]`` table are unchanged (element windows scale with :math:`T_m`,
docs/method.md §3.5). A key the user set is never changed.

Leg length alone does not say how far the legs reach at the robot's ``com_height``: when
the whole-body IK cannot reach a gait whose step the rule changed (:func:`reaches`), the
step becomes
:data:`REACH_MARGIN` of the longest step it reaches (:func:`largest_reachable_step`),
and the speed drops with it so that :math:`T_m` keeps its Froude-scaled value.

:func:`check_gait_on_robot` says, before anything runs, what will not work: a CoM target
outside the support sole in single support, and drives too weak for the robot's weight
(:func:`stance_torques`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache
from typing import Any, Final

import numpy as np

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError, RobotModelError
from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.gait.pose import SIDES
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import LAB_BIPED, Robot, load_robot, load_robot_config
from harmonic_gait.robot.robotinit import leg_length, sole_patch

COM_SOLE_FRACTION: Final[float] = 0.5
"""Largest distance of the CoM target the rule chooses from the sole centre, as a
fraction of the half sole (0.5: the inner half of the sole; the paper's gait on the
laboratory biped stands at 0.33 of it, 3 cm of 9 cm)."""

STATIC_SAG_LIMIT: Final[float] = 0.05
"""Largest static deflection in [rad] of a position drive under the robot's weight,
:math:`\\tau / k_p`, before :func:`check_gait_on_robot` calls the drives too weak: the
size of the paper's body tilt (0.05 rad), the smallest deliberate motion of its gait."""

REACH_MARGIN: Final[float] = 0.9
"""A leg-scaled step the legs cannot reach becomes this fraction of the largest step
they reach (:func:`largest_reachable_step`): room for the sampling of a longer walk."""

REACH_TOLERANCE: Final[float] = 0.002
"""Resolution in [m] of the search for the largest reachable step."""

LENGTH_COMPONENTS: Final[frozenset[str]] = frozenset(
    {"swing_x", "swing_y", "swing_z", "com_x", "com_y"}
)
"""Pose components in [m] (docs/method.md §2.1): their element amplitudes scale with the legs."""


@dataclass(frozen=True)
class RobotDimensions:
    """What the scaling rule reads from a robot (docs/method.md §14).

    Attributes:
        name: robot name.
        leg_length: hip to sole, every leg joint at 0, in [m] (:func:`~.robotinit.leg_length`).
        sole_spacing: lateral distance between the sole centres in the nominal stance in [m].
        foot_length: sole length along the walk (x) in [m], the smaller of the two feet.
        foot_width: sole width across the walk (y) in [m], likewise.
        sole_bounds: per side, ``(x_min, x_max, y_min, y_max)`` of the sole patch relative
            to the sole centre (the robot file's ``sole_position``), in [m].
        mass: total mass in [kg].
        gravity: magnitude of the model's gravity in [m/s^2].
        com_height: the robot file's ``com_height`` in [m].
    """

    name: str
    leg_length: float
    sole_spacing: float
    foot_length: float
    foot_width: float
    sole_bounds: dict[str, tuple[float, float, float, float]]
    mass: float
    gravity: float
    com_height: float


def robot_dimensions(robot: Robot) -> RobotDimensions:
    """The dimensions of a loaded robot that the scaling rule uses (:class:`RobotDimensions`).

    Raises:
        RobotModelError: a foot has no geometry, so its sole size is unknown.
    """
    kin = robot.forward(robot.nominal_qpos)
    bounds: dict[str, tuple[float, float, float, float]] = {}
    for side in SIDES:
        patch = sole_patch(robot, side)
        if patch is None:
            raise RobotModelError(
                f"{robot.path}: legs.{side}.foot_body = {robot.legs[side].foot_body!r}: has "
                "no geometry, so the sole size is unknown; give the foot a collision box "
                "(hgait robot init adds one)"
            )
        centre, (length, width) = patch
        offset = kin.sole_rotation(side).T @ (centre - kin.sole_position(side))
        bounds[side] = (
            float(offset[0] - length / 2),
            float(offset[0] + length / 2),
            float(offset[1] - width / 2),
            float(offset[1] + width / 2),
        )
    return RobotDimensions(
        name=robot.name,
        leg_length=leg_length(robot),
        sole_spacing=float(kin.left_sole_position[1] - kin.right_sole_position[1]),
        foot_length=min(b[1] - b[0] for b in bounds.values()),
        foot_width=min(b[3] - b[2] for b in bounds.values()),
        sole_bounds=bounds,
        mass=robot.total_mass,
        gravity=float(np.linalg.norm(robot.model.opt.gravity)),
        com_height=robot.com_height,
    )


REFERENCE_ROBOT = "lab_biped"
"""Name of the reference robot (``robots/lab_biped.toml``), the robot the presets are
designed for unless their ``gait.robot`` says otherwise."""


def _as_designed(
    gait: Gait,
    robot: Robot,
    kept: set[str],
    *,
    speed: float | None,
    step_length: float | None,
) -> ScaledGait:
    """``gait`` on ``robot`` without the scaling rule: a gait on the robot it was designed
    for, or designed for a robot other than the reference (no rule maps it; a warning
    says so). Only a requested ``speed`` or ``step_length`` is applied, and on its own
    robot the robot file's ``com_height``."""
    p = gait.gait
    changes = [
        ScaledField(name, getattr(p, name), value, rule)
        for name, value, rule in (
            ("com_height", robot.com_height, f"{robot.path.name} com_height"),
            ("step_length", step_length, "requested"),
            ("speed", speed, "requested"),
        )
        if value is not None
        and name not in kept
        and not math.isclose(getattr(p, name), value, rel_tol=1e-9, abs_tol=1e-12)
        and (name != "com_height" or p.robot == robot.name)
    ]
    values = {c.field: c.new for c in changes}
    used = gait.with_overrides(values, source="requested") if values else gait
    foreign: tuple[str, ...] = ()
    if p.robot != robot.name:
        foreign = (
            f"gait {p.name!r} was designed for the robot {p.robot!r}, not {robot.name!r}; "
            f"used as written (only gaits of the reference robot {REFERENCE_ROBOT!r} are "
            "scaled, docs/method.md §14)",
        )
    return ScaledGait(
        gait=used,
        changes=tuple(changes),
        warnings=foreign + check_gait_on_robot(used, robot),
        robot=robot.name,
    )


@cache
def reference_dimensions() -> RobotDimensions:
    """The reference robot's dimensions: the laboratory biped (``robots/lab_biped.toml``)."""
    return robot_dimensions(load_robot(LAB_BIPED))


@dataclass(frozen=True)
class ScaledField:
    """One gait key the rule changed.

    Attributes:
        field: dotted gait key (``step_length``, ``element.0.H``).
        old: the gait's value, in the key's unit.
        new: the scaled value.
        rule: how ``new`` was found, in words with the numbers.
    """

    field: str
    old: float
    new: float
    rule: str

    def describe(self) -> str:
        """``step_length 0.4 -> 0.246 (rule)``."""
        return f"{self.field} {self.old:.6g} -> {self.new:.6g} ({self.rule})"


@dataclass(frozen=True)
class ScaledGait:
    """A gait scaled to a robot (:func:`scale_gait`).

    Attributes:
        gait: the scaled gait.
        changes: the keys changed, in the order the rule sets them.
        warnings: what :func:`check_gait_on_robot` says about the scaled gait, one line each.
        robot: name of the robot.
        ratio: leg-length ratio :math:`\\lambda = l / l_{ref}`.
    """

    gait: Gait
    changes: tuple[ScaledField, ...]
    warnings: tuple[str, ...]
    robot: str = ""
    ratio: float = 1.0

    def note(self) -> str:
        """One line: what was scaled (``""`` when nothing changed)."""
        if not self.changes:
            return ""
        return (
            f"scaled gait {self.gait.gait.name!r} to {self.robot} (docs/method.md §14): "
            + ", ".join(f"{c.field} {c.old:.4g} -> {c.new:.4g}" for c in self.changes)
        )

    def header(self, command: str | None = None) -> str:
        """Comment lines for the top of the scaled gait file: rule, changes, command."""
        ref = reference_dimensions()
        lines = [
            f"# Gait {self.gait.gait.name!r} scaled to the robot {self.robot} by the rule of "
            "docs/method.md §14:",
            "# com_height from the robot file; step length and lift times the leg-length "
            f"ratio {self.ratio:.4f} (reference: the laboratory biped, legs {ref.leg_length:.4g} m);",
            "# foot spacing times the ratio of the nominal sole spacings; foot size from "
            "the robot's soles; the CoM target over",
            "# the support sole (inner half); speed by Froude scaling, v ~ sqrt(g l); "
            "module time = step length / speed; a step out of the legs' reach cut to "
            f"{REACH_MARGIN} of the longest they reach.",
        ]
        lines += [f"# changed: {c.describe()}" for c in self.changes] or ["# changed: nothing"]
        lines += [f"# warning: {w}" for w in self.warnings]
        if command is not None:
            lines.append(f"# made by: {command}")
        return "\n".join(lines) + "\n"

    def to_toml(self, command: str | None = None) -> str:
        """The scaled gait file: :meth:`header` then :meth:`Gait.to_toml`."""
        return self.header(command) + self.gait.to_toml()


def _gait_key(key: str) -> str:
    """``gait.speed`` -> ``speed``: the dotted key as :func:`scale_gait` names fields."""
    return key.removeprefix("gait.")


def _clip(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)


def scale_gait(
    gait: Gait,
    robot: Robot,
    *,
    keep: Iterable[str] = (),
    speed: float | None = None,
    step_length: float | None = None,
) -> ScaledGait:
    """``gait`` (made for the laboratory biped) scaled to ``robot`` (docs/method.md §14).

    Args:
        gait: the gait to scale, as designed for the reference robot.
        robot: the robot it will run on.
        keep: gait keys never changed (the user's ``--set`` keys: ``speed``,
            ``gait.com_shift``, ``element.0.H``; a bare key means ``[gait]``).
        speed: the walking speed in [m/s] instead of the Froude-scaled one.
        step_length: the step length in [m] instead of the leg-scaled one. The module
            time follows as ``step_length / speed``.

    Returns:
        The scaled gait, the keys changed and the warnings of :func:`check_gait_on_robot`.

    Raises:
        ConfigError: ``speed`` or ``step_length`` is also in ``keep``, or a scaled value
            is outside the gait file's limits.
        RobotModelError: a foot of ``robot`` has no geometry.
    """
    kept = {_gait_key(k) for k in keep}
    for name, value in (("speed", speed), ("step_length", step_length)):
        if value is not None and name in kept:
            raise ConfigError(
                "<library call>",
                name,
                value,
                f"{name} is also in keep (set by the user); give one",
            )
    if gait.gait.robot != REFERENCE_ROBOT or robot.name == REFERENCE_ROBOT:
        return _as_designed(gait, robot, kept, speed=speed, step_length=step_length)
    ref, dim = reference_dimensions(), robot_dimensions(robot)
    p = gait.gait
    ratio = dim.leg_length / ref.leg_length
    froude = math.sqrt(dim.gravity * dim.leg_length / (ref.gravity * ref.leg_length))
    legs = f"leg-length ratio {ratio:.4f} = {dim.leg_length:.4g} / {ref.leg_length:.4g} m"
    values: dict[str, Any] = {}
    changes: list[ScaledField] = []

    def propose(field: str, old: float, new: float, rule: str) -> float:
        """Set ``field`` to ``new`` unless kept or equal; returns the value in force."""
        if field in kept or math.isclose(old, new, rel_tol=1e-9, abs_tol=1e-12):
            return old
        values[field] = new
        changes.append(ScaledField(field, old, new, rule))
        return new

    propose("com_height", p.com_height, dim.com_height, f"{robot.path.name} com_height")
    if step_length is None:
        propose("step_length", p.step_length, p.step_length * ratio, legs)
    else:
        propose("step_length", p.step_length, step_length, "requested")
    propose("lift_height", p.lift_height, p.lift_height * ratio, legs)
    spacing = propose(
        "foot_spacing",
        p.foot_spacing,
        p.foot_spacing * dim.sole_spacing / ref.sole_spacing,
        f"sole spacing {dim.sole_spacing:.4g} m x {p.foot_spacing:.4g} / {ref.sole_spacing:.4g} m",
    )
    length = propose("foot_length", p.foot_length, dim.foot_length, f"{robot.name}'s soles")
    width = propose("foot_width", p.foot_width, dim.foot_width, f"{robot.name}'s soles")
    inside = _clip(
        0.5 * (p.foot_spacing - p.com_shift) * width / p.foot_width,
        COM_SOLE_FRACTION * width / 2,
    )
    propose(
        "com_shift",
        p.com_shift,
        max(spacing - 2.0 * inside, 0.0),
        f"CoM target {inside * 1e3:.1f} mm inside the {width:.3g} m wide sole's centre",
    )
    propose(
        "com_lead",
        p.com_lead,
        _clip(p.com_lead * length / p.foot_length, COM_SOLE_FRACTION * length / 2),
        f"same share of the {length:.3g} m long sole",
    )
    if speed is None:
        propose(
            "speed",
            p.speed,
            p.speed * froude,
            f"Froude scaling, sqrt(g l / (g_ref l_ref)) = {froude:.4f}",
        )
    else:
        propose("speed", p.speed, speed, "requested")
    for i, element in enumerate(gait.element):
        if element.component in LENGTH_COMPONENTS:
            propose(f"element.{i}.H", element.H, element.H * ratio, legs)
    values["robot"] = robot.name
    source = f"scaled to {robot.path.name}"
    scaled = gait.with_overrides(values, source=source)
    unreachable: tuple[str, ...] = ()
    leg_scaled = step_length is None and "step_length" in values
    if leg_scaled and not reaches(scaled, robot):
        longest = largest_reachable_step(scaled, robot, upper=scaled.gait.step_length)
        if longest == 0.0:
            unreachable = (
                f"{robot.path}: the legs reach no step of this gait (whole-body IK fails "
                f"at every step length below {scaled.gait.step_length:.4g} m); check "
                f"com_height = {scaled.gait.com_height:.4g} m (docs/method.md §14)",
            )
        else:
            cut = REACH_MARGIN * longest
            rules = {
                "step_length": (
                    cut,
                    f"{legs} gives {scaled.gait.step_length:.4g} m, out of reach; "
                    f"{REACH_MARGIN} x the longest step the legs reach, {longest:.4g} m",
                )
            }
            if speed is None and "speed" not in kept:
                module = scaled.gait.module_duration
                rules["speed"] = (cut / module, f"the Froude module time {module:.4g} s kept")
            changes = [
                ScaledField(c.field, c.old, *rules[c.field]) if c.field in rules else c
                for c in changes
            ]
            values.update({field: new for field, (new, _) in rules.items()})
            scaled = gait.with_overrides(values, source=source)
    return ScaledGait(
        gait=scaled,
        changes=tuple(changes),
        warnings=unreachable + check_gait_on_robot(scaled, robot),
        robot=robot.name,
        ratio=ratio,
    )


def reaches(gait: Gait, robot: Robot) -> bool:
    """Whether the whole-body IK reaches every frame of ``gait``'s start module, one steady
    module and its stop module on ``robot`` (docs/method.md §6.4)."""
    short = gait.with_overrides({"steps": 1}, source="reach check")
    try:
        WholeBodyIK(robot).solve_frames(plan_walk(short).frames(), short.gait.k_h)
    except HarmonicGaitError:
        return False
    return True


def largest_reachable_step(gait: Gait, robot: Robot, *, upper: float) -> float:
    """The longest ``step_length`` below ``upper`` [m] the legs reach (:func:`reaches`),
    by bisection to :data:`REACH_TOLERANCE`; 0 when none does.

    Reachability is taken as monotone in the step: a step the legs reach, they reach
    shorter too.
    """
    lo, hi = 0.0, upper
    while hi - lo > REACH_TOLERANCE:
        mid = 0.5 * (lo + hi)
        if reaches(gait.with_overrides({"step_length": mid}, source="reach check"), robot):
            lo = mid
        else:
            hi = mid
    return lo


# ---------------------------------------------------------------------------------------
# checks
# ---------------------------------------------------------------------------------------


def check_gait_on_robot(gait: Gait, robot: Robot) -> tuple[str, ...]:
    """What will not work with ``gait`` on ``robot``, before anything runs (docs/method.md §14).

    Returns one line per finding (empty: nothing found):

    - the CoM target leaves the support sole in single support
      (:func:`com_outside_sole`);
    - the drives are too weak for the robot's weight (:func:`drive_warnings`).

    Raises:
        GaitError: the gait cannot be planned (as :func:`~harmonic_gait.gait.walk.plan_walk`).
        RobotModelError: a foot of ``robot`` has no geometry.
    """
    dim = robot_dimensions(robot)
    found = com_outside_sole(gait, dim)
    return ((found,) if found else ()) + drive_warnings(robot, dim)


def com_outside_sole(gait: Gait, dimensions: RobotDimensions) -> str:
    """Where the CoM target leaves the support sole in single support (``""``: never).

    In every frame of the walk planned single support (the swing sole more than
    :data:`~harmonic_gait.gait.frames.LIFT_HEIGHT` above its support), the CoM target
    ``(com_x, com_y)`` is written in the support sole's frame (rotated by the support
    yaw :math:`\\psi`):

    .. math::

        \\begin{pmatrix} \\Delta x \\\\ \\Delta y \\end{pmatrix} = R(-\\psi)
        \\begin{pmatrix} com_x - x_s \\\\ com_y - y_s \\end{pmatrix},

    and compared with that sole's patch (:attr:`RobotDimensions.sole_bounds`).
    """
    frames = plan_walk(gait).frames()
    single = frames.single_support
    if not np.any(single):
        return ""
    support = frames.support[single]
    psi = support[:, 5]
    rel_x = frames["com_x"][single] - support[:, 0]
    rel_y = frames["com_y"][single] - support[:, 1]
    dx = np.cos(psi) * rel_x + np.sin(psi) * rel_y
    dy = -np.sin(psi) * rel_x + np.cos(psi) * rel_y
    left_support = frames.swing_side[single] < 0
    bounds = np.where(
        left_support[:, None],
        np.array(dimensions.sole_bounds["left"]),
        np.array(dimensions.sole_bounds["right"]),
    )
    excess = np.max(
        np.stack(
            [bounds[:, 0] - dx, dx - bounds[:, 1], bounds[:, 2] - dy, dy - bounds[:, 3]], axis=1
        ),
        axis=1,
    )
    worst = int(np.argmax(excess))
    if excess[worst] <= 0.0:
        return ""
    side = "left" if left_support[worst] else "right"
    t = float(frames.t[single][worst])
    return (
        f"{gait.source}: the CoM target leaves the {side} support sole of {dimensions.name} "
        f"by {excess[worst] * 1e3:.1f} mm at t = {t:.2f} s (CoM {dx[worst]:+.3f}, "
        f"{dy[worst]:+.3f} m from the sole centre; sole {dimensions.foot_length:.3f} x "
        f"{dimensions.foot_width:.3f} m); lower com_shift or com_lead (docs/method.md §14)"
    )


@dataclass(frozen=True)
class StanceTorque:
    """Static torque one stance-leg joint needs (:func:`stance_torques`).

    Attributes:
        joint: joint name.
        role: its role (``knee``, ...).
        lever: horizontal distance in [m] from the joint axis to the vertical through the
            sole centre, across the axis.
        torque: the torque :math:`M g \\cdot` lever in [N m].
        available: the most the drive gives at this joint in [N m]: the drive's torque
            limit, or the joint's own ``actuatorfrcrange`` when smaller.
    """

    joint: str
    role: str
    lever: float
    torque: float
    available: float


def stance_torques(robot: Robot, torque_limit: float) -> tuple[StanceTorque, ...]:
    """Static torque each joint of a stance leg needs to hold the robot on one foot.

    The robot stands in its nominal stance (the robot file's bent knees) on the left
    sole with its whole weight :math:`M g` over the sole centre :math:`c`. Joint
    :math:`j` with axis :math:`a_j` through :math:`p_j` then carries

    .. math::

        \\tau_j = \\big|a_j \\cdot \\big((c - p_j) \\times (0, 0, -M g)\\big)\\big|

    (an upper bound: the links below the joint are not carried by it). Mostly the knee:
    the shank length times the sine of half the knee bend is its lever.

    Args:
        robot: the robot.
        torque_limit: the drive's torque limit in [N m] (``[simulation.drive]``).
    """
    m, d = robot.model, robot.make_data()
    leg = robot.legs[SIDES[0]]
    centre = d.site_xpos[leg.sole_site_id]
    weight_n = robot.total_mass * float(np.linalg.norm(m.opt.gravity))
    weight = np.array([0.0, 0.0, -weight_n])
    out = []
    for joint, role, j in zip(leg.joints, leg.roles, leg.joint_ids, strict=True):
        axis = d.xaxis[j]
        arm = centre - d.xanchor[j]
        torque = abs(float(axis @ np.cross(arm, weight)))
        lever = torque / weight_n
        available = torque_limit
        if m.jnt_actfrclimited[j]:
            available = min(available, float(np.max(np.abs(m.jnt_actfrcrange[j]))))
        out.append(StanceTorque(joint, role, lever, torque, available))
    return tuple(out)


def _drive_table(robot: Robot) -> tuple[dict[str, Any], bool]:
    """The robot's ``[simulation.drive]`` over the laboratory biped's (the simulation's
    defaults), and whether the robot file has the table."""
    lab = dict(load_robot_config(LAB_BIPED).simulation.get("drive", {}))
    own = robot.config.simulation.get("drive")
    if isinstance(own, dict):
        return {**lab, **own}, True
    return lab, False


def drive_warnings(robot: Robot, dimensions: RobotDimensions) -> tuple[str, ...]:
    """Warnings when the robot's drives are too weak for its weight (docs/method.md §14).

    With the static torques :math:`\\tau_j` of :func:`stance_torques`:

    - a joint whose available torque is below :math:`\\tau_j` cannot hold the stance;
    - a position gain with :math:`k_p \\cdot \\theta_{max} < \\tau_j`
      (:math:`\\theta_{max}` = :data:`STATIC_SAG_LIMIT`) sags more than that under the
      weight alone;
    - a robot file without ``[simulation.drive]`` (other than the laboratory biped's)
      simulates with the laboratory biped's drives, made for its mass.

    A drive table the simulation would refuse is left to the simulation's own error.
    """
    drive, own = _drive_table(robot)
    kp, limit = drive.get("kp"), drive.get("torque_limit")
    if not all(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in (kp, limit)):
        return ()
    torques = stance_torques(robot, float(limit))  # type: ignore[arg-type]
    weight = f"{dimensions.mass:.1f} kg on one foot"
    out = []
    short = [s for s in torques if s.available < s.torque]
    if short:
        s = max(short, key=lambda s: s.torque / s.available)
        out.append(
            f"{robot.path}: drives too weak for {weight}: {s.joint} ({s.role}) gives at most "
            f"{s.available:.4g} N m, the stance needs {s.torque:.4g} N m (weight x "
            f"{s.lever:.3f} m lever, docs/method.md §14)"
        )
    s = max(torques, key=lambda s: s.torque)
    sag = s.torque / float(kp)  # type: ignore[arg-type]
    if sag > STATIC_SAG_LIMIT:
        out.append(
            f"{robot.path}: drives too weak for {weight}: simulation.drive.kp = {kp:.4g} "
            f"N m/rad lets {s.joint} ({s.role}) sag {sag:.3f} rad under {s.torque:.4g} N m "
            f"(allowed: {STATIC_SAG_LIMIT} rad, kp >= {s.torque / STATIC_SAG_LIMIT:.4g} "
            "N m/rad; docs/method.md §14)"
        )
    if not own and robot.path.resolve() != LAB_BIPED.resolve():
        out.append(
            f"{robot.path}: no [simulation.drive] table: the simulation uses the laboratory "
            f"biped's drives (kp {kp:.4g} N m/rad, {limit:.4g} N m, made for "
            f"{reference_dimensions().mass:.0f} kg); `hgait robot init` writes drives scaled "
            f"to a {dimensions.mass:.1f} kg robot"
        )
    return tuple(out)


__all__ = [
    "COM_SOLE_FRACTION",
    "LENGTH_COMPONENTS",
    "REACH_MARGIN",
    "REACH_TOLERANCE",
    "STATIC_SAG_LIMIT",
    "RobotDimensions",
    "ScaledField",
    "ScaledGait",
    "StanceTorque",
    "check_gait_on_robot",
    "com_outside_sole",
    "drive_warnings",
    "largest_reachable_step",
    "reaches",
    "reference_dimensions",
    "robot_dimensions",
    "scale_gait",
    "stance_torques",
]
