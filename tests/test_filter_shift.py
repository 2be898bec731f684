"""The dynamics filter on the stream (docs/streaming.md §6.5): the online generator walks
the CoM of the batch filter of the whole walk (a second method: the filter run over the
planned walk at once), turned with a turning walk's heading; a change of gait fades the
shift out and a return to the filtered gait fades it in, the CoM plan continuous; a
library of shifts filters a commanded gait in a worker and its shift is faded in.
(``hgait stream --cop-bound`` is tested with the other streams, in test_stream_cli.py;
the library's own worker, at idle priority, in test_online.py.)"""

from __future__ import annotations

import itertools
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.realtime.filter_shift import (
    SHORT_WALKS,
    FilterShiftLibrary,
    plan_filter_shifts,
    role,
)
from harmonic_gait.realtime.online import OnlineGenerator
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.sim.simulation import plan_trajectory

BOUND = 0.03
"""The filter's bound [m] (the laboratory biped's default, docs/method.md §7.11)."""

RATE = 100.0
"""The paper gait's own frame rate [Hz]: the batch filter's frames are the ticks."""

COM = [6, 7]


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def shifts(robot):
    return plan_filter_shifts(robot, load_preset("paper"), BOUND, RATE)


def _walk(gen: OnlineGenerator, on_tick=None):
    """Tick ``gen`` to the end of its walk: times, poses, modules, CoM accelerations."""
    t, pose, module, acc = [], [], [], []
    while not gen.finished:
        f = gen.tick()
        if on_tick is not None:
            on_tick(gen, f)
        t.append(f.t)
        pose.append(f.pose.copy())
        module.append(f.module)
        acc.append(gen.com_acceleration())
    return np.array(t), np.array(pose), np.array(module), np.array(acc)


def test_the_short_walks_give_every_role_of_a_module_a_shift(shifts) -> None:
    """A start, a first steady step, a steady step of each side and a stop of each
    side, each a table from the module's start to its end at the stream's rate, from
    rest to rest, each starting where the one before it in a walk ends (the steps'
    shifts meet in the middle of the double support)."""
    assert SHORT_WALKS == (4, 5)
    assert sorted(shifts.tables) == [
        ("first", -1),
        ("start", 1),
        ("steady", -1),
        ("steady", 1),
        ("stop", -1),
        ("stop", 1),
    ]
    for steps in (3, 4):
        walk = plan_walk(load_preset("paper"), steps)
        assert [role(m) for m in walk.modules] == [
            "start",
            "first",
            *["steady"] * (steps - 1),
            "stop",
        ]
        tables = [shifts.table(m) for m in walk.modules]
        for m, table in zip(walk.modules, tables, strict=True):
            assert table.shape == (round(m.duration * RATE) + 1, 6)
        np.testing.assert_allclose(tables[0][0, :2], 0.0, atol=1e-5)  # from rest
        np.testing.assert_allclose(tables[-1][-1, :2], 0.0, atol=1e-5)  # to rest
        for before, after in itertools.pairwise(tables):
            np.testing.assert_allclose(before[-1, :2], after[0, :2], atol=2e-4)  # a frame
    assert shifts.radius == BOUND and shifts.rate == RATE
    assert 0.0 < shifts.cop_radius < 1.1 * BOUND
    assert shifts.seconds > 0.0


