"""Scaling a gait to another robot and checking it there (docs/method.md §14).

The expected values come from the laboratory biped's documented dimensions (README:
legs 0.5 + 0.5 m with the sole 0.12 m under the ankle, so 1.12 m hip to sole; soles
0.35 m apart, 0.32 x 0.18 m; 220 kg) and from a copy of it built here with every length
doubled, so every scaled value is the paper's number times a factor written in the test.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from harmonic_gait.cli import main
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import load_gait, load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import ROBOTS_DIR, Robot, load_robot
from harmonic_gait.robot.roundtrip import fk_round_trip
from harmonic_gait.robot.scaling import (
    LENGTH_COMPONENTS,
    REACH_MARGIN,
    REFERENCE_ROBOT,
    STATIC_SAG_LIMIT,
    ScaledField,
    check_gait_on_robot,
    com_outside_sole,
    robot_dimensions,
    scale_gait,
    stance_torques,
)

G = 9.81  # the models' gravity [m/s^2]
LAB_LEG, LAB_SPACING, LAB_FOOT, LAB_MASS = 1.12, 0.35, (0.32, 0.18), 220.0
LAB_SHANK, LAB_KNEE = 0.5, 1.0  # shank [m]; nominal knee bend of lab_biped.toml [rad]
# the paper preset (Table 1): step, speed, spacing, lift, CoM shift, CoM height
PAPER = {"step_length": 0.4, "speed": 0.08, "foot_spacing": 0.35, "lift_height": 0.04}
PAPER_SHIFT, PAPER_MODULE = 0.29, 5.0


def lab_copy(tmp_path: Path, name: str, edit=lambda text: text, scale: float = 1.0) -> Robot:
    """The laboratory biped with every length times ``scale`` (masses kept) and its robot
    file edited by ``edit``."""
    spec = mujoco.MjSpec.from_file(str(ROBOTS_DIR / "lab_biped.xml"))
    for body in spec.bodies:
        body.pos = np.asarray(body.pos) * scale
        body.ipos = np.asarray(body.ipos) * scale
    for geom in spec.geoms:
        geom.pos = np.asarray(geom.pos) * scale
        geom.size = np.asarray(geom.size) * scale
    for site in spec.sites:
        site.pos = np.asarray(site.pos) * scale
    (tmp_path / f"{name}.xml").write_text(spec.to_xml())
    text = (ROBOTS_DIR / "lab_biped.toml").read_text()
    assert 'model = "lab_biped.xml"' in text and "com_height = 1.20" in text
    assert 'name = "lab_biped"' in text
    text = text.replace('name = "lab_biped"', f'name = "{name}"')  # another robot
    text = text.replace('model = "lab_biped.xml"', f'model = "{name}.xml"')
    text = text.replace("com_height = 1.20", f"com_height = {1.2 * scale}")
    text = text.replace("[0.0, 0.0, -0.12]", f"[0.0, 0.0, {-0.12 * scale}]")
    path = tmp_path / f"{name}.toml"
    path.write_text(edit(text))
    return load_robot(path)


def test_twice_the_legs_doubles_the_lengths_and_stretches_time_by_sqrt2(tmp_path):
    big = lab_copy(tmp_path, "big", scale=2.0)
    paper = load_preset("paper")
    scaled = scale_gait(paper, big)
    p = scaled.gait.gait
    assert scaled.ratio == pytest.approx(2.0, rel=1e-12)
    assert p.com_height == pytest.approx(2.4)
    for key in ("step_length", "lift_height", "foot_spacing"):
        assert getattr(p, key) == pytest.approx(2.0 * PAPER[key], rel=1e-9), key
    assert (p.foot_length, p.foot_width) == pytest.approx((0.64, 0.36), rel=1e-9)
    # the CoM stands 3 cm inside the sole centre on the lab biped, 6 cm on a sole twice as wide
    assert p.com_shift == pytest.approx(0.7 - 2 * 0.06, rel=1e-9)
    assert p.speed == pytest.approx(0.08 * math.sqrt(2.0), rel=1e-9)
    assert p.module_duration == pytest.approx(PAPER_MODULE * math.sqrt(2.0), rel=1e-9)
    assert p.speed**2 / (G * 2 * LAB_LEG) == pytest.approx(0.08**2 / (G * LAB_LEG), rel=1e-9)
    assert plan_walk(scaled.gait).duration == pytest.approx(
        math.sqrt(2.0) * plan_walk(paper).duration, rel=1e-9
    )
    assert scaled.warnings == ()
    assert {c.field for c in scaled.changes} == {
        "com_height", "step_length", "lift_height", "foot_spacing", "foot_length",
        "foot_width", "com_shift", "speed",
    }  # fmt: skip


def test_each_change_is_reported_with_its_old_value_and_its_rule(tmp_path):
    """The report of the 2x robot, key by key in the rule's order, with the numbers the
    rule used written out: legs 2.24 / 1.12 m, spacing 0.7 / 0.35 m, the 0.36 m sole
    (the CoM target 3 cm inside the lab sole's centre doubles to 60 mm), Froude sqrt(2);
    the one-line note and the file header list the same."""
    big = lab_copy(tmp_path, "big", scale=2.0)
    scaled = scale_gait(load_preset("paper"), big)
    legs = "leg-length ratio 2.0000 = 2.24 / 1.12 m"
    expected = [
        ("com_height", 1.2, 2.4, "big.toml com_height"),
        ("step_length", 0.4, 0.8, legs),
        ("lift_height", 0.04, 0.08, legs),
        ("foot_spacing", 0.35, 0.7, "sole spacing 0.7 m x 0.35 / 0.35 m"),
        ("foot_length", 0.32, 0.64, "big's soles"),
        ("foot_width", 0.18, 0.36, "big's soles"),
        ("com_shift", 0.29, 0.58, "CoM target 60.0 mm inside the 0.36 m wide sole's centre"),
        ("speed", 0.08, 0.08 * math.sqrt(2), "Froude scaling, sqrt(g l / (g_ref l_ref)) = 1.4142"),
    ]
    assert [(c.field, c.rule) for c in scaled.changes] == [(f, r) for f, _, _, r in expected]
    for change, (_, old, new, _) in zip(scaled.changes, expected, strict=True):
        assert (change.old, change.new) == pytest.approx((old, new), rel=1e-9), change.field
    assert scaled.robot == "big" and scaled.gait.gait.robot == "big"
    # a request the gait file refuses is named as the rule's doing
    with pytest.raises(ConfigError) as info:
        scale_gait(load_preset("paper"), big, step_length=-0.5)
    assert str(info.value) == (
        "preset paper (scaled to big.toml): gait.step_length = -0.5: Input should be greater than 0"
    )
    assert scaled.note() == (
        "scaled gait 'paper' to big (docs/method.md §14): com_height 1.2 -> 2.4, "
        "step_length 0.4 -> 0.8, lift_height 0.04 -> 0.08, foot_spacing 0.35 -> 0.7, "
        "foot_length 0.32 -> 0.64, foot_width 0.18 -> 0.36, com_shift 0.29 -> 0.58, "
        "speed 0.08 -> 0.1131"
    )
    header = scaled.header("hgait gait --robot big.toml").splitlines()
    assert header[0] == "# Gait 'paper' scaled to the robot big by the rule of docs/method.md §14:"
    assert "leg-length ratio 2.0000 (reference: the laboratory biped, legs 1.12 m)" in header[1]
    assert header[3].endswith(f"cut to {REACH_MARGIN} of the longest they reach.")
    assert header[4:-1] == [f"# changed: {c.describe()}" for c in scaled.changes]
    assert header[-1] == "# made by: hgait gait --robot big.toml"
    assert (
        header[-2]
        == "# changed: speed 0.08 -> 0.113137 (Froude scaling, sqrt(g l / (g_ref l_ref)) = 1.4142)"
    )
    assert scaled.to_toml().startswith(scaled.header())
    assert (
        "# made by" not in scaled.header()
        and "# changed: nothing" in scale_gait(load_preset("paper"), load_robot()).header()
    )


def test_requests_on_a_gait_used_as_designed(tmp_path):
    """On the robot a gait was made for, a requested step and speed and the robot file's
    CoM height are applied and reported with their old values; on a robot it was not made
    for (and that is not the reference's gait scaled), the requests are applied but the
    file's CoM height is not (the gait's own is kept)."""
    lab = load_robot()
    used = scale_gait(load_preset("paper", {"com_height": 1.1}), lab, step_length=0.3, speed=0.06)
    assert used.changes == (
        ScaledField("com_height", 1.1, 1.2, "lab_biped.toml com_height"),
        ScaledField("step_length", 0.4, 0.3, "requested"),
        ScaledField("speed", 0.08, 0.06, "requested"),
    )
    p = used.gait.gait
    assert (p.com_height, p.step_length, p.speed) == (1.2, 0.3, 0.06)
    assert used.robot == "lab_biped"
    with pytest.raises(ConfigError) as info:
        scale_gait(load_preset("paper"), lab, speed=-1.0)
    assert str(info.value) == (
        "preset paper (requested): gait.speed = -1.0: Input should be greater than 0"
    )
    other = lab_copy(tmp_path, "other", scale=1.5)
    g1_walk = load_preset("g1-walk")
    foreign = scale_gait(g1_walk, other, step_length=0.2)
    assert foreign.changes == (
        ScaledField("step_length", g1_walk.gait.step_length, 0.2, "requested"),
    )
    assert foreign.gait.gait.com_height == g1_walk.gait.com_height != other.com_height
    assert foreign.robot == "other"


def test_the_laboratory_biped_changes_nothing():
    paper = load_preset("paper")
    scaled = scale_gait(paper, load_robot())
    assert scaled.changes == () and scaled.warnings == () and scaled.note() == ""
    assert scaled.gait.to_dict() == paper.to_dict()


def test_a_gait_on_the_robot_it_was_designed_for_is_used_as_written(tmp_path):
    # the tuned presets carry the robot they were tuned on: no rule touches them there
    # (the CoM rule would move paper-v0.25's tuned com_shift 0.176 m, and g1-walk is
    # G1's own gait, not the laboratory biped's)
    g1 = load_robot(ROBOTS_DIR / "g1.toml")
    for preset, robot in (("g1-walk", g1), ("paper-v0.25", load_robot()), ("paper", g1)):
        gait = load_preset(preset)
        if preset == "paper":  # the laboratory biped's gait scaled to G1, then again
            gait = scale_gait(gait, g1).gait
            assert gait.gait.robot == "g1"
        used = scale_gait(gait, robot)
        assert used.changes == () and used.note() == "", preset
        assert used.gait.to_dict() == gait.to_dict(), preset
    # a requested speed is still applied
    fast = scale_gait(load_preset("g1-walk"), g1, speed=0.1)
    assert fast.gait.gait.speed == 0.1 and [c.field for c in fast.changes] == ["speed"]
    # a gait of a robot other than the reference is not scaled to a third one: a warning
    other = lab_copy(tmp_path, "other")
    used = scale_gait(load_preset("g1-walk"), other)
    assert used.changes == () and used.gait.to_dict() == load_preset("g1-walk").to_dict()
    assert "designed for the robot 'g1', not 'other'" in used.warnings[0]
    # the reference's name is the shipped laboratory biped's
    assert REFERENCE_ROBOT == load_robot().name == load_preset("paper").gait.robot


def test_keys_the_user_set_are_kept_and_arguments_override(tmp_path):
    big = lab_copy(tmp_path, "big", scale=2.0)
    gait = load_preset("paper", {"speed": 0.1, "com_shift": 0.5})
    scaled = scale_gait(gait, big, keep=["speed", "gait.com_shift"]).gait.gait
    assert (scaled.speed, scaled.com_shift) == (0.1, 0.5)
    assert scaled.step_length == pytest.approx(0.8, rel=1e-9)
    assert scaled.module_duration == pytest.approx(0.8 / 0.1, rel=1e-9)
    # a requested speed: timing follows from step / speed
    fast = scale_gait(load_preset("paper"), big, speed=0.2).gait.gait
    assert fast.speed == 0.2 and fast.module_duration == pytest.approx(0.8 / 0.2, rel=1e-9)
    # a requested step: speed by Froude, timing from step / speed
    short = scale_gait(load_preset("paper"), big, step_length=0.5).gait.gait
    assert short.step_length == 0.5
    assert short.module_duration == pytest.approx(0.5 / (0.08 * math.sqrt(2)), rel=1e-9)
    with pytest.raises(ConfigError, match="speed"):
        scale_gait(gait, big, keep=["speed"], speed=0.2)


def test_the_plan_check_counts_single_support_as_the_criteria_do():
    """A rear foot raised by less than LIFT_HEIGHT in double support (a study's tiny
    ``swing_z`` bump) is no single support for the CoM check, as for the criteria's
    windows; raised by more, the CoM between the feet is far off that sole."""
    from harmonic_gait.gait.frames import LIFT_HEIGHT

    lab = load_robot()
    base = load_preset("paper", {"steps": 1})
    for lift, warned in ((0.5 * LIFT_HEIGHT, False), (2.0 * LIFT_HEIGHT, True)):
        data = base.to_dict()
        data["element"] = [
            {"component": "swing_z", "t_b": 0.3, "T": 1.0, "H": lift, "kind": "bump"}
        ]
        gait = type(base).from_dict(data, source="test")
        frames = plan_walk(gait).frames()
        lifted = frames.swing_foot[:, 2] - frames.support[:, 2]
        np.testing.assert_array_equal(frames.single_support, lifted > LIFT_HEIGHT)
        assert bool(check_gait_on_robot(gait, lab)) == warned, lift


def test_a_com_target_beside_the_sole_is_warned_and_the_rule_moves_it_inside(tmp_path):
    lab = load_robot()
    # no CoM shift: the CoM stays between the feet, 0.175 m from each sole centre, and the
    # sole reaches 0.09 m: 85 mm outside in every single-support frame
    middle = load_preset("paper", {"com_shift": 0.0, "steps": 1})
    warnings = check_gait_on_robot(middle, lab)
    assert len(warnings) == 1
    assert "leaves the" in warnings[0] and "by 85.0 mm" in warnings[0]
    assert check_gait_on_robot(load_preset("paper", {"steps": 1}), lab) == ()
    # scaled, the target goes to the inner half of the sole: 0.09 m of the 0.36 m sole
    big = lab_copy(tmp_path, "big", scale=2.0)
    scaled = scale_gait(middle, big, keep=["steps"])
    assert scaled.gait.gait.com_shift == pytest.approx(0.7 - 2 * 0.09, rel=1e-9)
    assert scaled.warnings == ()


def test_drives_too_weak_for_the_weight_are_warned(tmp_path):
    # standing on one sole in the nominal stance, the knee axis is shank x sin(knee / 2)
    # ahead of the sole centre and carries the whole weight on that lever
    knee_torque = LAB_MASS * G * LAB_SHANK * math.sin(LAB_KNEE / 2)
    lab = load_robot()
    by_role = {s.role: s for s in stance_torques(lab, torque_limit=3000.0)}
    assert by_role["knee"].torque == pytest.approx(knee_torque, rel=1e-9)
    assert by_role["ankle_pitch"].torque == pytest.approx(0.0, abs=1e-9)

    def weak(text: str) -> str:
        return text.replace("kp = 3.0e4", "kp = 5000.0").replace(
            "torque_limit = 3000.0", "torque_limit = 400.0"
        )

    robot = lab_copy(tmp_path, "weak", weak)
    warnings = check_gait_on_robot(load_preset("paper", {"steps": 0}), robot)
    assert len(warnings) == 2, warnings
    assert "gives at most 400 N m" in warnings[0] and f"{knee_torque:.4g} N m" in warnings[0]
    assert f"sag {knee_torque / 5000.0:.3f} rad" in warnings[1]
    assert f"kp >= {knee_torque / STATIC_SAG_LIMIT:.4g}" in warnings[1]
    # without a drive table the simulation falls back on the laboratory biped's drives
    bare = lab_copy(tmp_path, "bare", lambda text: text.split("[simulation.drive]")[0])
    (only,) = check_gait_on_robot(load_preset("paper", {"steps": 0}), bare)
    assert "no [simulation.drive] table" in only


def test_preset_scaled_to_g1_round_trips_through_its_file(tmp_path, capsys):
    out = tmp_path / "g1-paper.toml"
    g1 = ROBOTS_DIR / "g1.toml"
    assert main(["preset", "paper", "--robot", str(g1), "-o", str(out)]) == 0
    text = out.read_text()
    assert "docs/method.md §14" in text
    assert f"# made by: hgait preset paper --robot {g1} -o {out}" in text
    p = load_gait(out).gait
    # G1 by its robot file's header (hgait robot init): legs 0.689 m, soles 0.237 m apart,
    # feet 0.180 x 0.070 m; com_height 0.623 m
    legs = 0.689 / LAB_LEG
    assert p.com_height == 0.623
    assert p.step_length == pytest.approx(0.4 * legs, rel=1e-3)
    assert p.lift_height == pytest.approx(0.04 * legs, rel=1e-3)
    assert p.speed == pytest.approx(0.08 * math.sqrt(legs), rel=1e-3)
    assert p.foot_spacing == pytest.approx(0.237, abs=1e-3)
    assert (p.foot_length, p.foot_width) == pytest.approx((0.18, 0.07), abs=1e-6)
    assert p.com_shift == pytest.approx(p.foot_spacing - 2 * 0.03 * 0.07 / 0.18, abs=1e-6)
    # a --set key is kept as given
    kept = tmp_path / "slow.toml"
    assert (
        main(["preset", "paper", "--robot", str(g1), "--set", "speed=0.05", "-o", str(kept)]) == 0
    )
    assert load_gait(kept).gait.speed == 0.05
    assert load_gait(kept).gait.step_length == pytest.approx(p.step_length, abs=1e-6)


def test_a_gait_file_is_warned_not_scaled(tmp_path, capsys):
    robot = lab_copy(tmp_path, "weak", lambda text: text.replace("kp = 3.0e4", "kp = 5000.0"))
    mine = tmp_path / "mine.toml"
    load_preset("paper", {"com_shift": 0.0}).save(mine)
    out = tmp_path / "joints.csv"
    argv = ["ik", "--gait", str(mine), "--robot", str(robot.path), "--steps", "0"]
    assert main([*argv, "--rate", "20", "-o", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all(line.startswith("hgait: warning: ") for line in err), err
    assert "leaves the" in err[0] and "drives too weak" in err[1]


def test_the_fk_round_trip_finds_an_error_and_a_joint_at_its_limit():
    robot = load_robot()
    gait = load_preset("paper", {"steps": 0, "rate": 20.0})
    frames = plan_walk(gait).frames()
    traj = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    good = fk_round_trip(robot, frames, traj)
    assert good.passed() and good.frames == len(frames)
    assert max(good.sole_error, good.com_error) < 1e-9
    lo, hi = robot.joint_range.T
    assert good.joint_margin == pytest.approx(
        np.min(np.minimum(traj.joints - lo, hi - traj.joints))
    )
    # the base moved 1 mm: every sole and the CoM move with it
    traj.base_position[3] += (0.001, 0.0, 0.0)
    moved = fk_round_trip(robot, frames, traj)
    assert moved.sole_error == pytest.approx(0.001, abs=1e-9)
    assert moved.com_error == pytest.approx(0.001, abs=1e-9)
    assert moved.worst_time == frames.t[3] and not moved.passed()
    # a joint on its limit fails the round trip
    traj.base_position[3] -= (0.001, 0.0, 0.0)
    knee = robot.joint_roles.index("knee")
    traj.joints[0, knee] = hi[knee]
    at_limit = fk_round_trip(robot, frames, traj)
    assert at_limit.joint_margin == 0.0 and at_limit.margin_joint == robot.joint_names[knee]
    assert not at_limit.passed()


def test_a_step_out_of_reach_is_cut_and_keeps_the_froude_module_time(tmp_path):
    from harmonic_gait.exceptions import UnreachablePoseError
    from harmonic_gait.robot.robotinit import init_robot
    from harmonic_gait.robot.scaling import REACH_MARGIN, REACH_TOLERANCE
    from test_robotinit import LEG_LENGTH, biped_urdf, write_urdf

    _, robot = init_robot(write_urdf(tmp_path, biped_urdf()), tmp_path / "robot.toml")
    gait = load_preset("paper", {"steps": 1, "rate": 20.0})
    scaled = scale_gait(gait, robot, keep=["steps", "rate"])
    legs = LEG_LENGTH / LAB_LEG  # the synthetic biped's legs against the lab biped's

    def solve(g):
        return WholeBodyIK(robot).solve_frames(plan_walk(g).frames(), g.gait.k_h)

    leg_scaled = scaled.gait.with_overrides({"step_length": 0.4 * legs})
    with pytest.raises(UnreachablePoseError):  # the leg-scaled step is out of reach ...
        solve(leg_scaled)
    step = scaled.gait.gait.step_length
    assert step < 0.4 * legs
    solve(scaled.gait)  # ... the cut one is reached
    with pytest.raises(UnreachablePoseError):  # and the longest reached step is the bound
        solve(scaled.gait.with_overrides({"step_length": step / REACH_MARGIN + REACH_TOLERANCE}))
    (change,) = [c for c in scaled.changes if c.field == "step_length"]
    assert "out of reach" in change.rule
    # the module keeps its Froude duration 5 s x sqrt(legs): the speed drops with the step
    assert scaled.gait.gait.module_duration == pytest.approx(
        PAPER_MODULE * math.sqrt(legs), rel=1e-9
    )


def test_a_preset_on_another_robot_is_scaled_with_a_one_line_note(tmp_path, capsys):
    big = lab_copy(tmp_path, "big", scale=2.0)
    out = tmp_path / "joints.csv"
    argv = ["ik", "--preset", "paper", "--robot", str(big.path), "--steps", "0", "--rate", "20"]
    assert main([*argv, "--set", "lift_height=0.05", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    (note,) = captured.err.splitlines()
    assert note.startswith("hgait: scaled gait 'paper' to big (docs/method.md §14): ")
    assert "step_length 0.4 -> 0.8" in note and "lift_height" not in note  # --set is kept
    assert "FK round trip" in captured.out


def test_fit_scales_its_base_preset_to_the_robot_as_simulate_does(tmp_path, capsys):
    """``hgait fit --robot`` fits the pendulum at the *scaled* preset's speed and step:
    every length doubles, time stretches by sqrt(2), so speed grows by sqrt(2)."""
    big = lab_copy(tmp_path, "big", scale=2.0)
    out = tmp_path / "fit.toml"
    argv = ["fit", "--preset", "paper", "--robot", str(big.path), "--modules", "steady"]
    assert main([*argv, "--layers", "0", "-o", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("hgait: scaled gait 'paper' to big"), err
    fitted = load_gait(out).gait
    assert fitted.step_length == pytest.approx(2.0 * PAPER["step_length"], abs=1e-6)
    assert fitted.speed == pytest.approx(math.sqrt(2.0) * PAPER["speed"], abs=1e-6)
    assert fitted.com_height == pytest.approx(2.0 * 1.2, abs=1e-6)


def test_the_dimensions_of_a_robot_whose_sole_centre_is_off_its_patch(tmp_path):
    """The laboratory biped by hand (legs 1.12 m, soles 0.35 m apart, 0.32 x 0.18 m
    centred on their sole points, 220 kg, g = 9.81), and a copy whose sole points sit
    3 cm behind and 1 cm right of the patch centre: the patch's bounds move by as much,
    its size does not."""
    lab = robot_dimensions(load_robot())
    assert (lab.name, lab.leg_length, lab.sole_spacing) == ("lab_biped", LAB_LEG, LAB_SPACING)
    assert (lab.foot_length, lab.foot_width) == pytest.approx(LAB_FOOT)
    assert (lab.mass, lab.gravity, lab.com_height) == (LAB_MASS, G, 1.2)
    for side in ("left", "right"):
        assert lab.sole_bounds[side] == pytest.approx((-0.16, 0.16, -0.09, 0.09))
    moved = lab_copy(
        tmp_path, "moved", edit=lambda t: t.replace("[0.0, 0.0, -0.12]", "[-0.03, -0.01, -0.12]")
    )
    dim = robot_dimensions(moved)
    for side in ("left", "right"):
        assert dim.sole_bounds[side] == pytest.approx((-0.13, 0.19, -0.08, 0.10)), side
    assert (dim.foot_length, dim.foot_width) == pytest.approx(LAB_FOOT)


def test_a_com_target_off_the_support_sole_is_named_with_its_side_and_distance():
    """With no CoM shift the CoM target stays on the midline, 0.175 m from the support
    sole's centre, 85 mm past the 0.09 m half width: the first single support is on the
    right foot when the left swings first, on the left when the right does; the same walk
    heading 0.7 rad is measured in its soles' frames and says the same."""
    lab = robot_dimensions(load_robot())
    for overrides, side in (
        ({}, "right"),
        ({"first_swing": "right"}, "left"),
        ({"heading": 0.7}, "right"),
    ):
        message = com_outside_sole(load_preset("paper", {"com_shift": 0.0, **overrides}), lab)
        assert message.startswith(
            f"preset paper: the CoM target leaves the {side} support sole of lab_biped by 85.0 mm"
        ), overrides
        sign = "+" if side == "right" else "-"
        assert (
            f", {sign}0.175 m from the sole centre; sole 0.320 x 0.180 m); lower com_shift"
            in message
        )
    assert com_outside_sole(load_preset("paper"), lab) == ""


def test_stance_torques_by_hand_on_the_laboratory_biped():
    """On one foot in the nominal stance (knees bent 1 rad) with the weight over the sole
    centre: only the knee carries it, with the lever of the shank, 0.5 sin(0.5) m; the
    hips sit above the sole and the ankle's axes pass through the vertical."""
    torques = stance_torques(load_robot(), 140.0)
    assert [(s.joint, s.role) for s in torques] == [
        ("left_hip_yaw", "hip_yaw"), ("left_hip_roll", "hip_roll"),
        ("left_hip_pitch", "hip_pitch"), ("left_knee", "knee"),
        ("left_ankle_pitch", "ankle_pitch"), ("left_ankle_roll", "ankle_roll"),
    ]  # fmt: skip
    lever = LAB_SHANK * math.sin(LAB_KNEE / 2)
    for s in torques:
        expected = lever if s.role == "knee" else 0.0
        assert s.lever == pytest.approx(expected, abs=1e-12), s.joint
        assert s.torque == pytest.approx(expected * LAB_MASS * G, abs=1e-9), s.joint
        assert s.available == 140.0


@pytest.mark.parametrize("heading", [0.0, 0.7])
def test_a_com_target_ahead_of_the_support_sole_is_measured_along_the_sole(heading):
    """A CoM lead of 0.25 m puts the target 0.25 m ahead of the support sole's centre
    along the walk, 90 mm past its 0.16 m half length, and 3 cm inside it (the CoM target
    of the paper, (0.35 - 0.29) / 2): the same in the soles' frames of a walk heading
    0.7 rad."""
    gait = load_preset("paper", {"com_lead": 0.25, "heading": heading})
    message = com_outside_sole(gait, robot_dimensions(load_robot()))
    assert "support sole of lab_biped by 90.0 mm" in message
    assert "(CoM +0.250, +0.030 m from the sole centre" in message or (
        "(CoM +0.250, -0.030 m from the sole centre" in message
    )


def test_a_tuned_gait_s_length_elements_and_com_lead_scale_with_the_robot(tmp_path):
    """paper-optimised carries extra elements and a CoM lead: on the 2x robot every element
    on a length component doubles its amplitude by the leg rule, and the lead keeps its
    share of the sole (0.64 / 0.32: it doubles too); elements of angles keep theirs."""
    gait = load_preset("paper-optimised")
    scaled = scale_gait(gait, lab_copy(tmp_path, "big", scale=2.0))
    rules = {c.field: c for c in scaled.changes}
    legs = "leg-length ratio 2.0000 = 2.24 / 1.12 m"
    assert any(e.component in LENGTH_COMPONENTS for e in gait.element)
    for i, (before, after) in enumerate(zip(gait.element, scaled.gait.element, strict=True)):
        if before.component in LENGTH_COMPONENTS:
            amplitude = after.H
            assert amplitude == pytest.approx(2.0 * before.H, rel=1e-12), i
            assert rules[f"element.{i}.H"].rule == legs
            assert rules[f"element.{i}.H"].old == before.H
        else:
            assert after.H == before.H and f"element.{i}.H" not in rules
    lead = gait.gait.com_lead
    assert scaled.gait.gait.com_lead == pytest.approx(2.0 * lead, rel=1e-9)
    assert rules["com_lead"].rule == "same share of the 0.64 m long sole"
