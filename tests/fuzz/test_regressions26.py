"""The cases of issue 26 (reliability, round three) that are this suite's, as regressions.

YAML aliases under accepted keys (a "billion laughs" ran for more than 30 s and 1 GB), the
``accuracy`` point sets (2 points: a traceback; 212 identical ones: "RMS 0.0000 mm"),
touches all at one pose with ``--auto-fix`` (a ZeroDivisionError), all outputs or none (a
full disk left a new RESULT.json and no model; ``demo`` into a read-only folder gave an
OSError traceback). Each runs through ``harness.run_cli``: one line on exit 2, CPU time and
memory bounded, nothing written on a refusal.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
from harness import puma_touch_csv, run_cli, warm
from strategies import laughs

from planecal.robot.builtin import builtin_text

QUICK = {"max_seconds": 5.0, "max_mb": 50.0}
"""A refusal: under 5 s of CPU time and 50 MB of added memory."""


@pytest.fixture(scope="module")
def data(tmp_path_factory):

    warm()
    d = tmp_path_factory.mktemp("r26")
    (d / "t.csv").write_text(puma_touch_csv(26))
    assert run_cli(["simulate", "--robot", "puma560", "--measure", "points", "--points", "30",
                    "--seed", "26", "--out", d / "points.csv"]).code == 0
    return d


def refused(argv, inputs=(), pattern: str = "", **limits) -> str:
    o = run_cli(argv, inputs, **(limits or QUICK))
    assert o.code == 2, (o.code, o.err)
    assert pattern.lower() in o.err.lower(), o.err
    return o.err


# --------------------------------------------------------------------------- YAML aliases
UR5 = builtin_text("ur5")
PLANES = "- {label: table, z: 150, region: [300, 200]}\n- {label: wall, x: 500}\n"
TARGETS = {  # name -> (file name, text with VALUE where the alias goes)
    "tool": ("d.yaml", UR5.replace("tool: [15, 0, 100]", "tool: VALUE")),
    "joints[k].d": ("d.yaml", UR5.replace("d: 94.65", "d: VALUE")),
    "joints[k].name": ("d.yaml", UR5.replace("{theta_offset: 0, d: 89.159",
                                             "{name: VALUE, theta_offset: 0, d: 89.159")),
    "joint_signs": ("d.yaml", UR5 + "joint_signs: VALUE\n"),
    "ball_radius": ("d.yaml", UR5 + "ball_radius: VALUE\n"),
    "base": ("d.yaml", UR5 + "base: VALUE\n"),
    "base.xyz": ("d.yaml", UR5 + "base: {xyz: VALUE}\n"),
    "convention": ("d.yaml", UR5.replace("convention: standard_dh", "convention: VALUE")),
    "joint_limits": ("d.yaml", UR5.replace("joint_limits: [[-360, 360]",
                                           "joint_limits: [VALUE")),
    "model links[k].d": ("m.yaml", builtin_text("puma560").replace("d: 0", "d: VALUE", 1)),
    "planes z": ("planes.yaml", PLANES.replace("z: 150", "z: VALUE")),
    "planes region": ("planes.yaml", PLANES.replace("region: [300, 200]", "region: VALUE")),
    "planes label": ("planes.yaml", PLANES.replace("label: wall", "label: VALUE")),
}


def _argv(name: str, p: Path, data: Path) -> list:
    if name == "planes.yaml":
        return ["simulate", "--robot", "ur5", "--planes", p, "--grid", "2x2", "--random", "1",
                "--out", p.parent / "s.csv"]
    return ["observability", "--robot", p, "--data", data / "t.csv", "--quiet"]


@pytest.mark.parametrize("target", sorted(TARGETS))
@pytest.mark.parametrize("depth", [9, 6])
def test_billion_laughs_under_an_accepted_key(data, tmp_path, target, depth):
    """Was: > 30 s and > 1 GB (short_repr walked the expanded value for the message). Now:
    9 levels (387 million values) are refused when parsed, above PLANECAL_MAX_YAML_VALUES;
    6 levels (531,441 values, under it) by the key's own check, whose message shows a
    bounded repr. Both in < 5 s of CPU and < 50 MB."""
    name, text = TARGETS[target]
    assert "VALUE" in text
    p = tmp_path / name
    p.write_text(text.replace("VALUE", laughs(depth)))
    assert p.stat().st_size < 2000
    err = refused(_argv(name, p, data), [p], f"{name}:")
    if depth == 9:
        assert "PLANECAL_MAX_YAML_VALUES" in err and "387420489 values" not in err
    assert len(err) < 600


def test_yaml_value_limit_can_be_raised(data, tmp_path, monkeypatch):
    p = tmp_path / "d.yaml"
    p.write_text(TARGETS["tool"][1].replace("VALUE", laughs(7)))  # 4.8 million values
    refused(_argv("d.yaml", p, data), [p], "above the limit of 1e+06 values")
    monkeypatch.setenv("PLANECAL_MAX_YAML_VALUES", "1e7")
    refused(_argv("d.yaml", p, data), [p], "tool: expected a list of 3 numbers, got [[[[",
            max_seconds=10.0, max_mb=400.0)


@pytest.mark.parametrize("name,text", [
    ("d.yaml", UR5.replace("tool: [15, 0, 100]", "tool: &t [15, 0, *t]")),
    ("planes.yaml", "- &p {label: table, z: 150, region: *p}\n"),
])
def test_recursive_alias_is_refused(data, tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    refused(_argv(name, p, data), [p], "a YAML alias refers to a value that contains it")


def test_shared_values_read_as_written_out(data, tmp_path):
    """An alias is a shorthand: the file reads exactly as the one written out."""
    out = {}
    for kind, text in (
            ("aliased", UR5.replace("joint_limits: [[-360, 360], [-360, 360], [-360, 360], "
                                    "[-360, 360], [-360, 360], [-360, 360]]",
                                    "joint_limits: [&l [-360, 360], *l, *l, *l, *l, *l]")),
            ("plain", UR5)):
        assert kind == "plain" or "*l" in text
        p = tmp_path / f"{kind}.yaml"
        p.write_text(text)
        o = run_cli(["observability", "--robot", p, "--data", data / "t.csv", "--json",
                     tmp_path / f"{kind}.json", "--quiet"], [p])
        assert o.code == 0, o.err
        doc = json.loads((tmp_path / f"{kind}.json").read_text())
        doc.pop("robot", None)
        out[kind] = doc
    assert out["aliased"] == out["plain"]


def test_planes_huge_integer_is_one_line(tmp_path):
    """Found by the new planes fuzz: a 400-digit region gave an OverflowError traceback."""
    p = tmp_path / "planes.yaml"
    p.write_text(PLANES.replace("region: [300, 200]", "region: [300, 1" + "0" * 400 + "]"))
    refused(_argv("planes.yaml", p, Path()), [p], "region: 1000")


# --------------------------------------------------------------------------- accuracy
def _points(data: Path, tmp_path: Path, rows) -> Path:
    lines = (data / "points.csv").read_text().splitlines()
    head = [ln for ln in lines if ln.startswith(("#", "q"))]
    p = tmp_path / "p.csv"
    p.write_text("\n".join(head + rows) + "\n")
    return p


def _rows(data: Path) -> list[str]:
    return [ln for ln in (data / "points.csv").read_text().splitlines()
            if ln and not ln.startswith(("#", "q"))]


@pytest.mark.parametrize("count", [1, 2, 3])
def test_accuracy_too_few_points(data, tmp_path, count):
    """Was: ValueError traceback for 2 points."""
    p = _points(data, tmp_path, _rows(data)[:count])
    refused(["accuracy", "--robot", "puma560", "--points", p, "--out", tmp_path / "a.json"],
            [p], f"p.csv: {count} measured point(s); the fit has 9 parameters")


def test_accuracy_identical_points(data, tmp_path):
    """Was: 212 identical points: "RMS 0.0000 mm", exit 0."""
    p = _points(data, tmp_path, [_rows(data)[0]] * 212)
    refused(["accuracy", "--robot", "puma560", "--points", p, "--out", tmp_path / "a.json"],
            [p], "only 1 different rows (joint readings and point) among 212")


def test_accuracy_repeated_rows_are_one_point_each(data, tmp_path):
    rows = _rows(data)
    p = _points(data, tmp_path, rows[:3] * 50)
    refused(["accuracy", "--robot", "puma560", "--points", p], [p],
            "only 3 different rows")
    p = _points(data, tmp_path, rows[:4] * 50)  # 4 different: scored
    assert run_cli(["accuracy", "--robot", "puma560", "--points", p, "--quiet"], [p]).code == 0


@pytest.mark.parametrize("kind,pattern", [("same", "are the same point"),
                                          ("line", "all lie on one line")])
def test_accuracy_points_that_do_not_span(data, tmp_path, kind, pattern):
    rows = []
    for i, r in enumerate(_rows(data)):
        cells = r.split(",")
        x = 7.5 * i if kind == "line" else 12.0
        cells[-3:] = [f"{x:g}", f"{2 * x - 5:g}", f"{3 - x:g}"]
        rows.append(",".join(cells))
    p = _points(data, tmp_path, rows)
    refused(["accuracy", "--robot", "puma560", "--points", p], [p], pattern)


def test_accuracy_coplanar_points_are_scored(data, tmp_path):
    """Points on one plane fix a rigid frame: scored, not refused."""
    rows = []
    for r in _rows(data):
        cells = r.split(",")
        cells[-1] = "250"
        rows.append(",".join(cells))
    p = _points(data, tmp_path, rows)
    o = run_cli(["accuracy", "--robot", "puma560", "--points", p, "--out", tmp_path / "a.json",
                 "--quiet"], [p])
    assert o.code == 0, o.err
    assert json.loads((tmp_path / "a.json").read_text())["count"] == 30


# --------------------------------------------------------------------------- one pose
def _one_pose(data: Path, tmp_path: Path, step_deg: float, n: int = 40) -> Path:
    lines = (data / "t.csv").read_text().splitlines()
    head = next(ln for ln in lines if ln.startswith("q"))
    row = np.array([float(v) for v in lines[lines.index(head) + 1].split(",")])
    rows = []
    for i in range(n):
        r = row.copy()
        r[0] += step_deg * i
        rows.append(",".join(f"{v:.10f}" for v in r))
    p = tmp_path / "one.csv"
    p.write_text("\n".join([head, *rows]) + "\n")
    return p


@pytest.mark.parametrize("robot,extra", [("puma560", []), ("puma560", ["--fix", "a2"]),
                                         ("puma560", ["--method", "ilm",
                                                      "--plane-noise-mm", "0.25"]),
                                         ("ur5", ["--method", "ilm",
                                                  "--plane-noise-mm", "0.25"])])
@pytest.mark.parametrize("step", [2e-6, 1e-3])
def test_touches_at_one_pose_with_auto_fix(data, tmp_path, robot, extra, step):
    """Was: ZeroDivisionError (every parameter auto-fixed, then a fit of none) or an
    IndexError in the scale pick. Now, when the readings are all one pose (2e-6 deg
    apart) and nothing is left to fit, one line and nothing written; a hair apart (1e-3
    deg), or with the UR5's tolerance prior, no traceback either (what such a fit may
    claim is another engineer's part of issue 26)."""
    p = _one_pose(data, tmp_path, step)
    argv = ["calibrate", "--robot", robot, "--data", p, "--auto-fix", *extra, "--out",
            tmp_path / "R.json", "--model-out", tmp_path / "M.yaml"]
    if step < 1e-5 and robot == "puma560":
        refused(argv, [p], "the touches determine none of the free parameters",
                max_seconds=30.0, max_mb=300.0)
        assert not (tmp_path / "R.json").exists()
    else:
        run_cli(argv, [p], max_seconds=30.0, max_mb=300.0)


