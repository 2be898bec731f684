"""Frames: columns by name, feet by swing side, slicing, and the CSV/NPZ files.

Every expectation is built by hand from a small batch of frames whose values are chosen
so that each column, each foot and each file field is distinguishable.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.gait.frames import CSV_COLUMNS, Frames
from harmonic_gait.gait.pose import COMPONENTS

N = 4


def hand_made() -> Frames:
    """Four frames: left swing twice, then right swing twice; every value distinct."""
    t = np.array([0.0, 0.5, 1.0, 1.5])
    pose = np.arange(N * 11, dtype=float).reshape(N, 11) / 10.0 + 0.01
    velocity = -pose / 3.0
    acceleration = pose * 7.0
    support = 100.0 + np.arange(N * 6, dtype=float).reshape(N, 6)
    return Frames(
        t=t,
        module=np.array([0, 0, 1, 1]),
        swing_side=np.array([1, 1, -1, -1]),
        pose=pose,
        velocity=velocity,
        acceleration=acceleration,
        support=support,
        com_z=1.2,
        meta={"gait": "hand"},
    )


def test_columns_by_name_follow_the_component_order() -> None:
    frames = hand_made()
    for i, name in enumerate(COMPONENTS):
        np.testing.assert_array_equal(frames[name], frames.pose[:, i])
    with pytest.raises(KeyError, match=r"unknown component 'swing_w'; valid: swing_x, swing_y"):
        frames["swing_w"]


def test_feet_com_body_angles_and_nd_origin_by_hand() -> None:
    f = hand_made()
    swing = f.pose[:, 0:6]
    # left swings in frames 0, 1 (left = swing pose), right swings in 2, 3
    np.testing.assert_array_equal(f.left_foot[:2], swing[:2])
    np.testing.assert_array_equal(f.left_foot[2:], f.support[2:])
    np.testing.assert_array_equal(f.right_foot[:2], f.support[:2])
    np.testing.assert_array_equal(f.right_foot[2:], swing[2:])
    np.testing.assert_array_equal(f.swing_foot, swing)
    # com: (com_x, com_y) are S columns 6, 7; com_z the constant
    np.testing.assert_array_equal(f.com, np.column_stack([f.pose[:, 6], f.pose[:, 7], [1.2] * N]))
    np.testing.assert_array_equal(f.body_angles, f.pose[:, 8:11])
    mid = 0.5 * (f.left_foot[:, :2] + f.right_foot[:, :2])
    np.testing.assert_allclose(f.nd_origin, np.column_stack([mid, np.zeros(N)]), atol=0)
    assert len(f) == N


def test_heading_is_the_circular_mean_of_the_foot_yaws() -> None:
    f = hand_made()
    f.pose[:, 5] = np.radians([170.0, 170.0, 10.0, 10.0])  # swing yaw
    f.support[:, 5] = np.radians([-170.0, -170.0, 30.0, 30.0])
    # 170 and -170 degrees average to 180 (not 0); 10 and 30 to 20
    expected = np.radians([180.0, 180.0, 20.0, 20.0])
    diff = np.angle(np.exp(1j * (f.heading - expected)))
    np.testing.assert_allclose(diff, 0.0, atol=1e-12)


def test_slice_keeps_every_field_of_the_chosen_frames() -> None:
    f = hand_made()
    mask = np.array([False, True, False, True])
    s = f.slice(mask)
    for name in ("t", "module", "swing_side", "pose", "velocity", "acceleration", "support"):
        np.testing.assert_array_equal(getattr(s, name), getattr(f, name)[mask])
    assert s.com_z == f.com_z and s.meta == f.meta and s.meta is not f.meta


def test_npz_round_trip_is_exact(tmp_path: Path) -> None:
    f = hand_made()
    path = f.save(tmp_path / "frames.npz")
    assert path == tmp_path / "frames.npz"
    with np.load(path) as z:
        assert list(z["components"]) == list(COMPONENTS)
        assert float(z["com_z"]) == 1.2
    g = Frames.load(path)
    for name in ("t", "module", "swing_side", "pose", "velocity", "acceleration", "support"):
        np.testing.assert_array_equal(getattr(g, name), getattr(f, name))
    assert g.com_z == 1.2


def test_csv_file_has_the_documented_columns_and_values(tmp_path: Path) -> None:
    f = hand_made()
    path = f.save(tmp_path / "frames.csv")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert tuple(header) == CSV_COLUMNS
    assert header[:3] == ["t", "module", "swing_side"]
    assert header[3:14] == list(COMPONENTS)
    assert header[-22:-11] == [f"d_{c}" for c in COMPONENTS]
    assert header[-11:] == [f"dd_{c}" for c in COMPONENTS]
    assert len(body) == N
    col = {name: i for i, name in enumerate(header)}
    assert [r[col["swing_side"]] for r in body] == ["left", "left", "right", "right"]
    assert [int(float(r[col["module"]])) for r in body] == [0, 0, 1, 1]
    for i, r in enumerate(body):
        assert float(r[col["t"]]) == f.t[i]
        assert float(r[col["com_z"]]) == 1.2
        assert float(r[col["support_pitch"]]) == f.support[i, 4]
        assert float(r[col["d_com_y"]]) == pytest.approx(f.velocity[i, 7], rel=1e-9)
        assert float(r[col["dd_swing_x"]]) == pytest.approx(f.acceleration[i, 0], rel=1e-9)
        assert float(r[col["body_yaw"]]) == pytest.approx(f.pose[i, 10], rel=1e-9)


def test_csv_round_trip_keeps_every_array(tmp_path: Path) -> None:
    f = hand_made()
    g = Frames.load(f.save(tmp_path / "frames.csv"))
    # values are written with 10 significant digits: relative error below 5e-10
    np.testing.assert_allclose(g.t, f.t, rtol=1e-12)
    np.testing.assert_array_equal(g.module, f.module)
    np.testing.assert_array_equal(g.swing_side, f.swing_side)
    np.testing.assert_allclose(g.pose, f.pose, rtol=5e-10)
    np.testing.assert_allclose(g.support, f.support, rtol=5e-10)
    np.testing.assert_allclose(g.velocity, f.velocity, rtol=5e-10)
    assert g.com_z == pytest.approx(1.2, rel=5e-10)
    np.testing.assert_allclose(g.acceleration, f.acceleration, rtol=5e-10)
    assert g.module.dtype == np.int64 and g.swing_side.dtype == np.int64


def test_csv_with_only_the_first_columns_loads_with_zeros(tmp_path: Path) -> None:
    """A hand-written CSV of t, module, swing side and S (the issue's 14 columns)."""
    path = tmp_path / "short.csv"
    lines = [",".join(["t", "module", "swing_side", *COMPONENTS])]
    lines += [",".join(["0.25", "2", "right", *[str(0.5 * k) for k in range(11)]])]
    path.write_text("\n".join(lines) + "\n\n", encoding="utf-8")
    g = Frames.load(path)
    assert g.t.tolist() == [0.25] and g.module.tolist() == [2] and g.swing_side.tolist() == [-1]
    np.testing.assert_array_equal(g.pose, [[0.5 * k for k in range(11)]])
    np.testing.assert_array_equal(g.velocity, np.zeros((1, 11)))
    np.testing.assert_array_equal(g.support, np.zeros((1, 6)))
    assert np.isnan(g.com_z)
