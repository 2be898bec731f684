"""Gait optimisation (docs/method.md §8): study files, objectives, and a storage that loses nothing.

The machinery (budget, resume after ``kill -9``, parallel workers, PostgreSQL) is tested
with the cheap cart-table objective (``zmp``). Where a test needs processes in a given
state (a trial caught running by a kill, every worker having run a trial), the objective
waits on files in a folder (a gate, a barrier) with a generous deadline: no fixed sleep
and no race with the machine's load. Feasibility (a fall, a ZMP leaving the sole) and the
best-gait round trip use the real simulation.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.gaitfile import load_gait, load_preset
from harmonic_gait.tune.optimize import (
    CriterionError,
    Evaluation,
    FixedSpaceCmaEsSampler,
    convergence_data,
    count_trials,
    criterion_value,
    evaluate,
    fail_dead_trials,
    make_storage,
    open_study,
    optimise,
    run_worker,
    simulation_objective,
    zmp_objective,
)
from harmonic_gait.tune.study import Criterion, StudySpec, load_study, load_study_preset

TESTS = Path(__file__).resolve().parent
optuna.logging.set_verbosity(optuna.logging.WARNING)

# -- objectives used by spawned workers (imported by name: ``test_optimize:...``) ---------


GATE_DIR = "HGAIT_TEST_GATE_DIR"
"""Environment variable: the folder the gated objectives coordinate through."""

DEADLINE_S = 300.0
"""Longest wait for a condition [s]: it only bounds a hang, a busy machine never reaches it."""


def _wait_for(predicate, timeout: float, what: str, poll: float = 0.05) -> None:
    """Poll ``predicate`` until it holds; fail naming ``what`` after ``timeout`` seconds."""
    t_end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


def _claim_call_number(folder: Path) -> int:
    """The rank of this call among the calls of every process: the first free ``call-<n>``."""
    n = 0
    while True:
        try:
            os.close(os.open(folder / f"call-{n}", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            n += 1
        else:
            return n


def gated_zmp_objective(gait, study: StudySpec) -> Evaluation:
    """The cart-table objective; the calls after the first ``free_calls`` (a number in a
    file of the gate folder) block until the file ``open`` appears, so that a kill
    catches them running."""
    folder = Path(os.environ[GATE_DIR])
    free = int((folder / "free_calls").read_text())
    if _claim_call_number(folder) >= free:
        _wait_for((folder / "open").exists, DEADLINE_S, f"{folder / 'open'}")
    return zmp_objective(gait, study)


def barrier_zmp_objective(gait, study: StudySpec) -> Evaluation:
    """The cart-table objective; the first call of each process waits until ``parties``
    processes (a number in a file of the gate folder) have made theirs, so that every
    worker runs a trial however the machine schedules them."""
    folder = Path(os.environ[GATE_DIR])
    parties = int((folder / "parties").read_text())
    mine = folder / f"arrived-{os.getpid()}"
    if not mine.exists():
        mine.touch()
        _wait_for(
            lambda: len(list(folder.glob("arrived-*"))) >= parties,
            DEADLINE_S,
            f"{parties} processes at the barrier in {folder}",
        )
    return zmp_objective(gait, study)


def make_gate(folder: Path, **numbers: int) -> Path:
    """A gate folder with ``free_calls`` / ``parties`` files for the objectives above."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, value in numbers.items():
        (folder / name).write_text(str(value))
    return folder


def half_infeasible_objective(gait, study: StudySpec) -> Evaluation:
    """Infeasible (a pretend fall) when K_H < 0.6, else the cart-table objective."""
    if gait.gait.k_h < 0.6:
        return Evaluation.infeasible(f"fell at t = 1.00 s (k_h = {gait.gait.k_h:.3f})", "fall")
    return zmp_objective(gait, study)


# -- helpers -----------------------------------------------------------------------------


def write_study(folder: Path, body: str, *, name: str = "s", extra_study: str = "") -> Path:
    """A study file in ``folder`` (the paper preset, three timing parameters)."""
    entries = {
        "name": f'"{name}"',
        "gait": '"paper"',
        "steps": "1",
        "trials": "12",
        "seed": "3",
        "fixed": '["gait.speed", "gait.step_length"]',
    }
    for line in filter(None, extra_study.splitlines()):
        key, value = (x.strip() for x in line.split("=", 1))
        entries[key] = value
    head = "[study]\n" + "".join(f"{k} = {v}\n" for k, v in entries.items())
    text = head + textwrap.dedent(body)
    path = folder / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


VARY = """
[vary]
"timing.com_sideways.t_b" = [0.2, 0.8]
"timing.com_sideways.T" = [1.5, 2.4]
"gait.k_h" = [0.4, 1.0]
"""


def stored(url: str, name: str) -> list[optuna.trial.FrozenTrial]:
    return optuna.load_study(study_name=name, storage=url).get_trials(deepcopy=False)


def assert_no_duplicates(trials: list[optuna.trial.FrozenTrial], budget: int) -> None:
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    assert len(finished) == budget
    numbers = [t.number for t in trials]
    assert len(numbers) == len(set(numbers))
    keys = [tuple(sorted(t.params.items())) for t in finished]
    assert len(keys) == len(set(keys)), "two trials evaluated the same parameter set"
    # a failed trial never finished an evaluation: surplus, or lost with its process
    for t in trials:
        if t.state == TrialState.FAIL:
            assert t.value is None and "metrics" not in t.user_attrs, t.user_attrs


# -- study files -------------------------------------------------------------------------


