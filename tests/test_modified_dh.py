"""Issue 22: your own robot in its own terms and frame, modified DH end to end.

A FANUC LR Mate 200iD-like arm written in modified DH (Craig), as its datasheet gives it.
Its touches are simulated from a "true" robot whose joint zeros are 0.12-0.25 deg and whose
lengths are 0.2-0.4 mm off, on three planes. The path: plan, simulate, calibrate,
``--fix joint4.d=...``, the export in modified DH, the export compared with the truth in
the robot's own base frame (no worse than nominal), the report.
"""

from __future__ import annotations

import json
import re
import textwrap

import numpy as np
import pytest
import yaml

from planecal.cli import main
from planecal.data.io import load_robot, read_touch_files, read_touches
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.robot.describe import description_fk
from planecal.robot.export import to_description
from planecal.robot.load import description_from_dict

LR_MATE = textwrap.dedent("""\
    name: LR Mate 200iD-like arm
    frame: base
    convention: modified_dh
    joints:                  # alpha a theta_offset d (Craig: alpha_{j-1}, a_{j-1})
      - {name: J1, alpha: 0, a: 0, theta_offset: 0, d: 330}
      - {name: J2, alpha: -90, a: 50, theta_offset: -90, d: 0}
      - {name: J3, alpha: 0, a: 330, theta_offset: 0, d: 0}
      - {name: J4, alpha: -90, a: 35, theta_offset: 0, d: 335}
      - {name: J5, alpha: 90, a: 0, theta_offset: 0, d: 0}
      - {name: J6, alpha: -90, a: 0, theta_offset: 0, d: 80}
    tool: [25, 0, 120]
    joint_limits: [[-170, 170], [-100, 145], [-70, 140], [-190, 190], [-125, 125], [-360, 360]]
    """)
TRUE = textwrap.dedent("""\
    name: the real LR Mate (simulated)
    frame: base
    convention: modified_dh
    joints:
      - {name: J1, alpha: 0, a: 0, theta_offset: 0.15, d: 330.3}
      - {name: J2, alpha: -90, a: 50.25, theta_offset: -89.8, d: 0}
      - {name: J3, alpha: 0, a: 330.4, theta_offset: 0.22, d: 0}
      - {name: J4, alpha: -90, a: 35.3, theta_offset: -0.18, d: 335.35}
      - {name: J5, alpha: 90, a: 0.25, theta_offset: 0.25, d: 0.3}
      - {name: J6, alpha: -90, a: 0.2, theta_offset: -0.12, d: 80.35}
    tool: [25.3, -0.2, 120.4]
    joint_limits: [[-170, 170], [-100, 145], [-70, 140], [-190, 190], [-125, 125], [-360, 360]]
    """)
INTERNAL = re.compile(r"(?<![\w.])(?:gamma|alpha|beta|d|a)\d+(?![\w.])")
"""An identification-model parameter name (d1, alpha0, a2) in a message."""
PLANES = "- {label: table, z: 0}\n- {label: wall, x: 450}\n- {label: side, y: -350}\n"


def _cli(*args: str) -> None:
    assert main([*args]) == 0, args


def base_frame_rms(robot, true, theta: np.ndarray, count: int = 1000) -> float:
    """RMS 3-D tip error (mm) against ``true`` in the robot's own base frame (no fit), at
    ``count`` random configurations uniform in the range of the touched readings."""
    lo, hi = theta.min(axis=0), theta.max(axis=0)
    r = np.random.default_rng(0).uniform(lo, hi, (count, theta.shape[1]))
    e = description_fk(robot, r) - description_fk(true, r)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@pytest.fixture(scope="module")
