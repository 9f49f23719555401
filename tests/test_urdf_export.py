"""Writing a calibration back into the user's own URDF (urdf.patch_urdf)."""

import numpy as np
import pytest
import yourdfpy

from helpers import touches_by_newton
from planecal.cli import main
from planecal.core.problem import Touches
from planecal.data.io import write_touches
from planecal.robot.convert import to_identification
from planecal.robot.describe import description_fk
from planecal.robot.export import to_description
from planecal.robot.load import load_description
from planecal.robot.urdf import patch_urdf, patched_tool

URDF = """<?xml version="1.0"?>
<!-- a small test arm: 4 revolute joints, a fixed joint inside the chain, a branch -->
<robot name="tarm">
  <link name="world"/>
  <link name="base_link">
    <inertial><mass value="2.0"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
  </link>
  <link name="l1"><visual><geometry><box size="0.1 0.1 0.3"/></geometry></visual></link>
  <link name="l2"/>
  <link name="l2b"/>
  <link name="l3"/>
  <link name="flange"/>
  <link name="camera">
    <visual><geometry><cylinder radius="0.02" length="0.05"/></geometry></visual></link>
  <joint name="world_fix" type="fixed">
    <parent link="world"/><child link="base_link"/>
    <origin xyz="1 2 0" rpy="0 0 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0.02 0.1" rpy="0.1 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/>
  </joint>
  <joint name="elbow_fix" type="fixed">
    <parent link="l2"/><child link="l2b"/>
    <origin xyz="0.4 0 0.01" rpy="0 0.05 0"/>
  </joint>
  <joint name="j3" type="continuous">
    <parent link="l2b"/><child link="l3"/>
    <origin xyz="0 -0.03 0" rpy="0 0 0.2"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="l3"/><child link="flange"/>
    <axis xyz="1 0 0.2"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/>
  </joint>
  <joint name="camera_fix" type="fixed">
    <parent link="l1"/><child link="camera"/>
    <origin xyz="0 0.1 0.2" rpy="0 1.0 0"/>
  </joint>
  <transmission name="t2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="j2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="m2"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
</robot>
"""

TOOL = [350.0, 20.0, 40.0]
NAMES = ("j1", "j2", "j3", "j4")


def _write(tmp_path, urdf=URDF, signs=None, offsets=None):
    (tmp_path / "arm.urdf").write_text(urdf)
    lines = ["urdf: arm.urdf", "base_link: base_link", "tip_link: flange", f"tool: {TOOL}"]
    if signs is not None:
        lines.append(f"joint_signs: {signs}")
    if offsets is not None:
        lines.append(f"joint_offsets: {offsets}")
    (tmp_path / "arm.yaml").write_text("\n".join(lines) + "\n")
    return load_description(str(tmp_path / "arm.yaml"))


def _urdf_fk(text, tmp_path, desc_in, readings, tool):
    """Tool points (m, 3) mm of a URDF text in the base_link frame, evaluated by yourdfpy."""
    path = tmp_path / "check.urdf"
    path.write_text(text)
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    q = desc_in.joint_angles(readings)
    out = []
    for row in q:
        robot.update_cfg(dict(zip(NAMES, row, strict=True)))
        t = robot.get_transform("flange", "base_link")
        out.append(1000.0 * t[:3, 3] + t[:3, :3] @ tool)
    return np.array(out)


def _conv(desc):
    return to_identification(desc, np.array([0.0, 0, 1]), np.array([0.0, 0, -200]))


PERTURB = {"gamma2": 0.01, "a3": 0.5, "alpha3": 0.002, "d2": 0.3, "gamma4": -0.004, "a4": 0.7,
           "d4": -0.2, "alpha0": 0.001, "beta0": -0.002}


@pytest.mark.parametrize("signs,offsets", [(None, None), ([1, -1, 1, -1], [10, 0, -20, 5])])
def test_identity_gives_back_the_input(tmp_path, signs, offsets):
    desc = _write(tmp_path, signs=signs, offsets=offsets)
    conv = _conv(desc)
    nominal = to_description(conv, conv.model, "general")
    text = patch_urdf(tmp_path / "arm.urdf", desc, nominal, desc_nominal=nominal)
    assert text == URDF  # every origin is within rounding: the text is kept byte for byte
    np.testing.assert_allclose(patched_tool(tmp_path / "arm.urdf", desc, nominal), TOOL,
                               atol=1e-9)
    # without desc_nominal the gauge comes from the (here nominal) model itself: same result
    assert patch_urdf(tmp_path / "arm.urdf", desc, nominal) == URDF


