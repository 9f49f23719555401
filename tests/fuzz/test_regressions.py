"""Every failure of issue 17 as a regression example.

Each case states the CPU time and the memory it may add (``run_cli`` fails the
test beyond them) and the message it must give. Before the fixes these were tracebacks,
hangs (> 30 s) or runs of 1-5 GB.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from harness import puma_touch_csv, run_cli, warm

from planecal.robot.builtin import builtin_text

QUICK = {"max_seconds": 5.0, "max_mb": 50.0}
"""A refusal: under 5 s of CPU time and 50 MB of added memory."""


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from planecal.robot.load import load_description
    from planecal.robot.urdf import description_to_urdf

    warm()
    d = tmp_path_factory.mktemp("regress")
    (d / "t.csv").write_text(puma_touch_csv(3))
    (d / "robot.urdf").write_text(description_to_urdf(load_description("ur5")))
    (d / "urdf.yaml").write_text("name: u\nframe: base\nurdf: robot.urdf\nbase_link: "
                                 "base_link\ntip_link: link_6\ntool: [15, 0, 100]\n")
    return d


def refused(argv, inputs=(), pattern: str = "", **limits):
    o = run_cli(argv, inputs, **(limits or QUICK))
    assert o.code == 2, (o.code, o.err)
    assert pattern.lower() in o.err.lower(), o.err
    return o.err


def _urdf_case(data: Path, tmp_path: Path, old: str, new: str) -> Path:
    text = (data / "robot.urdf").read_text()
    assert old in text
    (tmp_path / "robot.urdf").write_text(text.replace(old, new, 1))
    (tmp_path / "urdf.yaml").write_text((data / "urdf.yaml").read_text())
    return tmp_path / "urdf.yaml"


# --------------------------------------------------------------------------- tracebacks
def test_urdf_nan_axis_is_refused_with_line(data, tmp_path):
    """Was: LinAlgError (SVD did not converge) from calibrate, LinAlgError in planes.py."""
    y = _urdf_case(data, tmp_path, '<axis xyz="0 0 1"/>', '<axis xyz="nan 0 0"/>')
    err = refused(["calibrate", "--robot", y, "--data", data / "t.csv"], [y, data / "t.csv"],
                  "robot.urdf:")
    assert '<axis> xyz="nan 0 0": expected 3 finite numbers' in err


@pytest.mark.parametrize("cell,what", [("nan", "not a finite number"),
                                       ("1e999", "not a finite number"),
                                       ("1e300", "out of range")])
def test_touch_cell_nan_overflow(data, tmp_path, cell, what):
    """Was: LinAlgError once NaN or overflow reached the solver."""
    lines = (data / "t.csv").read_text().splitlines()
    cells = lines[3].split(",")
    cells[1] = cell
    lines[3] = ",".join(cells)
    p = tmp_path / "t.csv"
    p.write_text("\n".join(lines) + "\n")
    err = refused(["calibrate", "--robot", "puma560", "--data", p, "--fix", "a2"], [p],
                  "t.csv:4: column 2 (q2)")
    assert what in err


@pytest.mark.parametrize("opt,value,pattern", [
    ("--random", "100000000", "PLANECAL_MAX_TOUCHES"),
    ("--points", "100000000", "PLANECAL_MAX_TOUCHES"),
    ("--grid", "1000000x1", "PLANECAL_MAX_TOUCHES"),
    ("--seed", "-1", "[0, 9223372036854775807]"),
    ("--seed", "99999999999999999999999", "[0, 9223372036854775807]"),
    ("--points", "-3", "[1, 200000]"),
    ("--joint-noise-mrad", "-1", ">= 0"),
    ("--joint-noise-mrad", "1e300", "[0, 100]"),
    ("--plane-noise-mm", "inf", "finite"),
])
def test_simulate_option_ranges(tmp_path, opt, value, pattern):
    """Was: ArrayMemoryError (1e8 touches), ValueError from numpy (seed, counts), a hang of
    3.5 GB (--grid 1000000x1); now refused up front in < 5 s and < 50 MB."""
    refused(["simulate", "--robot", "puma560", opt, value, "--out", tmp_path / "o.csv"],
            pattern=pattern)
    assert not (tmp_path / "o.csv").exists()


def test_simulate_time_estimate_is_refused(tmp_path, monkeypatch):
    """90,000 touches at the measured ~1 ms a touch (simulate.SECONDS_PER_PLANE_TOUCH) are
    within the default 300 s; above a lowered time limit they are refused up front."""
    from planecal.data.simulate import SECONDS_PER_PLANE_TOUCH

    assert 90_000 * SECONDS_PER_PLANE_TOUCH < 300
    monkeypatch.setenv("PLANECAL_MAX_SECONDS", "10")
    refused(["simulate", "--robot", "puma560", "--grid", "300x300", "--out",
             tmp_path / "o.csv"], pattern="PLANECAL_MAX_SECONDS")
    assert not (tmp_path / "o.csv").exists()


def test_simulate_points_zero_with_grid_is_refused(tmp_path):
    """Was: a hang past 30 s (simulate --random 5 --points 0 --grid ...)."""
    refused(["simulate", "--robot", "puma560", "--random", "5", "--points", "0", "--grid",
             "0x0", "--out", tmp_path / "o.csv"], pattern="--points 0")


def test_simulate_two_row_model(tmp_path):
    """Was: IndexError in simulate.py."""
    m = tmp_path / "two.yaml"
    m.write_text("name: two\nlinks:\n  - {d: 100, alpha: 90}\n  - {d: 0, a: 300}\n")
    refused(["simulate", "--robot", m, "--errors", "none", "--out", tmp_path / "o.csv"], [m],
            "6-joint PUMA-structure arm only")


# --------------------------------------------------------------------------- warnings
def test_indices_of_near_singular_set_do_not_overflow():
    """Was: RuntimeWarning: overflow encountered in power (a_opt, o5)."""
    from planecal.identification.observability import indices_from_singular_values

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ind = indices_from_singular_values(np.array([1.0, 1e-3, 1e-200]), 10)
    assert ind.O5 == pytest.approx(1e-200, rel=1e-9)
    assert ind.A_optimality == pytest.approx(1e-400 if 1e-400 > 0 else 0.0, abs=1e-300)
    ref = indices_from_singular_values(np.array([2.0, 1.0, 0.5]), 10)
    assert ref.O5 == pytest.approx(1 / (0.5 + 1 + 2))
    assert ref.A_optimality == pytest.approx(1 / (0.25 + 1 + 4))


def test_malformed_urdf_xml_no_yourdfpy_log(data, tmp_path):
    """Was: yourdfpy's "Using different parsing approach." and lxml lines on stderr."""
    y = _urdf_case(data, tmp_path, "</robot>", "</robot><junk")
    err = refused(["observability", "--robot", y, "--data", data / "t.csv"],
                  [y, data / "t.csv"], "robot.urdf:")
    assert "not valid XML" in err


