import math
import textwrap

import numpy as np
import pytest
import yaml

from planecal.errors import InputError
from planecal.robot.builtin import builtin_names
from planecal.robot.describe import (
    RobotDescription,
    axis_lines,
    description_fk,
    description_to_yaml,
    from_standard_dh,
    is_description_doc,
    rot_x,
    rot_y,
    rot_z,
    trans,
    transform_from_xyz_rpy,
    xyz_rpy_from_transform,
)
from planecal.robot.load import description_from_dict, load_description
from planecal.robot.urdf import description_from_urdf

BUILTINS = ("puma560_dh", "motoman_right", "ur5", "kuka_kr16")


def _doc(text):
    return yaml.safe_load(textwrap.dedent(text))


def test_builtins_present_and_load():
    for nm in BUILTINS:
        assert nm in builtin_names()
        d = load_description(nm)
        assert isinstance(d, RobotDescription)
        assert d.convention == "standard_dh"
    assert load_description("motoman_right").n_joints == 7
    assert load_description("motoman_right").ball_radius == 58
    with pytest.raises(InputError, match="identification model"):
        load_description("puma560")


def test_ur5_flange_at_zero_by_hand():
    # UR5 at zero readings: arm stretched along -x; flange at
    # (a2 + a3, -(d4 + d6), d1 - d5) = (-817.25, -191.45, -5.491) mm.
    ur5 = load_description("ur5")
    flange = from_standard_dh("f", ur5.table, np.zeros(3))
    np.testing.assert_allclose(description_fk(flange, np.zeros((1, 6)))[0],
                               [-817.25, -191.45, 89.159 - 94.65], atol=1e-9)


def test_fk_vectorised_equals_per_pose_and_sign():
    rng = np.random.default_rng(3)
    d = load_description("kuka_kr16")
    r = rng.uniform(-3, 3, (30, 6))
    all_at_once = description_fk(d, r)
    one = np.array([description_fk(d, x[None])[0] for x in r])
    np.testing.assert_allclose(all_at_once, one, atol=1e-12)
    # sign -1 on joints 1, 4, 6: same as sign +1 at negated readings
    plus = RobotDescription(name="p", fixed=d.fixed, signs=np.ones(6), offsets=d.offsets,
                            tool=d.tool)
    np.testing.assert_allclose(description_fk(plus, r * d.signs), all_at_once, atol=1e-9)


def test_modified_dh_equals_standard_dh():
    # Craig form of the standard PUMA table: row j = (theta_j, d_j, a_{j-1}, alpha_{j-1});
    # the last Tx(a6) Rx(alpha6) moves into the tool.
    std = load_description("puma560_dh")
    t = std.table
    rows = []
    for j in range(6):
        a_prev, al_prev = (0.0, 0.0) if j == 0 else (t[j - 1, 2], math.degrees(t[j - 1, 3]))
        rows.append({"alpha": al_prev, "a": a_prev, "theta_offset": math.degrees(t[j, 0]),
                     "d": float(t[j, 1])})
    tail = trans(t[5, 2], 0, 0) @ rot_x(t[5, 3])
    tool = (tail @ np.append(std.tool, 1))[:3]
    doc = {"name": "puma mdh", "frame": "base", "convention": "modified_dh", "joints": rows,
           "tool": [float(v) for v in tool]}
    mod = description_from_dict(doc, "mdh.yaml")
    r = np.random.default_rng(0).uniform(-3, 3, (40, 6))
    np.testing.assert_allclose(description_fk(mod, r), description_fk(std, r), atol=1e-9)
    # the axis directions agree too (the points on them differ: modified frames sit on them)
    np.testing.assert_allclose(axis_lines(mod)[1], axis_lines(std)[1], atol=1e-12)


def test_yaml_round_trip_with_base_and_signs():
    doc = _doc("""
        name: test arm
        frame: base
        convention: standard_dh
        base: {xyz: [10, -20, 30], rpy: [5, -10, 15]}
        joints:
          - {theta_offset: 10, d: 300, a: 50, alpha: -90}
          - {theta_offset: -90, d: 0, a: 400, alpha: 0}
          - {theta_offset: 0, d: 20, a: 30, alpha: 90, beta: 0.3}
        tool: [1, 2, 3]
        ball_radius: 5
        joint_limits: [[-170, 170], [-90, 200], [-10, 10]]
        joint_signs: [1, -1, 1]
        """)
    d = description_from_dict(doc, "t.yaml")
    text = description_to_yaml(d)
    d2 = description_from_dict(yaml.safe_load(text), "t2.yaml")
    r = np.random.default_rng(1).uniform(-3, 3, (20, 3))
    np.testing.assert_allclose(description_fk(d2, r), description_fk(d, r), atol=1e-8)
    np.testing.assert_allclose(d2.joint_limits, d.joint_limits, atol=1e-12)
    assert list(d2.signs) == [1, -1, 1] and d2.ball_radius == 5
    assert is_description_doc(doc) and not is_description_doc({"links": []})