@pytest.mark.parametrize("turn", [0.0, 0.1])
def test_the_stream_walks_the_batch_filters_com(robot, shifts, turn: float) -> None:
    """Six steady steps (three of a turning gait), ticked at the gait's rate: the CoM
    within 0.1 mm of the batch filter of the whole walk (shifts of up to 1.6 cm; in the
    step before the stop of the turning gait within 0.6 mm, measured 0.49), its
    acceleration within 2e-3 m/s^2 of the filtered frames' (up to 0.4; 1e-2 there), every other
    component of S the unfiltered plan's."""
    gait = load_preset("paper").with_overrides({"turn_per_step": turn})
    steps = 3 if turn else 6  # neither of the short walks (4 and 5 steady steps)
    filtered = shifts if not turn else plan_filter_shifts(robot, gait, BOUND, RATE)
    batch = plan_trajectory(gait, robot, steps=steps, cop_bound=BOUND).frames
    plain = plan_walk(gait, steps).frames()
    gen = OnlineGenerator(gait, rate=RATE, steps=steps, filter_shifts=filtered)
    gen.request("start")
    t, pose, module, acc = _walk(gen)
    n = batch.t.shape[0] - 1  # the batch walk's last frame is its end, the stream stands
    np.testing.assert_allclose(t[:n], batch.t[:n], atol=1e-12)
    assert np.abs(batch.pose[:n, COM] - plain.pose[:n, COM]).max() > 0.01
    # the step before the stop: the batch filter anticipates the stop, the stream cannot
    before_stop = module[:n] == steps
    np.testing.assert_allclose(
        pose[:n][~before_stop][:, COM], batch.pose[:n][~before_stop][:, COM], rtol=0, atol=1e-4
    )
    off = np.abs(pose[:n][before_stop][:, COM] - batch.pose[:n][before_stop][:, COM]).max()
    assert off < (6e-4 if turn else 1e-4)
    others = [i for i in range(11) if i not in COM]
    np.testing.assert_allclose(pose[:n, others], plain.pose[:n, others], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        acc[:n][~before_stop], batch.acceleration[:n][~before_stop][:, COM], rtol=0, atol=2e-3
    )
    off = np.abs(acc[:n][before_stop] - batch.acceleration[:n][before_stop][:, COM]).max()
    assert off < (1e-2 if turn else 2e-3)
    np.testing.assert_array_equal(module[:n], batch.module[:n])
    if turn:
        assert gen.modules[-1].heading == pytest.approx(steps * turn)


def _shift_of(table, tau: float, module, weight: float) -> np.ndarray:
    """``weight`` times the table's shift at module time ``tau``, turned into the world
    frame by the module's heading (the docstring's formula, written out)."""
    i = min(round(tau * RATE), table.shape[0] - 1)
    c, s = math.cos(module.heading), math.sin(module.heading)
    dx, dy = table[i, :2]
    return weight * np.array([c * dx - s * dy, s * dx + c * dy])


def _commanded_walk(filter_shifts, asks, on_tick=None):
    """A walk of the paper gait at the gait's rate, asked ``asks[k]`` (a command) once in
    module ``k`` 1 s after it began, its checks on a thread; ``on_tick(gen, frame)`` after
    each tick. Returns the generator and :func:`_walk`'s series."""
    asked: set[int] = set()

    def ask(g: OnlineGenerator, f) -> None:
        m = g.modules[-1]
        if f.module in asks and f.module not in asked and f.t > m.t_start + 1.0:
            asked.add(f.module)
            g.request(*asks[f.module])  # raises if refused
        if on_tick is not None:
            on_tick(g, f)

    with ThreadPoolExecutor(1) as pool:
        gen = OnlineGenerator(
            load_preset("paper"), rate=RATE, check_executor=pool, filter_shifts=filter_shifts
        )
        gen.request("start")
        return gen, _walk(gen, ask)


def _check_shifts(gen, t, module, diff, weights, whole) -> None:
    """Each tick's CoM shift ``diff`` is the table its module's role has in the shifts
    ``weights[k]`` names for module ``k`` (``(shifts, "out" or "in")``; ``None``: no
    shift; not named: the whole shift of ``whole``), faded as the docstring of
    :meth:`FilterShifts.add` says."""
    for k, m in enumerate(gen.modules):
        named = weights.get(k, (whole, "whole"))
        for i in np.flatnonzero(module == k):
            if named is None:
                np.testing.assert_array_equal(diff[i], 0.0)
                continue
            shifts, w = named
            tau = min(t[i] - m.t_start, m.duration)
            weight = {"whole": 1.0, "out": 1.0 - tau / m.duration, "in": tau / m.duration}[w]
            expected = _shift_of(shifts.table(m), tau, m, weight)
            np.testing.assert_allclose(diff[i], expected, rtol=0, atol=1e-12)


def _check_continuous(gen, module, diff) -> None:
    """The step of the shift from a module's last tick to the next one's first is no
    bigger than its own motion in the ticks beside it."""
    steps = np.abs(np.diff(diff, axis=0)).max(axis=1)
    boundaries = np.flatnonzero(module[1:] != module[:-1])
    assert len(boundaries) == len(gen.modules)  # and the last one, to standing
    for i in boundaries[:-1]:
        assert steps[i] <= 1.5 * max(steps[i - 1], steps[i + 1]) + 1e-6, (i, steps[i - 2 : i + 3])


