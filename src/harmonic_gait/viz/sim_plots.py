"""Figures and video of a simulated walk (docs/method.md §7, 8).

* :func:`plot_foot_loads`: foot forces and moments against time, planned single-support
  phases shaded by support foot.
* :func:`plot_zmp_paths`: ZMP and CoP paths over the footprints, seen from above.
* :func:`plot_fig9_comparison`: the paper's Fig. 9 (the planned walk) beside the
  simulated one.
* :func:`plot_stabiliser`: the stabiliser's terms against time, measured CoPs against
  desired ones (closed loop only, docs/method.md §16.10).
* :func:`plot_robustness`: the limits of ``hgait robustness``, open loop against
  stabilised (docs/method.md §17).
* :func:`render_video`: MP4 of the simulated walk (offscreen MuJoCo rendering; needs
  the ``video`` extra, imageio + imageio-ffmpeg, and a GL backend: ``MUJOCO_GL=egl``
  headless).

Every file is written whole or not at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.patches import Patch

from harmonic_gait.exceptions import HarmonicGaitError
from harmonic_gait.gait.pose import SIDES
from harmonic_gait.gait.walk import Walk
from harmonic_gait.viz.plotting import (
    COM_COLOR,
    LEFT_COLOR,
    LEGEND_FONTSIZE,
    RIGHT_COLOR,
    crop_top_view,
    draw_footprints,
    footprint_corners,
    legend_beside,
    mark_modules,
    new_figure,
    save_figure,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from numpy.typing import NDArray

    from harmonic_gait.robot.robotfile import Robot
    from harmonic_gait.sim.robustness import RobustnessReport
    from harmonic_gait.sim.simulation import SimulationResult

_FOOT_COLORS = (LEFT_COLOR, RIGHT_COLOR)
_SHADE_ALPHA = 0.1  # single-support shading
_ZOOM_MAX = 0.6  # the ZMP top view enlarges one stride if it spans less of the walk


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
        ax.axvspan(s.t[a], s.t[b - 1], color=_FOOT_COLORS[support], alpha=_SHADE_ALPHA, lw=0)


def _walk_title(result: SimulationResult, what: str, sections: str) -> str:
    """A time figure's title: robot, what is drawn, the gait, the fall if any, and the
    method sections it draws."""
    title = f"{result.robot}: {what}, gait '{result.gait}'"
    if result.fall:
        title += f" (fell at {result.fall.time:.2f} s: {result.fall.cause})"
    return f"{title} (method {sections})"


def foot_loads_figure(result: SimulationResult) -> Figure:
    """Vertical force, M_x, M_y and horizontal moment of each foot against time.

    The planned single-support phases are shaded in the colour of the support foot; the
    dashed line is the steady single-support peak of the horizontal moment
    (docs/method.md §8).
    """
    s = result.series
    fig, axes = new_figure(4, 1, figsize=(12, 9.5), sharex=True)
    fig.suptitle(_walk_title(result, "foot loads", "§§7, 8"))
    hm = s.horizontal_moment
    panels = (
        (s.foot_force[:, :, 2], "F_z [N]"),
        (s.foot_moment[:, :, 0], "M_x [N m]"),
        (s.foot_moment[:, :, 1], "M_y [N m]"),
        (np.where(s.contact, hm, np.nan), "sqrt(M_x²+M_y²) [N m]"),
    )
    for k, (ax, (y, label)) in enumerate(zip(axes, panels, strict=True)):
        for i, side in enumerate(SIDES):
            ax.plot(s.t, y[:, i], color=_FOOT_COLORS[i], lw=0.8, label=f"{side} foot")
        shade_single_support(ax, result)
        mark_modules(ax, _module_bounds(result), label=k == 0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    c = result.criteria
    axes[3].axhline(
        c.single_support.peak,
        color="0.3",
        ls="--",
        lw=0.8,
        label=f"peak in single support (steady), {c.single_support.peak:.0f} N m",
    )
    axes[3].set_title(
        f"single support (steady): peak {c.single_support.peak:.0f} N m, "
        f"RMS {c.single_support.rms:.0f} N m",
        fontsize=9,
    )
    shading = [
        Patch(
            color=color,
            alpha=_SHADE_ALPHA,
            lw=0,
            label=f"single support on the {side} foot (plan)",
        )
        for color, side in zip(_FOOT_COLORS, SIDES, strict=True)
    ]
    handles, _ = axes[0].get_legend_handles_labels()
    legend_beside(axes[0], [*handles, *shading])
    legend_beside(axes[3], fontsize=LEGEND_FONTSIZE - 1)
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_foot_loads(result: SimulationResult, path: str | Path) -> Path:
    """Write :func:`foot_loads_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(foot_loads_figure(result), path)


def stabiliser_figure(result: SimulationResult) -> Figure:
    """The stabiliser's terms at every tick (docs/method.md §16.10): the DCM error it
    read and the CoP shift it made of it; each foot's measured CoP (solid) against the
    desired one (dashed), along and across the sole; the feet's admittance rotations;
    and the swing-foot terms (rise, foothold shift). Planned single support shaded.

    Raises:
        HarmonicGaitError: the walk ran open loop (no log).
    """
    log = result.stabiliser_log
    if log is None:
        raise HarmonicGaitError("no stabiliser log: the walk ran open loop (--stabiliser off)")
    fig, axes = new_figure(5, 1, figsize=(12, 12), sharex=True)
    fig.suptitle(_walk_title(result, "stabiliser", "§16.10"))
    t = log.t
    ax = axes[0]
    for k, (axis, color) in enumerate((("x (forward)", "C0"), ("y (left)", "C3"))):
        ax.plot(t, log.dcm_error[:, k], color=color, lw=0.8, label=f"DCM error {axis}")
        ax.plot(t, log.cop_shift[:, k], color=color, lw=0.8, ls="--", label=f"CoP shift {axis}")
    ax.set_ylabel("[m]")
    for ax, k, axis in ((axes[1], 0, "x, along"), (axes[2], 1, "y, across")):
        for i, side in enumerate(SIDES):
            c = _FOOT_COLORS[i]
            ax.plot(t, log.measured_cop[:, i, k], color=c, lw=0.8, label=f"{side} measured")
            ax.plot(t, log.desired_cop[:, i, k], color=c, lw=0.8, ls="--", label=f"{side} desired")
        ax.set_ylabel(f"CoP {axis} [m]")
    ax = axes[3]
    for i, side in enumerate(SIDES):
        c = _FOOT_COLORS[i]
        ax.plot(t, log.ankle_rotation[:, i, 0], color=c, lw=0.8, label=f"{side} roll")
        ax.plot(t, log.ankle_rotation[:, i, 1], color=c, lw=0.8, ls="--", label=f"{side} pitch")
    ax.set_ylabel("ankle admittance [rad]")
    ax = axes[4]
    for i, side in enumerate(SIDES):
        c = _FOOT_COLORS[i]
        ax.plot(t, log.swing_lift[:, i], color=c, lw=0.8, label=f"{side} rise")
        ax.plot(t, log.step_shift[:, i, 0], color=c, lw=0.8, ls="--", label=f"{side} forward")
        ax.plot(t, log.step_shift[:, i, 1], color=c, lw=0.8, ls=":", label=f"{side} left")
    ax.set_ylabel("swing foot [m]")
    for k, ax in enumerate(axes):
        shade_single_support(ax, result)
        mark_modules(ax, _module_bounds(result), label=k == 0)
        ax.grid(alpha=0.3)
        legend_beside(ax, fontsize=LEGEND_FONTSIZE - 1)
    axes[-1].set_xlabel("t [s]")
    return fig


def plot_stabiliser(result: SimulationResult, path: str | Path) -> Path:
    """Write :func:`stabiliser_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(stabiliser_figure(result), path)