def test_shipped_study_loads_with_the_paper_gait_as_x0() -> None:
    s = load_study_preset("paper")
    paper = load_preset("paper")
    assert s.criterion == Criterion("peak", "single_support", {})
    assert s.sampler == "cmaes"
    assert {"gait.speed", "gait.step_length"} <= set(s.fixed)
    assert s.x0["timing.lift.t_b"] == paper.timing.lift.t_b
    assert s.x0["gait.k_h"] == paper.gait.k_h
    assert all(p.low < p.start < p.high or p.start in (p.low, p.high) for p in s.parameters)
    assert len(s.parameters) >= 10


def test_gait_file_relative_to_the_study_file(tmp_path: Path) -> None:
    load_preset("paper").with_overrides({"gait.k_h": 0.8}).save(tmp_path / "g" / "mine.toml")
    path = write_study(
        tmp_path, VARY.replace("gait.k_h", "gait.body_tilt").replace("[0.4, 1.0]", "[0.0, 0.1]")
    )
    text = path.read_text().replace('gait = "paper"', 'gait = "g/mine.toml"')
    path.write_text(text)
    s = load_study(path)
    assert s.start.gait.k_h == 0.8
    assert s.start.gait.steps == 1  # the study's steps


@pytest.mark.parametrize(
    ("body", "field", "needle"),
    [
        (VARY + '"timing.lift.tb" = [2.0, 2.5]\n', "vary.timing.lift.tb", "timing.lift.t_b"),
        (VARY + '"timing.lift.t_b" = [2.5, 2.5]\n', "vary.timing.lift.t_b", "low < high"),
        (VARY + '"timing.lift.t_b" = [2.3, 2.6]\n', "vary.timing.lift.t_b", "outside the bounds"),
        (VARY + '"gait.speed" = [0.05, 0.1]\n', "vary.gait.speed", "declared fixed"),
        (
            VARY + '"gait.body_tilt" = { low = 0.0, hi = 0.1 }\n',
            "vary.gait.body_tilt",
            "bounds as",
        ),
        (VARY + '"gait.body_tilt" = [-0.1, 0.1, 3]\n', "vary.gait.body_tilt", "bounds"),
        ('[vary]\n"gait.k_h" = [0.5, 1.2]\n', "vary.gait.k_h", "refused by the gait model"),
        ("[vary]\n", "vary", "at least one"),
        (VARY + '[criterion]\nmeasure = "max"\n', "criterion.measure", "peak"),
        (
            VARY + "[criterion]\nweights = { torque = 1.0 }\n",
            "criterion.weights",
            "drive_torque_peak",
        ),
        (VARY + "[extra]\n", "extra", "valid keys here: study, criterion, vary"),
    ],
)
def test_study_errors_are_one_line(tmp_path: Path, body: str, field: str, needle: str) -> None:
    path = write_study(tmp_path, body)
    with pytest.raises(ConfigError) as info:
        load_study(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path))
    assert info.value.field.startswith(field), msg
    assert needle in msg, msg


@pytest.mark.parametrize(
    ("extra", "field", "needle"),
    [
        ('sampler = "annealing"', "study.sampler", "cmaes"),
        ("trials = 0", "study.trials", "greater than or equal to 1"),
        ('colour = "red"', "study.colour", "valid keys here: name, gait"),
        ('fixed = ["gait.sped"]', "study.fixed.0", "gait.speed"),
        ('objective = "nowhere"', "study.objective", "module:function"),
    ],
)
def test_study_table_errors(tmp_path: Path, extra: str, field: str, needle: str) -> None:
    path = write_study(tmp_path, VARY, extra_study=extra)
    with pytest.raises(ConfigError) as info:
        load_study(path)
    assert "\n" not in str(info.value)
    assert info.value.field == field, str(info.value)
    assert needle in str(info.value)


ELEMENT = """
[[element]]
name = "com_x_fix"
component = "com_x"
t_b = 2.5
T = 1.0
H = 0.0
"""


def test_study_elements_start_at_zero_and_can_vary(tmp_path: Path) -> None:
    import numpy as np

    from harmonic_gait.gait.walk import plan_walk

    s = load_study(write_study(tmp_path, VARY + '"element.0.H" = [-0.05, 0.05]\n' + ELEMENT))
    assert s.start.element[0].name == "com_x_fix" and s.x0["element.0.H"] == 0.0
    paper = load_preset("paper").with_overrides({"gait.steps": 1})
    a, b = plan_walk(s.start).frames(), plan_walk(paper).frames()
    np.testing.assert_array_equal(a.pose, b.pose)  # H = 0: the starting walk is the paper's
    moved = s.gait_of({"element.0.H": 0.02})
    assert not np.array_equal(plan_walk(moved).frames().pose, b.pose)


def test_study_element_errors_name_the_study_element(tmp_path: Path) -> None:
    path = write_study(tmp_path, VARY + ELEMENT.replace('"com_x"', '"com_z"'))
    with pytest.raises(ConfigError) as info:
        load_study(path)
    assert info.value.field == "element.0.component" and "com_x" in str(info.value)


def test_unknown_starting_gait(tmp_path: Path) -> None:
    path = write_study(tmp_path, VARY)
    path.write_text(path.read_text().replace('gait = "paper"', 'gait = "missing.toml"'))
    with pytest.raises(ConfigError, match=r"study\.gait = 'missing.toml': neither a preset"):
        load_study(path)


def test_cli_prints_one_error_line(tmp_path: Path) -> None:
    path = write_study(tmp_path, VARY + '"timing.lift.t_b" = [2.6, 2.4]\n')
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "harmonic_gait.cli",
            "optimize",
            str(path),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=DEADLINE_S,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hgait: error: "), proc.stderr
    assert "empty bounds" in lines[0]


