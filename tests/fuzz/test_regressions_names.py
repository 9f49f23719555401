"""Issue 26, "Exports and programmes" and "What to build" item 4, as regression examples.

Each case was an exit 0 with a broken output, or a refusal after an output was written.
Now: one line ``planecal: error: ...``, exit 2, and nothing written (every check comes
before any output), or a correct file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from harness import run_cli, warm

from planecal.cli import main
from planecal.core.names import one_line, xml_comment, yaml_quoted
from planecal.core.problem import Touches
from planecal.data.io import dump_model, load_model, read_touches, touches_to_csv
from planecal.errors import InputError
from planecal.robot.describe import description_to_yaml
from planecal.robot.load import description_from_dict, load_description

IRB = """name: {name}
frame: base
convention: standard_dh
joints:
  - {{name: {j1}, theta_offset: 0, d: 290, a: 0, alpha: -90}}
  - {{name: J2, theta_offset: -90, d: 0, a: 270, alpha: 0}}
  - {{name: J3, theta_offset: 0, d: 0, a: 70, alpha: -90}}
  - {{name: J4, theta_offset: 0, d: 302, a: 0, alpha: 90}}
  - {{name: J5, theta_offset: 0, d: 0, a: 0, alpha: -90}}
  - {{name: J6, theta_offset: 0, d: 72, a: 0, alpha: 0}}