def test_map_without_degrees_of_freedom_for_the_noise(data, tmp_path):
    """Was: ZeroDivisionError (chi-square expectation 0) for 3 touches with --method map."""
    p = _one_pose(data, tmp_path, 0.05, n=3)
    refused(["calibrate", "--robot", "ur5", "--data", p, "--auto-fix", "--out",
             tmp_path / "R.json"], [p], "leave no degree of freedom to estimate the plane "
             "noise", max_seconds=30.0, max_mb=300.0)


# --------------------------------------------------------------------------- all or none
def test_full_disk_on_the_second_output_writes_neither(data, tmp_path, monkeypatch):
    """Was: exit 2 leaving a new RESULT.json and no model. Now neither is replaced."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "R.json").write_text("old result\n")
    real = os.fsync
    calls = []

    def full_on_second(fd):
        calls.append(fd)
        if len(calls) >= 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)

    monkeypatch.setattr(os, "fsync", full_on_second)
    refused(["calibrate", "--robot", "puma560", "--data", data / "t.csv", "--fix", "a2",
             "--no-guard", "--out", out / "R.json", "--model-out", out / "M.yaml"],
            [data / "t.csv"], "No space left on device", max_seconds=30.0, max_mb=300.0)
    assert sorted(p.name for p in out.iterdir()) == ["R.json"]
    assert (out / "R.json").read_text() == "old result\n"


def test_refusal_after_the_fit_writes_nothing(data, tmp_path):
    """A check that can only come late (the UR hash is checked when the file is made)
    still leaves no RESULT.json, no model and no report."""
    (tmp_path / "t.csv").write_text((data / "t.csv").read_text())
    o = run_cli(["simulate", "--robot", "ur5", "--plane", "table: z = 150", "--plane",
                 "wall: x = 450", "--random", "12", "--out", tmp_path / "u.csv"])
    assert o.code == 0, o.err
    refused(["calibrate", "--robot", "ur5", "--data", tmp_path / "u.csv", "--no-guard",
             "--out", tmp_path / "R.json", "--model-out", tmp_path / "M.yaml", "--report",
             tmp_path / "rep", "--export", tmp_path / "ur.yaml", "--export-format", "ur",
             "--ur-hash", "not a hash!"], [tmp_path / "u.csv"], "--ur-hash 'not a hash!'",
            max_seconds=60.0, max_mb=600.0, trace=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "u.csv"]


def test_demo_into_a_read_only_folder(tmp_path, monkeypatch):
    """Was: an OSError traceback (demo made its folder outside the atomic writes). Now
    refused before any computing when the folder is read-only for the user."""
    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access

    def read_only(path, mode, *a, **k):  # root ignores mode bits: ask as a user would
        if Path(path) == ro and mode & os.W_OK:
            return False
        return real_access(path, mode, *a, **k)

    with monkeypatch.context() as m:
        m.setattr(os, "access", read_only)
        refused(["demo", "--out", ro / "demo_out"], pattern=f"the folder {ro} is read-only")
        refused(["demo", "--out", ro], pattern=f"the folder {ro} is read-only")
        refused(["simulate", "--robot", "puma560", "--out", ro / "a" / "o.csv"],
                pattern=f"the folder {ro} is read-only")
    if os.geteuid() != 0:  # the real mode bits, for a user
        ro.chmod(0o555)
        try:
            refused(["demo", "--out", ro / "demo_out"], pattern="read-only")
        finally:
            ro.chmod(0o755)
    assert list(ro.iterdir()) == []


def test_write_failing_mid_run_leaves_nothing(tmp_path, monkeypatch):
    """The folder becomes unwritable between the check and the writes: one line, and the
    outputs written so far (and the folders made for them) are removed."""
    import tempfile

    real = tempfile.mkstemp
    calls = []

    def denied_on_second(*a, **k):
        calls.append(1)
        if len(calls) >= 2:
            raise PermissionError(errno.EACCES, "Permission denied")
        return real(*a, **k)

    monkeypatch.setattr(tempfile, "mkstemp", denied_on_second)
    refused(["simulate", "--robot", "puma560", "--grid", "2x2", "--random", "0", "--out",
             tmp_path / "new" / "t.csv", "--true-out", tmp_path / "new2" / "true.yaml"],
            pattern="cannot write: Permission denied")
    assert list(tmp_path.iterdir()) == []  # not even the folders
