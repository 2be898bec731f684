"""Fixtures shared by several test files (computed once per session)."""

from __future__ import annotations

import time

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


@pytest.fixture
def no_frozen_loop():
    """Wait, with a deadline, until no real-time loop of an earlier test still runs inside
    ``frozen_heap`` (a thread ending), so that a test may count the frozen loops."""
    from harmonic_gait.realtime.streaming import frozen_loops

    deadline = time.monotonic() + 30.0
    while frozen_loops() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert frozen_loops() == 0, "a real-time loop of an earlier test is still running"