def test_duplicate_pose_is_refused_before_any_index(data, tmp_path):
    """Was: the duplicate check came after the (overflowing) observability indices: more
    than one line. Now the one line names the repeated line."""
    lines = (data / "t.csv").read_text().splitlines()
    lines.insert(4, lines[3])
    p = tmp_path / "t.csv"
    p.write_text("\n".join(lines) + "\n")
    refused(["observability", "--robot", "puma560", "--data", p], [p],
            "t.csv:5: the joint readings repeat line 4 exactly")


def test_report_of_nan_residuals_has_no_warning(data, tmp_path):
    """Was: matplotlib's "invalid value encountered in scalar divide"."""
    import json

    o = run_cli(["calibrate", "--robot", "puma560", "--data", data / "t.csv", "--fix", "a2",
                 "--out", tmp_path / "R.json"], [data / "t.csv"])
    assert o.code == 0
    doc = json.loads((tmp_path / "R.json").read_text())
    doc["residuals_after_mm"] = [None] * len(doc["residuals_after_mm"])
    doc["singular_values"] = [0.0] * len(doc.get("singular_values") or [0.0])
    (tmp_path / "R.json").write_text(json.dumps(doc))
    o = run_cli(["report", tmp_path / "R.json", "--out", tmp_path / "rep"],
                [tmp_path / "R.json"], max_seconds=30, max_mb=800, trace=False)
    assert o.code in (0, 2)


