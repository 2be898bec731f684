"""Hand-made walks for the criterion tests (docs/method.md §8, §15).

A walk of modules of ``MODULE_T`` seconds each, sampled every ``DT`` seconds; in each
module single support is its local time 0.5 s to 1.5 s, and the swing foot is off the
ground then. The tests fill in the moments, forces, CoPs and CoM they need and work out
the expected criteria by hand from the same timeline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.sim.series import SimSeries

DT = 0.1
"""Sample spacing of the hand-made runs in [s]."""
MODULE_T = 2.0
"""Every hand-made module lasts 2 s; single support is its local time 0.5 s to 1.5 s."""
_EPS = 1e-9


@dataclass(frozen=True)
class Mod:
    """A module of the hand-made plan: its kind and its time span in [s]."""

    kind: str
    t_start: float
    t_end: float


@dataclass(frozen=True)
class Plan:
    """The part of a walk plan the criteria read: the modules and the gait."""

    modules: list[Mod]
    gait: Gait

    @property
    def steady(self) -> list[Mod]:
        return [m for m in self.modules if m.kind == "steady"]


def plan_of(kinds: tuple[str, ...], gait: Gait) -> Plan:
    """Modules of the given kinds, one after the other, ``MODULE_T`` seconds each."""
    return Plan([Mod(k, i * MODULE_T, (i + 1) * MODULE_T) for i, k in enumerate(kinds)], gait)


@dataclass(frozen=True)
class Timeline:
    """The samples of a hand-made walk.

    Attributes:
        t: sample times in [s].
        module: index of the module of each sample.
        swing_side: +1 where the left foot swings (the right one, index 1, supports).
        single_support: in single support (module local time 0.5 s to 1.5 s).
        support: index of the support foot (0 left, 1 right) of each sample's module.
        contact: (n, 2) feet on the ground: both but the swing foot in single support.
    """

    t: NDArray[np.float64]
    module: NDArray[np.int64]
    swing_side: NDArray[np.int64]
    single_support: NDArray[np.bool_]
    support: NDArray[np.int64]
    contact: NDArray[np.bool_]

    @property
    def n(self) -> int:
        return int(self.t.size)


def timeline(swing_of_module: tuple[int, ...]) -> Timeline:
    """Samples every ``DT`` over ``len(swing_of_module)`` modules; module ``i`` swings
    the left foot where ``swing_of_module[i]`` is +1, the right one where it is -1."""
    n_mod = len(swing_of_module)
    t = np.round(np.arange(round(n_mod * MODULE_T / DT) + 1) * DT, 10)
    module = np.minimum((t // MODULE_T).astype(np.int64), n_mod - 1)
    local = t - module * MODULE_T
    swing = np.array(swing_of_module, dtype=np.int64)[module]
    single = (local >= 0.5 - _EPS) & (local <= 1.5 + _EPS)
    support = np.where(swing > 0, 1, 0)
    contact = np.ones((t.size, 2), dtype=bool)
    rows = np.arange(t.size)
    contact[rows[single], 1 - support[single]] = False
    return Timeline(t, module, swing, single, support, contact)


def series_of(
    tl: Timeline,
    *,
    foot_moment: NDArray[np.float64],
    foot_force: NDArray[np.float64],
    cop: NDArray[np.float64],
    com: NDArray[np.float64],
    torque: NDArray[np.float64] | None = None,
    joint_velocities: NDArray[np.float64] | None = None,
) -> SimSeries:
    """A :class:`SimSeries` of two joints (``knee``, ``ankle``) on the timeline: the F/T
    sensors read the given foot wrench, the body stands still and upright, and every
    channel not given is zero."""
    zeros2 = np.zeros((tl.n, 2))
    return SimSeries(
        t=tl.t,
        module=tl.module,
        swing_side=tl.swing_side,
        single_support=tl.single_support,
        foot_force=foot_force,
        foot_moment=foot_moment,
        cop=cop,
        cop_world=cop.copy(),
        sole_position=np.zeros((tl.n, 2, 3)),
        contact=tl.contact,
        ft_force=foot_force.copy(),
        ft_torque=foot_moment.copy(),
        zmp=zeros2,
        base_position=np.zeros((tl.n, 3)),
        base_quaternion=np.tile([1.0, 0.0, 0.0, 0.0], (tl.n, 1)),
        base_rpy=np.zeros((tl.n, 3)),
        com=com,
        joints=zeros2,
        joint_velocities=zeros2 if joint_velocities is None else joint_velocities,
        command=zeros2,
        drive_command=zeros2,
        torque=zeros2 if torque is None else torque,
        qpos=np.zeros((tl.n, 7)),
        joint_names=("knee", "ankle"),
    )
