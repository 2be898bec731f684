"""A batch of pose frames: the output of a walk, the input of IK (docs/method.md §2, 3, 5).

A :class:`Frames` holds, for ``n`` instants, the pose vector S (docs/method.md §2),
its analytic time derivatives, the support-foot pose of the module each frame
falls in, and the gait constant ``com_z``. Everything is an array over time so
that IK, simulation and plotting vectorise over frames.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.gait.pose import COMPONENTS, INDEX, mean_yaw
from harmonic_gait.io import write_csv, write_npz

LIFT_HEIGHT: Final[float] = 1e-4
"""Height in [m] of the swing sole above its support from which a frame is planned
single support (the criteria's windows, the stabiliser's plan, the plan checks)."""

CSV_COLUMNS: tuple[str, ...] = (
    "t",
    "module",
    "swing_side",
    *COMPONENTS,
    "support_x",
    "support_y",
    "support_z",
    "support_roll",
    "support_pitch",
    "support_yaw",
    "com_z",
    *(f"d_{name}" for name in COMPONENTS),
    *(f"dd_{name}" for name in COMPONENTS),
)
"""Header of a frames CSV file: the issue's 14 columns first, then extras (support pose,
``com_z``, velocities ``d_*`` and accelerations ``dd_*``)."""


@dataclass
class Frames:
    """Pose frames over time.

    Attributes:
        t: time of each frame in [s], shape (n,).
        module: index of the motion module of each frame (0 = start module), shape (n,).
        swing_side: +1 when the left foot swings, -1 when the right foot swings, shape (n,).
        pose: the pose vector S, shape (n, 11), columns in :data:`~harmonic_gait.gait.pose.COMPONENTS`
            order, [m] and [rad].
        velocity: dS/dt, shape (n, 11), [m/s] and [rad/s].
        acceleration: d2S/dt2, shape (n, 11), [m/s^2] and [rad/s^2].
        support: support-foot pose ``[x, y, z, roll, pitch, yaw]`` of each frame's module,
            shape (n, 6), world frame, [m] and [rad].
        com_z: height of the whole-robot centre of mass in [m] (a gait constant).
    """

    t: NDArray[np.float64]
    module: NDArray[np.int64]
    swing_side: NDArray[np.int64]
    pose: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    support: NDArray[np.float64]
    com_z: float
    meta: dict[str, object] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        """Column of S by name, e.g. ``frames["swing_z"]``."""
        try:
            return self.pose[:, INDEX[name]]
        except KeyError:
            raise KeyError(f"unknown component {name!r}; valid: {', '.join(COMPONENTS)}") from None

    # -- derived quantities ------------------------------------------------------------

    @property
    def swing_foot(self) -> NDArray[np.float64]:
        """Swing-foot pose ``[x, y, z, roll, pitch, yaw]``, shape (n, 6)."""
        return self.pose[:, 0:6]

    @property
    def left_foot(self) -> NDArray[np.float64]:
        """Left sole-centre pose ``[x, y, z, roll, pitch, yaw]`` (world), shape (n, 6)."""
        return np.where((self.swing_side > 0)[:, None], self.swing_foot, self.support)

    @property
    def right_foot(self) -> NDArray[np.float64]:
        """Right sole-centre pose ``[x, y, z, roll, pitch, yaw]`` (world), shape (n, 6)."""
        return np.where((self.swing_side < 0)[:, None], self.swing_foot, self.support)

    @property
    def single_support(self) -> NDArray[np.bool_]:
        """Planned single support: the swing sole more than :data:`LIFT_HEIGHT` above its
        support, shape (n,)."""
        return np.asarray(self.swing_foot[:, 2] - self.support[:, 2] > LIFT_HEIGHT)

    @property
    def com(self) -> NDArray[np.float64]:
        """Required whole-robot CoM ``[com_x, com_y, com_z]`` (world), shape (n, 3)."""
        out = np.empty((len(self), 3))
        out[:, 0] = self.pose[:, INDEX["com_x"]]
        out[:, 1] = self.pose[:, INDEX["com_y"]]
        out[:, 2] = self.com_z
        return out

    def zmp(self, gravity: float) -> NDArray[np.float64]:
        """Cart-table ZMP of the planned CoM, :math:`c_{xy} - (z_c/g)\\,\\ddot c_{xy}`
        (docs/method.md §9.1), shape (n, 2), in [m] (world); ``gravity`` in [m/s^2]."""
        acc = self.acceleration[:, [INDEX["com_x"], INDEX["com_y"]]]
        return self.pose[:, [INDEX["com_x"], INDEX["com_y"]]] - (self.com_z / gravity) * acc

    @property
    def body_angles(self) -> NDArray[np.float64]:
        """Extra body rotation ``[body_roll, body_pitch, body_yaw]``, shape (n, 3)."""
        return self.pose[:, INDEX["body_roll"] : INDEX["body_yaw"] + 1]

    @property
    def heading(self) -> NDArray[np.float64]:
        """Walking direction: yaw of the direction-of-motion frame in [rad] (docs/method.md §5).

        The mean of the two foot yaws (a circular mean), so that it turns smoothly with
        the swing-foot yaw element; equal to the gait heading when walking straight.
        """
        return np.asarray(mean_yaw(self.left_foot[:, 5], self.right_foot[:, 5]))

    @property
    def nd_origin(self) -> NDArray[np.float64]:
        """Origin of the direction-of-motion frame: midpoint of the sole centres projected
        on the ground, shape (n, 3), z = 0 (docs/method.md §5)."""
        out = 0.5 * (self.left_foot[:, 0:3] + self.right_foot[:, 0:3])
        out[:, 2] = 0.0
        return out

    def slice(self, mask: NDArray[np.bool_]) -> Frames:
        """Frames where ``mask`` is true."""
        return Frames(
            t=self.t[mask],
            module=self.module[mask],
            swing_side=self.swing_side[mask],
            pose=self.pose[mask],
            velocity=self.velocity[mask],
            acceleration=self.acceleration[mask],
            support=self.support[mask],
            com_z=self.com_z,
            meta=dict(self.meta),
        )

    # -- files -------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write to ``.csv`` (header :data:`CSV_COLUMNS`, swing side as ``left``/``right``)
        or ``.npz`` (one array per name). The file is written whole or not at all.

        ``.npz`` keeps every field exactly (``meta`` as JSON text); ``.csv`` keeps every
        field but ``meta``, floats to 10 significant digits.
        """
        path = Path(path)
        if path.suffix.lower() == ".npz":
            return write_npz(
                path,
                t=self.t,
                module=self.module,
                swing_side=self.swing_side,
                pose=self.pose,
                velocity=self.velocity,
                acceleration=self.acceleration,
                support=self.support,
                com_z=np.float64(self.com_z),
                components=np.array(COMPONENTS),
                meta=np.array(json.dumps(self.meta, default=str)),
            )
        n = len(self)
        columns = [
            self.t,
            self.module,
            np.where(self.swing_side > 0, "left", "right"),
            *self.pose.T,
            *self.support.T,
            np.full(n, self.com_z),
            *self.velocity.T,
            *self.acceleration.T,
        ]
        return write_csv(path, CSV_COLUMNS, columns)

    @classmethod
    def load(cls, path: str | Path) -> Frames:
        """Read a file written by :meth:`save`."""
        path = Path(path)
        if path.suffix.lower() == ".npz":
            with np.load(path) as z:
                return cls(
                    t=z["t"],
                    module=z["module"],
                    swing_side=z["swing_side"],
                    pose=z["pose"],
                    velocity=z["velocity"],
                    acceleration=z["acceleration"],
                    support=z["support"],
                    com_z=float(z["com_z"]),
                    meta=json.loads(str(z["meta"])) if "meta" in z.files else {},
                )
        with open(path, encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
            rows = [line.strip().split(",") for line in fh if line.strip()]
        col = {name: i for i, name in enumerate(header)}
        side = np.array([1 if r[col["swing_side"]] == "left" else -1 for r in rows])
        num = np.array(
            [[float(v) if j != col["swing_side"] else 0.0 for j, v in enumerate(r)] for r in rows]
        )

        def cols(names: tuple[str, ...] | list[str]) -> NDArray[np.float64]:
            return num[:, [col[c] for c in names]]

        support_cols = [f"support_{k}" for k in ("x", "y", "z", "roll", "pitch", "yaw")]
        d_cols = [f"d_{c}" for c in COMPONENTS]
        dd_cols = [f"dd_{c}" for c in COMPONENTS]
        n = num.shape[0]
        return cls(
            t=num[:, col["t"]],
            module=num[:, col["module"]].astype(np.int64),
            swing_side=side.astype(np.int64),
            pose=cols(COMPONENTS),
            velocity=cols(d_cols) if all(c in col for c in d_cols) else np.zeros((n, 11)),
            acceleration=cols(dd_cols) if all(c in col for c in dd_cols) else np.zeros((n, 11)),
            support=cols(support_cols)
            if all(c in col for c in support_cols)
            else np.zeros((n, 6)),
            com_z=float(num[0, col["com_z"]]) if "com_z" in col else float("nan"),
        )
