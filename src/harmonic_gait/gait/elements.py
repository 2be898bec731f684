"""Elements: the building blocks of every pose component (docs/method.md §1, paper eq. 2).

An element acts on one component of S, starts ``t_b`` seconds after the start of its
module, lasts ``T > 0`` and changes the component by ``H``. After its window it
*holds* ``H`` (docs/method.md §1, decision). Two kinds exist:

``harmonic`` (the paper's ``1 - cos`` ramp, amplitude ``A = H/2``)

.. math::

    \\Delta s(\\tau) = \\begin{cases}
        0 & \\tau \\le 0 \\\\
        \\tfrac{H}{2}\\,(1 - \\cos(\\pi\\tau/T)) & 0 < \\tau < T \\\\
        H & \\tau \\ge T
    \\end{cases}

``linear`` (a straight segment): :math:`\\Delta s = H\\,\\tau/T` inside the window.

with :math:`\\tau = t - (t_{module} + t_b)`. Velocity and acceleration are analytic and
zero outside the window. Elements on one component add (superposition).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from harmonic_gait.gait.pose import INDEX

ElementKind = Literal["harmonic", "linear"]
ELEMENT_KINDS: tuple[str, ...] = ("harmonic", "linear")


@dataclass(frozen=True, slots=True)
class Element:
    """One element on one component (docs/method.md §1).

    Attributes:
        component: name of the pose component it changes (see :data:`~harmonic_gait.gait.pose.COMPONENTS`).
        t_b: start time in [s] after the start of its module.
        T: duration in [s], > 0.
        H: total change of the component ([m] or [rad]).
        kind: ``"harmonic"`` (1 - cos ramp) or ``"linear"``.
        name: label for figures and parameter paths (e.g. ``"lift"``).
    """

    component: str
    t_b: float
    T: float
    H: float
    kind: ElementKind = "harmonic"
    name: str = ""

    def __post_init__(self) -> None:
        if self.component not in INDEX:
            raise ValueError(f"unknown component {self.component!r}")
        if not (self.T > 0 and math.isfinite(self.T)):
            raise ValueError(f"element {self.name or self.component}: T = {self.T!r}, must be > 0")
        if self.kind not in ELEMENT_KINDS:
            raise ValueError(f"element kind {self.kind!r}: must be one of {ELEMENT_KINDS}")

    @property
    def A(self) -> float:
        """Amplitude ``H / 2`` as in the paper's Table 2."""
        return 0.5 * self.H

    @property
    def t_end(self) -> float:
        """End of the window ``t_b + T`` in [s] (module time)."""
        return self.t_b + self.T

    @property
    def index(self) -> int:
        """Column of its component in S."""
        return INDEX[self.component]

    def evaluate(
        self, tau: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Change, velocity and acceleration at module time(s) ``tau`` [s].

        Args:
            tau: time since the start of the module in [s] (scalar or array).

        Returns:
            ``(ds, ds/dt, d2s/dt2)`` arrays of the shape of ``tau``.
        """
        return evaluate_element(self.kind, self.t_b, self.T, self.H, np.asarray(tau, dtype=float))

    def value(self, tau: float) -> float:
        """Scalar change at module time ``tau`` [s], no numpy (the per-frame path)."""
        return element_value(self.kind == "linear", self.t_b, self.T, self.H, tau)


def evaluate_element(
    kind: str, t_b: float, T: float, H: float, tau: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Vectorised element evaluation (docs/method.md §1); see the module docstring."""
    x = tau - t_b
    # the window ends at t_b + T as Element.t_end computes it (tau - t_b can fall an
    # ulp short of T at tau = t_b + T)
    after = tau >= t_b + T
    inside = (x > 0.0) & ~after
    if kind == "linear":
        pos = np.where(after, H, np.where(inside, H * x / T, 0.0))
        vel = np.where(inside, H / T, 0.0)
        acc = np.zeros_like(x)
        return pos, vel, acc
    w = math.pi / T
    a = 0.5 * H
    # the harmonic is evaluated inside the window only (cos once, for s and s'')
    phase = w * np.minimum(x[inside], T)  # as the clip of the window: x < T by an ulp
    cos = np.cos(phase)
    pos = np.where(after, H, 0.0)
    pos[inside] = a * (1.0 - cos)
    vel = np.zeros_like(x)
    vel[inside] = a * w * np.sin(phase)
    acc = np.zeros_like(x)
    acc[inside] = a * w * w * cos
    return pos, vel, acc


def element_value(linear: bool, t_b: float, T: float, H: float, tau: float) -> float:
    """Scalar element change at module time ``tau`` (docs/method.md §1)."""
    x = tau - t_b
    if x <= 0.0:
        return 0.0
    if tau >= t_b + T:
        return H
    if linear:
        return H * x / T
    return 0.5 * H * (1.0 - math.cos(math.pi * x / T))


def element_acceleration(linear: bool, t_b: float, T: float, H: float, tau: float) -> float:
    """Scalar second derivative of the element change at module time ``tau`` [unit/s^2]
    (docs/method.md §1): :math:`\\frac{H}{2} (\\pi/T)^2 \\cos(\\pi x / T)` inside a harmonic
    element's window, 0 elsewhere and for a linear element (the per-frame form of
    :func:`evaluate_element`'s acceleration)."""
    x = tau - t_b
    if linear or x <= 0.0 or tau >= t_b + T:
        return 0.0
    w = math.pi / T
    return 0.5 * H * w * w * math.cos(w * x)
