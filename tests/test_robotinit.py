"""``hgait robot init``: robot files from bare URDF/MJCF models (docs/method.md §6, §7).

The synthetic bipeds are written here with known dimensions, so every expected value
(roles, sole centre, foot size, leg length, mass, nominal stance, drive gains) follows
from the numbers in this file, not from the generator.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from harmonic_gait.cli import main
from harmonic_gait.exceptions import ConfigError, RobotModelError
from harmonic_gait.gait.gaitfile import load_preset
from harmonic_gait.gait.walk import plan_walk
from harmonic_gait.robot.ik import WholeBodyIK
from harmonic_gait.robot.robotfile import ROBOTS_DIR, load_robot
from harmonic_gait.robot.robotinit import (
    SOLE_BOX_THICKNESS,
    draft_robot,
    init_robot,
    needs_conversion,
)
from harmonic_gait.robot.scaling import scale_gait
from harmonic_gait.sim.simulation import Simulator

# the synthetic biped [m, kg]
HIP_Y = 0.1  # hips at y = +-0.1 under the pelvis origin
THIGH = 0.4
SHANK = 0.4
FOOT_BOX = (0.2, 0.1, 0.05)  # foot block, length x width x height
FOOT_BOX_AT = (0.03, 0.0, -0.06)  # its centre below the ankle
SOLE_DEPTH = -FOOT_BOX_AT[2] + FOOT_BOX[2] / 2  # 0.085 m: sole plane under the ankle
LEG_LENGTH = THIGH + SHANK + SOLE_DEPTH  # hip to sole
MASS = {"pelvis": 10.0, "hip1": 0.5, "hip2": 0.5, "hip3": 0.5, "thigh": 2.0, "shank": 1.0}
MASS.update({"ankle": 0.3, "foot": 1.0})
TOTAL_MASS = MASS["pelvis"] + 2 * sum(v for k, v in MASS.items() if k != "pelvis")
AXIS = {"yaw": "0 0 1", "roll": "1 0 0", "pitch": "0 1 0"}
EFFORT = {"hip": 80.0, "knee": 120.0, "ankle": 60.0}
VELOCITY = {"hip": 12.0, "knee": 10.0, "ankle": 14.0}

# the laboratory biped's documented figures (README: 220 kg, legs 0.5 + 0.5 m, sole
# 0.12 m under the ankle; drive kp 3e4 N m/rad, kv 600 N m s/rad)
LAB_MASS, LAB_LEG, LAB_KP, LAB_KV = 220.0, 1.12, 3.0e4, 600.0
LAB_SOLE_WIDTH = 0.18  # its feet 0.32 x 0.18 m


def inertial(mass: float) -> str:
    i = mass * 0.01
    return (
        f'<inertial><mass value="{mass}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" '
        'ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def box(size: tuple[float, ...], at: tuple[float, ...]) -> str:
    return (
        f'<origin xyz="{at[0]} {at[1]} {at[2]}"/><geometry><box size="{size[0]} {size[1]} '
        f'{size[2]}"/></geometry>'
    )


def joint(name: str, parent: str, child: str, axis: str, z: float, kind: str) -> str:
    lo, hi = (-1.5, 1.5)
    if kind == "knee":  # bends with the foot going backwards
        lo, hi = (0.0, 2.5) if axis == AXIS["pitch"] else (-2.5, 0.0)
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0 0 {z}"/><axis xyz="{axis}"/><limit lower="{lo}" upper="{hi}" '
        f'effort="{EFFORT[kind]}" velocity="{VELOCITY[kind]}"/></joint>'
    )


def biped_urdf(
    hip_order: tuple[str, str, str] = ("yaw", "roll", "pitch"),
    *,
    foot: str = "collision",
    foot_mesh: str = "",
    ankle_roll_axis: str = AXIS["roll"],
    ankle_pitch_axis: str = AXIS["pitch"],
    knee_axis: str = AXIS["pitch"],
    hip_axes: dict[str, str] | None = None,
) -> str:
    """A 12-DOF biped: hip joints in ``hip_order`` (all at the hip point), knee, ankle
    pitch, ankle roll (``hip_axes`` replaces hip axes by role). ``foot``: ``"collision"`` (a collision box), ``"visual"`` (the box
    only as visual geometry), ``"mesh"`` (collision mesh file ``foot_mesh``), ``"none"``."""
    links = [f'<link name="pelvis">{inertial(MASS["pelvis"])}</link>']
    joints = []
    for side, sy in (("left", 1.0), ("right", -1.0)):
        chain = [f"{side}_hip_{r}" for r in hip_order]
        chain += [f"{side}_knee", f"{side}_ankle_pitch", f"{side}_ankle_roll"]
        bodies = [f"{side}_{b}" for b in ("hip1", "hip2", "hip3", "thigh", "shank", "foot")]
        kinds = ["hip"] * 3 + ["knee", "ankle", "ankle"]
        hip = {**AXIS, **(hip_axes or {})}
        axes = [hip[r] for r in hip_order] + [knee_axis, ankle_pitch_axis, ankle_roll_axis]
        offsets = [0.0, 0.0, 0.0, -THIGH, -SHANK, 0.0]
        parent = "pelvis"
        for k, (jname, body, kind, axis, z) in enumerate(
            zip(chain, bodies, kinds, axes, offsets, strict=True)
        ):
            mass = MASS[body.split("_", 1)[1]]
            if body.endswith("foot"):
                mass = MASS["ankle"] + MASS["foot"]
            geom = ""
            if body.endswith("foot"):
                if foot == "collision":
                    geom = f"<collision>{box(FOOT_BOX, FOOT_BOX_AT)}</collision>"
                elif foot == "visual":
                    geom = f"<visual>{box(FOOT_BOX, FOOT_BOX_AT)}</visual>"
                elif foot == "mesh":
                    geom = (
                        f'<collision><origin xyz="{FOOT_BOX_AT[0]} {FOOT_BOX_AT[1]} '
                        f'{FOOT_BOX_AT[2]}"/><geometry><mesh filename="{foot_mesh}"/>'
                        "</geometry></collision>"
                    )
            links.append(f'<link name="{body}">{inertial(mass)}{geom}</link>')
            if k == 0:
                joints.append(
                    f'<joint name="{jname}" type="revolute"><parent link="pelvis"/>'
                    f'<child link="{body}"/><origin xyz="0 {sy * HIP_Y} 0"/>'
                    f'<axis xyz="{axis}"/><limit lower="-1.5" upper="1.5" '
                    f'effort="{EFFORT[kind]}" velocity="{VELOCITY[kind]}"/></joint>'
                )
            else:
                joints.append(joint(jname, parent, body, axis, z, kind))
            parent = body
    return f'<robot name="biped">{"".join(links)}{"".join(joints)}</robot>'


def write_urdf(tmp_path: Path, text: str, name: str = "biped.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


ORDERS = {
    "yaw-roll-pitch": ("yaw", "roll", "pitch"),
    "pitch-roll-yaw": ("pitch", "roll", "yaw"),
    "roll-yaw-pitch": ("roll", "yaw", "pitch"),
}


@pytest.mark.parametrize("order", list(ORDERS))
def test_hip_orders(tmp_path, order):
    hip = ORDERS[order]
    urdf = write_urdf(tmp_path, biped_urdf(hip))
    draft, robot = init_robot(urdf, tmp_path / "robot.toml")
    roles = (*(f"hip_{r}" for r in hip), "knee", "ankle_pitch", "ankle_roll")
    for side in ("left", "right"):
        leg = robot.legs[side]
        assert leg.roles == roles
        assert leg.joints == (
            *(f"{side}_hip_{r}" for r in hip),
            f"{side}_knee",
            f"{side}_ankle_pitch",
            f"{side}_ankle_roll",
        )
        assert leg.foot_body == f"{side}_foot"
        np.testing.assert_allclose(
            leg.sole_position, (FOOT_BOX_AT[0], 0.0, -SOLE_DEPTH), atol=1e-9
        )
        assert draft.legs[side].foot_size == pytest.approx(FOOT_BOX[:2], abs=1e-9)
    assert draft.base_body == "pelvis"
    assert draft.total_mass == pytest.approx(TOTAL_MASS, rel=1e-9)
    assert draft.leg_length == pytest.approx(LEG_LENGTH, abs=1e-9)
    assert draft.sole_spacing == pytest.approx(2 * HIP_Y, abs=1e-9)
    # the nominal pose puts -knee/2 on the hip and ankle *pitch* joints wherever they are
    knee = draft.knee
    q = robot.joints_of(robot.nominal_qpos)
    expected = {"hip_pitch": -knee / 2, "knee": knee, "ankle_pitch": -knee / 2}
    for k, role in enumerate(robot.joint_roles):
        assert q[k] == pytest.approx(expected.get(role, 0.0), abs=1e-12), role
    # ... so the bent legs stand with both soles flat on z = 0 under the hips
    kin = robot.forward(robot.nominal_qpos)
    for side in ("left", "right"):
        assert kin.sole_position(side)[2] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(kin.sole_rotation(side), np.eye(3), atol=1e-12)
    hip_height = THIGH * math.cos(knee / 2) + SHANK * math.cos(knee / 2) + SOLE_DEPTH
    assert kin.base_position[2] == pytest.approx(hip_height, abs=1e-9)
    # the written file says the same when read back
    text = (tmp_path / "robot.toml").read_text()
    assert f'roles = ["{roles[0]}", "{roles[1]}", "{roles[2]}"' in text


def round_trip_error(robot, gait) -> tuple[float, float]:
    """Largest sole/CoM error [m] of an FK replay of the IK of ``gait``, and the smallest
    distance of any joint to its limits [rad]."""
    frames = plan_walk(gait).frames()
    traj = WholeBodyIK(robot).solve_frames(frames, gait.gait.k_h)
    err = 0.0
    for i in range(len(frames)):
        kin = robot.forward(traj.qpos(robot, i))
        err = max(
            err,
            float(np.abs(kin.left_sole_position - frames.left_foot[i, :3]).max()),
            float(np.abs(kin.right_sole_position - frames.right_foot[i, :3]).max()),
            float(np.abs(kin.com - frames.com[i]).max()),
        )
    lo, hi = robot.joint_range.T
    return err, float(np.minimum(traj.joints - lo, hi - traj.joints).min())


def scaled_gait(draft, robot, steps: int = 1, rate: float = 20.0):
    """The paper's gait scaled to a drafted robot by the rule of docs/method.md §14."""
    gait = load_preset("paper", {"steps": steps, "rate": rate})
    return scale_gait(gait, robot, keep=["steps", "rate"]).gait