def plot_walk_figures(
    result: SimulationResult, folder: str | Path, *, suffix: str = "", ext: str = "png"
) -> list[Path]:
    """The figures of a simulated walk into ``folder``: ``foot_loads``, ``zmp_top`` and
    ``fig9_comparison``, and in closed loop ``stabiliser`` (each name + ``suffix`` +
    ``.ext``); what ``hgait simulate``, ``hgait run`` and ``hgait robustness --falls``
    write."""
    folder = Path(folder)
    written = [
        plot_foot_loads(result, folder / f"foot_loads{suffix}.{ext}"),
        plot_zmp_paths(result, folder / f"zmp_top{suffix}.{ext}"),
        plot_fig9_comparison(result, folder / f"fig9_comparison{suffix}.{ext}"),
    ]
    if result.stabiliser_log is not None:
        written.append(plot_stabiliser(result, folder / f"stabiliser{suffix}.{ext}"))
    return written


def _zoom_window(footholds: NDArray[np.float64], foot_length: float) -> tuple[float, float]:
    """x range [m] of one stride in the middle of the walk: three footholds, their soles."""
    x = np.sort(footholds[:, 1])
    mid = len(x) // 2
    near = x[max(mid - 1, 0) : mid + 2]
    margin = 0.5 * foot_length + 0.05
    return float(near.min() - margin), float(near.max() + margin)