def test_a_change_of_gait_fades_the_shift_out_and_a_return_fades_it_in(shifts) -> None:
    """Speed 0.1 m/s asked in module 1, 0.08 (the filtered gait's) in module 3: module 2
    carries its shift times 1 - tau/D, module 3 none, module 4 its own times tau/D, the
    rest the whole shift; against a twin generator without the filter given the same
    commands at the same ticks. The shift stays continuous at every boundary, and the
    CoM acceleration the generator reports is the second difference of its CoM."""
    asks = {1: ("speed", 0.1), 3: ("speed", 0.08), 5: ("stop", None)}
    gen, (t, pose, module, acc) = _commanded_walk(shifts, asks)
    _, (t2, pose2, module2, acc2) = _commanded_walk(None, asks)
    np.testing.assert_array_equal(t, t2)
    np.testing.assert_array_equal(module, module2)
    assert [m.kind for m in gen.modules] == ["start", *["steady"] * 5, "stop"]
    assert gen.modules[2].duration == pytest.approx(4.0)  # 0.4 m at 0.1 m/s
    assert gen.modules[4].duration == pytest.approx(5.0)  # back at 0.08 m/s
    diff = pose[:, COM] - pose2[:, COM]
    _check_shifts(gen, t, module, diff, {2: (shifts, "out"), 3: None, 4: (shifts, "in")}, shifts)
    assert np.abs(diff[module == 2]).max() > 0.003  # the faded shift is not nothing
    assert not diff[module == 3].any()
    _check_continuous(gen, module, diff)
    # the reported acceleration of the shift against its second difference (inside the
    # modules, where the shift is smooth)
    shift_acc = acc - acc2
    fd = (diff[2:] - 2 * diff[1:-1] + diff[:-2]) * RATE**2
    inside = (module[2:] == module[:-2]) & (module[1:-1] >= 0)
    np.testing.assert_allclose(shift_acc[1:-1][inside], fd[inside], rtol=0, atol=2e-3)
    assert np.abs(shift_acc).max() > 0.02


def test_a_commanded_gait_is_filtered_while_streaming_and_its_shift_faded_in(
    robot, shifts
) -> None:
    """A library that filters a commanded gait in a worker process: speed 0.1 m/s asked
    in module 1, 0.08 (the first gait's) in module 4, a stop in module 6. Module 2, the
    new gait's first, fades the first gait's shift out; the new gait's filtering starts
    as module 2 is planned and is waited for in it, so module 3 fades the new gait's
    shift in and module 4 carries it whole; module 5 (0.08 again) fades it out, module 6
    fades the first gait's in, kept in the library (nothing is filtered again), and the
    stop carries it whole. Each tick's shift against a twin generator without the
    filter given the same commands at the same ticks; the new gait's shifts are its own
    (tables of its 4-s modules, unlike the first gait's) and the CoM plan continuous at
    every boundary. (The worker here runs at normal priority, which a machine whose
    cores are busy still serves; the library's own steps down, test_online.py.)"""
    fast = load_preset("paper").with_overrides({"speed": 0.1})
    asks = {1: ("speed", 0.1), 4: ("speed", 0.08), 6: ("stop", None)}
    waited: list[object] = []

    def wait_in_module_2(gen: OnlineGenerator, frame) -> None:
        if frame.module == 2 and not waited:
            assert library.get(gen.gait) is None  # under way, not waited for by the ticks
            waited.append(library.wait(gen.gait, timeout=600.0))

    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=spawn) as pool:
        library = FilterShiftLibrary(shifts, robot.path, executor=pool)
        gen, (t, pose, module, _) = _commanded_walk(library, asks, wait_in_module_2)
    _, (t2, pose2, module2, _) = _commanded_walk(None, asks)
    np.testing.assert_array_equal(t, t2)
    np.testing.assert_array_equal(module, module2)
    assert [m.kind for m in gen.modules] == ["start", *["steady"] * 6, "stop"]
    filtered = library.get(fast)
    assert waited == [filtered] and filtered is not None
    assert filtered.applies_to(fast) and (filtered.radius, filtered.rate) == (BOUND, RATE)
    assert library.filtered == [shifts, filtered] and library.failures == {}
    assert library.summary() == (
        f"dynamics filter: 1 commanded gait filtered while streaming ({filtered.seconds:.1f} s)"
    )
    for m in gen.modules[2:5]:
        assert m.duration == pytest.approx(4.0)  # 0.4 m at 0.1 m/s
        assert filtered.table(m).shape == (401, 6) != shifts.table(m).shape
    diff = pose[:, COM] - pose2[:, COM]
    weights = {2: (shifts, "out"), 3: (filtered, "in"), 4: (filtered, "whole")}
    weights |= {5: (filtered, "out"), 6: (shifts, "in")}
    _check_shifts(gen, t, module, diff, weights, shifts)
    assert np.abs(diff[module == 4]).max() > 0.003  # the new gait's shift is not nothing
    _check_continuous(gen, module, diff)


