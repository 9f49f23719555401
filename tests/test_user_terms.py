"""Parameters in the user's own terms (issue 14 items 2-4, issue 16 item 3): the DH table in
results, --fix joint<k>.<column>=VALUE, the scale statement, and the exports (DH YAML with
beta only where needed, URDF with limits and <calibration>, the UR kinematics YAML)."""

import json
import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from helpers import motoman_three_planes, touches_by_newton
from planecal.cli import main
from planecal.core.kinematics import tip_position
from planecal.core.problem import Touches
from planecal.data.io import write_touches
from planecal.errors import InputError
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.output.report import description_table, run_result_dict, run_summary_text
from planecal.output.robotfile import export_robot
from planecal.robot.convert import to_identification
from planecal.robot.describe import description_fk, rot_z, xyz_rpy_from_transform
from planecal.robot.export import placed_base_from_plane, to_description
from planecal.robot.load import description_from_dict, load_description
from planecal.robot.terms import Entry, parse_entry, with_entries
from planecal.robot.urdf import description_from_urdf, description_to_urdf

IRB120 = {  # ABB IRB 120, standard DH (mm, deg), joints named like the datasheet axes
    "name": "IRB 120", "frame": "base", "convention": "standard_dh",
    "joints": [
        {"theta_offset": 0, "d": 290, "a": 0, "alpha": -90, "name": "A1"},
        {"theta_offset": -90, "d": 0, "a": 270, "alpha": 0, "name": "A2"},
        {"theta_offset": 0, "d": 0, "a": 70, "alpha": -90, "name": "A3"},
        {"theta_offset": 0, "d": 302, "a": 0, "alpha": 90, "name": "A4"},
        {"theta_offset": 0, "d": 0, "a": 0, "alpha": -90, "name": "A5"},
        {"theta_offset": 180, "d": 72, "a": 0, "alpha": 0, "name": "A6"}],
    "tool": [12, 0, 60],
    "joint_limits": [[-165, 165], [-110, 110], [-110, 70], [-160, 160], [-120, 120],
                     [-400, 400]],
}


def _touches(desc, planes, rng, count=60, joint_noise=1e-5, newton=(2, 3)):
    """Touches of ``desc`` (the TRUE robot) on planes [(label, normal, point)]: random
    configurations whose tips are moved onto each plane by Newton steps on two joints."""
    n = desc.n_joints
    lim = desc.joint_limits if desc.joint_limits is not None else np.tile([-np.pi, np.pi],
                                                                          (n, 1))
    th0 = rng.uniform(0.6 * lim[:, 0], 0.6 * lim[:, 1], (4000, n))
    theta, labels = [], []
    for label, normal, point in planes:
        conv = to_identification(desc, np.array(normal, float), np.array(point, float),
                                 towards=np.zeros(3))
        th = touches_by_newton(conv.model.params, th0, joints=newton)
        tips = description_fk(desc, th)
        assert np.abs((tips - point) @ np.array(normal, float)).max() < 1e-6
        th = th[np.all((th > lim[:, 0]) & (th < lim[:, 1]), axis=1)][:count]
        assert len(th) == count
        theta.append(th + rng.normal(0, joint_noise, th.shape))
        labels += [label] * count
    return Touches(theta=np.vstack(theta), plane=tuple(labels))


