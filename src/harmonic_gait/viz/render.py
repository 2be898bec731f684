"""Looking at a walk: offscreen MuJoCo rendering of a ``qpos`` sequence (issue 3, item 6).

Generic over the robot model: anything with a floating base renders, whether the
``qpos`` comes from the kinematic replay of an IK trajectory (:func:`kinematic_replay`)
or from a simulation.

* :func:`build_scene` adds what a bare robot model lacks to be looked at -- a checker
  floor, a directional light, a sky -- through :class:`mujoco.MjSpec`, without changing
  the ``qpos`` layout.
* :class:`SceneRenderer` owns a :class:`mujoco.Renderer` (a context manager: it is closed
  on exit) and renders one ``qpos`` to an RGB image, from a camera that follows the robot
  (:class:`CameraSpec`), with optional footprint and CoM markers (:class:`Markers`).
* :func:`render_video` resamples a ``qpos`` sequence to the video frame rate and encodes
  an H.264 MP4; :func:`render_stills` writes PNG stills at chosen times, one per time or
  one contact sheet.

Rendering is headless: ``MUJOCO_GL`` defaults to ``egl`` (set it to ``osmesa`` where no
EGL is available). On a CPU (Mesa) renderer shadows and reflections cost most of the
frame time; they are off by default (:attr:`CameraSpec.shadows`,
:attr:`CameraSpec.reflections`).

Camera geometry: :mod:`harmonic_gait.viz.camera`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Final

os.environ.setdefault("MUJOCO_GL", "egl")

# MUJOCO_GL must be set before mujoco is first imported (see _requested_gl_context)
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.io import VIDEO_SUFFIXES, atomic_path
from harmonic_gait.viz.camera import CAMERA_PRESETS, CameraSpec

if TYPE_CHECKING:
    from harmonic_gait.gait.walk import Walk
    from harmonic_gait.robot.ik import JointTrajectory
    from harmonic_gait.robot.robotfile import Robot

_SOURCE: Final = "<library call>"
_TIME_TOL: Final = 1e-9

ProgressCallback = Callable[[int, int], None]
"""``progress(done, total)``: called after each rendered frame."""


# ---------------------------------------------------------------------------------------
# camera and markers
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Markers:
    """Extra things drawn in the scene (not part of the model).

    Attributes:
        footprints: footholds, rows ``[side, x, y, yaw]`` (side +1 left, -1 right; world
            frame, [m], [rad]), shape (k, 4), e.g. :meth:`Walk.footholds`; drawn as flat
            translucent rectangles on the floor (left blue, right red).
        footprint_size: sole length and width in [m] (the gait's ``foot_length``,
            ``foot_width``); needed with ``footprints``.
        com: draw the whole-robot CoM (a green ball), its ground projection (a disc) and
            the plumb line between them.
    """

    footprints: NDArray[np.float64] | None = None
    footprint_size: tuple[float, float] | None = None
    com: bool = False

    def __post_init__(self) -> None:
        if self.footprints is not None:
            fp = np.asarray(self.footprints, dtype=float)
            if fp.ndim != 2 or fp.shape[1] != 4 or not np.all(np.isfinite(fp)):
                raise ConfigError(
                    _SOURCE,
                    "markers.footprints",
                    f"shape {fp.shape}",
                    "finite rows [side, x, y, yaw], shape (k, 4)",
                )
            object.__setattr__(self, "footprints", fp)
        if self.footprint_size is None:
            if self.footprints is not None:
                raise ConfigError(
                    _SOURCE,
                    "markers.footprint_size",
                    None,
                    "the sole length and width in [m] to draw the footprints with",
                )
            return
        length, width = self.footprint_size
        if not (length > 0 and width > 0):
            raise ConfigError(
                _SOURCE, "markers.footprint_size", self.footprint_size, "two lengths > 0 m"
            )


_LEFT_RGBA: Final = np.array([0.15, 0.35, 0.95, 0.55], dtype=np.float32)
_RIGHT_RGBA: Final = np.array([0.95, 0.2, 0.15, 0.55], dtype=np.float32)
_COM_RGBA: Final = np.array([0.1, 0.8, 0.2, 1.0], dtype=np.float32)
_FLOOR_RGBA: Final = np.array([0.75, 0.75, 0.73, 1.0], dtype=np.float32)


# ---------------------------------------------------------------------------------------
# the scene
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """A compiled model ready to render.

    Attributes:
        model: the model with floor, light and sky added where they were missing.
        base_body_id: body whose subtree CoM the camera tracks (the floating base).
        added: what :func:`build_scene` added (``"floor"``, ``"light"``, ``"skybox"``).
        floor_in_scene: the model has no floor and could not be edited (a compiled
            :class:`mujoco.MjModel` was given): the renderer draws a plain floor itself.
        light_in_scene: likewise for a model without lights: the renderer adds a
            directional light to each frame.
    """

    model: mujoco.MjModel
    base_body_id: int
    added: tuple[str, ...] = ()
    floor_in_scene: bool = False
    light_in_scene: bool = False


def _free_base_body(model: mujoco.MjModel) -> int:
    """The body of the first free joint (the floating base), else the first root body."""
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            return int(model.jnt_bodyid[j])
    for b in range(1, model.nbody):
        if model.body_parentid[b] == 0:
            return b
    return 0


def _model_has_floor(model: mujoco.MjModel) -> bool:
    planes = (model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) | (
        model.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD
    )
    return bool(np.any(planes & (model.geom_bodyid == 0)))


def _model_has_skybox(model: mujoco.MjModel) -> bool:
    return bool(np.any(model.tex_type == mujoco.mjtTexture.mjTEXTURE_SKYBOX))


def _add_scene_elements(spec: mujoco.MjSpec, *, floor: bool, light: bool, sky: bool) -> None:
    if sky:
        spec.add_texture(
            name="hg_sky",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=[0.62, 0.76, 0.9],
            rgb2=[0.95, 0.96, 0.98],
            width=256,
            height=1536,
        )
    if floor:
        spec.add_texture(
            name="hg_checker",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.82, 0.82, 0.8],
            rgb2=[0.66, 0.66, 0.64],
            width=512,
            height=512,
        )
        mat = spec.add_material(name="hg_floor", texrepeat=[1.0, 1.0], texuniform=True)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "hg_checker"
        spec.worldbody.add_geom(
            name="hg_floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 0.05],  # infinite plane; 1 m checker squares (texuniform)
            material="hg_floor",
            contype=0,
            conaffinity=0,
        )
    if light:
        spec.worldbody.add_light(
            name="hg_sun",
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            pos=[0.0, 0.0, 10.0],
            dir=[-0.5, 0.3, -1.0],
            diffuse=[0.5, 0.5, 0.5],
            specular=[0.1, 0.1, 0.1],
            castshadow=False,
        )
        # the headlight adds to the sun: dim it so that lit faces do not saturate
        spec.visual.headlight.diffuse = [0.3, 0.3, 0.3]
        spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
        spec.visual.headlight.specular = [0.0, 0.0, 0.0]


def build_scene(
    source: Robot | mujoco.MjSpec | mujoco.MjModel,
    *,
    width: int = 640,
    height: int = 480,
    fovy: float = 45.0,
) -> Scene:
    """A model of ``source`` with a floor, a light and a sky added where missing.

    A :class:`~harmonic_gait.robot.robotfile.Robot` or a :class:`mujoco.MjSpec` is copied, edited
    and compiled; the additions are static world elements, so ``nq`` and the meaning of
    ``qpos`` do not change. A compiled :class:`mujoco.MjModel` cannot be edited: it is used
    as it is (a copy), and when it has no floor the renderer draws a plain one.

    Args:
        source: the robot, its spec or a compiled model.
        width, height: image size in [px] (the offscreen buffer is sized to fit).
        fovy: vertical field of view of the free camera in [deg].

    Raises:
        HarmonicGaitError: the edited spec does not compile or changed ``nq``.
    """
    from harmonic_gait.robot.robotfile import Robot

    base_body: int | None = None
    if isinstance(source, Robot):
        base_body = source.base_body_id
        spec = source.spec
    elif isinstance(source, mujoco.MjSpec):
        spec = source
    elif isinstance(source, mujoco.MjModel):
        spec = None
    else:
        raise ConfigError(
            _SOURCE,
            "model",
            type(source).__name__,
            "a harmonic_gait.robot.robotfile.Robot, a mujoco.MjSpec or a mujoco.MjModel",
        )
    added: list[str] = []
    floor_in_scene = light_in_scene = False
    if spec is None:
        assert isinstance(source, mujoco.MjModel)
        model = _copy_model(source)
        floor_in_scene = not _model_has_floor(model)
        light_in_scene = model.nlight == 0
    else:
        spec = spec.copy()
        # URDF models compile with discardvisual on, which would drop the visual-only floor
        # and the unreferenced sky texture added here
        spec.compiler.discardvisual = False
        reference = spec.copy().compile()
        want = {
            "floor": not _model_has_floor(reference),
            "light": reference.nlight == 0,
            "skybox": not _model_has_skybox(reference),
        }
        added = [k for k, v in want.items() if v]
        _add_scene_elements(spec, floor=want["floor"], light=want["light"], sky=want["skybox"])
        try:
            model = spec.compile()
        except Exception as exc:  # mujoco raises ValueError with a multi-line text
            msg = " ".join(str(exc).split())
            raise HarmonicGaitError(f"cannot compile the scene model: {msg}") from None
        if model.nq != reference.nq:
            raise HarmonicGaitError(
                f"adding the scene changed nq from {reference.nq} to {model.nq}; "
                "this is a bug in harmonic_gait.viz.render"
            )
    vis = model.vis.global_
    vis.offwidth = max(int(vis.offwidth), int(width))
    vis.offheight = max(int(vis.offheight), int(height))
    vis.fovy = float(fovy)
    model.vis.quality.shadowsize = 1024
    return Scene(
        model=model,
        base_body_id=_free_base_body(model) if base_body is None else base_body,
        added=tuple(added),
        floor_in_scene=floor_in_scene,
        light_in_scene=light_in_scene,
    )


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.copy(model)


# ---------------------------------------------------------------------------------------
# rendering one frame
# ---------------------------------------------------------------------------------------


def _requested_gl_context() -> type | None:
    """The GL context class ``MUJOCO_GL`` asks for now, if MuJoCo picked another one.

    MuJoCo chooses its OpenGL backend once, when ``mujoco`` is first imported. When
    another module imported it before this one set ``MUJOCO_GL`` (the default ``egl``),
    MuJoCo holds the GLFW backend, which needs a display. This returns the backend the
    environment asks for now, or ``None`` when MuJoCo's own choice already matches.
    """
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # pragma: no cover - older MuJoCo layouts
        return None
    wanted = os.environ.get("MUJOCO_GL", "").lower().strip()
    chosen = str(getattr(gl_context, "_MUJOCO_GL", wanted))
    if wanted == chosen or wanted not in ("egl", "osmesa"):
        return None
    if wanted == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    return GLContext


def _make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A :class:`mujoco.Renderer` on the OpenGL backend that ``MUJOCO_GL`` names.

    See :func:`_requested_gl_context`: if MuJoCo was imported before ``MUJOCO_GL`` was
    set, its backend is swapped for the requested one while this renderer creates its
    context (the renderer keeps the context it made; the swap is undone at once).
    """
    context = _requested_gl_context()
    if context is None:
        return mujoco.Renderer(model, height=height, width=width)
    from mujoco.rendering.classic import gl_context

    previous = gl_context.GLContext
    gl_context.GLContext = context
    try:
        return mujoco.Renderer(model, height=height, width=width)
    finally:
        gl_context.GLContext = previous


