"""Figures a person reads: the walk as in the paper's Fig. 9, element timing as in its Fig. 7.

Each figure has a builder that returns the :class:`~matplotlib.figure.Figure`
(``walk_figure``, ...), so it can be inspected, and a ``plot_*`` function that builds
and saves it. All figures are written whole or not at all; the format follows the file
suffix (``.png`` or ``.svg``). Matplotlib runs on the Agg backend (no display needed).

The helpers here serve every figure of the package: a constrained layout (no empty
band under the title), legends beside the axes (they never cover data), one legend
entry for the dotted module boundaries, footprints and top views cropped to the walk.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from harmonic_gait.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.legend import Legend
    from numpy.typing import ArrayLike, NDArray

    from harmonic_gait.gait.frames import Frames
    from harmonic_gait.gait.walk import Walk
    from harmonic_gait.robot.ik import JointTrajectory

LEFT_COLOR = "tab:blue"
RIGHT_COLOR = "tab:red"
COM_COLOR = "black"
LEGEND_FONTSIZE = 8
MODULE_BOUNDARY = "module boundary"
_BOUNDARY_STYLE: dict[str, Any] = {"color": "0.55", "lw": 0.7, "ls": ":"}


def new_figure(
    nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **options: Any
) -> tuple[Figure, Any]:
    """``plt.subplots`` with the constrained layout (titles, labels and legends fit)."""
    return plt.subplots(nrows, ncols, figsize=figsize, layout="constrained", **options)


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save ``fig`` atomically to ``path`` (format from the suffix) and close it."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def legend_beside(ax: Axes, handles: Sequence[Artist] | None = None, **options: Any) -> Legend:
    """The legend of ``ax`` to the right of it, top-aligned: it never covers the data.

    Args:
        ax: the axes.
        handles: the entries; by default every labelled artist of ``ax``.
        **options: passed on to :meth:`matplotlib.axes.Axes.legend`.
    """
    kwargs: dict[str, Any] = {
        "loc": "upper left",
        "bbox_to_anchor": (1.01, 1.0),
        "borderaxespad": 0.0,
        "fontsize": LEGEND_FONTSIZE,
    }
    kwargs.update(options)
    if handles is not None:
        kwargs["handles"] = list(handles)
    return ax.legend(**kwargs)


def mark_modules(ax: Axes, boundaries: Sequence[float], *, label: bool = True) -> None:
    """Dotted vertical lines at the module boundaries [s].

    Args:
        ax: the axes (time on x).
        boundaries: times of the boundaries [s].
        label: give the first line the legend entry ``"module boundary"``.
    """
    for k, b in enumerate(boundaries):
        name = MODULE_BOUNDARY if label and k == 0 else "_nolegend_"
        ax.axvline(b, zorder=0, label=name, **_BOUNDARY_STYLE)


def module_boundary_handle() -> Line2D:
    """A legend entry for the dotted module boundaries (for a legend of other axes)."""
    return Line2D([], [], label=MODULE_BOUNDARY, **_BOUNDARY_STYLE)


def side_color(side: float) -> str:
    """Colour of a foot: ``side`` +1 left, -1 right."""
    return LEFT_COLOR if side > 0 else RIGHT_COLOR


def footprint_corners(
    footholds: ArrayLike, foot_length: float, foot_width: float
) -> NDArray[np.float64]:
    """Corners of each sole, shape (n, 4, 2) [m].

    Args:
        footholds: rows ``[side, x, y, yaw]`` (as :meth:`Walk.footholds`) [-, m, m, rad].
        foot_length: sole length [m].
        foot_width: sole width [m].
    """
    fh = np.asarray(footholds, dtype=float).reshape(-1, 4)
    half = 0.5 * np.array([[foot_length, foot_width], [foot_length, -foot_width]])
    half = np.concatenate([half, -half])
    c, s = np.cos(fh[:, 3]), np.sin(fh[:, 3])
    rotation = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], 1)  # row-vector form
    return np.einsum("kj,njl->nkl", half, rotation) + fh[:, None, 1:3]


def draw_footprints(
    ax: Axes, footholds: ArrayLike, foot_length: float, foot_width: float
) -> list[Patch]:
    """Outline each sole, coloured by foot; return the legend entries of both feet.

    Args:
        ax: top-view axes (x, y in [m]).
        footholds: rows ``[side, x, y, yaw]`` [-, m, m, rad].
        foot_length: sole length [m].
        foot_width: sole width [m].
    """
    fh = np.asarray(footholds, dtype=float).reshape(-1, 4)
    for side, corners in zip(
        fh[:, 0], footprint_corners(fh, foot_length, foot_width), strict=True
    ):
        ax.add_patch(Polygon(corners, closed=True, fill=False, ec=side_color(side), lw=0.9))
    return [
        Patch(fill=False, ec=LEFT_COLOR, label="left footprint"),
        Patch(fill=False, ec=RIGHT_COLOR, label="right footprint"),
    ]


def crop_top_view(ax: Axes, points: ArrayLike, margin: float = 0.05) -> None:
    """Equal-aspect top view cropped to ``points`` (x, y) [m] plus ``margin`` [m]."""
    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def walk_figure(walk: Walk, frames: Frames | None = None) -> Figure:
    """The walk against time, one panel per group, as the paper's Fig. 9.

    Panels: forward positions (CoM x, left and right foot x); lateral positions (CoM y,
    feet y); foot heights (z); body extra angles (roll, pitch, yaw). Module boundaries
    are marked (docs/method.md §3).
    """
    frames = walk.frames() if frames is None else frames
    bounds = [m.t_start for m in walk.modules[1:]]
    lf, rf = frames.left_foot, frames.right_foot
    fig, axes = new_figure(4, 1, figsize=(11, 9), sharex=True)
    title = f"Walk '{walk.gait.gait.name}': {len(walk.steady)} steady steps"
    fig.suptitle(title + " (cf. paper Fig. 9; method §3)")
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
    for k, ax in enumerate(axes):
        mark_modules(ax, bounds, label=k == 0)
        ax.grid(alpha=0.3)
        legend_beside(ax)
    return fig


def plot_walk(walk: Walk, path: str | Path, frames: Frames | None = None) -> Path:
    """Write :func:`walk_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(walk_figure(walk, frames), path)


def timing_figure(walk: Walk, module: int | None = None) -> Figure:
    """Element timing chart of one module, as the paper's Fig. 7 (docs/method.md §3).

    One bar per element on the module's time axis, from ``t_b`` for ``T``; beside each
    row its ``t_b``, ``T`` and ``H``. The axis ends with the module (dashed line). Default
    module: the first steady one (else the start module).
    """
    if module is None:
        m = walk.steady[0] if walk.steady else walk.modules[0]
    else:
        m = walk.modules[module]
    elements = list(m.elements)
    fig, ax = new_figure(figsize=(11, 0.5 * len(elements) + 1.9))
    cmap = plt.get_cmap("tab20")
    for row, e in enumerate(elements):
        ax.barh(row, e.T, left=e.t_b, color=cmap(e.index % 20), edgecolor="black", height=0.6)
        unit = "rad" if e.component.split("_")[-1] in ("roll", "pitch", "yaw") else "m"
        ax.text(
            1.01,
            row,
            f"t_b={e.t_b:.3g} s, T={e.T:.3g} s, H={e.H:+.4g} {unit}",
            transform=ax.get_yaxis_transform(),
            va="center",
            fontsize=8,
        )
    ax.set_yticks(range(len(elements)), [f"{e.name} ({e.component})" for e in elements])
    ax.invert_yaxis()
    ax.set_xlim(0, m.duration * 1.02)
    end = ax.axvline(
        m.duration, color="0.4", ls="--", lw=0.8, label=f"end of module ({m.duration:g} s)"
    )
    ax.set_xlabel("time in module [s]")
    side = "left" if m.swing_side > 0 else "right"
    ax.set_title(f"Module {m.index} ({m.kind}, {side} foot swings): elements (cf. paper Fig. 7)")
    ax.grid(axis="x", alpha=0.3)
    bar = Patch(fc="0.8", ec="black", label="element active, t_b to t_b + T")
    fig.legend(handles=[bar, end], loc="outside lower center", ncols=2, fontsize=LEGEND_FONTSIZE)
    return fig


def plot_timing(walk: Walk, path: str | Path, module: int | None = None) -> Path:
    """Write :func:`timing_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(timing_figure(walk, module), path)