class _CountingPool(ThreadPoolExecutor):
    """A thread pool that counts what it is given."""

    def __init__(self) -> None:
        super().__init__(1)
        self.submitted = 0

    def submit(self, *args, **kwargs):
        self.submitted += 1
        return super().submit(*args, **kwargs)


def test_a_gait_the_filter_cannot_plan_stays_unfiltered_and_is_not_tried_again(
    robot, shifts, tmp_path
) -> None:
    """A CoM 1.5 m high, out of the legs' reach: its filtering fails once, the library
    says why and returns ``None`` for it from then on without filtering it again; a gait
    of the first gait's parameters, another object, is the first gait's; the worker
    reads the library's robot file (a missing one is the failure); a library without a
    robot file filters nothing; and ``prepare`` starts no worker in either."""
    high = load_preset("paper").with_overrides({"com_height": 1.5})
    with _CountingPool() as pool:
        library = FilterShiftLibrary(shifts, robot.path, executor=pool)
        assert library.get(load_preset("paper")) is shifts
        assert library.wait(high, timeout=600.0) is None
        assert library.get(high) is None and pool.submitted == 1
        (reason,) = library.failures.values()
        assert "cannot reach" in reason
        assert library.summary() == (
            f"dynamics filter: 0 commanded gaits filtered while streaming; 1 could not be: {reason}"
        )
        missing = FilterShiftLibrary(shifts, tmp_path / "gone.toml", executor=pool)
        assert missing.wait(high, timeout=600.0) is None
        assert "gone.toml" in next(iter(missing.failures.values()))
        fixed = FilterShiftLibrary(shifts, executor=pool)
        assert fixed.get(high) is None and fixed.wait(high, timeout=1.0) is None
        assert pool.submitted == 2 and fixed.failures == {}
        # prepare starts the library's own worker only: none with an executor given or
        # without a robot file
        children = set(multiprocessing.active_children())
        for other in (library, fixed, FilterShiftLibrary(shifts)):
            other.prepare()
        assert pool.submitted == 2 and set(multiprocessing.active_children()) == children


def test_waiting_for_a_filtering_ends_at_its_timeout(robot, shifts) -> None:
    """A filtering queued behind a job that holds the library's worker: ``wait`` gives
    ``None`` after its timeout (and not before), and the summary counts it as under way
    (then cancelled unrun: the filtering itself is the other tests')."""
    import threading
    import time

    gate = threading.Event()
    fast = load_preset("paper").with_overrides({"speed": 0.1})
    with ThreadPoolExecutor(1) as pool:
        pool.submit(gate.wait, 5.0)  # the worker, busy until the gate opens (5 s at most)
        library = FilterShiftLibrary(shifts, robot.path, executor=pool)
        t0 = time.monotonic()
        assert library.wait(fast, timeout=0.3) is None
        assert time.monotonic() - t0 >= 0.3
        assert library.summary() == (
            "dynamics filter: 0 commanded gaits filtered while streaming; 1 still filtering"
        )
        pool.shutdown(wait=False, cancel_futures=True)
        gate.set()


def test_a_module_whose_role_has_no_table_carries_no_shift() -> None:
    """Shifts without a table for a module's role (made by hand, none at all here): the
    module walks as planned, nothing added, and the walk goes on."""
    from harmonic_gait.realtime.filter_shift import FilterShifts

    gait = load_preset("paper")
    empty = FilterShifts(gait, BOUND, RATE, {}, 0.0, 0.0)
    gen = OnlineGenerator(gait, rate=RATE, steps=1, filter_shifts=empty)
    gen.request("start")
    _, pose, _, acc = _walk(gen)
    plain = plan_walk(gait, 1).frames()
    n = plain.t.shape[0] - 1
    np.testing.assert_allclose(pose[:n], plain.pose[:n], rtol=0, atol=1e-12)
    np.testing.assert_allclose(acc[:n], plain.acceleration[:n][:, COM], rtol=0, atol=1e-9)


def test_shifts_of_another_rate_are_refused(shifts) -> None:
    with pytest.raises(ConfigError) as info:
        OnlineGenerator(load_preset("paper"), rate=500.0, filter_shifts=shifts)
    assert str(info.value) == (
        "<library call>: filter_shifts = 'sampled at 100 Hz': "
        "shifts sampled at the generator's rate, 500 Hz"
    )