def test_a_knee_axis_along_minus_y_bends_the_right_way(tmp_path):
    urdf = write_urdf(tmp_path, biped_urdf(knee_axis="0 -1 0"))
    draft, robot = init_robot(urdf, tmp_path / "robot.toml")
    k = draft.knee
    knee = robot.legs["left"].index("knee")
    q = robot.joints_of(robot.nominal_qpos)
    assert q[knee] == pytest.approx(-k) and q[6 + knee] == pytest.approx(-k)
    kin = robot.forward(robot.nominal_qpos)
    np.testing.assert_allclose(kin.left_sole_rotation, np.eye(3), atol=1e-12)
    hip_height = (THIGH + SHANK) * math.cos(k / 2) + SOLE_DEPTH
    assert kin.base_position[2] == pytest.approx(hip_height, abs=1e-9)


def test_pitch_roll_yaw_hip_walks_through_ik(tmp_path):
    urdf = write_urdf(tmp_path, biped_urdf(ORDERS["pitch-roll-yaw"]))
    draft, robot = init_robot(urdf, tmp_path / "robot.toml")
    assert WholeBodyIK(robot).analytic is None  # the closed form is for yaw-roll-pitch only
    err, margin = round_trip_error(robot, scaled_gait(draft, robot))
    assert err < 1e-6 and margin > 0.0


