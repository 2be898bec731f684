"""What the figures show: axes, units, legend entries, marks, and legends clear of data.

Each figure's builder returns the matplotlib Figure; the tests read it as a reader would
(labels, legend texts, where things are drawn) and compare with values computed here
from the walk, the simulation or a hand-made case. A legend that covers data is found
by putting every visible data point into display coordinates and testing it against the
legend's box.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import matplotlib.image
import numpy as np
import optuna
import pytest
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon

from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import Walk, plan_walk
from harmonic_gait.simplified import lipm
from harmonic_gait.simplified.compare import ComparisonTable, compare_gaits, comparison_figure
from harmonic_gait.simplified.fit import fit_figure
from harmonic_gait.tune.optimize import convergence_figure
from harmonic_gait.viz.plotting import (
    MODULE_BOUNDARY,
    footprint_corners,
    footprints_figure,
    joints_figure,
    save_figure,
    timing_figure,
    walk_figure,
)
from harmonic_gait.viz.sim_plots import (
    fig9_comparison_figure,
    foot_loads_figure,
    stabiliser_figure,
    zmp_paths_figure,
)

UNIT = re.compile(r"\[[^\]]+\]")  # "x [m]", "F_z [N]", "angle [rad]"


@pytest.fixture(scope="module")
def walk() -> Walk:
    return plan_walk(load_preset("paper"), steps=2)


@pytest.fixture(scope="module")
def table() -> ComparisonTable:
    """The paper's gait simulated over four steady steps (a Walk, so with footholds)."""
    return compare_gaits(["paper"], steps=4)


# -- what every figure must satisfy ---------------------------------------------------------


def _legends(fig: Figure) -> list:
    return [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)


def _visible_points(ax, artist) -> np.ndarray:
    """Display coordinates of the finite points of a line or polygon inside its axes."""
    if isinstance(artist, Line2D):
        xy = np.asarray(artist.get_xydata(), dtype=float)
    else:
        xy = np.asarray(artist.get_path().vertices, dtype=float)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if not len(xy):
        return xy
    pts = artist.get_transform().transform(xy)
    box = ax.get_window_extent()
    inside = (
        (pts[:, 0] >= box.x0)
        & (pts[:, 0] <= box.x1)
        & (pts[:, 1] >= box.y0)
        & (pts[:, 1] <= box.y1)
    )
    return pts[inside]


def assert_legends_clear_of_data(fig: Figure) -> None:
    """No visible data point of any axes lies inside any legend's box."""
    fig.draw_without_rendering()
    legends = _legends(fig)
    assert legends, "the figure has no legend"
    for legend in legends:
        box = legend.get_window_extent()
        for ax in fig.axes:
            artists = [*ax.get_lines(), *(p for p in ax.patches if isinstance(p, Polygon))]
            for artist in artists:
                pts = _visible_points(ax, artist)
                covered = (
                    (pts[:, 0] > box.x0)
                    & (pts[:, 0] < box.x1)
                    & (pts[:, 1] > box.y0)
                    & (pts[:, 1] < box.y1)
                )
                assert not covered.any(), (
                    f"legend {[t.get_text() for t in legend.get_texts()]} covers "
                    f"{covered.sum()} points of {artist.get_label()!r} in {ax.get_ylabel()!r}"
                )


def legend_texts(ax) -> list[str]:
    legend = ax.get_legend()
    return [] if legend is None else [t.get_text() for t in legend.get_texts()]


def boundary_times(ax) -> list[float]:
    """x of the dotted vertical lines (module boundaries) of ``ax``."""
    out = []
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        if line.get_linestyle() == ":" and len(x) == 2 and x[0] == x[1]:
            out.append(float(x[0]))
    return out


def assert_time_axes(fig: Figure, axes) -> None:
    """Each panel has a y label with a unit; the bottom one has t [s]."""
    for ax in axes:
        assert UNIT.search(ax.get_ylabel()), ax.get_ylabel()
    assert axes[-1].get_xlabel() == "t [s]"