def lrmate(tmp_path_factory):
    d = tmp_path_factory.mktemp("lrmate")
    (d / "lrmate.yaml").write_text(LR_MATE)
    (d / "true.yaml").write_text(TRUE)
    (d / "planes.yaml").write_text(PLANES)
    robot, planes = str(d / "lrmate.yaml"), str(d / "planes.yaml")
    _cli("plan", "--robot", robot, "--planes", planes, "--count", "45", "--candidates", "500",
         "--out", str(d / "plan.csv"), "--quiet")
    for seed in ("1", "2"):
        _cli("simulate", "--robot", robot, "--true", str(d / "true.yaml"), "--planes", planes,
             "--poses", str(d / "plan.csv"), "--seed", seed, "--out", str(d / f"run{seed}.csv"))
    return d


def test_plan_is_on_the_three_planes(lrmate):
    plan = read_touches(str(lrmate / "plan.csv"))
    assert plan.count == 45 and plan.plane is not None
    assert set(plan.plane) == {"table", "wall", "side"}


def test_calibrate_shows_the_users_own_modified_dh_table(lrmate, capsys):
    d = lrmate
    _cli("calibrate", "--robot", str(d / "lrmate.yaml"), "--data", str(d / "run1.csv"),
         "--out", str(d / "r.json"), "--report", str(d / "report"))
    out = capsys.readouterr().out
    res = json.loads((d / "r.json").read_text())
    rows = res["description_table"]
    user = yaml.safe_load(LR_MATE)["joints"]
    assert [r["convention"] for r in rows] == ["modified_dh"] * 6
    for row, mine in zip(rows, user, strict=True):  # the user's own rows and values
        assert row["name"] == mine["name"]
        for c in ("alpha", "a", "theta_offset", "d"):
            assert row[c]["nominal"] == pytest.approx(mine[c], abs=1e-9), (row["entry"], c)
    # joint 1's row places the robot in its base frame: not determined, kept, no std
    for c in ("alpha", "a", "theta_offset", "d"):
        cell = rows[0][c]
        assert cell["status"] == "not_determined" and cell["std"] is None
        assert cell["calibrated"] == cell["nominal"] and "base frame" in cell["reason"]
    for c in ("alpha", "a", "theta_offset"):
        assert rows[3][c]["status"] == "calibrated" and rows[3][c]["std"] > 0
    tool = res["description_tool"]
    assert [tool[ax]["nominal"] for ax in "xyz"] == [25, 0, 120]  # the user's tool point
    assert abs(tool["z"]["correction"]) < 5  # not the -120 of a converted table
    # the printed table is the user's: modified DH, J2's offset -90 as written
    assert "your DH table (modified_dh" in out
    assert "joint2 (J2).theta_offset    -90.0000" in out
    assert "not determined" in out and "deg (std mrad)" in out
    # no internal identification name in what is printed (only with --internal)
    assert not INTERNAL.findall(out + capsys.readouterr().err), INTERNAL.findall(out)
    assert "scale rests on" in res["scale_detail"]["statement"]
    assert "joint4.d=MM" in res["scale_detail"]["warning"]  # this robot's own length
    assert any("mirror image" in s for s in res["not_checked_by_planes"])
    report = d / "report" / "report.html"
    assert report.is_file() and "LR Mate 200iD-like arm" in report.read_text()
    assert "not determined" in report.read_text()  # the marks of description_table


