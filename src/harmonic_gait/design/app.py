"""The designer's page: a thin viser face over :class:`~harmonic_gait.design.session.DesignSession`.

viser serves a 3-D scene (three.js) and GUI controls, both written in Python, to a
browser over one websocket. The page has:

* the ``[gait]`` keys as sliders with a number field (units in the labels, the allowed
  range in the hints), every ``[timing]`` window's ``t_b``/``T`` grouped by the component
  it moves, the ``[[element]]`` entries with ``t_b``/``T``/``H`` (add and remove);
* the measured Table-1 figures, as ``hgait info`` prints them;
* the robot drawn from its MuJoCo model replaying the IK'd walk (time slider, play),
  with the footprints, the planned CoM path and the planned ZMP on the floor;
* the pose components over time (paper Fig. 9) and the timing diagram (Fig. 7);
* Simulate (the detailed model in the background, with progress, fall status, foot
  moments, the CoP over the footprints and the simulated robot beside the planned one);
* Save and Load of gait files.

An edit that fails shows the CLI's one-line message on the page; the previous good gait
stays shown. Edits are applied by one worker thread, the latest value of each key winning,
so that dragging a slider never queues up stale work.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray

from harmonic_gait.design.session import (
    DesignSession,
    DesignView,
    ParameterSpec,
    SimulationJob,
    body_poses,
    component_unit,
    element_parameters,
    gait_parameters,
    get_path,
    timing_parameters,
    window_components,
)
from harmonic_gait.design.shapes import robot_shapes
from harmonic_gait.exceptions import HarmonicGaitError
from harmonic_gait.gait.pose import COMPONENTS
from harmonic_gait.viz.plotting import COM_COLOR, LEFT_COLOR, RIGHT_COLOR

PANELS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("forward", "m", ("swing_x", "com_x")),
    ("lateral", "m", ("swing_y", "com_y")),
    ("height", "m", ("swing_z",)),
    ("angles", "rad", ("swing_yaw", "body_roll", "body_pitch", "body_yaw")),
)
"""Pose-component plots (cf. paper Fig. 9): title, unit, components."""

_STROKES = ("#1f77b4", "#000000", "#2ca02c", "#d62728")
_SIM_OFFSET = np.array([0.0, -1.5, 0.0])
"""Where the simulated robot stands beside the planned one, [m] (world)."""
_FLOOR_Z = 0.002
"""Height of the floor drawings above the floor, [m] (so that they are not hidden)."""

_TIME_AXIS = {"x": uplot.Scale(time=False)}
"""The plots' x axis is time in seconds, not a date."""

# viser's ``value`` properties have setters that mypy does not see (the setter is not
# defined right after the getter), hence ``type: ignore[misc]`` on assignments.

SLIDER_SPANS: dict[str, float] = {"steps": 40.0, "rate": 1000.0}
"""Largest slider value of keys whose allowed range is far wider than useful."""


def _rgb(color: str) -> tuple[int, int, int]:
    from matplotlib.colors import to_rgb

    r, g, b = to_rgb(color)
    return round(255 * r), round(255 * g), round(255 * b)


def _segments(path: NDArray[np.float64], z: float) -> NDArray[np.float64]:
    """A polyline ``(n, 2)`` as ``(n - 1, 2, 3)`` line segments at height ``z``."""
    pts = np.column_stack([path, np.full(len(path), z)])
    return np.stack([pts[:-1], pts[1:]], axis=1)


def _footprint_segments(
    footholds: NDArray[np.float64], length: float, width: float
) -> NDArray[np.float64]:
    """Outline of every foothold rectangle as line segments ``(4k, 2, 3)``."""
    corners = 0.5 * np.array(
        [[length, width], [-length, width], [-length, -width], [length, -width]]
    )
    segments = []
    for _, x, y, yaw in footholds:
        c, s = np.cos(yaw), np.sin(yaw)
        pts = corners @ np.array([[c, s], [-s, c]]) + (x, y)
        ring = np.column_stack([pts, np.full(4, _FLOOR_Z)])
        segments.append(np.stack([ring, np.roll(ring, -1, axis=0)], axis=1))
    return np.concatenate(segments) if segments else np.zeros((0, 2, 3))