# --------------------------------------------------------------------------- URDF messages
@pytest.mark.parametrize("old,new,pattern", [
    ('<link name="link_2"/>', "<link/>", "<link> without a name"),
    ('<joint name="joint_2" type="revolute">', '<joint type="revolute">',
     "<joint> without a name"),
    ('<origin xyz="', '<origin xyz="1 2" a="', '<origin> xyz="1 2'),
    ('<origin xyz="', '<origin xyz="1e300 0 0" a="', "out of range (|value| <= 10000"),
    ('<child link="link_2"/>', '<child link="nowhere"/>',
     "child link 'nowhere' is not a <link>"),
    ('<child link="link_2"/>', '<child link="link_1"/>', "already the child of joint"),
    ('<parent link="link_2"/>', '<parent link="link_4"/>', "cycle"),
    ('type="revolute"', 'type="bogus"', "type 'bogus' is not one of"),
    ('<robot name="',
     '<!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n<robot a="&x;" name="',
     "never expands or resolves XML entities"),
    ('<robot name="', '<!DOCTYPE r [<!ENTITY a "aaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;">'
     '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;">]>\n<robot a="&c;" name="',
     "DOCTYPE or entity declaration"),
])
def test_urdf_structure_messages(data, tmp_path, old, new, pattern):
    """Was: "cannot parse the URDF: 'NoneType' object has no attribute 'get'", "... 'name'",
    "could not broadcast input array from shape (2,) into shape (3,)", an endless loop
    in _chain_joints (3.2 GB) for a cycle. Now FILE:LINE, the element, what is wrong."""
    y = _urdf_case(data, tmp_path, old, new)
    err = refused(["observability", "--robot", y, "--data", data / "t.csv"],
                  [y, data / "t.csv"], pattern)
    assert "robot.urdf:" in err and "root:" not in err  # never /etc/passwd content


# --------------------------------------------------------------------------- hand-made
def test_recursive_yaml_alias(data, tmp_path):
    """Was: RecursionError in io.py walk; then "each row is a mapping". Now refused when
    parsed (issue 26), in every YAML planecal reads."""
    m = tmp_path / "m.yaml"
    m.write_text("name: r\nlinks: &a [{d: 1}, *a]\n")
    refused(["observability", "--robot", m, "--data", data / "t.csv"], [m],
            "m.yaml:2: a YAML alias refers to a value that contains it")


def test_billion_laughs_model(data, tmp_path):
    """Was: the line-map walk expanded every alias (4.8 GB). Now < 5 s, < 50 MB."""
    lines = ["a0: &a0 [{d: 1}, {d: 2}, {d: 3}, {d: 4}, {d: 5}, {d: 6}, {d: 7}, {d: 8}]"]
    for k in range(1, 10):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    text = "name: laughs\nlinks: &L\n  - {d: 1}\n  - *a9\n"
    m = tmp_path / "m.yaml"
    m.write_text("\n".join(lines).replace("a0: ", "x0: ") + "\n" + text)
    assert m.stat().st_size < 1500
    refused(["observability", "--robot", m, "--data", data / "t.csv"], [m], "m.yaml:")


def test_description_mixed_key_types_and_huge_int(data, tmp_path):
    """Was: TypeError (sorting mixed keys) and OverflowError in describe.py _num."""
    base = builtin_text("ur5")
    d = tmp_path / "d.yaml"
    d.write_text(base + "1: x\n")
    refused(["observability", "--robot", d, "--data", data / "t.csv"], [d], "unknown key")
    d.write_text(base.replace("d: 89.159", "d: 1" + "0" * 400, 1))
    refused(["observability", "--robot", d, "--data", data / "t.csv"], [d], "too large")
    d.write_text(builtin_text("motoman_right").replace("d: -263.0", "d: 1.0e+300", 1)
                 if "d: -263.0" in builtin_text("motoman_right") else base.replace(
                     "d: 89.159", "d: 1.0e+300", 1))
    refused(["observability", "--robot", d, "--data", data / "t.csv"], [d], "out of range")


def test_100k_row_model_is_refused_fast(data, tmp_path):
    """Was: > 400 s (quadratic membership in model.defined_names); then 29 s of wall time
    at load 6-10 failed a 20 s wall bound (issue 26). Now one libyaml parse of the 1.1 MB
    file with its alias check and line map (load_robot parsed it twice): 5.9 s of CPU time
    measured at load 22, bounded in CPU time; untraced: tracemalloc would triple it."""
    m = tmp_path / "m.yaml"
    m.write_text("name: long\nlinks:\n" + "  - {d: 1}\n" * 100_000)
    refused(["observability", "--robot", m, "--data", data / "t.csv"], [m],
            "PLANECAL_MAX_JOINTS", max_seconds=20.0, max_mb=600.0, trace=False)


def test_dev_zero_and_fifo_as_data(tmp_path):
    """Was: --data /dev/zero read until MemoryError; a FIFO blocked forever."""
    refused(["observability", "--robot", "puma560", "--data", "/dev/zero"],
            pattern="not a regular file")
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    refused(["observability", "--robot", "puma560", "--data", fifo],
            pattern="not a regular file")


