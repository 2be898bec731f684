"""Tests of the harmonic fit and the gait comparison (docs/method.md §7–9)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from harmonic_gait.commands import fit as fit_command
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.elements import evaluate_element
from harmonic_gait.gait.gaitfile import load_gait, load_preset
from harmonic_gait.gait.pose import INDEX
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.robotfile import load_robot
from harmonic_gait.simplified.compare import (
    compare_gaits,
    lipm_frames,
    lipm_schedule,
    lipm_walk_for,
)
from harmonic_gait.simplified.fit import (
    FIT_COMPONENTS,
    FIT_MODULES,
    STOP_SETTLE_TIME_CONSTANTS,
    _chain,
    _Group,
    _solve_group,
    _unchain,
    fit_figure,
    fit_gait,
    module_curves,
    plot_fit,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="hgait")
    sub = parser.add_subparsers(dest="command", required=True)
    fit_command.add_parser(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


# -- the fit -------------------------------------------------------------------------


def test_chain_parametrisation_keeps_windows_ordered_inside_the_module():
    rng = np.random.default_rng(1)
    T_m = 5.0
    for _ in range(100):
        f = rng.uniform(0.0, 1.0, 6)
        b = _chain(f, T_m)
        assert np.all(np.diff(b) >= 0.0)
        assert b[0] >= 0.0 and b[-1] <= T_m
        np.testing.assert_allclose(_chain(_unchain(b, T_m), T_m), b, atol=1e-12)


def test_a_parameter_on_its_bound_comes_back_exactly_on_it():
    """The solver reports an active bound as the float next to it; the fit snaps it."""
    T_m, L = 4.0, 0.35
    tau = np.linspace(0.0, T_m, 201)
    # hand-made target: a transfer already under way at the module start (it began at
    # -0.5 s), so the best window inside the module starts on the bound t_b = 0
    curve, rate, _ = evaluate_element("harmonic", -0.5, 2.5, 2.0 * L, tau)
    curve = curve - L

    def build(th):
        b = _chain(th, T_m)
        return -L, [("transfer", "harmonic", b[0], b[1] - b[0], 2.0 * L)]

    lower, upper = np.array([0.0, 1e-3]), np.array([1.0, 1.0])
    group = _Group("swing_x", ("t_b", "end"), lower, upper, (np.array([0.2, 0.6]),), build)
    theta, status = _solve_group(group, tau, curve, rate, velocity_weight=0.0, max_nfev=300)
    assert theta[0] == 0.0  # not 5e-324 (np.nextafter(0, 1)), which made t_b = 1.5e-323
    assert 0.0 < theta[1] < 1.0
    assert status["cost"] > 0.0  # the bound binds: the target cannot be met exactly

    def sum_of_squares(th):
        start, [(_, kind, t_b, T, H)] = build(th)
        return float(np.sum((start + evaluate_element(kind, t_b, T, H, tau)[0] - curve) ** 2))

    # with the start on its bound, the fitted end is the best one (a finite-difference check)
    best = sum_of_squares(theta)
    for step in (-1e-3, 1e-3):
        assert best <= sum_of_squares(theta + np.array([0.0, step]))
    assert best < sum_of_squares(np.array([1e-2, theta[1]]))


def test_paper_fit_reproduces_the_model_com_within_1_cm_rms(paper_fit):
    r = paper_fit.residuals
    assert set(r) == set(FIT_COMPONENTS)
    assert r["com_x"].rms < 0.01
    assert r["com_y"].rms < 0.01
    assert r["swing_x"].rms < 0.005
    assert r["swing_z"].rms < 0.001
    # the pendulum's CoM leads the rear foot by 3.1 cm at a module boundary: com_lead
    # takes that up, so the largest error is well under it
    assert paper_fit.gait.gait.com_lead == pytest.approx(0.031, abs=0.01)
    assert r["com_x"].max < 0.015
    p = paper_fit.gait.gait
    assert p.speed == pytest.approx(0.08)
    assert p.step_length == pytest.approx(0.4)
    assert p.com_height == pytest.approx(1.20)
    assert 0.25 < p.com_shift < 0.35
    assert p.lift_height == pytest.approx(0.04, abs=0.002)


def test_reported_residual_is_measured_on_the_planned_walk(paper_fit):
    tau = paper_fit.target.tau
    again = module_curves(paper_fit.gait, tau)
    np.testing.assert_allclose(again, paper_fit.fitted, atol=1e-12)
    err = paper_fit.fitted - paper_fit.target.curves
    for i, comp in enumerate(FIT_COMPONENTS):
        assert paper_fit.residuals[comp].rms == pytest.approx(np.sqrt(np.mean(err[:, i] ** 2)))
        assert paper_fit.residuals[comp].max == pytest.approx(np.max(np.abs(err[:, i])))


def test_fitted_gait_file_loads_plans_and_is_continuous(paper_fit, tmp_path):
    path = paper_fit.save(tmp_path / "fitted.toml")
    gait = load_gait(path)
    assert gait.gait.name == paper_fit.gait.gait.name
    assert {e.name for e in gait.element} >= {"com_x_layer1_on", "com_y_layer1_off"}
    walk = plan_walk(gait, 4)
    assert [m.kind for m in walk.modules] == ["start", *["steady"] * 4, "stop"]
    frames = walk.frames()
    # zero-net layers: the CoM does not jump at module boundaries
    for name in ("com_x", "com_y", "swing_z"):
        step = np.abs(np.diff(frames[name]))
        assert step.max() < 0.01, name
    # the swing foot never goes underground and every module lands it
    assert frames["swing_z"].min() >= -1e-9
    steady = walk.steady[1]
    sup = steady.support
    end = steady.evaluate(np.array([steady.duration]))[0][0]
    assert end[INDEX["swing_x"]] == pytest.approx(sup.x + gait.gait.step_length)
    assert end[INDEX["com_x"]] == pytest.approx(sup.x + gait.gait.com_lead)


def test_fit_takes_com_height_from_robot_file_else_base():
    from harmonic_gait.robot.robotfile import LAB_BIPED

    base = load_preset("paper", {"com_height": 1.15})
    assert fit_gait(base, robot=LAB_BIPED, restarts=0).gait.gait.com_height == 1.20
    assert fit_gait(base, restarts=0).gait.gait.com_height == 1.15


def test_fit_rejects_bad_options():
    for options, message in (
        ({"layers": 7}, "fit.layers = 7: expected an integer less than or equal to 4"),
        ({"layers": True}, "fit.layers = True: expected an integer"),
        (
            {"velocity_weight": -0.5},
            "fit.velocity_weight = -0.5: expected a finite number greater than or equal to 0 [s]",
        ),
        ({"restarts": 1.5}, "fit.restarts = 1.5: expected an integer"),
        ({"samples": 5}, "fit.samples = 5: expected an integer greater than or equal to 20"),
        ({"min_layer_duration": 100.0}, "fit.min_layer_duration = 100.0: expected 0 < T < T_m"),
        ({"speed": -1.0}, "lipm.speed = -1.0: expected a finite number greater than 0 [m/s]"),
    ):
        with pytest.raises(ConfigError) as info:
            fit_gait(**options)
        assert str(info.value).startswith(f"<library call>: {message}")


def test_fit_figure_and_summary(paper_fit, tmp_path):
    path = plot_fit(paper_fit, tmp_path / "fit.png")
    assert path.stat().st_size > 10_000
    s = paper_fit.summary()
    assert s["residuals"]["com_y"]["rms_m"] == paper_fit.residuals["com_y"].rms
    assert "com_x" in paper_fit.format_residuals()


def test_cli_fit_writes_a_gait_every_command_accepts(tmp_path, capsys):
    out = tmp_path / "g.toml"
    code = _cli(
        [
            "fit",
            "--set",
            "speed=0.1",
            "--set",
            "step_length=0.3",
            "--layers",
            "1",
            "-o",
            str(out),
            "--json",
            str(tmp_path / "fit.json"),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "swing_z" in text and "wrote" in text
    gait = load_gait(out)
    assert gait.gait.speed == pytest.approx(0.1)
    assert gait.gait.step_length == pytest.approx(0.3)
    plan_walk(gait, 2)


def test_cli_fit_writes_clean_values_the_model_implies(tmp_path, capsys):
    """Issue case v = 0.1 m/s, L = 0.35 m: no denormals, T_m = L / v, zero starts are 0."""
    import tomllib

    out = tmp_path / "gait.toml"
    assert _cli(["fit", "--set", "speed=0.1", "--set", "step_length=0.35", "-o", str(out)]) == 0
    capsys.readouterr()
    text = out.read_text()
    doc = tomllib.loads(text)

    def numbers(node, path=""):
        if isinstance(node, dict):
            for key, value in node.items():
                yield from numbers(value, f"{path}.{key}")
        elif isinstance(node, list):
            for i, value in enumerate(node):
                yield from numbers(value, f"{path}[{i}]")
        elif isinstance(node, float):
            yield path, node

    values = dict(numbers(doc))
    # no denormal and no sub-nanosecond remainder of a bound: zero or a real value
    tiny = {k: v for k, v in values.items() if v != 0.0 and abs(v) < 1e-9}
    assert not tiny
    assert all(v == 0.0 or abs(v) >= np.finfo(float).smallest_normal for v in values.values())
    assert doc["timing"]["module_duration"] == pytest.approx(0.35 / 0.1, abs=1e-12)
    assert "module_duration = 3.5\n" in text
    # the pendulum's CoM already moves forward and sideways when the module starts, so the
    # CoM windows start at the module start: exactly 0.0, in the file and in memory (before
    # any rounding by a writer)
    assert doc["timing"]["com_forward"]["t_b"] == 0.0
    assert doc["timing"]["com_sideways"]["t_b"] == 0.0
    assert "t_b = 0.0\n" in text
    quick = fit_gait(load_gait(out), restarts=0, layers=0)
    assert quick.target.rates[0, 0] > 0.0 and abs(quick.target.rates[0, 1]) > 0.0
    assert quick.parameters["timing.com_forward.t_b"] == 0.0
    assert quick.parameters["timing.com_sideways.t_b"] == 0.0
    assert quick.gait.timing.module_duration == 3.5
    assert all(v == 0.0 or abs(v) >= 1e-9 for v in quick.parameters.values())


def test_fitted_gait_walks_10_steps_on_the_lab_biped(paper_fit, robot):
    from harmonic_gait.sim.simulation import SimOptions, simulate_walk

    result = simulate_walk(paper_fit.gait, robot, steps=10, options=SimOptions(log_decimation=5))
    assert not result.fell, result.fall
    # the fitted stop module need not end on the 1/rate grid; the frames end on the walk's
    # last pose all the same, so the run covers every module
    walk = plan_walk(paper_fit.gait, 10)
    assert result.duration == pytest.approx(walk.duration, abs=1e-12)
    assert result.criteria.steps_completed == len(walk.modules)
    assert result.criteria.mean_speed == pytest.approx(0.08, rel=0.05)


# -- the comparison gait: the pendulum's trajectories as frames ------------------------


def test_lipm_frames_have_the_module_structure_and_feet():
    gait = load_preset("paper")
    lip = lipm_walk_for(gait, steps=3)
    frames = lipm_frames(lip, 50.0)
    fh = lip.footholds
    T_m = lip.module_duration
    assert fh.kind == ("start", "steady", "steady", "steady", "stop")
    assert sorted(set(frames.module.tolist())) == [0, 1, 2, 3, 4]
    assert frames.t[-1] == pytest.approx(5 * T_m + lip.double_support * T_m + 1.0, abs=0.02)
    for m in range(fh.n_modules):
        sel = frames.module == m
        assert np.all(frames.swing_side[sel] == fh.swing_side[m])
        np.testing.assert_allclose(frames.support[sel, :2], np.tile(fh.support[m], (sel.sum(), 1)))
        first = np.flatnonzero(sel)[0]
        np.testing.assert_allclose(frames.swing_foot[first, :2], fh.swing_from[m], atol=1e-12)
    # both feet against the pendulum walk's own
    left, right = lip.feet(frames.t)
    np.testing.assert_allclose(frames.left_foot[:, :3], left, atol=1e-12)
    np.testing.assert_allclose(frames.right_foot[:, :3], right, atol=1e-12)
    np.testing.assert_allclose(frames.com[:, :2], lip.evaluate(frames.t).com)
    assert frames.com_z == pytest.approx(gait.gait.com_height)
    assert np.all(frames.body_angles == 0.0)
    assert np.all(frames.swing_foot[:, 3:] == 0.0)
    # the swing foot lands where the next module's support foot stands
    for m in range(fh.n_modules - 1):
        np.testing.assert_allclose(fh.swing_to[m], fh.support[m + 1])
    # velocities are the analytic derivatives
    dx = np.gradient(frames["com_x"], frames.t)
    np.testing.assert_allclose(frames.velocity[1:-1, INDEX["com_x"]], dx[1:-1], atol=2e-3)
    schedule = lipm_schedule(lip, gait, frames)
    assert [m.kind for m in schedule.steady] == ["steady"] * 3
    assert schedule.duration == pytest.approx(frames.t[-1])


def test_compare_prints_a_table_for_two_gaits(robot, tmp_path, capsys):
    table = compare_gaits(["paper", "zmp"], robot, steps=1)
    rows = table.rows()
    assert [r["gait"] for r in rows] == ["paper", "zmp"]
    # both walk the whole plan on the laboratory biped: start, one steady step, stop
    for g, r in zip(table.gaits, rows, strict=True):
        assert g.result is not None and not g.result.fell, g.result.fall
        assert r["status"] == "completed" and r["fell"] is False
        assert r["steps_completed"] == 3
    # the figures recomputed from the measured series: the headline pair over the whole
    # walk (first lift-off to last touch-down of the plan), the single-support pair over
    # module 1, the one steady module; every sample of a foot in contact counts
    for g, r in zip(table.gaits, rows, strict=True):
        series = g.result.series
        single = np.flatnonzero(series.single_support)
        in_walk = (series.t >= series.t[single[0]]) & (series.t <= series.t[single[-1]])
        moments = series.horizontal_moment[in_walk[:, None] & series.contact]
        assert r["peak_foot_moment_Nm"] == pytest.approx(moments.max(), rel=1e-12)
        assert r["rms_foot_moment_Nm"] == pytest.approx(np.sqrt(np.mean(moments**2)), rel=1e-12)
        in_steady = (series.module == 1)[:, None] & series.contact
        steady_single = in_steady & series.single_support[:, None]
        support = steady_single & (np.array([1, -1])[None, :] != series.swing_side[:, None])
        m_single = series.horizontal_moment[support]
        assert r["single_support_peak_Nm"] == pytest.approx(m_single.max(), rel=1e-12)
    # the printed table shows the result objects' figures
    lines = {line[:26].strip(): line[26:].split() for line in table.format().splitlines()[1:]}
    assert lines[""] == ["paper", "zmp"]
    for i, g in enumerate(table.gaits):
        c = g.result.criteria
        assert lines["status"][i] == "completed"
        assert lines["steps completed"][i] == "3"
        assert lines["whole-walk peak [N m]"][i] == f"{c.peak_foot_moment:.1f}"
        assert lines["whole-walk RMS [N m]"][i] == f"{c.rms_foot_moment:.1f}"
        assert lines["single support peak [N m]"][i] == f"{c.single_support.peak:.1f}"
        assert lines["min ZMP margin [mm]"][i] == f"{1e3 * c.zmp_margin_min:.1f}"
        assert lines["mean speed [m/s]"][i] == f"{c.mean_speed:.4f}"
    written = table.save(tmp_path)
    assert {p.name for p in written} == {"compare.json", "compare.csv", "compare.png"}


def test_cli_compare_checks_every_gait_before_simulating(tmp_path, capsys):
    from harmonic_gait.cli import main

    out = tmp_path / "out"
    assert main(["compare", "paper", "banana", "--steps", "0", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # not even "paper: ...": no simulation started
    assert not out.exists()
    assert captured.err.count("\n") == 1
    assert captured.err.startswith("hgait: error: compare: gait = 'banana': ")
    for allowed in ("a gait file", "paper", "paper-optimised", "fitted", "zmp"):
        assert allowed in captured.err
    # a gait file that does not validate is named, with its field, before any run
    bad = tmp_path / "bad.toml"
    text = load_preset("paper").save(tmp_path / "paper.toml").read_text()
    assert "\nspeed = 0.08\n" in text
    bad.write_text(text.replace("\nspeed = 0.08\n", "\nspeed = -0.1\n"))
    assert main(["compare", "zmp", str(bad), "--steps", "0", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and not out.exists()
    assert str(bad) in captured.err and "gait.speed" in captured.err


def test_cli_compare_and_unknown_gait(tmp_path, capsys):
    gait_file = tmp_path / "p.toml"
    load_preset("paper").save(gait_file)
    assert _cli(["compare", "paper", str(gait_file), "--steps", "0"]) == 0
    out = capsys.readouterr().out
    assert str(gait_file) in out and "whole-walk RMS [N m]" in out
    with pytest.raises(ConfigError, match="expected a gait file, a preset"):
        compare_gaits(["no-such-gait"], steps=0)


# -- the start and stop modules (docs/method.md §9.5) --------------------------------


def _without(gait, kind):
    """``gait`` without the layer elements fitted for the ``kind`` module."""
    data = gait.to_dict()
    data["element"] = [e for e in data["element"] if e["modules"] != [kind]]
    return type(gait).from_dict(data)


def test_start_and_stop_fits_follow_the_pendulum_walk(paper_fit):
    assert list(paper_fit.modules) == list(FIT_MODULES)
    for kind in ("start", "stop"):
        m = paper_fit.modules[kind]
        # residual measured again on the planned walk of the written gait
        np.testing.assert_allclose(module_curves(paper_fit.gait, m.target.tau, kind), m.fitted)
        unfitted = module_curves(_without(paper_fit.gait, kind), m.target.tau, kind)
        for comp in ("com_x", "com_y"):
            i = FIT_COMPONENTS.index(comp)
            amplitude = np.ptp(m.target.curves[:, i])
            err = m.fitted[:, i] - m.target.curves[:, i]
            rms = float(np.sqrt(np.mean(err**2)))
            assert m.residuals[comp].rms == pytest.approx(rms)
            # as close as the steady module's fit, and within its 1.5-cm bound at worst
            # (test_paper_fit_...): a start module ends, and a stop module begins, where
            # the steady fit does, with its error there (8.3 mm of com_x on one CPU, 1 cm
            # after the start module's 3 cm of travel; the multi-start solver's local
            # optimum differs with the CPU's floating point, docs/method.md §9.5)
            assert rms < paper_fit.modules["steady"].residuals[comp].rms, (kind, comp, rms)
            assert np.max(np.abs(err)) < 0.015, (kind, comp, amplitude)
            # the module's own layers are what makes it follow: without them it is worse
            before = float(np.sqrt(np.mean((unfitted[:, i] - m.target.curves[:, i]) ** 2)))
            assert rms < 0.2 * before, (kind, comp, rms, before)


def test_walk_targets_start_and_end_at_rest_between_the_feet(paper_fit):
    w = paper_fit.gait.gait.foot_spacing
    start, stop = paper_fit.modules["start"].target, paper_fit.modules["stop"].target
    # support-foot frame: the stance middle is w/2 to the side of the support foot
    assert start.tau[-1] == pytest.approx(start.module_duration)
    np.testing.assert_allclose(start.curves[0, :2], [0.0, 0.5 * w], atol=1e-4)
    np.testing.assert_allclose(start.rates[0, :2], [0.0, 0.0], atol=2e-3)
    # at its own end the start module's swing foot has landed L ahead (not the next
    # module's swing foot, which lifts off there)
    assert start.curves[-1, 2] == pytest.approx(paper_fit.gait.gait.step_length, abs=1e-12)
    omega = np.sqrt(9.81 / paper_fit.gait.gait.com_height)
    T_m, ds = stop.module_duration, paper_fit.lipm["double_support"]
    span = T_m * (1.0 + ds) + STOP_SETTLE_TIME_CONSTANTS / omega
    assert stop.duration == pytest.approx(span)
    # the final feet: the landed foot beside the support foot, the CoM on its way to the
    # middle, the last 5 % of the way left (e^-3 of the distance at the end of the plan)
    np.testing.assert_allclose(stop.curves[-1, 2], 0.0, atol=1e-12)
    assert abs(stop.curves[-1, 0]) < 1e-3
    assert abs(stop.curves[-1, 1] - 0.5 * w) < 0.05 * 0.5 * w


def _finite_difference_velocity(walk, t, h):
    """Left and right one-sided differences of the CoM and both soles at times ``t``."""

    def columns(times):
        f = walk.evaluate(times)
        return np.column_stack([f.com[:, :2], f.left_foot[:, :3], f.right_foot[:, :3]])

    left = (columns(t - h) - columns(t - 2 * h)) / h
    right = (columns(t + 2 * h) - columns(t + h)) / h
    return columns(t - h), columns(t + h), left, right


def test_fitted_walk_is_continuous_at_module_boundaries_and_starts_and_ends_at_rest(paper_fit):
    walk = plan_walk(paper_fit.gait, 3)
    boundaries = np.array([m.t_end for m in walk.modules[:-1]])
    h = 1e-5
    before, after, v_left, v_right = _finite_difference_velocity(walk, boundaries, h)
    # positions: a jump would show as a difference far above h * speed (< 1 m/s)
    np.testing.assert_allclose(after, before, atol=2 * h * 1.0)
    # velocities: every element ends and starts at rest, so both sides are ~0 and equal
    np.testing.assert_allclose(v_right, v_left, atol=1e-3)
    # the walk starts from rest and ends at rest, the CoM between the feet
    frames = walk.evaluate(np.array([0.0, h, walk.duration - h, walk.duration]))
    com = frames.com[:, :2]
    np.testing.assert_allclose((com[1] - com[0]) / h, 0.0, atol=1e-4)
    np.testing.assert_allclose((com[3] - com[2]) / h, 0.0, atol=1e-4)
    middle = 0.5 * (frames.left_foot[3, :2] + frames.right_foot[3, :2])
    np.testing.assert_allclose(com[3], middle, atol=1e-9)
    # and the start module leaves the CoM where the steady fit expects it (carry rule)
    first = walk.steady[0]
    ahead = first.start[INDEX["com_x"]] - walk.modules[0].support.x
    assert ahead == pytest.approx(paper_fit.gait.gait.com_lead, abs=1e-12)


def test_steady_only_fit_keeps_the_steady_module_and_adds_nothing_to_start(tmp_path):
    base = load_preset("paper")
    options = {"speed": 0.25, "step_length": 0.4, "restarts": 0, "samples": 101}
    full = fit_gait(base, **options)
    steady = fit_gait(base, **options, modules=["steady"])
    assert list(steady.modules) == ["steady"]
    np.testing.assert_allclose(full.fitted, steady.fitted, atol=1e-12)
    by_module = {tuple(e.modules) for e in steady.gait.element}
    assert by_module == {("steady", "stop")}  # the stop module starts as a steady one
    assert {tuple(e.modules) for e in full.gait.element} == {("start",), ("steady",), ("stop",)}
    assert "start   com_x" in full.format_residuals()
    s = full.summary()
    assert set(s["modules"]) == set(FIT_MODULES)
    assert (
        s["modules"]["stop"]["residuals"]["com_y"]["rms_m"]
        == full.modules["stop"].residuals["com_y"].rms
    )
    assert s["residuals"] == s["modules"]["steady"]["residuals"]
    fig = fit_figure(full)
    assert len(fig.axes) == 12
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0].startswith("start com_x") and titles[-1].startswith("stop swing_z")


def test_fit_modules_must_be_known_and_include_steady():
    for modules in (["start", "stop"], ["steady", "middle"], []):
        with pytest.raises(ConfigError) as info:
            fit_gait(modules=modules)
        assert str(info.value).startswith("<library call>: fit.modules = ")
        assert "that includes steady" in str(info.value)


def test_zero_layers_fit_is_worse_than_layered(paper_fit):
    plain = fit_gait(load_preset("paper"), robot=load_robot(), layers=0)
    assert plain.residuals["com_y"].rms > 2 * paper_fit.residuals["com_y"].rms
    assert not [e for e in plain.gait.element if "_layer" in e.name]


def test_lipm_command_draws_the_simplified_model(tmp_path, capsys):
    from harmonic_gait.cli import main

    out = tmp_path / "lipm.svg"
    assert main(["lipm", "--steps", "2", "--preview", "-o", str(out)]) == 0
    assert out.read_text().lstrip().startswith("<?xml")
    error_mm = float(capsys.readouterr().out.split("error ")[1].split(" mm")[0])
    assert 0 < error_mm < 5.0


def test_zmp_gait_result_draws_every_simulation_figure(tmp_path):
    """The pendulum walk has a module schedule, not a Walk: the figures still draw."""
    from harmonic_gait.simplified.compare import compare_gaits
    from harmonic_gait.viz.sim_plots import plot_fig9_comparison, plot_foot_loads, plot_zmp_paths

    result = compare_gaits(["zmp"], steps=0).gaits[0].result
    assert result is not None and not result.fell
    for plot in (plot_zmp_paths, plot_foot_loads, plot_fig9_comparison):
        assert plot(result, tmp_path / f"{plot.__name__}.png").stat().st_size > 5000
