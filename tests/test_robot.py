"""Robot files and the laboratory biped model (docs/method.md §6, 7, 11)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError, RobotModelError
from harmonic_gait.robot.robotfile import LAB_BIPED, ROBOTS_DIR, load_robot, load_robot_config
from robot_files import lab_robot_variant

LEFT = [
    "left_hip_yaw",
    "left_hip_roll",
    "left_hip_pitch",
    "left_knee",
    "left_ankle_pitch",
    "left_ankle_roll",
]
RIGHT = [n.replace("left", "right") for n in LEFT]
TALOS = ROBOTS_DIR / "talos.toml"


@pytest.fixture(scope="module")
def lab():
    return load_robot()


# -- the laboratory biped ----------------------------------------------------------------


def test_lab_biped_mass_and_joints(lab):
    assert lab.total_mass == pytest.approx(220.0, rel=0.01)
    assert lab.joint_names == (*LEFT, *RIGHT)
    assert lab.model.nq == 19 and lab.model.nv == 18
    assert np.all(np.diff(lab.dof_adr) == 1)
    m = lab.model
    assert m.body_mass[m.body("body").id] == pytest.approx(152.0)
    assert m.body_subtreemass[m.body("left_hip_yaw_link").id] == pytest.approx(34.0)
    assert m.body_subtreemass[m.body("right_hip_yaw_link").id] == pytest.approx(34.0)
    # inertias consistent with the shapes: positive, triangle inequality
    inertia = m.body_inertia[1:]
    assert np.all(inertia > 0)
    assert np.all(inertia.sum(axis=1) - 2 * inertia.max(axis=1) >= -1e-12)


def test_lab_biped_height_and_stance(lab):
    d = mujoco.MjData(lab.model)
    mujoco.mj_forward(lab.model, d)  # qpos0: straight legs, base at 1.12 m
    top = d.geom_xpos[lab.model.geom("body_box").id][2] + lab.model.geom_size[0][2]
    sole = d.site_xpos[lab.sole_site_ids[0]][2]
    assert top - sole == pytest.approx(2.2, rel=0.02)
    kin = lab.forward(lab.nominal_qpos)
    assert kin.left_sole_position[1] - kin.right_sole_position[1] == pytest.approx(0.35)
    np.testing.assert_allclose(kin.left_sole_position[[0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(kin.left_sole_rotation, np.eye(3), atol=1e-12)
    assert lab.joints_of(lab.nominal_qpos)[3] > 0.5  # bent knee


def test_lab_biped_sole_sites_match_mjcf_sites(lab):
    d = lab.make_data()
    for side in ("left", "right"):
        ours = lab.legs[side].sole_site_id
        mjcf = lab.model.site(f"{side}_sole").id
        np.testing.assert_allclose(d.site_xpos[ours], d.site_xpos[mjcf], atol=1e-12)
        np.testing.assert_allclose(d.site_xmat[ours], d.site_xmat[mjcf], atol=1e-12)


def test_lab_biped_axes_intersect(lab):
    d = lab.make_data()
    for side in ("left", "right"):
        ids = lab.legs[side].joint_ids
        np.testing.assert_allclose(d.xanchor[ids[0]], d.xanchor[ids[1]], atol=1e-12)
        np.testing.assert_allclose(d.xanchor[ids[0]], d.xanchor[ids[2]], atol=1e-12)
        np.testing.assert_allclose(d.xanchor[ids[4]], d.xanchor[ids[5]], atol=1e-12)
        knee, ankle = d.xanchor[ids[3]], d.xanchor[ids[4]]
        assert np.linalg.norm(d.xanchor[ids[0]] - knee) == pytest.approx(0.5)
        assert np.linalg.norm(knee - ankle) == pytest.approx(0.5)
        assert np.linalg.norm(ankle - d.site_xpos[lab.legs[side].sole_site_id]) == (
            pytest.approx(0.12)
        )


def test_lab_biped_actuators_and_sensors(lab):
    m = lab.model
    names = [m.actuator(i).name for i in range(m.nu)]
    assert names == list(lab.joint_names)
    for i in range(m.nu):
        assert m.actuator_gainprm[i, 0] == pytest.approx(3e4)
        assert m.actuator_biasprm[i, 2] == pytest.approx(-600.0)
        j = m.actuator_trnid[i, 0]
        np.testing.assert_allclose(m.actuator_ctrlrange[i], m.jnt_range[j])
    for side in ("left", "right"):
        assert m.sensor(f"{side}_foot_force").dim == 3
        assert m.sensor(f"{side}_foot_torque").dim == 3


def test_scene_standing_sensor_sign():
    m = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / "lab_biped_scene.xml"))
    d = mujoco.MjData(m)
    for _ in range(300):
        mujoco.mj_step(m, d)
    fz_left = d.sensor("left_foot_force").data[2]
    fz_right = d.sensor("right_foot_force").data[2]
    weight_on_feet = (220.0 - 2 * 0.6) * 9.81
    assert fz_left < 0 and fz_right < 0
    assert fz_left + fz_right == pytest.approx(-weight_on_feet, rel=0.02)
    assert abs(d.qpos[2] - 1.12) < 0.005  # the rubber pads compress by a few mm


def test_lab_config_parses():
    cfg = load_robot_config(LAB_BIPED)
    assert cfg.com_height == pytest.approx(1.20)
    assert cfg.legs.left.joints == LEFT


# -- error cases --------------------------------------------------------------------------


def one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_missing_joint_lists_valid_names(tmp_path):
    path = lab_robot_variant(tmp_path, '"left_knee"', '"left_kne"')
    with pytest.raises(RobotModelError) as exc:
        load_robot(path)
    msg = one_line(exc)
    assert str(path) in msg and "legs.left.joints[3]" in msg and "'left_kne'" in msg
    assert "left_knee" in msg and "right_ankle_roll" in msg


def test_five_joints_in_a_leg(tmp_path):
    path = lab_robot_variant(tmp_path, ', "left_ankle_roll"]', "]")
    with pytest.raises(ConfigError) as exc:
        load_robot(path)
    msg = one_line(exc)
    assert "legs.left.joints" in msg and "exactly 6 joints" in msg and "got 5" in msg


def test_joint_that_is_not_a_hinge(tmp_path):
    path = lab_robot_variant(tmp_path, '"right_hip_yaw"', '"root"')
    with pytest.raises(RobotModelError) as exc:
        load_robot(path)
    assert "hinge" in one_line(exc) and "'root'" in str(exc.value)


def test_foot_above_hip(tmp_path):
    path = lab_robot_variant(
        tmp_path, "sole_position = [0.0, 0.0, -0.12]   #", "sole_position = [0.0, 0.0, 1.5]   #"
    )
    with pytest.raises(RobotModelError) as exc:
        load_robot(path)
    msg = one_line(exc)
    assert "legs.left.sole_position" in msg and "below the hip" in msg


def test_foot_above_hip_in_a_small_mjcf(tmp_path):
    # a model whose knee bends the other way up: the "foot" sits above the hip
    xml = (
        (ROBOTS_DIR / "lab_biped.xml")
        .read_text()
        .replace(
            '<body name="left_shank" pos="0 0 -0.5">', '<body name="left_shank" pos="0 0 0.5">'
        )
        .replace(
            '<body name="left_ankle_link" pos="0 0 -0.5">',
            '<body name="left_ankle_link" pos="0 0 0.5">',
        )
    )
    (tmp_path / "broken.xml").write_text(xml)
    text = LAB_BIPED.read_text().replace('"lab_biped.xml"', '"broken.xml"')
    text = text.replace("knee = 1.0", "knee = 0.0")
    (tmp_path / "broken.toml").write_text(text)
    with pytest.raises(RobotModelError, match="below the hip"):
        load_robot(tmp_path / "broken.toml")


def test_unknown_key(tmp_path):
    path = lab_robot_variant(tmp_path, "com_height = 1.20", "com_height = 1.20\ncom_hieght = 1.0")
    with pytest.raises(ConfigError) as exc:
        load_robot(path)
    msg = one_line(exc)
    assert "com_hieght" in msg and "unknown key" in msg and "com_height" in msg


def test_unknown_key_in_a_leg(tmp_path):
    path = lab_robot_variant(
        tmp_path, 'foot_body = "left_foot"', 'foot_body = "left_foot"\nfoot = 1'
    )
    with pytest.raises(ConfigError, match=r"legs\.left\.foot.*valid keys"):
        load_robot(path)


def test_robot_file_errors_are_whole(tmp_path):
    """A bad robot file's error field by field: the file, the dotted field, the value and
    what is allowed, the valid keys of an unknown one listed from the schema itself."""
    from harmonic_gait.robot.robotfile import LegConfig, NominalConfig, RobotConfig

    cases = [
        (
            ("com_height = 1.20", "com_height = 1.20\ncom_hieght = 1.0"),
            ("com_hieght", 1.0, f"unknown key; valid keys: {list(RobotConfig.model_fields)}"),
        ),
        (
            ('foot_body = "left_foot"', 'foot_body = "left_foot"\nfoot = 1'),
            ("legs.left.foot", 1, f"unknown key; valid keys: {list(LegConfig.model_fields)}"),
        ),
        (
            ("knee = 1.0", "knee = 1.0\nhip = 2"),
            ("nominal.hip", 2, f"unknown key; valid keys: {list(NominalConfig.model_fields)}"),
        ),
        (
            ('foot_body = "right_foot"\n', ""),
            ("legs.right.foot_body", None, "required key is missing"),
        ),
        (
            ("com_height = 1.20", 'com_height = "tall"'),
            (
                "com_height",
                "tall",
                "Input should be a valid number, unable to parse string as a number",
            ),
        ),
    ]
    for (old, new), expected in cases:
        path = lab_robot_variant(tmp_path, old, new)
        with pytest.raises(ConfigError) as exc:
            load_robot(path)
        got = (exc.value.source, exc.value.field, exc.value.value, exc.value.allowed)
        assert got == (str(path), *expected), new


def test_missing_files(tmp_path):
    with pytest.raises(ConfigError, match="robot file"):
        load_robot(tmp_path / "nope.toml")
    text = LAB_BIPED.read_text().replace('"lab_biped.xml"', '"nowhere.xml"')
    (tmp_path / "r.toml").write_text(text)
    with pytest.raises(RobotModelError) as exc:
        load_robot(tmp_path / "r.toml")
    assert "model = 'nowhere.xml'" in one_line(exc) and "not found" in str(exc.value)


def test_missing_body(tmp_path):
    path = lab_robot_variant(tmp_path, 'foot_body = "right_foot"', 'foot_body = "right_fot"')
    with pytest.raises(RobotModelError) as exc:
        load_robot(path)
    assert "legs.right.foot_body" in one_line(exc) and "right_foot" in str(exc.value)


def test_wrong_type_and_missing_key(tmp_path):
    path = lab_robot_variant(tmp_path, "com_height = 1.20", 'com_height = "tall"')
    with pytest.raises(ConfigError, match="com_height"):
        load_robot(path)
    path = lab_robot_variant(tmp_path, 'base_body = "body"', "", name="r2.toml")
    with pytest.raises(ConfigError, match=r"base_body.*missing"):
        load_robot(path)


def test_unresolvable_package_uri(tmp_path):
    urdf = tmp_path / "r.urdf"
    urdf.write_text(
        '<robot name="r"><link name="base"><visual><geometry>'
        '<mesh filename="package://nopkg/meshes/a.stl"/></geometry></visual></link></robot>'
    )
    text = LAB_BIPED.read_text().replace('"lab_biped.xml"', '"r.urdf"')
    (tmp_path / "r.toml").write_text(text)
    with pytest.raises(RobotModelError) as exc:
        load_robot(tmp_path / "r.toml")
    assert "package://nopkg/meshes/a.stl" in one_line(exc)


def test_errors_share_the_package_base_class(tmp_path):
    with pytest.raises(HarmonicGaitError):
        load_robot(tmp_path / "nope.toml")


# -- bring your own robot: Talos (URDF with package:// meshes) -----------------------------


@pytest.fixture(scope="module")
def talos():
    # example-robot-data is a test dependency (pyproject [test]): missing, this fails
    return load_robot(TALOS)


def test_talos_loads(talos):
    assert talos.model_path.name == "talos_reduced.urdf"
    assert talos.model_path.is_file()
    assert 80.0 < talos.total_mass < 100.0
    assert talos.model.nmesh > 0  # package:// meshes resolved
    assert talos.joint_names[0] == "leg_left_1_joint"
    kin = talos.forward(talos.nominal_qpos)
    assert kin.left_sole_position[1] - kin.right_sole_position[1] == pytest.approx(0.17)
    np.testing.assert_allclose(
        [kin.left_sole_position[2], kin.right_sole_position[2]], 0.0, atol=1e-12
    )
    assert 0.7 < kin.com[2] < 1.0


def test_talos_wrong_joint_lists_its_joints(talos, tmp_path):
    text = TALOS.read_text().replace('"leg_left_4_joint"', '"leg_left_knee"')
    (tmp_path / "talos.toml").write_text(text)
    with pytest.raises(RobotModelError) as exc:
        load_robot(tmp_path / "talos.toml")
    assert "leg_left_4_joint" in one_line(exc) and "arm_left_1_joint" in str(exc.value)


def test_talos_five_joints(talos, tmp_path):
    text = TALOS.read_text().replace(', "leg_right_6_joint"]', "]")
    (tmp_path / "talos.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"legs\.right\.joints.*exactly 6"):
        load_robot(tmp_path / "talos.toml")


def test_talos_foot_above_hip(talos, tmp_path):
    text = TALOS.read_text().replace(
        'foot_body = "leg_right_6_link"', 'foot_body = "leg_right_6_link"\nsole_position_x = 0'
    )
    (tmp_path / "t1.toml").write_text(text)
    with pytest.raises(ConfigError, match="unknown key"):
        load_robot(tmp_path / "t1.toml")
    text = TALOS.read_text().replace(
        "sole_position = [0.0, 0.0, -0.107]\n\n[legs.right]",
        "sole_position = [0.0, 0.0, 0.9]\n\n[legs.right]",
    )
    (tmp_path / "t2.toml").write_text(text)
    with pytest.raises(RobotModelError, match=r"legs\.left\.sole_position.*below the hip"):
        load_robot(tmp_path / "t2.toml")


def test_package_paths_resolve_in_the_listed_folders_in_order(tmp_path):
    """``package://PKG/REST`` by hand on a folder tree: a folder (relative to the robot
    file, or absolute) holding the package folder, or being it; a ``python:``
    distribution that does not have the file passes to the next entry; a folder of
    another name with the bare file at its top is not the package."""
    from harmonic_gait.robot.robotfile import _resolve_package

    mesh = tmp_path / "pkgs" / "robot_pkg" / "meshes" / "a.stl"
    mesh.parent.mkdir(parents=True)
    mesh.write_text("solid a")
    top = tmp_path / "pkgs" / "robot_pkg" / "b.stl"
    top.write_text("solid b")
    flat = tmp_path / "flat" / "b.stl"
    flat.parent.mkdir()
    flat.write_text("solid flat")
    base = tmp_path
    assert _resolve_package("robot_pkg", "meshes/a.stl", ["pkgs"], base) == mesh.resolve()
    absolute = [str(tmp_path / "pkgs")]
    assert _resolve_package("robot_pkg", "meshes/a.stl", absolute, base) == mesh.resolve()
    inside = [str(tmp_path / "pkgs" / "robot_pkg")]  # the package folder itself
    assert _resolve_package("robot_pkg", "meshes/a.stl", inside, base) == mesh.resolve()
    assert _resolve_package("robot_pkg", "b.stl", inside, base) == top.resolve()
    assert _resolve_package("robot_pkg", "b.stl", ["flat"], base) is None
    assert _resolve_package("robot_pkg", "b.stl", ["flat", "pkgs"], base) == top.resolve()
    python_first = ["python:no-such-distribution-here", "pkgs"]
    assert _resolve_package("robot_pkg", "meshes/a.stl", python_first, base) == mesh.resolve()
    assert _resolve_package("robot_pkg", "meshes/c.stl", ["pkgs", "flat"], base) is None


def test_the_nominal_stance_by_role_and_by_leg(tmp_path, lab):
    """By default each leg stands at [0, 0, -k/2, k, -k/2, 0] (yaw, roll, hip pitch, knee,
    ankle pitch, ankle roll) for the file's knee angle k, the base level at the origin
    with the soles' midpoint under it on the floor; a leg's own ``nominal`` replaces it;
    a list of the wrong length, or an angle outside its joint's range, is refused whole."""
    k = 0.8
    robot = load_robot(lab_robot_variant(tmp_path, "knee = 1.0", f"knee = {k}"))
    legs = robot.joints_of(robot.nominal_qpos)
    np.testing.assert_allclose(legs, [0.0, 0.0, -k / 2, k, -k / 2, 0.0] * 2, atol=0)
    a = robot.base_qpos_adr
    np.testing.assert_array_equal(robot.nominal_qpos[a + 3 : a + 7], [1.0, 0.0, 0.0, 0.0])
    kin = robot.forward(robot.nominal_qpos)
    mid = 0.5 * (kin.left_sole_position + kin.right_sole_position)
    np.testing.assert_allclose(mid[:2], 0.0, atol=1e-12)
    assert min(kin.left_sole_position[2], kin.right_sole_position[2]) == pytest.approx(0.0)
    own = [0.0, 0.05, -0.3, 0.6, -0.3, -0.05]
    anchor = 'foot_body = "right_foot"'
    robot = load_robot(lab_robot_variant(tmp_path, anchor, f"{anchor}\nnominal = {own}"))
    np.testing.assert_allclose(robot.joints_of(robot.nominal_qpos)[6:], own, atol=0)
    kin = robot.forward(robot.nominal_qpos)  # the soles now stand unevenly
    mid = 0.5 * (kin.left_sole_position + kin.right_sole_position)
    assert abs(robot.nominal_qpos[a + 1]) > 0.01  # so the base moved to centre them
    np.testing.assert_allclose(mid[:2], 0.0, atol=1e-12)
    assert min(kin.left_sole_position[2], kin.right_sole_position[2]) == pytest.approx(0.0)
    np.testing.assert_allclose(  # the left leg: the file's knee = 1.0
        robot.joints_of(robot.nominal_qpos)[:6], [0.0, 0.0, -0.5, 1.0, -0.5, 0.0], atol=0
    )
    for nominal, field, value, allowed in [
        ([0.0] * 5, "legs.right.nominal", [0.0] * 5, "exactly 6 angles [rad]"),
        (
            [0.0, 0.0, 0.0, 9.0, 0.0, 0.0],
            "legs.right.nominal (right_knee)",
            9.0,
            f"inside the joint range [{lab.joint_range[9][0]:.4g}, "
            f"{lab.joint_range[9][1]:.4g}] rad",
        ),
    ]:
        path = lab_robot_variant(tmp_path, anchor, f"{anchor}\nnominal = {nominal}")
        with pytest.raises(ConfigError) as exc:
            load_robot(path)
        got = (exc.value.source, exc.value.field, exc.value.value, exc.value.allowed)
        assert got == (str(path), field, value, allowed)


