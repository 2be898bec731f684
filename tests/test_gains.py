"""The stabiliser's gain search and studies closed loop (docs/method.md §16.6–§16.7)."""

from __future__ import annotations

import math

import optuna
import pytest

from harmonic_gait.control.stabiliser import StabiliserConfig, stabiliser_config
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.sim.perturbations import Perturbations, Push
from harmonic_gait.sim.simulation import NO_CORRECTION, SimOptions, simulate_walk
from harmonic_gait.tune.gains import (
    FALL_SCORE,
    GAIN_SPACE,
    GainCase,
    config_of,
    gain_params,
    score_gains,
    tune_gains,
)
from harmonic_gait.tune.objective import simulate_study_walk
from harmonic_gait.tune.optimize import study_fingerprint
from harmonic_gait.tune.study import study_from_dict


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def test_searched_gains_land_in_their_fields_and_nothing_else_moves():
    """The two damping names fill the tuple's roll and pitch entries, the others their own
    fields; every field not searched keeps the base's value; the inverse gives them back."""
    base = StabiliserConfig(ankle_limit=0.2, cop_limit=(0.1, 0.06))
    params = {name: 0.5 * (low + high) for name, (low, high, _) in GAIN_SPACE.items()}
    params["ankle_damping_roll"], params["ankle_damping_pitch"] = 1234.0, 567.0
    cfg = config_of(base, params)
    assert cfg.ankle_damping == (1234.0, 567.0)
    assert cfg.dcm_gain == pytest.approx(4.0)  # the middle of [0, 8]
    assert cfg.planned_cop_weight == pytest.approx(0.5)
    assert (cfg.ankle_limit, cfg.cop_limit, cfg.rate) == (0.2, (0.1, 0.06), base.rate)
    assert gain_params(cfg) == pytest.approx(params)
    only_pitch = config_of(base, {"ankle_damping_pitch": 300.0})
    assert only_pitch.ankle_damping == (base.ankle_damping[0], 300.0)


def test_a_gain_the_table_refuses_is_a_config_error():
    """Named whole: an unknown name with the searched names listed, and a value the
    [stabiliser] table refuses, from the gain search."""
    with pytest.raises(ConfigError) as info:
        config_of(StabiliserConfig(), {"ankle_gain": 1.0})
    assert str(info.value) == (
        f"<library call>: gains = 'ankle_gain': one of {', '.join(GAIN_SPACE)}"
    )
    assert list(GAIN_SPACE)[:2] == ["ankle_damping_roll", "ankle_damping_pitch"]
    with pytest.raises(ConfigError) as info:
        config_of(StabiliserConfig(), {"ankle_damping_roll": -1.0})
    assert info.value.source == "<gain search>"
    assert info.value.field == "stabiliser.ankle_damping"
    assert str(info.value).startswith("<gain search>: stabiliser.ankle_damping = [-1.0, ")


def test_score_is_the_worse_of_the_two_target_ratios(robot):
    """On the paper's start and stop modules: the figures are those of an independent
    stabilised run through simulate_walk, the open loop those of an open-loop run, and
    the score the larger of peak / (0.3 open) in single support and peak / (0.5 open)
    over the whole walk; a gait that falls open loop only has to walk (scored=False)."""
    gait = load_preset("paper")
    cfg = stabiliser_config(robot)
    case = GainCase("level", gait, 0)
    case.prepare(robot)
    open_loop = simulate_walk(gait, robot, steps=0).criteria
    assert case.open_single_support == pytest.approx(open_loop.whole_walk_single_support.peak)
    assert case.open_whole_walk == pytest.approx(open_loop.whole_walk.peak)
    score = score_gains(cfg, [case])
    closed = simulate_walk(gait, robot, steps=0, options=SimOptions(stabiliser=cfg)).criteria
    ss, whole = closed.whole_walk_single_support.peak, closed.whole_walk.peak
    assert score.feasible
    assert score.figures["level"]["single_support"] == pytest.approx(ss)
    assert score.figures["level"]["whole_walk"] == pytest.approx(whole)
    expected = max(
        ss / (0.3 * open_loop.whole_walk_single_support.peak),
        whole / (0.5 * open_loop.whole_walk.peak),
    )
    assert score.value == pytest.approx(expected)
    assert math.isnan(score.figures["level"]["mean_speed"])  # no steady step: not judged