def test_drive_gains_keep_the_lab_sag_per_sole_width(tmp_path):
    """kp = omega_lab^2 m l^2 (w_lab / w), kv at the lab's damping ratio (DriveScaling),
    from the documented lab figures and the synthetic biped's 0.1 m wide foot block."""
    urdf = write_urdf(tmp_path, biped_urdf())
    draft = draft_robot(urdf, tmp_path / "robot.toml")
    omega2 = LAB_KP / (LAB_MASS * LAB_LEG**2)
    zeta = LAB_KV / (2 * math.sqrt(LAB_KP * LAB_MASS * LAB_LEG**2))
    inertia = TOTAL_MASS * LEG_LENGTH**2
    kp = omega2 * inertia * LAB_SOLE_WIDTH / FOOT_BOX[1]
    assert draft.drive.kp == pytest.approx(kp, rel=1e-9)
    assert draft.drive.kv == pytest.approx(2 * zeta * math.sqrt(kp * inertia), rel=1e-9)
    # the static sag of the CoM under the weight, m g l^2 / kp, per sole half width: the lab's
    g = 9.81
    sag_per_width = TOTAL_MASS * g * LEG_LENGTH**2 / kp / (FOOT_BOX[1] / 2)
    lab_sag_per_width = LAB_MASS * g * LAB_LEG**2 / LAB_KP / (LAB_SOLE_WIDTH / 2)
    assert sag_per_width == pytest.approx(lab_sag_per_width, rel=1e-9)
    assert draft.drive.torque_limit == max(EFFORT.values())
    assert draft.drive.velocity_limit == min(VELOCITY.values())
    assert draft.drive.armature == {}
    robot = load_robot(draft.write(tmp_path / "robot.toml"))
    drive = robot.config.simulation["drive"]
    assert drive["kp"] == pytest.approx(kp, rel=1e-5)
    assert drive["torque_limit"] == max(EFFORT.values())
    assert "armature" not in drive


