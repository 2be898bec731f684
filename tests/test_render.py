"""Offscreen rendering of a walk: videos, stills, the scene, and the errors a user meets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import imageio.v2 as iio
import matplotlib.image
import mujoco
import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.robotfile import ROBOTS_DIR, Robot, load_robot
from harmonic_gait.viz.render import (
    CameraSpec,
    Markers,
    SceneRenderer,
    build_scene,
    render_stills,
    render_video,
    resample_qpos,
    video_times,
)

W, H = 160, 120


@pytest.fixture(scope="module")
def robot() -> Robot:
    return load_robot()


@pytest.fixture(scope="module")
def replay(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """A 1 s stand-in for a walk: the nominal pose carried 0.5 m forward, knees flexing."""
    times = np.linspace(0.0, 1.0, 11)
    q = np.repeat(robot.nominal_qpos[None, :], times.size, axis=0)
    a = robot.base_qpos_adr
    q[:, a] += 0.5 * times
    knees = robot.qpos_adr[[3, 9]]
    q[:, knees] += 0.3 * np.sin(math.pi * times)[:, None]
    return q, times


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    assert "\n" not in text
    return text


def _read_video(path: Path) -> list[np.ndarray]:
    reader = iio.get_reader(path, format="FFMPEG")
    try:
        return [np.asarray(frame) for frame in reader]
    finally:
        reader.close()


def _empty_background(robot: Robot, qpos: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """The same view with the robot moved 100 m away: floor and sky only."""
    with SceneRenderer(robot, width=W, height=H, camera=camera) as r:
        target = r.lookat_of(r.tracked_point(qpos))
        far = qpos.copy()
        far[robot.base_qpos_adr] += 100.0
        return r.render(far, lookat=target)


def _centre(image: np.ndarray) -> np.ndarray:
    h, w = image.shape[:2]
    return image[h // 4 : 3 * h // 4, w // 3 : 2 * w // 3].astype(float)


# -- video ---------------------------------------------------------------------------------


def test_video_frames_size_and_content(
    robot: Robot, replay: tuple[np.ndarray, np.ndarray], tmp_path: Path
) -> None:
    q, t = replay
    out = tmp_path / "walk.mp4"
    calls: list[tuple[int, int]] = []
    camera = CameraSpec(smoothing=0.0)
    path = render_video(
        robot,
        q,
        t,
        out,
        fps=20,
        width=W,
        height=H,
        camera=camera,
        progress=lambda done, total: calls.append((done, total)),
    )
    assert path == out and out.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir()] == ["walk.mp4"]  # no temporary left behind
    frames = _read_video(out)
    duration = t[-1] - t[0]  # 1 s at 20 fps: a frame every 0.05 s, both ends included
    assert len(frames) == len(video_times(t, 20)) == round(duration * 20) + 1
    assert calls[-1] == (21, 21) and len(calls) == 21
    assert all(f.shape == (H, W, 3) for f in frames)
    # the robot moves all the time: each frame differs from the one 0.25 s later
    changes = [
        np.mean(np.abs(a.astype(float) - b.astype(float)))
        for a, b in zip(frames[:-5], frames[5:], strict=True)
    ]
    assert min(changes) > 1.0, changes
    assert np.mean(np.abs(frames[0].astype(float) - frames[10].astype(float))) > 0.5
    # the robot is in view, in the middle of the picture
    background = _empty_background(robot, q[0], camera)
    diff = np.abs(frames[0].astype(float) - background.astype(float)).sum(axis=2)
    assert np.mean(np.abs(_centre(frames[0]) - _centre(background))) > 10.0
    ys, xs = np.nonzero(diff > 60.0)
    assert xs.size > 0.03 * W * H
    assert W / 3 < xs.mean() < 2 * W / 3 and H / 4 < ys.mean() < 3 * H / 4


def test_video_is_written_whole_or_not_at_all(
    robot: Robot, replay: tuple[np.ndarray, np.ndarray], tmp_path: Path
) -> None:
    q, t = replay
    out = tmp_path / "walk.mp4"

    def fail(done: int, total: int) -> None:
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        render_video(robot, q, t, out, fps=10, width=W, height=H, progress=fail)
    assert list(tmp_path.iterdir()) == []


# -- stills --------------------------------------------------------------------------------


def test_still_png_at_a_time(
    robot: Robot, replay: tuple[np.ndarray, np.ndarray], tmp_path: Path
) -> None:
    q, t = replay
    out = tmp_path / "still.png"
    markers = Markers(
        footprints=np.array([[1, 0.0, 0.175, 0.0], [-1, 0.4, -0.175, 0.0]]),
        footprint_size=(0.32, 0.18),
        com=True,
    )
    assert render_stills(robot, q, t, 0.55, out, width=W, height=H, markers=markers) == [out]
    image = matplotlib.image.imread(out)
    assert image.shape[:2] == (H, W)
    assert np.ptp(image[..., :3]) > 0.3  # not a blank picture

    pattern = tmp_path / "s_{i}_{t:.2f}.png"
    written = render_stills(robot, q, t, [0.0, 1.0], pattern, width=W, height=H)
    assert [p.name for p in written] == ["s_0_0.00.png", "s_1_1.00.png"]

    sheet = render_stills(
        robot, q, t, [0.0, 0.5, 1.0], tmp_path / "sheet.png", sheet=True, width=W, height=H
    )
    rows = matplotlib.image.imread(sheet[0])
    assert rows.shape[1] >= 3 * W - 5 and rows.shape[0] >= H


# -- the scene -----------------------------------------------------------------------------


def test_scene_adds_what_is_missing_and_keeps_qpos(robot: Robot) -> None:
    bare = build_scene(robot)
    assert set(bare.added) == {"floor", "light", "skybox"}
    assert bare.model.nq == robot.model.nq
    assert bare.base_body_id == robot.base_body_id

    spec = mujoco.MjSpec.from_file(str(ROBOTS_DIR / "lab_biped_scene.xml"))
    full = build_scene(spec)
    assert full.added == ("skybox",)  # it has its own floor and light

    # URDF models compile with discardvisual: the visual-only floor and sky must survive
    urdf_like = mujoco.MjSpec.from_file(str(ROBOTS_DIR / "lab_biped.xml"))
    urdf_like.compiler.discardvisual = True
    kept = build_scene(urdf_like).model
    assert mujoco.mjtGeom.mjGEOM_PLANE in kept.geom_type and kept.ntex == 2

    compiled = build_scene(robot.model)
    assert compiled.added == () and compiled.floor_in_scene
    with SceneRenderer(robot.model, width=W, height=H) as r:
        image = r.render(robot.nominal_qpos)
    assert image.shape == (H, W, 3) and np.ptp(image) > 50


def test_resample_interpolates_positions_and_quaternions(robot: Robot) -> None:
    q0 = robot.nominal_qpos.copy()
    q1 = q0.copy()
    a = robot.base_qpos_adr
    q1[a] += 1.0
    half = 0.5 * 0.8  # 0.8 rad about z, halfway
    q1[a + 3 : a + 7] = (math.cos(0.4), 0.0, 0.0, math.sin(0.4))
    out = resample_qpos(robot.model, np.stack([q0, q1]), [0.0, 2.0], [1.0])
    assert out[0, a] == pytest.approx(q0[a] + 0.5)
    np.testing.assert_allclose(
        out[0, a + 3 : a + 7], (math.cos(half / 2), 0.0, 0.0, math.sin(half / 2)), atol=1e-12
    )


# -- errors --------------------------------------------------------------------------------


def test_unknown_camera_option_and_bad_values() -> None:
    with pytest.raises(ConfigError) as e:
        CameraSpec.from_options({"zoom": 2.0})
    msg = _one_line(e.value)
    assert "zoom" in msg and "azimuth" in msg
    with pytest.raises(ConfigError, match="three_quarter"):
        CameraSpec.parse("sideways")
    with pytest.raises(ConfigError, match="unknown option"):
        CameraSpec.parse("side,zoom=3")
    with pytest.raises(ConfigError, match="a number"):
        CameraSpec.parse("distance=far")
    with pytest.raises(ConfigError, match="> 0 m"):
        CameraSpec(distance=-1.0)
    assert CameraSpec.parse("side,distance=6,track=false").distance == 6.0


def test_times_outside_the_walk(robot: Robot, replay: tuple[np.ndarray, np.ndarray]) -> None:
    q, t = replay
    with pytest.raises(ConfigError) as e:
        render_stills(robot, q, t, [0.5, 5.0], "never.png", width=W, height=H)
    assert "5.0" in _one_line(e.value) and "[0, 1] s" in str(e.value)
    with pytest.raises(ConfigError, match="strictly increasing"):
        render_stills(robot, q, t[::-1], [0.5], "never.png", width=W, height=H)
    assert not Path("never.png").exists()


def test_wrong_qpos_width_and_video_options(
    robot: Robot, replay: tuple[np.ndarray, np.ndarray], tmp_path: Path
) -> None:
    q, t = replay
    with pytest.raises(ConfigError) as e:
        render_video(robot, q[:, :12], t, tmp_path / "a.mp4", width=W, height=H)
    assert f"(n, {robot.model.nq})" in _one_line(e.value)
    with pytest.raises(ConfigError, match=r"shape \(11,\)"):
        render_video(robot, q, t[:5], tmp_path / "a.mp4", width=W, height=H)
    with pytest.raises(ConfigError, match=r"\.mp4"):
        render_video(robot, q, t, tmp_path / "a.gif", width=W, height=H)
    with pytest.raises(ConfigError, match="even"):
        render_video(robot, q, t, tmp_path / "a.mp4", width=W + 1, height=H)
    with pytest.raises(ConfigError, match="> 0"):
        render_video(robot, q, t, tmp_path / "a.mp4", fps=0, width=W, height=H)
    assert list(tmp_path.iterdir()) == []
    with SceneRenderer(robot, width=W, height=H) as r:
        pass
    with pytest.raises(HarmonicGaitError, match="closed"):
        r.render(robot.nominal_qpos)


# -- the command ---------------------------------------------------------------------------


def _hgait(argv: Sequence[str]) -> int:
    from harmonic_gait.cli import main

    return main(list(argv))


def test_cli_renders_a_walk_and_stills(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    video = tmp_path / "walk.mp4"
    stills = tmp_path / "stills"
    argv = ["render", "--steps", "0", "--fps", "4", "--size", "96x64", "-o", str(video)]
    argv += ["--still", "2.0", "5.5", "--still-out", str(stills), "--com", "--quiet"]
    assert _hgait(argv) == 0
    out = capsys.readouterr().out
    assert "ms per frame" in out
    frames = _read_video(video)
    assert frames[0].shape == (64, 96, 3)
    walk = plan_walk(load_preset("paper"), steps=0)
    assert len(frames) == math.floor(walk.duration * 4 + 1e-6) + 1
    assert sorted(p.name for p in stills.iterdir()) == [
        "still_00_t002.000s.png",
        "still_01_t005.500s.png",
    ]
    assert _hgait(["render", "--steps", "0", "--still", "999", "--quiet"]) == 2
    assert _hgait(["render", "--steps", "0", "--size", "96by64"]) == 2


def test_footprints_need_the_gaits_sole_size() -> None:
    from harmonic_gait.exceptions import ConfigError

    with pytest.raises(ConfigError, match=r"markers\.footprint_size = None: the sole length"):
        Markers(footprints=np.array([[1, 0.0, 0.175, 0.0]]))
    with pytest.raises(ConfigError, match=r"markers\.footprint_size = \(0\.32, 0\.0\)"):
        Markers(footprints=np.array([[1, 0.0, 0.175, 0.0]]), footprint_size=(0.32, 0.0))
    assert Markers().footprint_size is None  # nothing to draw, nothing needed
