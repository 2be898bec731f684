"""Frames files (docs/method.md §2, §3): what save writes, load gives back, field by field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.gait.frames import Frames
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk


@pytest.fixture(scope="module")
def frames() -> Frames:
    gait = load_preset("paper", {"turn_per_step": 0.2, "heading": 0.5, "first_swing": "right"})
    return plan_walk(gait, steps=2).frames(20.0)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_save_and_load_round_trip_field_by_field(
    frames: Frames, tmp_path: Path, suffix: str
) -> None:
    back = Frames.load(frames.save(tmp_path / f"frames{suffix}"))
    # 10 significant digits in CSV, exact in NPZ
    tol = {"rtol": 1e-9, "atol": 1e-12} if suffix == ".csv" else {"rtol": 0.0, "atol": 0.0}
    for name in ("t", "pose", "velocity", "acceleration", "support"):
        np.testing.assert_allclose(getattr(back, name), getattr(frames, name), **tol, err_msg=name)
    np.testing.assert_array_equal(back.module, frames.module)
    np.testing.assert_array_equal(back.swing_side, frames.swing_side)
    assert back.com_z == frames.com_z == 1.2
    assert np.abs(frames.acceleration).max() > 0.01  # a field worth keeping
    if suffix == ".npz":  # CSV keeps every field but meta
        assert back.meta == frames.meta == {"gait": "paper"}