def test_armature_goes_to_the_drive_table_and_the_simulation(tmp_path):
    urdf = write_urdf(tmp_path, biped_urdf())
    rotor = {"knee": 0.02, "hip_pitch": 0.01}
    _, robot = init_robot(urdf, tmp_path / "robot.toml", armature=rotor)
    assert robot.config.simulation["drive"]["armature"] == rotor
    m = Simulator(robot).model
    for leg in robot.legs.values():
        for name, role in zip(leg.joints, leg.roles, strict=True):
            assert m.dof_armature[m.jnt_dofadr[m.joint(name).id]] == rotor.get(role, 0.0)
    with pytest.raises(ConfigError, match=r"--armature: role = 'elbow'.*hip_yaw"):
        draft_robot(urdf, tmp_path / "robot.toml", armature={"elbow": 0.1})


def test_com_height_from_the_robot_file(tmp_path):
    urdf = write_urdf(tmp_path, biped_urdf())
    _, robot = init_robot(urdf, tmp_path / "robot.toml")
    gait = load_preset("paper")
    assert gait.gait.com_height != robot.com_height
    assert scale_gait(gait, robot).gait.gait.com_height == robot.com_height
    assert scale_gait(gait, robot, keep=["com_height"]).gait.gait.com_height == 1.20