class RobotDrawing:
    """The robot's geoms in the scene under ``root``, posed by a ``qpos``."""

    def __init__(
        self,
        server: viser.ViserServer,
        session: DesignSession,
        root: str,
        *,
        tint: tuple[int, int, int] | None = None,
        position: NDArray[np.float64] | None = None,
    ) -> None:
        model = session.robot.model
        self.model = model
        self.data = session.robot.make_data()
        server.scene.add_frame(
            root, show_axes=False, position=position if position is not None else (0, 0, 0)
        )
        self.bodies: dict[int, Any] = {}
        for k, shape in enumerate(robot_shapes(model)):
            if shape.body not in self.bodies:
                self.bodies[shape.body] = server.scene.add_frame(
                    f"{root}/body{shape.body}", show_axes=False
                )
            server.scene.add_mesh_simple(
                f"{root}/body{shape.body}/geom{k}",
                shape.vertices,
                shape.faces,
                color=tint or shape.rgb,
                position=shape.position,
                wxyz=shape.quaternion,
            )

    def pose(self, qpos: NDArray[np.float64]) -> None:
        """Move every body to its pose at ``qpos``."""
        xpos, xquat = body_poses(self.model, self.data, qpos)
        for body, handle in self.bodies.items():
            handle.position = xpos[body]
            handle.wxyz = xquat[body]