def _draw_top_view(ax: Axes, result: SimulationResult) -> list[Any]:
    """Footprints, CoM (plan and simulated), CoP of each foot in contact and the ZMP."""
    s = result.series
    handles: list[Any] = []
    if isinstance(result.walk, Walk):  # a plan of another kind has no footholds
        p = result.walk.gait.gait
        handles += draw_footprints(ax, result.walk.footholds(), p.foot_length, p.foot_width)
    if result.frames is not None:
        handles += ax.plot(
            result.frames["com_x"],
            result.frames["com_y"],
            color="0.6",
            ls="--",
            lw=0.8,
            label="CoM (plan)",
        )
    handles += ax.plot(s.com[:, 0], s.com[:, 1], color=COM_COLOR, lw=0.8, label="CoM (simulated)")
    for i, side in enumerate(SIDES):
        # one line per stance: broken where the foot is off the ground
        cop = np.where(s.contact[:, i, None], s.cop_world[:, i], np.nan)
        handles += ax.plot(
            cop[:, 0],
            cop[:, 1],
            color=_FOOT_COLORS[i],
            lw=0.6,
            alpha=0.6,
            label=f"CoP {side} foot (in contact)",
        )
    handles += ax.plot(s.zmp[:, 0], s.zmp[:, 1], color="tab:green", lw=0.7, label="ZMP")
    ax.grid(alpha=0.3)
    return handles


