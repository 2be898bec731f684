"""The robustness search's pieces in process, on hand-made cases (docs/method.md §17.5):
its settings, the push times, the perturbation of each case, and the report's three
files."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.sim.perturbations import Perturbations, Push
from harmonic_gait.sim.robustness import (
    DIRECTIONS,
    PARTS,
    Bisection,
    Evaluation,
    PushTimes,
    RobustnessReport,
    RobustnessSettings,
    Search,
    case_perturbations,
    push_times,
    robustness,
    searched_parts,
)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"steps": 2}, "steps = 2: >= 3 (the pushed steady step)"),
        ({"push_duration": 0.0}, "push_duration = 0.0: a finite number > 0"),
        ({"impulse_max": math.inf}, "impulse_max = inf: a finite number > 0"),
        ({"impulse_tolerance": -1.0}, "impulse_tolerance = -1.0: a finite number > 0"),
        ({"slope_max": math.nan}, "slope_max = nan: a finite number > 0"),
        ({"slope_tolerance": 0.0}, "slope_tolerance = 0.0: a finite number > 0"),
        ({"scale_tolerance": 0.0}, "scale_tolerance = 0.0: a finite number > 0"),
        ({"scale_min": 0.0}, "scale_min = 0.0: 0 < factor < 1"),
        ({"scale_min": 1.0}, "scale_min = 1.0: 0 < factor < 1"),
        ({"scale_max": 1.0}, "scale_max = 1.0: a finite factor > 1"),
        ({"scale_max": math.inf}, "scale_max = inf: a finite factor > 1"),
        ({"slope_max": 90.0}, "slope_max = 90.0: < 90 deg"),
        ({"limits": ("push", "mass", "wind")}, "limits = 'wind': one or more of"),
        ({"limits": ()}, "limits = []: one or more of"),
    ],
)
def test_bad_settings_name_their_field_value_and_what_is_allowed(changes, message) -> None:
    with pytest.raises(ConfigError) as caught:
        RobustnessSettings(**changes)
    assert str(caught.value).startswith(f"<library call>: {message}")


def test_the_edges_of_the_settings_are_allowed() -> None:
    settings = RobustnessSettings(steps=3, scale_min=0.01, scale_max=1.01, slope_max=89.9)
    assert settings.steps == 3
    assert searched_parts(RobustnessSettings(limits=("drive", "push"))) == (
        "push_impulse_Ns",
        "push_impulse_double_support_Ns",
        "drive_scale",
    )


def _hand_walk(single_times: set[float], steady: int = 3):
    """A stand-in walk and its frames every 0.5 s over 10 s: module k from 2k s, heading
    t / 10 rad, single support at ``single_times``."""
    t = np.arange(21) * 0.5
    frames = SimpleNamespace(
        t=t,
        module=np.floor(t / 2.0).astype(int),
        single_support=np.isin(t, sorted(single_times)),
        heading=t / 10.0,
    )
    walk = SimpleNamespace(steady=[SimpleNamespace(index=i + 1) for i in range(steady)])
    return walk, frames


def test_push_times_by_hand() -> None:
    """Steady step 3 is module 3 (6-8 s); its single support 6.5-7.5 s, the one before
    it (module 2) ends at 5.5 s: mid single support 7.0 s, mid double support 6.0 s."""
    walk, frames = _hand_walk({2.5, 3.0, 4.5, 5.0, 5.5, 6.5, 7.0, 7.5, 8.5})
    assert push_times(walk, frames) == PushTimes(7.0, 6.0, 0.7, 0.6)
    # single support that runs to the last frame, and none before it
    walk, frames = _hand_walk({7.0, 7.5, 8.0, 8.5, 9.0, 9.5, 10.0})
    times = push_times(walk, frames)
    assert (times.single_support, times.double_support) == (8.5, 3.5)
    assert times.heading_single == pytest.approx(0.85, abs=1e-12)
    assert times.heading_double == pytest.approx(0.35, abs=1e-12)


def test_push_times_refuse_a_walk_without_the_pushed_step() -> None:
    walk, frames = _hand_walk({2.5}, steady=2)
    with pytest.raises(ConfigError) as short:
        push_times(walk, frames)
    assert str(short.value).startswith("<library call>: steps = 2: >= 3 (the pushed steady")
    walk, frames = _hand_walk({2.5, 4.5})  # module 3 never lifts a foot
    with pytest.raises(ConfigError) as flat:
        push_times(walk, frames)
    assert str(flat.value).startswith(
        "<library call>: gait = 3: a steady step that lifts its swing foot"
    )


@pytest.mark.parametrize(
    ("part", "key", "t0", "fx", "fy"),
    [
        # 30 N s over 0.2 s is 150 N; the single support at 7.0 s heads 0.7 rad
        ("push_impulse_Ns", "forward", 6.9, 150 * math.cos(0.7), 150 * math.sin(0.7)),
        ("push_impulse_Ns", "left", 6.9, -150 * math.sin(0.7), 150 * math.cos(0.7)),
        ("push_impulse_double_support_Ns", "backward", 5.9, -150 * math.cos(0.6), -150 * math.sin(0.6)),
        ("push_impulse_double_support_Ns", "right", 5.9, 150 * math.sin(0.6), -150 * math.cos(0.6)),
    ],
)  # fmt: skip
def test_each_push_is_centred_on_its_time_along_the_walking_direction(
    part: str, key: str, t0: float, fx: float, fy: float
) -> None:
    settings = RobustnessSettings(push_duration=0.2)
    times = PushTimes(7.0, 6.0, 0.7, 0.6)
    got = case_perturbations(Search(part, key, 0.0, 150.0, 2.0), 30.0, times, settings)
    (push,) = got.pushes
    assert (push.t, push.duration) == (pytest.approx(t0, abs=1e-12), 0.2)
    assert (push.fx, push.fy) == (pytest.approx(fx, abs=1e-9), pytest.approx(fy, abs=1e-9))
    assert got == Perturbations(pushes=(Push(push.t, push.fx, push.fy, 0.2),))


def test_the_other_cases_perturb_one_thing_each() -> None:
    times, settings = PushTimes(7.0, 6.0, 0.7, 0.6), RobustnessSettings()

    def case(part: str, key: str, value: float) -> Perturbations:
        return case_perturbations(Search(part, key, 0.0, 1.0, 0.1), value, times, settings)

    assert case("slope_deg", "up", 4.5) == Perturbations(slope_deg=4.5)
    assert case("slope_deg", "down", 4.5) == Perturbations(slope_deg=-4.5)
    assert case("mass_scale", "max", 1.7) == Perturbations(mass_scale=1.7)
    assert case("mass_scale", "min", 0.3) == Perturbations(mass_scale=0.3)
    assert case("drive_scale", "min", 0.4) == Perturbations(drive_scale=0.4)


def _report(**changes) -> RobustnessReport:
    """Open loop run (each limit 10, its forward push at the bound 150 survived, its
    slope down not found), the stabilised mode not asked for."""
    part = {key: {sub: Bisection(10.0, 12.0, ()) for sub in subs} for key, subs in PARTS.items()}
    part["push_impulse_Ns"]["forward"] = Bisection(
        150.0, None, (Evaluation(9.375, True), Evaluation(150.0, True))
    )
    del part["slope_deg"]["down"]
    fields = {
        "parts": {"open_loop": part, "stabilised": None},
        "nominal": {"open_loop": Evaluation(0.0, True)},
        "missing": {"stabilised": "not asked for"},
        "settings": RobustnessSettings(),
        "times": PushTimes(7.0, 6.0, 0.7, 0.6),
        "gait": "hand-made",
        "robot": "the bench",
        "wall_time": 12.4,
    }
    return RobustnessReport(**{**fields, **changes})


def test_the_report_json_holds_each_limit_and_null_where_nothing_was_found() -> None:
    report = _report(
        capture_bound={
            "push_impulse_Ns": dict.fromkeys(DIRECTIONS, 400),
            "push_impulse_no_step_Ns": dict.fromkeys(DIRECTIONS, 100.5),
        }
    )
    got = report.as_json()
    assert got["stabilised"] is None
    expected = {key: dict.fromkeys(subs, 10.0) for key, subs in PARTS.items()}
    expected["push_impulse_Ns"]["forward"] = 150.0
    expected["slope_deg"]["down"] = None
    assert got["open_loop"] == expected
    assert got["capture_bound"] == {
        "push_impulse_Ns": dict.fromkeys(DIRECTIONS, 400.0),
        "push_impulse_no_step_Ns": dict.fromkeys(DIRECTIONS, 100.5),
    }
    assert all(type(v) is float for v in got["capture_bound"]["push_impulse_Ns"].values())
    assert _report().as_json()["capture_bound"] is None


def test_the_cases_file_holds_every_evaluation(tmp_path) -> None:
    report = _report(feedforward=True)
    paths = report.save(tmp_path)
    assert [p.name for p in paths] == ["robustness.json", "robustness_cases.json", "robustness.md"]
    assert json.loads(paths[0].read_text()) == json.loads(json.dumps(report.as_json()))
    cases = json.loads(paths[1].read_text())
    assert (cases["gait"], cases["robot"], cases["feedforward"]) == (
        "hand-made",
        "the bench",
        True,
    )
    assert cases["settings"]["impulse_max"] == 150.0 and cases["settings"]["limits"] == [
        "push",
        "slope",
        "mass",
        "drive",
    ]
    assert cases["push_times_s"] == {
        "single_support": 7.0,
        "double_support": 6.0,
        "heading_single": 0.7,
        "heading_double": 0.6,
    }
    assert cases["nominal"] == {"open_loop": {"value": 0.0, "survived": True, "fall": ""}}
    assert cases["missing"] == {"stabilised": "not asked for"}
    assert cases["wall_time_s"] == 12.4
    assert set(cases["searches"]) == {"open_loop"}
    assert cases["searches"]["open_loop"]["push_impulse_Ns"]["forward"] == {
        "value": 150.0,
        "failed": None,
        "at_bound": True,
        "evaluations": [
            {"value": 9.375, "survived": True, "fall": ""},
            {"value": 150.0, "survived": True, "fall": ""},
        ],
    }
    left = cases["searches"]["open_loop"]["push_impulse_Ns"]["left"]
    assert (left["value"], left["failed"], left["at_bound"]) == (10.0, 12.0, False)
    assert "down" not in cases["searches"]["open_loop"]["slope_deg"]
    assert paths[2].read_text() == report.markdown()


def test_the_report_table_by_hand() -> None:
    report = _report(
        feedforward=True,
        settings=RobustnessSettings(steps=4, cop_bound=0.03, limits=("push", "slope", "drive")),
        nominal={"open_loop": Evaluation(0.0, True)},
    )
    lines = report.markdown().splitlines()
    assert lines[0] == "# Robustness: gait 'hand-made' on the bench"
    intro = lines[2]
    for text in (
        "Short walk of 4 steady steps",
        "Pushes of 0.1 s on the base",
        "steady step 3 (t = 7.00 s) or of the double support before it (t = 6.00 s)",
        "impulse 150 ± 2 N s, slope 15 ± 0.25 deg, factors 0.25…4 ± 0.02;",
        "Both modes command the drives with the compliance feedforward",
        "CoP bound 30 mm (docs/method.md §7.11). Wall time 12 s.",
    ):
        assert text in intro
    assert lines[4:6] == ["| limit | open_loop | stabilised |", "|---|---|---|"]
    rows = lines[6 : 6 + sum(len(subs) for subs in PARTS.values())]
    assert rows[0] == "| push_impulse_Ns forward | ≥ 150 | not run |"
    assert rows[1] == "| push_impulse_Ns backward | 10 | not run |"
    assert "| slope_deg down | n/a | not run |" in rows
    assert "| mass_scale min | not searched | not run |" in rows
    assert "| drive_scale max | 10 | not run |" in rows
    assert lines[-2:] == [
        "- limits searched: push, slope, drive (`--limits`); the others are `null` in "
        "robustness.json.",
        "- stabilised: not run (not asked for).",
    ]
    plain = _report().markdown()
    assert "feedforward" not in plain and "CoP bound" not in plain and "- limits" not in plain


def test_the_table_says_when_the_nominal_walk_already_falls() -> None:
    fell = "fell at t = 3.20 s (tilt: 0.6 rad)"
    report = _report(
        parts={"open_loop": {}, "stabilised": None},
        nominal={"open_loop": Evaluation(0.0, False, fell)},
    )
    table = report.markdown()
    assert "| push_impulse_Ns left | n/a (the nominal walk falls) | not run |" in table
    assert table.endswith(f"- open_loop: the unperturbed walk already falls: {fell}.\n")
    assert report.as_json()["open_loop"] == {
        key: dict.fromkeys(subs, None) for key, subs in PARTS.items()
    }


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"jobs": 0}, "jobs = 0: >= 1 worker process"),
        (
            {"modes": ("open_loop", "closed")},
            "mode = 'closed': one of ('open_loop', 'stabilised')",
        ),
    ],
)
def test_robustness_refuses_bad_arguments_before_any_work(kwargs, message) -> None:
    with pytest.raises(ConfigError) as caught:
        robustness(load_preset("paper"), **kwargs)
    assert str(caught.value).startswith(f"<library call>: {message}")


def test_the_capture_problem_and_bounds_do_not_depend_on_the_walks_heading() -> None:
    """The pendulum stands in the support sole's frame: the same walk heading 0.7 rad
    gives the same DCM, swing foot, reach and bounds as heading 0 (the bounds within two
    of their bisection tolerances)."""
    from harmonic_gait.sim.robustness import (
        CAPTURE_KEYS,
        CAPTURE_TOLERANCE,
        _prepare,
        capture_bounds,
        capture_problem,
    )

    settings = RobustnessSettings(steps=3)
    got = []
    for heading in (0.0, 0.7):
        gait = load_preset("paper", {"heading": heading})
        case = _prepare(gait, None, settings)
        assert case.times.heading_single == pytest.approx(heading, abs=1e-12)
        t0 = case.times.single_support - 0.5 * settings.push_duration
        model, state = capture_problem(gait, case.frames, case.trajectory, case.robot, t0)
        bounds = capture_bounds(
            gait, case.frames, case.trajectory, case.robot, case.times, settings
        )
        got.append((model, state, bounds))
    (m0, s0, b0), (m1, s1, b1) = got
    np.testing.assert_allclose(s1.dcm, s0.dcm, atol=1e-9)
    np.testing.assert_allclose(s1.swing, s0.swing, atol=1e-9)
    assert s1.swing_yaw == pytest.approx(s0.swing_yaw, abs=1e-9)
    assert s1.swing_side == s0.swing_side
    for field in ("forward", "outer", "inner", "speed"):
        assert getattr(m1.reach, field) == pytest.approx(getattr(m0.reach, field), abs=1e-9)
    for key in CAPTURE_KEYS:
        for d in DIRECTIONS:
            assert b1[key][d] == pytest.approx(b0[key][d], abs=2 * CAPTURE_TOLERANCE)
    assert b0["push_impulse_Ns"]["right"] > 2 * b0["push_impulse_no_step_Ns"]["right"]


@pytest.mark.parametrize(("heading", "turn"), [(0.7, 0.0), (0.0, 0.1)])
def test_the_pendulum_state_by_hand_with_the_com_moving(heading: float, turn: float) -> None:
    """Early in the single supports of steady steps 2 and 3 (one per swing side), where
    the CoM moves: the DCM c + v / omega and the swing sole turned into the support
    sole's frame, the swing side, and the landing's yaw against the support's, which a
    walk turning 0.1 rad a step makes 0.1 rad."""
    from harmonic_gait.gait.frames import INDEX
    from harmonic_gait.sim.robustness import _prepare, capture_problem

    gait = load_preset("paper", {"heading": heading, "turn_per_step": turn})
    case = _prepare(gait, None, RobustnessSettings(steps=3))
    f = case.frames
    sides = []
    for module in case.walk.steady[1:3]:
        first = int(np.flatnonzero((f.module == module.index) & f.single_support)[0])
        t = float(f.t[first]) + 0.1
        _, state = capture_problem(gait, f, case.trajectory, case.robot, t)
        i = int(np.searchsorted(f.t, t, side="right") - 1)
        yaw = f.support[i, 5]
        back = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
        com = [np.interp(t, f.t, f.pose[:, INDEX[c]]) for c in ("com_x", "com_y")]
        vel = np.array([np.interp(t, f.t, f.velocity[:, INDEX[c]]) for c in ("com_x", "com_y")])
        assert np.abs(vel).max() > 0.02  # the CoM moves here [m/s]
        omega = math.sqrt(9.81 / 1.2)
        np.testing.assert_allclose(
            state.dcm, back @ (np.array(com) + vel / omega - f.support[i, :2]), atol=1e-9
        )
        np.testing.assert_allclose(
            state.swing, back @ (f.swing_foot[i, :2] - f.support[i, :2]), atol=1e-9
        )
        assert state.swing_side == f.swing_side[i]
        assert state.swing_yaw == pytest.approx(turn, abs=1e-9)
        sides.append(state.swing_side)
    assert sorted(sides) == [-1, 1]


def test_each_search_runs_from_its_safe_value_to_its_bound() -> None:
    from harmonic_gait.sim.robustness import searches

    s = RobustnessSettings(
        impulse_max=90.0, impulse_tolerance=1.5, slope_max=8.0, slope_tolerance=0.5,
        scale_min=0.4, scale_max=3.0, scale_tolerance=0.05,
    )  # fmt: skip
    got = [(x.part, x.key, x.safe, x.bound, x.tolerance) for x in searches(s)]
    pushes = [
        (part, d, 0.0, 90.0, 1.5)
        for part in ("push_impulse_Ns", "push_impulse_double_support_Ns")
        for d in DIRECTIONS
    ]
    assert got == [
        *pushes,
        ("slope_deg", "up", 0.0, 8.0, 0.5),
        ("slope_deg", "down", 0.0, 8.0, 0.5),
        ("mass_scale", "min", 1.0, 0.4, 0.05),
        ("mass_scale", "max", 1.0, 3.0, 0.05),
        ("drive_scale", "min", 1.0, 0.4, 0.05),
        ("drive_scale", "max", 1.0, 3.0, 0.05),
    ]


@pytest.mark.parametrize(
    ("safe", "bound", "tolerance", "limit", "tried"),
    [
        # survived to the bound: the scan's five points, no more
        (0.0, 150.0, 2.0, math.inf, [9.375, 18.75, 37.5, 75.0, 150.0]),
        # points nearer the safe value than the tolerance are skipped (1.1875, 1.375)
        (1.0, 4.0, 0.5, math.inf, [1.75, 2.5, 4.0]),
        # a point exactly one tolerance away is tried
        (0.0, 16.0, 1.0, math.inf, [1.0, 2.0, 4.0, 8.0, 16.0]),
        # the bound itself is tried even when nearer than the tolerance
        (0.0, 0.5, 1.0, math.inf, [0.5]),
        # the scan fails at 4, the bracket [2, 4] is halved until it is 0.5 wide: 3, 2.5
        (0.0, 16.0, 0.5, 2.2, [1.0, 2.0, 4.0, 3.0, 2.5]),
    ],
)
def test_the_bisection_tries_these_values(safe, bound, tolerance, limit, tried) -> None:
    from harmonic_gait.sim.robustness import bisect_limit

    calls: list[float] = []

    def evaluate(x: float) -> Evaluation:
        calls.append(x)
        return Evaluation(x, x < limit)

    b = bisect_limit(evaluate, safe, bound, tolerance)
    assert calls == tried
    assert [e.value for e in b.evaluations] == tried
    if math.isinf(limit):
        assert (b.value, b.failed) == (bound, None)
    else:
        assert (b.value, b.failed) == (2.0, 2.5)


def test_the_bisection_needs_a_tolerance_above_zero() -> None:
    from harmonic_gait.sim.robustness import bisect_limit

    with pytest.raises(ConfigError) as caught:
        bisect_limit(lambda x: Evaluation(x, True), 0.0, 1.0, 0.0)
    assert str(caught.value) == "<library call>: tolerance = 0.0: > 0"


def test_a_report_of_the_stabilised_mode_alone_and_its_capture_table(tmp_path) -> None:
    """The open loop not run, the stabilised part still written; the capture table with
    its heading, and "n/a" for a share of a zero bound and for a mode without pushes."""
    part = {key: {sub: Bisection(10.0, 12.0, ()) for sub in subs} for key, subs in PARTS.items()}
    report = _report(
        parts={"open_loop": None, "stabilised": part},
        nominal={"stabilised": Evaluation(0.0, True)},
        missing={"open_loop": "not asked for"},
        capture_bound={
            "push_impulse_Ns": dict.fromkeys(DIRECTIONS, 40.0),
            "push_impulse_no_step_Ns": {**dict.fromkeys(DIRECTIONS, 20.0), "left": 0.0},
        },
    )
    got = report.as_json()
    assert got["open_loop"] is None and got["stabilised"]["slope_deg"]["down"] == 10.0
    assert set(report.cases()["searches"]) == {"stabilised"}
    lines = report.markdown().splitlines()
    start = lines.index(
        "| push, single support | bound, one step [N s] | bound, no step [N s] | "
        "open_loop | stabilised |"
    )
    assert lines[start - 2].startswith("The pendulum's capture bounds on the single-support")
    assert lines[start + 1 : start + 6] == [
        "|---|---|---|---|---|",
        "| forward | 40 | 20 | n/a | 10 (25% / 50%) |",
        "| backward | 40 | 20 | n/a | 10 (25% / 50%) |",
        "| left | 40 | 0 | n/a | 10 (25% / n/a) |",
        "| right | 40 | 20 | n/a | 10 (25% / 50%) |",
    ]
    assert lines[start + 6] == ""
    paths = report.save(tmp_path)
    assert paths[0].read_text() == json.dumps(got, indent=2)
    assert paths[1].read_text() == json.dumps(report.cases(), indent=2)


def test_the_capture_problem_is_posed_in_single_support_only() -> None:
    from harmonic_gait.sim.robustness import _prepare, capture_problem

    gait = load_preset("paper")
    case = _prepare(gait, None, RobustnessSettings(steps=3))
    with pytest.raises(ConfigError) as caught:
        capture_problem(gait, case.frames, case.trajectory, case.robot, 0.5)  # standing
    assert str(caught.value) == "<library call>: t = 0.5: a time in single support"