def test_leg_roles_are_each_role_once_in_chain_order():
    from harmonic_gait.robot.robotfile import LEG_JOINT_ROLES, check_leg_roles

    assert check_leg_roles(LEG_JOINT_ROLES) is None
    g1_order = ["hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll"]
    assert check_leg_roles(g1_order) is None  # any order of the hips, then of the ankles
    assert check_leg_roles(tuple(reversed(g1_order[3:])) + tuple(g1_order[:3])) == (
        "the three hip_* roles first, then knee, then the two ankle_* roles (chain order)"
    )
    for bad in (g1_order[:5], [*g1_order[:5], "hip_pitch"], [*g1_order[:5], "toe"]):
        assert check_leg_roles(bad) == f"each of {list(LEG_JOINT_ROLES)} once"


def test_mass_summary_splits_the_robot_below_its_base(lab):
    """The base body's own mass and each subtree hanging from it: together the robot's
    mass; the two legs alike on the symmetric biped."""
    from harmonic_gait.robot.robotfile import mass_summary

    masses = mass_summary(lab)
    m = lab.model
    assert masses[lab.base_body] == pytest.approx(m.body_mass[lab.base_body_id])
    assert sum(masses.values()) == pytest.approx(m.body_subtreemass[lab.base_body_id])
    legs = [v for k, v in masses.items() if k != lab.base_body]
    assert len(legs) == 2 and legs[0] == pytest.approx(legs[1])