class DesignApp:
    """The page (module docstring), served on ``host:port`` while the object lives.

    Args:
        session: the designer's state.
        host, port: where to listen.
        gait_path: the file Save writes and Load reads by default.
    """

    def __init__(
        self,
        session: DesignSession,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        gait_path: str | Path = "design.toml",
    ) -> None:
        self.session = session
        self.server = viser.ViserServer(host=host, port=port, label="hgait design", verbose=False)
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self._pending: dict[str, Any] = {}
        self._pending_lock = threading.Lock()
        self._wake = threading.Event()
        self._edit_lock = threading.Lock()
        self._closing = threading.Event()
        self._syncing = False
        self._controls: dict[str, Any] = {}
        self._element_handles: list[Any] = []
        gui = self.server.gui
        gui.add_markdown("**hgait design**: a gait of piecewise harmonic elements (method §1-§4)")
        self.status = gui.add_markdown("ready")
        with gui.add_folder("Table 1 (measured, as hgait info)"):
            self.table = gui.add_markdown("")
        with gui.add_folder("Replay"):
            self.time = gui.add_slider("time [s]", 0.0, 1.0, 0.1, 0.0)
            self.play = gui.add_checkbox("play", False)
        with gui.add_folder("Pose components (cf. paper Fig. 9)"):
            self.plots = [self._add_plot(title, unit, names) for title, unit, names in PANELS]
        with gui.add_folder("Timing (cf. paper Fig. 7)"):
            self.timing_plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2)),
                (uplot.Series(label="t [s]"), uplot.Series(label="")),
                title="elements of one module",
                aspect=1.4,
                legend=uplot.Legend(show=False),
                scales=_TIME_AXIS,
            )
            self.timing_table = gui.add_markdown("")
        with gui.add_folder("[gait]"):
            for spec in gait_parameters():
                self._add_slider(spec)
        self._timing_folder = gui.add_folder("[timing] windows by component")
        self._build_timing_controls()
        self._element_folder = gui.add_folder("[[element]] layered elements")
        with gui.add_folder("Simulate (detailed model, method §7)"):
            self.simulate = gui.add_button("Simulate")
            self.progress = gui.add_progress_bar(0.0)
            self.sim_status = gui.add_markdown("not simulated")
            self.moment_plot = gui.add_uplot(
                (np.zeros(2), np.zeros(2), np.zeros(2)),
                (
                    uplot.Series(label="t [s]"),
                    uplot.Series(label="left |M_xy| [N m]", stroke=LEFT_COLOR, width=1),
                    uplot.Series(label="right |M_xy| [N m]", stroke=RIGHT_COLOR, width=1),
                ),
                title="foot moments (simulated)",
                aspect=2.0,
                scales=_TIME_AXIS,
            )
        with gui.add_folder("File"):
            self.path = gui.add_text("gait file", str(gait_path))
            self.save = gui.add_button("Save")
            self.load = gui.add_button("Load")
            self.file_status = gui.add_markdown("")
        self.simulate.on_click(lambda _: self._start_simulation())
        self.save.on_click(lambda _: self._save())
        self.load.on_click(lambda _: self._load())
        self.time.on_update(lambda _: self._show_time())

        scene = self.server.scene
        scene.add_grid("/grid", width=20.0, height=20.0, cell_size=0.5, position=(5.0, 0.0, 0.0))
        self.planned = RobotDrawing(self.server, session, "/planned")
        self.server.initial_camera.position = (2.0, -4.5, 2.2)
        self.server.initial_camera.look_at = (1.0, 0.0, 0.8)
        self.simulated: RobotDrawing | None = None
        self._sim_qpos: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._show(session.view, rebuild_elements=True)
        self._threads = [
            threading.Thread(target=self._edit_worker, daemon=True),
            threading.Thread(target=self._player, daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    # -- construction --------------------------------------------------------------------

    def _add_plot(self, title: str, unit: str, names: tuple[str, ...]) -> Any:
        series = [uplot.Series(label="t [s]")]
        series += [
            uplot.Series(label=name, stroke=_STROKES[k % len(_STROKES)], width=1.5)
            for k, name in enumerate(names)
        ]
        data = tuple(np.zeros(2) for _ in range(len(names) + 1))
        return self.server.gui.add_uplot(
            data, tuple(series), title=f"{title} [{unit}]", aspect=2.2, scales=_TIME_AXIS
        )

    def _add_slider(self, spec: ParameterSpec) -> None:
        name = spec.key.split(".")[-1]
        value = float(get_path(self.session.gait, spec.key))
        lo = spec.minimum + (spec.step if spec.exclusive_minimum else 0.0)
        hi = min(spec.maximum, SLIDER_SPANS.get(name, spec.maximum))
        handle = self.server.gui.add_slider(
            spec.label, lo, hi, spec.step, value, hint=f"{spec.key}: allowed {spec.allowed}"
        )
        self._bind(handle, spec)

    def _add_number(self, spec: ParameterSpec) -> Any:
        value = float(get_path(self.session.gait, spec.key))
        handle = self.server.gui.add_number(
            spec.label,
            value,
            min=spec.minimum,
            max=spec.maximum,
            step=spec.step / 10,
            hint=f"{spec.key}: allowed {spec.allowed}",
        )
        self._bind(handle, spec)
        return handle

    def _bind(self, handle: Any, spec: ParameterSpec) -> None:
        self._controls[spec.key] = handle

        def changed(_: Any) -> None:
            if not self._syncing:
                value = int(handle.value) if spec.integer else float(handle.value)
                self._request({spec.key: value})

        handle.on_update(changed)

    def _build_timing_controls(self) -> None:
        gui = self.server.gui
        specs = {spec.key: spec for spec in timing_parameters()}
        with self._timing_folder:
            for key in ("timing.module_duration", "timing.lower_fast_fraction"):
                self._add_number(specs[key])
            groups: dict[str, list[str]] = {}
            for window, components in window_components(self.session.view.walk).items():
                groups.setdefault(", ".join(components) or "unused in this walk", []).append(
                    window
                )
            for group, windows in groups.items():
                with gui.add_folder(group, expand_by_default=False):
                    for window in windows:
                        for part in ("t_b", "T"):
                            self._add_number(specs[f"timing.{window}.{part}"])

    def _rebuild_elements(self, view: DesignView) -> None:
        for handle in self._element_handles:
            handle.remove()
        self._element_handles = []
        for key in [k for k in self._controls if k.startswith("element.")]:
            del self._controls[key]
        gui = self.server.gui
        with self._element_folder:
            for index, element in enumerate(view.gait.element):
                folder = gui.add_folder(f"element {index}: {element.name} ({element.component})")
                self._element_handles.append(folder)
                with folder:
                    for spec in element_parameters(index, element.component):
                        self._add_number(spec)
                    remove = gui.add_button(f"remove element {index}")
                    remove.on_click(self._remover(index))
            self._element_handles.append(gui.add_markdown("add an element on a component:"))
            choice = gui.add_dropdown("component", COMPONENTS, initial_value="body_pitch")
            add = gui.add_button("Add element")
            add.on_click(lambda _: self._guarded(lambda: self.session.add_element(choice.value)))
            self._element_handles += [choice, add]

    def _remover(self, index: int) -> Callable[[Any], None]:
        def remove(_: Any) -> None:
            self._guarded(lambda: self.session.remove_element(index))

        return remove

    # -- edits ---------------------------------------------------------------------------

    def _request(self, change: dict[str, Any]) -> None:
        with self._pending_lock:
            self._pending.update(change)
        self._wake.set()

    def _edit_worker(self) -> None:
        while not self._closing.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            with self._pending_lock:
                changes, self._pending = self._pending, {}
            if changes:
                self._apply(changes)

    def _apply(self, changes: dict[str, Any]) -> None:
        self._guarded(lambda: self.session.apply(changes))

    def _guarded(self, action: Callable[[], DesignView]) -> None:
        """Run an edit; show the new view, or the CLI's message and the old view.

        Edits from the worker and from buttons (add, remove) run one at a time.
        """
        with self._edit_lock:
            count = len(self.session.gait.element)
            try:
                view = action()
            except HarmonicGaitError as exc:
                self.status.content = f"**error:** {exc}"
                self._sync_controls(self.session.view)
                return
            modules = len(view.walk.modules)
            self.status.content = f"ok: gait '{view.gait.gait.name}', {modules} modules"
            self._show(view, rebuild_elements=len(view.gait.element) != count)

    # -- showing a view ------------------------------------------------------------------

    def _show(self, view: DesignView, *, rebuild_elements: bool = False) -> None:
        with self.server.atomic():
            self.table.content = f"```\n{view.table}\n```"
            for plot, (_, _, names) in zip(self.plots, PANELS, strict=True):
                plot.data = (view.series("t"), *(view.series(n) for n in names))
            p = view.gait.gait
            scene = self.server.scene
            scene.add_line_segments(
                "/floor/footprints",
                _footprint_segments(view.footholds, p.foot_length, p.foot_width),
                colors=_rgb("tab:gray"),
                thickness=3.0,
                thickness_units="screen",
            )
            scene.add_line_segments(
                "/floor/com",
                _segments(view.com_path, _FLOOR_Z),
                colors=_rgb(COM_COLOR),
                thickness=2.0,
                thickness_units="screen",
            )
            scene.add_line_segments(
                "/floor/zmp",
                _segments(view.zmp_path, _FLOOR_Z),
                colors=_rgb("tab:green"),
                thickness=2.0,
                thickness_units="screen",
            )
            end = float(view.replay.t[-1])
            self.time.max = end
            self.time.value = min(float(self.time.value), end)  # type: ignore[misc]
            self._show_timing(view)
        if rebuild_elements:
            self._rebuild_elements(view)
        self._sync_controls(view)
        self._show_time()

    def _show_timing(self, view: DesignView) -> None:
        """The timing diagram: one row per element, a pulse over its window."""
        m = view.timing_module
        tau = np.linspace(0.0, m.duration, 1001)
        rows = [
            (0.7 * ((tau >= e.t_b) & (tau <= e.t_b + e.T)) - k).astype(np.float64)
            for k, e in enumerate(view.timing)
        ]
        series = [uplot.Series(label="t in module [s]")]
        series += [
            uplot.Series(
                label=f"{e.name} ({e.component})", stroke=_STROKES[k % len(_STROKES)], width=2
            )
            for k, e in enumerate(view.timing)
        ]
        side = "left" if m.swing_side > 0 else "right"
        self.timing_plot.series = tuple(series)
        self.timing_plot.data = (tau, *rows)
        self.timing_plot.title = (
            f"module {m.index} ({m.kind}, {side} foot swings), {m.duration:.4g} s"
        )
        lines = ["| element | component | t_b [s] | T [s] | H |", "|---|---|---|---|---|"]
        lines += [
            f"| {e.name} | {e.component} | {e.t_b:.4g} | {e.T:.4g} | {e.H:+.4g} {component_unit(e.component)} |"
            for e in sorted(view.timing, key=lambda e: COMPONENTS.index(e.component))
        ]
        self.timing_table.content = "\n".join(lines)

    def _sync_controls(self, view: DesignView) -> None:
        self._syncing = True
        try:
            for key, handle in self._controls.items():
                value = get_path(view.gait, key)
                if handle.value != value:
                    handle.value = value
        finally:
            self._syncing = False

    def _show_time(self) -> None:
        replay = self.session.view.replay
        t = float(self.time.value)
        i = int(np.clip(np.searchsorted(replay.t, t), 0, len(replay.t) - 1))
        self.planned.pose(replay.qpos[i])
        if self.simulated is not None and self._sim_qpos is not None:
            times, qpos = self._sim_qpos
            j = int(np.clip(np.searchsorted(times, t), 0, len(times) - 1))
            self.simulated.pose(qpos[j])

    def _player(self) -> None:
        period = 1.0 / 10.0
        while not self._closing.wait(period):
            if self.play.value:
                t = float(self.time.value) + period
                self.time.value = 0.0 if t > self.time.max else t  # type: ignore[misc]
                self._show_time()

    # -- simulation ----------------------------------------------------------------------

    def _start_simulation(self) -> None:
        job = self.session.start_simulation()
        self.simulate.disabled = True
        threading.Thread(target=self._watch, args=(job,), daemon=True).start()

    def _watch(self, job: SimulationJob) -> None:
        while not job.wait(0.25):
            self.progress.value = 100.0 * job.progress  # type: ignore[misc]
            self.sim_status.content = f"simulating: {job.status}"
        self.progress.value = 100.0  # type: ignore[misc]
        self.simulate.disabled = False
        self.sim_status.content = f"simulation: {job.status}"
        result = job.result
        if result is None:
            return
        s = result.series
        keep = np.arange(0, len(s), max(1, len(s) // 3000))
        moment = np.where(s.contact, s.horizontal_moment, np.nan)[keep]
        self.moment_plot.data = (s.t[keep], moment[:, 0], moment[:, 1])
        cop = s.cop_world[keep].reshape(-1, 2)
        cop = cop[np.all(np.isfinite(cop), axis=1)]
        self.server.scene.add_point_cloud(
            "/floor/cop",
            np.column_stack([cop, np.full(len(cop), 2 * _FLOOR_Z)]),
            colors=_rgb("tab:orange"),
            point_size=0.01,
        )
        if self.simulated is None:
            self.simulated = RobotDrawing(
                self.server, self.session, "/simulated", tint=(230, 150, 60), position=_SIM_OFFSET
            )
        self._sim_qpos = (s.t, s.qpos)
        self._show_time()

    # -- files ---------------------------------------------------------------------------

    def _save(self) -> None:
        try:
            path = self.session.save(self.path.value)
        except HarmonicGaitError as exc:
            self.file_status.content = f"**error:** {exc}"
            return
        self.file_status.content = f"wrote {path}"

    def _load(self) -> None:
        path = Path(self.path.value)
        with self._edit_lock:
            try:
                view = self.session.load(path)
            except HarmonicGaitError as exc:
                self.file_status.content = f"**error:** {exc}"
                return
            self.file_status.content = f"loaded {path}"
            self.status.content = f"ok: gait '{view.gait.gait.name}' from {path}"
            self._show(view, rebuild_elements=True)

    # -- lifetime ------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the worker threads and the server."""
        self._closing.set()
        self._wake.set()
        self.server.stop()

    def serve_forever(self) -> None:
        """Serve until interrupted (Ctrl-C), then close."""
        try:
            while not self._closing.wait(1.0):
                pass
        finally:
            self.close()
