"""Motion modules and walks: from gait parameters to the pose vector over time (docs/method.md §3).

A *module* is one step: its duration, swing side, heading, support-foot pose, the value
of S at its start and its elements. A *walk* is a start module (from a parallel stance),
``steps`` steady modules and a stop module that ends standing with the feet side by side.

Module geometry (module frame: yaw ``psi`` = the module heading, docs/method.md §3). With
``sigma = +1`` when the left foot swings and ``-1`` when the right one does, ``w`` the
foot spacing and ``L`` the step length, the swing foot lands at

.. math::

    p_{land} = p_{support} + R_z(\\psi) \\begin{bmatrix} d \\\\ \\sigma w \\end{bmatrix},
    \\qquad d = L \\text{ (start, steady)}, \\; 0 \\text{ (stop)}

(a heading change rotates the next foothold about the support foot). The CoM moves in
double support to the point inside the support foot by ``(w - com_shift)/2`` toward the
middle (and ``com_lead`` ahead of its centre), where it stays in single support; in the stop module it returns to the middle of
the feet. Element changes of ``swing_x, swing_y`` and ``com_x, com_y`` act in the module
frame and are rotated to the world frame:

.. math::

    \\begin{bmatrix} s_x \\\\ s_y \\end{bmatrix}(t) =
    \\begin{bmatrix} s_x \\\\ s_y \\end{bmatrix}(t_0) + R_z(\\psi)
    \\sum_j \\begin{bmatrix} \\Delta s_{x,j}(t) \\\\ \\Delta s_{y,j}(t) \\end{bmatrix}

Lateral template quantities (``com_shift`` direction, ``body_tilt``, mirrored extra
elements) change sign with the swing side. Extra ``[[element]]`` entries hold their
change like every element: what they leave changed at the end of a module (a CoM
offset, a moved foothold) is where the next module starts, so S stays continuous and
the next module's generated CoM elements take the CoM on to their own target. The walk is data until evaluated; evaluation
is pure (time array in, :class:`~harmonic_gait.gait.frames.Frames` out).
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from harmonic_gait.exceptions import ConfigError, GaitError
from harmonic_gait.gait.elements import (
    Element,
    element_acceleration,
    element_value,
    evaluate_element,
)
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.gait.pose import INDEX, LATERAL, LEFT, N_COMPONENTS, RIGHT, FootPose, side_name

ModuleKind = Literal["start", "steady", "stop"]

_SX, _SY, _SZ, _SYAW = INDEX["swing_x"], INDEX["swing_y"], INDEX["swing_z"], INDEX["swing_yaw"]
_CX, _CY = INDEX["com_x"], INDEX["com_y"]
_BODY = (INDEX["body_roll"], INDEX["body_pitch"], INDEX["body_yaw"])
_HORIZONTAL = {_SX: 0, _SY: 1, _CX: 2, _CY: 3}
"""Columns whose element changes act in the module frame (rotated by the heading)."""

_EPS_TIME = 1e-9
_EPS_GROUND = 1e-9


def _rot2(psi: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(psi), math.sin(psi)
    return c * x - s * y, s * x + c * y


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


@dataclass(frozen=True)
class WalkState:
    """State of the robot at a module boundary (both feet down).

    Attributes:
        t: time in [s].
        left: left sole pose (world).
        right: right sole pose (world).
        com_x, com_y: CoM ground projection in [m] (world).
        body: extra body angles ``(roll, pitch, yaw)`` in [rad].
        heading: walking direction (yaw of the last module frame) in [rad].
        next_swing: side that swings next, +1 left / -1 right.
        next_index: index of the next module.
    """

    t: float
    left: FootPose
    right: FootPose
    com_x: float
    com_y: float
    body: tuple[float, float, float]
    heading: float
    next_swing: int
    next_index: int = 0

    @classmethod
    def standing(cls, gait: Gait, *, x: float = 0.0, y: float = 0.0) -> WalkState:
        """Parallel stance: feet side by side about ``(x, y)``, CoM between them."""
        p = gait.gait
        psi = p.heading
        lx, ly = _rot2(psi, 0.0, 0.5 * p.foot_spacing)
        return cls(
            t=0.0,
            left=FootPose(x + lx, y + ly, 0.0, 0.0, 0.0, psi),
            right=FootPose(x - lx, y - ly, 0.0, 0.0, 0.0, psi),
            com_x=x,
            com_y=y,
            body=(0.0, 0.0, 0.0),
            heading=psi,
            next_swing=LEFT if p.first_swing == "left" else RIGHT,
        )

    def foot(self, side: int) -> FootPose:
        """Pose of the ``side`` foot (+1 left, -1 right)."""
        return self.left if side > 0 else self.right


@dataclass(frozen=True)
class Module:
    """One motion module (docs/method.md §3).

    Attributes:
        index: position in the walk (0 = start module).
        kind: ``"start"``, ``"steady"`` or ``"stop"``.
        t_start: start time in [s].
        duration: duration in [s].
        swing_side: +1 left swings, -1 right swings.
        heading: yaw of the module frame in [rad]; element changes of the horizontal
            components act along it.
        support: support-foot pose (constant during the module).
        start: S at the start of the module, shape (11,), world frame.
        elements: the elements, in the module frame, already mirrored for the side.
        landing: where the swing foot lands.
        com_end: CoM ground projection ``(x, y)`` in [m] at the end of the module.
    """

    index: int
    kind: ModuleKind
    t_start: float
    duration: float
    swing_side: int
    heading: float
    support: FootPose
    start: NDArray[np.float64]
    elements: tuple[Element, ...]
    landing: FootPose
    com_end: tuple[float, float]
    # per-frame caches, filled in by __post_init__
    _fast: tuple[tuple[int, bool, float, float, float], ...] = field(
        init=False, repr=False, compare=False
    )
    _start_list: list[float] = field(init=False, repr=False, compare=False)
    _cs: tuple[float, float] = field(init=False, repr=False, compare=False)

    @property
    def t_end(self) -> float:
        """End time in [s]."""
        return self.t_start + self.duration

    def end_state(self) -> WalkState:
        """State after this module (the landed swing foot becomes a support foot)."""
        body = tuple(
            float(self.start[i] + sum(e.H for e in self.elements if e.index == i)) for i in _BODY
        )
        left = self.landing if self.swing_side > 0 else self.support
        right = self.support if self.swing_side > 0 else self.landing
        return WalkState(
            t=self.t_end,
            left=left,
            right=right,
            com_x=self.com_end[0],
            com_y=self.com_end[1],
            body=body,  # type: ignore[arg-type]
            heading=self.heading,
            next_swing=-self.swing_side,
            next_index=self.index + 1,
        )

    def knots(self, column: int | None = None) -> NDArray[np.float64]:
        """Module times [s] where S is not smooth: the module's ends and every element's
        start and end (of the elements on ``column`` only, if given), sorted, unique.

        Between knots every element is a single analytic piece; at a knot the acceleration
        of a harmonic element (and the velocity of a linear one) jumps.
        """
        elems = [e for e in self.elements if column is None or e.index == column]
        return np.unique([0.0, self.duration, *(e.t_b for e in elems), *(e.t_end for e in elems)])

    def evaluate(
        self, tau: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """S, dS/dt, d2S/dt2 at module times ``tau`` [s], each of shape (n, 11)."""
        n = tau.shape[0]
        pos = np.zeros((n, N_COMPONENTS))
        vel = np.zeros((n, N_COMPONENTS))
        acc = np.zeros((n, N_COMPONENTS))
        for e in self.elements:
            p, v, a = evaluate_element(e.kind, e.t_b, e.T, e.H, tau)
            pos[:, e.index] += p
            vel[:, e.index] += v
            acc[:, e.index] += a
        c, s = math.cos(self.heading), math.sin(self.heading)
        if s != 0.0 or c != 1.0:
            for arr in (pos, vel, acc):
                for ix, iy in ((_SX, _SY), (_CX, _CY)):
                    x, y = arr[:, ix].copy(), arr[:, iy]
                    arr[:, ix] = c * x - s * y
                    arr[:, iy] = s * x + c * y
        pos += self.start
        return pos, vel, acc

    def value_into(self, tau: float, out: list[float]) -> None:
        """Per-frame path: write S at module time ``tau`` into the list ``out`` (no numpy).

        Each element's change is :func:`~harmonic_gait.gait.elements.element_value`, the
        scalar form of :func:`~harmonic_gait.gait.elements.evaluate_element` that
        :meth:`evaluate` uses (both tested against each other).
        """
        out[:] = self._start_list
        dx_s = dy_s = dx_c = dy_c = 0.0
        for idx, linear, t_b, T, H in self._fast:
            if tau <= t_b:
                continue
            ds = element_value(linear, t_b, T, H, tau)
            if idx == _SX:
                dx_s += ds
            elif idx == _SY:
                dy_s += ds
            elif idx == _CX:
                dx_c += ds
            elif idx == _CY:
                dy_c += ds
            else:
                out[idx] += ds
        c, s = self._cs
        out[_SX] += c * dx_s - s * dy_s
        out[_SY] += s * dx_s + c * dy_s
        out[_CX] += c * dx_c - s * dy_c
        out[_CY] += s * dx_c + c * dy_c

    def com_acceleration(self, tau: float) -> tuple[float, float]:
        """Per-frame path: the planned CoM acceleration ``(com_x, com_y)`` in [m/s^2] at
        module time ``tau`` [s], in the world frame (no numpy; :meth:`evaluate`'s
        acceleration, by :func:`~harmonic_gait.gait.elements.element_acceleration`)."""
        ax = ay = 0.0
        for idx, linear, t_b, T, H in self._fast:
            if idx == _CX:
                ax += element_acceleration(linear, t_b, T, H, tau)
            elif idx == _CY:
                ay += element_acceleration(linear, t_b, T, H, tau)
        c, s = self._cs
        return c * ax - s * ay, s * ax + c * ay

    def __post_init__(self) -> None:
        fast = tuple((e.index, e.kind == "linear", e.t_b, e.T, e.H) for e in self.elements)
        object.__setattr__(self, "_fast", fast)
        object.__setattr__(self, "_start_list", [float(v) for v in self.start])
        object.__setattr__(self, "_cs", (math.cos(self.heading), math.sin(self.heading)))


def plan_module(gait: Gait, state: WalkState, kind: ModuleKind, turn: float = 0.0) -> Module:
    """Build the next module of a walk from the state the previous one left (docs/method.md §3).

    The steps: the extra ``[[element]]`` entries of this module, the foothold they move,
    the generated elements (swing foot, body tilt, CoM), the module's duration, and S at
    its start.

    Args:
        gait: the validated gait (parameters, timing windows, extra elements).
        state: robot state at the start of the module.
        kind: ``"start"``, ``"steady"`` or ``"stop"``.
        turn: heading change of this module in [rad] (steady modules only).

    Raises:
        ConfigError: an element does not fit in its module.
        GaitError: the feet would cross or collide, or the swing foot would go underground.
    """
    sigma = state.next_swing
    support = state.foot(-sigma)
    psi = _wrap(state.heading + (turn if kind == "steady" else 0.0))
    extras, net = _extra_elements(gait, kind, state.next_index, sigma)
    forward = 0.0 if kind == "stop" else gait.gait.step_length
    land_fwd, land_lat = forward + net[_SX], sigma * gait.gait.foot_spacing + net[_SY]
    landing = _landing(support, psi, land_fwd, land_lat, net)
    _check_footholds(gait, support, landing, sigma, state.next_index, psi - state.heading)
    elements = _swing_elements(gait, state, psi, forward)
    sx, sy = _rot2(-psi, state.foot(sigma).x - support.x, state.foot(sigma).y - support.y)
    _check_swing_path(gait, sx, sy, land_fwd, land_lat, state.next_index, sigma)
    com_elements, com_end = _com_elements(gait, state, kind, psi, landing)
    elements += com_elements
    ex, ey = _rot2(psi, net[_CX], net[_CY])
    com_end = (com_end[0] + ex, com_end[1] + ey)
    elements += extras
    module = Module(
        index=state.next_index,
        kind=kind,
        t_start=state.t,
        duration=_module_duration(gait, kind, state.next_index, elements),
        swing_side=sigma,
        heading=psi,
        support=support,
        start=_start_of(state),
        elements=tuple(elements),
        landing=landing,
        com_end=com_end,
    )
    _check_ground(gait, module)
    return module


def _extra_elements(
    gait: Gait, kind: ModuleKind, index: int, sigma: int
) -> tuple[list[Element], NDArray[np.float64]]:
    """The ``[[element]]`` entries of module ``index`` (mirrored for the swing side), and
    the net change they leave on every component of S (it carries into the next module)."""
    scale = gait.time_scale
    extras: list[Element] = []
    net = np.zeros(N_COMPONENTS)
    for k, extra in enumerate(gait.element):
        if not _applies(extra.modules, kind, index):
            continue
        H = extra.H
        if extra.mirror and extra.component in LATERAL:
            H *= sigma
        label = extra.name or f"element.{k}"
        t_b, T = extra.t_b * scale, extra.T * scale
        if extra.kind == "bump":
            half = 0.5 * T
            extras.append(Element(extra.component, t_b, half, H, "harmonic", label))
            extras.append(Element(extra.component, t_b + half, half, -H, "harmonic", label))
            continue
        extras.append(Element(extra.component, t_b, T, H, extra.kind, label))
        net[INDEX[extra.component]] += H
    return extras, net


def _landing(
    support: FootPose, psi: float, land_fwd: float, land_lat: float, net: NDArray[np.float64]
) -> FootPose:
    """Where the swing foot lands: ``(land_fwd, land_lat)`` in the module frame from the
    support foot, lifted and turned by what the extra elements leave (``net``)."""
    lx, ly = _rot2(psi, land_fwd, land_lat)
    return FootPose(
        support.x + lx,
        support.y + ly,
        support.z + net[_SZ],
        net[_SZ + 1],
        net[_SZ + 2],
        psi + net[_SYAW],
    )


def _generated(gait: Gait, name: str, component: str, H: float) -> list[Element]:
    """The generated element ``name`` of ``[timing]`` on ``component`` (none if ``H = 0``)."""
    if H == 0.0:
        return []
    win = getattr(gait.timing, name)
    scale = gait.time_scale
    return [Element(component, win.t_b * scale, win.T * scale, H, "harmonic", name)]


def _swing_elements(gait: Gait, state: WalkState, psi: float, forward: float) -> list[Element]:
    """Swing-foot transfer and turn (module frame), lift and two-phase lowering
    (docs/method.md §4, Table 2), and the body tilt countering the lift and its return."""
    p, tm = gait.gait, gait.timing
    sigma = state.next_swing
    support, swing0 = state.foot(-sigma), state.foot(sigma)
    sx, sy = _rot2(-psi, swing0.x - support.x, swing0.y - support.y)
    fast = tm.lower_fast_fraction * p.lift_height
    return [
        *_generated(gait, "transfer", "swing_x", forward - sx),
        *_generated(gait, "transfer", "swing_y", sigma * p.foot_spacing - sy),
        *_generated(gait, "turn", "swing_yaw", _wrap(psi - swing0.yaw)),
        *_generated(gait, "lift", "swing_z", p.lift_height),
        *_generated(gait, "lower_fast", "swing_z", -fast),
        *_generated(gait, "lower_slow", "swing_z", -(p.lift_height - fast)),
        *_generated(gait, "tilt", "body_roll", sigma * p.body_tilt),
        *_generated(gait, "tilt_return", "body_roll", -sigma * p.body_tilt),
    ]


def _com_elements(
    gait: Gait, state: WalkState, kind: ModuleKind, psi: float, landing: FootPose
) -> tuple[list[Element], tuple[float, float]]:
    """CoM onto the support foot during double support (``com_lead`` ahead of its centre,
    ``(foot_spacing - com_shift) / 2`` inside it), back between the feet in the stop
    module; and where the CoM ends, ``(x, y)`` in [m] (world)."""
    p = gait.gait
    sigma = state.next_swing
    support = state.foot(-sigma)
    inset = 0.5 * (p.foot_spacing - p.com_shift)
    ix, iy = _rot2(support.yaw, p.com_lead, sigma * inset)
    com_target = (support.x + ix, support.y + iy)
    cx, cy = _rot2(-psi, com_target[0] - state.com_x, com_target[1] - state.com_y)
    elements = [
        *_generated(gait, "com_forward", "com_x", cx),
        *_generated(gait, "com_sideways", "com_y", cy),
    ]
    if kind != "stop":
        return elements, com_target
    mid = (0.5 * (support.x + landing.x), 0.5 * (support.y + landing.y))
    rx, ry = _rot2(-psi, mid[0] - com_target[0], mid[1] - com_target[1])
    elements += _generated(gait, "com_return", "com_x", rx)
    elements += _generated(gait, "com_return", "com_y", ry)
    return elements, mid


def _module_duration(gait: Gait, kind: ModuleKind, index: int, elements: list[Element]) -> float:
    """``T_m`` (the stop module lasts until its last element ends).

    Raises:
        ConfigError: an element ends after its module.
    """
    duration = gait.gait.module_duration
    if kind == "stop":
        duration = max(duration, max(e.t_end for e in elements))
    for e in elements:
        if e.t_end > duration + _EPS_TIME:
            raise ConfigError(
                gait.source,
                _field_of(gait, e),
                f"t_b + T = {e.t_end:.6g} s",
                f"module {index} ({kind}) lasts {duration:.6g} s; "
                "an element must end within its module",
            )
    return duration


def _start_of(state: WalkState) -> NDArray[np.float64]:
    """S at the start of the next module, shape (11,): the foot about to swing, the CoM
    and the body angles the previous module left."""
    start = np.zeros(N_COMPONENTS)
    start[_SX : _SYAW + 1] = state.foot(state.next_swing).as_array()
    start[_CX], start[_CY] = state.com_x, state.com_y
    start[list(_BODY)] = state.body
    return start


def _applies(modules: str | Sequence[str] | Sequence[int], kind: str, index: int) -> bool:
    """Whether an ``[[element]]`` with ``modules`` goes into module ``index`` of ``kind``."""
    if isinstance(modules, list):
        return kind in modules if modules and isinstance(modules[0], str) else index in modules
    return modules == "all" or modules == kind


def _field_of(gait: Gait, e: Element) -> str:
    if e.name.startswith("element."):
        return e.name
    for k, extra in enumerate(gait.element):
        if extra.name and extra.name == e.name:
            return f"element.{k}"
    return f"timing.{e.name}"


def _check_footholds(
    gait: Gait, support: FootPose, landing: FootPose, sigma: int, index: int, turn: float
) -> None:
    """The landing foot stays on its own side of the support foot by a foot width."""
    p = gait.gait
    _, lateral = _rot2(-support.yaw, landing.x - support.x, landing.y - support.y)
    if sigma * lateral < p.foot_width - 1e-12:
        if turn != 0.0:
            field_name, value = "gait.turn_per_step", turn
            hint = "use a smaller turn per step or a shorter step"
        else:
            field_name, value = "gait.foot_spacing", p.foot_spacing
            hint = "use a wider foot spacing"
        raise GaitError(
            f"{gait.source}: {field_name} = {value:.6g}: module {index} would place the "
            f"{side_name(sigma)} foot {sigma * lateral:.3f} m to its side of the support foot "
            f"(the feet cross or overlap); allowed: at least foot_width = {p.foot_width} m "
            f"({hint})"
        )


def _check_swing_path(
    gait: Gait, x0: float, y0: float, x1: float, y1: float, index: int, sigma: int
) -> None:
    """The swing sole never overlaps the support sole while passing it (module frame)."""
    p = gait.gait
    s = np.linspace(0.0, 1.0, 101)
    x = x0 + (x1 - x0) * s
    y = y0 + (y1 - y0) * s
    close = np.abs(x) < p.foot_length
    if np.any(close & (sigma * y < p.foot_width - 1e-12)):
        gap = float(np.min(sigma * y[close]))
        raise GaitError(
            f"{gait.source}: gait.foot_spacing = {p.foot_spacing}: in module {index} the "
            f"{side_name(sigma)} swing foot passes {gap:.3f} m beside the support foot, into "
            f"it; allowed: foot_spacing >= foot_width = {p.foot_width} m"
        )


def _check_ground(gait: Gait, module: Module) -> None:
    """The swing foot never goes below the support foot's ground level."""
    if not any(e.index == _SZ for e in module.elements):
        return
    knots = module.knots(_SZ)
    tau = np.unique(np.concatenate([np.linspace(a, b, 41) for a, b in itertools.pairwise(knots)]))
    z = module.evaluate(tau)[0][:, _SZ] - module.support.z
    i = int(np.argmin(z))
    if z[i] < -_EPS_GROUND:
        raise GaitError(
            f"{gait.source}: timing.lower_fast_fraction / element swing_z: in module "
            f"{module.index} the swing foot goes {-z[i]:.4f} m below the ground at "
            f"t = {module.t_start + tau[i]:.3f} s; allowed: swing_z >= ground (0 m)"
        )
    if abs(z[-1]) > 1e-9:
        raise GaitError(
            f"{gait.source}: element swing_z: module {module.index} ends with the swing foot "
            f"{z[-1]:.4f} m above the ground; allowed: the swing foot lands (0 m)"
        )


