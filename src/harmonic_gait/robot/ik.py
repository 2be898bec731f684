"""Whole-body inverse kinematics (docs/method.md §6).

Unknowns: the floating-base pose (6) and the 12 leg joints, :math:`q \\in \\mathbb{R}^{18}`
(velocity coordinates: base linear velocity in the world frame, base angular velocity
in the base frame, then the leg joints). Equations, all in the world frame:

.. math::

    e(q) = \\begin{bmatrix}
        p_L^* - p_L(q) \\\\ \\operatorname{vex}(R_L^* R_L(q)^T) \\\\
        p_R^* - p_R(q) \\\\ \\operatorname{vex}(R_R^* R_R(q)^T) \\\\
        c^* - c(q) \\\\ \\operatorname{vex}(R_b^* R_{base}(q)^T)
    \\end{bmatrix} = 0 \\in \\mathbb{R}^{18},
    \\qquad \\operatorname{vex}(E) = \\tfrac12 (E_{32}-E_{23},\\; E_{13}-E_{31},\\; E_{21}-E_{12})

with :math:`p, R` the sole-centre sites (support and swing foot), :math:`c` the
whole-robot CoM and :math:`R_b^*` the body orientation of docs/method.md §5. Eighteen
equations, eighteen unknowns: an exact solve. Newton's iteration

.. math::

    J(q)\\, \\Delta q = e(q), \\qquad q \\leftarrow q \\oplus \\Delta q,
    \\qquad J = \\begin{bmatrix} J_{p,L} \\\\ J_{\\omega,L} \\\\ J_{p,R} \\\\ J_{\\omega,R}
    \\\\ J_{c} \\\\ J_{\\omega,base} \\end{bmatrix}

uses MuJoCo's Jacobians (``mj_jacSite``, ``mj_jacSubtreeCom``, ``mj_jacBody``); at a
solution :math:`\\partial e / \\partial q = -J` exactly, so convergence is quadratic.
:math:`\\oplus` is ``mj_integratePos`` (quaternion update of the free joint). A converged
frame whose rotation errors are below 90 degrees, with all joints in range, is exact; any
other outcome raises :class:`~harmonic_gait.exceptions.UnreachablePoseError`.

Fast path (:class:`AnalyticLegs`): when each leg has intersecting hip axes (yaw, roll,
pitch), a knee and intersecting ankle axes (pitch, roll) on a straight vertical line at
zero angles -- the laboratory biped and Talos do -- the base orientation is fixed by
:math:`R_b^*` and, for a given base position :math:`p`, each leg has a closed-form
solution (Kajita et al., *Introduction to Humanoid Robotics*, section 2.5). The problem
shrinks to the three equations :math:`c(p) = c^*`, solved by Broyden's method. The fast
path is checked at build time on random configurations and tested against the Newton
solver; when it fails on a frame, the Newton solver decides.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError, UnreachablePoseError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.pose import rotation_rpy_batch
from harmonic_gait.io import write_csv, write_npz
from harmonic_gait.robot.orientation import body_rotation
from harmonic_gait.robot.robotfile import Robot

#: Per-frame constants of one analytic leg, as returned by :meth:`AnalyticLegs.prepare`:
#: ``(R7^T row-major, c0, R_base^T R7 row-major, thigh A, shank B, joint signs)``.
LegPrep = tuple[
    tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float, tuple[float, ...]
]

Method = Literal["auto", "newton", "analytic"]

_CSV_DIAGNOSTICS: tuple[str, ...] = ("iterations", "residual", "method")
"""Per-frame diagnostics after the joint velocities in a trajectory CSV file."""

_log = logging.getLogger(__name__)


def _vex_skew(E: NDArray[np.float64]) -> NDArray[np.float64]:
    """``vex((E - E^T) / 2)`` of a batch of 3x3 matrices, shape (..., 3)."""
    return 0.5 * np.stack(
        [E[..., 2, 1] - E[..., 1, 2], E[..., 0, 2] - E[..., 2, 0], E[..., 1, 0] - E[..., 0, 1]],
        axis=-1,
    )


def _max_abs(values: Sequence[float]) -> float:
    """The largest magnitude of ``values``, NaN when one is NaN (as ``np.max`` gives it;
    Python's ``max`` would pass over a NaN that is not first)."""
    return math.nan if math.isnan(sum(values)) else max(map(abs, values))


def _times_transpose(a: Sequence[float], b: Sequence[float]) -> tuple[float, ...]:
    """:math:`A B^T` of two 3x3 matrices, each given and the product returned as nine
    row-major floats: the per-frame 3x3 product in Python floats
    (:meth:`AnalyticLegs.prepare`, :func:`_rotation_error`), where NumPy's call on 3x3
    arrays costs more than the math."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (
        a0 * b0 + a1 * b1 + a2 * b2, a0 * b3 + a1 * b4 + a2 * b5, a0 * b6 + a1 * b7 + a2 * b8,
        a3 * b0 + a4 * b1 + a5 * b2, a3 * b3 + a4 * b4 + a5 * b5, a3 * b6 + a4 * b7 + a5 * b8,
        a6 * b0 + a7 * b1 + a8 * b2, a6 * b3 + a7 * b4 + a8 * b5, a6 * b6 + a7 * b7 + a8 * b8,
    )  # fmt: skip


def _rotation_error(
    target: NDArray[np.float64], actual: NDArray[np.float64]
) -> tuple[float, float, float, float]:
    """:math:`\\operatorname{vex}(E)` and :math:`\\operatorname{tr} E` of
    :math:`E = R^* R^T`, ``target`` :math:`R^*` and ``actual`` :math:`R` (3, 3), in Python
    floats: the per-iteration path of the Newton solver."""
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = _times_transpose(
        target.ravel().tolist(), actual.ravel().tolist()
    )
    return 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01), e00 + e11 + e22


def rotation_angle(Ra: NDArray[np.float64], Rb: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle in [rad] of ``Ra Rb^T`` (geodesic distance of rotations), batched over (..., 3, 3):
    :math:`\\theta = \\operatorname{atan2}(|\\operatorname{vex} E|, (\\operatorname{tr} E - 1)/2)`,
    which needs no clipping where rounding puts the cosine just outside [-1, 1]."""
    E = Ra @ np.swapaxes(Rb, -1, -2)
    c = (np.trace(E, axis1=-2, axis2=-1) - 1.0) * 0.5
    s = np.linalg.norm(_vex_skew(E), axis=-1)
    return np.arctan2(s, c)


@dataclass(slots=True)
class FrameTargets:
    """Targets of one IK frame (docs/method.md §6), world frame.

    Attributes:
        left_position, right_position: sole-centre positions in [m], shape (3,).
        left_rotation, right_rotation: sole frames, shape (3, 3).
        com: whole-robot CoM in [m], shape (3,).
        body_rotation: body orientation R_b (docs/method.md §5), shape (3, 3).
    """

    left_position: NDArray[np.float64]
    left_rotation: NDArray[np.float64]
    right_position: NDArray[np.float64]
    right_rotation: NDArray[np.float64]
    com: NDArray[np.float64]
    body_rotation: NDArray[np.float64]

    def describe(self) -> str:
        lp, rp, c = self.left_position, self.right_position, self.com
        return (
            f"left sole ({lp[0]:.3f}, {lp[1]:.3f}, {lp[2]:.3f}) m, right sole "
            f"({rp[0]:.3f}, {rp[1]:.3f}, {rp[2]:.3f}) m, CoM ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m"
        )


@dataclass(slots=True)
class FrameSolution:
    """Outcome of one IK frame.

    Attributes:
        iterations: Newton (or Broyden) iterations taken.
        residual: max-norm of the task error at the solution ([m] and [rad]).
        method: ``"newton"`` or ``"analytic"``.
    """

    iterations: int
    residual: float
    method: str


@dataclass
class JointTrajectory:
    """Joint trajectory of a walk: the output of IK (docs/method.md §6).

    Attributes:
        t: time of each frame in [s], shape (n,).
        base_position: origin of the base body (world) in [m], shape (n, 3).
        base_quaternion: base orientation, quaternion (w, x, y, z), shape (n, 4).
        joints: leg joint angles in [rad], shape (n, 12): the left leg's six joints in chain
            order (base to foot), then the right leg's.
        joint_velocities: their time derivatives in [rad/s] (second-order finite
            differences), shape (n, 12).
        joint_names: the 12 joint names, in column order.
        iterations: IK iterations per frame, shape (n,).
        residual: max-norm task error per frame ([m], [rad]), shape (n,).
        method: IK method per frame (``"newton"`` / ``"analytic"``).
        robot: robot name.
        joint_roles: the role of each column (``hip_yaw`` ... ``ankle_roll``, see
            :data:`~harmonic_gait.robot.robotfile.LEG_JOINT_ROLES`); empty when unknown.
    """

    t: NDArray[np.float64]
    base_position: NDArray[np.float64]
    base_quaternion: NDArray[np.float64]
    joints: NDArray[np.float64]
    joint_velocities: NDArray[np.float64]
    joint_names: tuple[str, ...]
    iterations: NDArray[np.int64]
    residual: NDArray[np.float64]
    method: tuple[str, ...] = ()
    robot: str = ""
    meta: dict[str, object] = field(default_factory=dict)
    joint_roles: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def columns(self) -> tuple[str, ...]:
        """CSV header: ``t, base_x..base_qz, <12 joints>, d_<12 joints>, iterations,
        residual, method``."""
        return (
            "t",
            "base_x",
            "base_y",
            "base_z",
            "base_qw",
            "base_qx",
            "base_qy",
            "base_qz",
            *self.joint_names,
            *(f"d_{name}" for name in self.joint_names),
            *_CSV_DIAGNOSTICS,
        )

    def qpos(self, robot: Robot, i: int) -> NDArray[np.float64]:
        """Full MuJoCo ``qpos`` of frame ``i`` on ``robot``."""
        return robot.qpos(self.base_position[i], self.base_quaternion[i], self.joints[i])

    def save(self, path: str | Path) -> Path:
        """Write ``.csv`` (header :attr:`columns`) or ``.npz``, whole or not at all.

        ``.npz`` keeps every field exactly, ``robot`` and ``meta`` included (``meta`` as
        JSON text). ``.csv`` keeps the per-frame fields -- time, base pose, joints,
        joint velocities, iterations, residual and method -- with floats to 10
        significant digits; it does not keep ``robot`` or ``meta``.
        """
        path = Path(path)
        n = len(self)
        methods = list(self.method) if self.method else [""] * n
        if path.suffix.lower() == ".npz":
            return write_npz(
                path,
                t=self.t,
                base_position=self.base_position,
                base_quaternion=self.base_quaternion,
                joints=self.joints,
                joint_velocities=self.joint_velocities,
                joint_names=np.array(self.joint_names),
                iterations=self.iterations,
                residual=self.residual,
                method=np.array(methods, dtype=str),
                robot=np.array(self.robot),
                meta=np.array(json.dumps(self.meta, default=str)),
                joint_roles=np.array(self.joint_roles, dtype=str),
            )
        columns = [
            self.t,
            *self.base_position.T,
            *self.base_quaternion.T,
            *self.joints.T,
            *self.joint_velocities.T,
            np.asarray(self.iterations, dtype=np.int64),
            np.asarray(self.residual, dtype=float),
            np.array(methods, dtype=str),
        ]
        return write_csv(path, self.columns, columns)

    @classmethod
    def load(cls, path: str | Path) -> JointTrajectory:
        """Read a file written by :meth:`save` (see there for what each format keeps)."""
        path = Path(path)
        if path.suffix.lower() == ".npz":
            with np.load(path) as z:
                methods = tuple(str(s) for s in z["method"])
                return cls(
                    t=z["t"],
                    base_position=z["base_position"],
                    base_quaternion=z["base_quaternion"],
                    joints=z["joints"],
                    joint_velocities=z["joint_velocities"],
                    joint_names=tuple(str(s) for s in z["joint_names"]),
                    iterations=z["iterations"],
                    residual=z["residual"],
                    method=methods if any(methods) else (),
                    robot=str(z["robot"]),
                    meta=json.loads(str(z["meta"])),
                    joint_roles=tuple(str(s) for s in z["joint_roles"])
                    if "joint_roles" in z
                    else (),
                )
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
        header, body = (rows[0], rows[1:]) if rows else ([], [])
        col = {name: k for k, name in enumerate(header)}
        missing = [c for c in _CSV_DIAGNOSTICS if c not in col]
        if len(header) < 32 + len(_CSV_DIAGNOSTICS) or missing:
            raise ConfigError(
                str(path),
                "header",
                ",".join(header[:3]) + ",..." if header else "(empty file)",
                "a joint trajectory CSV written by hgait ik: t, 7 base columns, 12 joints, "
                f"12 joint velocities, {', '.join(_CSV_DIAGNOSTICS)}",
            )
        names = tuple(header[8:20])
        numeric = np.array([[float(v) for v in r[:32]] for r in body], dtype=float).reshape(-1, 32)
        methods = tuple(r[col["method"]] for r in body)
        return cls(
            t=numeric[:, 0],
            base_position=numeric[:, 1:4],
            base_quaternion=numeric[:, 4:8],
            joints=numeric[:, 8:20],
            joint_velocities=numeric[:, 20:32],
            joint_names=names,
            iterations=np.array([int(r[col["iterations"]]) for r in body], dtype=np.int64),
            residual=np.array([float(r[col["residual"]]) for r in body], dtype=float),
            method=methods if any(methods) else (),
        )


# ---------------------------------------------------------------------------------------
# analytic legs (fast path)
# ---------------------------------------------------------------------------------------

_EXPECTED_AXES = np.array(
    [[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0]], dtype=float
)


class _LegGeometry:
    """Constants of one analytic leg, base frame at zero joint angles."""

    def __init__(
        self,
        hip: NDArray[np.float64],
        thigh: float,
        shank: float,
        ankle_from_sole: NDArray[np.float64],
        sole_rotation0: NDArray[np.float64],
        signs: NDArray[np.float64],
    ) -> None:
        self.hip = hip
        self.A = thigh
        self.B = shank
        self.ankle_from_sole = ankle_from_sole  # ankle - sole at q = 0, base frame
        self.R_s0 = sole_rotation0  # sole frame in the base frame at q = 0
        self.signs = signs
        # the same as Python floats, for the per-frame arithmetic of AnalyticLegs.prepare
        self.hip_f: tuple[float, ...] = tuple(hip.tolist())
        self.ankle_from_sole_f: tuple[float, ...] = tuple(ankle_from_sole.tolist())
        self.R_s0_f: tuple[float, ...] = tuple(sole_rotation0.ravel().tolist())
        self.signs_f: tuple[float, ...] = tuple(signs.tolist())


def _leg_geometry(
    robot: Robot, d: mujoco.MjData, side: str, sole_site: int, tol: float
) -> _LegGeometry | str:
    """Geometry of one leg at zero joint angles (``d`` holds its kinematics), or why the
    closed form does not fit it."""
    leg = robot.legs[side]
    jid = leg.joint_ids
    anchors = d.xanchor[jid].copy()
    axes = d.xaxis[jid].copy()
    dots = np.einsum("ij,ij->i", axes, _EXPECTED_AXES)
    if not np.allclose(np.abs(dots), 1.0, atol=tol):
        return "joint axes are not along base z, x, y, y, y, x at zero angles"
    hip, knee, ankle = anchors[0], anchors[3], anchors[4]
    if not (
        np.allclose(anchors[1], hip, atol=tol)
        and np.allclose(anchors[2], hip, atol=tol)
        and np.allclose(anchors[5], ankle, atol=tol)
        and np.allclose(knee[:2], hip[:2], atol=tol)
        and np.allclose(ankle[:2], knee[:2], atol=tol)
    ):
        return "hip or ankle axes do not intersect, or the knee is not between them"
    thigh, shank = hip[2] - knee[2], knee[2] - ankle[2]
    if thigh <= 0 or shank <= 0:
        return "the knee is not below the hip and above the ankle at zero angles"
    return _LegGeometry(
        hip=hip.copy(),
        thigh=float(thigh),
        shank=float(shank),
        ankle_from_sole=ankle - d.site_xpos[sole_site],
        sole_rotation0=d.site_xmat[sole_site].reshape(3, 3).copy(),
        signs=np.sign(dots),
    )


class AnalyticLegs:
    """Closed-form 6-DOF leg IK for hip yaw-roll-pitch / knee / ankle pitch-roll legs.

    With the hip axes meeting at the hip point :math:`h`, the ankle axes at the ankle
    point :math:`a`, the knee on the line between them at zero angles, and the axes
    along base z, x, y, y, y, x (product of exponentials):

    .. math::

        R_{sole} = R_{base} R_z(q_1) R_x(q_2) R_y(q_3 + q_4 + q_5) R_x(q_6) R_{s0}

    Let :math:`R_7 = R^*_{sole} R_{s0}^T`, ankle :math:`a = p^*_{sole} + R_7 (a_0 - s_0)` and
    :math:`r = R_7^T (p + R_{base} h - a)`. Then (Kajita's ``IK_leg``)
    :math:`q_4 = \\arccos\\frac{|r|^2 - A^2 - B^2}{2AB}`,
    :math:`q_6 = \\operatorname{atan2}(r_y, r_z)`,
    :math:`q_5 = -\\operatorname{atan2}(r_x, \\operatorname{sign}(r_z)\\sqrt{r_y^2+r_z^2})
    - \\arcsin(\\frac{A}{|r|}\\sin q_4)`, and :math:`q_1, q_2, q_3` from
    :math:`R_{base}^T R_7 R_x(-q_6) R_y(-q_5-q_4) = R_z(q_1)R_x(q_2)R_y(q_3)`.

    Use :meth:`from_robot` (returns ``None`` when the robot's legs do not fit).
    """

    def __init__(self, robot: Robot, legs: tuple[_LegGeometry, _LegGeometry]) -> None:
        self.robot = robot
        self.legs = legs

    @classmethod
    def from_robot(
        cls, robot: Robot, *, samples: int = 50, tol: float = 1e-9
    ) -> AnalyticLegs | None:
        """The closed-form legs of ``robot``, or ``None`` when its legs do not fit them.

        ``None`` is not an error: the caller decides (:class:`WholeBodyIK` then uses the
        Newton solver alone). Why the legs do not fit is logged at INFO level on this
        module's logger; :meth:`build` returns it as text.

        Args:
            robot: the loaded robot.
            samples: random joint configurations on which the closed form must give back
                the joints that forward kinematics started from.
            tol: tolerance in [m] on the leg geometry (axes, intersecting anchors).
        """
        fast, reason = cls.build(robot, samples=samples, tol=tol)
        if fast is None:
            _log.info("%s: no analytic fast path: %s", robot.name, reason)
        return fast

    @classmethod
    def build(
        cls, robot: Robot, *, samples: int = 50, tol: float = 1e-9
    ) -> tuple[AnalyticLegs | None, str]:
        """Like :meth:`from_robot`, with the reason: ``(legs, "")`` or ``(None, why)``.

        Each leg must have its six axes along base z, x, y, y, y, x at zero angles (either
        sign: a mirrored axis is a sign, per joint and per leg), the hip axes meeting at
        one point, the ankle axes at another, and the knee straight between them; then
        the closed form is checked on ``samples`` random configurations (knees bent the
        way each leg's own knee axis bends).
        """
        m = robot.model
        d = mujoco.MjData(m)
        q0 = robot.nominal_qpos.copy()
        a = robot.base_qpos_adr
        q0[a : a + 3] = 0.0
        q0[a + 3 : a + 7] = (1, 0, 0, 0)
        q0[robot.qpos_adr] = 0.0
        d.qpos[:] = q0
        mujoco.mj_kinematics(m, d)
        geoms = []
        for i, side in enumerate(("left", "right")):
            geom = _leg_geometry(robot, d, side, robot.sole_site_ids[i], tol)
            if isinstance(geom, str):
                return None, f"{side} leg: {geom}"
            geoms.append(geom)
        fast = cls(robot, (geoms[0], geoms[1]))
        bad = fast._first_mismatch(q0, d, samples)
        if bad:
            return None, bad
        return fast, ""

    def _first_mismatch(self, q0: NDArray[np.float64], d: mujoco.MjData, samples: int) -> str:
        """FK of random configurations -> closed form -> the same joints? ``""`` if so."""
        robot, m = self.robot, self.robot.model
        a = robot.base_qpos_adr
        rng = np.random.default_rng(0)
        lo = np.where(np.isfinite(robot.joint_range[:, 0]), robot.joint_range[:, 0], -1.0)
        hi = np.where(np.isfinite(robot.joint_range[:, 1]), robot.joint_range[:, 1], 1.0)
        knees = [3, 9]
        knee_signs = [self.legs[0].signs[3], self.legs[1].signs[3]]
        for _ in range(samples):
            qj = rng.uniform(lo, hi)
            # a bent knee, the way each leg's knee axis bends: the closed form picks q4 >= 0
            qj[knees] = np.clip(np.abs(qj[knees]), 0.2, None) * np.sign(knee_signs)
            qj = np.clip(qj, lo, hi)
            q = q0.copy()
            q[robot.qpos_adr] = qj
            q[a + 3 : a + 7] = rng.normal(size=4)
            q[a + 3 : a + 7] /= np.linalg.norm(q[a + 3 : a + 7])
            q[a : a + 3] = rng.normal(size=3)
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            base_rotation = d.xmat[robot.base_body_id].reshape(3, 3)
            base_position = d.xpos[robot.base_body_id]
            for i, side in enumerate(("left", "right")):
                sid = robot.sole_site_ids[i]
                sol = self.leg(
                    i,
                    base_position,
                    base_rotation,
                    d.site_xpos[sid],
                    d.site_xmat[sid].reshape(3, 3),
                )
                if sol is None or not np.allclose(sol, qj[6 * i : 6 * i + 6], atol=1e-6):
                    return (
                        f"{side} leg: the closed form does not give back the joints "
                        f"{np.round(qj[6 * i : 6 * i + 6], 4).tolist()} rad"
                    )
        return ""

    def leg(
        self,
        i: int,
        base_position: NDArray[np.float64],
        base_rotation: NDArray[np.float64],
        sole_position: NDArray[np.float64],
        sole_rotation: NDArray[np.float64],
    ) -> list[float] | None:
        """Joint angles of leg ``i`` (0 left, 1 right) in [rad], or ``None`` if out of reach."""
        pre = self.prepare(i, base_rotation, sole_position, sole_rotation)
        return self.leg_prepared(pre, base_position[0], base_position[1], base_position[2])

    def prepare(
        self,
        i: int,
        base_rotation: NDArray[np.float64],
        sole_position: NDArray[np.float64],
        sole_rotation: NDArray[np.float64],
    ) -> LegPrep:
        """Per-frame constants of leg ``i`` (everything but the base position).

        In Python floats (3x3 products of NumPy arrays cost a microsecond or two each; this
        runs twice per IK frame and on every tick of the stabiliser's exact sole moves):
        :math:`R_7 = R^*_{sole} R_{s0}^T`, the ankle :math:`a = p^*_{sole} + R_7 (a_0 - s_0)`,
        :math:`c_0 = R_7^T (R_{base} h - a)` and :math:`R_{base}^T R_7`.
        """
        g = self.legs[i]
        b0, b1, b2, b3, b4, b5, b6, b7, b8 = base_rotation.ravel().tolist()
        # R7 = S Z^T, row-major r0..r8
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = _times_transpose(
            sole_rotation.ravel().tolist(), g.R_s0_f
        )
        px, py, pz = sole_position.tolist()
        ax, ay, az = g.ankle_from_sole_f
        hx, hy, hz = g.hip_f
        # v = R_base h - ankle, ankle = p + R7 (a0 - s0)
        vx = b0 * hx + b1 * hy + b2 * hz - (px + r0 * ax + r1 * ay + r2 * az)
        vy = b3 * hx + b4 * hy + b5 * hz - (py + r3 * ax + r4 * ay + r5 * az)
        vz = b6 * hx + b7 * hy + b8 * hz - (pz + r6 * ax + r7 * ay + r8 * az)
        return (
            (r0, r3, r6, r1, r4, r7, r2, r5, r8),  # R7^T
            (
                r0 * vx + r3 * vy + r6 * vz,
                r1 * vx + r4 * vy + r7 * vz,
                r2 * vx + r5 * vy + r8 * vz,
            ),
            (  # R_base^T R7
                b0 * r0 + b3 * r3 + b6 * r6,
                b0 * r1 + b3 * r4 + b6 * r7,
                b0 * r2 + b3 * r5 + b6 * r8,
                b1 * r0 + b4 * r3 + b7 * r6,
                b1 * r1 + b4 * r4 + b7 * r7,
                b1 * r2 + b4 * r5 + b7 * r8,
                b2 * r0 + b5 * r3 + b8 * r6,
                b2 * r1 + b5 * r4 + b8 * r7,
                b2 * r2 + b5 * r5 + b8 * r8,
            ),
            g.A,
            g.B,
            g.signs_f,
        )

    @staticmethod
    def leg_prepared(pre: LegPrep, px: float, py: float, pz: float) -> list[float] | None:
        """Closed-form leg IK given :meth:`prepare` output and the base position in [m]."""
        T, c0, R_base7, A, B, s = pre
        T0, T1, T2, T3, T4, T5, T6, T7, T8 = T
        rx = T0 * px + T1 * py + T2 * pz + c0[0]
        ry = T3 * px + T4 * py + T5 * pz + c0[1]
        rz = T6 * px + T7 * py + T8 * pz + c0[2]
        C2 = rx * rx + ry * ry + rz * rz
        C = math.sqrt(C2)
        c4 = (C2 - A * A - B * B) / (2.0 * A * B)
        if not -1.0 < c4 < 1.0:
            return None
        q4 = math.acos(c4)
        q5a = math.asin((A / C) * math.sin(q4))
        q6 = math.atan2(ry, rz)
        if q6 > math.pi / 2:
            q6 -= math.pi
        elif q6 < -math.pi / 2:
            q6 += math.pi
        q5 = -math.atan2(rx, math.copysign(math.sqrt(ry * ry + rz * rz), rz)) - q5a
        a, b = -q6, -q5 - q4
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        # N = Rx(a) Ry(b); R = R_base7 N; needed: R01, R11, R21, R20, R22
        _m0, m1, m2, _m3, m4, m5, m6, m7, m8 = R_base7
        n00, n02 = cb, sb
        n10, n12 = sa * sb, -sa * cb
        n20, n22 = -ca * sb, ca * cb
        R01 = m1 * ca + m2 * sa
        R11 = m4 * ca + m5 * sa
        R21 = m7 * ca + m8 * sa
        R20 = m6 * n00 + m7 * n10 + m8 * n20
        R22 = m6 * n02 + m7 * n12 + m8 * n22
        q1 = math.atan2(-R01, R11)
        q2 = math.atan2(R21, -R01 * math.sin(q1) + R11 * math.cos(q1))
        q3 = math.atan2(-R20, R22)
        s0, s1, s2, s3, s4, s5 = s
        return [s0 * q1, s1 * q2, s2 * q3, s3 * q4, s4 * q5, s5 * q6]


def _broyden_update(
    Jinv: tuple[float, ...],
    p: tuple[float, float, float],
    f: tuple[float, float, float],
    old: tuple[float, float, float, float, float, float],
) -> tuple[float, ...]:
    """Broyden's ("good") update of the inverse Jacobian ``Jinv`` (3x3, row-major) from the
    step :math:`s = p - p_{old}` and the change :math:`y = f - f_{old}` of the residual:
    :math:`J^{-1} + (s - J^{-1} y)(s^T J^{-1}) / (s^T J^{-1} y)` (left as it was when the
    denominator vanishes)."""
    j0, j1, j2, j3, j4, j5, j6, j7, j8 = Jinv
    s0, s1, s2 = p[0] - old[0], p[1] - old[1], p[2] - old[2]
    y0, y1, y2 = f[0] - old[3], f[1] - old[4], f[2] - old[5]
    u0 = j0 * y0 + j1 * y1 + j2 * y2  # J^-1 y
    u1 = j3 * y0 + j4 * y1 + j5 * y2
    u2 = j6 * y0 + j7 * y1 + j8 * y2
    den = s0 * u0 + s1 * u1 + s2 * u2
    if not abs(den) > 1e-300:
        return Jinv
    w0 = s0 * j0 + s1 * j3 + s2 * j6  # s^T J^-1
    w1 = s0 * j1 + s1 * j4 + s2 * j7
    w2 = s0 * j2 + s1 * j5 + s2 * j8
    a0, a1, a2 = (s0 - u0) / den, (s1 - u1) / den, (s2 - u2) / den
    return (
        j0 + a0 * w0, j1 + a0 * w1, j2 + a0 * w2,
        j3 + a1 * w0, j4 + a1 * w1, j5 + a1 * w2,
        j6 + a2 * w0, j7 + a2 * w1, j8 + a2 * w2,
    )  # fmt: skip


def _as_slice(index: NDArray[np.intp]) -> slice | NDArray[np.intp]:
    """``index`` as the slice it is when its entries are consecutive, else itself."""
    i = np.asarray(index)
    if i.size and np.array_equal(i, np.arange(i[0], i[0] + i.size)):
        return slice(int(i[0]), int(i[0]) + i.size)
    return i


# ---------------------------------------------------------------------------------------
# the solver
# ---------------------------------------------------------------------------------------


class WholeBodyIK:
    """Whole-body IK of one robot (docs/method.md §6): build once, then solve frames.

    Args:
        robot: the loaded robot.
        tol: convergence threshold on the max-norm of the task error ([m] and [rad]).
        max_iterations: Newton iterations allowed per frame.
        max_step: largest change of any unknown in one Newton step ([m] or [rad]).
        method: ``"auto"`` (the closed-form fast path when the robot's legs allow it,
            Newton otherwise and as fallback), ``"newton"`` or ``"analytic"``.
        limit_tolerance: slack on joint limits in [rad].

    The solver keeps the last solution as the warm start of the next frame; :meth:`reset`
    returns it to the robot's nominal bent-knee stance.

    Attributes:
        analytic: the closed-form legs (:class:`AnalyticLegs`), or ``None`` when the
            robot's legs do not fit them or ``method="newton"``.
        analytic_unfit: why :attr:`analytic` is ``None`` (``""`` when it is not).
        qpos: the last solution (full MuJoCo ``qpos``).
    """

    def __init__(
        self,
        robot: Robot,
        *,
        tol: float = 1e-10,
        max_iterations: int = 30,
        max_step: float = 0.25,
        method: Method = "auto",
        limit_tolerance: float = 1e-9,
    ) -> None:
        if method not in ("auto", "newton", "analytic"):
            raise ConfigError("<library call>", "method", method, "'auto', 'newton' or 'analytic'")
        self.robot = robot
        self.model = robot.model
        self.data = mujoco.MjData(robot.model)
        self.tol = float(tol)
        self.max_iterations = int(max_iterations)
        self.max_step = float(max_step)
        self.limit_tolerance = float(limit_tolerance)
        m = robot.model
        b = robot.base_dof_adr
        self.columns = np.concatenate([np.arange(b, b + 6), robot.dof_adr]).astype(np.int64)
        self.analytic: AnalyticLegs | None = None
        # why the fast path is not there ("" when it is)
        self.analytic_unfit = "not tried (method='newton')"
        if method != "newton":
            self.analytic, self.analytic_unfit = AnalyticLegs.build(robot)
        if method == "analytic" and self.analytic is None:
            raise ConfigError(
                str(robot.path),
                "legs",
                "analytic",
                "the analytic fast path needs intersecting hip and ankle axes on a straight "
                f"leg (yaw, roll, pitch, knee, pitch, roll) ({self.analytic_unfit}); "
                "use method='newton'",
            )
        self.method = method
        # preallocated buffers
        nv = m.nv
        self._jp = np.zeros((3, nv))
        self._jr = np.zeros((3, nv))
        self._J = np.zeros((18, 18))
        self._e = np.zeros(18)
        self._dq = np.zeros(nv)
        self._mass = m.body_mass.copy()
        self._total_mass = float(self._mass.sum())
        self._sl, self._sr = robot.sole_site_ids
        self._base = robot.base_body_id
        self._qa = robot.base_qpos_adr
        self._quat = np.empty(4)
        # the leg joints' qpos: a slice when they are consecutive (a cheaper assignment)
        self._leg_qpos = _as_slice(robot.qpos_adr)
        self._lo = robot.joint_range[:, 0] - self.limit_tolerance
        self._hi = robot.joint_range[:, 1] + self.limit_tolerance
        self.qpos = robot.nominal_qpos.copy()
        # set by each residual: every rotation error of it below 90 degrees
        self._trace_ok: bool
        # the warm start's history, emptied by reset()
        self._last_com: NDArray[np.float64] | None
        self._offsets: list[NDArray[np.float64]]  # base position - CoM target
        self._joints: list[NDArray[np.float64]]  # leg joints (Newton's extrapolation)
        # Broyden's inverse Jacobian of the fast path, 3x3 row-major
        self._Jinv: tuple[float, ...] | None
        self.reset()

    # -- state -------------------------------------------------------------------------

    def reset(self, qpos: NDArray[np.float64] | None = None) -> None:
        """Warm start from ``qpos`` (default: the nominal bent-knee stance)."""
        self.qpos[:] = self.robot.nominal_qpos if qpos is None else qpos
        self._last_com = None
        self._offsets = []
        self._joints = []
        self._Jinv = None

    # -- residual and Jacobian (public for tests) ----------------------------------------

    def residual(self, qpos: NDArray[np.float64], targets: FrameTargets) -> NDArray[np.float64]:
        """Task error :math:`e(q)` (18,) at ``qpos`` (see module docstring)."""
        self.data.qpos[:] = qpos
        self._evaluate(targets)
        return self._e.copy()

    def jacobian(self, qpos: NDArray[np.float64]) -> NDArray[np.float64]:
        """Task Jacobian :math:`J(q)` (18, 18): rows as :meth:`residual`, columns the base
        velocity (linear world, angular base frame) then the 12 leg joints."""
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        self._fill_jacobian()
        return self._J.copy()

    def _evaluate(self, tg: FrameTargets) -> float:
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        sl, sr = self._sl, self._sr
        xpos, xmat = d.site_xpos, d.site_xmat
        # in Python floats (NumPy's calls on 3-vectors and 3x3 matrices cost more than the
        # math): the position errors and vex(R* R^T) of each rotation
        lx, ly, lz, l_tr = _rotation_error(tg.left_rotation, xmat[sl])
        rx, ry, rz, r_tr = _rotation_error(tg.right_rotation, xmat[sr])
        bx, by, bz, b_tr = _rotation_error(tg.body_rotation, d.xmat[self._base])
        e = [
            *map(float.__sub__, tg.left_position.tolist(), xpos[sl].tolist()),
            lx, ly, lz,
            *map(float.__sub__, tg.right_position.tolist(), xpos[sr].tolist()),
            rx, ry, rz,
            *map(float.__sub__, tg.com.tolist(), d.subtree_com[0].tolist()),
            bx, by, bz,
        ]  # fmt: skip
        self._e[:] = e
        self._trace_ok = l_tr > 1.0 and r_tr > 1.0 and b_tr > 1.0
        return _max_abs(e)

    def _fill_jacobian(self) -> None:
        m, d, J, jp, jr, cols = self.model, self.data, self._J, self._jp, self._jr, self.columns
        mujoco.mj_jacSite(m, d, jp, jr, self._sl)
        J[0:3] = jp[:, cols]
        J[3:6] = jr[:, cols]
        mujoco.mj_jacSite(m, d, jp, jr, self._sr)
        J[6:9] = jp[:, cols]
        J[9:12] = jr[:, cols]
        mujoco.mj_jacSubtreeCom(m, d, jp, 0)
        J[12:15] = jp[:, cols]
        mujoco.mj_jacBody(m, d, jp, jr, self._base)
        J[15:18] = jr[:, cols]

    # -- one frame -----------------------------------------------------------------------

    def solve_frame(
        self, t: float, targets: FrameTargets, *, method: Method | None = None
    ) -> FrameSolution:
        """Solve one frame, warm-started from the previous one; the solution is in
        :attr:`qpos` (full MuJoCo ``qpos``).

        Raises:
            UnreachablePoseError: no convergence, or a joint out of its range.
        """
        method = self.method if method is None else method
        if method != "newton" and self.analytic is not None:
            fast = self._solve_analytic(self.analytic, targets)
            if isinstance(fast, FrameSolution):
                self._check_limits(t, targets, fast.residual)
                self._remember(targets)
                return fast
            if method == "analytic":
                raise UnreachablePoseError(
                    t, targets.describe(), fast[1], f"analytic legs: {fast[0]}"
                )
        sol = self._solve_newton(t, targets)
        self._check_limits(t, targets, sol.residual)
        self._remember(targets)
        return sol

    def _remember(self, tg: FrameTargets) -> None:
        a = self._qa
        off = self.qpos[a : a + 3] - tg.com
        self._offsets.append(off)
        if len(self._offsets) > 2:
            del self._offsets[0]
        self._joints.append(self.qpos[self._leg_qpos].copy())
        if len(self._joints) > 2:
            del self._joints[0]
        self._last_com = tg.com

    def _predict_base(self, tg: FrameTargets) -> NDArray[np.float64]:
        a = self._qa
        if not self._offsets:
            kin = self.robot.forward(self.qpos, self.data)
            return self.qpos[a : a + 3] + (tg.com - kin.com)
        if len(self._offsets) == 1:
            return tg.com + self._offsets[-1]
        return tg.com + 2.0 * self._offsets[-1] - self._offsets[-2]

    def _solve_newton(self, t: float, tg: FrameTargets) -> FrameSolution:
        m, d = self.model, self.data
        a = self._qa
        q = self.qpos
        if self._last_com is not None:
            q[a : a + 3] += tg.com - self._last_com
        if len(self._joints) == 2:  # linear extrapolation of the leg joints
            q[self.robot.qpos_adr] += self._joints[1] - self._joints[0]
        # the free joint carries the base-body pose: start on the orientation target
        mujoco.mju_mat2Quat(q[a + 3 : a + 7], tg.body_rotation.reshape(-1))
        d.qpos[:] = q
        dq, cols = self._dq, self.columns
        res = float("inf")
        for it in range(self.max_iterations + 1):
            res = self._evaluate(tg)
            if res < self.tol and self._trace_ok:
                q[:] = d.qpos
                return FrameSolution(it, res, "newton")
            if it == self.max_iterations:
                break
            self._fill_jacobian()
            try:
                step = np.linalg.solve(self._J, self._e)
            except np.linalg.LinAlgError:
                break
            big = float(np.max(np.abs(step)))
            if big > self.max_step:
                step *= self.max_step / big
            dq[cols] = step
            mujoco.mj_integratePos(m, d.qpos, dq, 1.0)
        self.reset()  # do not warm-start the next frame from garbage
        raise UnreachablePoseError(
            t,
            tg.describe(),
            res,
            f"Newton IK did not converge in {self.max_iterations} iterations (tol {self.tol:g})",
        )

    def _solve_analytic(
        self, fast: AnalyticLegs, tg: FrameTargets
    ) -> FrameSolution | tuple[str, float]:
        """The fast path (module docstring): the frame's solution, or why it has none and
        the CoM error [m] left (``nan`` before the first iterate)."""
        m, d = self.model, self.data
        Rb = tg.body_rotation
        pre_l = fast.prepare(0, Rb, tg.left_position, tg.left_rotation)
        pre_r = fast.prepare(1, Rb, tg.right_position, tg.right_rotation)
        a = self._qa
        quat = self._quat
        mujoco.mju_mat2Quat(quat, Rb.reshape(-1))
        # may run forward kinematics on self.data
        p0, p1, p2 = self._predict_base(tg).tolist()
        q = d.qpos
        q[:] = self.qpos
        q[a + 3 : a + 7] = quat
        adr = self._leg_qpos
        mass, total_mass = self._mass, self._total_mass
        t0, t1, t2 = tg.com.tolist()
        leg = fast.leg_prepared
        # the iteration in Python floats: NumPy's calls on 3-vectors cost more than the math
        Jinv = self._Jinv
        old: tuple[float, float, float, float, float, float] | None = None
        res = math.nan
        for it in range(self.max_iterations + 1):
            ql = leg(pre_l, p0, p1, p2)
            qr = leg(pre_r, p0, p1, p2)
            if ql is None or qr is None:
                return f"{'left' if ql is None else 'right'} sole out of the leg's reach", res
            q[a : a + 3] = (p0, p1, p2)
            q[adr] = ql + qr
            mujoco.mj_kinematics(m, d)
            c0, c1, c2 = (mass @ d.xipos).tolist()
            f0, f1, f2 = c0 / total_mass - t0, c1 / total_mass - t1, c2 / total_mass - t2
            res = _max_abs((f0, f1, f2))
            if res < self.tol:
                # safety net: the closed form must have put both soles on target
                xs = d.site_xpos
                err = _max_abs(
                    [
                        *map(float.__sub__, xs[self._sl].tolist(), tg.left_position.tolist()),
                        *map(float.__sub__, xs[self._sr].tolist(), tg.right_position.tolist()),
                    ]
                )
                if not err < 1e-9:
                    return f"the closed form missed a sole target by {err:.3g} m", res
                self.qpos[:] = q
                self._Jinv = Jinv
                return FrameSolution(it, res, "analytic")
            if it == self.max_iterations:
                break
            if Jinv is None:
                inverse = self._fast_jacobian_inverse(fast, pre_l, pre_r, np.array((p0, p1, p2)))
                if inverse is None:
                    return "no CoM Jacobian about the predicted base", res
                Jinv = tuple(inverse.ravel().tolist())
            elif old is not None:
                Jinv = _broyden_update(Jinv, (p0, p1, p2), (f0, f1, f2), old)
            old = (p0, p1, p2, f0, f1, f2)
            j0, j1, j2, j3, j4, j5, j6, j7, j8 = Jinv
            p0 -= j0 * f0 + j1 * f1 + j2 * f2
            p1 -= j3 * f0 + j4 * f1 + j5 * f2
            p2 -= j6 * f0 + j7 * f1 + j8 * f2
        return (
            f"the CoM did not converge in {self.max_iterations} iterations (tol {self.tol:g})",
            res,
        )

    def _fast_jacobian_inverse(
        self,
        fast: AnalyticLegs,
        pre_l: LegPrep,
        pre_r: LegPrep,
        p: NDArray[np.float64],
    ) -> NDArray[np.float64] | None:
        """Inverse of dc/dp by central differences (start of a walk only)."""
        m, d = self.model, self.data
        a, adr = self._qa, self.robot.qpos_adr
        h = 1e-6
        J = np.empty((3, 3))
        for k in range(3):
            cs = []
            for sgn in (1.0, -1.0):
                pk = p.copy()
                pk[k] += sgn * h
                ql = fast.leg_prepared(pre_l, *pk)
                qr = fast.leg_prepared(pre_r, *pk)
                if ql is None or qr is None:
                    return None
                d.qpos[a : a + 3] = pk
                d.qpos[adr] = ql + qr
                mujoco.mj_kinematics(m, d)
                cs.append(self._mass @ d.xipos / self._total_mass)
            J[:, k] = (cs[0] - cs[1]) / (2 * h)
        try:
            return np.asarray(np.linalg.inv(J), dtype=np.float64)
        except np.linalg.LinAlgError:
            return None

    def _check_limits(self, t: float, tg: FrameTargets, residual: float) -> None:
        qj = self.qpos[self._leg_qpos]  # a view when the legs' qpos are consecutive
        if (qj < self._lo).any() or (qj > self._hi).any():
            k = int(np.argmax((qj < self._lo) | (qj > self._hi)))
            value = float(qj[k])  # before reset() overwrites the solution
            lo, hi = self.robot.joint_range[k]
            name = self.robot.joint_names[k]
            self.reset()
            raise UnreachablePoseError(
                t,
                tg.describe(),
                residual,
                f"joint {name} = {value:.4f} rad is outside its range [{lo:.4f}, {hi:.4f}] rad",
            )

    # -- a batch of frames ---------------------------------------------------------------

    def targets_of(self, frames: Frames, k_h: float) -> list[FrameTargets]:
        """Per-frame IK targets of ``frames`` (sole poses, CoM, R_b of docs/method.md §5)."""
        lf, rf = frames.left_foot, frames.right_foot
        Rl = rotation_rpy_batch(lf[:, 3], lf[:, 4], lf[:, 5])
        Rr = rotation_rpy_batch(rf[:, 3], rf[:, 4], rf[:, 5])
        Rb = body_rotation(frames, k_h)
        com = frames.com
        return [
            FrameTargets(
                left_position=np.ascontiguousarray(lf[i, 0:3]),
                left_rotation=Rl[i],
                right_position=np.ascontiguousarray(rf[i, 0:3]),
                right_rotation=Rr[i],
                com=com[i],
                body_rotation=Rb[i],
            )
            for i in range(len(frames))
        ]

    def solve_frames(
        self, frames: Frames, k_h: float, *, method: Method | None = None, reset: bool = True
    ) -> JointTrajectory:
        """Joint trajectory of a whole batch of frames, each warm-started from the previous.

        Args:
            frames: pose frames (docs/method.md §2, 3).
            k_h: under-rotation coefficient of docs/method.md §5, ``0 <= k_h <= 1``.
            method: override of the solver's method for this call.
            reset: start from the nominal stance (default) rather than the last solution.

        Raises:
            UnreachablePoseError: the first frame that cannot be reached.
        """
        if reset:
            self.reset()
        targets = self.targets_of(frames, k_h)
        n = len(frames)
        a = self._qa
        base_p = np.empty((n, 3))
        base_q = np.empty((n, 4))
        joints: NDArray[np.float64] = np.empty((n, 12))
        iters = np.empty(n, dtype=np.int64)
        resid = np.empty(n)
        methods = []
        adr = self.robot.qpos_adr
        t0 = _time.perf_counter()
        for i, tg in enumerate(targets):
            sol = self.solve_frame(float(frames.t[i]), tg, method=method)
            base_p[i] = self.qpos[a : a + 3]
            base_q[i] = self.qpos[a + 3 : a + 7]
            joints[i] = self.qpos[adr]
            iters[i] = sol.iterations
            resid[i] = sol.residual
            methods.append(sol.method)
        elapsed = _time.perf_counter() - t0
        vel: NDArray[np.float64]
        if n >= 2:
            vel = np.gradient(joints, frames.t, axis=0, edge_order=2 if n >= 3 else 1)
        else:
            vel = np.zeros_like(joints)
        return JointTrajectory(
            t=np.asarray(frames.t, dtype=float).copy(),
            base_position=base_p,
            base_quaternion=base_q,
            joints=joints,
            joint_velocities=vel,
            joint_names=self.robot.joint_names,
            iterations=iters,
            residual=resid,
            method=tuple(methods),
            robot=self.robot.name,
            meta={"k_h": float(k_h), "solve_seconds": elapsed},
            joint_roles=self.robot.joint_roles,
        )


def solve_ik(robot: Robot, frames: Frames, k_h: float, **options: Any) -> JointTrajectory:
    """One-call IK of a batch of frames: ``WholeBodyIK(robot, **options).solve_frames(...)``."""
    return WholeBodyIK(robot, **options).solve_frames(frames, k_h)


__all__ = [
    "AnalyticLegs",
    "FrameSolution",
    "FrameTargets",
    "JointTrajectory",
    "WholeBodyIK",
    "rotation_angle",
    "solve_ik",
]
