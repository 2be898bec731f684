"""Fixtures shared by several test files (computed once per session)."""

from __future__ import annotations

import pytest

from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.robot.robotfile import load_robot


@pytest.fixture(scope="session")
def paper_fit():
    """The harmonic fit at the paper's speed and step on the laboratory biped's CoM
    height (a least-squares fit of a few seconds: done once, read by the fit tests and
    the fit figure's test)."""
    from harmonic_gait.simplified.fit import fit_gait

    return fit_gait(load_preset("paper"), robot=load_robot())
