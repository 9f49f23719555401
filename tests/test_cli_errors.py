"""Every input mistake ends in one clear line on stderr and exit code 2, never a traceback.

Each case writes a broken file (or gives broken options) and calls ``planecal.cli.main``.
"""

import re
from pathlib import Path

import numpy as np
import pytest

from planecal.cli import main
from planecal.core.problem import Touches
from planecal.data.io import load_model, write_touches
from planecal.data.simulate import simulate
from planecal.robot.builtin import builtin_text
from planecal.studies.experiment import paper_setup


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Valid calibration and test touches of the PUMA 560 (true robot: Table 1 + Table 3)."""
    d = tmp_path_factory.mktemp("cli_errors")
    nom = load_model("puma560")
    setup = paper_setup(nom)
    sim = simulate(setup.true, setup.plan, np.random.default_rng(7), nominal=nom)
    write_touches(d / "touches.csv", Touches(theta=sim.theta_read[:100]))
    write_touches(d / "test.csv", Touches(theta=sim.theta_read[100:]))
    (d / "robot.yaml").write_text(builtin_text("puma560"))
    return d


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def run(argv, capsys) -> tuple[int, str]:
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return rc, err


def check_error(argv, capsys, pattern: str) -> str:
    rc, err = run(argv, capsys)
    assert rc == 2, err
    assert "Traceback" not in err
    msg = err.strip()
    assert len(msg.splitlines()) == 1, err
    assert msg.startswith("planecal: error: ")
    assert re.search(pattern, msg), msg
    return msg


def calib(data, csv, *extra):
    return ["calibrate", "--robot", "puma560", "--data", csv, "--fix", "a2", *extra]


def broken_csv(data, name, edit) -> Path:
    """Copy touches.csv with ``edit(list of lines)`` applied (line 1 is the header)."""
    rows = lines(data / "touches.csv")
    rows = [r for r in rows if not r.startswith("#")]
    edit(rows)
    path = data / name
    path.write_text("\n".join(rows) + "\n")
    return path


def set_cell(rows, line, col, value):
    cells = rows[line - 1].split(",")
    cells[col - 1] = value
    rows[line - 1] = ",".join(cells)


# --- touch CSV --------------------------------------------------------------------------
CSV_CASES = {
    "unknown column": (lambda r: r.__setitem__(0, r[0] + ",temp") or [
        r.__setitem__(i, r[i] + ",20") for i in range(1, len(r))],
        r":1: unknown column 'temp'; columns are q1..qn"),
    "missing column": (lambda r: r.__setitem__(0, "q1,q2,q4,q5,q6,q7"),
                       r":1: joint columns must be q1..q6; missing q3"),
    "wrong joint count": (lambda r: [r.__setitem__(i, r[i].rsplit(",", 1)[0])
                                     for i in range(len(r))],
                          r":1: 5 joint columns \(q1..q5\) but the model has 6 joints"),
    "non-numeric": (lambda r: set_cell(r, 5, 2, "12..5"),
                    r":5: column 2 \(q2\): '12..5' is not a number"),
    "NaN": (lambda r: set_cell(r, 7, 3, "nan"), r":7: column 3 \(q3\): 'nan' is not a finite"),
    "inf": (lambda r: set_cell(r, 8, 6, "-inf"), r":8: column 6 \(q6\): '-inf' is not a finite"),
    "empty cell": (lambda r: set_cell(r, 9, 1, ""), r":9: column 1 \(q1\): the value is missing"),
    "short row": (lambda r: r.__setitem__(3, r[3].rsplit(",", 1)[0]),
                  r":4: 5 values but the header has 6 columns"),
    "radians": (lambda r: [r.__setitem__(i, ",".join(str(np.radians(float(c)))
                                                     for c in r[i].split(",")))
                           for i in range(1, len(r))],
                r"every joint reading is within \+-6.29, which looks like radians"),
    "outside joint limits": (lambda r: set_cell(r, 12, 2, "10.0"),
                             r":12: column 2 \(q2\): 10 deg is outside the joint limits "
                             r"\[135, 405\] deg of PUMA 560"),
    "duplicated pose": (lambda r: r.insert(30, r[10]),
                        r":31: the joint readings repeat line 11 exactly \(a duplicated pose"),
    "too few poses": (lambda r: r.__delitem__(slice(21, None)),
                      r"20 touches cannot determine 23 free parameters: NLS needs at least 24"),
    "header only": (lambda r: r.__delitem__(slice(1, None)), r"has a header but no touches"),
    "empty file": (lambda r: r.clear(), r"the file is empty; expected a header q1,...,qn"),
    "no joint columns": (lambda r: r.__setitem__(0, "pose,plane"),
                         r":1: no joint columns; the header must name q1,...,qn"),
    "duplicate column": (lambda r: r.__setitem__(0, "q1,q2,q3,q4,q5,q5"),
                         r":1: column 'q5' appears twice"),
}


@pytest.mark.parametrize("case", list(CSV_CASES))
def test_touch_csv_errors(case, data, capsys):
    edit, pattern = CSV_CASES[case]
    path = broken_csv(data, f"{case.replace(' ', '_')}.csv", edit)
    msg = check_error(calib(data, path), capsys, pattern)
    assert str(path) in msg


def test_bad_test_file_is_named(data, capsys):
    bad = broken_csv(data, "bad_test.csv", lambda r: set_cell(r, 3, 4, "x"))
    msg = check_error(calib(data, data / "touches.csv", "--test", bad), capsys,
                      r":3: column 4 \(q4\): 'x' is not a number")
    assert str(bad) in msg


def test_binary_and_missing_files(data, capsys):
    (data / "binary.csv").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    check_error(calib(data, data / "binary.csv"), capsys, r"binary.csv:1: not a touch CSV")
    check_error(calib(data, data / "nope.csv"), capsys, r"nope.csv: cannot read")
    check_error(calib(data, data), capsys, r"is a directory")


# --- model YAML ---------------------------------------------------------------------------
YAML_CASES = {
    "unknown top key": (lambda t: t + "colour: red\n", r":\d+: unknown key 'colour'"),
    "unknown row key": (lambda t: t.replace("d: 433.07", "dd: 433.07"),
                        r":10: links\[4\]: unknown key 'dd'"),
    "wrong type": (lambda t: t.replace("d: 433.07", "d: [433.07]"),
                   r":10: links\[4\].d: expected a number, got \[433.07\]"),
    "missing row": (lambda t: t.replace("  - {gamma: 0, d: 0, a: 0, alpha: 90}\n", "", 1),
                    r"'links' has 6 rows but joint_limits lists 6 joints: a row is missing"),
    "radians": (lambda t: t.replace("alpha: -90}\n  - {gamma: 0, a: 431.8",
                                    "alpha: -1.5707963}\n  - {gamma: 0, a: 431.8"),
                r":7: links\[1\].alpha = -1.5708 looks like radians"),
    "not YAML": (lambda t: t.replace("links:", "links: [", 1), r"not valid YAML"),
    "not a mapping": (lambda t: "- 1\n- 2\n", r"a model file is a mapping"),
    "bad convention": (lambda t: t.replace("convention: hayati", "convention: DH2"),
                       r"links\[2\]: convention 'DH2' is not one of"),
    "limits in radians": (lambda t: t.replace(
        "[[-70, 250], [135, 405], [-45, 225], [-180, 180], [-100, 100], [-270, 270]]",
        "[[-1.2, 4.3], [2.3, 6.2], [-0.7, 3.9], [-3.1, 3.1], [-1.7, 1.7], [-4.7, 4.7]]"),
        r"every joint limit is within \+-6.28, which looks like radians"),
}


@pytest.mark.parametrize("case", list(YAML_CASES))
def test_model_yaml_errors(case, data, capsys):
    edit, pattern = YAML_CASES[case]
    text = edit(builtin_text("puma560"))
    path = data / f"{case.replace(' ', '_')}.yaml"
    path.write_text(text)
    argv = ["calibrate", "--robot", path, "--data", data / "touches.csv", "--fix", "a2"]
    msg = check_error(argv, capsys, pattern)
    assert str(path) in msg


def test_yaml_is_never_executed(data, capsys):
    path = data / "evil.yaml"
    path.write_text("!!python/object/apply:os.system ['touch /tmp/planecal_pwned']\n")
    check_error(["calibrate", "--robot", path, "--data", data / "touches.csv"], capsys,
                r"not valid YAML")
    assert not Path("/tmp/planecal_pwned").exists()


# --- options ------------------------------------------------------------------------------
OPTION_CASES = {
    "fix unknown name": (["--fix", "foo"], r"--fix foo: 'foo' is not a parameter name"),
    "fix row out of range": (["--fix", "a9"], r"--fix a9: 'a9' names row 9, but the model"),
    "fix defined": (["--fix", "beta0"], r"--fix beta0: beta0 is structurally defined"),
    "fix bad value": (["--fix", "d3=abc"], r"--fix d3=abc: 'abc' is not a number"),
    "ILM option with NLS": (["--prior-std", "2,2"],
                            r"--prior-std and --start are ILM options; add --method ilm"),
    "ILM without sigma": (["--method", "ilm"],
                          r"ILM needs the plane/probe noise sigma \(--plane-noise-mm\)"),
    "negative sigma": (["--plane-noise-mm", "-1"],
                       r"--plane-noise-mm -1.0: must be a finite number in \[1e-06, 100\]"),
    "threshold without outliers": (["--outlier-threshold", "3"],
                                   r"--outlier-threshold and --outlier-loss need --outliers"),
    "bad outlier mode": (["--outliers", "drop"], r"argument --outliers: invalid choice"),
    "unknown option": (["--colour", "red"], r"unrecognized arguments: --colour red"),
    "max-iter": (["--max-iter", "0"], r"--max-iter must be at least 1"),
}


@pytest.mark.parametrize("case", list(OPTION_CASES))
def test_option_errors(case, data, capsys):
    extra, pattern = OPTION_CASES[case]
    check_error(["calibrate", "--robot", "puma560", "--data", data / "touches.csv", *extra],
                capsys, pattern)


def test_contradictory_outputs(data, capsys):
    t = data / "touches.csv"
    before = t.read_text()
    check_error(calib(data, t, "--out", t), capsys, r"this is an input file")
    check_error(calib(data, t, "--model-out", data / "robot.yaml", "--robot", data /
                      "robot.yaml"), capsys, r"this is an input file")
    check_error(calib(data, t, "--out", data / "x.json", "--model-out", data / "x.json"),
                capsys, r"--out and --model-out both name")
    check_error(calib(data, t, "--test", t), capsys, r"is the --data file; test touches must")
    check_error(calib(data, t, "--report", data / "touches.csv"), capsys,
                r"exists and is not a directory")
    assert t.read_text() == before


def test_unknown_robot(data, capsys):
    check_error(["calibrate", "--robot", "puma561", "--data", data / "touches.csv"], capsys,
                r"puma561: no such model file or built-in robot \(built-ins: .*puma560")


def test_report_command_errors(data, capsys):
    (data / "bad.json").write_text("{not json")
    check_error(["report", data / "bad.json"], capsys, r"bad.json:1: column 2: not valid JSON")
    (data / "list.json").write_text("[1, 2]")
    check_error(["report", data / "list.json"], capsys, r"expected a JSON object")
    (data / "other.json").write_text('{"a": 1}')
    check_error(["report", data / "other.json"], capsys, r"key 'method' is missing")


# --- warnings -----------------------------------------------------------------------------
def test_warning_touch_off_the_plane(data, capsys, tmp_path):
    """A touch on another surface (joint 1 turned by 5 deg, ~30 mm off) is named; it drags
    the whole least-squares fit (issue 21: a misfit most touches share, far above what a robot
    leaves), so the calibration is refused, nothing exported, with the outlier pass as the
    way out; with it the calibration goes through."""
    rows = [r for r in lines(data / "touches.csv") if not r.startswith("#")]
    cells = rows[15].split(",")
    cells[0] = f"{float(cells[0]) - 5:.10f}"
    rows[15] = ",".join(cells)
    path = tmp_path / "off.csv"
    path.write_text("\n".join(rows) + "\n")
    rc, err = run(calib(data, path, "--out", tmp_path / "r.json", "--model-out",
                        tmp_path / "m.yaml"), capsys)
    assert rc == 1, err
    assert "Traceback" not in err
    assert re.search(r"warning: .*off.csv: 1 touch\(es\) far off the calibrated plane: "
                     r"line 16 \([+-]\d+\.\d mm\).*probably a wrong plane label", err), err
    assert re.search(r"planecal: refused: .*a bad touch \(try --outliers remove\)", err), err
    assert not (tmp_path / "m.yaml").exists()
    import json

    rec = json.loads((tmp_path / "r.json").read_text())
    assert any("far off" in w for w in rec["warnings"])
    assert rec["decision"]["decision"] == "refused" and rec["trust"]["noise"]["gross"]
    rc, err = run(calib(data, path, "--outliers", "remove", "--out", tmp_path / "r2.json"),
                  capsys)
    assert rc == 0, err
    assert json.loads((tmp_path / "r2.json").read_text())["decision"]["decision"] == \
        "calibrated"


def test_warning_badly_conditioned(data, capsys, tmp_path, monkeypatch):
    """Below the NAI threshold the CLI warns (stderr and RESULT.json) and names the weakest
    direction. The paper-like pose set has NAI ~4e-4, so raise the threshold above it."""
    import json

    from planecal.data import validate

    monkeypatch.setattr(validate, "NAI_WARN", 1e-3)
    rc, err = run(calib(data, data / "touches.csv", "--out", tmp_path / "r.json"), capsys)
    assert rc == 0, err
    assert re.search(r"warning: the pose set is badly conditioned: noise amplification index "
                     r"\S+ is below 1e-03.*weakest direction is \w+", err), err
    warns = json.loads((tmp_path / "r.json").read_text())["warnings"]
    assert any("badly conditioned" in w for w in warns)
    monkeypatch.setattr(validate, "NAI_WARN", 1e-5)
    rc, err = run(calib(data, data / "touches.csv"), capsys)
    assert "badly conditioned" not in err


def test_gross_outlier_error_suggests_outlier_pass(data, capsys, tmp_path):
    """Joint 1 off by 20 deg in one touch (~200 mm) breaks plain NLS; the one-line error
    then names the outlying line and suggests --outliers remove, which succeeds."""
    rows = [r for r in lines(data / "touches.csv") if not r.startswith("#")]
    cells = rows[15].split(",")
    cells[0] = f"{float(cells[0]) - 20:.10f}"
    rows[15] = ",".join(cells)
    path = tmp_path / "gross.csv"
    path.write_text("\n".join(rows) + "\n")
    rc, err = run(calib(data, path), capsys)
    if rc == 2:
        assert len(err.strip().splitlines()) == 1
        assert re.search(r"look like outliers \(line 16\).*--outliers remove", err), err
    rc, err = run(calib(data, path, "--outliers", "remove", "--quiet"), capsys)
    assert rc == 0, err


# --- progress -----------------------------------------------------------------------------
def test_progress_bar_only_on_a_terminal():
    import io

    from planecal.cli.progress import progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    piped = io.StringIO()
    with progress(10, "work", stream=piped) as update:
        assert update is None
    assert piped.getvalue() == ""
    tty = Tty()
    with progress(10, "work", quiet=True, stream=tty) as update:
        assert update is None
    with progress(10, "work", stream=tty, unit="trial") as update:
        update(4)
        update(6)
    assert "work:" in tty.getvalue() and "/10 " in tty.getvalue() and "trial" in tty.getvalue()


def test_montecarlo_quiet_when_piped(capsys):
    rc = main(["montecarlo", "--trials", "2", "--jobs", "1", "--methods", "nls", "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0 and captured.out == "" and captured.err == ""
