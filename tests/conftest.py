"""Fixtures shared by several test files (computed once per session), and the marks that
split the README's test command into a parallel part and a serial one."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

import harmonic_gait
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.robot.robotfile import load_robot


def _children_import_this_package() -> None:
    """Put the folder of the package the tests import first on the ``PYTHONPATH`` that
    child processes inherit (``hgait`` run as ``python -m harmonic_gait.cli``, helper
    scripts, the online generator's checking worker) when it is a source tree (a
    ``src`` folder: an editable install, or the copy mutmut mutates, docs/mutation.md),
    so that a test's child runs the very code the test does; an installed copy is left
    as it is."""
    root = Path(harmonic_gait.__file__).resolve().parents[1]
    if root.name == "src":
        inherited = os.environ.get("PYTHONPATH")
        os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, (str(root), inherited)))


_children_import_this_package()

SERIAL_MODULES = frozenset(
    {
        "test_as_robot.py",
        "test_bad_input.py",
        "test_design.py",
        "test_online.py",
        "test_sensor_datagrams.py",
        "test_simulated_robot.py",
        "test_stream_cli.py",
        "test_streaming.py",
    }
)
"""Test files whose tests need the machine to themselves, marked ``serial``: real-time
streams, the online generator's parameter checks (its worker runs at idle priority once
it has started, docs/streaming.md section 3, and gets no CPU while two other processes
hold both cores), and ports picked free and then bound by a child process (or, in
``test_simulated_robot.py``, left unbound on purpose). The README's
test command runs them after the others, in one process (``-m serial``), and the rest
on two workers (``-n 2 -m "not serial"``)."""

SERIAL_FIXTURES = frozenset({"postgres"})
"""A test using one of these fixtures is ``serial`` too: the PostgreSQL server binds a
port picked free."""

GROUPED_FIXTURES = {"paper_fit": "paper_fit"}
"""A test using one of these fixtures joins that xdist group (``--dist loadgroup``): the
session-wide harmonic fit (25 s) is computed once, on one worker."""


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark the tests of :data:`SERIAL_MODULES` and :data:`SERIAL_FIXTURES` ``serial`` and
    put the users of :data:`GROUPED_FIXTURES` into their xdist group (before ``-m``
    selects; without ``-n`` the groups change nothing)."""
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        if Path(str(item.fspath)).name in SERIAL_MODULES or names & SERIAL_FIXTURES:
            item.add_marker(pytest.mark.serial)
        for name in names & set(GROUPED_FIXTURES):
            item.add_marker(pytest.mark.xdist_group(GROUPED_FIXTURES[name]))


@pytest.fixture(scope="session")
def paper_fit():
    """The harmonic fit at the paper's speed and step on the laboratory biped's CoM
    height (a least-squares fit of a few seconds: done once, read by the fit tests and
    the fit figure's test)."""
    from harmonic_gait.simplified.fit import fit_gait

    return fit_gait(load_preset("paper"), robot=load_robot())


@pytest.fixture(scope="session")
def lab_simulator():
    """A simulator of the laboratory biped, its scene compiled once (every run settles
    from its own initial state, so runs do not see each other)."""
    from harmonic_gait.sim.simulation import Simulator

    return Simulator(load_robot())


@pytest.fixture(scope="session")
def paper_one_step(lab_simulator):
    """The paper's walk with one steady step on the laboratory biped: frames and IK."""
    from harmonic_gait.sim.simulation import plan_trajectory

    return plan_trajectory(load_preset("paper"), lab_simulator.robot, steps=1)


@pytest.fixture(scope="session", autouse=True)
def _end_the_checking_worker():
    """End the online generator's shared checking worker with the session
    (:func:`~harmonic_gait.realtime.online.end_checks`), as ``hgait stream`` does: at
    idle priority on busy cores its own shutdown at exit would wait for a free CPU, and
    a session that ends without exit handlers (a mutation-testing run's forked child)
    would leave it behind."""
    yield
    from harmonic_gait.realtime.online import end_checks

    end_checks()


@pytest.fixture
def no_frozen_loop():
    """Wait, with a deadline, until no real-time loop of an earlier test still runs inside
    ``frozen_heap`` (a thread ending), so that a test may count the frozen loops."""
    from harmonic_gait.realtime.streaming import frozen_loops

    deadline = time.monotonic() + 30.0
    while frozen_loops() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert frozen_loops() == 0, "a real-time loop of an earlier test is still running"
