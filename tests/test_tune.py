"""``hgait tune`` (docs/method.md §15): the whole-walk criterion, the feasibility deficit,
the search space, and small tunes that must reproduce and resume.

The criterion and the deficit are checked on a hand-made run whose window boundaries
are written out here; the tunes run the real objectives on the laboratory biped with a
budget of a few trials.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.gaitfile import Gait, load_gait, load_preset
from harmonic_gait.robot.robotfile import LAB_BIPED
from harmonic_gait.sim.criteria import compute_criteria
from harmonic_gait.sim.drives import SimulationConfig
from harmonic_gait.sim.simulation import FallEvent, SimulationResult
from harmonic_gait.tune.objective import simulation_evaluation
from harmonic_gait.tune.tuning import (
    EDGE_PENALTY_NM,
    SPEED_TOLERANCE,
    WHOLE_WALK,
    edge_penalised_evaluation,
    feasibility_deficit,
    tune_gait,
    tune_parameters,
)
from synthetic import DT, plan_of, series_of, timeline

GAIT = load_preset("paper")
KINDS = ("start", "steady", "stop")


PLAN = plan_of(KINDS, GAIT)


def hand_made_run(spikes: dict[float, float], cop_x: dict[float, float]) -> SimulationResult:
    """Three modules sampled every 0.1 s: both feet at |M_h| = 10 N·m (M_x = 6, M_y = -8),
    the swing foot off the ground in single support, a moment of ``spikes[t]`` on the
    support foot (both feet in double support) at the listed times [s], and the support
    foot's CoP at ``cop_x[t]`` [m] forward of the sole centre (0 elsewhere)."""
    tl = timeline(tuple(1 if i % 2 == 0 else -1 for i in range(len(KINDS))))
    t, single, support, contact = tl.t, tl.single_support, tl.support, tl.contact
    size = np.full((t.size, 2), 1.0)  # |M_h| = 10 * size
    cop = np.zeros((t.size, 2, 2))
    for when, m in spikes.items():
        i = round(when / DT)
        feet = [support[i]] if single[i] else [0, 1]
        size[i, feet] = m / 10.0
    for when, x in cop_x.items():
        i = round(when / DT)
        cop[i, support[i], 0] = x
    moment = np.zeros((t.size, 2, 3))
    moment[..., 0] = 6.0 * size
    moment[..., 1] = -8.0 * size
    force = np.zeros((t.size, 2, 3))
    force[..., 2] = np.where(contact, 1000.0, 0.0)
    com = np.zeros((t.size, 3))
    com[:, 0] = GAIT.gait.speed * t  # walks exactly the planned speed
    series = series_of(tl, foot_moment=moment, foot_force=force, cop=cop, com=com)
    end = float(t[-1])
    criteria = compute_criteria(
        series, walk=PLAN, end_time=end, torque_limit=1e9, velocity_limit=1e9
    )
    return SimulationResult(
        status="completed",
        fall=None,
        series=series,
        criteria=criteria,
        config=SimulationConfig(),
        duration=end,
        wall_time={"simulation": 0.0, "ik": 0.0},
        robot="hand-made",
    )


# The whole walk is t in [0.5, 5.5] s: first planned lift-off (start module, local 0.5 s)
# to last planned touch-down (stop module, local 1.5 s).
HALF_SOLE = 0.5 * GAIT.gait.foot_length


@pytest.mark.parametrize(
    ("spikes", "expected"),
    [
        ({}, 10.0),
        ({0.4: 900.0, 5.6: 800.0}, 10.0),  # standing before lift-off and after touch-down
        ({0.5: 300.0}, 300.0),  # the first lift-off sample is in
        ({5.5: 250.0}, 250.0),  # the last touch-down sample is in
        ({2.2: 400.0, 0.4: 900.0}, 400.0),  # double support between steps counts
        ({1.0: 120.0, 3.0: 130.0, 5.0: 140.0}, 140.0),  # start, steady and stop modules
    ],
)
def test_the_whole_walk_criterion_is_the_peak_from_first_lift_off_to_last_touch_down(
    spikes: dict[float, float], expected: float
) -> None:
    ev = simulation_evaluation(hand_made_run(spikes, {}), WHOLE_WALK)
    assert ev.feasible
    assert ev.value == pytest.approx(expected, rel=1e-12)
    assert ev.metrics["peak_whole_walk"] == pytest.approx(expected, rel=1e-12)


SOLE = (GAIT.gait.foot_length, GAIT.gait.foot_width)
SINGLE_SUPPORT_SAMPLES = 3 * 11
"""Single-support samples of the hand-made run: local 0.5 s to 1.5 s of each module."""