def test_cli_refuses_a_zero_budget_before_creating_anything(tmp_path: Path) -> None:
    """``hgait optimize paper --trials 0 --out o0``: one error line, no folder, no database."""
    out = tmp_path / "o0"
    proc = subprocess.run(
        _cli(Path("paper"), out, "--trials", "0"),
        capture_output=True,
        text=True,
        timeout=DEADLINE_S,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines == ["hgait: error: --trials: trials = 0: a budget of at least 1 trial"]
    assert proc.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("trials", "jobs", "out", "storage", "field", "needle"),
    [
        (0, 1, "out", None, "trials", "at least 1 trial"),
        (-3, 1, "out", None, "trials", "at least 1 trial"),
        (4, 0, "out", None, "jobs", "at least 1 worker"),
        (4, 1, "out", "redis://localhost/0", "storage", "an RDB URL"),
        (4, 1, "a_file/out", None, "out", "is inside the file"),
        (4, 1, "out", "sqlite:///{tmp}/a_file/db/study.db", "storage", "is inside the file"),
    ],
)
def test_bad_run_arguments_create_nothing(
    tmp_path: Path,
    trials: int,
    jobs: int,
    out: str,
    storage: str | None,
    field: str,
    needle: str,
) -> None:
    s = load_study(write_study(tmp_path, VARY))
    (tmp_path / "a_file").write_text("not a folder")
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(ConfigError) as info:
        optimise(
            s,
            out=tmp_path / out,
            storage=None if storage is None else storage.format(tmp=tmp_path),
            trials=trials,
            jobs=jobs,
            objective=zmp_objective,
            progress=False,
        )
    # the field, or for a folder the flag that named it (io.check_output_folder)
    assert field in (info.value.field, info.value.source.lstrip("-")) and needle in str(info.value)
    assert "\n" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


# -- objectives and the criterion --------------------------------------------------------


def test_criterion_value_adds_weighted_terms() -> None:
    m = {
        "peak_single_support": 100.0,
        "rms_single_support": 60.0,
        "peak_steady": 120.0,
        "drive_torque_peak": 500.0,
    }
    assert criterion_value(m, Criterion()) == 100.0
    assert criterion_value(m, Criterion("rms", "single_support")) == 60.0
    c = Criterion("peak", "single_support", {"drive_torque_peak": 0.1, "other_window": 0.5})
    assert criterion_value(m, c) == pytest.approx(100.0 + 50.0 + 60.0)
    with pytest.raises(ConfigError, match="drive_torque_rms"):
        criterion_value(m, Criterion("peak", "single_support", {"drive_torque_rms": 1.0}))


def test_zmp_estimate_is_the_static_offset_when_the_com_stands_still(tmp_path: Path) -> None:
    """CoM still over the support foot: |M_h| = m g (w - com_shift) / 2 (docs/method.md §11: ~65 N·m)."""
    from harmonic_gait.robot.robotfile import load_robot

    path = write_study(tmp_path, VARY)
    s = load_study(path)
    still = {"timing.com_sideways.T": 1.5, "timing.com_forward.T": 2.0}
    ev = evaluate(s.start.with_overrides(still), s, zmp_objective)
    g = load_preset("paper").gait
    static = load_robot().total_mass * 9.81 * 0.5 * (g.foot_spacing - g.com_shift)
    # com_sideways and com_forward end before the lift (2.25 s): the single support is static
    assert ev.feasible
    assert ev.metrics["peak_single_support"] == pytest.approx(static, rel=1e-6)
    assert ev.metrics["rms_single_support"] == pytest.approx(static, rel=1e-6)
    assert 55.0 < static < 75.0


def test_refused_gait_is_infeasible_not_an_error(tmp_path: Path) -> None:
    s = load_study(write_study(tmp_path, VARY))
    # an element that ends after its module: the generator refuses the gait
    ev = evaluate(
        {"timing.com_sideways.t_b": 0.8, "timing.com_sideways.T": 4.9, "gait.k_h": 1.0},
        s,
        zmp_objective,
    )
    assert not ev.feasible and ev.kind == "gait"
    assert "gait refused" in ev.cause and "\n" not in ev.cause
    assert math.isnan(ev.value)


def test_a_criterion_the_objective_cannot_measure_is_refused_before_the_study(
    tmp_path: Path,
) -> None:
    """The cart-table objective has no drive torques: one error before anything runs."""
    path = write_study(
        tmp_path,
        VARY + "[criterion]\nweights = { drive_torque_peak = 0.1 }\n",
        extra_study='objective = "zmp"',
    )
    s = load_study(path)
    with pytest.raises(CriterionError) as info:
        optimise(s, out=tmp_path / "out", trials=4, progress=False, report=False)
    msg = str(info.value)
    assert msg.startswith(f"{path}: criterion.weights.drive_torque_peak = 0.1: ")
    assert "objective 'zmp' does not measure drive_torque_peak" in msg and "\n" not in msg
    assert not (tmp_path / "out").exists()
    # an objective that cannot be checked beforehand stops at its first evaluation, not
    # with every trial pruned as "gait refused"
    with pytest.raises(CriterionError, match="drive_torque_peak"):
        evaluate(s.start, s, half_infeasible_objective)


def _real_trial(tmp_path: Path, overrides: dict[str, float]):
    """One trial of a study whose starting gait is the paper's with ``overrides``, run by
    a worker with the real ``simulation`` objective; and the same walk simulated directly."""
    from harmonic_gait.sim.simulation import simulate_walk

    gait = load_preset("paper").with_overrides(overrides)
    gait.save(tmp_path / "start.toml")
    path = write_study(tmp_path, VARY)
    path.write_text(path.read_text().replace('gait = "paper"', 'gait = "start.toml"'))
    s = load_study(path)
    assert s.objective == "simulation"
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    open_study(s, url)
    assert run_worker(s, url, 1, seed=0) == 1
    (trial,) = stored(url, s.name)
    return trial, simulate_walk(s.start, steps=s.steps)