@pytest.mark.parametrize("signs,offsets", [(None, None), ([1, -1, 1, -1], [10, 0, -20, 5])])
@pytest.mark.parametrize("with_nominal", [True, False])
def test_calibrated_fk_is_exact(tmp_path, signs, offsets, with_nominal):
    desc = _write(tmp_path, signs=signs, offsets=offsets)
    conv = _conv(desc)
    nominal = to_description(conv, conv.model, "general")
    model = conv.model.with_corrections(PERTURB)
    cal = to_description(conv, model, "general")
    kw = {"desc_nominal": nominal} if with_nominal else {}
    text = patch_urdf(tmp_path / "arm.urdf", desc, cal, comment="calibrated -- test", **kw)
    tool = patched_tool(tmp_path / "arm.urdf", desc, cal, **kw)
    r = np.random.default_rng(3).uniform(-2, 2, size=(15, 4))
    got = _urdf_fk(text, tmp_path, desc, r, tool)
    want = description_fk(cal, r)
    assert np.abs(got - want).max() < 1e-9
    # the calibration is visible (mm), so the comparison above is not trivial
    assert np.abs(want - description_fk(desc, r)).max() > 1.0
    # everything except the four revolute origins is kept
    robot = yourdfpy.URDF.load(str(tmp_path / "check.urdf"), build_scene_graph=False,
                               load_meshes=False)
    orig = yourdfpy.URDF.load(str(tmp_path / "arm.urdf"), build_scene_graph=False,
                              load_meshes=False)
    assert [lk.name for lk in robot.robot.links] == [lk.name for lk in orig.robot.links]
    assert robot.link_map["camera"].visuals[0].geometry.cylinder.radius == 0.02
    assert robot.link_map["l1"].visuals[0].geometry.box is not None
    assert robot.link_map["base_link"].inertial.mass == 2.0
    for j in orig.robot.joints:
        new = robot.joint_map[j.name]
        assert new.type == j.type and new.parent == j.parent and new.child == j.child
        if j.axis is not None:
            np.testing.assert_array_equal(new.axis, j.axis)
        if j.name not in NAMES:
            np.testing.assert_array_equal(new.origin, j.origin)
    assert "<transmission name=\"t2\">" in text and "<!-- calibrated - - test -->" in text
    assert '<joint name="j2"><hardwareInterface>' in text


def test_gamma_change_is_a_rotation_about_the_axis_in_that_joint(tmp_path):
    desc = _write(tmp_path)
    conv = _conv(desc)
    nominal = to_description(conv, conv.model, "general")
    cal = to_description(conv, conv.model.with_corrections({"gamma2": 0.01}), "general")
    text = patch_urdf(tmp_path / "arm.urdf", desc, cal, desc_nominal=nominal)
    (tmp_path / "p.urdf").write_text(text)
    new = yourdfpy.URDF.load(str(tmp_path / "p.urdf"), build_scene_graph=False)
    old = yourdfpy.URDF.load(str(tmp_path / "arm.urdf"), build_scene_graph=False)
    for name in ("j1", "j3"):
        np.testing.assert_allclose(new.joint_map[name].origin, old.joint_map[name].origin,
                                   atol=1e-14)
    assert old.joint_map["j4"].origin is None  # j4 has no <origin>, and still none
    assert new.joint_map["j4"].origin is None
    u = np.array([0.0, 1, 0])  # j2's axis: origin' = origin R(u, 0.01)
    c, s = np.cos(0.01), np.sin(0.01)
    rot = np.eye(4)
    rot[:3, :3] = c * np.eye(3) + s * np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]],
                                                [-u[1], u[0], 0]]) + (1 - c) * np.outer(u, u)
    np.testing.assert_allclose(new.joint_map["j2"].origin, old.joint_map["j2"].origin @ rot,
                               atol=1e-14)
    np.testing.assert_allclose(patched_tool(tmp_path / "arm.urdf", desc, cal,
                                            desc_nominal=nominal), TOOL, atol=1e-9)