def assert_no_band_under_title(fig: Figure) -> None:
    """The top panel reaches up to the title line: less than 0.6 in of figure above it."""
    assert fig.get_suptitle()
    fig.draw_without_rendering()
    top = max(ax.get_window_extent().y1 for ax in fig.axes)
    assert (fig.bbox.y1 - top) / fig.dpi < 0.6


def assert_saved_png(fig: Figure, path: Path) -> np.ndarray:
    """Save; the decoded PNG has the figure's size (within the tight-bbox trim)."""
    w_in, h_in = fig.get_size_inches()
    dpi = 120
    save_figure(fig, path, dpi=dpi)
    image = matplotlib.image.imread(path)
    h, w = image.shape[:2]
    assert abs(w - w_in * dpi) <= 0.06 * w_in * dpi
    assert abs(h - h_in * dpi) <= 0.06 * h_in * dpi
    assert np.ptp(image[..., :3]) > 0.5  # drawn, not blank
    return image


# -- the walk's figures -----------------------------------------------------------------------


def test_walk_figure(walk: Walk, tmp_path: Path) -> None:
    fig = walk_figure(walk)
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["x [m]", "y [m]", "z [m]", "angle [rad]"]
    assert_time_axes(fig, axes)
    assert legend_texts(axes[0]) == ["com_x", "left foot x", "right foot x", MODULE_BOUNDARY]
    assert legend_texts(axes[3]) == ["body_roll", "body_pitch", "body_yaw"]
    starts = [m.t_start for m in walk.modules[1:]]
    for ax in axes:
        assert boundary_times(ax) == pytest.approx(starts)
    assert_legends_clear_of_data(fig)
    assert_no_band_under_title(fig)
    assert_saved_png(fig, tmp_path / "walk.png")


def test_timing_figure_ends_with_the_module(walk: Walk) -> None:
    module = walk.steady[0]
    fig = timing_figure(walk)
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert lo == 0.0 and module.duration <= hi <= 1.05 * module.duration
    ends = [line for line in ax.get_lines() if line.get_linestyle() == "--"]  # the dashed line
    assert len(ends) == 1 and ends[0].get_xdata()[0] == pytest.approx(module.duration)
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert f"end of module ({module.duration:g} s)" in texts
    bars = [(p.get_x(), p.get_width()) for p in ax.patches]
    expected = [(e.t_b, e.T) for e in module.elements]
    assert len(bars) == len(expected)
    np.testing.assert_allclose(np.array(bars), np.array(expected), rtol=1e-6)
    assert ax.get_xlabel() == "time in module [s]"
    assert_legends_clear_of_data(fig)


def test_footprint_corners_of_a_turned_foot() -> None:
    # a 0.3 m x 0.1 m sole at (1, 2) turned by 90 degrees: 0.1 m along x, 0.3 m along y
    corners = footprint_corners([[1, 1.0, 2.0, math.pi / 2]], 0.3, 0.1)[0]
    assert np.ptp(corners[:, 0]) == pytest.approx(0.1)
    assert np.ptp(corners[:, 1]) == pytest.approx(0.3)
    np.testing.assert_allclose(corners.mean(axis=0), [1.0, 2.0], atol=1e-12)


def test_footprints_figure(walk: Walk) -> None:
    fig = footprints_figure(walk)
    ax = fig.axes[0]
    assert legend_texts(ax) == ["left footprint", "right footprint", "CoM path"]
    soles = [p for p in ax.patches if isinstance(p, Polygon)]
    footholds = walk.footholds()
    assert len(soles) == len(footholds)
    centres = np.array([p.get_xy()[:4].mean(axis=0) for p in soles])
    np.testing.assert_allclose(centres, footholds[:, 1:3], atol=1e-9)
    sides = footholds[:, 0]
    left = {tuple(p.get_edgecolor()) for p, side in zip(soles, sides, strict=True) if side > 0}
    right = {tuple(p.get_edgecolor()) for p, side in zip(soles, sides, strict=True) if side < 0}
    assert len(left) == len(right) == 1 and left != right  # one colour per foot
    # cropped to the walk: the view spans the footprints plus a small margin
    p = walk.gait.gait
    y_extent = np.ptp(footholds[:, 2]) + p.foot_width
    assert np.ptp(ax.get_ylim()) <= y_extent + 0.2
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert_legends_clear_of_data(fig)