def test_fix_export_and_the_robots_own_base_frame(lrmate, capsys):
    """--fix joint4.d works on modified DH; the export is modified DH with the user's row 1
    and the held value exactly; in the robot's own base frame it is better than nominal
    (and than the nominal-plane-fit placement that issue 22 measured worse)."""
    d = lrmate
    data = f"{d / 'run1.csv'},{d / 'run2.csv'}"
    _cli("calibrate", "--robot", str(d / "lrmate.yaml"), "--data", data,
         "--fix", "joint4.d=335.35", "--export", str(d / "cal.yaml"),
         "--export-format", "modified_dh", "--out", str(d / "fixed.json"), "--quiet")
    res = json.loads((d / "fixed.json").read_text())
    assert res["held_entries"][0]["entry"] == "joint4.d"
    assert res["description_table"][3]["d"]["held"] == "given"
    text = (d / "cal.yaml").read_text()
    assert "convention: modified_dh" in text and "base:" not in text.split("name:")[1]
    cal = load_robot(str(d / "cal.yaml"))
    nominal, true = load_robot(str(d / "lrmate.yaml")), load_robot(str(d / "true.yaml"))
    assert cal.convention == "modified_dh"
    assert cal.table[3, 1] == 335.35  # the held value, exactly
    np.testing.assert_array_equal(cal.table[0, :4], nominal.table[0, :4])  # J1 kept
    theta = read_touch_files([str(d / "run1.csv"), str(d / "run2.csv")], 6)[0].theta
    rms_nominal = base_frame_rms(nominal, true, theta)
    rms_export = base_frame_rms(cal, true, theta)
    # the earlier placement (the nominal plane fit), for the record of what was fixed
    desc = load_robot(str(d / "lrmate.yaml"))
    run = calibrate(desc, read_touch_files([str(d / "run1.csv"), str(d / "run2.csv")], 6)[0],
                    CalibrationOptions(fixed_entries={"joint4.d": 335.35}, guard=False))
    plane_placed = to_description(run.assembled.conversion, run.model, "modified_dh",
                                  hayati="beta", placement="plane")
    rms_plane = base_frame_rms(plane_placed, true, theta)
    print(f"LR Mate, base frame RMS over 1000 configurations: nominal {rms_nominal:.3f} mm, "
          f"export {rms_export:.3f} mm, nominal-plane placement {rms_plane:.3f} mm")
    assert rms_export <= rms_nominal
    assert rms_export < 0.6 * rms_nominal
    assert rms_export < rms_plane
    # the export reads back with the same numbers as the calibration
    again = description_from_dict(yaml.safe_load(text), "cal.yaml")
    r = np.random.default_rng(3).uniform(-1, 1, (20, 6))
    np.testing.assert_allclose(description_fk(again, r), description_fk(cal, r), atol=1e-6)


def test_modified_dh_beta_is_written_and_documented(lrmate):
    """Axes 2 and 3 are parallel: a calibration tilts them, and the modified-DH export
    writes Hayati's beta on joint 3's row (with its alpha and a), saying so in its header."""
    d = lrmate
    _cli("calibrate", "--robot", str(d / "lrmate.yaml"), "--data", str(d / "run1.csv"),
         "--export", str(d / "beta.yaml"), "--quiet")
    text = (d / "beta.yaml").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("  - {")]
    assert [k + 1 for k, ln in enumerate(rows) if "beta:" in ln] == [3]
    assert "Rx(alpha) Tx(a) Ry(beta) Rz(theta) Tz(d)" in text


def test_modified_dh_refusals_name_the_users_entries(lrmate, capsys):
    d = lrmate
    for fix, msg in (("joint1.d=330.3", "joint1.d is not determined by plane touches"),
                     ("J1.theta_offset=0.15", "joint1.theta_offset is not determined"),
                     ("joint2.d=1", "joint2.d is not determined by plane touches"),
                     ("joint4.d=3353.5", "is far from the description's 335 mm")):
        rc = main(["calibrate", "--robot", str(d / "lrmate.yaml"), "--data",
                   str(d / "run1.csv"), "--fix", fix, "--out", str(d / "no.json")])
        err = capsys.readouterr().err
        assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1, err
        assert not (d / "no.json").exists()
        for internal in (" d1", "alpha0", "gamma1", "hayati="):
            assert internal not in err, err


def test_plan_select_observability_take_the_users_entries(lrmate, capsys):
    d = lrmate
    robot = str(d / "lrmate.yaml")
    _cli("observability", "--robot", robot, "--data", str(d / "run1.csv"),
         "--fix", "J4.d=335.35", "--quiet")
    _cli("select", "--robot", robot, "--candidates", str(d / "run1.csv"), "--count", "35",
         "--fix", "joint4.d", "--out", str(d / "sel.csv"), "--quiet")
    _cli("plan", "--robot", robot, "--planes", str(d / "planes.yaml"), "--count", "30",
         "--candidates", "300", "--out", str(d / "p.csv"))
    out = capsys.readouterr().out
    assert "auto-fix holds: joint" in out and "(nominal)" in out, out
    _cli("crosscheck", "--model", robot, "--model", str(d / "lrmate.yaml"), "--true",
         str(d / "true.yaml"), "--data", str(d / "run1.csv"))
    out = capsys.readouterr().out
    assert "in its own base frame (no fit)" in out


