"""Gaits side by side on one robot: harmonic, fitted and the simplified model (docs/method.md §7–9).

Three kinds of gait go through the same IK (docs/method.md §6) and detailed model (docs/method.md §7) and are judged by the same criteria (docs/method.md §8):

- a gait file or a shipped preset (``paper``): planned by :func:`~harmonic_gait.gait.walk.plan_walk`;
- ``fitted``: the harmonic fit of the simplified model at the base gait's speed and step
  on the robot (:func:`harmonic_gait.simplified.fit.fit_gait`, docs/method.md §9);
- ``zmp``: the simplified model's trajectories used directly, not fitted -- the whole
  pendulum walk of :func:`harmonic_gait.simplified.lipm.solve_walk` (start, steady, stop modules;
  CoM from the pendulum, swing foot from its swing curve, body angles zero) turned into
  :class:`~harmonic_gait.gait.frames.Frames` by :func:`lipm_frames`.

:func:`compare_gaits` returns a :class:`ComparisonTable` (peak and RMS foot moments, ZMP
margin, mean speed, falls), which prints, saves ``compare.json`` / ``compare.csv`` and
draws the foot moments of all gaits on one figure (``compare.png``).

The pendulum walk has no :class:`~harmonic_gait.gait.walk.Walk`; the criteria need only the
module kinds and times (and the sole size), which :class:`ModuleSchedule` provides.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import Gait, load_gait, load_preset, preset_names
from harmonic_gait.gait.pose import INDEX, N_COMPONENTS
from harmonic_gait.io import write_text_atomic
from harmonic_gait.robot.robotfile import Robot, load_robot
from harmonic_gait.simplified.lipm import LipmWalk, solve_walk

FloatArray = NDArray[np.float64]

SPECIAL_NAMES: tuple[str, ...] = ("fitted", "zmp")
"""Gait names :func:`compare_gaits` understands besides files and presets."""


# -- the simplified model as frames --------------------------------------------------


@dataclass(frozen=True)
class ModuleSpan:
    """Kind and time span of one module (what the criteria need of a walk).

    Attributes:
        index: module index (0 = start).
        kind: ``"start"``, ``"steady"`` or ``"stop"``.
        t_start: start time in [s].
        t_end: end time in [s].
    """

    index: int
    kind: str
    t_start: float
    t_end: float


@dataclass(frozen=True)
class ModuleSchedule:
    """Module spans of a walk that is not a :class:`~harmonic_gait.gait.walk.Walk`.

    Stands in for the walk in :func:`harmonic_gait.sim.simulation.simulate_trajectory`
    (``modules``, ``steady`` for the criteria; ``gait.gait.foot_length``/``foot_width``
    for the ZMP margin).

    Attributes:
        modules: the spans in time order.
        gait: the gait the walk belongs to (sole size, name, K_H).
    """

    modules: tuple[ModuleSpan, ...]
    gait: Gait

    @property
    def steady(self) -> list[ModuleSpan]:
        """The steady modules."""
        return [m for m in self.modules if m.kind == "steady"]

    @property
    def duration(self) -> float:
        """End of the last module in [s]."""
        return self.modules[-1].t_end


def lipm_walk_for(
    gait: Gait,
    *,
    steps: int | None = None,
    com_height: float | None = None,
    double_support: float | None = None,
    zmp_inset: float = 0.0,
) -> LipmWalk:
    """The pendulum walk with a gait's speed, step, spacing, lift and first swing (docs/method.md §9).

    Args:
        gait: supplies ``speed``, ``step_length``, ``foot_spacing``, ``lift_height``,
            ``com_height`` (unless given), ``first_swing`` and ``steps`` (unless given).
        steps: steady modules (default: the gait's).
        com_height: ``z_c`` in [m] (default: the gait's).
        double_support: double-support share (default: the gait's lift start
            ``timing.lift.t_b / timing.module_duration``).
        zmp_inset: ZMP target moved toward the midline in [m].
    """
    p = gait.gait
    if double_support is None:
        double_support = gait.timing.lift.t_b / gait.timing.module_duration
    return solve_walk(
        p.speed,
        p.step_length,
        p.foot_spacing,
        p.com_height if com_height is None else com_height,
        p.steps if steps is None else int(steps),
        double_support=double_support,
        zmp_inset=zmp_inset,
        first_side=p.first_swing,
        lift_height=p.lift_height,
    )


def lipm_frames(lip: LipmWalk, rate: float = 100.0, *, settle: float = 1.0) -> Frames:
    """The pendulum walk's trajectories as pose frames (docs/method.md §2, 9).

    Frames run from ``t = 0`` (start of module 0) to the end of the final double support
    of the stop module plus ``settle`` seconds. ``com_x, com_y`` and their derivatives
    are the pendulum's closed form; ``swing_*`` the swing curve of the module (landed
    foot in the final double support); swing-foot and body angles are zero; the support
    foot is the module's, flat on the ground; ``com_z`` is the pendulum height.

    Args:
        lip: from :func:`~harmonic_gait.simplified.lipm.solve_walk` (straight walk).
        rate: frame rate in [Hz], > 0.
        settle: standing time after the final double support in [s], >= 0.

    Raises:
        ConfigError: on a non-positive rate or a negative settle time.
    """
    if not (math.isfinite(rate) and rate > 0.0):
        raise ConfigError("<library call>", "rate", rate, "expected a frame rate > 0 [Hz]")
    if not (math.isfinite(settle) and settle >= 0.0):
        raise ConfigError("<library call>", "settle", settle, "expected >= 0 [s]")
    fh = lip.footholds
    T_m = lip.module_duration
    t_end = fh.n_modules * T_m + lip.double_support * T_m + settle
    n = math.floor(t_end * rate + 1e-9) + 1
    t = np.arange(n) / rate
    module = lip.module_at(t)
    side = fh.swing_side[module].astype(np.int64)
    sol = lip.evaluate(t)
    sw = lip.swing(t)
    pose = np.zeros((n, N_COMPONENTS))
    vel = np.zeros((n, N_COMPONENTS))
    acc = np.zeros((n, N_COMPONENTS))
    for arr, s_arr, c_arr in (
        (pose, sw.position, sol.com),
        (vel, sw.velocity, sol.com_velocity),
        (acc, sw.acceleration, sol.com_acceleration),
    ):
        arr[:, INDEX["swing_x"] : INDEX["swing_z"] + 1] = s_arr
        arr[:, INDEX["com_x"]] = c_arr[:, 0]
        arr[:, INDEX["com_y"]] = c_arr[:, 1]
    support = np.zeros((n, 6))
    support[:, 0:2] = fh.support[module]
    return Frames(
        t=t,
        module=module.astype(np.int64),
        swing_side=side,
        pose=pose,
        velocity=vel,
        acceleration=acc,
        support=support,
        com_z=float(lip.com_height),
        meta={"gait": "zmp", "source": "lipm.solve_walk"},
    )


def lipm_schedule(lip: LipmWalk, gait: Gait, frames: Frames) -> ModuleSchedule:
    """Module spans of a pendulum walk (the stop module runs to the last frame)."""
    fh = lip.footholds
    T_m = lip.module_duration
    spans = []
    for m in range(fh.n_modules):
        t_end = (m + 1) * T_m if m < fh.n_modules - 1 else float(frames.t[-1])
        spans.append(ModuleSpan(m, fh.kind[m], m * T_m, t_end))
    return ModuleSchedule(modules=tuple(spans), gait=gait)


# -- one gait, one run -----------------------------------------------------------------


@dataclass
class ComparedGait:
    """One gait of a comparison and how it walked.

    Attributes:
        label: the name on the command line (``paper``, ``fitted``, a file name, ...).
        kind: ``"gait"`` (planned harmonic gait) or ``"zmp"`` (pendulum frames).
        gait: the gait (for ``zmp``: the base gait whose parameters the pendulum takes).
        result: the :class:`~harmonic_gait.sim.simulation.SimulationResult` (``None`` when
            the gait could not be simulated, see ``error``).
        error: one line when IK or planning failed (the gait is infeasible).
        fit_residuals: for ``fitted``: per component ``(RMS, max)`` in [m].
    """

    label: str
    kind: str
    gait: Gait
    result: Any = None
    error: str = ""
    fit_residuals: dict[str, tuple[float, float]] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        """The table row: criteria of docs/method.md §8 (NaN when unknown).

        ``peak_foot_moment_Nm`` and ``rms_foot_moment_Nm`` cover the whole walk (first
        lift-off to last touch-down, double support included), as the simulation's
        summary does; the single-support figures, the ZMP margin and the mean speed are
        those of the steady part.
        """
        r = self.result
        nan = math.nan
        out: dict[str, Any] = {"gait": self.label, "kind": self.kind, "name": self.gait.gait.name}
        if r is None:
            out.update(
                status="infeasible",
                fell=None,
                fall_time_s=None,
                peak_foot_moment_Nm=nan,
                rms_foot_moment_Nm=nan,
                single_support_peak_Nm=nan,
                single_support_rms_Nm=nan,
                zmp_margin_min_m=nan,
                mean_speed_mps=nan,
                steps_completed=0,
                error=self.error,
            )
            return out
        c = r.criteria
        out.update(
            status=r.status,
            fell=r.fell,
            fall_time_s=r.fall.time if r.fall else None,
            peak_foot_moment_Nm=c.peak_foot_moment,
            rms_foot_moment_Nm=c.rms_foot_moment,
            single_support_peak_Nm=c.single_support.peak,
            single_support_rms_Nm=c.single_support.rms,
            zmp_margin_min_m=c.zmp_margin_min,
            mean_speed_mps=c.mean_speed,
            steps_completed=c.steps_completed,
            error="",
        )
        return out


@dataclass
class ComparisonTable:
    """The outcome of :func:`compare_gaits`: one :class:`ComparedGait` per gait.

    Attributes:
        gaits: in the order asked for.
        robot: robot name.
        steps: steady steps of every walk.
    """

    gaits: list[ComparedGait]
    robot: str
    steps: int

    def rows(self) -> list[dict[str, Any]]:
        """One dict per gait (see :meth:`ComparedGait.row`)."""
        return [g.row() for g in self.gaits]

    def format(self) -> str:
        """The table as text: one column per gait."""
        rows = self.rows()
        lines_spec: list[tuple[str, str, str]] = [
            ("gait", "name", "{}"),
            ("status", "status", "{}"),
            ("fall at [s]", "fall_time_s", "{:.2f}"),
            ("steps completed", "steps_completed", "{}"),
            ("whole-walk peak [N m]", "peak_foot_moment_Nm", "{:.1f}"),
            ("whole-walk RMS [N m]", "rms_foot_moment_Nm", "{:.1f}"),
            ("single support peak [N m]", "single_support_peak_Nm", "{:.1f}"),
            ("single support RMS [N m]", "single_support_rms_Nm", "{:.1f}"),
            ("min ZMP margin [mm]", "zmp_margin_min_m", "{:.1f}"),
            ("mean speed [m/s]", "mean_speed_mps", "{:.4f}"),
        ]

        def cell(row: dict[str, Any], key: str, fmt: str) -> str:
            v = row.get(key)
            if v is None:
                return "-"
            if isinstance(v, float):
                if not math.isfinite(v):
                    return "-"
                if key == "zmp_margin_min_m":
                    v = 1e3 * v
            return fmt.format(v)

        header = ["", *(r["gait"] for r in rows)]
        body = [[label, *(cell(r, key, fmt) for r in rows)] for label, key, fmt in lines_spec]
        widths = [max(len(str(line[i])) for line in [header, *body]) for i in range(len(header))]
        text = [
            "  ".join(
                str(c).ljust(widths[i]) if i == 0 else str(c).rjust(widths[i])
                for i, c in enumerate(line)
            )
            for line in [header, *body]
        ]
        title = f"robot {self.robot}, {self.steps} steady steps (steady-part criteria, docs/method.md §8)"
        notes = [f"{g.label}: {g.error}" for g in self.gaits if g.error]
        return "\n".join([title, *text, *notes])

    def summary(self) -> dict[str, Any]:
        """JSON-ready: robot, steps, rows (NaN -> ``None``) and fit residuals."""
        rows = []
        for g, row in zip(self.gaits, self.rows(), strict=True):
            row = {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in row.items()
            }
            if g.fit_residuals:
                row["fit_residuals_m"] = {
                    k: {"rms": rms, "max": mx} for k, (rms, mx) in g.fit_residuals.items()
                }
            rows.append(row)
        return {"robot": self.robot, "steps": self.steps, "gaits": rows}

    def save(self, out: str | Path) -> list[Path]:
        """Write ``compare.json``, ``compare.csv`` and ``compare.png`` into ``out``."""
        out = Path(out)
        written = [
            write_text_atomic(out / "compare.json", json.dumps(self.summary(), indent=2) + "\n")
        ]
        rows = self.rows()
        keys = list(rows[0].keys()) if rows else []
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow(row)
        written.append(write_text_atomic(out / "compare.csv", buf.getvalue()))
        written.append(plot_comparison(self, out / "compare.png"))
        return written


if TYPE_CHECKING:  # the figure's type, beside the figure (matplotlib loads on use)
    from matplotlib.figure import Figure


def comparison_figure(table: ComparisonTable) -> Figure:
    """Horizontal foot moments of every gait on one figure: left foot, right foot panels.

    The moment ``sqrt(M_x^2 + M_y^2)`` of a foot in contact (docs/method.md §§7, 8),
    against walk time; gaps where the foot is in the air. A fall is a dashed line in the
    gait's colour.
    """
    from matplotlib.lines import Line2D

    from harmonic_gait.viz.plotting import LEGEND_FONTSIZE, new_figure

    fig, axes = new_figure(2, 1, figsize=(12, 7.5), sharex=True)
    handles: list[Any] = []
    for k, g in enumerate(table.gaits):
        r = g.result
        if r is None or not len(r.series):
            continue
        s = r.series
        m = s.horizontal_moment
        color = f"C{k}"
        name = f"{g.label} ({g.gait.gait.name})"
        handles.append(Line2D([], [], color=color, lw=0.7, label=name))
        for i, ax in enumerate(axes):
            y = np.where(s.contact[:, i], m[:, i], np.nan)
            ax.plot(s.t, y, color=color, lw=0.7)
            if r.fall is not None:
                ax.axvline(r.fall.time, color=color, ls="--", lw=0.8)
        if r.fall is not None:
            handles.append(
                Line2D(
                    [],
                    [],
                    color=color,
                    ls="--",
                    lw=0.8,
                    label=f"{g.label} fell, {r.fall.time:.2f} s",
                )
            )
    for ax, side in zip(axes, ("left", "right"), strict=True):
        ax.set_ylabel(f"{side} foot |M_xy| [N m]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(
        f"Foot moments on {table.robot}, {table.steps} steady steps; gaps: the foot is in the "
        "air (method §8)"
    )
    fig.legend(handles=handles, loc="outside right upper", fontsize=LEGEND_FONTSIZE, title="gait")
    return fig


def plot_comparison(table: ComparisonTable, path: str | Path) -> Path:
    """Write :func:`comparison_figure` to ``path`` (``.png`` or ``.svg``)."""
    from harmonic_gait.viz.plotting import save_figure

    return save_figure(comparison_figure(table), path)


# -- the comparison --------------------------------------------------------------------


def resolve_gait(spec: str | Path | Gait, base: Gait | None = None) -> tuple[str, Gait]:
    """A gait argument: a :class:`Gait`, a preset name, or a gait file.

    Raises:
        ConfigError: neither a preset nor an existing gait file (the special names
            ``fitted`` and ``zmp`` are handled by :func:`resolve_gaits`), or a gait file
            that does not parse or validate (naming the file and the field).
    """
    if isinstance(spec, Gait):
        return spec.gait.name, spec
    text = str(spec)
    if text in preset_names():
        return text, load_preset(text)
    path = Path(text)
    if path.is_file():
        return text, load_gait(path)
    raise ConfigError(
        "compare",
        "gait",
        text,
        f"no such preset or gait file; expected a gait file, a preset "
        f"({', '.join(preset_names())}) or one of {', '.join(SPECIAL_NAMES)}",
    )


@dataclass(frozen=True)
class GaitArgument:
    """One gait of a comparison, checked before any simulation runs.

    Attributes:
        label: the name on the command line (``paper``, ``fitted``, a file name, ...).
        kind: ``"gait"`` (a preset, a gait file or a :class:`Gait`), ``"fitted"`` or
            ``"zmp"`` (the special names, built from the base gait when they run).
        gait: the loaded gait for ``"gait"``, else ``None``.
    """

    label: str
    kind: Literal["gait", "fitted", "zmp"]
    gait: Gait | None = None


def resolve_gaits(specs: Sequence[str | Path | Gait]) -> list[GaitArgument]:
    """Check every gait argument of a comparison: presets exist, files exist and parse.

    Args:
        specs: as for :func:`compare_gaits`.

    Returns:
        One :class:`GaitArgument` per spec, in order.

    Raises:
        ConfigError: no gait, or the first argument that is neither a preset, a special
            name nor a valid gait file (one line listing the allowed names).
    """
    if not specs:
        raise ConfigError("<library call>", "specs", list(specs), "expected at least one gait")
    resolved = []
    for spec in specs:
        if not isinstance(spec, Gait) and str(spec) == "fitted":
            resolved.append(GaitArgument("fitted", "fitted"))
        elif not isinstance(spec, Gait) and str(spec) == "zmp":
            resolved.append(GaitArgument("zmp", "zmp"))
        else:
            label, gait = resolve_gait(spec)
            resolved.append(GaitArgument(label, "gait", gait))
    return resolved


def compare_gaits(
    specs: Sequence[str | Path | Gait],
    robot: Robot | str | Path | None = None,
    steps: int = 10,
    *,
    base: Gait | None = None,
    options: Any = None,
    fit_options: dict[str, Any] | None = None,
    log: Any = None,
) -> ComparisonTable:
    """Simulate several gaits on one robot and tabulate their criteria (docs/method.md §7–9).

    Args:
        specs: each a :class:`Gait`, a gait file, a preset name, ``"fitted"`` (the
            harmonic fit at the base gait's speed and step, CoM height from the robot)
            or ``"zmp"`` (the pendulum walk with the base gait's parameters and the
            robot's CoM height, as frames, not fitted).
        robot: a loaded robot, a robot file, or ``None`` for the laboratory biped.
        steps: steady steps of every walk.
        base: the gait ``fitted`` and ``zmp`` take their parameters from (default: the
            ``paper`` preset).
        options: :class:`~harmonic_gait.sim.simulation.SimOptions` for every run.
        fit_options: keyword arguments of :func:`~harmonic_gait.simplified.fit.fit_gait`.
        log: optional ``callable(str)`` told about each gait as it runs.

    Returns:
        The :class:`ComparisonTable`; a gait that IK cannot follow is kept with its error
        (infeasible, docs/method.md §8) instead of stopping the comparison.

    Raises:
        ConfigError: an unknown gait argument or a gait file that does not load (every
            argument is checked, :func:`resolve_gaits`, before the first simulation),
            fewer than one gait, negative steps.
    """
    from harmonic_gait.robot.ik import WholeBodyIK
    from harmonic_gait.sim.simulation import SimOptions, simulate_trajectory, simulate_walk
    from harmonic_gait.simplified.fit import fit_gait

    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ConfigError("<library call>", "steps", steps, "expected an integer >= 0")
    arguments = resolve_gaits(specs)
    rob = robot if isinstance(robot, Robot) else load_robot(robot)
    opts = options or SimOptions()
    base = base if base is not None else load_preset("paper")
    say = log or (lambda _msg: None)
    entries: list[ComparedGait] = []
    for argument in arguments:
        label = argument.label
        say(f"{label}: ...")
        entry: ComparedGait
        try:
            if argument.kind == "zmp":
                gait = base.with_overrides(
                    {
                        "com_height": rob.com_height,
                        "steps": steps,
                        "name": f"lipm-v{base.gait.speed:g}-L{base.gait.step_length:g}",
                    }
                )
                lip = lipm_walk_for(gait, steps=steps)
                frames = lipm_frames(lip, opts.rate or gait.gait.rate)
                schedule = lipm_schedule(lip, gait, frames)
                entry = ComparedGait(label, "zmp", gait)
                traj = WholeBodyIK(rob).solve_frames(frames, gait.gait.k_h)
                entry.result = simulate_trajectory(
                    traj,
                    rob,
                    frames=frames,
                    walk=schedule,
                    options=opts,
                )
                entry.result.gait = "zmp (pendulum)"
            else:
                fit_res: dict[str, tuple[float, float]] = {}
                if argument.gait is None:  # fitted
                    fit = fit_gait(base, robot=rob, **(fit_options or {}))
                    gait = fit.gait
                    fit_res = {k: (r.rms, r.max) for k, r in fit.residuals.items()}
                else:
                    gait = argument.gait
                entry = ComparedGait(label, "gait", gait, fit_residuals=fit_res)
                entry.result = simulate_walk(gait, rob, steps=steps, options=opts)
        except HarmonicGaitError as exc:
            kind = "zmp" if argument.kind == "zmp" else "gait"
            entry = ComparedGait(label, kind, base, error=str(exc))
        entries.append(entry)
        r = entry.result
        if r is not None:
            say(
                f"{label}: {r.status}, peak {r.criteria.peak_foot_moment:.1f} N m, "
                f"RMS {r.criteria.rms_foot_moment:.1f} N m"
            )
        else:
            say(f"{label}: infeasible: {entry.error}")
    return ComparisonTable(gaits=entries, robot=rob.name, steps=steps)


__all__ = [
    "SPECIAL_NAMES",
    "ComparedGait",
    "ComparisonTable",
    "GaitArgument",
    "ModuleSchedule",
    "ModuleSpan",
    "compare_gaits",
    "lipm_frames",
    "lipm_schedule",
    "lipm_walk_for",
    "plot_comparison",
    "resolve_gait",
    "resolve_gaits",
]