def test_a_fall_scores_above_every_walk_and_later_is_better(robot):
    """The push of test_stabiliser (600 N to the right, 0.1 s, mid single support of the
    start module) with every correction zero: the robot falls as open loop, so the case
    (scored=False: it only has to walk) scores FALL_SCORE + the part of the walk left,
    from the fall time of an independent open-loop run."""
    push = Perturbations(pushes=(Push(t=3.3, fx=0.0, fy=-600.0, duration=0.1),))
    gait = load_preset("paper")
    case = GainCase("pushed", gait, 0, push, scored=False)
    case.prepare(robot)
    assert case.open_whole_walk is None  # not measured: it is not scored
    score = score_gains(NO_CORRECTION, [case])
    reference = simulate_walk(gait, robot, steps=0, options=SimOptions(perturbations=push))
    assert reference.fall is not None
    planned = float(reference.trajectory.t[-1] - reference.trajectory.t[0])
    left = (planned - reference.fall.time) / planned
    assert not score.feasible
    assert score.value == pytest.approx(FALL_SCORE + left, abs=1e-3)
    assert FALL_SCORE < score.value < FALL_SCORE + 1.0


def _study(stabiliser: bool | None) -> dict:
    study = {"name": "s", "gait": "paper", "steps": 0, "trials": 1}
    if stabiliser is not None:
        study["stabiliser"] = stabiliser
    return {"study": study, "vary": {"gait.k_h": [0.5, 1.0]}}


def test_a_study_with_the_stabiliser_simulates_its_trials_closed_loop(robot):
    """``stabiliser = true`` in [study]: a trial's walk is the stabilised walk of the
    robot file's table (an independent run through simulate_walk gives the same
    moments); without it the open-loop walk, as before."""
    closed_study = study_from_dict(_study(True))
    open_study = study_from_dict(_study(None))
    assert closed_study.stabiliser and not open_study.stabiliser
    gait = closed_study.start
    closed = simulate_study_walk(gait, closed_study)
    opened = simulate_study_walk(gait, open_study)
    assert closed.stabiliser == stabiliser_config(robot)
    assert opened.stabiliser is None
    reference = simulate_walk(
        gait, robot, steps=0, options=SimOptions(stabiliser=stabiliser_config(robot))
    )
    assert closed.criteria.whole_walk.peak == pytest.approx(reference.criteria.whole_walk.peak)
    assert not math.isclose(closed.criteria.whole_walk.peak, opened.criteria.whole_walk.peak)


def test_the_loop_is_part_of_a_stored_study_and_open_loop_fingerprints_are_unchanged():
    """A stored open-loop study (fingerprint without the key) still resumes; a closed-loop
    study of the same name is a different study."""
    closed = study_fingerprint(study_from_dict(_study(True)))
    opened = study_fingerprint(study_from_dict(_study(False)))
    assert "stabiliser" not in opened
    assert closed == {**opened, "stabiliser": True}


def test_a_study_stabiliser_that_is_no_boolean_is_one_line_naming_the_field():
    with pytest.raises(ConfigError) as info:
        study_from_dict(_study("maybe"))  # type: ignore[arg-type]
    assert "study.stabiliser" in str(info.value) and "\n" not in str(info.value)


def test_shipped_stabilised_gait_halves_the_papers_whole_walk_peak_closed_loop(robot):
    """``paper-stabilised`` (issue 11's whole-walk target, tuned with the stabiliser in the
    loop): the paper's speed and step; with the stabiliser no fall and a whole-walk peak
    foot moment at most half the paper preset's open loop (2 steady steps here, as in its
    study; the 20-step figures, speed included, are in the preset's header: over 2 steps
    the first steady modules still walk 6 % fast, as its start's do)."""
    paper = load_preset("paper")
    tuned = load_preset("paper-stabilised")
    assert (tuned.gait.speed, tuned.gait.step_length) == (paper.gait.speed, paper.gait.step_length)
    before = simulate_walk(paper, robot, steps=2)
    after = simulate_walk(
        tuned, robot, steps=2, options=SimOptions(stabiliser=stabiliser_config(robot))
    )
    assert not before.fell and not after.fell
    assert after.criteria.whole_walk.peak <= 0.5 * before.criteria.whole_walk.peak


def _level_case(robot) -> GainCase:
    """The paper's start and stop modules, prepared, with hand-given open-loop peaks
    [N m] (prepare() then only solves IK)."""
    case = GainCase(
        "level", load_preset("paper"), 0, open_single_support=300.0, open_whole_walk=250.0
    )
    case.prepare(robot)
    return case


def test_the_search_starts_at_the_given_table_and_resumes_its_study(robot, tmp_path):
    """The first trial of a new study is the starting table itself (its stored score is
    the formula of the module docstring over its stored figures); a second call adds its
    trials to the same stored study."""
    base = stabiliser_config(robot)
    case = _level_case(robot)
    storage = f"sqlite:///{tmp_path / 'gains.db'}"
    first = tune_gains(base, [case], trials=1, storage=storage, seed=3)
    trial = first.trials[0]
    assert trial.params == pytest.approx(gain_params(base))
    fig = trial.user_attrs["figures"]["level"]
    expected = max(
        fig["single_support"] / (0.3 * 300.0),
        fig["whole_walk"] / (0.5 * 250.0),
    )
    assert trial.value == pytest.approx(expected)
    again = tune_gains(base, [case], trials=1, storage=storage, seed=3)
    assert len(again.trials) == 2 and again.trials[0].params == trial.params


