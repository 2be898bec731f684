"""The harmonic fit: gait elements identified from the simplified model (docs/method.md §9).

The paper starts from the CoM and swing-foot curves of a simplified model walking at a
constant mean speed (its Figs. 3 and 4) and approximates them piecewise by harmonic
elements. Here the simplified model is the periodic linear inverted pendulum of
:func:`harmonic_gait.simplified.lipm.solve_periodic`; the approximation is a least-squares
identification of the element parameters of one steady module of
:func:`harmonic_gait.gait.walk.plan_module`, then of the start and stop modules (below).

Target (module time :math:`\\tau \\in [0, T_m]`, positions relative to the support
sole centre, left-swing module, ``n`` samples): the pendulum's ``com_x``, ``com_y`` and
the swing foot's ``swing_x``, ``swing_z``. Model: the same four columns of the generated
module, a sum of elements (docs/method.md §1),

.. math::

    s_i(\\tau; \\theta) = s_i(0) + \\sum_j \\Delta s_{ij}(\\tau; t_{b,j}, T_j, H_j),
    \\qquad
    \\hat\\theta = \\arg\\min_\\theta \\sum_i \\sum_k
        \\big(s_i(\\tau_k; \\theta) - s_i^{LIP}(\\tau_k)\\big)^2,

solved by :func:`scipy.optimize.least_squares` (trust-region reflective) per component,
from two starts (the base gait's timing and the pendulum's phases), keeping the better.

Parameters, per component (docs/method.md §9; gait-file names in brackets):

- ``com_x``: the ``com_forward`` window (its change is fixed to ``L`` by the walk's
  geometry) and ``com_lead``, how far ahead of the support sole centre the CoM stands
  in single support (the pendulum's CoM leads the rear foot at a module boundary).
- ``com_y``: the ``com_sideways`` window and ``com_shift`` (the module's lateral CoM
  change).
- ``swing_x``: the ``transfer`` window (change fixed to ``2L``).
- ``swing_z``: the ``lift``, ``lower_fast`` and ``lower_slow`` windows, ``lift_height``
  and ``lower_fast_fraction``.
- layers (the paper's layering of corrective motions): ``layers`` pairs of harmonic
  ``[[element]]`` entries on each of ``com_x`` and ``com_y`` (``com_x_layer1_on``,
  ``com_x_layer1_off``, ...; steady modules, ``com_y`` mirrored with the swing side),
  ``+h`` over one window and ``-h`` over a later one -- ``t_b``, ``T`` of both and ``h``
  are fitted. They carry what the generated elements cannot: the pendulum's CoM keeps
  moving in single support (forward over the support foot and on; sideways further onto
  the support foot and back) and leaves the module with a velocity.

A pair has a zero net change because :func:`~harmonic_gait.gait.walk.plan_module` starts every
module from the *planned* CoM target of the previous one (extra elements are not carried
over): an element with a net change would make the CoM jump at the next module boundary.
For the same reason ``com_x`` at a module boundary is the rear foot's ``x`` plus
``com_lead``: the pendulum is ahead of the rear foot (3.1 cm at the paper's 0.08 m/s,
7.9 cm at 0.25 m/s), which ``com_lead`` takes up; it is still moving there, which the
harmonic elements (at rest at their ends) cannot follow.

Windows stay inside the module through the parametrisation: an ordered chain of times
:math:`0 \\le b_0 \\le b_1 \\le \\dots \\le T_m` is written as
:math:`b_k = b_{k-1} + f_k (T_m - b_{k-1})` with box bounds :math:`0 \\le f_k \\le 1`,
so every window ``[t_b, t_b + T]`` lies in ``[0, T_m]`` and windows in one chain keep
their order (lift before the lowering; the pair's halves in sequence).

The start and stop modules (docs/method.md §9.5) are fitted after the steady one, to the
whole pendulum walk from rest to rest (:func:`walk_target`: Kajita's preview control of
:func:`~harmonic_gait.simplified.lipm.solve_walk` started at rest, the stop module
followed until the CoM has all but settled, :func:`stop_target_duration`). The model is
that module of the walk planned from the steady fit (its generated elements, on the steady
windows and the walk's geometry); what is fitted is the module's own zero-net layer pairs
on ``com_x`` and ``com_y`` (``[[element]]`` entries with ``modules = ["start"]`` or
``["stop"]``) and, in the stop module, the ``com_return`` window -- by the same cost and
:func:`_solve_group` as the steady components. The steady layers then go into the steady
modules only.

The fitted gait keeps the base gait's other settings (foot spacing, body tilt, K_H,
steps, ...); the body-tilt windows follow the swing foot as in the paper's Table 2
(``tilt`` = ``lift``, ``tilt_return`` from the start of ``lower_fast`` to the end of
``lower_slow``), and ``turn`` follows ``transfer``. Its ``timing.module_duration`` is the
fitted module's ``T_m``, so windows in the file are in seconds of that module.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Final, Literal

import numpy as np
import scipy.optimize
from numpy.typing import NDArray
from pydantic import Field

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.elements import evaluate_element
from harmonic_gait.gait.gaitfile import WINDOW_NAMES, Gait, load_preset
from harmonic_gait.gait.pose import INDEX, LEFT
from harmonic_gait.gait.walk import Module, plan_walk
from harmonic_gait.robot.robotfile import Robot, load_robot_config
from harmonic_gait.simplified.arguments import (
    FIT_MODULES,
    NUMBER,
    SOURCE,
    WHOLE_NUMBER,
    Arguments,
    Count,
    FitModule,
    fit_modules,
    validated,
)
from harmonic_gait.simplified.lipm import (
    LipmSolution,
    LipmWalk,
    PeriodicGait,
    solve_periodic,
    solve_walk,
)

FloatArray = NDArray[np.float64]

FIT_COMPONENTS: Final[tuple[str, ...]] = ("com_x", "com_y", "swing_x", "swing_z")
"""The components the fit reproduces (docs/method.md §9)."""

LAYERED_COMPONENTS: Final[tuple[str, ...]] = ("com_x", "com_y")
"""The components that carry zero-net layer pairs (docs/method.md §9.5)."""

PREVIEW_DT: Final[float] = 0.005
"""Sample time in [s] of the preview control that gives the start and stop targets
(docs/method.md §9.4, §9.5)."""

STOP_SETTLE_TIME_CONSTANTS: Final[float] = 3.0
"""How long the stop module's target runs on after the pendulum's last ZMP motion, in
pendulum time constants ``1 / omega``: the bounded CoM then has covered all but
``e^{-3}`` (5 %) of its remaining way to the middle of the feet (docs/method.md §9.5)."""

_MIN_FRACTION: Final[float] = 1e-3
"""Smallest duration fraction of a chain (keeps every ``T > 0``)."""


# -- the target: one steady module of the pendulum --------------------------------------


@dataclass(frozen=True)
class FitTarget:
    """The simplified model's curves of one module, as a left-swing module (docs/method.md §9).

    Positions are relative to the support sole centre (x forward, y left; a right-swing
    module is mirrored, ``com_y`` times -1); ``tau`` is the time since the start of the
    module.

    Attributes:
        tau: sample times in [s], shape (n,), ``0 .. T_m`` (the stop module: longer,
            :func:`walk_target`).
        curves: ``com_x, com_y, swing_x, swing_z`` in [m], shape (n, 4)
            (:data:`FIT_COMPONENTS` order).
        rates: their time derivatives in [m/s], shape (n, 4).
        model: the pendulum solution the curves come from: the periodic module
            (steady) or the whole walk (start, stop).
        kind: ``"start"``, ``"steady"`` or ``"stop"``.
    """

    tau: FloatArray
    curves: FloatArray
    rates: FloatArray
    model: PeriodicGait | LipmWalk
    kind: FitModule = "steady"

    @property
    def module_duration(self) -> float:
        """``T_m = L / v`` in [s]."""
        return self.model.module_duration

    @property
    def duration(self) -> float:
        """The span of the samples, ``tau[-1]``, in [s]."""
        return float(self.tau[-1])


class _TargetOptions(Arguments):
    prefix: ClassVar[str] = "fit"
    samples: Annotated[int, WHOLE_NUMBER, Field(ge=20)]


def periodic_target(model: PeriodicGait, samples: int = 401) -> FitTarget:
    """Sample one module of a periodic pendulum gait relative to its support foot.

    Args:
        model: from :func:`~harmonic_gait.simplified.lipm.solve_periodic` (any swing side; a
            right-swing module is mirrored to the left-swing convention of the fit).
        samples: number of samples over ``[0, T_m]``, >= 20.

    Raises:
        ConfigError: on fewer than 20 samples.
    """
    validated(_TargetOptions, samples=samples)
    T_m = model.module_duration
    tau = np.linspace(0.0, T_m, samples)
    support = model.footholds["support"]
    sol = model.evaluate(tau, wrap=False)
    sw = model.swing(tau, wrap=False)
    com = sol.com - support
    curves = np.column_stack(
        [com[:, 0], com[:, 1], sw.position[:, 0] - support[0], sw.position[:, 2]]
    )
    rates = np.column_stack(
        [sol.com_velocity[:, 0], sol.com_velocity[:, 1], sw.velocity[:, 0], sw.velocity[:, 2]]
    )
    if model.swing_side != LEFT:
        curves[:, 1] *= -1.0
        rates[:, 1] *= -1.0
    return FitTarget(tau=tau, curves=curves, rates=rates, model=model)


def stop_target_duration(walk: LipmWalk) -> float:
    """Span of the stop module's target in [s] (docs/method.md §9.5).

    .. math::

        T_{stop} = T_m + T_{ds} + \\frac{n_s}{\\omega}

    the stop module's single support, its final double support (the ZMP back to the
    middle of the feet) and :data:`STOP_SETTLE_TIME_CONSTANTS` ``n_s`` time constants of
    the pendulum, after which the bounded CoM has all but come to rest.
    """
    T_m = walk.module_duration
    return T_m * (1.0 + walk.double_support) + STOP_SETTLE_TIME_CONSTANTS / walk.omega


def walk_target(
    walk: LipmWalk,
    kind: Literal["start", "stop"],
    samples: int = 401,
    *,
    solution: LipmSolution | None = None,
) -> FitTarget:
    """Sample the start or the stop module of a whole pendulum walk (docs/method.md §9.4, §9.5).

    The start module spans ``[0, T_m]`` from the first ZMP motion; the stop module spans
    :func:`stop_target_duration`. Positions are relative to the module's support sole
    centre, mirrored to the left-swing convention when the module swings the right foot.

    Args:
        walk: from :func:`~harmonic_gait.simplified.lipm.solve_walk`.
        kind: ``"start"`` (module 0) or ``"stop"`` (the last module).
        samples: number of samples, >= 20.
        solution: the walk's CoM sampled at a fixed rate covering the module, e.g.
            ``walk.preview(dt)`` (linearly interpolated to the samples); default the
            closed form :meth:`~harmonic_gait.simplified.lipm.LipmWalk.evaluate`.

    Raises:
        ConfigError: on fewer than 20 samples.
    """
    validated(_TargetOptions, samples=samples)
    m = 0 if kind == "start" else walk.footholds.n_modules - 1
    span = walk.module_duration if kind == "start" else stop_target_duration(walk)
    tau = np.linspace(0.0, span, samples)
    t = walk.module_start[m] + tau
    support = walk.footholds.support[m]
    sigma = float(walk.footholds.swing_side[m])
    if solution is None:
        sol = walk.evaluate(t)
        com, com_velocity = sol.com, sol.com_velocity
    else:
        com, com_velocity = (
            np.column_stack([np.interp(t, solution.t, arr[:, k]) for k in range(2)])
            for arr in (solution.com, solution.com_velocity)
        )
    sw = walk.swing(t, module=m)
    curves = np.column_stack(
        [
            com[:, 0] - support[0],
            sigma * (com[:, 1] - support[1]),
            sw.position[:, 0] - support[0],
            sw.position[:, 2],
        ]
    )
    rates = np.column_stack(
        [
            com_velocity[:, 0],
            sigma * com_velocity[:, 1],
            sw.velocity[:, 0],
            sw.velocity[:, 2],
        ]
    )
    return FitTarget(tau=tau, curves=curves, rates=rates, model=walk, kind=kind)


# -- parametrisation -----------------------------------------------------------------


def _chain(fractions: FloatArray, T_m: float) -> FloatArray:
    """Ordered times ``b_k = b_{k-1} + f_k (T_m - b_{k-1})``, ``b_{-1} = 0``."""
    out = np.empty(len(fractions))
    b = 0.0
    for k, f in enumerate(fractions):
        b = b + f * (T_m - b)
        out[k] = b
    return out


def _unchain(times: Sequence[float], T_m: float) -> FloatArray:
    """Inverse of :func:`_chain` (times clipped into the module and sorted)."""
    out = np.empty(len(times))
    b = 0.0
    for k, t in enumerate(times):
        t = min(max(float(t), b), T_m)
        room = T_m - b
        out[k] = (t - b) / room if room > 0 else 0.0
        b = t
    return out


def _window_bounds(n: int, durations: Sequence[int]) -> tuple[FloatArray, FloatArray]:
    """Bounds of a chain of ``n`` fractions; the indices in ``durations`` must be > 0."""
    lo = np.zeros(n)
    hi = np.ones(n)
    for k in durations:
        lo[k] = _MIN_FRACTION
    return lo, hi


def _clip_seed(seed: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    span = hi - lo
    return np.clip(seed, lo + 1e-6 * span, hi - 1e-6 * span)


_Elements = list[tuple[str, str, float, float, float]]
"""``[(name, kind, t_b, T, H), ...]`` in module time [s]."""


@dataclass(frozen=True)
class _Group:
    """One component's fit problem: parameter names, bounds, starts and element builder.

    ``build(theta)`` returns the component's start value and its elements
    ``[(name, kind, t_b, T, H), ...]`` in module time [s] (left-swing module, support
    foot frame). ``seed_names`` label the systematic starts (the rest are random).
    """

    component: str
    names: tuple[str, ...]
    lower: FloatArray
    upper: FloatArray
    seeds: tuple[FloatArray, ...]
    build: Callable[[FloatArray], tuple[float, _Elements]]
    seed_names: tuple[str, ...] = ("base gait", "pendulum phases")


def _layer_names(component: str, k: int) -> tuple[str, str]:
    return f"{component}_layer{k}_on", f"{component}_layer{k}_off"


def _add_layers(
    component: str,
    th: FloatArray,
    T_m: float,
    layers: int,
    T_min: float,
) -> _Elements:
    """The zero-net element pairs of ``th`` (per pair: ``(u, f)`` of each half, ``H``).

    A half's window is ``t_b = u (T_m - T_min)``, ``T = T_min + f (T_m - T_min - t_b)``:
    inside the module and never shorter than ``T_min``.
    """
    out: _Elements = []
    span = T_m - T_min
    for k in range(layers):
        u1, f1, u2, f2, h = (float(x) for x in th[5 * k : 5 * k + 5])
        on, off = _layer_names(component, k + 1)
        b1, b2 = u1 * span, u2 * span
        out.append((on, "harmonic", b1, T_min + f1 * (span - b1), h))
        out.append((off, "harmonic", b2, T_min + f2 * (span - b2), -h))
    return out


def _layer_bounds(layers: int, h_max: float) -> tuple[FloatArray, FloatArray, tuple[str, ...]]:
    lo, hi = [], []
    names: list[str] = []
    for k in range(layers):
        lo += [0.0, 0.0, 0.0, 0.0, -h_max]
        hi += [1.0, 1.0, 1.0, 1.0, h_max]
        names += [f"layer{k + 1}.{n}" for n in ("on.u", "on.f", "off.u", "off.f", "H")]
    return np.array(lo), np.array(hi), tuple(names)


def _layer_seed(
    a0: float, a1: float, b0: float, b1: float, T_m: float, T_min: float, h: float
) -> FloatArray:
    """``(u, f)`` of two windows ``[a0, a1]``, ``[b0, b1]`` (see :func:`_add_layers`) and ``h``."""
    span = T_m - T_min
    out = []
    for t0, t1 in ((a0, a1), (b0, b1)):
        t0 = min(max(t0, 0.0), span)
        T = min(max(t1 - t0, T_min), T_m - t0)
        room = span - t0
        out += [t0 / span, (T - T_min) / room if room > 0 else 0.0]
    return np.array([*out, h])


def _random_seeds(
    rng: np.random.Generator, lo: FloatArray, hi: FloatArray, count: int, h_idx: Sequence[int]
) -> list[FloatArray]:
    """Random starts: chain fractions uniform in their bounds, layer changes small."""
    seeds = []
    for _ in range(count):
        s = rng.uniform(lo, hi)
        for i in h_idx:
            s[i] = rng.uniform(-0.2, 0.2) * hi[i]
        seeds.append(s)
    return seeds


def _layered_group(
    component: str,
    window: str,
    offset: str,
    lo: FloatArray,
    hi: FloatArray,
    seeds: list[FloatArray],
    build: Callable[[FloatArray], tuple[float, _Elements]],
    rng: np.random.Generator,
    restarts: int,
    layer_names: tuple[str, ...],
) -> _Group:
    """A CoM group: one window (``t_b``, end), an offset, then the zero-net layers.

    ``theta = (window.t_b, window.end, offset, layer 1 (5 entries), ...)``; adds
    ``restarts`` random starts (:func:`_random_seeds`) to ``seeds`` and clips all of them
    into the bounds.
    """
    layers = len(layer_names) // 5
    h_idx = [3 + 5 * k + 4 for k in range(layers)]
    seeds = seeds + _random_seeds(rng, lo, hi, restarts, h_idx)
    return _Group(
        component,
        (
            f"{window}.t_b",
            f"{window}.end",
            offset,
            *(f"{component}.{n}" for n in layer_names),
        ),
        lo,
        hi,
        tuple(_clip_seed(s, lo, hi) for s in seeds),
        build,
    )


@dataclass(frozen=True)
class _ModuleGeometry:
    """What the four fit problems of one module share (left-swing, support-foot frame).

    Attributes:
        base: the base gait (its windows and values are the first start).
        target: the simplified model's curves of the module.
        T_m: module duration in [s].
        T_ds: the model's double support in [s].
        step_length: ``L`` in [m].
        foot_spacing: ``w`` in [m].
        layers: zero-net element pairs on each CoM component.
        T_min: shortest layer window in [s].
    """

    base: Gait
    target: FitTarget
    T_m: float
    T_ds: float
    step_length: float
    foot_spacing: float
    layers: int
    T_min: float

    @property
    def T_ss(self) -> float:
        """Single support in [s]."""
        return self.T_m - self.T_ds

    def base_window(self, name: str) -> tuple[float, float]:
        """The base gait's window ``(t_b, T)`` scaled to ``T_m`` and kept inside it."""
        win = getattr(self.base.timing, name)
        scale = self.T_m / self.base.timing.module_duration
        t_b = min(win.t_b * scale, self.T_m)
        return t_b, min(win.T * scale, self.T_m - t_b)

    def add_layers(self, component: str, th: FloatArray) -> _Elements:
        """The zero-net layer pairs of ``component`` (:func:`_add_layers`)."""
        return _add_layers(component, th, self.T_m, self.layers, self.T_min)

    def layer_seed(self, a0: float, a1: float, b0: float, b1: float) -> FloatArray:
        """Every layer pair starting as ``+0`` over ``[a0, a1]``, ``-0`` over ``[b0, b1]``."""
        pair = _layer_seed(a0, a1, b0, b1, self.T_m, self.T_min, 0.0)
        return np.tile(pair, self.layers)


