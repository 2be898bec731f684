"""Online generator (docs/method.md §10): frames equal the batch generator's; commands act
at module boundaries; impossible commands are refused before they take effect, by a
check that runs off the caller's thread."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import WalkState, plan_module, plan_walk
from harmonic_gait.realtime.online import IKCheck, OnlineGenerator


class StepLimit:
    """A picklable checker (it runs in the worker process): refuses steps over 0.5 m."""

    def __call__(self, module, gait) -> None:
        if gait.gait.step_length > 0.5:
            raise ConfigError("ik", "step_length", gait.gait.step_length, "beyond the legs")


class GatedCheck:
    """A checker that writes the index of each module it checks into ``folder``, then
    waits until the file ``folder/open`` exists (a condition across processes)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def __call__(self, module, gait) -> None:
        (self.folder / f"checked-{module.index}").touch()
        deadline = time.monotonic() + 60.0
        while not (self.folder / "open").exists():
            if time.monotonic() > deadline:
                raise ConfigError("test", "gate", str(self.folder), "never opened")
            time.sleep(0.005)  # polling a condition with a deadline

    def checked(self) -> list[int]:
        return sorted(int(f.name.split("-")[1]) for f in self.folder.glob("checked-*"))


def _run(gen: OnlineGenerator, on_tick=None, limit: int = 200_000) -> np.ndarray:
    rows = []
    for _ in range(limit):
        if gen.finished:
            break
        f = gen.tick()
        rows.append([f.t, f.module, f.swing_side, *f.pose, *f.support])
        if on_tick is not None:
            on_tick(gen, f)
    return np.asarray(rows)


@pytest.mark.parametrize(("steps", "turn"), [(0, 0.0), (3, 0.0), (3, 0.1)])
def test_frames_equal_batch_for_same_command_sequence(steps: int, turn: float) -> None:
    """...also of a turning gait, whose start and stop modules do not turn."""
    gait = load_preset("paper").with_overrides({"turn_per_step": turn})
    gen = OnlineGenerator(gait, rate=100)
    gen.request("start")

    def stop_after(g: OnlineGenerator, f) -> None:
        if f.module == steps:
            g.request("stop")

    rows = _run(gen, stop_after)
    walk = plan_walk(gait, steps=steps)
    walking = rows[:, 0] < walk.duration
    batch = walk.evaluate(rows[walking, 0])
    np.testing.assert_allclose(rows[walking, 3:14], batch.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[walking, 14:20], batch.support, rtol=0, atol=0)
    np.testing.assert_array_equal(rows[walking, 1], batch.module)
    np.testing.assert_array_equal(rows[walking, 2], batch.swing_side)
    assert len(gen.modules) == steps + 2
    assert [m.heading for m in gen.modules] == [m.heading for m in walk.modules]
    assert gen.modules[-1].heading == pytest.approx(steps * turn)
    # after the stop module it stands: feet side by side, module -1
    assert rows[-1, 1] == -1


def test_standing_until_started() -> None:
    gen = OnlineGenerator(load_preset("paper"), rate=50)
    first = [gen.tick().pose.copy() for _ in range(10)]
    assert all(np.array_equal(first[0], p) for p in first)
    gen.request("start")
    f = gen.tick()
    assert f.module == 0
    assert gen.modules[0].t_start == pytest.approx(10 / 50)


def test_speed_change_takes_effect_at_next_module_boundary() -> None:
    gait = load_preset("paper")
    gen = OnlineGenerator(gait, rate=100)
    gen.request("start")
    changed = {}

    def on_tick(g: OnlineGenerator, f) -> None:
        if f.module == 1 and "t" not in changed and f.t > g.modules[1].t_start + 1.0:
            g.request("speed", 0.1)
            changed["t"] = f.t
        if f.module == 3:
            g.request("stop")

    _run(gen, on_tick)
    mods = gen.modules
    assert mods[1].duration == pytest.approx(5.0)  # module running when asked: unchanged
    assert mods[2].duration == pytest.approx(4.0)  # next one: L / v = 0.4 / 0.1
    # the same chain planned by hand gives the same modules
    fast = gait.with_overrides({"speed": 0.1})
    state = WalkState.standing(gait)
    expected = []
    for g, kind in [(gait, "start"), (gait, "steady"), (fast, "steady"), (fast, "steady")]:
        m = plan_module(g, state, kind)
        expected.append(m)
        state = m.end_state()
    for a, b in zip(mods[:4], expected, strict=True):
        assert a.t_start == pytest.approx(b.t_start, abs=1e-12)
        assert a.elements == b.elements