def test_each_trial_scores_its_own_gains_and_the_search_starts_at_the_table(robot, tmp_path):
    """CMA-ES is centred on the given table: with a step of 1e-3 of each (log) range the
    second trial's gains stay within 1 % of each range of the table's own. Every stored
    score is the score of the trial's own gains, run again here closed loop with the same
    ratio (a trial scored open loop, or with the table's gains, or with the default ratio,
    would differ)."""
    base = stabiliser_config(robot)
    case = _level_case(robot)
    storage = f"sqlite:///{tmp_path / 'gains.db'}"
    study = tune_gains(
        base, [case], trials=2, storage=storage, seed=5, sigma0=1e-3, single_support_ratio=0.4
    )
    first, second = study.trials
    assert study.direction == optuna.study.StudyDirection.MINIMIZE
    assert study.study_name == "stabiliser-gains"
    table = gain_params(base)
    for name, (low, high, log) in GAIN_SPACE.items():
        start = min(max(table[name], low), high)
        to = math.log if log else float
        span = to(high) - to(low)
        assert abs(to(second.params[name]) - to(start)) < 0.01 * span, name
    assert second.params != first.params
    for trial in (first, second):
        again = score_gains(config_of(base, trial.params), [case], single_support_ratio=0.4)
        assert trial.value == pytest.approx(again.value, rel=1e-9)
        assert trial.user_attrs["feasible"] is again.feasible
        assert trial.user_attrs["figures"]["level"] == pytest.approx(
            again.figures["level"], nan_ok=True
        )


def test_a_perturbed_feedforward_case_is_measured_and_scored_as_simulate_walk_runs_it(robot):
    """A heavier robot (+10 %) with the compliance feedforward: its open-loop figures are
    an open-loop run of the heavier robot without the feedforward, its trial figures a
    stabilised run with the feedforward whose feedforward gains are the searched ones
    (StabiliserConfig.with_feedforward's fields), both through simulate_walk."""
    gait, pert = load_preset("paper"), Perturbations(mass_scale=1.1)
    case = GainCase("heavy", gait, 0, pert, feedforward=True)
    case.prepare(robot)
    open_loop = simulate_walk(gait, robot, steps=0, options=SimOptions(perturbations=pert))
    assert case.open_whole_walk == pytest.approx(open_loop.criteria.whole_walk.peak)
    light = simulate_walk(gait, robot, steps=0).criteria.whole_walk.peak
    assert abs(case.open_whole_walk - light) > 1.0  # the mass reached the model
    cfg = stabiliser_config(robot).model_copy(update={"dcm_gain": 2.0, "planned_cop_weight": 0.7})
    score = score_gains(cfg, [case])
    searched = cfg.model_copy(update={"feedforward_dcm_gain": 2.0, "feedforward_cop_weight": 0.7})
    closed = simulate_walk(
        gait,
        robot,
        steps=0,
        options=SimOptions(stabiliser=searched, perturbations=pert, feedforward=True),
    )
    fig = score.figures["heavy"]
    assert fig["single_support"] == pytest.approx(closed.criteria.whole_walk_single_support.peak)
    assert fig["whole_walk"] == pytest.approx(closed.criteria.whole_walk.peak)
    assert math.isnan(fig["fall_time"]) and closed.fall is None


def test_an_unprepared_case_is_named_whole():
    case = GainCase("level", load_preset("paper"), 0)
    message = "<library call>: GainCase = 'level': prepare() it first"
    with pytest.raises(ConfigError) as info:
        score_gains(StabiliserConfig(), [case])
    assert str(info.value) == message
    with pytest.raises(ConfigError) as info:
        case.run(SimOptions())
    assert str(info.value) == message


def test_a_walk_off_its_planned_speed_is_infeasible(robot):
    """One steady step gives a Table-1 speed: within a 50 % tolerance the walk scores by
    its peaks; with a tolerance of 1e-6 no measured speed is the planned one to that
    precision, so the same walk is infeasible and scores FALL_SCORE + 1 (it did not fall:
    the whole walk counts as unwalked)."""
    cfg = stabiliser_config(robot)
    case = GainCase("one step", load_preset("paper"), 1, scored=False)
    case.prepare(robot)
    loose = score_gains(cfg, [case], speed_tolerance=0.5)
    speed = loose.figures["one step"]["mean_speed"]
    assert loose.feasible and loose.value == 0.0  # not scored: it only has to walk
    assert abs(speed / 0.08 - 1.0) < 0.5 and abs(speed / 0.08 - 1.0) > 1e-6
    strict = score_gains(cfg, [case], speed_tolerance=1e-6)
    assert not strict.feasible
    assert strict.value == pytest.approx(FALL_SCORE + 1.0)
    assert strict.figures["one step"]["mean_speed"] == pytest.approx(speed)