def footprints_figure(walk: Walk, frames: Frames | None = None) -> Figure:
    """The walk seen from above: footprints of both feet and the CoM path."""
    frames = walk.frames() if frames is None else frames
    p = walk.gait.gait
    fig, ax = new_figure(figsize=(11, 3.2))
    footholds = walk.footholds()
    handles: list[Artist] = [*draw_footprints(ax, footholds, p.foot_length, p.foot_width)]
    (com,) = ax.plot(frames["com_x"], frames["com_y"], color=COM_COLOR, label="CoM path")
    corners = footprint_corners(footholds, p.foot_length, p.foot_width).reshape(-1, 2)
    com_xy = np.column_stack([frames["com_x"], frames["com_y"]])
    crop_top_view(ax, np.concatenate([corners, com_xy]))
    legend_beside(ax, [*handles, com])
    ax.set_title("Footprints and CoM path (top view)")
    ax.grid(alpha=0.3)
    return fig


def plot_footprints(walk: Walk, path: str | Path, frames: Frames | None = None) -> Path:
    """Write :func:`footprints_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(footprints_figure(walk, frames), path)


JOINT_KINDS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")


def joints_figure(traj: JointTrajectory, walk: Walk | None = None) -> Figure:
    """Joint angles against time: one panel per joint kind, both legs in each.

    Args:
        traj: the joint trajectory from IK (docs/method.md §6).
        walk: if given, its module boundaries are marked.
    """
    fig, axes = new_figure(len(JOINT_KINDS), 1, figsize=(11, 11), sharex=True)
    fig.suptitle(f"Joint angles from whole-body IK ({traj.robot or 'robot'}; method §6)")
    bounds = [m.t_start for m in walk.modules[1:]] if walk is not None else []
    for k, (ax, kind) in enumerate(zip(axes, JOINT_KINDS, strict=True)):
        ax.plot(traj.t, traj.joints[:, k], color=LEFT_COLOR, label=traj.joint_names[k])
        ax.plot(traj.t, traj.joints[:, 6 + k], color=RIGHT_COLOR, label=traj.joint_names[6 + k])
        ax.set_ylabel(f"{kind} [rad]")
        mark_modules(ax, bounds, label=k == 0)
        ax.grid(alpha=0.3)
        legend_beside(ax)
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_joints(traj: JointTrajectory, path: str | Path, walk: Walk | None = None) -> Path:
    """Write :func:`joints_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(joints_figure(traj, walk), path)