def zmp_paths_figure(result: SimulationResult) -> Figure:
    """ZMP and CoP paths over the footprints, top view (docs/method.md §8).

    Above, the whole walk; below, for a walk long enough, one stride in the middle of it
    enlarged (the grey box above), where the CoP and ZMP paths can be read.
    """
    from matplotlib.patches import Rectangle

    s = result.series
    points = [s.com[:, :2], s.zmp[:, :2]]
    walk = result.walk if isinstance(result.walk, Walk) else None
    if walk is not None:
        p = walk.gait.gait
        fh = walk.footholds()
        points.append(footprint_corners(fh, p.foot_length, p.foot_width).reshape(-1, 2))
    xy = np.concatenate(points)
    xy = xy[np.isfinite(xy).all(axis=1)]  # no ZMP while no foot touches the floor
    margin = 0.05
    views = [(xy.min(axis=0) - margin, xy.max(axis=0) + margin)]  # (x, y) low, high [m]
    x0, x1 = _zoom_window(fh, walk.gait.gait.foot_length) if walk is not None else (0.0, 0.0)
    if walk is not None and x1 - x0 < _ZOOM_MAX * np.ptp(xy[:, 0]):  # worth enlarging
        inside = xy[(xy[:, 0] >= x0) & (xy[:, 0] <= x1)]
        views.append(
            (np.array([x0, inside[:, 1].min() - 0.02]), np.array([x1, inside[:, 1].max() + 0.02]))
        )
    # equal aspect: each panel as tall as its y extent at the scale of its x extent
    width = 10.0  # of the axes [in]
    heights = [width * (hi[1] - lo[1]) / (hi[0] - lo[0]) for lo, hi in views]
    fig, axes = new_figure(
        len(views),
        1,
        figsize=(width + 3.0, sum(heights) + 0.9 * len(views) + 0.6),
        height_ratios=heights,
        squeeze=False,
    )
    axes = axes[:, 0]
    fig.suptitle(
        "ZMP and CoP over the footprints (top view); min ZMP margin in single support: "
        f"whole walk {result.criteria.whole_walk_zmp_margin_min * 1e3:.1f} mm, "
        f"steady part {result.criteria.zmp_margin_min * 1e3:.1f} mm (method §8)"
    )
    handles = _draw_top_view(axes[0], result)
    axes[0].set_title("whole walk", fontsize=9)
    for ax, (lo, hi) in zip(axes, views, strict=True):
        crop_top_view(ax, [lo, hi], margin=0.0)
    if len(views) > 1:
        _draw_top_view(axes[1], result)
        (x0, y0), (x1, y1) = views[1]
        axes[0].add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.4", lw=1.0))
        axes[1].set_title("one stride in the middle, enlarged (grey box above)", fontsize=9)
        handles.append(Patch(fill=False, ec="0.4", label="enlarged below"))
    legend_beside(axes[0], handles)
    return fig


def plot_zmp_paths(result: SimulationResult, path: str | Path) -> Path:
    """Write :func:`zmp_paths_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(zmp_paths_figure(result), path)


def fig9_comparison_figure(result: SimulationResult) -> Figure:
    """The planned walk as the paper's Fig. 9 (left) beside the simulated walk (right)."""
    s = result.series
    fr = result.frames
    fig, axes = new_figure(4, 2, figsize=(15, 10), sharex=True, sharey="row")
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
            mark_modules(ax, _module_bounds(result), label=row == 0)
            ax.grid(alpha=0.3)
            legend_beside(ax, fontsize=LEGEND_FONTSIZE - 1)
    for col in range(2):
        axes[3, col].set_xlabel("t [s]")
    return fig