def test_a_real_fall_prunes_the_trial_with_the_fall_as_its_cause(tmp_path: Path) -> None:
    """Issue 14: the paper's gait at 0.12 m/s falls (by tilt, at 7.85 s) after a finite
    single-support peak: without the fall check it would be scored, not pruned."""
    trial, direct = _real_trial(tmp_path, {"gait.speed": 0.12})
    assert direct.fall is not None and direct.fall.time < direct.duration
    assert math.isfinite(direct.criteria.single_support.peak)
    assert trial.state == TrialState.PRUNED and trial.value is None
    assert trial.user_attrs["infeasible"] == "fall"
    assert trial.user_attrs["cause"] == str(direct.fall)
    assert trial.user_attrs["cause"].startswith("fell at t = ")
    assert trial.user_attrs["metrics"]["fall_time"] == pytest.approx(direct.fall.time)


def test_a_zmp_outside_the_sole_prunes_the_trial(tmp_path: Path) -> None:
    """Issue 10 §3: a walk that ends on its feet but tips its support foot is infeasible.

    The margin is recomputed here from the measured centre of pressure of the support
    foot in single support: ``min(L/2 - |x|, W/2 - |y|)`` over the steady modules.
    """
    import numpy as np

    trial, direct = _real_trial(tmp_path, {"gait.com_shift": 0.30})
    assert direct.fall is None
    se = direct.series
    g = load_preset("paper").gait
    steady_modules = [m.index for m in direct.walk.modules if m.kind == "steady"]
    rows = np.arange(len(se))
    support = np.where(se.swing_side > 0, 1, 0)
    mask = se.single_support & np.isin(se.module, steady_modules) & se.contact[rows, support]
    cop = se.cop[rows, support][mask]
    margin = np.minimum(
        0.5 * g.foot_length - np.abs(cop[:, 0]), 0.5 * g.foot_width - np.abs(cop[:, 1])
    )
    assert margin.size > 0 and margin.min() < 0.0
    assert trial.state == TrialState.PRUNED and trial.value is None
    assert trial.user_attrs["infeasible"] == "zmp"
    assert trial.user_attrs["metrics"]["zmp_margin_min"] == pytest.approx(margin.min(), rel=1e-9)
    assert trial.user_attrs["cause"].startswith(
        f"ZMP left the sole: minimum margin {margin.min():.2g} m in single support"
    )


def test_convergence_data_gives_infeasible_trials_no_value() -> None:
    """Hand-made study: feasible 5 (start), 3, 4, 1 and two infeasible trials between."""
    opt = optuna.create_study(direction="minimize")
    states = [
        (TrialState.COMPLETE, 5.0, {"role": "start"}),
        (TrialState.PRUNED, None, {}),
        (TrialState.COMPLETE, 3.0, {}),
        (TrialState.PRUNED, None, {}),
        (TrialState.COMPLETE, 4.0, {}),
        (TrialState.COMPLETE, 1.0, {}),
    ]
    dist = {"x": optuna.distributions.FloatDistribution(0.0, 1.0)}
    for i, (state, value, attrs) in enumerate(states):
        opt.add_trial(
            optuna.trial.create_trial(
                state=state,
                value=value,
                params={"x": i / 10},
                distributions=dist,
                user_attrs=attrs,
            )
        )
    data = convergence_data(opt)
    assert data.number.tolist() == [0, 2, 4, 5]
    assert data.value.tolist() == [5.0, 3.0, 4.0, 1.0]
    assert data.best_so_far.tolist() == [5.0, 3.0, 3.0, 1.0]
    assert data.infeasible.tolist() == [1, 3]
    assert data.start_value == 5.0


def test_dead_workers_trials_fail_through_the_public_storage_api(tmp_path: Path) -> None:
    from harmonic_gait.tune.optimize import _host_id

    s = load_study(write_study(tmp_path, VARY))
    # no heartbeat: the trials are made by hand (ask), not by Study.optimize
    storage = optuna.storages.RDBStorage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    opt = open_study(s, storage)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        timeout=DEADLINE_S,
        check=True,
    )
    dead_pid = int(dead.stdout)
    for pid in (dead_pid, os.getpid()):
        t = opt.ask()
        t.set_user_attr("worker", {"host": _host_id(), "pid": pid})
    opt.ask()  # a process that died before naming itself: no worker, no heartbeat
    assert fail_dead_trials(opt, storage) == [0]  # the unnamed trial is young
    by_number = {t.number: t for t in opt.get_trials(deepcopy=False)}
    assert by_number[0].state == TrialState.FAIL
    assert by_number[0].user_attrs["cause"] == "worker process died"
    assert by_number[1].state == TrialState.RUNNING  # this process is alive
    assert by_number[2].state == TrialState.RUNNING
    assert fail_dead_trials(opt, storage, unnamed_after=0.0) == [2]
    by_number = {t.number: t for t in opt.get_trials(deepcopy=False)}
    assert by_number[2].state == TrialState.FAIL
    assert by_number[2].user_attrs["cause"] == "worker process died before naming itself"
    assert by_number[1].state == TrialState.RUNNING


# -- the machinery -----------------------------------------------------------------------