def _com_x_group(m: _ModuleGeometry, rng: np.random.Generator, restarts: int) -> _Group:
    """``com_x``: the forward window (change ``L``), ``com_lead`` and the layers."""
    L, T_m, T_ds = m.step_length, m.T_m, m.T_ds

    def build_x(th: FloatArray) -> tuple[float, _Elements]:
        b = _chain(th[0:2], T_m)
        lead = float(th[2])  # the CoM stands lead ahead of the support sole centre
        els: _Elements = [("com_forward", "harmonic", b[0], b[1] - b[0], L)]
        return -L + lead, els + m.add_layers("com_x", th[3:])

    l_lo, l_hi, l_names = _layer_bounds(m.layers, 0.5 * L)
    lo, hi = _window_bounds(2, [1])
    lead_max = 0.3 * L
    lo = np.concatenate([lo, [-lead_max], l_lo])
    hi = np.concatenate([hi, [lead_max], l_hi])
    lead0 = min(max(float(m.target.curves[0, 0]) + L, -lead_max), lead_max)
    fb, fT = m.base_window("com_forward")
    # layer starts: a push ahead late in single support and back (the pendulum's lead)
    layer_seed = m.layer_seed(T_ds, T_m - 0.2 * m.T_ss, T_m - 0.2 * m.T_ss, T_m)
    seeds = [
        np.concatenate([_unchain([fb, fb + fT], T_m), [m.base.gait.com_lead], layer_seed]),
        np.concatenate([_unchain([0.0, min(T_ds * 1.15, T_m)], T_m), [lead0], layer_seed]),
    ]
    return _layered_group(
        "com_x", "com_forward", "com_lead", lo, hi, seeds, build_x, rng, restarts, l_names
    )


