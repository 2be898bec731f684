"""What the stabiliser did, tick by tick: the log an engineer tunes its gains by (docs/method.md §16.10).

A :class:`StabiliserRecorder` takes, after each :meth:`Stabiliser.update
<harmonic_gait.control.stabiliser.Stabiliser.update>`, the law's terms (the DCM error it
read, the CoP shift, each foot's desired CoP and admittance rotation, the swing foot's
rise and foothold shift, the joint corrections) and the CoP each foot's force-torque
sensor measured, into arrays allocated once for the whole walk; :meth:`~StabiliserRecorder.log`
returns them as a :class:`StabiliserLog`, which writes ``stabiliser.csv``. The measured
CoP is the one the admittance (part 2 of the law) drives toward the desired one,

.. math:: p^{meas} = (-\\tau_y / F_z,\\; \\tau_x / F_z) \\quad (F_z > F_{contact}),

so that the two can be laid over each other (``stabiliser.png``,
:func:`harmonic_gait.viz.sim_plots.plot_stabiliser`). Feet index 0 = left, 1 = right.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.pose import SIDES
from harmonic_gait.io import write_csv

if TYPE_CHECKING:
    from harmonic_gait.control.sensors import SensorReading
    from harmonic_gait.control.stabiliser import Stabiliser


@dataclass(frozen=True)
class StabiliserLog:
    """The stabiliser's terms at each of ``n`` ticks (docs/method.md §16.2, §16.10).

    Attributes:
        t: planned time of the tick in [s], (n,).
        dcm_error: the DCM error the DCM term read (x, y, base frame) in [m], (n, 2).
        cop_shift: the desired CoPs' shift by the DCM term (x, y) in [m], (n, 2).
        measured_cop: each foot's CoP from its force-torque sensor (sole frame, x, y) in
            [m], NaN while the foot carries no more than ``contact_force``, (n, 2, 2).
        desired_cop: each foot's desired CoP in [m], NaN while its admittance is off,
            (n, 2, 2).
        ankle_rotation: each foot's admittance rotation (x, y) in [rad], (n, 2, 2).
        swing_lift: each foot's rise by the swing-foot terms in [m], (n, 2).
        step_shift: each foot's foothold shift (forward, left) in [m], (n, 2, 2).
        correction: the leg-joint corrections in [rad], (n, j).
        joint_names: the ``j`` leg joints.
    """

    t: NDArray[np.float64]
    dcm_error: NDArray[np.float64]
    cop_shift: NDArray[np.float64]
    measured_cop: NDArray[np.float64]
    desired_cop: NDArray[np.float64]
    ankle_rotation: NDArray[np.float64]
    swing_lift: NDArray[np.float64]
    step_shift: NDArray[np.float64]
    correction: NDArray[np.float64]
    joint_names: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def columns(self) -> list[str]:
        """CSV header of :meth:`to_table`."""
        cols = ["t", "dcm_error_x", "dcm_error_y", "cop_shift_x", "cop_shift_y"]
        for side in SIDES:
            cols += [f"{side}_cop_x", f"{side}_cop_y"]
            cols += [f"{side}_desired_cop_x", f"{side}_desired_cop_y"]
            cols += [f"{side}_ankle_roll", f"{side}_ankle_pitch", f"{side}_swing_lift"]
            cols += [f"{side}_step_forward", f"{side}_step_left"]
        cols += [f"dq_{j}" for j in self.joint_names]
        return cols

    def to_table(self) -> NDArray[np.float64]:
        """Every term as one float array, columns :meth:`columns`, (n, 5 + 18 + j)."""
        feet = []
        for i in range(2):
            feet += [
                self.measured_cop[:, i],
                self.desired_cop[:, i],
                self.ankle_rotation[:, i],
                self.swing_lift[:, i, None],
                self.step_shift[:, i],
            ]
        return np.column_stack([self.t, self.dcm_error, self.cop_shift, *feet, self.correction])

    def save(self, path: str | Path) -> Path:
        """Write the log as CSV (``stabiliser.csv``; a NaN term is written ``nan``),
        whole or not at all."""
        return write_csv(path, self.columns(), self.to_table().T, float_format="%.7g")


class StabiliserRecorder:
    """Records a :class:`StabiliserLog` of up to ``capacity`` ticks into arrays
    allocated once (module docstring).

    Args:
        capacity: the most ticks the walk has.
        joint_names: the leg joints, in the correction's order.
        contact_force: normal force in [N] above which a foot's CoP is measured (the
            stabiliser's ``contact_force``).
    """

    def __init__(self, capacity: int, joint_names: tuple[str, ...], contact_force: float) -> None:
        n, j = int(capacity), len(joint_names)
        self.joint_names = tuple(joint_names)
        self.contact_force = float(contact_force)
        self.count = 0
        self._t = np.empty(n)
        self._dcm = np.empty((n, 2))
        self._shift = np.empty((n, 2))
        self._desired = np.empty((n, 2, 2))
        self._ankle = np.empty((n, 2, 2))
        self._lift = np.empty((n, 2))
        self._step = np.empty((n, 2, 2))
        self._correction = np.empty((n, j))
        self._force = np.empty((n, 2, 3))
        self._torque = np.empty((n, 2, 3))

    def record(self, t: float, stabiliser: Stabiliser, reading: SensorReading) -> None:
        """Append the tick at planned time ``t`` [s]: ``stabiliser``'s terms after its
        update on ``reading`` (the reading it was given; its CoPs are computed by
        :meth:`log`, for all ticks at once)."""
        k = self.count
        self._t[k] = t
        self._dcm[k] = stabiliser.dcm_estimate
        self._shift[k] = stabiliser.cop_shift
        self._desired[k] = stabiliser.desired_cop
        self._ankle[k] = stabiliser.ankle_rotation
        self._lift[k] = stabiliser.swing_lift
        self._step[k] = stabiliser.step_shift
        self._correction[k] = stabiliser.correction
        self._force[k] = reading.foot_force
        self._torque[k] = reading.foot_torque
        self.count = k + 1

    def log(self) -> StabiliserLog:
        """The ticks recorded so far (copies)."""
        n = self.count
        fz, torque = self._force[:n, :, 2], self._torque[:n]
        loaded = fz > self.contact_force
        with np.errstate(divide="ignore", invalid="ignore"):
            measured = np.stack([-torque[..., 1] / fz, torque[..., 0] / fz], axis=-1)
        measured[~loaded] = np.nan
        return StabiliserLog(
            t=self._t[:n].copy(),
            dcm_error=self._dcm[:n].copy(),
            cop_shift=self._shift[:n].copy(),
            measured_cop=measured,
            desired_cop=self._desired[:n].copy(),
            ankle_rotation=self._ankle[:n].copy(),
            swing_lift=self._lift[:n].copy(),
            step_shift=self._step[:n].copy(),
            correction=self._correction[:n].copy(),
            joint_names=self.joint_names,
        )


__all__ = ["StabiliserLog", "StabiliserRecorder"]
