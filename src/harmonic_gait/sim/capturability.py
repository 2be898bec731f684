"""The capture bound: the largest push a linear inverted pendulum standing on the robot's
soles could recover from with one step (docs/method.md §17.7).

A robot in single support, pushed, is captured by one step when its divergent component
of motion (DCM) :math:`\\xi = c + \\dot c / \\omega` can be brought inside the support
polygon of the double support that the step makes: from then on the CoP can sit on the
DCM and hold it (Koolen et al. 2012, capturability of the pendulum with finite feet).
For the pendulum of height :math:`h`, :math:`\\omega = \\sqrt{g/h}`, pushed by a force
:math:`F` on its mass :math:`m`, the DCM obeys

.. math::

    \\dot\\xi = \\omega\\,(\\xi - p) + \\frac{F}{m\\,\\omega},

with :math:`p` the CoP in the support sole (a rectangle of half sizes :math:`a`, in its
own frame). The axes of the sole frame decouple: a push of impulse :math:`J` along the
unit vector :math:`u`, lasting :math:`d` from :math:`t = 0`, with any CoP inside the
sole, brings the DCM at the time :math:`T \\ge d` into the box

.. math::

    \\xi(T) \\in e^{\\omega T} \\xi_0
        + u \\frac{J}{m\\,d\\,\\omega^2}\\left(e^{\\omega T} - e^{\\omega (T - d)}\\right)
        \\pm \\left(e^{\\omega T} - 1\\right) a

(each end of the box is the CoP held on one edge of the sole all along). The swing foot
lands at :math:`T` at a centre :math:`q` inside a reach box :math:`Q(T)` (the leg's reach,
no step across the support foot, at most a top speed away from where the swing foot is),
its sole turned by the relative yaw :math:`\\psi`; the push is captured when, for some
:math:`T` on a grid and some :math:`q \\in Q(T)`, the DCM box meets the convex hull of
the two soles. That test is one small linear program (scipy's HiGHS): a point
:math:`z` of the box with

.. math::

    z = s + w + R(\\psi)\\,b, \\qquad |s| \\le \\lambda a, \\qquad |b| \\le (1 - \\lambda) a,
    \\qquad w \\in (1 - \\lambda)\\, Q(T), \\qquad 0 \\le \\lambda \\le 1,

the hull of the support sole (at the origin) and the landed one written in homogeneous
form (:math:`w = (1 - \\lambda) q`), linear in :math:`(z, \\lambda, s, w, b)`. The largest
:math:`J` captured in a direction is then bisected.

Without a step (``reach=None``, or no landing point within reach at :math:`T`) the
support sole alone holds the push when the DCM box meets the sole; the bound without a
step is then the closed form
:math:`J = (a - \\xi_0)\\, m\\, d\\, \\omega^2 / (1 - e^{-\\omega d})`
along an axis of the sole.

The bound leaves out what the pendulum does not have: the angular momentum of the upper
body about the CoM (the hip strategy), the legs' own dynamics and any second step. It is
an upper bound for a controller that keeps the CoM height and steps once; it shows which
push no such controller could recover from, and how far a measured limit is from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from harmonic_gait.exceptions import ConfigError

LIBRARY = "<library call>"


@dataclass(frozen=True)
class StepReach:
    """Where the swing foot can land, in the support sole's frame (x forward, y left).

    Attributes:
        forward: largest distance of the landed sole centre ahead of or behind the
            support sole centre, :math:`|q_x| \\le` ``forward``, in [m].
        inner: smallest lateral distance of the two sole centres in [m] (the swing foot
            never lands across or on the support foot).
        outer: largest lateral distance of the two sole centres in [m].
        speed: top speed of the swing sole along each axis in [m/s]: at the time
            :math:`T` the landing centre lies within ``speed * T`` of where the swing
            sole was at :math:`T = 0`.
    """

    forward: float
    inner: float
    outer: float
    speed: float

    def __post_init__(self) -> None:
        for name in ("forward", "inner", "outer", "speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(LIBRARY, f"reach.{name}", value, "a finite value >= 0")
        if self.outer < self.inner:
            raise ConfigError(LIBRARY, "reach.outer", self.outer, f">= reach.inner {self.inner}")


@dataclass(frozen=True)
class CaptureState:
    """The pendulum when the push begins, in the support sole's frame.

    Attributes:
        dcm: DCM :math:`\\xi_0` (x, y) relative to the support sole centre in [m].
        swing: swing-sole centre (x, y) relative to the support sole centre in [m].
        swing_side: +1 the swing foot is the left one (it lands at y > 0), -1 the right.
        swing_yaw: yaw of the landed sole relative to the support sole in [rad].
    """

    dcm: tuple[float, float]
    swing: tuple[float, float]
    swing_side: int
    swing_yaw: float = 0.0

    def __post_init__(self) -> None:
        if self.swing_side not in (1, -1):
            raise ConfigError(LIBRARY, "swing_side", self.swing_side, "+1 (left) or -1 (right)")


@dataclass(frozen=True)
class CaptureModel:
    """The pendulum, its soles and its step (module docstring).

    Attributes:
        omega: :math:`\\omega = \\sqrt{g/h}` in [1/s].
        mass: robot mass :math:`m` in [kg].
        sole_half: sole half length and half width :math:`a` (x, y) in [m].
        reach: where and how fast the swing foot can land; ``None``: it does not (the
            support sole alone, the bound without a step).
        horizon: latest landing time searched, from the push's start, in [s].
        time_step: spacing of the landing times searched in [s].
    """

    omega: float
    mass: float
    sole_half: tuple[float, float]
    reach: StepReach | None
    horizon: float = 2.0
    time_step: float = 0.02

    def __post_init__(self) -> None:
        for name in ("omega", "mass", "horizon", "time_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(LIBRARY, name, value, "a finite value > 0")
        if min(self.sole_half) <= 0.0:
            raise ConfigError(LIBRARY, "sole_half", list(self.sole_half), "> 0 m each")

    def dcm_box(
        self, state: CaptureState, impulse: ArrayLike, duration: float, t: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Centre and half sizes (x, y) in [m] of the box the DCM can be in at ``t``
        [s] after the push's start (``t >= duration``), the CoP anywhere in the support
        sole; ``impulse`` (x, y) in [N s] in the support sole frame, lasting
        ``duration`` [s] (module docstring)."""
        w = self.omega
        e = math.exp(w * t)
        push = np.asarray(impulse, dtype=float) / (self.mass * duration * w * w)
        centre = e * np.asarray(state.dcm) + push * (e - math.exp(w * (t - duration)))
        return centre, (e - 1.0) * np.asarray(self.sole_half)

    def landing_box(
        self, state: CaptureState, t: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Lower and upper corners (x, y) in [m] of the landing centres reachable at
        ``t`` [s], or ``None`` when none is (or the model has no step)."""
        r = self.reach
        if r is None:
            return None
        side = state.swing_side
        lo = np.array([-r.forward, r.inner if side > 0 else -r.outer])
        hi = np.array([r.forward, r.outer if side > 0 else -r.inner])
        travel = r.speed * t
        swing = np.asarray(state.swing)
        lo = np.maximum(lo, swing - travel)
        hi = np.minimum(hi, swing + travel)
        if (lo > hi).any():
            return None
        return lo, hi

    def captured_at(
        self, state: CaptureState, impulse: ArrayLike, duration: float, t: float
    ) -> bool:
        """Whether a step landing at ``t`` [s] can capture the push: the linear program
        of the module docstring (variables z, lambda, s, w, b); where no step can land
        at ``t``, whether the support sole alone holds the DCM (the DCM box meets it)."""
        centre, half = self.dcm_box(state, impulse, duration, t)
        a = np.asarray(self.sole_half)
        landing = self.landing_box(state, t)
        if landing is None:  # no step: the support sole alone
            return bool((np.abs(centre) <= a + half).all())
        lo, hi = landing
        c, s = math.cos(state.swing_yaw), math.sin(state.swing_yaw)
        rot = np.array([[c, -s], [s, c]])
        # the hull lies in the box around both soles: a DCM box outside it is not captured
        landed = np.abs(rot) @ a
        if (centre - half > np.maximum(a, hi + landed)).any() or (
            centre + half < np.minimum(-a, lo - landed)
        ).any():
            return False
        # columns: z0 z1 | lam | s0 s1 | w0 w1 | b0 b1
        rows: list[NDArray[np.float64]] = []
        rhs: list[float] = []

        def at_most(coeffs: dict[int, float], value: float) -> None:
            row = np.zeros(9)
            for k, v in coeffs.items():
                row[k] = v
            rows.append(row)
            rhs.append(value)

        for i in range(2):
            at_most({3 + i: 1.0, 2: -a[i]}, 0.0)  # s_i <= lam a_i
            at_most({3 + i: -1.0, 2: -a[i]}, 0.0)  # -s_i <= lam a_i
            at_most({7 + i: 1.0, 2: a[i]}, a[i])  # b_i <= (1 - lam) a_i
            at_most({7 + i: -1.0, 2: a[i]}, a[i])
            at_most({5 + i: 1.0, 2: hi[i]}, hi[i])  # w_i <= (1 - lam) hi_i
            at_most({5 + i: -1.0, 2: -lo[i]}, -lo[i])  # w_i >= (1 - lam) lo_i
        equal = np.zeros((2, 9))
        for i in range(2):  # z = s + w + R b
            equal[i, i] = 1.0
            equal[i, 3 + i] = -1.0
            equal[i, 5 + i] = -1.0
            equal[i, 7:9] = -rot[i]
        # z in the DCM box, 0 <= lam <= 1, the others free
        box = [(float(c_ - h_), float(c_ + h_)) for c_, h_ in zip(centre, half, strict=True)]
        bounds = [*box, (0.0, 1.0)] + [(None, None)] * 6
        result = linprog(
            np.zeros(9),
            A_ub=np.array(rows),
            b_ub=np.array(rhs),
            A_eq=equal,
            b_eq=np.zeros(2),
            bounds=bounds,
            method="highs",
        )
        return bool(result.status == 0)

    def landing_times(self, duration: float) -> NDArray[np.float64]:
        """The landing times searched: from the push's end to :attr:`horizon`, every
        :attr:`time_step` [s]."""
        n = max(math.floor((self.horizon - duration) / self.time_step + 1e-9), 0)
        return duration + self.time_step * np.arange(n + 1)

    def earliest_capture(
        self, state: CaptureState, impulse: ArrayLike, duration: float
    ) -> float | None:
        """The earliest landing time [s] that captures the push, or ``None``."""
        for t in self.landing_times(duration):
            if self.captured_at(state, impulse, duration, float(t)):
                return float(t)
        return None

    def limit(
        self,
        state: CaptureState,
        direction: ArrayLike,
        duration: float,
        *,
        upper: float = 2000.0,
        tolerance: float = 0.5,
    ) -> float:
        """The largest impulse [N s] along the unit ``direction`` (x, y; support sole
        frame), lasting ``duration`` [s], that the model captures (with one step, or with
        the support sole alone when :attr:`reach` is ``None``), bisected to
        ``tolerance`` [N s] within ``[0, upper]`` (``upper`` when that is captured, 0
        when even the unpushed pendulum is not).

        Raises:
            ConfigError: a direction that is not a unit vector, a duration or bounds out
                of range.
        """
        u = np.asarray(direction, dtype=float)
        if u.shape != (2,) or abs(float(np.linalg.norm(u)) - 1.0) > 1e-9:
            raise ConfigError(LIBRARY, "direction", u.tolist(), "a unit vector (x, y)")
        if not (0.0 < duration < self.horizon):
            raise ConfigError(
                LIBRARY, "duration", duration, f"> 0 s and < horizon {self.horizon} s"
            )
        if not (upper > 0.0 and tolerance > 0.0):
            raise ConfigError(LIBRARY, "tolerance", tolerance, "> 0 N s, with upper > 0 N s")

        def captured(j: float) -> bool:
            return self.earliest_capture(state, j * u, duration) is not None

        if not captured(0.0):
            return 0.0
        if captured(upper):
            return upper
        lo, hi = 0.0, upper
        while hi - lo > tolerance:
            mid = 0.5 * (lo + hi)
            if captured(mid):
                lo = mid
            else:
                hi = mid
        return lo


__all__ = ["CaptureModel", "CaptureState", "StepReach"]