def test_impossible_command_is_refused_and_walk_goes_on() -> None:
    gen = OnlineGenerator(load_preset("paper"), rate=20)
    gen.request("start")
    for _ in range(10):
        gen.tick()
    with pytest.raises(ConfigError, match="feet cross"):
        gen.request("turn", 0.8)
    with pytest.raises(ConfigError, match="greater than 0"):
        gen.request("speed", -0.1)
    with pytest.raises(ConfigError, match="unknown command"):
        gen.request("jump", 1.0)
    with pytest.raises(ConfigError, match="needs a number"):
        gen.request("speed", "fast")
    # still walking with the old parameters
    while gen.tick().module < 2:
        pass
    assert gen.modules[1].duration == pytest.approx(5.0)
    assert gen.modules[1].heading == 0.0


def test_refusal_by_checker_keeps_last_good_parameters() -> None:
    gen = OnlineGenerator(load_preset("paper"), rate=20, checker=StepLimit())
    gen.request("start")
    gen.request("step_length", 0.3)
    with pytest.raises(ConfigError, match="beyond the legs"):
        gen.request("step_length", 0.7)
    while gen.tick().module < 1:
        pass
    assert gen.gait.gait.step_length == 0.3


def test_steps_option_stops_by_itself_like_the_batch_walk() -> None:
    gait = load_preset("paper")
    gen = OnlineGenerator(gait, rate=50, steps=2)
    gen.request("start")
    rows = _run(gen)
    walk = plan_walk(gait, steps=2)
    walking = rows[:, 0] < walk.duration
    np.testing.assert_allclose(
        rows[walking, 3:14], walk.evaluate(rows[walking, 0]).pose, atol=1e-12
    )
    assert [m.kind for m in gen.modules] == ["start", "steady", "steady", "stop"]


def test_joint_solver_matches_batch_ik_and_refuses_unreachable_step() -> None:
    from harmonic_gait.realtime.online import JointSolver
    from harmonic_gait.robot.ik import WholeBodyIK
    from harmonic_gait.robot.robotfile import load_robot

    gait = load_preset("paper")
    robot = load_robot()
    js = JointSolver(robot, gait.gait.k_h)
    assert js.checker == IKCheck(robot.path)
    gen = OnlineGenerator(gait, rate=50, solver=js, checker=js.checker, steps=1)
    gen.request("start")
    times, joints = [], []
    while not gen.finished:
        f = gen.tick()
        times.append(f.t)
        joints.append(f.joints.copy())
    t = np.asarray(times)
    walk = plan_walk(gait, steps=1)
    keep = t < walk.duration
    batch = WholeBodyIK(robot).solve_frames(walk.evaluate(t[keep]), gait.gait.k_h)
    np.testing.assert_allclose(np.asarray(joints)[keep], batch.joints, atol=1e-9)
    # a step the legs cannot make is refused when asked, not when it would be walked
    gen2 = OnlineGenerator(gait, rate=50, solver=js, checker=js.checker)
    with pytest.raises(ConfigError, match="cannot reach"):
        gen2.request("step_length", 1.2)
    assert gen2.gait.gait.step_length == 0.4


