"""The dynamics filter: a CoM plan whose whole-body CoP stays inside a bound (docs/method.md §7.11).

The frames plan the CoM by the cart-table model; the whole robot's motion, solved by IK,
needs other centres of pressure (its inverse dynamics, :mod:`~harmonic_gait.sim.feedforward`):
on the laboratory biped's paper walk 6 cm from the sole centre at lift-off. The filter
moves the planned CoM so that each loaded foot's planned CoP stays within ``radius`` of
its sole centre, the two-stage idea of Kajita et al. (2003), which corrects a
preview-controlled CoM for the multibody model's ZMP error, here with a bound instead of
a target.

Each pass takes the inverse dynamics of the current plan and each foot's CoP
:math:`p_k` (sole frame) and load share :math:`s_k = F_{z,k} / \\sum F_z`; the wanted
shift of the ZMP is the share-weighted pull of every CoP back onto the bound,

.. math::

    e(t) = \\sum_k s_k\\, R_z(\\psi_k) \\big(\\operatorname{clip}_r(p_k) - p_k\\big),
    \\qquad \\operatorname{clip}_r(p) = p \\min(1, r / |p|),

and the CoM shift :math:`\\Delta c` that moves the cart-table ZMP by :math:`e`,
:math:`\\Delta c - \\Delta\\ddot c / \\omega_0^2 = e` with :math:`\\omega_0 = \\sqrt{g/z_c}`,
is its bounded solution

.. math::

    \\Delta c(t) = \\frac{\\omega_0}{2} \\int e^{-\\omega_0 |t - s|}\\, e(s)\\, ds, \\qquad
    \\Delta\\ddot c = \\omega_0^2 (\\Delta c - e),

which anticipates: it starts to move the CoM before the CoP would leave the bound. The
shift is added to the frames' ``com_x``, ``com_y`` (and their rates), IK solves the new
frames, and the next pass starts from them, until the wanted shift is below ``tolerance``
or ``max_passes`` have run (the whole-body ZMP follows the cart-table one only
approximately, so one pass leaves a few millimetres).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.sim.feedforward import PlannedDynamics, planned_dynamics, sole_cops

if TYPE_CHECKING:
    import mujoco

    from harmonic_gait.gait.frames import Frames
    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.robot.ik import JointTrajectory
    from harmonic_gait.robot.robotfile import Robot


SOLE_SHARE: Final[float] = 1.0 / 3.0
"""The default bound's share of the way from the sole centre to its nearer edge."""


def default_cop_bound(gait: Gait) -> float:
    """The filter's bound for ``gait``'s feet in [m] (docs/method.md §7.11): a third of
    the way from the sole centre to its nearer edge,
    :math:`r = \\min(l, w) / 6` for the sole's ``foot_length`` :math:`l` and
    ``foot_width`` :math:`w` (the laboratory biped's 0.32 x 0.18 m sole: 3 cm; G1's
    0.18 x 0.07 m: 1.17 cm). The CoP then keeps two thirds of the half width as margin
    for what the plan does not know."""
    g = gait.gait
    return SOLE_SHARE * 0.5 * min(g.foot_length, g.foot_width)


@dataclass(frozen=True)
class FilteredPlan:
    """A plan after the dynamics filter.

    Attributes:
        frames: the frames with the CoM shifted.
        trajectory: their whole-body IK.
        dynamics: the inverse dynamics of that trajectory (what the compliance
            feedforward commands).
        com_shift: the CoM shift :math:`\\Delta c` (x, y) in [m] added to the frames,
            shape (n, 2), world frame.
        passes: the passes run.
        cop_radius: the largest planned CoP distance from its sole centre left, in [m],
            over the loaded feet (carrying more than 1 N; an unloaded foot's CoP is its
            sole centre, :func:`~harmonic_gait.sim.feedforward.sole_cops`).
    """

    frames: Frames
    trajectory: JointTrajectory
    dynamics: PlannedDynamics
    com_shift: NDArray[np.float64]
    passes: int
    cop_radius: float


def zmp_correction(
    dynamics: PlannedDynamics, frames: Frames, radius: float
) -> tuple[NDArray[np.float64], float]:
    """The wanted shift :math:`e` (x, y) of the ZMP in [m], shape (n, 2), world frame
    (module docstring), that brings every loaded foot's planned CoP within ``radius`` [m]
    of its sole centre; and the largest CoP distance now, in [m]."""
    cops = sole_cops(dynamics, frames)
    fz = np.maximum(dynamics.wrenches[:, :, 2], 0.0)
    total = np.maximum(fz.sum(axis=1), 1.0)
    correction = np.zeros((len(frames), 2))
    distance = np.linalg.norm(cops, axis=2)
    for k, foot in enumerate((frames.left_foot, frames.right_foot)):
        scale = np.minimum(1.0, radius / np.maximum(distance[:, k], 1e-12))
        pull = cops[:, k] * ((scale - 1.0) * fz[:, k] / total)[:, None]
        c, s = np.cos(foot[:, 5]), np.sin(foot[:, 5])
        correction[:, 0] += c * pull[:, 0] - s * pull[:, 1]
        correction[:, 1] += s * pull[:, 0] + c * pull[:, 1]
    return correction, float(distance.max(initial=0.0))  # (an unloaded foot's CoP is 0)