def _rigid_rms(a, b):
    """RMS distance of points a to b after the best rigid fit (Kabsch)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(u @ vt))
    r = (u @ np.diag([1, 1, d]) @ vt).T
    return float(np.sqrt(np.mean(np.sum(((a - ca) @ r.T - (b - cb)) ** 2, axis=1))))


IRB_PLANES = [("table", [0, 0, 1], [0, 0, 150]), ("wall", [1, 0, 0], [420, 0, 0]),
              ("high", [0, 0, 1], [0, 0, 420])]


@pytest.fixture(scope="module")
def irb():
    nominal = description_from_dict(IRB120, "<irb120>")
    true = with_entries(nominal, {Entry(3, "d"): 302.7})
    touches = _touches(true, IRB_PLANES, np.random.default_rng(3))
    return nominal, true, touches


def test_entries_are_parsed_in_the_users_terms(irb):
    nominal, _, _ = irb
    assert parse_entry("joint4.d", nominal) == Entry(3, "d")
    assert parse_entry("A4.d", nominal) == Entry(3, "d")
    assert parse_entry("A2.theta_offset", nominal) == Entry(1, "theta_offset")
    for bad, msg in (("joint7.d", "no joint"), ("joint4.x", "not a DH-table entry"),
                     ("B4.d", "no joint")):
        with pytest.raises(InputError, match=msg):
            parse_entry(bad, nominal)


def test_fixing_the_measured_d4_recovers_the_true_robot(irb):
    """Issue 14: true d4 = 302.7, nominal 302. Held at the measured value, the calibrated
    robot's tip error after a rigid fit is at the noise level; at the nominal one, it is
    not (the scale rests on the wrong length)."""
    nominal, true, touches = irb
    rng = np.random.default_rng(5)
    lim = nominal.joint_limits
    r = rng.uniform(0.5 * lim[:, 0], 0.5 * lim[:, 1], (300, 6))
    p_true = description_fk(true, r)
    errors = {}
    for label, fixed in (("given", {"joint4.d": 302.7}), ("nominal", {"A4.d": None})):
        run = calibrate(nominal, touches, CalibrationOptions(fixed_entries=fixed))
        conv = run.assembled.conversion
        cal = to_description(conv, run.model, "standard_dh", hayati="beta")
        errors[label] = _rigid_rms(description_fk(cal, r), p_true)
        (held,) = run.held_entries
        assert held.parameters[0][0] == "d4" and held.given == (label == "given")
        rows = description_table(run)
        assert rows[3]["d"]["calibrated"] == pytest.approx(302.7 if label == "given" else 302)
        assert rows[3]["d"]["held"] == label and rows[3]["d"]["std"] == 0.0
        assert rows[3]["name"] == "A4"
        assert run.scale_detail["measured"] == (label == "given")
        scale_warnings = [w for w in run.warnings if "unmeasured nominal" in w]
        if label == "given":
            assert "joint4.d = 302.7 mm (given)" in run.scale and not scale_warnings
        else:
            assert "joint4.d = 302 mm (nominal)" in run.scale and scale_warnings
    assert errors["given"] < 0.02, errors
    assert errors["nominal"] > 10 * errors["given"], errors


def test_description_table_std_is_the_propagated_covariance():
    """UR5: the user's a2 is the identification a2 (derivative 1), so their std agree; the
    calibrated table is what to_description writes; tiny numbers print as 0."""
    desc = load_description("ur5")
    planes = [("floor", [0, 0, 1], [0, 0, -150]), ("wall", [1, 0, 0], [450, 0, 0]),
              ("top", [0, 0, 1], [0, 0, 250])]
    touches = _touches(desc, planes, np.random.default_rng(1), count=50)
    run = calibrate(desc, touches, CalibrationOptions())
    rows = description_table(run)
    assert [r["joint"] for r in rows] == [1, 2, 3, 4, 5, 6]
    a2 = rows[1]["a"]
    assert a2["std"] == pytest.approx(run.calibration.std["a2"], rel=1e-4)
    assert a2["unit"] == "mm" and rows[1]["alpha"]["std_unit"] == "mrad"
    al = rows[3]["alpha"]
    assert al["std"] == pytest.approx(1e3 * run.calibration.std["alpha4"], rel=1e-4)
    cal = to_description(run.assembled.conversion, run.model, "standard_dh", hayati="beta")
    assert a2["calibrated"] == pytest.approx(cal.table[1, 2], abs=1e-8)
    assert a2["correction"] == pytest.approx(a2["calibrated"] + 425.0, abs=1e-8)
    record = run_result_dict(run)
    assert record["description_table"] == rows
    assert "identification model" in record["identification_parameters_note"]
    for key in ("parameters", "corrections", "std", "std_mrad", "scale"):
        assert key in record  # the existing keys stay
    text = run_summary_text(run)
    assert "joint2.a" in text and "-0.0000" not in text
    assert not re.search(r"\de-\d", text.split("your DH table")[1]), text
    assert "gamma2" not in text.split("your DH table")[1]  # internal names only on request
    assert "identification-model parameters" in run_summary_text(run, internal=True)


def test_an_entry_that_cannot_be_held_alone_is_refused():
    desc = load_description("ur5")
    touches = _touches(desc, [("floor", [0, 0, 1], [0, 0, -150])], np.random.default_rng(2),
                       count=30)
    # UR5 axes 2-4 are parallel: only the sum of their d's is determined
    with pytest.raises(InputError, match="joint2.d is not determined by plane touches: .*"
                                         "parallel axes"):
        calibrate(desc, touches, CalibrationOptions(fixed_entries={"joint2.d": 5.0}))


# -- the command ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def irb_files(irb, tmp_path_factory):
    d = tmp_path_factory.mktemp("irb")
    nominal, _, touches = irb
    (d / "irb.yaml").write_text(yaml.safe_dump(IRB120))
    write_touches(d / "t.csv", touches)
    return d


def test_cli_fix_by_joint_name_and_the_summary(irb_files, capsys):
    d = irb_files
    rc = main(["calibrate", "--robot", str(d / "irb.yaml"), "--data", str(d / "t.csv"),
               "--reference-plane", "table", "--fix", "A4.d=302.7", "--out", str(d / "r.json"),
               "--no-guard"])
    out = capsys.readouterr().out
    assert rc == 0
    assert re.search(r"joint4 \(A4\)\.d\s+302\.0000\s+302\.7000\s+0\.7000\s+held \(given\)",
                     out), out
    assert "-0.0000" not in out and "e-31" not in out
    assert "joint4.d = 302.7 mm (given)" in out
    res = json.loads((d / "r.json").read_text())
    assert res["held_entries"][0]["identification_parameters"] == ["d4"]
    assert res["description_table"][3]["d"]["calibrated"] == pytest.approx(302.7)
    assert res["scale_detail"]["measured"] is True
    assert "base frame is not calibrated" in res["frame"]


def test_cli_fix_refusals(irb_files, capsys):
    d = irb_files
    for fix, msg in (("joint9.d=3", "no joint 'joint9'"), ("d4=302.7", "identification names only"),
                     ("joint4.d=abc", "not a number")):
        rc = main(["calibrate", "--robot", str(d / "irb.yaml"), "--data", str(d / "t.csv"),
                   "--fix", fix])
        err = capsys.readouterr().err
        assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1, err
    rc = main(["calibrate", "--robot", str(d / "irb.yaml"), "--data", str(d / "t.csv"),
               "--export", str(d / "x.yaml"), "--export-format", "ur"])
    assert rc == 2 and "--ur-hash" in capsys.readouterr().err


# -- exports ---------------------------------------------------------------------------------
def _calibrated_run(name, planes, seed=4, count=50):
    desc = load_description(name)
    touches = _touches(desc, planes, np.random.default_rng(seed), count=count,
                       joint_noise=2e-4)
    return desc, calibrate(desc, touches, CalibrationOptions(guard=False))


@pytest.fixture(scope="module")
def motoman_run():
    desc = load_description("motoman_right")
    touches = motoman_three_planes(desc, np.random.default_rng(0))
    run = calibrate(desc, touches, CalibrationOptions(reference="wall", guard=False))
    return desc, run


def _want(run, r):
    """The calibrated tips in the base frame, its first link placed on the nominal one."""
    conv = run.assembled.conversion
    bfp = placed_base_from_plane(conv, run.model)
    return tip_position(run.model.params, r) @ bfp[:3, :3].T + bfp[:3, 3]


def test_dh_yaml_has_beta_only_where_needed(motoman_run, tmp_path):
    desc, run = motoman_run
    conv = run.assembled.conversion
    path = tmp_path / "cal.yaml"
    export_robot(str(path), conv, run.model)
    text = path.read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("  - {")]
    with_beta = [k + 1 for k, ln in enumerate(rows) if "beta:" in ln]
    assert with_beta == [3]  # L and U are parallel: only row 3 needs Hayati's beta
    assert "only on row(s) 3" in text and "dh_common_normal" in text
    assert "xyz: [x, y, z] mm" in text and "Rz(yaw) Ry(pitch) Rx(roll)" in text
    back = load_description(str(path))
    r = np.random.default_rng(1).uniform(-2, 2, (40, 7))
    np.testing.assert_allclose(description_fk(back, r), _want(run, r), atol=1e-6)
    # the alternative without beta: plain DH, exact
    plain = tmp_path / "plain.yaml"
    export_robot(str(plain), conv, run.model, fmt="dh_common_normal")
    assert "beta" not in "".join(ln for ln in plain.read_text().splitlines()
                                 if not ln.startswith("#"))
    np.testing.assert_allclose(description_fk(load_description(str(plain)), r), _want(run, r),
                               atol=1e-3)  # exact up to the 10 decimals of d ~ 1e7 mm


def test_dh_urdf_has_limits_and_no_gimbal_lock(motoman_run, tmp_path):
    desc, run = motoman_run
    conv = run.assembled.conversion
    path = tmp_path / "cal.urdf"
    export_robot(str(path), conv, run.model)
    root = ET.parse(path).getroot()
    joints = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    assert len(joints) == 7
    for j in joints:
        lim = j.find("limit")
        assert float(lim.get("effort")) > 0 and float(lim.get("velocity")) > 0
        rpy = [float(v) for v in j.find("origin").get("rpy").split()]
        assert abs(rpy[1]) <= math.radians(45) + 1e-9, rpy  # away from gimbal lock
    assert "placeholders" in path.read_text()
    back = description_from_urdf(path, "base_link", "probe", [0, 0, 0])
    r = np.random.default_rng(2).uniform(-2, 2, (40, 7))
    np.testing.assert_allclose(description_fk(back, r), _want(run, r), atol=1e-6)
    # without the turn about the joint axis some origins sit at gimbal lock (theta_offset
    # -90 after alpha 90 on the Motoman): the written ones do not
    gen = to_description(conv, run.model, "general")
    pitches = [xyz_rpy_from_transform(gen.fixed[j] @ rot_z(gen.offsets[j]))[1][1]
               for j in range(7)]
    assert max(abs(p) for p in pitches) > math.radians(80)
    text = description_to_urdf(gen, effort=12.5, velocity=2.0)
    assert text.count('effort="12.5" velocity="2.0"') == 7


def test_urdf_calibration_tags_round_trip(motoman_run, tmp_path):
    """Joint offsets in <calibration rising>: joint position = reading + rising."""
    yourdfpy = pytest.importorskip("yourdfpy")
    desc, run = motoman_run
    conv = run.assembled.conversion
    path = tmp_path / "calib.urdf"
    export_robot(str(path), conv, run.model, fmt="urdf_calibration")
    robot = yourdfpy.URDF.load(str(path), load_meshes=False)
    revolute = [j for j in robot.robot.joints if j.type == "revolute"]
    rising = np.array([j.calibration.rising for j in revolute])
    assert np.abs(rising).max() > 1e-6  # the calibration moved some joint zeros
    nominal = tmp_path / "nominal.urdf"
    export_robot(str(nominal), conv, conv.model, fmt="urdf_calibration")
    text_nominal = nominal.read_text()
    origins = re.findall(r"<origin [^>]*>", path.read_text())
    # the origins are those of the calibrated geometry without the offset changes
    r = np.random.default_rng(3).uniform(-2, 2, (10, 7))
    want = _want(run, r)
    for k in range(len(r)):
        robot.update_cfg(dict(zip([j.name for j in revolute], r[k] + rising, strict=True)))
        t = robot.get_transform("probe", "base_link")
        np.testing.assert_allclose(1000 * t[:3, 3], want[k], atol=1e-6)
    assert origins and 'rising="0.0"' in text_nominal


def test_ur_kinematics_yaml_round_trip(tmp_path):
    """The UR convention, written independently here: each joint translates (x, y, z),
    rotates by Rz(yaw) Ry(pitch) Rx(roll), then rotates about z by the joint angle."""
    planes = [("floor", [0, 0, 1], [0, 0, -150]), ("wall", [1, 0, 0], [450, 0, 0]),
              ("top", [0, 0, 1], [0, 0, 250])]
    desc, run = _calibrated_run("ur5", planes)
    conv = run.assembled.conversion
    path = tmp_path / "ur5_calibration.yaml"
    export_robot(str(path), conv, run.model, fmt="ur", ur_hash="calib_12788084448423163542")
    doc = yaml.safe_load(path.read_text())
    kin = doc["kinematics"]
    assert kin["hash"] == "calib_12788084448423163542"
    segs = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
    assert set(kin) == {*segs, "hash"}
    assert kin["forearm"]["x"] == pytest.approx(-0.425, abs=2e-3)  # laid out like UR's

    def rx(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    def ry(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rz(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])

    tool = np.array([float(v) for v in re.search(
        r"tool0\) frame, mm: \[([^\]]*)\]", path.read_text()).group(1).split(",")])
    r = np.random.default_rng(7).uniform(-3, 3, (25, 6))
    want = _want(run, r)
    for k in range(len(r)):
        R, p = np.eye(3), np.zeros(3)
        for j, nm in enumerate(segs):
            s = kin[nm]
            p = p + R @ (1000.0 * np.array([s["x"], s["y"], s["z"]]))
            R = R @ rz(s["yaw"]) @ ry(s["pitch"]) @ rx(s["roll"]) @ rz(r[k, j])
        tip = p + R @ tool
        np.testing.assert_allclose(tip, want[k], atol=1e-6)


# -- the smaller items of issue 22 ------------------------------------------------------------
def test_validate_prints_one_verdict_that_counts_every_split():
    """Issue 22: validate printed its verdict twice ("8 of 8 splits better" and "0 of 8")."""
    from planecal.identification.crossval import Split
    from planecal.output.text import validation_lines

    ok = Split("a", "t", "h", 1.0, 0.5, {}, {}, 0.4, 20, ())
    bad = Split("b", "t", "h", 1.0, 2.0, {}, {}, 0.4, 20, ())
    failed = Split("c", "t", "h", np.nan, np.nan, {}, {}, np.nan, 0, (), error="refused")
    lines = validation_lines([ok, bad, failed])
    verdicts = [ln for ln in lines if "splits predict" in ln]
    assert verdicts == ["1 of 3 splits predict held-out touches at least as well as the "
                        "nominal model; 1 predict worse than the nominal model: the "
                        "calibration overfits; fix more parameters or add touches; 1 not "
                        "calibrated (the reason is on their line)"]


def test_montecarlo_says_why_trials_were_left_out():
    """Issue 22: "5 trials left out" with no reason."""
    from planecal.output.text import montecarlo_lines
    from planecal.studies.descmc import UNREACHABLE, DescriptionMonteCarlo

    mc = DescriptionMonteCarlo(setup=None, summaries={}, failed={"map": 5}, failed_reasons={
        "map": {UNREACHABLE: 3, "the calibration refused: a length jumps": 2}})
    (line,) = montecarlo_lines(mc)
    assert line == ("MAP: 5 trials left out: 3 x a planned pose is out of the true robot's "
                    "reach; 2 x the calibration refused: a length jumps")


def test_the_scale_hint_is_this_robots_own(irb):
    """Issue 22: every robot's scale warning said "e.g. --fix joint4.d=302.7" (the tutorial
    IRB 120's). It names this robot's longest calibrated link length."""
    desc = load_description("ur5")
    touches = _touches(desc, [("floor", [0, 0, 1], [0, 0, -150]),
                              ("wall", [1, 0, 0], [450, 0, 0])], np.random.default_rng(1),
                       count=40)
    run = calibrate(desc, touches, CalibrationOptions(guard=False))
    warning = run.scale_detail["warning"]
    assert "fixed=joint2.a=MM" in warning and "nominal -425 mm" in warning, warning
    assert "302.7" not in warning