def _com_y_group(m: _ModuleGeometry, rng: np.random.Generator, restarts: int) -> _Group:
    """``com_y``: the sideways window, ``com_shift`` and the layers (mirrored)."""
    w, T_m, T_ds = m.foot_spacing, m.T_m, m.T_ds

    def build_y(th: FloatArray) -> tuple[float, _Elements]:
        b = _chain(th[0:2], T_m)
        shift = float(th[2])
        start = w - 0.5 * (w - shift)  # (w - shift)/2 inside the rear (left) foot
        els: _Elements = [("com_sideways", "harmonic", b[0], b[1] - b[0], -shift)]
        return start, els + m.add_layers("com_y", th[3:])

    l_lo, l_hi, l_names = _layer_bounds(m.layers, 0.5 * m.step_length)
    y0 = float(m.target.curves[0, 1])
    shift0 = min(max(2.0 * y0 - w, 0.0), w)
    lo, hi = _window_bounds(2, [1])
    lo = np.concatenate([lo, [0.0], l_lo])
    hi = np.concatenate([hi, [w], l_hi])
    sb, sT = m.base_window("com_sideways")
    sway = m.layer_seed(T_ds * 0.8, T_ds + 0.3 * m.T_ss, T_m - 0.4 * m.T_ss, T_m)
    if m.layers:
        sway[4] = -0.5 * (w - shift0)
    seeds = [
        np.concatenate([_unchain([sb, sb + sT], T_m), [m.base.gait.com_shift], sway]),
        np.concatenate([_unchain([0.0, min(T_ds * 1.1, T_m)], T_m), [shift0], sway]),
    ]
    return _layered_group(
        "com_y", "com_sideways", "com_shift", lo, hi, seeds, build_y, rng, restarts, l_names
    )