def test_feet_without_collision_get_sole_boxes(tmp_path, capsys):
    urdf = write_urdf(tmp_path, biped_urdf(foot="visual"))
    out = tmp_path / "out" / "biped.toml"
    out.parent.mkdir()  # a file output's folder must exist (only --out folders are created)
    assert main(["robot", "init", str(urdf), "-o", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert sum("no collision geometry: added a sole box" in line for line in err) == 2
    robot = load_robot(out)
    assert robot.model_path == (tmp_path / "out" / "biped_model" / "biped.urdf").resolve()
    for side in ("left", "right"):
        foot = robot.legs[side].foot_body_id
        geoms = [
            g
            for g in range(robot.model.ngeom)
            if robot.model.geom_bodyid[g] == foot
            and robot.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
            and robot.model.geom_contype[g]
        ]
        assert len(geoms) == 1
        size = robot.model.geom_size[geoms[0]]
        np.testing.assert_allclose(2 * size, (*FOOT_BOX[:2], SOLE_BOX_THICKNESS), atol=1e-9)
        # the box's bottom face is the sole plane of the visual foot block
        np.testing.assert_allclose(
            robot.legs[side].sole_position, (FOOT_BOX_AT[0], 0.0, -SOLE_DEPTH), atol=1e-9
        )
    kin = robot.forward(robot.nominal_qpos)
    d = robot.make_data()
    bottoms = [
        d.geom_xpos[g, 2] - robot.model.geom_size[g, 2]
        for g in range(robot.model.ngeom)
        if robot.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and robot.model.geom_contype[g]
    ]
    assert bottoms == pytest.approx([kin.left_sole_position[2]] * 2, abs=1e-9)


def test_mjcf_feet_without_collision_get_sole_boxes(tmp_path):
    """The laboratory biped's MJCF with its rubber pads made visual only."""
    xml = (ROBOTS_DIR / "lab_biped.xml").read_text()
    pads = 'contype="1" conaffinity="1" condim="3"'
    assert xml.count(pads) == 1  # the "pad" default class
    (tmp_path / "lab.xml").write_text(xml.replace(pads, 'contype="0" conaffinity="0" condim="3"'))
    draft, robot = init_robot(tmp_path / "lab.xml", tmp_path / "lab.toml")
    assert len(draft.actions) == 2 and all(
        "added a sole box 0.320 x 0.180" in a for a in draft.actions
    )
    m = robot.model
    boxes = [g for g in range(m.ngeom) if m.geom_contype[g] and m.geom_conaffinity[g]]
    assert sorted(m.body(m.geom_bodyid[g]).name for g in boxes) == ["left_foot", "right_foot"]
    d = robot.make_data()
    for g in boxes:
        np.testing.assert_allclose(2 * m.geom_size[g], (0.32, 0.18, SOLE_BOX_THICKNESS), atol=1e-9)
        assert d.geom_xpos[g, 2] - m.geom_size[g, 2] == pytest.approx(0.0, abs=1e-9)
    assert robot.total_mass == pytest.approx(LAB_MASS, abs=1e-9)


@pytest.mark.parametrize("kind", ["dae", "ascii-stl"])
def test_meshes_mujoco_cannot_decode_are_converted(tmp_path, capsys, kind):
    import trimesh

    mesh = trimesh.creation.box(extents=FOOT_BOX)
    if kind == "dae":
        path = tmp_path / "meshes" / "foot.dae"
        path.parent.mkdir()
        path.write_bytes(trimesh.exchange.dae.export_collada(mesh))
    else:
        path = tmp_path / "meshes" / "foot.stl"
        path.parent.mkdir()
        path.write_text(trimesh.exchange.stl.export_stl_ascii(mesh))
    assert needs_conversion(path)
    urdf = write_urdf(tmp_path, biped_urdf(foot="mesh", foot_mesh="../meshes/" + path.name))
    (tmp_path / "urdf").mkdir()
    urdf = urdf.rename(tmp_path / "urdf" / "biped.urdf")
    out = tmp_path / "robot.toml"
    assert main(["robot", "init", str(urdf), "-o", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "converted 1 meshes" in err[0] and "binary STL" in err[0]
    converted = list((tmp_path / "robot_model" / "meshes").rglob("*.stl"))
    assert len(converted) == 1 and not needs_conversion(converted[0])
    robot = load_robot(out)
    for side in ("left", "right"):
        np.testing.assert_allclose(
            robot.legs[side].sole_position, (FOOT_BOX_AT[0], 0.0, -SOLE_DEPTH), atol=1e-6
        )


def test_the_lab_biped_mjcf_gives_back_its_robot_file(tmp_path):
    """From its MJCF alone, the laboratory biped's documented figures (README: soles 0.12 m
    under the ankles, 0.35 m apart, feet 0.32 x 0.18 m, 1.12 m hip to sole, 220 kg) and so
    its own drive gains and CoM height."""
    draft = draft_robot(ROBOTS_DIR / "lab_biped.xml", tmp_path / "lab.toml")
    lab = load_robot()
    for side in ("left", "right"):
        leg = draft.legs[side]
        assert leg.joints == lab.legs[side].joints and leg.roles == lab.legs[side].roles
        np.testing.assert_allclose(leg.sole_position, (0.0, 0.0, -0.12), atol=1e-9)
        assert leg.foot_size == pytest.approx((0.32, 0.18), abs=1e-9)
    assert draft.sole_spacing == pytest.approx(0.35, abs=1e-9)
    assert draft.leg_length == pytest.approx(LAB_LEG, abs=1e-9)
    assert draft.total_mass == pytest.approx(LAB_MASS, abs=1e-9)
    assert (draft.drive.kp, draft.drive.kv) == pytest.approx((LAB_KP, LAB_KV), rel=1e-9)
    assert draft.com_height == pytest.approx(lab.com_height, abs=5e-4)
    assert draft.knee == 1.0


# -- errors: one line, exit code 2 ---------------------------------------------------------


def run_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hgait: error: ")
    return err


def test_missing_model(tmp_path, capsys):
    err = run_error(capsys, ["robot", "init", str(tmp_path / "nope.urdf"), "-o", "r.toml"])
    assert "MODEL" in err and "nope.urdf" in err and "not found" in err


def test_unknown_model_format(tmp_path, capsys):
    (tmp_path / "robot.sdf").write_text("<sdf/>")
    err = run_error(capsys, ["robot", "init", str(tmp_path / "robot.sdf"), "-o", "r.toml"])
    assert "'.sdf'" in err and ".urdf" in err


def test_unresolved_package_model(tmp_path, capsys):
    err = run_error(
        capsys,
        [
            "robot",
            "init",
            "package://nopkg/r.urdf",
            "--package-dir",
            str(tmp_path),
            "-o",
            "r.toml",
        ],
    )
    assert "package://nopkg/r.urdf" in err and "--package-dir" in err


def test_one_leg_only_lists_the_candidates(tmp_path, capsys):
    # a right leg with five hinges (its ankle roll welded): one six-hinge chain is left
    text = biped_urdf().replace(
        '<joint name="right_ankle_roll" type="revolute">',
        '<joint name="right_ankle_roll" type="fixed">',
    )
    urdf = write_urdf(tmp_path, text)
    err = run_error(capsys, ["robot", "init", str(urdf), "-o", str(tmp_path / "r.toml")])
    assert "cannot decide the two feet" in err and "['left_foot']" in err and "--feet" in err


def test_wrong_feet_flag(tmp_path, capsys):
    urdf = write_urdf(tmp_path, biped_urdf())
    err = run_error(
        capsys,
        [
            "robot",
            "init",
            str(urdf),
            "--feet",
            "left_foot",
            "right_shank",
            "-o",
            str(tmp_path / "r.toml"),
        ],
    )
    assert "--feet" in err and "'right_shank'" in err and "['left_foot', 'right_foot']" in err


def test_axes_that_make_no_leg(tmp_path, capsys):
    urdf = write_urdf(tmp_path, biped_urdf(ankle_roll_axis=AXIS["yaw"]))
    err = run_error(capsys, ["robot", "init", str(urdf), "-o", str(tmp_path / "r.toml")])
    assert "left_ankle_roll: yaw" in err and "do not make a hip" in err


def test_feet_without_any_geometry(tmp_path, capsys):
    urdf = write_urdf(tmp_path, biped_urdf(foot="none"))
    err = run_error(capsys, ["robot", "init", str(urdf), "-o", str(tmp_path / "r.toml")])
    assert "left foot 'left_foot' has no geometry" in err and "<collision> box" in err


def test_two_root_bodies(tmp_path, capsys):
    xml = (
        '<mujoco><worldbody><body name="a"><joint type="hinge"/><geom size="0.1"/></body>'
        '<body name="b"><joint type="hinge"/><geom size="0.1"/></body></worldbody></mujoco>'
    )
    (tmp_path / "two.xml").write_text(xml)
    err = run_error(
        capsys, ["robot", "init", str(tmp_path / "two.xml"), "-o", str(tmp_path / "r.toml")]
    )
    assert "free-base body" in err and "['a', 'b']" in err


def test_unwritable_output(tmp_path, capsys):
    urdf = write_urdf(tmp_path, biped_urdf())
    (tmp_path / "file").write_text("")
    assert main(["robot", "init", str(urdf), "-o", str(tmp_path / "file" / "r.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("hgait robot init: error: argument -o/--output: ")
    assert "r.toml" in err and "file does not exist" in err


# -- the loader's rule: chain order, roles ----------------------------------------------------


def test_loader_names_the_chain_order(tmp_path):
    urdf = write_urdf(tmp_path, biped_urdf(ORDERS["pitch-roll-yaw"]))
    draft = draft_robot(urdf, tmp_path / "robot.toml")
    text = draft.to_toml().replace(
        '"left_hip_pitch", "left_hip_roll", "left_hip_yaw"',
        '"left_hip_yaw", "left_hip_roll", "left_hip_pitch"',
    )
    (tmp_path / "robot.toml").write_text(text)
    with pytest.raises(RobotModelError) as exc:
        load_robot(tmp_path / "robot.toml")
    msg = str(exc.value)
    assert "\n" not in msg and "out of chain order" in msg
    assert "['left_hip_pitch', 'left_hip_roll', 'left_hip_yaw', 'left_knee'" in msg


def test_loader_derives_missing_roles_and_checks_given_ones(tmp_path):
    urdf = write_urdf(tmp_path, biped_urdf(ORDERS["roll-yaw-pitch"]))
    text = draft_robot(urdf, tmp_path / "robot.toml").to_toml()
    (tmp_path / "robot.toml").write_text(re.sub(r"roles = \[[^\]]*\]", "", text))
    robot = load_robot(tmp_path / "robot.toml")
    assert robot.legs["left"].roles == (
        "hip_roll",
        "hip_yaw",
        "hip_pitch",
        "knee",
        "ankle_pitch",
        "ankle_roll",
    )
    bad = text.replace('roles = ["hip_roll", "hip_yaw"', 'roles = ["hip_roll", "knee"', 1)
    (tmp_path / "robot.toml").write_text(bad)
    with pytest.raises(RobotModelError, match=r"legs\.left\.roles.*each of"):
        load_robot(tmp_path / "robot.toml")


# -- robots of example-robot-data (a test dependency) ----------------------------------------


ERD = "package://example-robot-data/robots"


G1_ARMATURE = {  # G1's motors (7520-14, 7520-22, two 5020 at the ankle), docs/method.md §7.9
    "hip_pitch": 0.01017752,
    "hip_roll": 0.025101925,
    "hip_yaw": 0.01017752,
    "knee": 0.025101925,
    "ankle_pitch": 0.00721945,
    "ankle_roll": 0.00721945,
}


def test_g1_pitch_roll_yaw_hips(tmp_path):
    draft, robot = init_robot(
        f"{ERD}/g1_description/urdf/g1_29dof_rev_1_0.urdf",
        tmp_path / "g1.toml",
        package_dirs=["python:example-robot-data"],
        name="g1",
        armature=G1_ARMATURE,
    )
    # the shipped robot file is exactly what the command writes, followed by the
    # [stabiliser] table added by hand (docs/method.md §16.8)
    written = (tmp_path / "g1.toml").read_text()
    shipped = (ROBOTS_DIR / "g1.toml").read_text()
    assert shipped.startswith(written)
    assert shipped[len(written) :].startswith("\n[stabiliser]\n")
    assert robot.legs["left"].roles[:3] == ("hip_pitch", "hip_roll", "hip_yaw")
    assert robot.legs["right"].joints[0] == "right_hip_pitch_joint"
    assert draft.base_body == "pelvis" and draft.actions == ()
    err, margin = round_trip_error(robot, scaled_gait(draft, robot))
    assert err < 1e-6 and margin > 0.0


def test_talos_yaw_roll_pitch_keeps_the_fast_path(tmp_path):
    _, robot = init_robot(
        f"{ERD}/talos_data/robots/talos_reduced.urdf",
        tmp_path / "talos.toml",
        package_dirs=["python:example-robot-data"],
    )
    shipped = load_robot(ROBOTS_DIR / "talos.toml")
    assert robot.joint_names == shipped.joint_names
    for side in ("left", "right"):
        # the sole 0.107 m under the ankle axes (PAL's figure, to the mm), under its middle
        sole = robot.legs[side].sole_position
        assert sole[2] == pytest.approx(shipped.legs[side].sole_position[2], abs=1e-3)
        assert sole[1] == pytest.approx(0.0, abs=1e-3)
    assert WholeBodyIK(robot).analytic is not None