def test_input_size_limit(tmp_path, monkeypatch):
    p = tmp_path / "big.csv"
    p.write_bytes(b"q1,q2,q3,q4,q5,q6\n" + b"#" * (2 * 2**20) + b"\n")
    monkeypatch.setenv("PLANECAL_MAX_INPUT_MB", "1")
    refused(["observability", "--robot", "puma560", "--data", p], [p], "PLANECAL_MAX_INPUT_MB")


def test_touch_count_limit(data, tmp_path, monkeypatch):
    """Was: 4e6 touches: ArrayMemoryError in kinematics.tip_jacobian (~5 KB per touch)."""
    from planecal.core.limits import BYTES_PER_TOUCH, check_touch_count
    from planecal.errors import InputError

    assert BYTES_PER_TOUCH >= 5000
    with pytest.raises(InputError, match="PLANECAL_MAX_TOUCHES"):
        check_touch_count(4_000_000, "4e6 touches")
    monkeypatch.setenv("PLANECAL_MAX_TOUCHES", "10")
    refused(["calibrate", "--robot", "puma560", "--data", data / "t.csv", "--fix", "a2"],
            [data / "t.csv"], "set PLANECAL_MAX_TOUCHES to a larger value")


@pytest.mark.parametrize("fix", ["a2=inf", "a2=nan", "a2=1e300"])
def test_fix_non_finite(data, fix):
    """Was: LinAlgError."""
    refused(["calibrate", "--robot", "puma560", "--data", data / "t.csv", "--fix", fix],
            [data / "t.csv"], "must be a finite number")


def test_demo_out_onto_existing_file(tmp_path):
    """Was: FileExistsError."""
    f = tmp_path / "file"
    f.write_text("keep")
    refused(["demo", "--out", f], [f], "exists and is not a directory")
    assert f.read_text() == "keep"


def test_disk_full_is_one_line_and_old_file_survives(tmp_path, monkeypatch):
    """Was: an OSError traceback from io.py (the old file survived)."""
    import errno

    out = tmp_path / "o.csv"
    out.write_text("old\n")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    refused(["simulate", "--robot", "puma560", "--grid", "2x2", "--random", "0", "--out",
             out], pattern="No space left on device")
    assert out.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["o.csv"]  # no temp file left


def test_read_only_output_file_is_refused(tmp_path):
    """Was: a 0444 output file was silently replaced."""
    out = tmp_path / "o.csv"
    out.write_text("old\n")
    out.chmod(0o444)
    try:  # refused for root too (the mode bits say read-only)
        refused(["simulate", "--robot", "puma560", "--grid", "2x2", "--random", "0",
                 "--out", out], pattern="read-only")
        assert out.read_text() == "old\n"
    finally:
        out.chmod(0o644)