def test_a_tipping_foot_anywhere_in_the_whole_walk_is_infeasible_and_its_deficit_its_time() -> (
    None
):
    speed = GAIT.gait.speed
    # CoP 1 cm past the toe edge twice in the start module's single support (not steady)
    run = hand_made_run({}, {1.0: HALF_SOLE + 0.01, 1.1: HALF_SOLE + 0.001})
    assert run.criteria.zmp_margin_min >= 0.0  # the steady part alone looks fine
    ev = simulation_evaluation(run, WHOLE_WALK)
    assert (ev.feasible, ev.kind) == (False, "zmp")
    assert "of the whole walk" in ev.cause
    # deficit: the share of the single-support samples on the edge, 2 of 33
    assert feasibility_deficit(run, SOLE, speed) == pytest.approx(2 / SINGLE_SUPPORT_SAMPLES)
    # at the very edge is not past it; in double support or standing it does not count
    edge = hand_made_run({}, {1.0: HALF_SOLE, 1.2: -HALF_SOLE - 0.01, 2.2: HALF_SOLE + 0.01})
    assert feasibility_deficit(edge, SOLE, speed) == pytest.approx(1 / SINGLE_SUPPORT_SAMPLES)
    standing = hand_made_run({}, {0.3: HALF_SOLE + 0.05, 5.7: HALF_SOLE + 0.05})
    assert simulation_evaluation(standing, WHOLE_WALK).feasible
    assert feasibility_deficit(standing, SOLE, speed) == 0.0


def test_the_edge_penalty_charges_the_time_on_an_edge_outside_the_steady_steps() -> None:
    # two samples past the toe edge in the start module's single support: feasible, the
    # criterion (10 N·m, a 120 N·m spike) plus the penalty for 2 of the 33 samples
    run = hand_made_run({1.2: 120.0}, {1.0: HALF_SOLE + 0.01, 1.1: HALF_SOLE + 0.001})
    ev = edge_penalised_evaluation(run, GAIT, WHOLE_WALK)
    assert ev.feasible
    assert ev.value == pytest.approx(120.0 + EDGE_PENALTY_NM * 2 / SINGLE_SUPPORT_SAMPLES)
    # no edge: the criterion alone, as the hard rule gives it
    clean = hand_made_run({1.2: 120.0}, {})
    assert edge_penalised_evaluation(clean, GAIT, WHOLE_WALK).value == pytest.approx(120.0)
    assert simulation_evaluation(clean, WHOLE_WALK).value == pytest.approx(120.0)
    # an edge in a steady step stays infeasible
    steady = hand_made_run({}, {3.0: HALF_SOLE + 0.01})
    assert edge_penalised_evaluation(steady, GAIT, WHOLE_WALK).kind == "zmp"


def test_a_fall_has_a_deficit_above_one_smaller_the_later_it_falls() -> None:
    run = hand_made_run({}, {})
    speed = GAIT.gait.speed
    early = replace(run, fall=FallEvent(1.5, "tilt", "x"), status="fell")
    late = replace(run, fall=FallEvent(4.5, "tilt", "x"), status="fell")
    # 1 + (T - t_fall) / T with T = 6 s
    assert feasibility_deficit(early, SOLE, speed) == pytest.approx(1.0 + 4.5 / 6.0)
    assert feasibility_deficit(late, SOLE, speed) == pytest.approx(1.0 + 1.5 / 6.0)


def test_a_walk_off_the_requested_speed_has_a_deficit_beyond_the_tolerance() -> None:
    run = hand_made_run({}, {})
    measured = run.criteria.mean_speed
    assert measured == pytest.approx(GAIT.gait.speed, rel=1e-9)
    # asked for 10 % faster than it walks: |v_meas / v - 1| = 1 - 1 / 1.1
    error = 1.0 - 1.0 / 1.1
    assert feasibility_deficit(run, SOLE, 1.1 * measured) == pytest.approx(
        error - SPEED_TOLERANCE, rel=1e-9
    )
    assert feasibility_deficit(run, SOLE, 1.04 * measured) == 0.0  # within 5 %


# -- the search space --------------------------------------------------------------------


def _off_grid(gait: Gait) -> Gait:
    """``gait`` with its times off the gait file's 1e-6 grid, as a fitted gait's are (a
    fit at 0.08 m/s gave ``T = 1.2336144``): every other window moved by 4.4e-7 s, and
    ``lower_slow`` stretched to end 6e-7 s before its module does, so that its duration
    is its own upper bound and lies 4e-7 s above a grid point."""
    doc = gait.to_dict()
    for window in doc["timing"].values():
        if isinstance(window, dict):
            window["t_b"] += 4.4e-7
            window["T"] += 4.4e-7
    slow = doc["timing"]["lower_slow"]
    slow["t_b"] = gait.timing.lower_slow.t_b
    slow["T"] = doc["timing"]["module_duration"] - slow["t_b"] - 6e-7
    return Gait.from_dict(doc)