def _swing_x_group(m: _ModuleGeometry) -> _Group:
    """``swing_x``: the transfer window (change ``2L``)."""
    L, T_m = m.step_length, m.T_m

    def build_sx(th: FloatArray) -> tuple[float, _Elements]:
        b = _chain(th[0:2], T_m)
        return -L, [("transfer", "harmonic", b[0], b[1] - b[0], 2.0 * L)]

    lo, hi = _window_bounds(2, [1])
    xb, xT = m.base_window("transfer")
    seeds = [_unchain([xb, xb + xT], T_m), _unchain([m.T_ds, T_m], T_m)]
    return _Group(
        "swing_x",
        ("transfer.t_b", "transfer.end"),
        lo,
        hi,
        tuple(_clip_seed(s, lo, hi) for s in seeds),
        build_sx,
    )


def _swing_z_group(m: _ModuleGeometry) -> _Group:
    """``swing_z``: lift, fast and slow lowering, the lift height and the fast fraction."""
    T_m, T_ds, T_ss = m.T_m, m.T_ds, m.T_ss

    def build_sz(th: FloatArray) -> tuple[float, _Elements]:
        b = _chain(th[0:6], T_m)
        h, f = float(th[6]), float(th[7])
        return 0.0, [
            ("lift", "harmonic", b[0], b[1] - b[0], h),
            ("lower_fast", "harmonic", b[2], b[3] - b[2], -f * h),
            ("lower_slow", "harmonic", b[4], b[5] - b[4], -(1.0 - f) * h),
        ]

    lo, hi = _window_bounds(6, [1, 3, 5])
    lo = np.concatenate([lo, [0.0, 0.0]])
    hi = np.concatenate([hi, [1.0, 1.0]])
    times = []
    for name in ("lift", "lower_fast", "lower_slow"):
        t_b, T = m.base_window(name)
        times += [t_b, t_b + T]
    peak = float(np.max(m.target.curves[:, 3]))
    phases = [T_ds, T_ds + 0.45 * T_ss, T_ds + 0.55 * T_ss, T_ds + 0.85 * T_ss]
    phases += [T_ds + 0.85 * T_ss, T_m]
    lift_seed = [m.base.gait.lift_height, m.base.timing.lower_fast_fraction]
    seeds = [
        np.concatenate([_unchain(times, T_m), lift_seed]),
        np.concatenate([_unchain(phases, T_m), [peak, 0.8]]),
    ]
    return _Group(
        "swing_z",
        (
            "lift.t_b",
            "lift.end",
            "lower_fast.t_b",
            "lower_fast.end",
            "lower_slow.t_b",
            "lower_slow.end",
            "lift_height",
            "lower_fast_fraction",
        ),
        lo,
        hi,
        tuple(_clip_seed(s, lo, hi) for s in seeds),
        build_sz,
    )


def _groups(module: _ModuleGeometry, restarts: int, seed: int) -> list[_Group]:
    """The four fit problems of a steady module (see the module docstring).

    The random starts of ``com_x`` and then ``com_y`` come from one generator seeded
    with ``seed``.
    """
    rng = np.random.default_rng(seed)
    return [
        _com_x_group(module, rng, restarts),
        _com_y_group(module, rng, restarts),
        _swing_x_group(module),
        _swing_z_group(module),
    ]


# -- the start and stop modules ------------------------------------------------------


def _fixed_elements(module: Module, component: str) -> tuple[float, _Elements]:
    """The module's start value and generated elements of ``component`` in the fit's frame.

    Support-foot frame, left-swing convention (``com_y`` values times the swing side);
    the extra ``[[element]]`` layers of the fit (named ``..._layer...``) are left out.
    The geometry (what each element changes) is :func:`~harmonic_gait.gait.walk.plan_module`'s,
    not repeated here.
    """
    i = INDEX[component]
    sign = float(module.swing_side) if component == "com_y" else 1.0
    sup = module.support
    origin = {"com_x": sup.x, "com_y": sup.y, "swing_x": sup.x, "swing_z": sup.z}[component]
    start = sign * (float(module.start[i]) - origin)
    fixed: _Elements = [
        (e.name, e.kind, e.t_b, e.T, sign * e.H)
        for e in module.elements
        if e.index == i and "_layer" not in e.name
    ]
    return start, fixed


@dataclass(frozen=True)
class _ModuleLayers:
    """What the layer fits of a start or stop module share (docs/method.md §9.5).

    Attributes:
        kind: ``"start"`` or ``"stop"``.
        module: that module of the walk planned from the steady fit.
        module_duration: ``T_m`` in [s].
        duration: the span of its target in [s] (windows stay inside it).
        layers: zero-net element pairs per CoM component.
        T_min: shortest layer window in [s].
        h_max: largest layer change in [m].
        steady_layers: the steady module's fitted layers per component, the first start.
    """

    kind: str
    module: Module
    module_duration: float
    duration: float
    layers: int
    T_min: float
    h_max: float
    steady_layers: dict[str, _Elements]

    def layer_seed(self, component: str, scale: float) -> FloatArray:
        """The steady module's layer windows, their changes times ``scale``."""
        pairs = self.steady_layers[component]
        seed = [
            _layer_seed(
                on[2],
                on[2] + on[3],
                off[2],
                off[2] + off[3],
                self.duration,
                self.T_min,
                scale * on[4],
            )
            for on, off in zip(pairs[0::2], pairs[1::2], strict=True)
        ]
        return np.concatenate(seed) if seed else np.zeros(0)


def _module_layer_group(
    m: _ModuleLayers,
    component: str,
    rng: np.random.Generator,
    restarts: int,
    com_return: tuple[float, float] | None,
) -> _Group:
    """One CoM component of a start or stop module: its own zero-net layer pairs.

    The generated elements keep the steady fit's windows and the walk's geometry
    (:func:`_fixed_elements`). In the stop module ``com_y`` also fits the ``com_return``
    window (``theta`` starts with its ``t_b`` and end, a chain over the target's span);
    ``com_x`` then takes that window as ``com_return`` (the window is one for both).
    """
    start, fixed = _fixed_elements(m.module, component)
    free_return = m.kind == "stop" and com_return is None
    if com_return is not None:
        fixed = [
            (n, k, *com_return, H) if n == "com_return" else (n, k, t_b, T, H)
            for n, k, t_b, T, H in fixed
        ]
    prefix = f"{component}_{m.kind}"
    D, n_win = m.duration, 2 if free_return else 0

    def build(th: FloatArray) -> tuple[float, _Elements]:
        els = fixed
        if free_return:
            b = _chain(th[0:2], D)
            els = [
                (n, k, b[0], b[1] - b[0], H) if n == "com_return" else (n, k, t_b, T, H)
                for n, k, t_b, T, H in fixed
            ]
        return start, els + _add_layers(prefix, th[n_win:], D, m.layers, m.T_min)

    l_lo, l_hi, l_names = _layer_bounds(m.layers, m.h_max)
    w_lo, w_hi = _window_bounds(n_win, [1] if free_return else [])
    lo, hi = np.concatenate([w_lo, l_lo]), np.concatenate([w_hi, l_hi])
    seeds = [np.concatenate([np.zeros(n_win), m.layer_seed(component, s)]) for s in (1.0, 0.0)]
    names = [f"{prefix}.{n}" for n in l_names]
    if free_return:
        ret = next(e for e in fixed if e[0] == "com_return")
        base_window = _unchain([ret[2], ret[2] + ret[3]], D)
        # the pendulum's phase: from the final double support to the end of the target
        phase_window = _unchain([m.module_duration, D], D)
        seeds = [
            np.concatenate([w, s[n_win:]]) for w in (base_window, phase_window) for s in seeds
        ]
        names = ["com_return.t_b", "com_return.end", *names]
    h_idx = [n_win + 5 * k + 4 for k in range(m.layers)]
    seed_names = tuple(f"steady layers x{s:g}" for s in (1.0, 0.0))
    if free_return:
        seed_names = tuple(f"{w} window, {n}" for w in ("base", "phase") for n in seed_names)
    seeds += _random_seeds(rng, lo, hi, restarts, h_idx)
    return _Group(
        component,
        tuple(names),
        lo,
        hi,
        tuple(_clip_seed(s, lo, hi) for s in seeds),
        build,
        seed_names,
    )