def test_xyz_rpy_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(20):
        xyz, rpy = rng.normal(size=3) * 100, rng.uniform(-3, 3, 3) * [1, 0.5, 1]
        t = transform_from_xyz_rpy(xyz, rpy)
        x2, r2 = xyz_rpy_from_transform(t)
        np.testing.assert_allclose(transform_from_xyz_rpy(x2, r2), t, atol=1e-12)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"convention": "dh"}, "convention"),
        ({"colour": 1}, "unknown key"),
        ({"tool": [0, 0]}, "tool"),
        ({"joint_limits": [[0, 1]]}, "joint_limits"),
        ({"joint_signs": [1, 2]}, "joint_signs"),
        ({"joints": [{"d": 1, "twist": 3}, {"d": 1}]}, r"joints\[0\]"),
        ({"joints": [{"d": "x"}, {"d": 1}]}, r"joints\[0\]\.d"),
        ({"frame": "plane"}, "frame"),
        ({"base_link": "a"}, "base_link"),
    ],
)
def test_bad_description_names_file_and_key(change, match):
    doc = {"name": "x", "frame": "base", "convention": "standard_dh",
           "joints": [{"d": 1, "alpha": 90}, {"a": 2}], "tool": [0, 0, 1]}
    doc.update(change)
    with pytest.raises(InputError, match=match) as err:
        description_from_dict(doc, "robot.yaml")
    assert "robot.yaml" in str(err.value)


def test_missing_tool_is_an_error():
    with pytest.raises(InputError, match="robot.yaml: 'tool' is missing"):
        description_from_dict({"convention": "standard_dh", "joints": [{"d": 1}]}, "robot.yaml")


URDF = """<?xml version="1.0"?>
<robot name="bent">
  <link name="world"/><link name="base"/><link name="l1"/><link name="l1b"/>
  <link name="l2"/><link name="l3"/><link name="tool0"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 0 0.05" rpy="0 0 0.3"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="bracket" type="fixed"><parent link="l1"/><child link="l1b"/>
    <origin xyz="0.05 0.02 0.1" rpy="0.2 0 0"/></joint>
  <joint name="j2" type="revolute"><parent link="l1b"/><child link="l2"/>
    <origin xyz="0 0.1 0" rpy="0 0.1 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0" rpy="0.1 0.2 0.3"/><axis xyz="0.6 0 -0.8"/></joint>
  <joint name="flange" type="fixed"><parent link="l3"/><child link="tool0"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/></joint>
</robot>
"""


@pytest.fixture
def urdf_path(tmp_path):
    p = tmp_path / "bent.urdf"
    p.write_text(URDF)
    return p


def test_urdf_matches_yourdfpy_fk(urdf_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    tool = np.array([10.0, -5.0, 20.0])
    d = description_from_urdf(urdf_path, "world", "tool0", tool)
    assert d.n_joints == 3 and d.meta["joint_names"] == ("j1", "j2", "j3")
    np.testing.assert_allclose(d.joint_limits[:2], [[-3, 3], [-2, 2]])
    ref = yourdfpy.URDF.load(str(urdf_path), load_meshes=False)
    rng = np.random.default_rng(7)
    r = rng.uniform(-2, 2, (10, 3))
    ours = description_fk(d, r)
    for k in range(10):
        ref.update_cfg(r[k])
        t = ref.get_transform("tool0", "world")
        np.testing.assert_allclose(ours[k], t[:3, :3] @ tool + 1000 * t[:3, 3], atol=1e-9)


def test_urdf_yaml_with_signs_and_offsets(urdf_path, tmp_path):
    y = tmp_path / "robot.yaml"
    y.write_text("name: bent\nframe: base\nurdf: bent.urdf\nbase_link: world\n"
                 "tip_link: tool0\ntool: [10, -5, 20]\njoint_signs: [1, -1, 1]\n"
                 "joint_offsets: [0, 90, 0]\n")
    d = load_description(y)
    plain = description_from_urdf(urdf_path, "world", "tool0", [10, -5, 20])
    r = np.random.default_rng(8).uniform(-2, 2, (10, 3))
    q = r * [1, -1, 1] + np.radians([0, 90, 0])
    np.testing.assert_allclose(description_fk(d, r), description_fk(plain, q), atol=1e-9)
    # the URDF limits of q became limits of the readings: q2 in [-2, 2] -> r2 in [pi/2-2, pi/2+2]
    np.testing.assert_allclose(d.joint_limits[1], [np.pi / 2 - 2, np.pi / 2 + 2])


def test_urdf_errors(urdf_path):
    with pytest.raises(InputError, match="tip_link 'nope'"):
        description_from_urdf(urdf_path, "world", "nope", [0, 0, 0])
    with pytest.raises(InputError, match="does not descend"):
        description_from_urdf(urdf_path, "l2", "l1", [0, 0, 0])
    with pytest.raises(InputError, match="no such URDF"):
        description_from_urdf(urdf_path.parent / "x.urdf", "world", "tool0", [0, 0, 0])


def test_elementary_rotations_are_right_handed():
    np.testing.assert_allclose(rot_z(np.pi / 2)[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_x(np.pi / 2)[:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(np.pi / 2)[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-15)
