"""Figures a person reads: the walk as in the paper's Fig. 9, element timing as in its Fig. 7.

All figures are written whole or not at all; the format follows the file suffix
(``.png`` or ``.svg``). Matplotlib runs on the Agg backend (no display needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from harmonic_gait.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from harmonic_gait.gait.frames import Frames
    from harmonic_gait.gait.walk import Walk
    from harmonic_gait.robot.ik import JointTrajectory

LEFT_COLOR = "tab:blue"
RIGHT_COLOR = "tab:red"
COM_COLOR = "black"


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save ``fig`` atomically to ``path`` (format from the suffix) and close it."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def mark_modules(ax: Axes, boundaries: Sequence[float]) -> None:
    """Dotted vertical lines at the module boundaries [s]."""
    for b in boundaries:
        ax.axvline(b, color="0.7", lw=0.6, ls=":", zorder=0)


def plot_walk(walk: Walk, path: str | Path, frames: Frames | None = None) -> Path:
    """The walk against time, one panel per group, as the paper's Fig. 9.

    Panels: forward positions (CoM x, left and right foot x); lateral positions (CoM y,
    feet y); foot heights (z); body extra angles (roll, pitch, yaw). Module boundaries
    are marked.
    """
    frames = walk.frames() if frames is None else frames
    bounds = [m.t_start for m in walk.modules[1:]]
    lf, rf = frames.left_foot, frames.right_foot
    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    title = f"Walk '{walk.gait.gait.name}': {len(walk.steady)} steady steps"
    fig.suptitle(title + " (cf. paper Fig. 9)")
    ax = axes[0]
    ax.plot(frames.t, frames["com_x"], color=COM_COLOR, label="com_x")
    ax.plot(frames.t, lf[:, 0], color=LEFT_COLOR, label="left foot x")
    ax.plot(frames.t, rf[:, 0], color=RIGHT_COLOR, label="right foot x")
    ax.set_ylabel("x [m]")
    ax = axes[1]
    ax.plot(frames.t, frames["com_y"], color=COM_COLOR, label="com_y")
    ax.plot(frames.t, lf[:, 1], color=LEFT_COLOR, label="left foot y")
    ax.plot(frames.t, rf[:, 1], color=RIGHT_COLOR, label="right foot y")
    ax.set_ylabel("y [m]")
    ax = axes[2]
    ax.plot(frames.t, lf[:, 2], color=LEFT_COLOR, label="left foot z")
    ax.plot(frames.t, rf[:, 2], color=RIGHT_COLOR, label="right foot z")
    ax.set_ylabel("z [m]")
    ax = axes[3]
    for name, style in (("body_roll", "-"), ("body_pitch", "--"), ("body_yaw", ":")):
        ax.plot(frames.t, frames[name], ls=style, color="tab:green", label=name)
    ax.set_ylabel("angle [rad]")
    ax.set_xlabel("t [s]")
    for ax in axes:
        mark_modules(ax, bounds)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8, ncols=3)
    return save_figure(fig, path)


def plot_timing(walk: Walk, path: str | Path, module: int | None = None) -> Path:
    """Element timing chart of one module, as the paper's Fig. 7.

    One bar per element on a time axis (module time), labelled with ``t_b``, ``T`` and
    ``H``. Default module: the first steady one (else the start module).
    """
    if module is None:
        m = walk.steady[0] if walk.steady else walk.modules[0]
    else:
        m = walk.modules[module]
    elements = list(m.elements)
    fig, ax = plt.subplots(figsize=(11, 0.5 * len(elements) + 1.6))
    cmap = plt.get_cmap("tab20")
    for row, e in enumerate(elements):
        ax.barh(row, e.T, left=e.t_b, color=cmap(e.index % 20), edgecolor="black", height=0.6)
        unit = "rad" if e.component.split("_")[-1] in ("roll", "pitch", "yaw") else "m"
        ax.text(
            e.t_b + e.T + 0.03 * m.duration / 5,
            row,
            f"t_b={e.t_b:.3g} s, T={e.T:.3g} s, H={e.H:+.4g} {unit}",
            va="center",
            fontsize=8,
        )
    ax.set_yticks(range(len(elements)), [f"{e.name} ({e.component})" for e in elements])
    ax.invert_yaxis()
    ax.set_xlim(0, m.duration * 1.45)
    ax.axvline(m.duration, color="0.4", ls="--", lw=0.8)
    ax.set_xlabel("time in module [s]")
    side = "left" if m.swing_side > 0 else "right"
    ax.set_title(f"Module {m.index} ({m.kind}, {side} foot swings): elements (cf. paper Fig. 7)")
    ax.grid(axis="x", alpha=0.3)
    return save_figure(fig, path)


def plot_footprints(walk: Walk, path: str | Path, frames: Frames | None = None) -> Path:
    """The walk seen from above: footprints, CoM path and swing-foot paths."""
    from matplotlib.patches import Rectangle

    frames = walk.frames() if frames is None else frames
    p = walk.gait.gait
    fig, ax = plt.subplots(figsize=(11, 4))
    for side, x, y, yaw in walk.footholds():
        color = LEFT_COLOR if side > 0 else RIGHT_COLOR
        c, s = np.cos(yaw), np.sin(yaw)
        corner = np.array([x, y]) - np.array(
            [
                c * p.foot_length / 2 - s * p.foot_width / 2,
                s * p.foot_length / 2 + c * p.foot_width / 2,
            ]
        )
        ax.add_patch(
            Rectangle(
                corner, p.foot_length, p.foot_width, angle=np.degrees(yaw), fill=False, ec=color
            )
        )
    ax.plot(frames["com_x"], frames["com_y"], color=COM_COLOR, label="CoM")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left")
    ax.set_title("Footprints and CoM path (top view)")
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_joints(traj: JointTrajectory, path: str | Path, walk: Walk | None = None) -> Path:
    """Joint angles against time: one panel per joint kind, both legs in each.

    Args:
        traj: the joint trajectory from IK (SPEC section 6).
        path: output file (``.png`` or ``.svg``).
        walk: if given, its module boundaries are marked.
    """
    kinds = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
    fig, axes = plt.subplots(len(kinds), 1, figsize=(11, 12), sharex=True)
    fig.suptitle(f"Joint angles from whole-body IK ({traj.robot or 'robot'})")
    bounds = [m.t_start for m in walk.modules[1:]] if walk is not None else []
    for k, (ax, kind) in enumerate(zip(axes, kinds, strict=True)):
        ax.plot(traj.t, traj.joints[:, k], color=LEFT_COLOR, label=f"left ({traj.joint_names[k]})")
        ax.plot(
            traj.t,
            traj.joints[:, 6 + k],
            color=RIGHT_COLOR,
            label=f"right ({traj.joint_names[6 + k]})",
        )
        ax.set_ylabel(f"{kind} [rad]")
        mark_modules(ax, bounds)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8, ncols=2)
    axes[-1].set_xlabel("t [s]")
    return save_figure(fig, path)