def test_swapped_legs_are_named(tmp_path):
    path = lab_robot_variant(tmp_path, "[legs.left]", "[legs.tmp]", name="swapped.toml")
    swapped = path.read_text().replace("[legs.right]", "[legs.left]")
    path.write_text(swapped.replace("[legs.tmp]", "[legs.right]"))
    with pytest.raises(RobotModelError) as exc:
        load_robot(path)
    assert str(exc.value).startswith(
        f"{path}: legs.left.foot_body = 'right_foot': the left sole (y = "
    )
    assert str(exc.value).endswith("; legs swapped?")


LEFT_JOINTS = (
    '"left_hip_yaw", "left_hip_roll", "left_hip_pitch",\n'
    '          "left_knee", "left_ankle_pitch", "left_ankle_roll"'
)


def _left_joints(*names: str) -> str:
    return ", ".join(f'"{n}"' for n in names)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            LEFT_JOINTS,
            _left_joints(
                "left_hip_yaw",
                "left_hip_roll",
                "left_knee",
                "left_hip_pitch",
                "left_ankle_pitch",
                "left_ankle_roll",
            ),
            "legs.left.joints = ['left_hip_yaw', 'left_hip_roll', 'left_knee', "
            "'left_hip_pitch', 'left_ankle_pitch', 'left_ankle_roll']: out of chain order; "
            "list them from the hip to the foot: ['left_hip_yaw', 'left_hip_roll', "
            "'left_hip_pitch', 'left_knee', 'left_ankle_pitch', 'left_ankle_roll']",
        ),
        (
            LEFT_JOINTS,
            _left_joints(
                "left_hip_yaw",
                "left_hip_roll",
                "left_hip_pitch",
                "right_knee",
                "left_ankle_pitch",
                "left_ankle_roll",
            ),
            "legs.left.joints[3] = 'right_knee': is not on the chain from 'body' to "
            "foot_body 'left_foot'",
        ),
        (
            'foot_body = "left_foot"',
            'foot_body = "right_foot"',
            "legs.left.joints[0] = 'left_hip_yaw': is not on the chain from 'body' to "
            "foot_body 'right_foot'",
        ),
        (
            LEFT_JOINTS,
            _left_joints(
                "left_hip_yaw",
                "left_hip_roll",
                "left_hip_pitch",
                "left_knee",
                "left_knee",
                "left_ankle_roll",
            ),
            "legs.left.joints[4] = 'left_knee': used twice; each leg joint once",
        ),
    ],
)
def test_a_leg_off_its_chain_is_named_whole(tmp_path, old, new, message):
    path = lab_robot_variant(tmp_path, old, new)
    with pytest.raises(RobotModelError) as exc:
        load_robot(path)
    assert str(exc.value) == f"{path}: {message}"