IRB120 = textwrap.dedent("""\
    name: IRB 120-like arm
    frame: base
    convention: standard_dh
    joints:
      - {name: J1, theta_offset: 0, d: 290, a: 0, alpha: -90}
      - {name: J2, theta_offset: -90, d: 0, a: 270, alpha: 0}
      - {name: J3, theta_offset: 0, d: 0, a: 70, alpha: -90}
      - {name: J4, theta_offset: 0, d: 302, a: 0, alpha: 90}
      - {name: J5, theta_offset: 0, d: 0, a: 0, alpha: -90}
      - {name: J6, theta_offset: 0, d: 72, a: 0, alpha: 0}
    tool: [30, 0, 110]
    joint_limits: [[-165, 165], [-110, 110], [-110, 70], [-160, 160], [-120, 120], [-400, 400]]
    """)
IRB120_TRUE = textwrap.dedent("""\
    name: the real arm (simulated)
    frame: base
    convention: standard_dh
    joints:
      - {name: J1, theta_offset: 0.05, d: 290, a: 0.05, alpha: -90}
      - {name: J2, theta_offset: -89.85, d: 0, a: 270.1, alpha: 0.01}
      - {name: J3, theta_offset: -0.1, d: 0, a: 69.95, alpha: -90.01}
      - {name: J4, theta_offset: 0.1, d: 302.7, a: 0.05, alpha: 90.01}
      - {name: J5, theta_offset: 0.2, d: 0, a: 0, alpha: -90}
      - {name: J6, theta_offset: -0.1, d: 72, a: 0, alpha: 0}
    tool: [30.5, -0.4, 110.8]
    joint_limits: [[-165, 165], [-110, 110], [-110, 70], [-160, 160], [-120, 120], [-400, 400]]
    """)


def test_tutorial_irb120_export_in_its_base_frame(tmp_path):
    """The tutorial's IRB 120: J1.d stays the 290 it is (issue 22 measured 291.07), and the
    export is better than nominal in the robot's own base frame."""
    (tmp_path / "irb.yaml").write_text(IRB120)
    (tmp_path / "true.yaml").write_text(IRB120_TRUE)
    (tmp_path / "planes.yaml").write_text("- {label: table, z: 0}\n- {label: wall, x: 400}\n"
                                          "- {label: side, y: -350}\n")
    robot, planes = str(tmp_path / "irb.yaml"), str(tmp_path / "planes.yaml")
    _cli("plan", "--robot", robot, "--planes", planes, "--count", "45", "--candidates",
         "500", "--out", str(tmp_path / "plan.csv"), "--quiet")
    _cli("simulate", "--robot", robot, "--true", str(tmp_path / "true.yaml"), "--planes",
         planes, "--poses", str(tmp_path / "plan.csv"), "--seed", "1", "--out",
         str(tmp_path / "run1.csv"))
    _cli("calibrate", "--robot", robot, "--data", str(tmp_path / "run1.csv"), "--fix",
         "joint4.d=302.7", "--export", str(tmp_path / "cal.yaml"), "--quiet")
    cal, nominal = load_robot(str(tmp_path / "cal.yaml")), load_robot(robot)
    true = load_robot(str(tmp_path / "true.yaml"))
    assert cal.table[0, 1] == 290.0 and cal.table[0, 0] == 0.0
    theta = read_touches(str(tmp_path / "run1.csv")).theta
    rms_nominal, rms_export = base_frame_rms(nominal, true, theta), base_frame_rms(cal, true,
                                                                                  theta)
    print(f"IRB 120, base frame RMS: nominal {rms_nominal:.3f} mm, export {rms_export:.3f} mm")
    assert rms_export < rms_nominal