def plot_fig9_comparison(result: SimulationResult, path: str | Path) -> Path:
    """Write :func:`fig9_comparison_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(fig9_comparison_figure(result), path)


def render_video(
    robot: Robot,
    result: SimulationResult,
    path: str | Path,
    *,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    footprints: NDArray[np.float64] | None = None,
    footprint_size: tuple[float, float] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """MP4 of the simulated walk from ``result.series.qpos`` (offscreen rendering, see
    :func:`harmonic_gait.viz.render.render_video`), with the planned footprints if given
    (``footprint_size``: the gait's sole length and width in [m]).

    Raises:
        HarmonicGaitError: nothing to render, imageio-ffmpeg missing, or no GL backend.
    """
    from harmonic_gait.viz.render import Markers
    from harmonic_gait.viz.render import render_video as render_qpos_video

    s = result.series
    if not len(s):
        raise HarmonicGaitError("nothing to render: the run has no samples")
    markers = (
        Markers(footprints=footprints, footprint_size=footprint_size)
        if footprints is not None
        else None
    )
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


_ROBUSTNESS_UNITS = {
    "push_impulse_Ns": "push impulse, single support [N s]",
    "push_impulse_double_support_Ns": "push impulse, double support [N s]",
    "slope_deg": "slope [deg]",
    "mass_scale": "mass factor",
    "drive_scale": "drive-gain factor",
}
_MODE_COLORS = ("0.55", COM_COLOR)
_HATCH_COLORS = ("black", "white")


def robustness_figure(report: RobustnessReport) -> Figure:
    """Bars of every limit of ``report`` (docs/method.md §17), one panel per kind, the
    open-loop and the stabilised bar side by side, each labelled with its value; a hatched
    bar, labelled with a ``≥``, is a survived bound, a missing one a mode not run; a panel
    the search left out (``--limits``) says so. The factor panels draw the range
    ``min..max`` around 1. Under each single-support push direction, ``≤ B (S)`` gives
    the pendulum's capture bound with one step and without (§17.7), as text: they can
    be several times the bars."""
    from harmonic_gait.sim.robustness import MODES, PARTS, searched_parts

    values = report.as_json()
    searched = searched_parts(report.settings)
    fig, axes = new_figure(1, len(PARTS), figsize=(3.0 * len(PARTS), 3.4))
    width = 0.8 / len(MODES)
    for ax, (key, subs) in zip(axes, PARTS.items(), strict=True):
        x = np.arange(len(subs))
        bound = report.capture_bound if key == "push_impulse_Ns" else None
        labels = (
            list(subs)
            if bound is None
            else [
                f"{sub}\n≤ {bound['push_impulse_Ns'][sub]:.3g}"
                f"\n({bound['push_impulse_no_step_Ns'][sub]:.3g})"
                for sub in subs
            ]
        )
        if bound is not None:
            ax.set_xlabel("≤ capture bound, one step (no step)", fontsize=LEGEND_FONTSIZE)
        ax.set_xticks(x, labels, fontsize=LEGEND_FONTSIZE)
        ax.set_title(_ROBUSTNESS_UNITS[key], fontsize="medium")
        if key not in searched:
            ax.text(0.5, 0.5, "not searched", transform=ax.transAxes, ha="center", va="center")
            ax.set_yticks([])
            continue
        for j, mode in enumerate(MODES):
            part = report.parts.get(mode)
            if part is None:
                continue
            got = [values[mode][key][sub] for sub in subs]
            at_bound = [sub in part.get(key, {}) and part[key][sub].at_bound for sub in subs]
            heights = [np.nan if v is None else v for v in got]
            bottom = 0.0
            if key in ("mass_scale", "drive_scale"):  # bars from the nominal factor 1
                heights = [np.nan if v is None else v - 1.0 for v in got]
                bottom = 1.0
            bars = ax.bar(
                x + (j - (len(MODES) - 1) / 2) * width,
                heights,
                width,
                bottom=bottom,
                color=_MODE_COLORS[j],
                label=mode.replace("_", " "),
            )
            for bar, hatched in zip(bars, at_bound, strict=True):
                if hatched:  # drawn in a colour that shows on either bar
                    bar.set_hatch("//")
                    bar.set_edgecolor(_HATCH_COLORS[j])
            ax.bar_label(
                bars,
                labels=[
                    "n/a" if v is None else f"{'≥' if hatched else ''}{v:.3g}"
                    for v, hatched in zip(got, at_bound, strict=True)
                ],
                fontsize=LEGEND_FONTSIZE,
                rotation=90,  # side by side, equal values never overprint
                padding=2,
            )
        ax.margins(y=0.3)
    drawn = [ax for ax, key in zip(axes, PARTS, strict=True) if key in searched]
    handles = drawn[0].get_legend_handles_labels()[0] if drawn else None
    legend_beside(axes[-1], handles=handles)
    fig.suptitle(
        f"Robustness: '{report.gait}' on {report.robot} (hatched, ≥: the bound was survived)"
    )
    return fig


def plot_robustness(report: RobustnessReport, path: str | Path) -> Path:
    """Write :func:`robustness_figure` to ``path`` (``.png`` or ``.svg``)."""
    return save_figure(robustness_figure(report), path)


__all__ = [
    "fig9_comparison_figure",
    "foot_loads_figure",
    "plot_fig9_comparison",
    "plot_foot_loads",
    "plot_robustness",
    "plot_zmp_paths",
    "render_video",
    "robustness_figure",
    "shade_single_support",
    "zmp_paths_figure",
]