def test_cli_export_patches_the_users_urdf(tmp_path):
    desc = _write(tmp_path)
    rng = np.random.default_rng(0)
    th0 = np.column_stack([rng.uniform(-1.5, 1.5, 3000), rng.uniform(-1.0, 1.0, 3000),
                           rng.uniform(-1.5, 1.5, 3000), rng.uniform(-3, 3, 3000)])
    tips = description_fk(desc, th0)
    files = []
    for label, normal, q in (("floor", [0, 0, 1], 30), ("high", [0, 0, 1], 70),
                             ("wall", [1, 0, 0], 60)):
        normal = np.array(normal, float)
        point = normal * np.percentile(tips @ normal, q)
        conv = to_identification(desc, normal, point, towards=np.zeros(3))
        th = touches_by_newton(conv.model.params, th0, joints=(1, 2))
        th = th[np.abs(th[:, 1]) < 1.9][:40]  # within j2's limits
        assert len(th) == 40
        f = tmp_path / f"{label}.csv"
        write_touches(f, Touches(theta=th, plane=(label,) * len(th)))
        files.append(str(f))
    out = tmp_path / "out.urdf"
    rc = main(["calibrate", "--robot", str(tmp_path / "arm.yaml"), "--data", ",".join(files),
               "--reference-plane", "floor", "--auto-fix", "--export", str(out), "--quiet"])
    assert rc == 0
    text = out.read_text()
    assert "planecal" in text and "tool point" in text
    robot = yourdfpy.URDF.load(str(out), build_scene_graph=True, load_meshes=False)
    assert "camera" in robot.link_map and "world" in robot.link_map
    assert robot.link_map["l1"].visuals[0].geometry.box is not None
    # exact touches of the nominal arm: the calibrated URDF has the nominal forward kinematics
    r = rng.uniform(-1, 1, size=(10, 4))
    got = _urdf_fk(text, tmp_path, desc, r, np.array(TOOL))
    assert np.abs(got - description_fk(desc, r)).max() < 1e-6


@pytest.mark.parametrize("signs,offsets", [(None, None), ([1, -1, 1, -1], [10, 0, -20, 5])])
def test_calibration_tags_carry_the_joint_offsets(tmp_path, signs, offsets):
    """calibration_tags: the joint offset changes go into <calibration rising> (added to an
    existing one), the origins carry the rest; FK with position + rising is exact."""
    urdf = URDF.replace('<axis xyz="0 1 0"/>\n    <limit lower="-2"',
                        '<axis xyz="0 1 0"/>\n    <calibration rising="0.25"/>\n'
                        '    <limit lower="-2"')
    desc = _write(tmp_path, urdf=urdf, signs=signs, offsets=offsets)
    conv = _conv(desc)
    nominal = to_description(conv, conv.model, "general")
    model = conv.model.with_corrections(PERTURB)
    cal = to_description(conv, model, "general")
    text = patch_urdf(tmp_path / "arm.urdf", desc, cal, desc_nominal=nominal,
                      calibration_tags=True)
    tool = patched_tool(tmp_path / "arm.urdf", desc, cal, desc_nominal=nominal)
    (tmp_path / "tags.urdf").write_text(text)
    robot = yourdfpy.URDF.load(str(tmp_path / "tags.urdf"), build_scene_graph=True,
                               load_meshes=False)
    rising = np.array([(robot.joint_map[nm].calibration.rising
                        if robot.joint_map[nm].calibration is not None else 0.0) for nm in NAMES])
    assert rising[1] != 0.25 and abs(rising[1] - 0.25) < 0.1  # added to the existing 0.25
    extra = rising - np.array([0.0, 0.25, 0.0, 0.0])
    assert np.abs(extra).max() > 1e-3  # gamma2, gamma4 were corrected
    r = np.random.default_rng(4).uniform(-2, 2, size=(10, 4))
    q = desc.joint_angles(r) + extra  # the old rising was not part of the description
    for k in range(len(r)):
        robot.update_cfg(dict(zip(NAMES, q[k], strict=True)))
        t = robot.get_transform("flange", "base_link")
        got = 1000.0 * t[:3, 3] + t[:3, :3] @ tool
        np.testing.assert_allclose(got, description_fk(cal, r[k:k + 1])[0], atol=1e-9)