@dataclass
class Walk:
    """A whole walk: modules back to back (docs/method.md §3).

    Attributes:
        modules: the modules in time order (start, steady..., stop).
        com_z: whole-robot CoM height in [m].
        gait: the gait it was built from.
    """

    modules: list[Module]
    com_z: float
    gait: Gait
    _starts: list[float] = field(init=False, repr=False, compare=False)
    """Start time of every module in [s] (for the module lookup)."""

    def __post_init__(self) -> None:
        self._starts = [m.t_start for m in self.modules]

    @property
    def duration(self) -> float:
        """Total duration in [s]."""
        return self.modules[-1].t_end

    @property
    def steady(self) -> list[Module]:
        """The steady modules."""
        return [m for m in self.modules if m.kind == "steady"]

    def module_at(self, t: float) -> Module:
        """The module that contains time ``t`` [s] (the last one past the end)."""
        i = bisect.bisect_right(self._starts, t) - 1
        return self.modules[min(max(i, 0), len(self.modules) - 1)]

    def evaluate(self, t: ArrayLike) -> Frames:
        """Frames at times ``t`` [s] (vectorised; times clamp to the walk's ends)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = t.shape[0]
        starts = np.asarray(self._starts)
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.modules) - 1)
        pose = np.empty((n, N_COMPONENTS))
        vel = np.empty((n, N_COMPONENTS))
        acc = np.empty((n, N_COMPONENTS))
        support = np.empty((n, 6))
        side = np.empty(n, dtype=np.int64)
        # frames are usually sorted: process contiguous runs of one module
        order = np.argsort(idx, kind="stable")
        sorted_idx = idx[order]
        bounds = np.flatnonzero(np.diff(sorted_idx)) + 1
        for run in np.split(order, bounds):
            if run.size == 0:
                continue
            m = self.modules[int(idx[run[0]])]
            tau = np.clip(t[run] - m.t_start, 0.0, m.duration)
            p, v, a = m.evaluate(tau)
            pose[run], vel[run], acc[run] = p, v, a
            support[run] = m.support.as_array()
            side[run] = m.swing_side
        return Frames(
            t=t,
            module=idx.astype(np.int64),
            swing_side=side,
            pose=pose,
            velocity=vel,
            acceleration=acc,
            support=support,
            com_z=self.com_z,
            meta={"gait": self.gait.gait.name},
        )

    def knots(self) -> NDArray[np.float64]:
        """Walk times [s] where S is not smooth (see :meth:`Module.knots`), sorted."""
        return np.unique(np.concatenate([m.t_start + m.knots() for m in self.modules]))

    def times(self, rate: float | None = None) -> NDArray[np.float64]:
        """Frame times ``0, 1/rate, ...`` and the end of the walk, [s].

        A walk whose duration is not a multiple of ``1/rate`` (a fitted stop module, say)
        gets one last, shorter interval, so that the frames always end on the walk's last
        pose (at rest) and a replay covers every module.
        """
        rate = self.gait.gait.rate if rate is None else rate
        if not (rate > 0 and math.isfinite(rate)):
            raise ConfigError(self.gait.source, "rate", rate, "frame rate must be > 0 Hz")
        n = math.floor(self.duration * rate + 1e-9) + 1
        t = np.arange(n) / rate
        if self.duration - t[-1] > _EPS_TIME:
            t = np.append(t, self.duration)
        return t

    def frames(self, rate: float | None = None) -> Frames:
        """Frames at a fixed ``rate`` in [Hz] (default: the gait's ``rate``)."""
        return self.evaluate(self.times(rate))

    def pose_at(self, t: float, out: list[float] | None = None) -> list[float]:
        """Per-frame path: S at time ``t`` [s] as a list of 11 floats (reuses ``out``)."""
        if out is None:
            out = [0.0] * N_COMPONENTS
        i = bisect.bisect_right(self._starts, t) - 1
        m = self.modules[min(max(i, 0), len(self.modules) - 1)]
        m.value_into(min(max(t - m.t_start, 0.0), m.duration), out)
        return out

    def footholds(self) -> NDArray[np.float64]:
        """Initial feet then every landing: rows ``[side, x, y, yaw]`` (side +1 left)."""
        first = self.modules[0]
        rows = [
            [-first.swing_side, first.support.x, first.support.y, first.support.yaw],
            [first.swing_side, first.start[_SX], first.start[_SY], first.start[_SYAW]],
        ]
        rows += [[m.swing_side, m.landing.x, m.landing.y, m.landing.yaw] for m in self.modules]
        return np.asarray(rows)


def plan_walk(
    gait: Gait,
    steps: int | None = None,
    *,
    turns: Sequence[float] | None = None,
    start: WalkState | None = None,
) -> Walk:
    """Build a walk: start module, ``steps`` steady modules, stop module (docs/method.md §3).

    Args:
        gait: the validated gait.
        steps: number of steady modules (default ``gait.steps``).
        turns: heading change of each steady module in [rad] (default ``gait.turns`` or
            ``turn_per_step`` for every step).
        start: the standing state to start from (default: parallel stance at the origin).

    Raises:
        ConfigError, GaitError: see :func:`plan_module`.
    """
    p = gait.gait
    steps = p.steps if steps is None else int(steps)
    if steps < 0:
        raise ConfigError(gait.source, "gait.steps", steps, "must be >= 0")
    if turns is None:
        if p.turns is not None:
            if len(p.turns) != steps:
                raise ConfigError(
                    gait.source,
                    "gait.turns",
                    f"{len(p.turns)} entries",
                    f"need one heading change per steady step ({steps})",
                )
            turns = p.turns
        else:
            turns = [p.turn_per_step] * steps
    elif len(turns) != steps:
        raise ConfigError("<library call>", "turns", len(turns), f"need {steps} entries")
    state = start or WalkState.standing(gait)
    kinds: list[tuple[ModuleKind, float]] = [("start", 0.0)]
    kinds += [("steady", float(x)) for x in turns]
    kinds.append(("stop", 0.0))
    modules = []
    for kind, turn in kinds:
        m = plan_module(gait, state, kind, turn)
        modules.append(m)
        state = m.end_state()
    return Walk(modules=modules, com_z=p.com_height, gait=gait)


__all__ = ["Module", "Walk", "WalkState", "plan_module", "plan_walk"]