def com_shift(
    correction: NDArray[np.float64], dt: float, omega: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The bounded CoM shift :math:`\\Delta c` that moves the cart-table ZMP by
    ``correction`` (n, 2) [m], sampled every ``dt`` [s] (module docstring), and its
    acceleration :math:`\\omega_0^2 (\\Delta c - e)`; ``omega`` = :math:`\\omega_0` [1/s]."""
    # scipy.fft, not scipy.signal.fftconvolve (the same transforms): importing
    # scipy.signal takes most of a second, in the stream's start and in its filter worker
    import scipy.fft

    n = correction.shape[0]
    lags = dt * np.arange(-(n - 1), n)
    kernel = 0.5 * omega * dt * np.exp(-omega * np.abs(lags))
    # the kernel spans every lag of the walk; by FFT, O(n log n) for a long walk: the full
    # convolution has 3n - 2 samples, and the n centred on the walk's are its "same" part
    size = scipy.fft.next_fast_len(3 * n - 2, True)
    spectrum = scipy.fft.rfft(kernel, size)
    full = scipy.fft.irfft(
        scipy.fft.rfft(correction, size, axis=0) * spectrum[:, None], size, axis=0
    )
    shift = np.ascontiguousarray(full[n - 1 : 2 * n - 1])
    return shift, omega**2 * (shift - correction)


def filter_cop(
    model: mujoco.MjModel,
    robot: Robot,
    frames: Frames,
    trajectory: JointTrajectory,
    k_h: float,
    radius: float,
    *,
    max_passes: int = 5,
    tolerance: float = 1e-3,
) -> FilteredPlan:
    """The frames and IK of a plan whose planned CoPs stay within ``radius`` of the soles
    (module docstring).

    Args:
        model: the model of the inverse dynamics (as :func:`~.feedforward.planned_dynamics`).
        robot: the robot.
        frames: the planned frames, evenly spaced in time.
        trajectory: their IK.
        k_h: the gait's under-rotation coefficient (docs/method.md §5), for IK.
        radius: the bound in [m], > 0.
        max_passes: the most passes of inverse dynamics and IK, >= 1.
        tolerance: the wanted ZMP shift in [m] below which the filter stops.

    Raises:
        ConfigError: ``radius`` not > 0 or ``max_passes`` < 1.
        UnreachablePoseError: IK cannot reach a filtered frame.
    """
    from harmonic_gait.robot.ik import WholeBodyIK

    if not (np.isfinite(radius) and radius > 0.0):
        raise ConfigError("<library call>", "cop_bound", radius, "a distance > 0 m")
    if max_passes < 1:
        raise ConfigError("<library call>", "max_passes", max_passes, ">= 1")
    gravity = float(np.linalg.norm(model.opt.gravity))
    omega = float(np.sqrt(gravity / frames.com_z))
    dt = float(frames.t[1] - frames.t[0])
    columns = [INDEX["com_x"], INDEX["com_y"]]
    original = frames.pose[:, columns].copy()
    ik = WholeBodyIK(robot)
    dynamics = planned_dynamics(model, robot, trajectory, frames)
    correction, worst = zmp_correction(dynamics, frames, radius)
    passes = 0
    while passes < max_passes and np.abs(correction).max(initial=0.0) > tolerance:
        shift, acceleration = com_shift(correction, dt, omega)
        pose, velocity, acc = (
            frames.pose.copy(),
            frames.velocity.copy(),
            frames.acceleration.copy(),
        )
        pose[:, columns] += shift
        velocity[:, columns] += np.gradient(shift, dt, axis=0)
        acc[:, columns] += acceleration
        frames = replace(frames, pose=pose, velocity=velocity, acceleration=acc)
        trajectory = ik.solve_frames(frames, k_h)
        dynamics = planned_dynamics(model, robot, trajectory, frames)
        correction, worst = zmp_correction(dynamics, frames, radius)
        passes += 1
    # the result says it is filtered (SimulationResult.cop_bound); the input is not touched
    trajectory = replace(trajectory, meta={**trajectory.meta, "cop_bound": float(radius)})
    return FilteredPlan(
        frames, trajectory, dynamics, frames.pose[:, columns] - original, passes, worst
    )


__all__ = ["FilteredPlan", "com_shift", "default_cop_bound", "filter_cop", "zmp_correction"]
