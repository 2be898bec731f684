"""Copies of the shipped laboratory biped's robot file for tests that change it.

A copy written outside the package names the shipped MJCF model by its absolute path, so
that it loads from any folder.
"""

from __future__ import annotations

from pathlib import Path

from harmonic_gait.robot.robotfile import LAB_BIPED, ROBOTS_DIR

LAB_MODEL = (ROBOTS_DIR / "lab_biped.xml").as_posix()
"""The shipped MJCF model of the laboratory biped, by absolute path."""


def lab_robot_text() -> str:
    """The shipped robot file's text, its model named by absolute path."""
    return LAB_BIPED.read_text(encoding="utf-8").replace(
        'model = "lab_biped.xml"', f'model = "{LAB_MODEL}"'
    )


def lab_robot_variant(tmp_path: Path, old: str, new: str, name: str = "robot.toml") -> Path:
    """Write ``lab_robot_text()`` with ``old`` (which must occur) replaced by ``new`` into
    ``tmp_path / name``; its path."""
    text = lab_robot_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path