def test_two_workers_fill_the_budget_without_duplicates(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = load_study(write_study(tmp_path, VARY))
    url = f"sqlite:///{tmp_path / 'study.db'}"
    # the spawned workers inherit the environment: each waits at its first trial for both
    monkeypatch.setenv(GATE_DIR, str(make_gate(tmp_path / "gate", parties=2)))
    result = optimise(
        s,
        out=tmp_path / "out",
        storage=url,
        trials=24,
        jobs=2,
        objective=barrier_zmp_objective,
        progress=False,
        report=False,
    )
    trials = stored(url, s.name)
    assert_no_duplicates(trials, 24)
    assert result.counts.finished == 24
    workers = {t.user_attrs["worker"]["pid"] for t in trials if t.state == TrialState.COMPLETE}
    assert len(workers) == 2, "both worker processes ran trials"
    first = min(trials, key=lambda t: t.number)
    assert first.user_attrs.get("role") == "start" and first.params == s.x0
    assert result.start_value == pytest.approx(first.value)
    assert result.best_value <= result.start_value


def test_resume_continues_the_same_study_without_redoing(tmp_path: Path) -> None:
    s = load_study(write_study(tmp_path, VARY))
    out = tmp_path / "out"
    optimise(s, out=out, trials=8, objective=zmp_objective, progress=False, report=False)
    url = f"sqlite:///{(out / 'study.db').resolve()}"  # the default storage
    before = {t.number: (t.params, t.value) for t in stored(url, s.name)}
    assert len(before) == 8
    # the same budget again: nothing to do
    optimise(s, out=out, trials=8, objective=zmp_objective, progress=False, report=False)
    assert len(stored(url, s.name)) == 8
    # a larger budget: only the missing trials run, the old ones are untouched
    r = optimise(s, out=out, trials=14, objective=zmp_objective, progress=False, report=False)
    after = stored(url, s.name)
    assert r.counts.finished == 14 and len(after) == 14
    assert {t.number: (t.params, t.value) for t in after if t.number in before} == before
    assert sum(t.user_attrs.get("role") == "start" for t in after) == 1


def optimise_in_process(
    s: StudySpec, folder: Path, trials: int, objective
) -> list[optuna.trial.FrozenTrial]:
    """``trials`` trials of ``s`` in this process (storage ``folder/db.sqlite``), no report."""
    url = f"sqlite:///{folder / 'db.sqlite'}"
    optimise(
        s,
        out=folder,
        storage=url,
        trials=trials,
        objective=objective,
        progress=False,
        report=False,
    )
    return stored(url, s.name)


def test_infeasible_trials_are_pruned_with_their_cause(tmp_path: Path) -> None:
    s = load_study(write_study(tmp_path, VARY, extra_study='sampler = "random"'))
    trials = optimise_in_process(s, tmp_path, 30, half_infeasible_objective)
    pruned = [t for t in trials if t.state == TrialState.PRUNED]
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert pruned and complete and len(pruned) + len(complete) == 30
    for t in pruned:
        assert t.params["gait.k_h"] < 0.6 and t.value is None
        assert t.user_attrs["infeasible"] == "fall" and t.user_attrs["cause"].startswith("fell at")
    assert all(t.params["gait.k_h"] >= 0.6 for t in complete)


def always_infeasible_objective(gait, study: StudySpec) -> Evaluation:
    """Every gait tips a foot: no trial ever completes."""
    return Evaluation.infeasible(f"ZMP left the sole (k_h = {gait.gait.k_h:.3f})", "zmp")


def test_cmaes_searches_around_an_infeasible_start(tmp_path: Path) -> None:
    # Optuna's CmaEsSampler infers its space from completed trials; with none (the start
    # pruned), it drew every parameter uniformly over its range. Drawn from N(x0, sigma0^2)
    # in range units, no parameter of 15 trials may stray 5 sigma0 (p ~ 3e-5 in all).
    sigma0 = 0.02
    s = load_study(
        write_study(tmp_path, VARY, extra_study=f'sampler = "cmaes"\nsigma0 = {sigma0}')
    )
    with pytest.raises(HarmonicGaitError, match="no feasible trial among 16"):
        optimise_in_process(s, tmp_path, 16, always_infeasible_objective)
    trials = stored(f"sqlite:///{tmp_path / 'db.sqlite'}", s.name)
    assert len(trials) == 16 and all(t.state == TrialState.PRUNED for t in trials)
    spans = {p.path: p.high - p.low for p in s.parameters}
    drawn = [t for t in trials if t.user_attrs.get("role") != "start"]
    assert len(drawn) == 15
    for t in drawn:
        for path, x0 in s.x0.items():
            assert abs(t.params[path] - x0) / spans[path] < 5 * sigma0, (t.number, path)
    # ... and they are distinct draws, not the start repeated
    assert len({t.params["gait.k_h"] for t in drawn}) == 15


def test_fixed_space_cmaes_draws_optunas_points_when_the_start_completes() -> None:
    # With a feasible start, the sampler is Optuna's own: same seed, same points.
    space = {
        "a": optuna.distributions.FloatDistribution(-1.0, 2.0),
        "b": optuna.distributions.FloatDistribution(0.1, 10.0, log=True),
        "c": optuna.distributions.FloatDistribution(0.0, 1.0),
    }
    x0 = {"a": 0.5, "b": 1.0, "c": 0.3}

    def run(sampler: optuna.samplers.BaseSampler) -> list[dict[str, float]]:
        study = optuna.create_study(sampler=sampler)
        study.enqueue_trial(x0)
        study.optimize(
            lambda tr: (
                (tr.suggest_float("c", 0.0, 1.0) - 0.7) ** 2
                + (tr.suggest_float("a", -1.0, 2.0) - 1.5) ** 2
                + math.log(tr.suggest_float("b", 0.1, 10.0, log=True)) ** 2
            ),
            n_trials=25,
        )
        return [t.params for t in study.trials]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        theirs = run(optuna.samplers.CmaEsSampler(x0=x0, sigma0=0.1, seed=4))
        ours = run(FixedSpaceCmaEsSampler(space, x0=x0, sigma0=0.1, seed=4))
    assert ours == theirs
    assert len({p["a"] for p in ours}) == 25  # CMA-ES draws, not the start repeated


@pytest.mark.parametrize("sampler", ["tpe", "random", "qmc", "cmaes"])
def test_every_sampler_runs(tmp_path: Path, sampler: str) -> None:
    s = load_study(write_study(tmp_path, VARY, extra_study=f'sampler = "{sampler}"'))
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    open_study(s, make_storage(url))
    assert run_worker(s, url, 6, seed=1, objective=zmp_objective) == 6
    assert_no_duplicates(stored(url, s.name), 6)


def test_gp_sampler_needs_torch_or_runs(tmp_path: Path) -> None:
    """Without PyTorch: one line naming what to install, before anything is created;
    with it: the trials complete."""
    import importlib.util

    s = load_study(write_study(tmp_path, VARY, extra_study='sampler = "gp"'))
    url = f"sqlite:///{tmp_path / 'db' / 'study.db'}"
    if importlib.util.find_spec("torch") is None:
        with pytest.raises(ConfigError) as info:
            optimise(s, out=tmp_path / "out", storage=url, trials=3, progress=False)
        msg = str(info.value)
        assert info.value.field == "study.sampler" and "\n" not in msg
        assert "needs PyTorch (pip install torch)" in msg
        assert not (tmp_path / "out").exists() and not (tmp_path / "db").exists()
    else:  # torch is optional: where it is installed, GP sampling runs
        open_study(s, url)
        assert run_worker(s, url, 3, seed=1, objective=zmp_objective) == 3
        assert count_trials(stored(url, s.name)).complete == 3


def test_a_changed_study_file_is_refused_on_the_same_storage(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    open_study(load_study(write_study(tmp_path, VARY)), url)
    changed = load_study(write_study(tmp_path, VARY.replace("[0.4, 1.0]", "[0.5, 1.0]")))
    with pytest.raises(ConfigError, match=r"differs in: parameters"):
        open_study(changed, url)


def _cli(study: Path, out: Path, *args: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "harmonic_gait.cli",
        "optimize",
        str(study),
        "--out",
        str(out),
        "--no-progress",
        *args,
    ]


def _env(gate: Path) -> dict[str, str]:
    """The environment of a CLI run: this folder importable, the gate folder named."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    env[GATE_DIR] = str(gate)
    return env


def test_kill_9_loses_only_the_running_trials(tmp_path: Path) -> None:
    study = write_study(
        tmp_path,
        VARY,
        name="killed",
        extra_study='objective = "test_optimize:gated_zmp_objective"\nheartbeat = 2',
    )
    out = tmp_path / "out"
    url = f"sqlite:///{(out / 'study.db').resolve()}"
    cmd = _cli(study, out, "--trials", "24", "--jobs", "2", "--no-report")
    # six evaluations run; the next ones (one per worker) block until the gate opens
    gate = make_gate(tmp_path / "gate", free_calls=6)
    log = tmp_path / "killed.log"
    with log.open("w") as sink:
        proc = subprocess.Popen(cmd, env=_env(gate), stdout=sink, stderr=subprocess.STDOUT)

    def progress() -> bool:
        # both workers blocked inside a trial (calls 6 and 7 made, both trials RUNNING in
        # the database). The calls before them finished 5 or 6 trials: when both workers
        # pop the enqueued start trial (optuna/optuna#4621) one of the six free calls
        # evaluates it a second time and its tell is refused (run_worker).
        if not (gate / "call-7").exists():
            return False
        try:
            trials = stored(url, "killed")
        except Exception:  # the run is still creating the database and the study
            return False
        c = count_trials(trials)
        return c.running == 2 and c.finished >= 5

    try:
        _wait_for(
            lambda: progress() or proc.poll() is not None,
            DEADLINE_S,
            "6 finished trials and both workers blocked in a trial",
            poll=0.2,
        )
        assert proc.poll() is None, log.read_text()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=DEADLINE_S)
    before = {
        t.number: (t.params, t.value)
        for t in stored(url, "killed")
        if t.state == TrialState.COMPLETE
    }
    running = [t for t in stored(url, "killed") if t.state == TrialState.RUNNING]
    assert running, "the kill should catch trials running"
    # the workers die with their parent (no orphan keeps writing)
    pids = {
        t.user_attrs["worker"]["pid"] for t in stored(url, "killed") if "worker" in t.user_attrs
    }

    def workers_gone() -> bool:
        from harmonic_gait.tune.optimize import _pid_alive

        return not any(_pid_alive(p) for p in pids)

    _wait_for(workers_gone, DEADLINE_S, "the worker processes to die with the killed parent")
    # the same command again continues the study, the gate open
    (gate / "open").touch()
    done = subprocess.run(cmd, env=_env(gate), capture_output=True, text=True, timeout=DEADLINE_S)
    assert done.returncode == 0, done.stdout + done.stderr
    after = stored(url, "killed")
    assert {t.number: (t.params, t.value) for t in after if t.number in before} == before
    assert count_trials(after).finished == 24
    # the trials that were running are lost, marked FAIL at once: they name their dead process
    lost = [t for t in after if t.number in {r.number for r in running}]
    assert len(lost) == 2 and all(t.state == TrialState.FAIL for t in lost)
    assert all(t.user_attrs["cause"] == "worker process died" for t in lost)
    assert all("metrics" not in t.user_attrs for t in lost)
    assert_no_duplicates(after, 24)
    assert (out / "best_gait.toml").is_file() and (out / "trials.csv").is_file()


# -- the real objective: the best gait file reproduces the best trial --------------------


def labelled_zmp_objective(gait, study: StudySpec) -> Evaluation:
    """The cart-table objective, with its own label and rule for the files."""
    return zmp_objective(gait, study)


labelled_zmp_objective.value_label = "Cart-table peak plus nothing [N·m]"  # type: ignore[attr-defined]
labelled_zmp_objective.feasibility = "any gait the generator accepts"  # type: ignore[attr-defined]


def test_an_objective_states_its_value_and_feasibility_in_the_files(tmp_path: Path) -> None:
    s = load_study(write_study(tmp_path, VARY, extra_study='sampler = "random"'))
    out = tmp_path / "out"
    optimise(s, out=out, trials=3, objective=labelled_zmp_objective, progress=False)
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "- feasible: any gait the generator accepts" in report
    assert "ZMP never left the support sole" not in report  # not the built-in rule
    header = (out / "best_gait.toml").read_text(encoding="utf-8")
    assert "# Cart-table peak plus nothing [N·m] over 1 steady steps:" in header


def criterion_labelled_zmp_objective(gait, study: StudySpec) -> Evaluation:
    """The cart-table objective, whose label names the study's criterion."""
    return zmp_objective(gait, study)


criterion_labelled_zmp_objective.value_label = "Bound of {criterion}"  # type: ignore[attr-defined]


def test_an_objective_label_names_the_studys_criterion(tmp_path: Path) -> None:
    s = load_study(write_study(tmp_path, VARY, extra_study='sampler = "random"'))
    out = tmp_path / "out"
    optimise(
        s,
        out=out,
        trials=2,
        objective=criterion_labelled_zmp_objective,
        progress=False,
        report=False,
    )
    header = (out / "best_gait.toml").read_text(encoding="utf-8")
    assert f"# Bound of {s.criterion.label} over 1 steady steps:" in header


def test_best_gait_file_reproduces_the_best_trial(tmp_path: Path) -> None:
    path = write_study(
        tmp_path, VARY.replace("[0.4, 1.0]", "[0.8, 1.0]"), extra_study='sampler = "random"'
    )
    s = load_study(path)
    out = tmp_path / "out"
    r = optimise(s, out=out, trials=3, jobs=1, progress=False, report=True)
    assert r.counts.finished == 3
    gait = load_gait(out / "best_gait.toml")
    assert gait.gait.name == "paper-optimised"
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "ZMP never left the support sole in single support of the steady modules" in report
    assert gait.gait.steps == load_preset("paper").gait.steps  # not the study's 1 step
    again = evaluate(gait, s, simulation_objective)
    assert again.feasible
    assert again.value == pytest.approx(r.best_value, rel=1e-9, abs=1e-9)
    text = (out / "best_gait.toml").read_text()
    assert text.startswith("# Optimised gait: trial") and "study 's'" in text
    report = (out / "report.md").read_text()
    assert "## Before and after" in report and "peak_single_support" in report
    for name in ("convergence.png", "foot_moments.png", "trials.csv"):
        assert (out / name).stat().st_size > 0
    header = (out / "trials.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["number", "state", "value"] and "timing.com_sideways.t_b" in header


# -- several machines: a real PostgreSQL server on loopback ------------------------------

PG_BINARIES = ("initdb", "pg_ctl", "postgres")


def _pg_bin_dir() -> Path | None:
    """Folder of the PostgreSQL server binaries: on PATH, else Debian's newest
    ``/usr/lib/postgresql/<version>/bin``."""
    found = shutil.which("initdb")
    if found:
        return Path(found).resolve().parent
    versions = sorted(
        Path("/usr/lib/postgresql").glob("*/bin/initdb"),
        key=lambda p: int(p.parent.parent.name) if p.parent.parent.name.isdigit() else 0,
    )
    return versions[-1].parent if versions else None


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def postgres() -> Iterator[str]:
    """A throwaway PostgreSQL server on 127.0.0.1 (as an unprivileged user when root)."""
    bin_dir = _pg_bin_dir()
    missing = [b for b in PG_BINARIES if bin_dir is None or not (bin_dir / b).exists()]
    if missing:
        pytest.fail(
            f"PostgreSQL server binaries not found: {', '.join(missing)}. The multi-machine "
            "test needs a PostgreSQL server (>= 12): install it (e.g. apt-get install "
            "postgresql; its bin folder /usr/lib/postgresql/<v>/bin is found by itself) and "
            "psycopg2-binary (pip install 'harmonic-gait[postgres]')."
        )
    try:
        import psycopg2
    except ImportError:
        pytest.fail("psycopg2 is missing: pip install 'harmonic-gait[postgres]' (psycopg2-binary)")
    # not under pytest's tmp folder: that is private to root, and the server runs as nobody
    root = Path(tempfile.mkdtemp(prefix="hgait-pg-"))
    as_user: list[str] = []
    if os.geteuid() == 0:  # postgres refuses to run as root
        shutil.chown(root, "nobody", "nogroup" if _group_exists("nogroup") else "nobody")
        os.chmod(root, 0o700)
        as_user = ["runuser", "-u", "nobody", "--"]
    data = root / "data"
    port = _free_port()

    def run(*cmd: str) -> None:
        exe = str(bin_dir / cmd[0])
        proc = subprocess.run(
            [*as_user, exe, *cmd[1:]], capture_output=True, text=True, timeout=120
        )
        if proc.returncode != 0:
            shutil.rmtree(root, ignore_errors=True)
            pytest.fail(f"{cmd[0]} failed ({proc.returncode}): {proc.stderr.strip()}")

    run("initdb", "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8")
    opts = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c max_connections=50"
    run("pg_ctl", "-D", str(data), "-l", str(root / "server.log"), "-o", opts, "-w", "start")
    try:
        conn = psycopg2.connect(host="127.0.0.1", port=port, user="postgres", dbname="postgres")
        conn.autocommit = True
        conn.cursor().execute("CREATE DATABASE optuna")
        conn.close()
        yield f"postgresql+psycopg2://postgres@127.0.0.1:{port}/optuna"
    finally:
        subprocess.run(
            [*as_user, str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"],
            capture_output=True,
            timeout=120,
        )
        shutil.rmtree(root, ignore_errors=True)


def _group_exists(name: str) -> bool:
    import grp

    try:
        grp.getgrnam(name)
    except KeyError:
        return False
    return True


def test_two_machines_share_one_study_through_postgresql(tmp_path: Path, postgres: str) -> None:
    """Two ``hgait optimize`` processes (two "machines") on one PostgreSQL study."""
    study = write_study(
        tmp_path,
        VARY,
        name="shared",
        extra_study='objective = "test_optimize:barrier_zmp_objective"',
    )
    budget = 16
    # each machine's first trial waits until the other has started one: both run trials
    gate = make_gate(tmp_path / "gate", parties=2)
    logs = [tmp_path / f"machine{i}.log" for i in range(2)]
    procs = []
    for i, log in enumerate(logs):
        with log.open("w") as sink:
            cmd = _cli(
                study, tmp_path / f"machine{i}", "--storage", postgres, "--trials", str(budget)
            )
            procs.append(
                subprocess.Popen(
                    [*cmd, "--no-report"], env=_env(gate), stdout=sink, stderr=subprocess.STDOUT
                )
            )

    def report() -> str:
        states = [(t.number, t.state.name, t.user_attrs) for t in stored(postgres, "shared")]
        texts = [f"--- {log.name} ---\n{log.read_text()}" for log in logs]
        return "\n".join([*texts, f"trials: {states}"])

    try:
        # both done, or one failed (the other would wait at the barrier: stop it)
        _wait_for(
            lambda: (
                all(p.poll() is not None for p in procs)
                or any(p.poll() not in (None, 0) for p in procs)
            ),
            DEADLINE_S,
            "both machines to finish",
            poll=0.2,
        )
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{report()}") from None
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=DEADLINE_S)
    assert [p.returncode for p in procs] == [0, 0], report()
    trials = stored(postgres, "shared")
    assert_no_duplicates(trials, budget)
    pids = {t.user_attrs["worker"]["pid"] for t in trials if t.state == TrialState.COMPLETE}
    assert len(pids) == 2, "both machines ran trials"
    assert (
        sum(t.user_attrs.get("role") == "start" for t in trials if t.state == TrialState.COMPLETE)
        >= 1
    )
    for i in range(2):
        assert (tmp_path / f"machine{i}" / "best_gait.toml").is_file()


@pytest.mark.parametrize(
    ("preset", "window", "ratio"),
    [
        # issue 5's result: the paper's window, at most half the paper preset's peak
        ("paper-single-support-optimised", "single_support", 0.5),
        # the whole-walk study (docs/method.md §8.9): start and stop modules and double
        # support included, tuned with the compliance feedforward of §7.10 (which the
        # preset names, so simulate_walk uses it) against the paper's open loop
        ("paper-optimised", "whole_walk", 0.5),
    ],
)
def test_shipped_optimised_gaits_lower_the_papers_peak(preset: str, window: str, ratio: float):
    """An optimised preset against the paper preset: same speed and step, no fall, a peak
    foot moment over its study's window at most ``ratio`` times the paper's, the speed
    within 5 % (4 steady steps here; the 20-step figures are in the preset's header)."""
    from harmonic_gait.sim.simulation import simulate_walk

    paper = load_preset("paper")
    tuned = load_preset(preset)
    assert (tuned.gait.speed, tuned.gait.step_length) == (paper.gait.speed, paper.gait.step_length)
    before = simulate_walk(paper, steps=4)
    after = simulate_walk(tuned, steps=4)
    assert not before.feedforward and after.feedforward is bool(tuned.gait.feedforward)
    assert not before.fell and not after.fell
    peak = getattr(after.criteria, window).peak
    assert peak <= ratio * getattr(before.criteria, window).peak
    assert after.criteria.mean_speed == pytest.approx(0.08, rel=0.05)


def test_a_trial_finished_by_another_worker_is_recognised(tmp_path: Path) -> None:
    """The double pop of an enqueued trial (optuna/optuna#4621): a worker whose tell is
    refused goes on only when the stored trial is finished; an objective error (FAIL)
    or no trial at all is re-raised."""
    from harmonic_gait.tune.optimize import _taken_by_another_worker

    opt = optuna.create_study(storage=f"sqlite:///{tmp_path / 'race.db'}")
    opt.add_trial(optuna.trial.create_trial(state=TrialState.COMPLETE, value=1.0))
    opt.add_trial(optuna.trial.create_trial(state=TrialState.FAIL))
    opt.add_trial(optuna.trial.create_trial(state=TrialState.PRUNED))
    assert _taken_by_another_worker(opt, [0]) is True
    assert _taken_by_another_worker(opt, [1]) is False
    assert _taken_by_another_worker(opt, [2]) is True
    assert _taken_by_another_worker(opt, []) is False
    assert _taken_by_another_worker(opt, [7]) is False