def test_an_unknown_nominal_joint_lists_the_model_joints(tmp_path, lab):
    path = lab_robot_variant(tmp_path, "knee = 1.0", "knee = 1.0\njoints = { elbow = 0.5 }")
    with pytest.raises(RobotModelError) as exc:
        load_robot(path)
    names = [lab.model.joint(j).name for j in range(lab.model.njnt)]
    assert str(exc.value) == (
        f"{path}: nominal.joints.elbow = 0.5: no such joint in lab_biped.xml; "
        f"valid joints: {names}"
    )


def test_leg_joints_that_are_no_hinges_of_the_model_are_named_whole(tmp_path, lab):
    m = lab.model
    hinges = [
        m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    swap = '"left_hip_yaw", "left_hip_roll"'
    for joint, why in [
        ("left_hip_yawn", "no such joint in lab_biped.xml"),
        ("root", "is a mjJNT_FREE joint; leg joints must be hinges"),
    ]:
        path = lab_robot_variant(tmp_path, swap, f'"{joint}", "left_hip_roll"')
        with pytest.raises(RobotModelError) as exc:
            load_robot(path)
        assert str(exc.value) == (
            f"{path}: legs.left.joints[0] = '{joint}': {why}; valid hinge joints: {hinges}"
        )
    path = lab_robot_variant(tmp_path, swap, '"left_hip_roll"')
    with pytest.raises(ConfigError) as err:
        load_robot(path)
    assert (err.value.field, len(err.value.value)) == ("legs.left.joints", 5)
    assert err.value.allowed == (
        "exactly 6 joints (hinges, in chain order from the hip to the foot), got 5"
    )


def test_roles_given_in_the_file_are_checked_whole(tmp_path):
    anchor = 'foot_body = "left_foot"'
    chain = ["hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll"]
    robot = load_robot(lab_robot_variant(tmp_path, anchor, f"{anchor}\nroles = {chain}"))
    assert robot.legs["left"].roles == tuple(chain)
    for roles, why in [
        (chain[:5], "each of " + str(chain) + " once"),
        (
            ["knee", *chain[:3], *chain[4:]],
            "the three hip_* roles first, then knee, then the two ankle_* roles (chain order)",
        ),
    ]:
        path = lab_robot_variant(tmp_path, anchor, f"{anchor}\nroles = {roles}")
        with pytest.raises(RobotModelError) as exc:
            load_robot(path)
        assert str(exc.value) == (
            f"{path}: legs.left.roles = {roles}: one role per joint of legs.left.joints; {why}"
        )


def test_urdf_text_resolves_package_meshes_and_adds_the_compiler_options(tmp_path):
    """By hand on a two-link URDF: its package mesh becomes the file's absolute path
    (package folders relative to the robot file), the MuJoCo compiler options go right
    after the ``<robot>`` tag and nowhere else; an unresolvable mesh and a file without
    a robot are named whole."""
    from harmonic_gait.robot.robotfile import _urdf_text

    mesh = tmp_path / "pkgs" / "bot" / "meshes" / "foot.stl"
    mesh.parent.mkdir(parents=True)
    mesh.write_text("solid foot")
    urdf = tmp_path / "urdf" / "bot.urdf"
    urdf.parent.mkdir()
    body = '<link name="a"><visual><geometry><mesh filename="package://bot/meshes/foot.stl"/>'
    urdf.write_text(f'<robot name="bot">{body}</geometry></visual></link></robot>')
    robot_file = tmp_path / "bot.toml"
    text = _urdf_text(urdf, ["pkgs"], robot_file)
    ext = '<mujoco><compiler strippath="false" balanceinertia="true"/></mujoco>'
    expected_body = body.replace("package://bot/meshes/foot.stl", mesh.resolve().as_posix())
    assert text == f'<robot name="bot">{ext}{expected_body}</geometry></visual></link></robot>'
    with pytest.raises(RobotModelError) as exc:
        _urdf_text(urdf, ["elsewhere"], robot_file)
    assert str(exc.value) == (
        f"{robot_file}: package_dirs = ['elsewhere']: cannot resolve mesh "
        f"'package://bot/meshes/foot.stl' of bot.urdf (a folder holding the package folder "
        "'bot', or python:<distribution>)"
    )
    bare = tmp_path / "urdf" / "bare.urdf"
    bare.write_text("<robots/>")
    with pytest.raises(RobotModelError) as exc:
        _urdf_text(bare, [], robot_file)
    assert str(exc.value) == f"{robot_file}: model = 'bare.urdf': no <robot> element"