def test_read_only_folder_is_one_line(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        if os.access(d, os.W_OK):
            pytest.skip("running as a user who can write 0555 folders")
        refused(["simulate", "--robot", "puma560", "--grid", "2x2", "--random", "0",
                 "--out", d / "o.csv"], pattern="cannot write")
    finally:
        d.chmod(0o755)


def test_measured_points_1e300(tmp_path):
    """Was: x,y,z = 1e300 gave exit 0 "converged", parameters ~1e270, std NaN."""
    o = run_cli(["simulate", "--robot", "puma560", "--measure", "points", "--points", "30",
                 "--out", tmp_path / "p.csv"])
    assert o.code == 0
    lines = (tmp_path / "p.csv").read_text().splitlines()
    header = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    cells = lines[header + 2].split(",")
    cells[-3:] = ["1e300"] * 3
    lines[header + 2] = ",".join(cells)
    (tmp_path / "p.csv").write_text("\n".join(lines) + "\n")
    err = refused(["calibrate", "--robot", "puma560", "--data", tmp_path / "p.csv"],
                  [tmp_path / "p.csv"], f"p.csv:{header + 3}: column")
    assert "out of range" in err and "1e+07 mm" in err


def test_calibrate_plane_noise_inf(data):
    refused(["calibrate", "--robot", "puma560", "--data", data / "t.csv", "--fix", "a2",
             "--plane-noise-mm", "inf"], [data / "t.csv"], "must be a finite number")


def test_report_never_mixes_old_html_with_new_pngs(data, tmp_path, monkeypatch):
    """Was: a report folder could mix new PNGs with an old report.html. Now (issue 26) a
    run that dies while writing leaves the folder as it was (all outputs or none: the
    harness checks that exit 130 wrote nothing); and write_report outside an output set
    removes the old report.html before the new PNGs, so it never sits beside them."""
    import planecal.output.htmlreport as hr
    from planecal.data.io import output_set

    o = run_cli(["calibrate", "--robot", "puma560", "--data", data / "t.csv", "--fix", "a2",
                 "--out", tmp_path / "R.json"], [data / "t.csv"])
    assert o.code == 0
    rep = tmp_path / "rep"
    rep.mkdir()
    (rep / "report.html").write_text("old report")
    real = hr.write_text

    def dies(path, text):
        raise KeyboardInterrupt

    monkeypatch.setattr(hr, "write_text", dies)
    o = run_cli(["report", tmp_path / "R.json", "--out", rep], [tmp_path / "R.json"],
                max_seconds=30, max_mb=800, trace=False, extra_codes=(130,))
    assert o.code == 130
    assert sorted(p.name for p in rep.iterdir()) == ["report.html"]
    assert (rep / "report.html").read_text() == "old report"
    import json

    doc = json.loads((tmp_path / "R.json").read_text())
    with pytest.raises(KeyboardInterrupt):  # the library without an output set
        hr.write_report(doc, rep)
    assert not (rep / "report.html").exists()
    assert any(p.suffix == ".png" for p in rep.iterdir())
    monkeypatch.setattr(hr, "write_text", real)
    with output_set():  # in a set: the old html is removed at the end, then the new written
        (rep / "report.html").write_text("old report")
        hr.write_report(doc, rep)
        assert (rep / "report.html").read_text() == "old report"
    assert "<html" in (rep / "report.html").read_text()


def test_python_warnings_become_planecal_warnings():
    """numpy/matplotlib/yourdfpy warnings of a finished run: one planecal line per kind,
    no Python warning class or numpy wording."""
    from planecal.cli import user_warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            np.power(np.array([1e300]), 10)
        np.array([0.0]) / np.array([0.0])
        warnings.warn("Using different parsing approach.", UserWarning, stacklevel=1)
        warnings.warn("old", DeprecationWarning, stacklevel=1)
    lines = user_warnings(caught)
    assert lines == [
        "planecal: warning: a numeric step met a number too large (overflow); the numbers "
        "of this run may be unreliable: check the inputs for extreme or repeated values "
        "(3 times)",
        "planecal: warning: a numeric step met an undefined value (NaN); the numbers of this "
        "run may be unreliable: check the inputs for extreme or repeated values",
        "planecal: warning: user: Using different parsing approach.",
    ]


def test_found_by_make_fuzz(data, tmp_path):
    """Found by ``make fuzz`` (400 examples per format): ``montecarlo --plane-noise-mm
    1e-320`` reached LAPACK (LinAlgError), and a RESULT.json with a 400-digit chi2 gave an
    OverflowError in the report."""
    import json

    refused(["montecarlo", "--trials", "2", "--jobs", "1", "--methods", "nls",
             "--plane-noise-mm", "1e-320"], pattern="[1e-06, 100]")
    refused(["observability", "--robot", "puma560", "--data", data / "t.csv",
             "--plane-noise-mm", "1e-320"], [data / "t.csv"], "[1e-06, 100]")
    o = run_cli(["calibrate", "--robot", "puma560", "--data", data / "t.csv", "--fix", "a2",
                 "--out", tmp_path / "R.json"], [data / "t.csv"])
    assert o.code == 0
    text = (tmp_path / "R.json").read_text()
    doc = json.loads(text)
    assert "chi2" in doc
    (tmp_path / "R.json").write_text(text.replace('"chi2": ', '"chi2": 1' + "0" * 400
                                                   + ', "chi2_was": ', 1))
    refused(["report", tmp_path / "R.json", "--out", tmp_path / "rep"], [tmp_path / "R.json"],
            "is too large; numbers must be within +-1e308")


def test_plan_with_one_candidate(tmp_path):
    """Found by ``make fuzz``: ``plan --count 1 --candidates 1`` gave an IndexError in the
    observability indices of a one-row Jacobian. Now refused before any computing."""
    from planecal.identification.observability import indices_from_singular_values

    refused(["plan", "--robot", "puma560", "--count", "1", "--candidates", "1", "--out",
             tmp_path / "p.csv"], pattern="has 1 touches; at least 3 are needed")
    assert indices_from_singular_values(np.zeros(0), 1).O4 == 0.0
