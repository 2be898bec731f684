"""What the stabiliser did, tick by tick: the log an engineer tunes its gains by (docs/method.md §16.10).

A :class:`StabiliserRecorder` takes, after each :meth:`Stabiliser.update
<harmonic_gait.control.stabiliser.Stabiliser.update>`, the law's terms (the DCM error it
read, the CoP shift, each foot's desired CoP and admittance rotation, the swing foot's
rise and foothold shift, the joint corrections) and each foot's force-torque reading,
into blocks of arrays allocated once each (one block for a simulated walk, one every few
seconds for a stream, which never copies what it has recorded);
:meth:`~StabiliserRecorder.log` returns them as a :class:`StabiliserLog`, which writes
``stabiliser.csv``. The measured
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

from harmonic_gait.exceptions import ConfigError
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


_JOINTS = -1
"""A row dimension of :data:`_FIELDS` that is the robot's number of leg joints."""

_FIELDS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("t", ()),
    ("dcm_error", (2,)),
    ("cop_shift", (2,)),
    ("desired_cop", (2, 2)),
    ("ankle_rotation", (2, 2)),
    ("swing_lift", (2,)),
    ("step_shift", (2, 2)),
    ("correction", (_JOINTS,)),
    ("force", (2, 3)),
    ("torque", (2, 3)),
)
"""What a recorder keeps per tick, with each row's shape."""


class StabiliserRecorder:
    """Records a :class:`StabiliserLog` into blocks of ``block`` ticks, each allocated
    once when the one before is full (nothing is copied while recording, module
    docstring).

    Args:
        block: ticks per block: a walk's whole length (one block, as the simulation
            does), or a few seconds of an open-ended stream.
        joint_names: the leg joints, in the correction's order.
        contact_force: normal force in [N] above which a foot's CoP is measured (the
            stabiliser's ``contact_force``).

    Raises:
        ConfigError: ``block`` below 1.
    """

    def __init__(self, block: int, joint_names: tuple[str, ...], contact_force: float) -> None:
        if int(block) < 1:
            raise ConfigError("<library call>", "block", block, "an integer >= 1")
        self.block = int(block)
        self.joint_names = tuple(joint_names)
        self.contact_force = float(contact_force)
        self._blocks: list[dict[str, NDArray[np.float64]]] = []
        self._filled = self.block  # no block yet: the first record allocates one

    def _allocate(self, rows: int) -> dict[str, NDArray[np.float64]]:
        """Uninitialised arrays of ``rows`` ticks, one per field of :data:`_FIELDS`."""
        j = len(self.joint_names)
        return {
            name: np.empty((rows, *(j if n == _JOINTS else n for n in shape)))
            for name, shape in _FIELDS
        }

    def _new_block(self) -> None:
        arrays = self._allocate(self.block)
        self._blocks.append(arrays)
        self._t, self._dcm, self._shift = arrays["t"], arrays["dcm_error"], arrays["cop_shift"]
        self._desired, self._ankle = arrays["desired_cop"], arrays["ankle_rotation"]
        self._lift, self._step = arrays["swing_lift"], arrays["step_shift"]
        self._correction = arrays["correction"]
        self._force, self._torque = arrays["force"], arrays["torque"]
        self._filled = 0

    def record(self, t: float, stabiliser: Stabiliser, reading: SensorReading) -> None:
        """Append the tick at planned time ``t`` [s]: ``stabiliser``'s terms after its
        update on ``reading`` (the reading it was given; its CoPs are computed by
        :meth:`log`, for all ticks at once)."""
        if self._filled == self.block:
            self._new_block()
        k = self._filled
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
        self._filled = k + 1

    def __len__(self) -> int:
        """Ticks recorded so far."""
        return 0 if not self._blocks else (len(self._blocks) - 1) * self.block + self._filled

    def log(self) -> StabiliserLog:
        """The ticks recorded so far (copies)."""
        parts = [
            {name: a if i + 1 < len(self._blocks) else a[: self._filled] for name, a in b.items()}
            for i, b in enumerate(self._blocks)
        ] or [self._allocate(0)]
        rows = {name: np.concatenate([p[name] for p in parts]) for name, _ in _FIELDS}
        force, torque = rows.pop("force"), rows.pop("torque")
        fz = force[:, :, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            measured = np.stack([-torque[..., 1] / fz, torque[..., 0] / fz], axis=-1)
        measured[~(fz > self.contact_force)] = np.nan
        return StabiliserLog(**rows, measured_cop=measured, joint_names=self.joint_names)


__all__ = ["StabiliserLog", "StabiliserRecorder"]