def _check_size(width: int, height: int) -> tuple[int, int]:
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, int | np.integer) or not 16 <= int(v) <= 8192:
            raise ConfigError(_SOURCE, name, v, "an integer number of pixels in [16, 8192]")
    return int(width), int(height)


class SceneRenderer:
    """Renders ``qpos`` of a robot to RGB images; owns a :class:`mujoco.Renderer`.

    Use it as a context manager (or call :meth:`close`)::

        with SceneRenderer(robot, camera=CameraSpec.preset("side")) as r:
            image = r.render(robot.nominal_qpos)      # (height, width, 3) uint8

    Args:
        source: the robot, its spec or a compiled model (see :func:`build_scene`).
        width, height: image size in [px].
        camera: the camera (default :class:`CameraSpec` ``()``: three-quarter view).
        markers: footprints and CoM marker to draw (default: none).

    Raises:
        ConfigError: a bad size or camera.
        HarmonicGaitError: no OpenGL context could be created (set ``MUJOCO_GL``).
    """

    def __init__(
        self,
        source: Robot | mujoco.MjSpec | mujoco.MjModel,
        *,
        width: int = 640,
        height: int = 480,
        camera: CameraSpec | None = None,
        markers: Markers | None = None,
    ) -> None:
        self.width, self.height = _check_size(width, height)
        self.camera_spec = CameraSpec() if camera is None else camera
        self.markers = Markers() if markers is None else markers
        self.scene = build_scene(
            source, width=self.width, height=self.height, fovy=self.camera_spec.fovy
        )
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        try:
            self._renderer: mujoco.Renderer | None = _make_renderer(
                self.model, self.width, self.height
            )
        except Exception as exc:
            msg = " ".join(str(exc).split())
            raise HarmonicGaitError(
                f"cannot create an offscreen OpenGL context (MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL', '')!r}): {msg}; try MUJOCO_GL=egl or osmesa"
            ) from None
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._option = mujoco.MjvOption()
        self._home_z: float | None = None

    # -- resource ----------------------------------------------------------------------

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Free the OpenGL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def nq(self) -> int:
        """Length of the ``qpos`` vectors this renderer takes."""
        return int(self.model.nq)

    # -- one frame ---------------------------------------------------------------------

    def check_qpos(self, qpos: ArrayLike, *, field: str = "qpos") -> NDArray[np.float64]:
        """``qpos`` as a float array of shape (n, nq) (a single vector becomes (1, nq)).

        Raises:
            ConfigError: wrong width or non-finite values.
        """
        q = np.asarray(qpos, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != self.nq or q.shape[0] == 0:
            raise ConfigError(
                _SOURCE,
                field,
                f"shape {np.shape(qpos)}",
                f"shape (n, {self.nq}) (nq of the model)",
            )
        if not np.all(np.isfinite(q)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(q), axis=1))[0])
            raise ConfigError(_SOURCE, f"{field}[{bad}]", "non-finite", "finite numbers")
        return q

    def set_state(self, qpos: NDArray[np.float64]) -> None:
        """Pose the model at ``qpos`` (position-level kinematics only, no physics)."""
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_camlight(m, d)

    def tracked_point(self, qpos: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The point the camera follows: CoM of the floating base's subtree, world, [m]."""
        if qpos is not None:
            self.set_state(qpos)
        return self.data.subtree_com[self.scene.base_body_id].copy()

    def lookat_of(self, tracked: NDArray[np.float64]) -> NDArray[np.float64]:
        """Camera target for a tracked point (applies ``track``, ``follow_z``, ``lookat``)."""
        cam = self.camera_spec
        offset = np.asarray(cam.lookat, dtype=float)
        if not cam.track:
            return offset.copy()
        out = np.array(tracked, dtype=float)
        if not cam.follow_z:
            if self._home_z is None:
                self._home_z = float(out[2])
            out[2] = self._home_z
        return out + offset

    def render(self, qpos: ArrayLike, *, lookat: ArrayLike | None = None) -> NDArray[np.uint8]:
        """An RGB image of the robot at ``qpos``.

        Args:
            qpos: full MuJoCo ``qpos``, shape (nq,).
            lookat: camera target in [m] (world); default from the tracked point of this
                ``qpos`` (:meth:`lookat_of`).

        Returns:
            The image, shape (height, width, 3), dtype uint8.
        """
        if self._renderer is None:
            raise HarmonicGaitError("SceneRenderer is closed")
        q = self.check_qpos(qpos)
        if q.shape[0] != 1:
            raise ConfigError(_SOURCE, "qpos", f"shape {q.shape}", f"one vector of {self.nq}")
        self.set_state(q[0])
        target = (
            self.lookat_of(self.data.subtree_com[self.scene.base_body_id])
            if lookat is None
            else np.asarray(lookat, dtype=float)
        )
        cam, spec = self._camera, self.camera_spec
        cam.lookat[:] = target
        cam.distance = spec.distance
        cam.azimuth = spec.azimuth
        cam.elevation = spec.elevation
        r = self._renderer
        r.update_scene(self.data, camera=cam, scene_option=self._option)
        flags = r.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = spec.shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = spec.reflections
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = spec.skybox
        self._add_markers(r.scene)
        return r.render()

    # -- markers -----------------------------------------------------------------------

    def _add_geom(
        self,
        scn: mujoco.MjvScene,
        kind: int,
        size: Sequence[float],
        pos: Sequence[float],
        mat: NDArray[np.float64],
        rgba: NDArray[np.float32],
    ) -> None:
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(
            g,
            kind,
            np.asarray(size, dtype=float),
            np.asarray(pos, dtype=float),
            mat.reshape(-1),
            rgba,
        )
        g.category = mujoco.mjtCatBit.mjCAT_DECOR
        scn.ngeom += 1

    def _add_sun(self, scn: mujoco.MjvScene) -> None:
        """A directional light for a compiled model without lights (see :class:`Scene`)."""
        if scn.nlight >= len(scn.lights):
            return
        light = scn.lights[scn.nlight]
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        light.headlight = 0
        light.castshadow = 0
        light.pos[:] = (0.0, 0.0, 10.0)
        direction = np.array([-0.5, 0.3, -1.0])
        light.dir[:] = direction / np.linalg.norm(direction)
        light.diffuse[:] = (0.5, 0.5, 0.5)
        light.ambient[:] = (0.2, 0.2, 0.2)
        light.specular[:] = (0.1, 0.1, 0.1)
        light.attenuation[:] = (1.0, 0.0, 0.0)
        scn.nlight += 1

    def _add_markers(self, scn: mujoco.MjvScene) -> None:
        eye = np.eye(3)
        if self.scene.floor_in_scene:
            self._add_geom(
                scn, mujoco.mjtGeom.mjGEOM_PLANE, (50, 50, 1), (0, 0, 0), eye, _FLOOR_RGBA
            )
        if self.scene.light_in_scene:
            self._add_sun(scn)
        mk = self.markers
        if mk.footprints is not None and mk.footprint_size is not None:
            half = (0.5 * mk.footprint_size[0], 0.5 * mk.footprint_size[1], 0.0015)
            for side, x, y, yaw in mk.footprints:
                c, s = math.cos(yaw), math.sin(yaw)
                R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
                rgba = _LEFT_RGBA if side > 0 else _RIGHT_RGBA
                self._add_geom(scn, mujoco.mjtGeom.mjGEOM_BOX, half, (x, y, 0.0016), R, rgba)
        if mk.com:
            com = self.data.subtree_com[self.scene.base_body_id]
            self._add_geom(scn, mujoco.mjtGeom.mjGEOM_SPHERE, (0.045, 0, 0), com, eye, _COM_RGBA)
            ground = (com[0], com[1], 0.004)
            self._add_geom(
                scn, mujoco.mjtGeom.mjGEOM_CYLINDER, (0.07, 0.003, 0), ground, eye, _COM_RGBA
            )
            # plumb line from the CoM to the floor: visible below a body that hides the CoM
            half_height = 0.5 * float(com[2])
            line = (com[0], com[1], half_height)
            self._add_geom(
                scn, mujoco.mjtGeom.mjGEOM_CYLINDER, (0.008, half_height, 0), line, eye, _COM_RGBA
            )


# ---------------------------------------------------------------------------------------
# sequences
# ---------------------------------------------------------------------------------------


def _check_times(times: ArrayLike, n: int) -> NDArray[np.float64]:
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.shape[0] != n:
        raise ConfigError(
            _SOURCE, "times", f"shape {np.shape(times)}", f"shape ({n},): one time per qpos row"
        )
    if not np.all(np.isfinite(t)):
        raise ConfigError(_SOURCE, "times", "non-finite", "finite times [s]")
    if n > 1 and not np.all(np.diff(t) > 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ConfigError(
            _SOURCE, f"times[{k + 1}]", float(t[k + 1]), f"strictly increasing (> {t[k]:g} s)"
        )
    return t


def _quaternion_blocks(model: mujoco.MjModel) -> list[int]:
    """First ``qpos`` address of every unit quaternion (free and ball joints)."""
    out = []
    for j in range(model.njnt):
        adr = int(model.jnt_qposadr[j])
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            out.append(adr + 3)
        elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            out.append(adr)
    return out


def _slerp(
    q0: NDArray[np.float64], q1: NDArray[np.float64], u: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Spherical interpolation of quaternion rows, shape (m, 4), ``u`` in [0, 1], (m,)."""
    q0 = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=1, keepdims=True)
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where((dot < 0)[:, None], -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-6
    s = np.sin(np.where(small, 1.0, theta))
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / s)
    w1 = np.where(small, u, np.sin(u * theta) / s)
    out = w0[:, None] * q0 + w1[:, None] * q1
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def resample_qpos(
    model: mujoco.MjModel, qpos: ArrayLike, times: ArrayLike, at: ArrayLike
) -> NDArray[np.float64]:
    """``qpos`` at times ``at``: linear in positions and angles, slerp in quaternions.

    Args:
        model: the model (for the joint types).
        qpos: the sequence, shape (n, nq).
        times: its times in [s], strictly increasing, shape (n,).
        at: the requested times in [s], each within ``[times[0], times[-1]]``, shape (m,).

    Returns:
        Shape (m, nq).

    Raises:
        ConfigError: shapes that do not match, times not increasing, or a requested time
            outside the sequence (the message gives the allowed range).
    """
    q = np.asarray(qpos, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.nq or q.shape[0] == 0:
        raise ConfigError(
            _SOURCE, "qpos", f"shape {q.shape}", f"shape (n, {model.nq}) (nq of the model)"
        )
    t = _check_times(times, q.shape[0])
    a = np.atleast_1d(np.asarray(at, dtype=float))
    lo, hi = float(t[0]), float(t[-1])
    bad = ~np.isfinite(a) | (a < lo - _TIME_TOL) | (a > hi + _TIME_TOL)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise ConfigError(
            _SOURCE, "at", float(a[k]), f"a time within the sequence [{lo:.6g}, {hi:.6g}] s"
        )
    a = np.clip(a, lo, hi)
    if q.shape[0] == 1:
        return np.repeat(q, a.shape[0], axis=0)
    i = np.clip(np.searchsorted(t, a, side="right") - 1, 0, q.shape[0] - 2)
    u = (a - t[i]) / (t[i + 1] - t[i])
    out = q[i] + u[:, None] * (q[i + 1] - q[i])
    for adr in _quaternion_blocks(model):
        out[:, adr : adr + 4] = _slerp(q[i, adr : adr + 4], q[i + 1, adr : adr + 4], u)
    return out


def video_times(times: ArrayLike, fps: float) -> NDArray[np.float64]:
    """Frame times of a video at ``fps`` over ``times``: ``t0, t0 + 1/fps, ...`` up to the end.

    Raises:
        ConfigError: ``fps`` not > 0.
    """
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ConfigError(_SOURCE, "fps", fps, "frames per second > 0")
    t = np.asarray(times, dtype=float)
    t0, t1 = float(t[0]), float(t[-1])
    n = math.floor((t1 - t0) * fps + 1e-6) + 1
    return t0 + np.arange(n) / fps


def _smooth(points: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Centred moving average over ``window`` rows, edges padded with the end values."""
    if window <= 1 or points.shape[0] < 2:
        return points
    half = window // 2
    padded = np.concatenate(
        [np.repeat(points[:1], half, axis=0), points, np.repeat(points[-1:], half, axis=0)]
    )
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.column_stack(
        [np.convolve(padded[:, k], kernel, mode="valid") for k in range(points.shape[1])]
    )


def camera_path(
    renderer: SceneRenderer, qpos: NDArray[np.float64], fps: float
) -> NDArray[np.float64]:
    """Camera targets of a frame sequence: the tracked point smoothed over
    :attr:`CameraSpec.smoothing` seconds, shape (n, 3), world, [m]."""
    tracked = np.array([renderer.tracked_point(q) for q in qpos])
    window = round(renderer.camera_spec.smoothing * fps)
    smoothed = _smooth(tracked, window)
    return np.array([renderer.lookat_of(p) for p in smoothed])


def check_video_output(path: str | Path, width: int, height: int, fps: float) -> tuple[int, int]:
    """Check the options of a video before any work is done; returns ``(width, height)``.

    Raises:
        ConfigError: a suffix other than :data:`VIDEO_SUFFIXES`, a size out of range or
            odd (H.264 with 4:2:0 chroma needs even sizes), ``fps`` not > 0.
    """
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ConfigError(_SOURCE, "path", str(path), f"a video file {', '.join(VIDEO_SUFFIXES)}")
    width, height = _check_size(width, height)
    if width % 2 or height % 2:
        raise ConfigError(_SOURCE, "size", f"{width}x{height}", "even width and height (H.264)")
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ConfigError(_SOURCE, "fps", fps, "frames per second > 0")
    return width, height


def render_video(
    model: Robot | mujoco.MjSpec | mujoco.MjModel,
    qpos: ArrayLike,
    times: ArrayLike,
    path: str | Path,
    *,
    fps: float = 30,
    width: int = 640,
    height: int = 480,
    camera: CameraSpec | None = None,
    markers: Markers | None = None,
    quality: float = 7.0,
    progress: ProgressCallback | None = None,
) -> Path:
    """Render a ``qpos`` sequence to an H.264 video (MP4), written whole or not at all.

    The sequence is resampled to the video frame times ``t0 + k / fps``
    (:func:`resample_qpos`); the camera follows the robot (:class:`CameraSpec`).

    Args:
        model: the robot, its spec or a compiled model (see :func:`build_scene`).
        qpos: full ``qpos`` per sample, shape (n, nq).
        times: sample times in [s], strictly increasing, shape (n,).
        path: output file (``.mp4``, ``.mkv`` or ``.mov``).
        fps: video frame rate in [Hz].
        width, height: image size in [px], even numbers (H.264 with 4:2:0 chroma).
        camera: the camera (default: three-quarter view following the robot).
        markers: footprints and CoM marker to draw.
        quality: encoder quality, 0 (worst) to 10 (best).
        progress: ``progress(done, total)`` after each frame.

    Returns:
        ``path``.

    Raises:
        ConfigError: bad shapes, times, size, fps or suffix.
        HarmonicGaitError: the video extra is not installed, or encoding failed.
    """
    path = Path(path)
    width, height = check_video_output(path, width, height, fps)
    if not 0 <= quality <= 10:
        raise ConfigError(_SOURCE, "quality", quality, "in [0, 10]")
    try:
        import imageio_ffmpeg
    except ImportError:
        raise HarmonicGaitError(
            "writing a video needs imageio-ffmpeg: pip install 'harmonic-gait[video]'"
        ) from None
    with SceneRenderer(model, width=width, height=height, camera=camera, markers=markers) as r:
        q = r.check_qpos(qpos)
        t = _check_times(times, q.shape[0])
        tv = video_times(t, fps)
        qv = resample_qpos(r.model, q, t, tv)
        targets = camera_path(r, qv, fps)
        total = qv.shape[0]
        with atomic_path(path) as tmp:
            writer = imageio_ffmpeg.write_frames(
                str(tmp),
                (width, height),
                fps=float(fps),
                codec="libx264",
                pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p",
                quality=quality,
                macro_block_size=2,
                ffmpeg_log_level="error",
                output_params=["-movflags", "+faststart"]
                if path.suffix.lower() in (".mp4", ".mov")
                else [],
            )
            writer.send(None)
            try:
                for k in range(total):
                    writer.send(np.ascontiguousarray(r.render(qv[k], lookat=targets[k])))
                    if progress is not None:
                        progress(k + 1, total)
            except (BrokenPipeError, OSError) as exc:
                raise HarmonicGaitError(f"{path}: ffmpeg failed while encoding: {exc}") from None
            finally:
                writer.close()
    return path


def _still_paths(path: Path, at: NDArray[np.float64]) -> list[Path]:
    name = path.name
    if "{" in name:
        try:
            return [path.with_name(name.format(i=i, t=float(t))) for i, t in enumerate(at)]
        except (KeyError, IndexError, ValueError) as exc:
            raise ConfigError(
                _SOURCE, "path", name, f"a pattern with fields {{i}} and {{t}} ({exc})"
            ) from None
    if at.shape[0] == 1:
        return [path]
    return [
        path.with_name(f"{path.stem}_{i:02d}_t{t:07.3f}s{path.suffix}") for i, t in enumerate(at)
    ]


def render_stills(
    model: Robot | mujoco.MjSpec | mujoco.MjModel,
    qpos: ArrayLike,
    times: ArrayLike,
    at: ArrayLike,
    path: str | Path,
    *,
    sheet: bool = False,
    columns: int | None = None,
    width: int = 640,
    height: int = 480,
    camera: CameraSpec | None = None,
    markers: Markers | None = None,
) -> list[Path]:
    """PNG stills of a ``qpos`` sequence at chosen times.

    Without ``sheet`` one PNG per time: ``path`` itself for a single time; a name with
    format fields ``{i}`` (index) and ``{t}`` (time in [s]), e.g.
    ``"still_{t:05.2f}.png"``; otherwise ``<stem>_<i>_t<t>s.png``. With ``sheet`` one
    contact sheet at ``path``: the stills in a grid, each titled with its time.

    The camera looks at the tracked point of each still (no smoothing).

    Args:
        model: the robot, its spec or a compiled model (see :func:`build_scene`).
        qpos: full ``qpos`` per sample, shape (n, nq).
        times: sample times in [s], strictly increasing, shape (n,).
        at: the times of the stills in [s], within ``[times[0], times[-1]]``.
        path: a ``.png`` file or name pattern (see above).
        sheet: write one contact sheet instead of one file per time.
        columns: columns of the contact sheet (default: up to 4).
        width, height: size of each still in [px].
        camera: the camera (default: three-quarter view following the robot).
        markers: footprints and CoM marker to draw.

    Returns:
        The files written.

    Raises:
        ConfigError: bad shapes, times outside the sequence, size or suffix.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ConfigError(_SOURCE, "path", str(path), "a .png file (or name pattern)")
    a = np.atleast_1d(np.asarray(at, dtype=float))
    if a.ndim != 1 or a.shape[0] == 0:
        raise ConfigError(_SOURCE, "at", np.shape(at), "one or more times [s]")
    if columns is not None and columns < 1:
        raise ConfigError(_SOURCE, "columns", columns, ">= 1")
    with SceneRenderer(model, width=width, height=height, camera=camera, markers=markers) as r:
        q = r.check_qpos(qpos)
        t = _check_times(times, q.shape[0])
        qs = resample_qpos(r.model, q, t, a)
        images = [r.render(row) for row in qs]
    if sheet:
        return [_write_sheet(path, images, a, columns)]
    written = []
    for target, image in zip(_still_paths(path, a), images, strict=True):
        written.append(_write_png(target, image))
    return written


def _write_png(path: Path, image: NDArray[np.uint8]) -> Path:
    import matplotlib.image

    with atomic_path(path) as tmp:
        matplotlib.image.imsave(tmp, image, format="png")
    return path


def _write_sheet(
    path: Path, images: list[NDArray[np.uint8]], at: NDArray[np.float64], columns: int | None
) -> Path:
    from matplotlib.figure import Figure

    n = len(images)
    cols = min(n, 4) if columns is None else min(columns, n)
    rows = math.ceil(n / cols)
    h, w = images[0].shape[:2]
    dpi = 100
    title = 0.3  # inch of title above each still
    fig = Figure(figsize=(cols * w / dpi, rows * (h / dpi + title)), dpi=dpi)
    gs = fig.add_gridspec(rows, cols, left=0, right=1, bottom=0, top=1, wspace=0.02, hspace=0.0)
    for k, (image, t) in enumerate(zip(images, at, strict=True)):
        ax = fig.add_subplot(gs[k // cols, k % cols])
        ax.imshow(image)
        ax.set_title(f"t = {t:.2f} s", fontsize=11, pad=3)
        ax.set_axis_off()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return path


# ---------------------------------------------------------------------------------------
# a walk
# ---------------------------------------------------------------------------------------


@dataclass
class KinematicReplay:
    """A walk replayed kinematically: IK poses the robot, nothing is simulated.

    The base pose from IK drives the free joint directly.

    Attributes:
        times: frame times in [s], shape (n,).
        qpos: full MuJoCo ``qpos`` of each frame, shape (n, nq).
        trajectory: the IK result it was built from.
        footprints: footholds of the walk, rows ``[side, x, y, yaw]``, shape (k, 4).
    """

    times: NDArray[np.float64]
    qpos: NDArray[np.float64]
    trajectory: JointTrajectory
    footprints: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))


def trajectory_qpos(robot: Robot, trajectory: JointTrajectory) -> NDArray[np.float64]:
    """Full ``qpos`` of every frame of an IK trajectory, shape (n, nq): base position and
    quaternion on the free joint, the 12 leg joints, other joints at their nominal angles.

    Raises:
        ConfigError: the trajectory does not match the robot (joint count).
    """
    joints = np.asarray(trajectory.joints, dtype=float)
    n = joints.shape[0]
    if joints.ndim != 2 or joints.shape[1] != robot.qpos_adr.shape[0]:
        raise ConfigError(
            _SOURCE,
            "trajectory.joints",
            f"shape {joints.shape}",
            f"shape (n, {robot.qpos_adr.shape[0]}) for robot {robot.name!r}",
        )
    q = np.repeat(robot.nominal_qpos[None, :], n, axis=0)
    a = robot.base_qpos_adr
    q[:, a : a + 3] = trajectory.base_position
    q[:, a + 3 : a + 7] = trajectory.base_quaternion
    q[:, robot.qpos_adr] = joints
    return q


def kinematic_replay(
    walk: Walk, robot: Robot, *, rate: float | None = None, k_h: float | None = None
) -> KinematicReplay:
    """Plan-to-pose: the walk's frames at ``rate``, solved by whole-body IK.

    Args:
        walk: the planned walk.
        robot: the robot to pose.
        rate: frame rate in [Hz] (default: the gait's ``rate``).
        k_h: under-rotation coefficient (default: the gait's ``k_h``).

    Raises:
        HarmonicGaitError: IK is not available in this installation.
        UnreachablePoseError: a frame IK cannot reach.
    """
    try:
        from harmonic_gait.robot.ik import WholeBodyIK
    except ImportError as exc:
        raise HarmonicGaitError(
            f"the kinematic replay needs whole-body IK (harmonic_gait.robot.ik), which cannot be "
            f"imported: {exc}"
        ) from None
    frames = walk.frames(rate)
    k_h = walk.gait.gait.k_h if k_h is None else k_h
    trajectory = WholeBodyIK(robot).solve_frames(frames, k_h)
    return KinematicReplay(
        times=np.asarray(trajectory.t, dtype=float),
        qpos=trajectory_qpos(robot, trajectory),
        trajectory=trajectory,
        footprints=walk.footholds(),
    )


__all__ = [
    "CAMERA_PRESETS",
    "VIDEO_SUFFIXES",
    "CameraSpec",
    "KinematicReplay",
    "Markers",
    "Scene",
    "SceneRenderer",
    "build_scene",
    "camera_path",
    "check_video_output",
    "kinematic_replay",
    "render_stills",
    "render_video",
    "resample_qpos",
    "trajectory_qpos",
    "video_times",
]