def _wait_for(condition, what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def _speed_asked_in_module_0(tmp_path: Path):
    """A 20-Hz walk in its start module, ``speed 0.1`` submitted, its check under way."""
    gate = GatedCheck(tmp_path)
    gen = OnlineGenerator(load_preset("paper"), rate=20, checker=gate)
    gen.request("start")
    assert gen.tick().module == 0
    reply = gen.submit("speed", 0.1)  # module 0 runs: the trial is of module 1
    _wait_for(lambda: gate.checked() == [1], "the check of module 1 to start")
    return gate, gen, reply


def test_ticks_go_on_while_a_command_is_checked(tmp_path: Path) -> None:
    gate, gen, reply = _speed_asked_in_module_0(tmp_path)
    with gen:
        for _ in range(10):  # 0.5 s of walking inside the start module (5 s long)
            frame = gen.tick()
            assert frame.module == 0
        assert not reply.done()  # the gate is shut: no verdict yet, the ticks went on
        (tmp_path / "open").touch()
        assert gen.await_reply(reply, timeout=60.0) == "speed = 0.1 from the next module"
        while gen.tick().module < 2:
            pass
    assert gate.checked() == [1]
    assert gen.modules[1].duration == pytest.approx(0.4 / 0.1)  # L / v, the new speed


def test_a_boundary_before_the_verdict_keeps_the_old_step_and_rechecks(tmp_path: Path) -> None:
    gate, gen, reply = _speed_asked_in_module_0(tmp_path)
    with gen:
        while gen.tick().module < 1:  # the boundary passes while module 1 is checked
            pass
        assert not reply.done()
        (tmp_path / "open").touch()
        # the verdict on module 1 is stale: the same command is tried on module 2
        assert gen.await_reply(reply, timeout=60.0) == "speed = 0.1 from the next module"
        while gen.tick().module < 3:
            pass
    assert gate.checked() == [1, 2]
    assert gen.modules[1].duration == pytest.approx(0.4 / 0.08)  # walked with the old speed
    assert gen.modules[2].duration == pytest.approx(0.4 / 0.1)  # the command, one later


def test_commands_are_tried_in_order_each_on_top_of_the_last() -> None:
    gen = OnlineGenerator(load_preset("paper"), rate=20, checker=StepLimit())
    with gen:
        first = gen.submit("step_length", 0.3)
        second = gen.submit("speed", 0.1)
        assert gen.await_reply(second, timeout=60.0) == "speed = 0.1 from the next module"
        assert first.result() == "step_length = 0.3 from the next module"
        gen.request("start")
        gen.tick()
    assert gen.modules[0].kind == "start"
    assert gen.gait.gait.step_length == 0.3 and gen.gait.gait.speed == 0.1


class PolicyProbe:
    """A checker that refuses every module and names the scheduling policy and nice
    value of the process it runs in."""

    def __call__(self, module, gait) -> None:
        policy, niceness = os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)
        raise ConfigError("probe", "policy", f"{policy}/{niceness}", "reported")


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_checks_run_in_a_worker_at_idle_priority() -> None:
    # a streamer waking for its tick must take the core from a check at once
    # (docs/streaming.md section 8.3): a check during a stream runs under SCHED_IDLE, in
    # another process (the shared worker may have run its first check in an earlier
    # test: the second one here is a later one either way)
    own_policy = os.sched_getscheduler(0)
    gen = OnlineGenerator(load_preset("paper"), rate=20, checker=PolicyProbe())
    with gen:
        for _ in range(2):
            with pytest.raises(ConfigError, match=r"policy.*reported") as refused:
                gen.request("speed", 0.1)
    worker = str(refused.value).split("policy")[1]
    assert f"{os.SCHED_IDLE}/" in worker
    assert os.sched_getscheduler(0) == own_policy  # the caller's own is untouched


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_a_fresh_worker_runs_its_first_check_at_normal_priority() -> None:
    """The first check (the streamer's before its stream starts, prepare_checks) runs at
    the priority the worker was started with, so that busy cores do not hold a stream's
    start for minutes; the worker steps down to SCHED_IDLE after it."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from harmonic_gait.realtime.online import WalkState, _init_check_worker, _worker_trial

    gait = load_preset("paper")
    with ProcessPoolExecutor(
        max_workers=1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_check_worker,
    ) as pool:
        verdicts = [
            pool.submit(
                _worker_trial, PolicyProbe(), gait, {}, WalkState.standing(gait), "start"
            ).result(timeout=120)
            for _ in range(3)
        ]
    policies = [v.refusal.split("policy")[1] for v in verdicts]
    assert f"{os.sched_getscheduler(0)}/" in policies[0]
    assert all(f"{os.SCHED_IDLE}/" in p for p in policies[1:]), policies


def test_end_checks_ends_the_shared_worker_and_a_new_one_serves_later() -> None:
    """``end_checks`` (the end of ``hgait stream``): the checking worker is gone at once,
    without the shutdown it would run at idle priority, and a generator made afterwards
    gets its verdicts from a new worker."""
    from harmonic_gait.realtime import online

    gen = OnlineGenerator(load_preset("paper"), rate=20)
    with gen:
        gen.prepare_checks()
    pids = list(online._shared_executor()._processes)
    assert len(pids) == 1
    online.end_checks()
    deadline = time.monotonic() + 30.0
    while _alive(pids[0]) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not _alive(pids[0])
    online.end_checks()  # nothing runs: nothing to do
    again = OnlineGenerator(load_preset("paper"), rate=20)
    with again:
        assert again.request("speed", 0.1) == "speed = 0.1 from the next module"
    assert list(online._shared_executor()._processes) != pids


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_the_filter_librarys_own_worker_runs_at_idle_priority_and_close_ends_it() -> None:
    """The worker that filters a commanded gait while a stream runs (docs/streaming.md
    §6.5), started by ``prepare`` with the robot read, takes only CPU time nothing else
    wants, in every thread, from its first job on (no stream waits for it), and ignores
    Ctrl-C (the streamer's); ``close`` ends it at once, without the shutdown it would
    wait for at idle priority."""
    import signal

    from harmonic_gait.realtime.filter_shift import FilterShiftLibrary, FilterShifts
    from harmonic_gait.robot.robotfile import LAB_BIPED

    first = FilterShifts(load_preset("paper"), 0.03, 100.0, {}, 0.0, 0.0)
    library = FilterShiftLibrary(first, LAB_BIPED)
    library.prepare()  # started, and the robot read before any gait is asked for
    pool = library._pool()
    try:
        policy = pool.submit(os.sched_getscheduler, 0).result(timeout=120)
        handler = pool.submit(signal.getsignal, signal.SIGINT).result(timeout=120)
        # the jobs run in order: the robot's model, read first, is in the worker's memory
        with open(f"/proc/{next(iter(pool._processes))}/maps") as maps:
            model_loaded = "libmujoco" in maps.read()
        threads = _thread_policies(next(iter(pool._processes)))
    finally:
        pids = list(pool._processes)
        library.close()
    assert (policy, handler) == (os.SCHED_IDLE, signal.SIG_IGN)
    assert model_loaded  # the filter's own modules import MuJoCo only to read a robot
    assert len(pids) == 1
    assert set(threads.values()) == {os.SCHED_IDLE}, threads  # every thread, not the main one
    _wait_for(lambda: not _alive(pids[0]), "the worker to end")
    library.close()  # nothing runs: nothing to do


def _thread_policies(pid: int) -> dict[int, int]:
    """The scheduling policy of each thread of process ``pid``, read from ``/proc``
    (field 41 of a task's ``stat``), not from the process itself."""
    policies = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as stat:
            policies[int(tid)] = int(stat.read().rsplit(") ", 1)[1].split()[38])
    return policies


def _alive(pid: int) -> bool:
    """The process runs and is not a zombie (``/proc``, Linux)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def test_start_and_stop_replies_and_a_stop_asked_before_the_walk_began() -> None:
    """A stop asked before the first module cancels the start: the robot stands on, and a
    later start walks. Once the walk has ended, a start is refused."""
    gen = OnlineGenerator(load_preset("paper"), rate=20)
    standing = gen.tick().pose.copy()
    assert gen.request("start") == "start queued"
    assert gen.request("stop") == "stop at the next module boundary"
    for _ in range(5):
        frame = gen.tick()
        assert frame.module == -1
        np.testing.assert_array_equal(frame.pose, standing)
    assert gen.modules == [] and not gen.finished
    assert gen.request("start") == "start queued"
    assert gen.tick().module == 0
    assert [m.kind for m in gen.modules] == ["start"]
    gen.request("stop")
    _run(gen)
    assert gen.finished and [m.kind for m in gen.modules] == ["start", "stop"]
    with pytest.raises(ConfigError) as refused:
        gen.request("start")
    assert str(refused.value) == "command: start = None: the walk has ended"


def test_a_command_sent_while_standing_is_settled_by_the_ticks() -> None:
    """Standing ticks do not move the module boundary: the trial of the start module
    stays valid, and a tick picks its verdict up."""
    gen = OnlineGenerator(load_preset("paper"), rate=20, checker=StepLimit())
    with gen:
        reply = gen.submit("step_length", 0.3)

        def settled_by_a_standing_tick() -> bool:
            assert gen.tick().module == -1
            return reply.done()

        _wait_for(settled_by_a_standing_tick, "the verdict", timeout=60.0)
        assert reply.result() == "step_length = 0.3 from the next module"
        gen.request("start")
        gen.tick()
    assert gen.gait.gait.step_length == 0.3
    assert gen.modules[0].kind == "start"


def test_closing_refuses_the_commands_still_waiting(tmp_path: Path) -> None:
    """The one under check and the one queued behind it both get their refusal."""
    _, gen, first = _speed_asked_in_module_0(tmp_path)
    second = gen.submit("step_length", 0.3)
    try:
        gen.close()
        for reply, name, value in ((first, "speed", 0.1), (second, "step_length", 0.3)):
            assert reply.done()
            with pytest.raises(ConfigError) as refused:
                reply.result()
            assert str(refused.value) == f"command: {name} = {value}: not applied: the walk ended"
        gen.close()  # idempotent
    finally:
        (tmp_path / "open").touch()  # the worker's check ends; it serves the next test
    assert gen.gait.gait.speed == 0.08 and gen.gait.gait.step_length == 0.4


def test_a_trial_plans_the_next_module_with_the_overrides_and_returns_refusals() -> None:
    """``trial_module`` (what the worker runs): the module of the given kind planned
    from the given state with the overrides, the checker called on it and the gait; a
    steady module turns, a start module does not; refusals come back as text."""
    from harmonic_gait.realtime.online import TrialVerdict, trial_module

    gait = load_preset("paper")
    state = plan_module(gait, WalkState.standing(gait), "start").end_state()
    seen = []

    def checker(module, candidate) -> None:
        seen.append((module, candidate))

    overrides = {"turn_per_step": 0.1, "speed": 0.1}
    verdict = trial_module(checker, gait, overrides, state, "steady")
    assert verdict.refusal == "" and verdict.gait is seen[0][1]
    assert (verdict.gait.gait.speed, verdict.gait.gait.turn_per_step) == (0.1, 0.1)
    trial_module(checker, gait, overrides, state, "start")
    turned = gait.with_overrides(overrides)
    for (module, _), kind, turn in zip(seen, ("steady", "start"), (0.1, 0.0), strict=True):
        expected = plan_module(turned, state, kind, turn)
        assert module.kind == kind and module.elements == expected.elements
        assert module.heading == expected.heading
    with pytest.raises(ConfigError) as bad:
        gait.with_overrides({"speed": -0.1}, source="command")
    assert trial_module(None, gait, {"speed": -0.1}, state, "steady") == TrialVerdict(
        None, str(bad.value)
    )
    assert trial_module(StepLimit(), gait, {"step_length": 0.7}, state, "steady") == (
        TrialVerdict(None, "ik: step_length = 0.7: beyond the legs")
    )


def test_the_ik_check_solves_the_module_at_its_rate(monkeypatch) -> None:
    """``IKCheck`` solves the module's frames, from its start to its end at
    ``check_rate`` (at least two), with the gait's k_h; an out-of-reach step raises."""
    from harmonic_gait.exceptions import UnreachablePoseError
    from harmonic_gait.realtime import online
    from harmonic_gait.robot.robotfile import load_robot

    gait = load_preset("paper")
    module = plan_module(gait, WalkState.standing(gait), "start")
    check = IKCheck(load_robot().path, check_rate=4.0)
    check(module, gait)  # reachable: no error
    far = gait.with_overrides({"step_length": 1.2})
    with pytest.raises(UnreachablePoseError):
        check(plan_module(far, WalkState.standing(far), "start"), far)
    solved = []

    class Recorder:
        def solve_frames(self, frames, k_h) -> None:
            solved.append((np.asarray(frames.t).copy(), k_h))

    monkeypatch.setattr(online, "_checking_ik", lambda path: Recorder())
    for rate, n in ((4.0, int(module.duration * 4.0) + 1), (0.01, 2)):
        IKCheck(Path("unused.toml"), check_rate=rate)(module, gait)
        t, k_h = solved[-1]
        np.testing.assert_allclose(t, module.t_start + np.linspace(0.0, module.duration, n))
        assert k_h == gait.gait.k_h


def test_end_checks_ends_a_worker_in_the_middle_of_a_check(tmp_path: Path) -> None:
    """A check that would not end by itself (its gate stays shut) does not hold up
    ``end_checks``: the worker is terminated, not waited for, and the command's reply
    is the broken worker's error."""
    import threading
    from concurrent.futures.process import BrokenProcessPool

    from harmonic_gait.realtime import online

    _, gen, reply = _speed_asked_in_module_0(tmp_path)
    pids = list(online._shared_executor()._processes)
    ender = threading.Thread(target=online.end_checks, daemon=True)
    ender.start()
    ender.join(30.0)
    try:
        assert not ender.is_alive(), "end_checks waited for the check"
        _wait_for(lambda: not _alive(pids[0]), "the worker to end")
        # the client still gets an answer: the executor's error, its worker gone
        with pytest.raises(BrokenProcessPool):
            gen.await_reply(reply, timeout=30.0)
    finally:
        (tmp_path / "open").touch()
        gen.close()