# -- simulation figures -------------------------------------------------------------------------


def test_joints_figure(table: ComparisonTable) -> None:
    result = table.gaits[0].result
    fig = joints_figure(result.trajectory, result.walk)
    assert len(fig.axes) == 6
    assert fig.axes[3].get_ylabel() == "knee [rad]"
    assert legend_texts(fig.axes[3]) == ["left_knee", "right_knee"]
    assert MODULE_BOUNDARY in legend_texts(fig.axes[0])
    assert_time_axes(fig, fig.axes)
    assert_no_band_under_title(fig)
    assert_legends_clear_of_data(fig)


def test_foot_loads_figure(table: ComparisonTable, tmp_path: Path) -> None:
    result = table.gaits[0].result
    fig = foot_loads_figure(result)
    axes = fig.axes
    assert_time_axes(fig, axes)
    texts = legend_texts(axes[0])
    assert texts[:3] == ["left foot", "right foot", MODULE_BOUNDARY]
    assert [t for t in texts if t.startswith("single support")] == [
        "single support on the left foot (plan)",
        "single support on the right foot (plan)",
    ]
    peak = result.criteria.single_support.peak
    dashed = [line for line in axes[3].get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 1 and dashed[0].get_ydata()[0] == pytest.approx(peak)
    assert any(f"{peak:.0f} N m" in t for t in legend_texts(axes[3]))
    assert_no_band_under_title(fig)
    assert_legends_clear_of_data(fig)
    assert_saved_png(fig, tmp_path / "foot_loads.png")


def test_stabiliser_figure_draws_the_log(lab_simulator, tmp_path: Path) -> None:
    """Every term of the stabiliser's log is a line of its panel, with its data; open
    loop there is no log and the figure says so (docs/method.md §16.10)."""
    from harmonic_gait.exceptions import HarmonicGaitError
    from harmonic_gait.robot.ik import WholeBodyIK
    from harmonic_gait.sim.simulation import stabilised_options

    sim = lab_simulator
    walk = plan_walk(load_preset("paper"), 0)
    frames = walk.frames()
    frames = frames.slice(frames.t <= 4.0)  # the weight shift and the first lift-off
    traj = WholeBodyIK(sim.robot).solve_frames(frames, walk.gait.gait.k_h)
    result = sim.run(traj, frames=frames, walk=walk, options=stabilised_options(sim.robot))
    log = result.stabiliser_log
    assert log is not None and len(log) == 2001
    fig = stabiliser_figure(result)
    axes = fig.axes
    assert_time_axes(fig, axes)
    lines = [{ln.get_label(): ln for ln in ax.get_lines()} for ax in axes]
    expected = {
        0: {
            "DCM error x (forward)": log.dcm_error[:, 0],
            "CoP shift y (left)": log.cop_shift[:, 1],
        },
        1: {"left measured": log.measured_cop[:, 0, 0], "right desired": log.desired_cop[:, 1, 0]},
        2: {"right measured": log.measured_cop[:, 1, 1], "left desired": log.desired_cop[:, 0, 1]},
        3: {"left roll": log.ankle_rotation[:, 0, 0], "right pitch": log.ankle_rotation[:, 1, 1]},
        4: {"left rise": log.swing_lift[:, 0], "right forward": log.step_shift[:, 1, 0]},
    }
    for k, wanted in expected.items():
        for label, y in wanted.items():
            np.testing.assert_array_equal(lines[k][label].get_xdata(), log.t)
            np.testing.assert_array_equal(lines[k][label].get_ydata(), y)
    # the left foot lifts within the 4 s: its CoP is measured, then not (NaN gaps)
    assert np.isfinite(log.measured_cop[:, 0, 0]).any() and np.isnan(log.measured_cop[:, 0]).any()
    assert_no_band_under_title(fig)
    assert_legends_clear_of_data(fig)
    assert_saved_png(fig, tmp_path / "stabiliser.png")
    open_loop = dataclasses.replace(result, stabiliser_log=None)
    with pytest.raises(HarmonicGaitError, match="open loop"):
        stabiliser_figure(open_loop)


def test_zmp_paths_figure(table: ComparisonTable, tmp_path: Path) -> None:
    result = table.gaits[0].result
    s = result.series
    fig = zmp_paths_figure(result)
    whole, zoom = fig.axes
    assert legend_texts(whole) == [
        "left footprint",
        "right footprint",
        "CoM (plan)",
        "CoM (simulated)",
        "CoP left foot (in contact)",
        "CoP right foot (in contact)",
        "ZMP",
        "enlarged below",
    ]
    # CoP as a line per stance (no dots), with a point exactly where the foot touches
    for i, side in enumerate(("left", "right")):
        (cop,) = [
            ln for ln in whole.get_lines() if ln.get_label() == f"CoP {side} foot (in contact)"
        ]
        assert cop.get_marker() in ("None", "", None)
        assert np.isfinite(cop.get_xdata()).sum() == int(s.contact[:, i].sum())
    # the enlarged panel shows a part of the walk at a larger scale, same aspect
    assert np.ptp(zoom.get_xlim()) < 0.6 * np.ptp(whole.get_xlim())
    fig.draw_without_rendering()
    for ax in (whole, zoom):
        box = ax.get_window_extent()
        scale_x = box.width / np.ptp(ax.get_xlim())
        scale_y = box.height / np.ptp(ax.get_ylim())
        assert scale_x == pytest.approx(scale_y, rel=0.02)  # equal aspect
    # the whole view is cropped to the data
    x = np.concatenate([s.com[:, 0], s.zmp[:, 0]])
    assert whole.get_xlim()[0] >= x.min() - 0.4 and whole.get_xlim()[1] <= x.max() + 0.4
    assert_legends_clear_of_data(fig)
    assert_saved_png(fig, tmp_path / "zmp_top.png")


def test_zmp_paths_figure_with_both_feet_in_the_air(table: ComparisonTable) -> None:
    """No ZMP exists while no foot touches the floor (a hop: NaN rows); the figure is
    still drawn, cropped to the finite data."""
    result = table.gaits[0].result
    zmp = result.series.zmp.copy()
    zmp[100:160] = np.nan
    hop = dataclasses.replace(result, series=dataclasses.replace(result.series, zmp=zmp))
    whole = zmp_paths_figure(hop).axes[0]
    finite = zmp[np.isfinite(zmp).all(axis=1)]
    assert np.all(np.isfinite(whole.get_xlim())) and np.all(np.isfinite(whole.get_ylim()))
    assert whole.get_xlim()[0] <= finite[:, 0].min() and whole.get_xlim()[1] >= finite[:, 0].max()
    assert whole.get_ylim()[0] <= finite[:, 1].min() and whole.get_ylim()[1] >= finite[:, 1].max()


def test_fig9_comparison_figure(table: ComparisonTable) -> None:
    fig = fig9_comparison_figure(table.gaits[0].result)
    assert len(fig.axes) == 8
    assert [fig.axes[k].get_ylabel() for k in (0, 2, 4, 6)] == [
        "x [m]",
        "y [m]",
        "z [m]",
        "angle [rad]",
    ]
    assert MODULE_BOUNDARY in legend_texts(fig.axes[0])
    assert_legends_clear_of_data(fig)


def test_comparison_figure(table: ComparisonTable) -> None:
    fig = comparison_figure(table)
    assert [ax.get_ylabel() for ax in fig.axes] == [
        "left foot |M_xy| [N m]",
        "right foot |M_xy| [N m]",
    ]
    g = table.gaits[0]
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [
        f"{g.label} ({g.gait.gait.name})"
    ]
    assert_legends_clear_of_data(fig)


# -- simplified model, fit, optimisation --------------------------------------------------------


def test_lipm_figure_top_view_is_cropped() -> None:
    walk = lipm.solve_walk(speed=0.08, step_length=0.4, foot_spacing=0.35, com_height=1.2, steps=4)
    fig = lipm.lipm_figure(walk, foot_size=(0.32, 0.18))
    top = next(ax for ax in fig.axes if ax.get_title() == "top view")
    # the feet sit at y = +-0.175 m and are 0.18 m wide: the view spans them, not +-1.5 m
    y0, y1 = top.get_ylim()
    assert -0.175 - 0.09 - 0.06 <= y0 < -0.175 - 0.09
    assert 0.175 + 0.09 < y1 <= 0.175 + 0.09 + 0.06
    assert legend_texts(top) == ["left footprint", "right footprint", "CoM", "ZMP (plan)"]
    swing = next(ax for ax in fig.axes if ax.get_ylabel() == "swing_x, swing_y [m]")
    assert legend_texts(swing) == ["swing_x [m]", "swing_y [m]", "swing_z [mm], right axis"]
    assert_legends_clear_of_data(fig)


def test_fit_figure_explains_the_dotted_line(paper_fit) -> None:
    fit = paper_fit
    fig = fit_figure(fit)
    ds = fit.lipm["double_support"] * fit.target.module_duration
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert texts == ["pendulum (model)", "harmonic fit", f"end of double support ({ds:.3g} s)"]
    for ax in fig.axes:
        assert boundary_times(ax) == pytest.approx([ds])
        assert UNIT.search(ax.get_ylabel())
    assert_legends_clear_of_data(fig)


def test_convergence_figure_keeps_infeasible_trials_off_the_values() -> None:
    study = optuna.create_study(direction="minimize")
    values = [5.0, None, 3.0, None, 4.0, 1.0]  # None: infeasible (pruned)
    for v in values:
        state = optuna.trial.TrialState.PRUNED if v is None else optuna.trial.TrialState.COMPLETE
        study.add_trial(optuna.trial.create_trial(state=state, value=v))
    fig = convergence_figure(study, "criterion [N m]")
    rug, ax = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    feasible = lines["feasible trial"]
    assert list(feasible.get_xdata()) == [0, 2, 4, 5]
    best = lines["best so far (feasible)"]
    assert list(best.get_ydata()) == [5.0, 3.0, 3.0, 1.0]  # running minimum, feasible only
    (crosses,) = rug.get_lines()
    assert list(crosses.get_xdata()) == [1, 3]
    assert ax.get_ylabel() == "criterion [N m]" and ax.get_xlabel() == "trial number"
    # the values' axes draw no infeasible trial (it has no value)
    drawn = {x for line in (feasible, best) for x in line.get_xdata()}
    assert drawn.isdisjoint({1, 3})
    assert legend_texts(rug) == ["infeasible (no value)"]
    assert_legends_clear_of_data(fig)


def test_joint_panels_follow_the_roles_in_any_hip_order() -> None:
    """A pitch-roll-yaw hip (as on Unitree G1): the hip_pitch panel shows column 0."""
    from harmonic_gait.robot.ik import JointTrajectory
    from harmonic_gait.viz.plotting import JOINT_KINDS, joints_figure

    roles = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
    n = 5
    traj = JointTrajectory(
        t=np.linspace(0.0, 1.0, n),
        base_position=np.zeros((n, 3)),
        base_quaternion=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        joints=np.tile(np.arange(12, dtype=float), (n, 1)),  # column k holds the value k
        joint_velocities=np.zeros((n, 12)),
        joint_names=tuple(f"{s}_{r}" for s in ("l", "r") for r in roles),
        iterations=np.zeros(n, dtype=np.int64),
        residual=np.zeros(n),
        joint_roles=roles + roles,
    )
    fig = joints_figure(traj)
    for ax, kind in zip(fig.axes, JOINT_KINDS, strict=False):
        assert ax.get_ylabel() == f"{kind} [rad]"
        left, right = ax.get_lines()[:2]
        column = roles.index(kind)
        assert np.all(left.get_ydata() == column) and left.get_label() == f"l_{kind}"
        assert np.all(right.get_ydata() == 6 + column) and right.get_label() == f"r_{kind}"
