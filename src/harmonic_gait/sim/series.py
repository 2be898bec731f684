"""The measured time series of a simulated walk: one row per logged step.

It sits below both the simulation (which fills it) and the criteria (which read it), so
that neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.pose import SIDES


@dataclass
class SimSeries:
    """Measurements of a run, one row per logged step (docs/method.md §7). World frame unless
    stated; feet index 0 = left, 1 = right.

    Attributes:
        t: walk time in [s], shape (n,).
        module: planned module index, shape (n,).
        swing_side: planned swing side (+1 left, -1 right), shape (n,).
        single_support: the plan has the swing foot off the ground, shape (n,).
        foot_force: ground reaction on each foot, foot frame, [N], shape (n, 2, 3).
        foot_moment: its moment about the sole centre, foot frame, [N m], shape (n, 2, 3).
        cop: centre of pressure in the foot frame ``(-M_y/F_z, M_x/F_z)`` [m] (NaN out of
            contact), shape (n, 2, 2).
        cop_world: the same point in the world frame (x, y) [m], shape (n, 2, 2).
        sole_position: measured sole centres [m], shape (n, 2, 3).
        contact: foot in contact (normal force above the threshold), shape (n, 2).
        ft_force, ft_torque: the feet's six-axis sensors as the robot reports them (sensor
            site frame; see the module docstring for the sign) [N], [N m], shape (n, 2, 3).
        zmp: whole-robot ZMP on the floor [m] (NaN when airborne), shape (n, 2).
        base_position: base-body origin [m], shape (n, 3).
        base_quaternion: base orientation (w, x, y, z), shape (n, 4).
        base_rpy: base roll, pitch, yaw [rad], ``R = Rz Ry Rx``, shape (n, 3).
        com: whole-robot centre of mass [m], shape (n, 3).
        joints: leg joint angles [rad], shape (n, j) for the robot's ``j`` leg joints
            (left hip yaw -> ankle roll, right).
        joint_velocities: [rad/s], shape (n, j).
        command: joint-angle command sent to the drives [rad], shape (n, j).
        drive_command: lagged command inside the drives [rad], shape (n, j).
        torque: drive torques [N m], shape (n, j).
        qpos: full MuJoCo ``qpos`` (for replay and video), shape (n, nq).
        joint_names: the leg joints.
    """

    t: NDArray[np.float64]
    module: NDArray[np.int64]
    swing_side: NDArray[np.int64]
    single_support: NDArray[np.bool_]
    foot_force: NDArray[np.float64]
    foot_moment: NDArray[np.float64]
    cop: NDArray[np.float64]
    cop_world: NDArray[np.float64]
    sole_position: NDArray[np.float64]
    contact: NDArray[np.bool_]
    ft_force: NDArray[np.float64]
    ft_torque: NDArray[np.float64]
    zmp: NDArray[np.float64]
    base_position: NDArray[np.float64]
    base_quaternion: NDArray[np.float64]
    base_rpy: NDArray[np.float64]
    com: NDArray[np.float64]
    joints: NDArray[np.float64]
    joint_velocities: NDArray[np.float64]
    command: NDArray[np.float64]
    drive_command: NDArray[np.float64]
    torque: NDArray[np.float64]
    qpos: NDArray[np.float64]
    joint_names: tuple[str, ...] = ()

    _ARRAYS = (
        "t",
        "module",
        "swing_side",
        "single_support",
        "foot_force",
        "foot_moment",
        "cop",
        "cop_world",
        "sole_position",
        "contact",
        "ft_force",
        "ft_torque",
        "zmp",
        "base_position",
        "base_quaternion",
        "base_rpy",
        "com",
        "joints",
        "joint_velocities",
        "command",
        "drive_command",
        "torque",
        "qpos",
    )

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def horizontal_moment(self) -> NDArray[np.float64]:
        """:math:`\\sqrt{M_x^2 + M_y^2}` of each foot in [N m], shape (n, 2) (docs/method.md §8)."""
        return np.hypot(self.foot_moment[..., 0], self.foot_moment[..., 1])

    @classmethod
    def concatenate(cls, parts: list[SimSeries], joint_names: tuple[str, ...]) -> SimSeries:
        """Join chunks in time order."""
        return cls(
            **{k: np.concatenate([getattr(p, k) for p in parts]) for k in cls._ARRAYS},
            joint_names=joint_names,
        )

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The series by name (the fields of :attr:`_ARRAYS`)."""
        return {k: getattr(self, k) for k in self._ARRAYS}

    def rows(self, index: slice | NDArray[np.int64]) -> SimSeries:
        """The rows ``index`` of every series."""
        return SimSeries(
            **{k: v[index] for k, v in self.arrays().items()}, joint_names=self.joint_names
        )

    def head(self, n: int) -> SimSeries:
        """The first ``n`` rows."""
        return self.rows(slice(n))

    def every(self, step: int) -> SimSeries:
        """Every ``step``-th row from the first (``self`` for ``step`` 1)."""
        return self if step == 1 else self.rows(slice(None, None, step))

    def columns(self) -> list[str]:
        """CSV header of :meth:`to_table`."""
        cols = ["t", "module", "swing_side", "single_support"]
        for side in SIDES:
            cols += [f"{side}_F{a}" for a in "xyz"] + [f"{side}_M{a}" for a in "xyz"]
            cols += [f"{side}_cop_x", f"{side}_cop_y", f"{side}_contact"]
            cols += [f"{side}_ft_f{a}" for a in "xyz"] + [f"{side}_ft_t{a}" for a in "xyz"]
        cols += ["zmp_x", "zmp_y", "base_x", "base_y", "base_z"]
        cols += ["base_qw", "base_qx", "base_qy", "base_qz", "base_roll", "base_pitch", "base_yaw"]
        cols += ["com_x", "com_y", "com_z"]
        for prefix in ("q_", "dq_", "u_", "a_", "tau_"):
            cols += [prefix + j for j in self.joint_names]
        return cols

    def to_table(self) -> NDArray[np.float64]:
        """All series as one float array, columns :meth:`columns`."""
        n = len(self)
        feet = []
        for i in range(2):
            feet += [
                self.foot_force[:, i],
                self.foot_moment[:, i],
                self.cop[:, i],
                self.contact[:, i, None].astype(float),
                self.ft_force[:, i],
                self.ft_torque[:, i],
            ]
        return np.column_stack(
            [
                self.t,
                self.module.astype(float),
                self.swing_side.astype(float),
                self.single_support.astype(float).reshape(n, 1),
                *feet,
                self.zmp,
                self.base_position,
                self.base_quaternion,
                self.base_rpy,
                self.com,
                self.joints,
                self.joint_velocities,
                self.command,
                self.drive_command,
                self.torque,
            ]
        )


__all__ = ["SimSeries"]
