"""Figures and video of a simulated walk (SPEC sections 7, 8).

* :func:`plot_foot_loads`: foot forces and moments against time, planned single-support
  phases shaded by support foot.
* :func:`plot_zmp_paths`: ZMP and CoP paths over the footprints, seen from above.
* :func:`plot_fig9_comparison`: the paper's Fig. 9 (the planned walk) beside the
  simulated one.
* :func:`render_video`: MP4 of the simulated walk (offscreen MuJoCo rendering; needs
  the ``video`` extra, imageio + imageio-ffmpeg, and a GL backend: ``MUJOCO_GL=egl``
  headless).

Every file is written whole or not at all.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from harmonic_gait.exceptions import HarmonicGaitError
from harmonic_gait.gait.pose import SIDES
from harmonic_gait.gait.walk import Walk
from harmonic_gait.viz.plotting import (
    COM_COLOR,
    LEFT_COLOR,
    RIGHT_COLOR,
    mark_modules,
    plt,
    save_figure,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from matplotlib.axes import Axes
    from numpy.typing import NDArray

    from harmonic_gait.robot.robotfile import Robot
    from harmonic_gait.sim.simulation import SimulationResult

_FOOT_COLORS = (LEFT_COLOR, RIGHT_COLOR)


def _module_bounds(result: SimulationResult) -> list[float]:
    if result.walk is None:
        return []
    return [m.t_start for m in result.walk.modules[1:] if m.t_start <= result.simulated_time]


def shade_single_support(ax: Axes, result: SimulationResult) -> None:
    """Shade the planned single-support phases, coloured by the support foot."""
    s = result.series
    if not len(s):
        return
    ss = s.single_support.astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ss, [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        support = 1 if s.swing_side[a] > 0 else 0
        ax.axvspan(s.t[a], s.t[b - 1], color=_FOOT_COLORS[support], alpha=0.08, lw=0)


def plot_foot_loads(result: SimulationResult, path: str | Path) -> Path:
    """Vertical force, M_x, M_y and horizontal moment of each foot against time."""
    s = result.series
    fig, axes = plt.subplots(4, 1, figsize=(12, 10), sharex=True)
    title = f"{result.robot}: foot loads, gait '{result.gait}'"
    if result.fall:
        title += f" (fell at {result.fall.time:.2f} s: {result.fall.cause})"
    fig.suptitle(title + "; shading = planned single support (colour of the support foot)")
    hm = s.horizontal_moment
    panels = (
        (s.foot_force[:, :, 2], "F_z [N]"),
        (s.foot_moment[:, :, 0], "M_x [N m]"),
        (s.foot_moment[:, :, 1], "M_y [N m]"),
        (np.where(s.contact, hm, np.nan), "sqrt(M_x²+M_y²) [N m]"),
    )
    for ax, (y, label) in zip(axes, panels, strict=True):
        for i, side in enumerate(SIDES):
            ax.plot(s.t, y[:, i], color=_FOOT_COLORS[i], lw=0.8, label=f"{side} foot")
        shade_single_support(ax, result)
        mark_modules(ax, _module_bounds(result))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    c = result.criteria
    axes[3].axhline(c.single_support.peak, color="0.3", ls="--", lw=0.8)
    axes[3].set_title(
        f"single support (steady): peak {c.single_support.peak:.0f} N m, "
        f"RMS {c.single_support.rms:.0f} N m",
        fontsize=9,
    )
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return save_figure(fig, path)


def plot_zmp_paths(result: SimulationResult, path: str | Path) -> Path:
    """ZMP and CoP paths over the footprints, top view."""
    from matplotlib.patches import Polygon

    s = result.series
    fig, ax = plt.subplots(figsize=(12, 4.5))
    if isinstance(result.walk, Walk):  # a plan of another kind has no footholds
        p = result.walk.gait.gait
        L, W = p.foot_length, p.foot_width
        for side, x, y, yaw in result.walk.footholds():
            c, sn = math.cos(yaw), math.sin(yaw)
            corners = np.array([[L, W], [L, -W], [-L, -W], [-L, W]]) * 0.5
            pts = corners @ np.array([[c, sn], [-sn, c]]) + (x, y)
            color = LEFT_COLOR if side > 0 else RIGHT_COLOR
            ax.add_patch(Polygon(pts, closed=True, fill=False, ec=color, lw=0.8))
    if result.frames is not None:
        ax.plot(
            result.frames["com_x"],
            result.frames["com_y"],
            color="0.6",
            ls="--",
            lw=0.8,
            label="CoM (plan)",
        )
    ax.plot(s.com[:, 0], s.com[:, 1], color=COM_COLOR, lw=0.8, label="CoM (simulated)")
    for i, side in enumerate(SIDES):
        ax.plot(
            s.cop_world[:, i, 0],
            s.cop_world[:, i, 1],
            ".",
            ms=0.6,
            color=_FOOT_COLORS[i],
            label=f"CoP {side}",
        )
    ax.plot(s.zmp[:, 0], s.zmp[:, 1], color="tab:green", lw=0.7, label="ZMP")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, ncols=5, markerscale=12)
    ax.set_title(
        f"ZMP and CoP over the footprints (top view); min ZMP margin in single support "
        f"{result.criteria.zmp_margin_min * 1e3:.0f} mm"
    )
    return save_figure(fig, path)


def plot_fig9_comparison(result: SimulationResult, path: str | Path) -> Path:
    """The planned walk as the paper's Fig. 9 (left) beside the simulated walk (right)."""
    s = result.series
    fr = result.frames
    fig, axes = plt.subplots(4, 2, figsize=(15, 10), sharex=True, sharey="row")
    fig.suptitle(
        f"Paper Fig. 9 (plan, left) beside the simulated walk (right), gait '{result.gait}'"
    )
    labels = ("x [m]", "y [m]", "z [m]", "angle [rad]")
    if fr is not None:
        lf, rf = fr.left_foot, fr.right_foot
        planned = (
            (fr["com_x"], lf[:, 0], rf[:, 0]),
            (fr["com_y"], lf[:, 1], rf[:, 1]),
            (None, lf[:, 2], rf[:, 2]),
        )
        for row, (com, left, right) in enumerate(planned):
            ax = axes[row, 0]
            if com is not None:
                ax.plot(fr.t, com, color=COM_COLOR, label="CoM")
            ax.plot(fr.t, left, color=LEFT_COLOR, label="left foot")
            ax.plot(fr.t, right, color=RIGHT_COLOR, label="right foot")
        for name, ls in (("body_roll", "-"), ("body_pitch", "--"), ("body_yaw", ":")):
            axes[3, 0].plot(fr.t, fr[name], color="tab:green", ls=ls, label=name)
    if result.trajectory is not None:
        from harmonic_gait.sim.simulation import _quat_to_rpy

        tr = result.trajectory
        rpy = _quat_to_rpy(tr.base_quaternion)
        axes[3, 0].plot(tr.t, rpy[:, 0], color="tab:purple", lw=0.8, label="base roll (IK)")
    sp = s.sole_position
    for row in range(3):
        ax = axes[row, 1]
        if row < 2:
            ax.plot(s.t, s.com[:, row], color=COM_COLOR, label="CoM")
        ax.plot(s.t, sp[:, 0, row], color=LEFT_COLOR, label="left sole")
        ax.plot(s.t, sp[:, 1, row], color=RIGHT_COLOR, label="right sole")
    for k, (name, ls) in enumerate((("base roll", "-"), ("base pitch", "--"), ("base yaw", ":"))):
        axes[3, 1].plot(s.t, s.base_rpy[:, k], color="tab:purple", ls=ls, label=name)
    axes[0, 0].set_title("plan (frames)")
    axes[0, 1].set_title(
        "simulation (measured)" + (f", fell at {result.fall.time:.2f} s" if result.fall else "")
    )
    for row in range(4):
        axes[row, 0].set_ylabel(labels[row])
        for col in range(2):
            ax = axes[row, col]
            mark_modules(ax, _module_bounds(result))
            ax.grid(alpha=0.3)
            ax.legend(loc="upper left", fontsize=7, ncols=3)
    for col in range(2):
        axes[3, col].set_xlabel("t [s]")
    return save_figure(fig, path)


def render_video(
    robot: Robot,
    result: SimulationResult,
    path: str | Path,
    *,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    footprints: NDArray[np.float64] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """MP4 of the simulated walk from ``result.series.qpos`` (offscreen rendering, see
    :func:`harmonic_gait.viz.render.render_video`), with the planned footprints if given.

    Raises:
        HarmonicGaitError: nothing to render, imageio-ffmpeg missing, or no GL backend.
    """
    from harmonic_gait.viz.render import Markers
    from harmonic_gait.viz.render import render_video as render_qpos_video

    s = result.series
    if not len(s):
        raise HarmonicGaitError("nothing to render: the run has no samples")
    markers = Markers(footprints=footprints) if footprints is not None else None
    return render_qpos_video(
        robot,
        s.qpos,
        s.t,
        path,
        fps=fps,
        width=width,
        height=height,
        markers=markers,
        progress=progress,
    )


__all__ = [
    "plot_fig9_comparison",
    "plot_foot_loads",
    "plot_zmp_paths",
    "render_video",
    "shade_single_support",
]