def _evaluate_group(
    group: _Group, theta: FloatArray, tau: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Position and velocity of the group's component at module times ``tau``."""
    start, els = group.build(theta)
    pos = np.full(tau.shape, start)
    vel = np.zeros(tau.shape)
    for _, kind, t_b, T, H in els:
        p, v, _ = evaluate_element(kind, t_b, max(T, 1e-12), H, tau)
        pos += p
        vel += v
    return pos, vel


# -- results -------------------------------------------------------------------------


@dataclass(frozen=True)
class ComponentResidual:
    """Fit residual of one component over the module (docs/method.md §9).

    Attributes:
        component: ``com_x``, ``com_y``, ``swing_x`` or ``swing_z``.
        rms: root-mean-square of (fitted - model) in [m].
        max: largest ``|fitted - model|`` in [m].
        t_max: module time of the largest error in [s].
    """

    component: str
    rms: float
    max: float
    t_max: float


@dataclass(frozen=True)
class ModuleFit:
    """The fit of one module: the model's curves, the fitted gait's, the residuals.

    Attributes:
        kind: ``"start"``, ``"steady"`` or ``"stop"``.
        target: the simplified model's curves of the module.
        fitted: the fitted gait's curves at ``target.tau``, shape (n, 4), from that
            module of :func:`~harmonic_gait.gait.walk.plan_walk` of the fitted gait
            (:func:`module_curves`).
        residuals: per component, :class:`ComponentResidual`.
    """

    kind: FitModule
    target: FitTarget
    fitted: FloatArray
    residuals: dict[str, ComponentResidual]


@dataclass
class HarmonicFit:
    """Outcome of :func:`fit_gait`: the fitted gait, the model it reproduces, the residuals.

    ``target``, ``fitted`` and ``residuals`` are the steady module's; ``modules`` holds
    every fitted module's (start, steady, stop; docs/method.md §9.5).

    Attributes:
        gait: the fitted gait (save it with ``fit.gait.save(path)``).
        target: the simplified model's curves of the steady module.
        fitted: the fitted gait's curves at ``target.tau``, shape (n, 4), taken from a
            steady module of :func:`~harmonic_gait.gait.walk.plan_walk` of ``gait`` (not from
            the optimiser's own evaluation).
        residuals: per component, :class:`ComponentResidual` (steady module).
        parameters: fitted values by name (chain ends as ``<window>.end``), in [s] / [m].
        layers: zero-net element pairs layered on each of ``com_x`` and ``com_y``.
        status: per component (``com_x``, ...; ``start.com_x``, ... for the start and
            stop modules), the :func:`scipy.optimize.least_squares` status and message,
            evaluations, and which start won.
        lipm: the pendulum options used (double support, ZMP inset, shape).
        modules: per fitted module, in walk order, its :class:`ModuleFit`.
    """

    gait: Gait
    target: FitTarget
    fitted: FloatArray
    residuals: dict[str, ComponentResidual]
    parameters: dict[str, float]
    layers: int
    status: dict[str, dict[str, Any]] = field(default_factory=dict)
    lipm: dict[str, Any] = field(default_factory=dict)
    modules: dict[str, ModuleFit] = field(default_factory=dict)

    @property
    def com_rms(self) -> float:
        """Largest RMS of ``com_x`` and ``com_y`` in [m]."""
        return max(self.residuals["com_x"].rms, self.residuals["com_y"].rms)

    def save(self, path: str | Path) -> Path:
        """Write the fitted gait file (whole or not at all)."""
        return self.gait.save(path)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: gait figures, residuals, parameters, status."""
        p = self.gait.gait
        return {
            "gait": {
                "name": p.name,
                "speed": p.speed,
                "step_length": p.step_length,
                "com_height": p.com_height,
                "module_duration": p.module_duration,
                "com_shift": p.com_shift,
                "lift_height": p.lift_height,
            },
            "lipm": dict(self.lipm),
            "layers": self.layers,
            "residuals": _residual_table(self.residuals),
            "modules": {
                kind: {
                    "duration_s": m.target.duration,
                    "residuals": _residual_table(m.residuals),
                }
                for kind, m in self.modules.items()
            },
            "parameters": dict(self.parameters),
            "status": dict(self.status),
        }

    def format_residuals(self) -> str:
        """The residual table as text (one row per module and component, [mm])."""
        modules = self.modules or {
            "steady": ModuleFit("steady", self.target, self.fitted, self.residuals)
        }
        lines = [
            f"{'module':<7} {'component':<10} {'RMS [mm]':>9} {'max [mm]':>9} {'at t [s]':>9}"
        ]
        for kind, m in modules.items():
            for r in m.residuals.values():
                lines.append(
                    f"{kind:<7} {r.component:<10} {1e3 * r.rms:9.2f} {1e3 * r.max:9.2f} "
                    f"{r.t_max:9.3f}"
                )
        return "\n".join(lines)


def _residual_table(residuals: dict[str, ComponentResidual]) -> dict[str, dict[str, float]]:
    return {k: {"rms_m": r.rms, "max_m": r.max, "t_max_s": r.t_max} for k, r in residuals.items()}


# -- the fit -------------------------------------------------------------------------


def _robot_com_height(robot: Robot | str | Path | None) -> float | None:
    if robot is None:
        return None
    if isinstance(robot, Robot):
        return float(robot.com_height)
    return float(load_robot_config(robot).com_height)


class _FitOptions(Arguments):
    """The options of :func:`fit_gait` (its docstring gives their meaning)."""

    prefix: ClassVar[str] = "fit"
    layers: Annotated[int, WHOLE_NUMBER, Field(ge=0, le=4)]
    velocity_weight: Annotated[float, NUMBER, Field(ge=0.0, description="s", allow_inf_nan=False)]
    restarts: Count
    max_nfev: Annotated[int, WHOLE_NUMBER, Field(ge=1)]


def _layer_duration(model: PeriodicGait, min_layer_duration: float | None) -> float:
    """Shortest layer window in [s]: the option, or the pendulum's ``1 / omega``."""
    T_m = model.module_duration
    T_min = (1.0 / model.omega) if min_layer_duration is None else float(min_layer_duration)
    if not 0.0 < T_min < T_m:
        raise ConfigError(
            SOURCE,
            "fit.min_layer_duration",
            min_layer_duration,
            f"expected 0 < T < T_m = {T_m:g} s",
        )
    return T_min


def _solve_group(
    group: _Group,
    tau: FloatArray,
    curve: FloatArray,
    rate: FloatArray,
    *,
    velocity_weight: float,
    max_nfev: int,
) -> tuple[FloatArray, dict[str, Any]]:
    """Least-squares parameters of one component from every start; keep the best.

    Args:
        group: the component's parametrisation, bounds and starts.
        tau: module times in [s], shape (n,).
        curve: the model's curve of the component at ``tau`` in [m], shape (n,).
        rate: its time derivative in [m/s], shape (n,).
        velocity_weight: ``lambda`` of the cost in [s] (see :func:`fit_gait`).
        max_nfev: residual evaluations allowed per start.

    Returns:
        The best parameters and their status (solver status, message, evaluations,
        which start won, cost). A parameter on one of its bounds is returned exactly on
        it: the trust-region reflective solver keeps its iterates strictly inside the
        bounds and reports a parameter at a bound as the next float beside it
        (``np.nextafter``: ``5e-324`` for a bound at 0, which made window starts of
        ``1.5e-323`` s); its ``active_mask`` names those parameters.
    """
    scale = 1.0 / math.sqrt(tau.size)
    lam = float(velocity_weight)

    def fun(th: FloatArray) -> FloatArray:
        pos, vel = _evaluate_group(group, th, tau)
        if lam == 0.0:
            return (pos - curve) * scale
        return np.concatenate([pos - curve, lam * (vel - rate)]) * scale

    if group.lower.size == 0:  # e.g. a start module without layers: nothing to fit
        r = fun(np.zeros(0))
        empty = {"status": 0, "message": "no free parameters", "nfev": 1, "starts": 0}
        return np.zeros(0), {**empty, "best_start": "none", "cost": 0.5 * float(r @ r)}
    best: Any = None
    best_seed = -1
    for i, start in enumerate(group.seeds):
        res = scipy.optimize.least_squares(
            fun,
            start,
            bounds=(group.lower, group.upper),
            method="trf",
            x_scale="jac",
            xtol=1e-8,
            ftol=1e-9,
            gtol=1e-9,
            max_nfev=max_nfev,
        )
        if best is None or res.cost < best.cost:
            best, best_seed = res, i
    status = {
        "status": int(best.status),
        "message": str(best.message),
        "nfev": int(best.nfev),
        "starts": len(group.seeds),
        "best_start": group.seed_names[best_seed]
        if best_seed < len(group.seed_names)
        else f"random {best_seed - len(group.seed_names) + 1}",
        "cost": float(best.cost),
    }
    theta = np.where(
        best.active_mask < 0, group.lower, np.where(best.active_mask > 0, group.upper, best.x)
    )
    return theta, status


def _residuals(target: FitTarget, fitted: FloatArray) -> dict[str, ComponentResidual]:
    """Per component, RMS and largest ``|fitted - model|`` over the module."""
    residuals = {}
    for i, comp in enumerate(FIT_COMPONENTS):
        err = fitted[:, i] - target.curves[:, i]
        j = int(np.argmax(np.abs(err)))
        residuals[comp] = ComponentResidual(
            component=comp,
            rms=float(np.sqrt(np.mean(err**2))),
            max=float(abs(err[j])),
            t_max=float(target.tau[j]),
        )
    return residuals


def fit_gait(
    base: Gait | None = None,
    *,
    speed: float | None = None,
    step_length: float | None = None,
    com_height: float | None = None,
    robot: Robot | str | Path | None = None,
    double_support: float | None = None,
    zmp_inset: float = 0.0,
    zmp_shape: str = "linear",
    layers: int = 2,
    velocity_weight: float = 0.0,
    min_layer_duration: float | None = None,
    restarts: int = 8,
    max_nfev: int = 300,
    samples: int = 401,
    seed: int = 0,
    name: str | None = None,
    modules: Sequence[str] = FIT_MODULES,
) -> HarmonicFit:
    """Identify a gait's element parameters from the simplified model (docs/method.md §9).

    Solves the periodic pendulum module (:func:`~harmonic_gait.simplified.lipm.solve_periodic`) at
    ``speed`` and ``step_length`` with the base gait's foot spacing and lift, fits the
    element parameters of a steady module to its ``com_x``, ``com_y``, ``swing_x``,
    ``swing_z`` (module docstring), builds the gait and measures the residual on a
    steady module of the planned walk. The cost per component is

    .. math::

        \\frac{1}{n} \\sum_k (s(\\tau_k) - s^{LIP}(\\tau_k))^2
        + \\frac{\\lambda^2}{n} \\sum_k (\\dot s(\\tau_k) - \\dot s^{LIP}(\\tau_k))^2,

    ``lambda = velocity_weight`` in [s]; a positive weight keeps the layered elements from
    buying position accuracy with fast back-and-forth motions.

    With ``"start"`` and ``"stop"`` in ``modules`` the start and stop modules are fitted
    too, after the steady one, to the whole pendulum walk of
    :func:`~harmonic_gait.simplified.lipm.solve_walk` (from rest, ``steps`` steady
    modules, to rest): each gets its own zero-net layer pairs on ``com_x`` and ``com_y``
    (``[[element]]`` entries with ``modules = ["start"]`` / ``["stop"]``), by the same
    cost and solver; the stop module also fits the ``com_return`` window. The windows
    shared by all modules keep their steady fit (docs/method.md §9.5).

    Args:
        base: the gait whose other settings the fitted gait keeps (default: the
            ``paper`` preset).
        speed: mean speed in [m/s] (default: the base gait's).
        step_length: step length ``L`` in [m] (default: the base gait's).
        com_height: CoM height ``z_c`` in [m]; default: the robot file's ``com_height``
            when ``robot`` is given, else the base gait's.
        robot: a loaded robot or a robot file (only its ``com_height`` is used).
        double_support: the pendulum's double-support share of the module; default: the
            base gait's lift start ``timing.lift.t_b / timing.module_duration`` (0.45 for
            the paper).
        zmp_inset: the pendulum's ZMP target moved this far from the sole centre toward
            the midline in [m] (0: the ZMP on the sole centre, zero foot moment).
        zmp_shape: the pendulum's double-support ZMP ramp, ``"linear"`` or ``"cosine"``.
        layers: zero-net element pairs layered on each of ``com_x`` and ``com_y``
            (0 .. 4).
        velocity_weight: ``lambda`` of the cost in [s], >= 0.
        min_layer_duration: shortest window of a layer element in [s]; default the
            pendulum's time constant ``1 / omega = sqrt(z_c / g)`` (0.35 s at 1.2 m), its
            fastest motion. Shorter layers would buy residual with near-jumps of the CoM
            at the module boundaries (see the module docstring).
        restarts: random starts per CoM component besides the two systematic ones.
        max_nfev: residual evaluations allowed per start.
        samples: samples of the module in the fit.
        seed: seed of the random starts (the fit is deterministic for a given seed).
        name: the fitted gait's name (default ``"fit-v<speed>-L<step>"``).
        modules: the modules to fit, a subset of :data:`FIT_MODULES` that contains
            ``"steady"`` (default: all three). ``("steady",)`` is the steady-only fit:
            the steady layers then also go into the stop module, and the start module
            has none.

    Returns:
        The :class:`HarmonicFit`.

    Raises:
        ConfigError: on an invalid speed, step, height, option or pendulum option, or if
            the fitted gait does not validate.
        GaitError: if the fitted gait cannot be planned.
    """
    base = base if base is not None else load_preset("paper")
    p = base.gait
    validated(
        _FitOptions,
        layers=layers,
        velocity_weight=velocity_weight,
        restarts=restarts,
        max_nfev=max_nfev,
    )
    kinds = fit_modules(modules)
    v = float(p.speed if speed is None else speed)
    L = float(p.step_length if step_length is None else step_length)
    if com_height is None:
        com_height = _robot_com_height(robot)
    z_c = float(p.com_height if com_height is None else com_height)
    if double_support is None:
        double_support = base.timing.lift.t_b / base.timing.module_duration
    # 1. the simplified model: one periodic steady module of the pendulum
    model = solve_periodic(
        v,
        L,
        p.foot_spacing,
        z_c,
        double_support=double_support,
        shape=zmp_shape,  # type: ignore[arg-type]
        zmp_inset=zmp_inset,
        swing_side=LEFT,
        lift_height=p.lift_height,
    )
    target = periodic_target(model, samples)
    T_m = model.module_duration
    T_min = _layer_duration(model, min_layer_duration)
    # 2. the parametrisation of the element windows and changes, per component
    module = _ModuleGeometry(
        base=base,
        target=target,
        T_m=T_m,
        T_ds=model.double_support * T_m,
        step_length=L,
        foot_spacing=p.foot_spacing,
        layers=layers,
        T_min=T_min,
    )
    groups = _groups(module, restarts, seed)
    # 3. the least squares, per component
    thetas: dict[str, FloatArray] = {}
    status: dict[str, dict[str, Any]] = {}
    for group in groups:
        col = FIT_COMPONENTS.index(group.component)
        thetas[group.component], status[group.component] = _solve_group(
            group,
            target.tau,
            target.curves[:, col],
            target.rates[:, col],
            velocity_weight=velocity_weight,
            max_nfev=max_nfev,
        )
    # 4. the gait file
    steady_into = ["steady"] if "stop" in kinds else ["steady", "stop"]
    gait, parameters = _build_gait(
        base, groups, thetas, v=v, L=L, z_c=z_c, T_m=T_m, name=name, layer_modules=steady_into
    )
    # 5. the start and stop modules: their own layers, on the walk of the steady fit
    targets = {"steady": target}
    if len(kinds) > 1:
        walk_model = solve_walk(
            v,
            L,
            p.foot_spacing,
            z_c,
            max(p.steps, 2),
            double_support=double_support,
            shape=zmp_shape,  # type: ignore[arg-type]
            zmp_inset=zmp_inset,
            first_side=LEFT,
            lift_height=p.lift_height,
            t_pre=PREVIEW_DT,  # the preview controller starts at rest, one sample early
        )
        from_rest = walk_model.preview(PREVIEW_DT)
        steady_layers = {
            comp: [e for e in g.build(thetas[comp])[1] if "_layer" in e[0]]
            for g in groups
            if (comp := g.component) in LAYERED_COMPONENTS
        }
        for kind in kinds:
            if kind != "steady":
                targets[kind] = walk_target(
                    walk_model,
                    kind,
                    samples,
                    solution=from_rest,
                )
        gait, more_parameters, more_status = _fit_start_stop(
            gait,
            targets,
            steady_layers,
            layers=layers,
            T_min=T_min,
            h_max=0.5 * L,
            restarts=restarts,
            seed=seed,
            velocity_weight=velocity_weight,
            max_nfev=max_nfev,
        )
        parameters.update(more_parameters)
        status.update(more_status)
    # 6. the residuals, measured on the planned walk of the fitted gait
    results: dict[str, ModuleFit] = {}
    for kind in kinds:
        t = targets[kind]
        curves = module_curves(gait, t.tau, kind)
        results[kind] = ModuleFit(kind, t, curves, _residuals(t, curves))
    steady = results["steady"]
    return HarmonicFit(
        gait=gait,
        target=target,
        fitted=steady.fitted,
        residuals=steady.residuals,
        parameters=parameters,
        layers=layers,
        status=status,
        modules=results,
        lipm={
            "speed": v,
            "step_length": L,
            "foot_spacing": p.foot_spacing,
            "com_height": z_c,
            "double_support": model.double_support,
            "zmp_inset": float(zmp_inset),
            "zmp_shape": zmp_shape,
            "lift_height": p.lift_height,
            "velocity_weight": float(velocity_weight),
            "min_layer_duration": T_min,
            "modules": list(kinds),
        },
    )


def _fit_start_stop(
    gait: Gait,
    targets: dict[str, FitTarget],
    steady_layers: dict[str, _Elements],
    *,
    layers: int,
    T_min: float,
    h_max: float,
    restarts: int,
    seed: int,
    velocity_weight: float,
    max_nfev: int,
) -> tuple[Gait, dict[str, float], dict[str, dict[str, Any]]]:
    """The layer fits of the start and stop modules in ``targets`` (docs/method.md §9.5).

    Each module is taken from the walk planned from ``gait`` (the steady fit), its CoM
    components fitted by :func:`_solve_group` like the steady ones; ``com_y`` first, as in
    the stop module it also fits the ``com_return`` window that ``com_x`` then uses.

    Returns:
        The gait with the modules' layers (and ``com_return``), their parameters by name,
        and the solver status per ``<module>.<component>``.
    """
    data = gait.to_dict()
    parameters: dict[str, float] = {}
    status: dict[str, dict[str, Any]] = {}
    for kind in ("start", "stop"):
        if kind not in targets:
            continue
        target = targets[kind]
        m = _ModuleLayers(
            kind=kind,
            module=_planned_module(gait, kind),
            module_duration=target.module_duration,
            duration=target.duration,
            layers=layers,
            T_min=T_min,
            h_max=h_max,
            steady_layers=steady_layers,
        )
        rng = np.random.default_rng([seed, FIT_MODULES.index(kind)])
        com_return: tuple[float, float] | None = None
        for comp in ("com_y", "com_x"):
            group = _module_layer_group(m, comp, rng, restarts, com_return)
            col = FIT_COMPONENTS.index(comp)
            theta, status[f"{kind}.{comp}"] = _solve_group(
                group,
                target.tau,
                target.curves[:, col],
                target.rates[:, col],
                velocity_weight=velocity_weight,
                max_nfev=max_nfev,
            )
            els = group.build(theta)[1]
            if com_return is None and kind == "stop":
                ret = next(e for e in els if e[0] == "com_return")
                com_return = _clean_window(ret[2], ret[3], target.duration)
                data["timing"]["com_return"] = {"t_b": com_return[0], "T": com_return[1]}
                parameters["timing.com_return.t_b"] = com_return[0]
                parameters["timing.com_return.T"] = com_return[1]
            layered = [e for e in els if "_layer" in e[0]]
            entries, layer_parameters = _layer_element_entries(layered, target.duration, [kind])
            data["element"] = [*data.get("element", []), *entries]
            parameters.update(layer_parameters)
    return Gait.from_dict(data, source=gait.source), parameters, status


def _fitted_elements(
    groups: list[_Group], thetas: dict[str, FloatArray], T_m: float
) -> tuple[dict[str, tuple[float, float]], _Elements]:
    """The generated windows ``{name: (t_b, T)}`` and the layered elements of the fit.

    The body tilt follows the swing foot (Table 2), the turn follows the transfer.
    """
    windows: dict[str, tuple[float, float]] = {}
    layered: _Elements = []
    built = {g.component: g.build(thetas[g.component]) for g in groups}
    for comp in FIT_COMPONENTS:
        for el_name, kind, t_b, T, H in built[comp][1]:
            if "_layer" in el_name:
                layered.append((el_name, kind, t_b, T, H))
            else:
                windows[el_name] = (t_b, T)
    windows["tilt"] = windows["lift"]
    lf_b = windows["lower_fast"][0]
    ls_end = windows["lower_slow"][0] + windows["lower_slow"][1]
    windows["tilt_return"] = (lf_b, max(ls_end - lf_b, _MIN_FRACTION * T_m))
    windows["turn"] = windows["transfer"]
    return windows, layered


def _layer_element_entries(
    layered: _Elements, duration: float, modules: list[str]
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """The ``[[element]]`` entries of the layered CoM elements and their parameters.

    Args:
        layered: the elements, named ``<component>[_<module>]_layer<k>_on|off``.
        duration: the span their windows stay inside, in [s].
        modules: the ``modules`` of every entry.
    """
    entries: list[dict[str, Any]] = []
    parameters: dict[str, float] = {}
    for el_name, kind, t_b, T, H in layered:
        t_b, T = _clean_window(t_b, T, duration)
        entries.append(
            {
                "name": el_name,
                "component": next(c for c in LAYERED_COMPONENTS if el_name.startswith(c)),
                "t_b": t_b,
                "T": T,
                "H": float(H),
                "kind": kind,
                "modules": list(modules),
                "mirror": True,
            }
        )
        parameters[f"element.{el_name}.t_b"] = t_b
        parameters[f"element.{el_name}.T"] = T
        parameters[f"element.{el_name}.H"] = float(H)
    return entries, parameters


def _build_gait(
    base: Gait,
    groups: list[_Group],
    thetas: dict[str, FloatArray],
    *,
    v: float,
    L: float,
    z_c: float,
    T_m: float,
    name: str | None,
    layer_modules: list[str],
) -> tuple[Gait, dict[str, float]]:
    """The fitted gait document, validated, and the fitted parameters by name.

    The steady layers go into the modules ``layer_modules`` (the stop module starts as a
    steady one: it takes them unless it has a fit of its own)."""
    data = base.to_dict()
    rescale = T_m / base.timing.module_duration
    timing = data["timing"]
    for win in WINDOW_NAMES:
        timing[win] = {"t_b": timing[win]["t_b"] * rescale, "T": timing[win]["T"] * rescale}
    timing["module_duration"] = T_m

    windows, layered = _fitted_elements(groups, thetas, T_m)
    th_y, th_z = thetas["com_y"], thetas["swing_z"]
    com_lead = float(thetas["com_x"][2])
    com_shift = float(th_y[2])
    lift_height = float(th_z[6])
    fast_fraction = float(th_z[7])

    parameters: dict[str, float] = {}
    for win, (t_b, T) in windows.items():
        t_b, T = _clean_window(t_b, T, T_m)
        timing[win] = {"t_b": t_b, "T": T}
        parameters[f"timing.{win}.t_b"] = t_b
        parameters[f"timing.{win}.T"] = T
    timing["lower_fast_fraction"] = fast_fraction

    kept = []
    for el in data.get("element", []):
        if el["component"] in FIT_COMPONENTS:
            continue  # it would change the fitted curves
        el = dict(el)
        el["t_b"] *= rescale
        el["T"] *= rescale
        kept.append(el)
    entries, layer_parameters = _layer_element_entries(layered, T_m, layer_modules)
    data["element"] = kept + entries
    parameters.update(layer_parameters)

    gp = data["gait"]
    gp["name"] = name or f"fit-v{v:g}-L{L:g}"
    gp["speed"] = v
    gp["step_length"] = L
    gp["com_height"] = z_c
    gp["com_shift"] = com_shift
    gp["com_lead"] = com_lead
    gp["lift_height"] = lift_height
    parameters.update(
        {
            "com_shift": com_shift,
            "com_lead": com_lead,
            "lift_height": lift_height,
            "lower_fast_fraction": fast_fraction,
        }
    )
    gait = Gait.from_dict(data, source=f"fit (v = {v:g} m/s, L = {L:g} m)")
    return gait, parameters


def _clean_window(t_b: float, T: float, T_m: float) -> tuple[float, float]:
    """A window inside ``[0, T_m]`` with ``T > 0`` (rounding of the chain ends removed)."""
    t_b = min(max(0.0, float(t_b)), T_m * (1.0 - 1e-9))
    T = min(max(float(T), 1e-9), T_m - t_b)
    return t_b, T


def _planned_module(gait: Gait, kind: FitModule) -> Module:
    """A module of ``gait``'s walk planned straight (heading and turns zero, two steady
    modules): the start module, the left-swing steady one, or the stop module."""
    straight = gait.with_overrides({"heading": 0.0, "turn_per_step": 0.0, "steps": 2})
    if straight.gait.turns is not None:
        straight = straight.model_copy(
            update={"gait": straight.gait.model_copy(update={"turns": None})}
        )
    walk = plan_walk(straight)
    if kind == "start":
        return walk.modules[0]
    if kind == "stop":
        return walk.modules[-1]
    return next(m for m in walk.steady if m.swing_side == LEFT)


def module_curves(gait: Gait, tau: FloatArray, kind: FitModule = "steady") -> FloatArray:
    """``com_x, com_y, swing_x, swing_z`` of one module of ``gait`` (docs/method.md §9.5).

    The walk is planned straight (heading and turns set to zero) with two steady modules;
    the module ``kind`` (steady: the left-swing one) is evaluated at module times ``tau``
    [s] (past its end the elements hold), positions relative to its support sole centre,
    a right-swing module mirrored (the convention of :class:`FitTarget`).

    Returns:
        Shape (n, 4), [m].
    """
    module = _planned_module(gait, kind)
    pose = module.evaluate(np.asarray(tau, dtype=float))[0]
    sup = module.support
    return np.column_stack(
        [
            pose[:, INDEX["com_x"]] - sup.x,
            module.swing_side * (pose[:, INDEX["com_y"]] - sup.y),
            pose[:, INDEX["swing_x"]] - sup.x,
            pose[:, INDEX["swing_z"]] - sup.z,
        ]
    )


# -- figure --------------------------------------------------------------------------


if TYPE_CHECKING:  # the figure's type, beside the figure (matplotlib loads on use)
    from matplotlib.figure import Figure


def fit_figure(fit: HarmonicFit) -> Figure:
    """The model's curves and the fitted gait's (docs/method.md §9.5).

    One panel per component; with the steady module alone a 2 x 2 grid, with the start
    and stop modules one row per module (start, steady, stop) of the four components.

    Args:
        fit: from :func:`fit_gait`.
    """
    from harmonic_gait.viz.plotting import LEGEND_FONTSIZE, new_figure

    modules = fit.modules or {"steady": ModuleFit("steady", fit.target, fit.fitted, fit.residuals)}
    rows = list(modules.values())
    if len(rows) == 1:
        fig, grid = new_figure(2, 2, figsize=(12, 7), sharex=True)
        panels = [(rows[0], i, ax) for i, ax in enumerate(grid.ravel())]
        bottom = list(grid[1])
    else:
        fig, grid = new_figure(len(rows), 4, figsize=(18, 3.6 * len(rows)), sharex="row")
        panels = [(m, i, grid[r, i]) for r, m in enumerate(rows) for i in range(4)]
        bottom = [grid[r, i] for r in range(len(rows)) for i in range(4)]
    ds = fit.lipm["double_support"] * fit.target.module_duration
    for m, i, ax in panels:
        comp = FIT_COMPONENTS[i]
        tau = m.target.tau
        ax.plot(tau, m.target.curves[:, i], color="black", label="pendulum (model)")
        ax.plot(tau, m.fitted[:, i], "--", color="tab:orange", label="harmonic fit")
        r = m.residuals[comp]
        where = "" if len(rows) == 1 else f"{m.kind} "
        ax.set_title(f"{where}{comp}: RMS {1e3 * r.rms:.1f} mm, max {1e3 * r.max:.1f} mm")
        ax.set_ylabel(f"{comp} [m] (support-foot frame)")
        ax.grid(True, alpha=0.3)
        ax.axvline(ds, color="0.6", lw=0.8, ls=":", label=f"end of double support ({ds:.3g} s)")
    for ax in bottom:
        ax.set_xlabel("module time [s]")
    fig.legend(
        handles=panels[0][2].get_legend_handles_labels()[0],
        loc="outside lower center",
        ncols=3,
        fontsize=LEGEND_FONTSIZE,
    )
    p = fit.gait.gait
    fig.suptitle(
        f"Harmonic fit of the pendulum ({', '.join(modules)}): v = {p.speed:g} m/s, L = {p.step_length:g} m, "
        f"z_c = {p.com_height:g} m (method §9)"
    )
    return fig


def plot_fit(fit: HarmonicFit, path: str | Path) -> Path:
    """Write :func:`fit_figure` to ``path`` (``.png`` or ``.svg``), whole or not at all."""
    from harmonic_gait.viz.plotting import save_figure

    return save_figure(fit_figure(fit), path)


__all__ = [
    "FIT_COMPONENTS",
    "FIT_MODULES",
    "ComponentResidual",
    "FitTarget",
    "HarmonicFit",
    "ModuleFit",
    "fit_gait",
    "fit_modules",
    "module_curves",
    "periodic_target",
    "plot_fit",
    "stop_target_duration",
    "walk_target",
]