tool: [30, 0, 110]
"""
PLANES = ["--plane", "table: z = 0", "--plane", "wall: x = 400"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    warm()
    d = tmp_path_factory.mktemp("names")
    assert main(["simulate", "--robot", "ur5", "--plane", "wall: x = 450", "--plane",
                 "floor: z = -100", "--random", "12", "--seed", "1", "--quiet", "--out",
                 str(d / "ur5.csv")]) == 0  # set-up, not a case: no time bound
    return d


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def refused_writes_nothing(argv, folder: Path, inputs=(), pattern: str = "") -> str:
    before = _files(folder)
    o = run_cli(argv, inputs)
    assert o.code == 2, (o.code, o.err)
    assert pattern.lower() in o.err.lower(), o.err
    assert _files(folder) == before, f"a refusal wrote {_files(folder) - before}"
    return o.err


def test_comma_in_a_joint_name_is_refused(tmp_path):
    """Was: DH rows exported as {name: J,1, ...} that load back as d: null."""
    y = tmp_path / "irb.yaml"
    y.write_text(IRB.format(name="IRB", j1='"J,1"'))
    err = refused_writes_nothing(["simulate", "--robot", y, *PLANES, "--random", "5",
                                  "--out", tmp_path / "t.csv"], tmp_path, [y],
                                 "joints[0].name")
    assert "holds ','" in err
    # a name built in Python skips the check: it is quoted, so the YAML keeps every number
    desc = description_from_dict(yaml.safe_load(IRB.format(name="IRB", j1="J1")), "x")
    from dataclasses import replace

    odd = replace(desc, name="a: {b}, #c", meta={"joint_names": ("J,1", "J2", "J3", "J4",
                                                                  "J5", "J6")})
    doc = yaml.safe_load(description_to_yaml(odd))
    assert doc["name"] == "a: {b}, #c" and doc["joints"][0]["name"] == "J,1"
    assert [r["d"] for r in doc["joints"]] == [290, 0, 0, 302, 0, 72]


def test_newline_in_the_robot_name_is_refused(tmp_path):
    """Was: a name with a line break wrote unparseable YAML and injected rows into the CSV
    header (through the '# planecal simulate: robot ...' comment)."""
    y = tmp_path / "irb.yaml"
    y.write_text(IRB.format(name='"bad\\nq1,q2,q3,q4,q5,q6"', j1="J1"))
    err = refused_writes_nothing(["plan", "--robot", y, *PLANES, "--count", "30",
                                  "--candidates", "60", "--out", tmp_path / "p.csv"],
                                 tmp_path, [y], "line break")
    assert "name" in err
    m = tmp_path / "model.yaml"
    m.write_text(load_model("puma560").name.join(["name: ", "\n"]).replace(
        "PUMA 560", '"PUMA\\u2028560"') + "\n".join(
        ln for ln in dump_model(load_model("puma560")).splitlines()[1:]) + "\n")
    refused_writes_nothing(["observability", "--robot", m, "--data", m], tmp_path, [m],
                           "control character")


def test_comment_lines_cannot_inject_rows(tmp_path):
    """The CSV, YAML and XML writers keep a hostile text on its comment line."""
    t = Touches(theta=np.zeros((2, 6)), plane=("a", "b"), pose=("p1", "p2"))
    text = touches_to_csv(t, comments=("robot x\nq1,q2,q3,q4,q5,q6\n1,2,3,4,5,6",))
    p = tmp_path / "t.csv"
    p.write_text(text)
    back = read_touches(p, 6)
    assert back.count == 2 and back.pose == ("p1", "p2")
    assert one_line("a\nb\u2028c") == "a\\nb\\u2028c"
    assert "--" not in xml_comment("x -- y --- z-") and not xml_comment("z-").endswith("-")
    assert yaml.safe_load(f"k: {yaml_quoted('a, b: {c}')}") == {"k": "a, b: {c}"}
    bad = tmp_path / "bad.csv"  # a control character in a label: refused with its line
    bad.write_text("pose,plane,q1,q2\n1,a,0,0\n2,a\x0bb,0,0\n")
    with pytest.raises(InputError, match=r"bad.csv:3: column 2 \(plane\)"):
        read_touches(bad)
    with pytest.raises(InputError, match="cannot be written to a touch CSV"):
        touches_to_csv(Touches(theta=np.zeros((1, 6)), pose=("a,b",)))
    with pytest.raises(InputError, match="cannot be written to a touch CSV"):
        touches_to_csv(Touches(theta=np.zeros((1, 6)), plane=("#x",)))


def test_a_model_name_round_trips(tmp_path):
    """The model YAML quotes its name (was: json.dumps, which PyYAML misreads for
    characters beyond the BMP)."""
    puma = load_model("puma560")
    from dataclasses import replace

    odd = replace(puma, name='PUMA "560": {cell #2} \U0001f916')
    p = tmp_path / "m.yaml"
    p.write_text(dump_model(odd))
    assert load_model(str(p)).name == odd.name


def test_urscript_for_a_seven_joint_robot_writes_nothing(tmp_path):
    """Was: plan --program urscript on the 7-joint Motoman wrote plan.csv, then refused."""
    err = refused_writes_nothing(
        ["plan", "--robot", "motoman_right", "--plane", "table: z = -300", "--count", "30",
         "--candidates", "60", "--out", tmp_path / "p.csv", "--program", "urscript",
         "--program-out", tmp_path / "t.script"], tmp_path, pattern="7 joints")
    assert "--program json" in err


@pytest.mark.parametrize("spelling", ["./p.csv", "sub/../p.csv", "link.csv", "hard.csv"])
def test_program_out_is_the_plan_by_another_spelling(tmp_path, spelling):
    """Was: --program-out naming the --out file through another path replaced the plan with
    the programme, exit 0."""
    out = tmp_path / "p.csv"
    (tmp_path / "sub").mkdir()
    if spelling == "link.csv":
        (tmp_path / "link.csv").symlink_to(out)
    if spelling == "hard.csv":
        out.write_text("# an old plan\n")
        os.link(out, tmp_path / "hard.csv")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        refused_writes_nothing(["plan", "--robot", "puma560", "--count", "30", "--fix", "a2",
                                "--candidates", "60", "--out", str(out), "--program",
                                "json", "--program-out", spelling], tmp_path,
                               pattern="both name")
    finally:
        os.chdir(cwd)


def test_bad_ur_hash_is_refused_before_the_fit(data, tmp_path, monkeypatch):
    """Was: refused only after the fit, once RESULT.json had been written."""
    import planecal.cli.calibrate as cli_calibrate

    def no_fit(*a, **k):
        raise AssertionError("the fit ran before the --ur-hash check")

    monkeypatch.setattr(cli_calibrate, "calibrate", no_fit)
    csv = data / "ur5.csv"
    for bad in ("bad hash", "calib_1;rm -rf", "", "calib\n1"):
        refused_writes_nothing(["calibrate", "--robot", "ur5", "--data", csv, "--out",
                                tmp_path / "R.json", "--export", tmp_path / "ur.yaml",
                                "--ur-hash", bad], tmp_path, [csv], "--ur-hash")


def test_ur_export_only_for_a_ur_arm(data, tmp_path, monkeypatch):
    """Was: --export-format ur wrote a UR kinematics file for a FANUC (any 6-joint arm)."""
    import planecal.cli.calibrate as cli_calibrate

    monkeypatch.setattr(cli_calibrate, "calibrate", lambda *a, **k: 1 / 0)
    y = tmp_path / "irb.yaml"
    y.write_text(IRB.format(name="IRB 120", j1="J1"))
    csv = tmp_path / "t.csv"
    assert main(["simulate", "--robot", str(y), *PLANES, "--random", "12", "--quiet",
                 "--out", str(csv)]) == 0
    err = refused_writes_nothing(["calibrate", "--robot", y, "--data", csv, "--out",
                                  tmp_path / "R.json", "--export", tmp_path / "ur.yaml",
                                  "--ur-hash", "calib_1"], tmp_path, [y, csv],
                                 "Universal Robots arms only")
    assert "'IRB 120' is not one" in err and "--export-format dh" in err


def test_names_in_urdf_and_urscript(tmp_path):
    """A robot name with markup gives a well-formed URDF; a URScript carries no name that
    could leave its string or comment."""
    import xml.etree.ElementTree as ET

    from planecal.robot.urdf import description_to_urdf

    name = 'UR5 <x> & "y" -- z-'
    desc = load_description("ur5")
    from dataclasses import replace

    root = ET.fromstring(description_to_urdf(replace(desc, name=name), comment="a -- b-"))
    assert root.get("name") == name
    from planecal.output.program import urscript

    q = np.zeros((1, 6))
    text = urscript(('p"\n1',), q, q, q, np.zeros((1, 3)), np.array([[0, 0, 1.0]]),
                    robot='UR5\nmovej([9,9,9,9,9,9])')
    assert "movej([9" not in text and '"p__1"' in text