@pytest.mark.parametrize("start", [GAIT, _off_grid(GAIT)], ids=["paper", "off-grid"])
def test_the_search_space_holds_the_start_and_keeps_each_window_in_its_module(start) -> None:
    vary, elements = tune_parameters(start)
    T_m = start.timing.module_duration
    n = len(start.element)
    assert [e["modules"] for e in elements] == ["start", "start"]
    assert all(e["H"] == 0.0 for e in elements)  # the first trial is the start gait
    gait = Gait.from_dict({**start.to_dict(), "element": [*start.to_dict()["element"], *elements]})
    for path, (low, high) in vary.items():
        parts = path.split(".")
        if parts[0] == "element":
            value = gait.to_dict()["element"][int(parts[1])][parts[2]]
        else:
            value = gait.to_dict()[parts[0]]
            for p in parts[1:]:
                value = value[p]
        assert low < high and low <= value <= high, path
        assert round(low, 6) == low and round(high, 6) == high, path  # on the file grid
    for name in ("lift", "transfer", "lower_slow"):
        t_b_high = vary[f"timing.{name}.t_b"][1]
        t_b, T = getattr(start.timing, name).t_b, getattr(start.timing, name).T
        assert t_b_high + T <= T_m + 2e-6  # shifting alone never leaves the module
        assert t_b_high + vary[f"timing.{name}.T"][1] <= T_m + 3e-6  # nor both upper bounds
        assert t_b_high == pytest.approx(min(t_b + 0.08 * T_m, T_m - T), abs=1e-6)
    assert f"element.{n}.H" in vary and f"element.{n + 1}.H" in vary
    assert vary[f"element.{n + 1}.H"] == [-start.gait.foot_width / 4, start.gait.foot_width / 4]


# -- small tunes -------------------------------------------------------------------------

SPEED = 0.25
"""A speed at which the paper preset falls in its first steps: cheap trials, and a first
stage that cannot finish in a few of them."""
TUNE_STEPS = 1
TRIALS = 3


def _small_tune(out: Path, *, trials: int = TRIALS) -> HarmonicGaitError:
    """A tune from the paper preset at :data:`SPEED`: no walk stands in ``trials`` trials,
    so it stops with its one-line error after stage one (returned)."""
    with pytest.raises(HarmonicGaitError) as info:
        tune_gait(
            None,
            SPEED,
            out=out,
            trials=trials,
            steps=TUNE_STEPS,
            seed=1,
            name="small",
            initial=load_preset("paper"),
            progress=False,
        )
    return info.value


def _trials(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _body(path: Path) -> str:
    """A gait file without its comment lines (they name the folder)."""
    return "\n".join(line for line in path.read_text().splitlines() if not line.startswith("#"))


def test_a_small_tune_with_one_job_is_reproducible(tmp_path: Path) -> None:
    a = _small_tune(tmp_path / "a")
    b = _small_tune(tmp_path / "b")
    assert str(a).startswith(f"no walk of {TRIALS} trials stood the whole walk (least deficit ")
    assert str(a).replace(str(tmp_path / "a"), "") == str(b).replace(str(tmp_path / "b"), "")
    rows_a = _trials(tmp_path / "a" / "feasibility" / "trials.csv")
    rows_b = _trials(tmp_path / "b" / "feasibility" / "trials.csv")
    assert len(rows_a) == TRIALS and rows_a[0]["role"] == "start"

    def kept(rows: list[dict[str, str]]) -> list[dict[str, str]]:
        return [{k: v for k, v in r.items() if k != "duration_s"} for r in rows]

    assert kept(rows_a) == kept(rows_b)  # same parameters, same values, trial by trial
    assert len({r["timing.lift.t_b"] for r in rows_a}) == TRIALS  # CMA-ES moved
    # the closest walk: a fall, valued 1 + (T - t_fall) / T, the least of the three
    values = [float(r["value"]) for r in rows_a if r["value"]]
    best = min(values)
    fall = next(float(r["fall_time"]) for r in rows_a if r["value"] and float(r["value"]) == best)
    assert 1.0 < best < 2.0 and fall > 0.0
    assert f"least deficit {best:.3g}" in str(a)
    best_a = tmp_path / "a" / "feasibility" / "feasible_gait.toml"
    assert _body(best_a) == _body(tmp_path / "b" / "feasibility" / "feasible_gait.toml")
    assert load_gait(best_a).gait.speed == SPEED


def _finished(db: Path, study: str) -> dict[int, float | None]:
    """Finished trials of ``study`` in the SQLite storage: number -> value."""
    if not db.is_file():
        return {}
    try:
        with sqlite3.connect(db, timeout=5) as con:
            rows = con.execute(
                "select t.number, v.value from trials t join studies s using (study_id) "
                "left join trial_values v using (trial_id) "
                "where s.study_name = ? and t.state in ('COMPLETE', 'PRUNED')",
                (study,),
            ).fetchall()
    except sqlite3.OperationalError:  # the tables are being created
        return {}
    return {int(n): v for n, v in rows}


def test_a_killed_tune_continues_where_it_stopped(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    trials = TRIALS + 1
    code = textwrap.dedent(
        f"""
        from pathlib import Path
        from harmonic_gait.gait.gaitfile import load_preset
        from harmonic_gait.tune.tuning import tune_gait
        tune_gait(None, {SPEED}, out=Path({str(out)!r}), trials={trials}, steps={TUNE_STEPS},
                  seed=1, name="small", initial=load_preset("paper"), progress=False)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    db = out / "study.db"
    deadline = time.monotonic() + 300.0
    try:
        while len(_finished(db, "feasibility")) < 2:
            assert proc.poll() is None, "the tune ended before it could be interrupted"
            assert time.monotonic() < deadline, "no two trials finished in time"
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = _finished(db, "feasibility")
    assert 2 <= len(before) < trials
    assert not (out / "feasibility" / "trials.csv").exists()  # killed before its results
    _small_tune(out, trials=trials)
    after = _finished(db, "feasibility")
    # nothing lost, nothing done twice: the trials of the killed run are kept as they were,
    # and the budget counts them
    assert {n: after[n] for n in before} == before
    assert len(after) == trials
    rows = _trials(out / "feasibility" / "trials.csv")
    assert sum(r["state"] in ("COMPLETE", "PRUNED") for r in rows) == trials
    assert sum(r["role"] == "start" for r in rows) == 1  # the start was not enqueued again


def test_a_folder_holding_another_tune_is_refused_before_any_work(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    out.mkdir()
    request = {"robot": str(LAB_BIPED), "speed": 0.15, "step_length": 0.4, "steps": 4, "seed": 1}
    (out / "tune.json").write_text(json.dumps(request))
    with pytest.raises(ConfigError) as info:
        tune_gait(None, 0.25, out=out, trials=1)
    assert str(info.value) == (
        f"--out: out = {str(out)!r}: holds a tune with speed = 0.15 (this one has 0.25); run "
        "it again with the same arguments to continue it, or choose another folder"
    )
    assert sorted(p.name for p in out.iterdir()) == ["tune.json"]


@pytest.mark.parametrize(("stored", "asked"), [(True, False), (False, True)])
def test_a_folder_holding_a_tune_of_the_other_loop_is_refused(
    tmp_path: Path, stored: bool, asked: bool
) -> None:
    """An open-loop tune does not continue a closed-loop one (docs/method.md §16.7), nor
    the other way round: the request names the loop when it is closed."""
    out = tmp_path / "tune"
    out.mkdir()
    request = {"robot": str(LAB_BIPED), "speed": 0.15, "step_length": 0.4, "steps": 4, "seed": 1}
    if stored:
        request["stabiliser"] = True
    (out / "tune.json").write_text(json.dumps(request))
    with pytest.raises(ConfigError) as info:
        tune_gait(None, 0.15, out=out, trials=1, stabiliser=asked)
    message = str(info.value)
    assert "holds a tune with stabiliser = " in message and "\n" not in message
    assert sorted(p.name for p in out.iterdir()) == ["tune.json"]


# -- the shipped tunes -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "speed", "least_margin"),
    [("paper-v0.15", 0.15, 0.0), ("paper-v0.25", 0.25, 1e-3)],
)
def test_the_faster_presets_walk_ten_steady_steps_at_their_speed(
    name: str, speed: float, least_margin: float
) -> None:
    """The tunes of docs/method.md §15.5-§15.6: no fall over 10 steady steps, the steady
    mean speed within 5 % of the request, the ZMP on the sole over the whole walk;
    ``paper-v0.25`` (hand-corrected, §15.6) with at least 1 mm to spare."""
    from harmonic_gait.sim.simulation import simulate_walk

    gait = load_preset(name)
    assert (gait.gait.speed, gait.gait.step_length) == (speed, 0.4)
    r = simulate_walk(gait, steps=10)
    assert not r.fell
    assert r.criteria.mean_speed == pytest.approx(speed, rel=SPEED_TOLERANCE)
    assert r.criteria.whole_walk_zmp_margin_min >= least_margin
